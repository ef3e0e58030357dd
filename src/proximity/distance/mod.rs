//! Closed-form distances between a capsule (a body segment) and the hazard primitives, one file
//! per pair (`capsule_box.rs` → [`distance_capsule_box`]), in `f64`.
//!
//! Every query returns a [`Separation`]: the **signed surface distance** (positive = gap,
//! negative = penetration), the closest points on both surfaces and the unit normal pointing
//! from the other shape toward the capsule (the direction the capsule escapes along). The
//! points always satisfy `on_capsule = on_other + distance_m · normal`.
//!
//! Penetration depth is measured from the capsule's core segment: it is the radius plus how
//! far the segment's deepest point lies below the other shape's surface (for a sphere or
//! capsule this is the exact penetration depth; for a box it is a lower bound of the minimum
//! translation distance that equals it whenever the deepest point is also the point that must
//! travel farthest, e.g. a sphere-like capsule or one parallel to the face it escapes through).

mod capsule_box;
mod capsule_capsule;
mod capsule_sphere;
mod capsule_triangle;
pub(crate) mod segment;

use glam::{DQuat, DVec3};

pub use capsule_box::distance_capsule_box;
pub(crate) use capsule_box::distance_segment_aabb_sq;
pub use capsule_capsule::distance_capsule_capsule;
pub use capsule_sphere::distance_capsule_sphere;
pub use capsule_triangle::{distance_capsule_triangle, distance_segment_triangle};
pub use segment::{TriangleFeature, closest_point_on_segment, closest_point_on_triangle};

/// A capsule: the points within `radius_m` of the segment `a`–`b`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Capsule {
    /// One end of the core segment, metres.
    pub a: DVec3,
    /// The other end of the core segment, metres.
    pub b: DVec3,
    /// Radius, metres.
    pub radius_m: f64,
}

/// A ball.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sphere {
    /// Centre, metres.
    pub center: DVec3,
    /// Radius, metres.
    pub radius_m: f64,
}

/// An oriented box: `center + rotation · p` for `|p_i| ≤ half_extents_m_i`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obb {
    /// Centre, metres.
    pub center: DVec3,
    /// The box's axes relative to the frame's.
    pub rotation: DQuat,
    /// Half the size along each of the box's axes, metres.
    pub half_extents_m: DVec3,
}

/// A triangle by its three corners.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Triangle {
    /// The corners a, b, c (counter-clockwise seen from outside, for a mesh's faces).
    pub vertices: [DVec3; 3],
}

/// Signed distance between a capsule and another shape, with closest points and escape normal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Separation {
    /// Signed surface distance, metres: positive = gap, negative = penetration depth.
    pub distance_m: f64,
    /// Point on the capsule's surface when separated; when penetrating, the core's deepest
    /// point moved one radius against the normal (inside the capsule, on its surface when the
    /// normal is perpendicular to the core there).
    pub on_capsule: DVec3,
    /// Point on the other shape's surface.
    pub on_other: DVec3,
    /// Unit vector from the other shape toward the capsule.
    pub normal: DVec3,
}

impl Capsule {
    /// The capsule around segment `a`–`b`.
    #[must_use]
    pub const fn new(a: DVec3, b: DVec3, radius_m: f64) -> Capsule {
        Capsule { a, b, radius_m }
    }

    /// Axis-aligned bounds (min, max), grown by `margin`.
    #[must_use]
    pub(crate) fn aabb(&self, margin: f64) -> (DVec3, DVec3) {
        let r = DVec3::splat(self.radius_m + margin);
        (self.a.min(self.b) - r, self.a.max(self.b) + r)
    }

    /// The same capsule moved by `offset`.
    #[must_use]
    pub(crate) fn translated(&self, offset: DVec3) -> Capsule {
        Capsule { a: self.a + offset, b: self.b + offset, radius_m: self.radius_m }
    }
}

impl Obb {
    /// Axis-aligned bounds (min, max).
    #[must_use]
    pub(crate) fn aabb(&self) -> (DVec3, DVec3) {
        let m = glam::DMat3::from_quat(self.rotation);
        let e = DVec3::new(
            m.row(0).abs().dot(self.half_extents_m),
            m.row(1).abs().dot(self.half_extents_m),
            m.row(2).abs().dot(self.half_extents_m),
        );
        (self.center - e, self.center + e)
    }
}

impl Triangle {
    /// The triangle with corners `a`, `b`, `c`.
    #[must_use]
    pub const fn new(a: DVec3, b: DVec3, c: DVec3) -> Triangle {
        Triangle { vertices: [a, b, c] }
    }

    /// The centroid.
    #[must_use]
    pub fn center(&self) -> DVec3 {
        (self.vertices[0] + self.vertices[1] + self.vertices[2]) / 3.0
    }

    /// Unit normal by the right-hand rule (a→b→c counter-clockwise seen from outside); zero for
    /// a degenerate triangle.
    #[must_use]
    pub fn normal(&self) -> DVec3 {
        let [a, b, c] = self.vertices;
        (b - a).cross(c - a).normalize_or_zero()
    }
}

/// Squared lengths below this count as zero (segments shorter than 1e-12 m are points).
pub(crate) const LENGTH_SQ_EPS: f64 = 1e-24;
/// Core distances below this count as touching: the direction between the closest points is
/// no longer meaningful and the normal comes from the geometry instead.
pub(crate) const TOUCH_EPS: f64 = 1e-12;

/// A unit vector perpendicular to `dir` (any, if `dir` is zero).
pub(crate) fn perpendicular(dir: DVec3) -> DVec3 {
    let d = dir.normalize_or_zero();
    if d == DVec3::ZERO { DVec3::Y } else { d.any_orthonormal_vector() }
}

/// Builds a separation from the closest points of the capsule's core (`core`) and the other
/// shape's surface (`other`), the core-to-surface distance being positive outside.
pub(crate) fn separation_from_core(
    core: DVec3,
    other: DVec3,
    normal: DVec3,
    core_distance: f64,
    radius_m: f64,
) -> Separation {
    let distance_m = core_distance - radius_m;
    Separation { distance_m, on_capsule: core - normal * radius_m, on_other: other, normal }
}

#[cfg(test)]
pub(crate) mod tests;
