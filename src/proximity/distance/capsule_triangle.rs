use glam::DVec3;

use super::segment::{self, SegmentTriangle};
use super::{Capsule, Separation, TOUCH_EPS, Triangle};

/// Closest points between the segment `p`–`q` and a triangle (exact).
#[must_use]
pub fn distance_segment_triangle(p: DVec3, q: DVec3, tri: &Triangle) -> SegmentTriangle {
    segment::closest_segment_triangle(p, q, tri)
}

/// Signed distance between a capsule and a lone triangle, which has no inside: the distance
/// is the core-to-triangle distance minus the radius, so it reaches `-radius` when the core
/// touches or pierces the triangle. The normal then is the triangle's normal, turned toward
/// the side holding more of the segment.
#[must_use]
pub fn distance_capsule_triangle(capsule: &Capsule, tri: &Triangle) -> Separation {
    let st = segment::closest_segment_triangle(capsule.a, capsule.b, tri);
    let d = st.distance_sq.sqrt();
    let normal = if d > TOUCH_EPS {
        (st.on_segment - st.on_triangle) / d
    } else {
        let n = tri.normal();
        let n = if n == DVec3::ZERO { super::perpendicular(capsule.b - capsule.a) } else { n };
        let mid = (capsule.a + capsule.b) * 0.5;
        if (mid - st.on_triangle).dot(n) < 0.0 { -n } else { n }
    };
    super::separation_from_core(st.on_segment, st.on_triangle, normal, d, capsule.radius_m)
}
