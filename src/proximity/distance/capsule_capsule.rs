use super::{Capsule, Separation, TOUCH_EPS, perpendicular, segment};

/// Signed distance between two capsules (exact, also when penetrating). The normal points
/// from `other` toward `capsule`.
#[must_use]
pub fn distance_capsule_capsule(capsule: &Capsule, other: &Capsule) -> Separation {
    let (_, _, c1, c2) = segment::closest_points_segment_segment(capsule.a, capsule.b, other.a, other.b);
    let v = c1 - c2;
    let d = v.length();
    let normal = if d > TOUCH_EPS {
        v / d
    } else {
        // Crossing cores: perpendicular to both, else to the capsule's own axis.
        let n = (capsule.b - capsule.a).cross(other.b - other.a).normalize_or_zero();
        if n == glam::DVec3::ZERO { perpendicular(capsule.b - capsule.a) } else { n }
    };
    let on_other = c2 + normal * other.radius_m;
    super::separation_from_core(c1, on_other, normal, d - other.radius_m, capsule.radius_m)
}
