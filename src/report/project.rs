//! Orthographic views of the humanoid frame (+Y up, +X its left, +Z its front) onto a picture
//! (x right, y down, pixels), and the painter's order: far things first.

use glam::DVec3;

/// Where the picture is seen from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum View {
    /// From in front (+Z), looking back: the humanoid's left (+X) is on the picture's right.
    Front,
    /// From the humanoid's right (−X): its front (+Z) is on the picture's right.
    Side,
    /// From above (+Y): its front (+Z) is up the picture, its left (+X) on the picture's left.
    Top,
}

impl View {
    /// The picture's right, up and toward-the-viewer directions in the humanoid frame.
    pub(crate) fn axes(self) -> (DVec3, DVec3, DVec3) {
        match self {
            View::Front => (DVec3::X, DVec3::Y, DVec3::Z),
            View::Side => (DVec3::Z, DVec3::Y, DVec3::NEG_X),
            View::Top => (DVec3::NEG_X, DVec3::Z, DVec3::Y),
        }
    }

    /// `p` as (right, up) metres in the view's plane and its depth (larger = nearer the viewer).
    pub(crate) fn project(self, p: DVec3) -> (f64, f64, f64) {
        let (r, u, t) = self.axes();
        (p.dot(r), p.dot(u), p.dot(t))
    }

    /// The view's name in captions.
    pub(crate) fn caption(self) -> &'static str {
        match self {
            View::Front => "front",
            View::Side => "side (from its right)",
            View::Top => "from above (front up)",
        }
    }
}

/// An axis-aligned box in a view's plane, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Bounds {
    pub(crate) min: (f64, f64),
    pub(crate) max: (f64, f64),
}

impl Bounds {
    /// Nothing yet: the first [`Bounds::add`] sets it.
    pub(crate) const EMPTY: Bounds =
        Bounds { min: (f64::INFINITY, f64::INFINITY), max: (f64::NEG_INFINITY, f64::NEG_INFINITY) };

    /// Grows to hold a disc of radius `r` around `(x, y)` (non-finite points are left out).
    pub(crate) fn add(&mut self, (x, y): (f64, f64), r: f64) {
        if !(x.is_finite() && y.is_finite()) {
            return;
        }
        self.min = (self.min.0.min(x - r), self.min.1.min(y - r));
        self.max = (self.max.0.max(x + r), self.max.1.max(y + r));
    }

    /// Whether nothing was added.
    pub(crate) fn is_empty(&self) -> bool {
        // Only finite points are added, so nothing added is the only way min exceeds max.
        self.min.0 > self.max.0
    }

    /// Grown by `m` on every side.
    pub(crate) fn padded(self, m: f64) -> Bounds {
        Bounds { min: (self.min.0 - m, self.min.1 - m), max: (self.max.0 + m, self.max.1 + m) }
    }

    pub(crate) fn width(&self) -> f64 {
        self.max.0 - self.min.0
    }

    pub(crate) fn height(&self) -> f64 {
        self.max.1 - self.min.1
    }
}

/// Metres in a view's plane → pixels of a rectangle of the picture: a uniform scale, the
/// bounds centred.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Viewport {
    /// Pixels per metre.
    pub(crate) scale: f64,
    /// The pixel of the plane's origin.
    origin: (f64, f64),
}

impl Viewport {
    /// Fits `bounds` into the pixel rectangle at `(x, y)` of size `w` × `h`.
    pub(crate) fn fit(bounds: Bounds, (x, y, w, h): (f64, f64, f64, f64)) -> Viewport {
        let b = if bounds.is_empty() { Bounds { min: (-1.0, 0.0), max: (1.0, 2.0) } } else { bounds };
        let scale = (w / b.width().max(1e-6)).min(h / b.height().max(1e-6));
        let centre = ((b.min.0 + b.max.0) / 2.0, (b.min.1 + b.max.1) / 2.0);
        Viewport { scale, origin: (x + w / 2.0 - centre.0 * scale, y + h / 2.0 + centre.1 * scale) }
    }

    /// The pixel of a plane point (y grows downward in the picture).
    pub(crate) fn px(&self, (u, v): (f64, f64)) -> (f64, f64) {
        (self.origin.0 + u * self.scale, self.origin.1 - v * self.scale)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_views_put_left_front_and_up_where_a_viewer_sees_them() {
        let (left, front, up) = (DVec3::X, DVec3::Z, DVec3::Y);
        // Facing the humanoid, its left hand is on the viewer's right, and its front is nearest.
        assert_eq!(View::Front.project(left), (1.0, 0.0, 0.0));
        assert_eq!(View::Front.project(front).2, 1.0);
        // From its right side, its front is to the right and its right side nearest.
        assert_eq!(View::Side.project(front), (1.0, 0.0, 0.0));
        assert_eq!(View::Side.project(-left).2, 1.0);
        // From above, front is up the picture and its left on the picture's left.
        assert_eq!(View::Top.project(front), (0.0, 1.0, 0.0));
        assert_eq!(View::Top.project(left).0, -1.0);
        for v in [View::Front, View::Side, View::Top] {
            let (r, u, t) = v.axes();
            assert!((r.cross(u) - t).length() < 1e-12, "{v:?}: right × up is toward the viewer");
            if v != View::Top {
                assert_eq!(v.project(up).1, 1.0, "{v:?}: up is up");
            }
        }
    }

    #[test]
    fn a_viewport_centres_the_bounds_at_one_scale() {
        let mut b = Bounds::EMPTY;
        assert!(b.is_empty());
        b.add((0.0, 0.0), 0.0);
        b.add((1.0, 2.0), 0.0);
        b.add((f64::NAN, 5.0), 0.0);
        let v = Viewport::fit(b, (10.0, 20.0, 100.0, 100.0));
        assert_eq!(v.scale, 50.0, "the taller side fits");
        assert_eq!(v.px((0.5, 1.0)), (60.0, 70.0), "the centre at the rectangle's centre");
        assert_eq!(v.px((0.5, 2.0)), (60.0, 20.0), "the top at the top, y downward");
    }
}
