//! Balance: the body's centre of mass from standard anthropometric segment masses, and the
//! support polygon of the feet.
//!
//! Mass fractions and centre-of-mass positions are Winter's (Biomechanics and Motor Control of
//! Human Movement, 4th ed., table 4.1), placed on the LOA-1 capsules: hand 0.006, forearm 0.016,
//! upper arm 0.028, thigh 0.100, shank 0.0465, foot 0.0145, head and neck 0.081, thorax 0.216,
//! abdomen 0.139, pelvis 0.142 (they sum to 1). Limb segments sit at Winter's fraction of the
//! way from their proximal joint; the trunk parts and the head, whose landmarks LOA-1 lacks, at
//! fixed fractions of their capsules.

use glam::{DVec2, DVec3};

use crate::proximity::PosedBody;
use crate::skeleton::Segment;

/// (segment, mass fraction, centre of mass as a fraction from capsule end `a` to `b`).
const MASSES: [(Segment, f64, f64); 18] = [
    (Segment::Sacrum, 0.139, 0.5),
    (Segment::Pelvis, 0.142, 0.5),
    (Segment::L5, 0.216, 0.45),
    (Segment::Skull, 0.081, 0.4),
    (Segment::LThigh, 0.100, 0.433),
    (Segment::RThigh, 0.100, 0.433),
    (Segment::LCalf, 0.0465, 0.433),
    (Segment::RCalf, 0.0465, 0.433),
    (Segment::LHindfoot, 0.0145, 0.5),
    (Segment::RHindfoot, 0.0145, 0.5),
    (Segment::LMiddistal, 0.0, 0.5),
    (Segment::RMiddistal, 0.0, 0.5),
    (Segment::LUpperarm, 0.028, 0.436),
    (Segment::RUpperarm, 0.028, 0.436),
    (Segment::LForearm, 0.016, 0.430),
    (Segment::RForearm, 0.016, 0.430),
    // The hand capsule runs from the wrist to the fingertips; Winter's 0.506 is of wrist to
    // knuckle, about 0.4 of the whole hand.
    (Segment::LHand, 0.006, 0.4),
    (Segment::RHand, 0.006, 0.4),
];

/// The whole body's centre of mass for a posed body.
#[must_use]
pub fn centre_of_mass(posed: &PosedBody) -> DVec3 {
    let mut sum = DVec3::ZERO;
    let mut total = 0.0;
    for (segment, m, f) in MASSES {
        let c = posed.capsule(segment);
        sum += m * c.a.lerp(c.b, f);
        total += m;
    }
    sum / total
}

/// Which foot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Foot {
    /// The left foot (+X side).
    Left,
    /// The right foot (−X side).
    Right,
}

impl Foot {
    /// `left` or `right`.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Foot::Left => "left",
            Foot::Right => "right",
        }
    }

    /// The opposite foot.
    #[must_use]
    pub fn other(self) -> Foot {
        match self {
            Foot::Left => Foot::Right,
            Foot::Right => Foot::Left,
        }
    }

    fn segments(self) -> (Segment, Segment) {
        match self {
            Foot::Left => (Segment::LHindfoot, Segment::LMiddistal),
            Foot::Right => (Segment::RHindfoot, Segment::RMiddistal),
        }
    }
}

/// A convex polygon on the ground plane, in (x, z), counter-clockwise seen from above.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Polygon {
    points: [DVec2; MAX_POINTS],
    len: usize,
}

/// Most points a polygon is built from.
const MAX_POINTS: usize = 16;

impl Polygon {
    /// The convex hull of up to 16 points (Andrew's monotone chain; more are ignored).
    #[must_use]
    pub fn hull(input: &[DVec2]) -> Polygon {
        let mut pts = [DVec2::ZERO; MAX_POINTS];
        let n = input.len().min(MAX_POINTS);
        pts[..n].copy_from_slice(&input[..n]);
        pts[..n].sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
        let mut hull = [DVec2::ZERO; 2 * MAX_POINTS + 1];
        let mut k = 0;
        let cross = |o: DVec2, a: DVec2, b: DVec2| (a - o).perp_dot(b - o);
        for &p in &pts[..n] {
            while k >= 2 && cross(hull[k - 2], hull[k - 1], p) <= 0.0 {
                k -= 1;
            }
            hull[k] = p;
            k += 1;
        }
        let lower = k + 1;
        for &p in pts[..n].iter().rev().skip(1) {
            while k >= lower && cross(hull[k - 2], hull[k - 1], p) <= 0.0 {
                k -= 1;
            }
            hull[k] = p;
            k += 1;
        }
        let len = k.saturating_sub(1).min(MAX_POINTS);
        let mut points = [DVec2::ZERO; MAX_POINTS];
        points[..len].copy_from_slice(&hull[..len]);
        Polygon { points, len }
    }

    /// The hull's vertices (x, z), metres, counter-clockwise seen from above.
    #[must_use]
    pub fn points(&self) -> &[DVec2] {
        &self.points[..self.len]
    }

    /// Signed distance from `p` to the boundary: positive inside, negative outside (metres; the
    /// nearest edge line, exact inside and a lower bound of the distance outside).
    #[must_use]
    pub fn margin(&self, p: DVec2) -> f64 {
        if self.len < 3 {
            return f64::NEG_INFINITY;
        }
        let mut m = f64::INFINITY;
        for i in 0..self.len {
            let (a, b) = (self.points[i], self.points[(i + 1) % self.len]);
            let e = b - a;
            let len = e.length();
            if len > 0.0 {
                m = m.min(e.perp_dot(p - a) / len);
            }
        }
        m
    }

    /// Whether `p` (x, z) lies inside the polygon or on its boundary.
    #[must_use]
    pub fn contains(&self, p: DVec2) -> bool {
        self.margin(p) >= 0.0
    }

    /// The area-weighted centre.
    #[must_use]
    pub fn centroid(&self) -> DVec2 {
        let (mut a, mut c) = (0.0, DVec2::ZERO);
        for i in 0..self.len {
            let (p, q) = (self.points[i], self.points[(i + 1) % self.len]);
            let w = p.perp_dot(q);
            a += w;
            c += (p + q) * w;
        }
        if a.abs() < 1e-18 {
            self.points().iter().copied().sum::<DVec2>() / self.len.max(1) as f64
        } else {
            c / (3.0 * a)
        }
    }
}

/// Ground-plane (x, z) projection of a point.
#[must_use]
pub fn ground(p: DVec3) -> DVec2 {
    DVec2::new(p.x, p.z)
}

/// The sole of one foot on the ground plane: heel to toe tip, as wide as the foot capsules.
#[must_use]
pub fn footprint(posed: &PosedBody, foot: Foot) -> Polygon {
    let (hind, toes) = foot.segments();
    let (h, t) = (posed.capsule(hind), posed.capsule(toes));
    let mut pts = [DVec2::ZERO; 8];
    let mut k = 0;
    for c in [h, t] {
        let (a, b) = (ground(c.a), ground(c.b));
        let along = (b - a).try_normalize().unwrap_or(DVec2::Y);
        let side = along.perp() * c.radius_m;
        for (end, out) in [(a, -along), (b, along)] {
            let tip = end + out * c.radius_m;
            pts[k] = tip + side;
            pts[k + 1] = tip - side;
            k += 2;
        }
    }
    Polygon::hull(&pts)
}

/// The support polygon of both feet: the convex hull of the two soles.
#[must_use]
pub fn support_polygon(posed: &PosedBody) -> Polygon {
    let (l, r) = (footprint(posed, Foot::Left), footprint(posed, Foot::Right));
    let mut pts = [DVec2::ZERO; 16];
    let mut k = 0;
    for p in l.points().iter().chain(r.points()) {
        pts[k] = *p;
        k += 1;
    }
    Polygon::hull(&pts[..k])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::proximity::BodyVolumes;
    use crate::skeleton::Frames;

    fn rest() -> PosedBody {
        let config = crate::config::PuppetFile::default_puppet(None).unwrap().puppet;
        let volumes = BodyVolumes::from_puppet(&config);
        volumes.pose(&config.body.frames(&crate::skeleton::Pose::rest()))
    }

    #[test]
    fn masses_sum_to_one() {
        let total: f64 = MASSES.iter().map(|m| m.1).sum();
        assert!((total - 1.0).abs() < 1e-12, "{total}");
    }

    #[test]
    fn rest_centre_of_mass_is_on_the_midline_over_the_feet() {
        let posed = rest();
        let com = centre_of_mass(&posed);
        // The spec's default centres are nearly symmetric: on the midline within 1 cm; near the
        // hips' height (about 55–60 % of stature).
        assert!(com.x.abs() < 0.01, "{com}");
        let head_top = posed.capsule(Segment::Skull).b.y;
        let ratio = com.y / head_top;
        assert!((0.5..0.62).contains(&ratio), "CoM at {ratio:.3} of the height");
        let support = support_polygon(&posed);
        assert!(support.margin(ground(com)) > 0.02, "{support:?} {com}");
        // Each foot's sole is inside the support polygon; the midline is outside either sole.
        for foot in [Foot::Left, Foot::Right] {
            let f = footprint(&posed, foot);
            assert!(f.points().len() >= 4, "{f:?}");
            assert!(!f.contains(ground(com)));
            assert!(support.contains(f.centroid()));
        }
    }

    #[test]
    fn polygon_margin_and_hull() {
        let square = Polygon::hull(&[
            DVec2::new(0.0, 0.0),
            DVec2::new(1.0, 0.0),
            DVec2::new(1.0, 1.0),
            DVec2::new(0.0, 1.0),
            DVec2::new(0.5, 0.5),
        ]);
        assert_eq!(square.points().len(), 4);
        assert!((square.margin(DVec2::new(0.5, 0.5)) - 0.5).abs() < 1e-12);
        assert!((square.margin(DVec2::new(0.25, 0.5)) - 0.25).abs() < 1e-12);
        assert!((square.margin(DVec2::new(2.0, 0.5)) + 1.0).abs() < 1e-12);
        assert!((square.centroid() - DVec2::new(0.5, 0.5)).length() < 1e-12);
        let _ = Frames::default();
    }
}
