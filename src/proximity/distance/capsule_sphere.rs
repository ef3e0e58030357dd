use super::{Capsule, Separation, Sphere, TOUCH_EPS, perpendicular, segment};

/// Signed distance between a capsule and a ball (exact, also when penetrating).
#[must_use]
pub fn distance_capsule_sphere(capsule: &Capsule, sphere: &Sphere) -> Separation {
    let (_, core) = segment::closest_point_on_segment(sphere.center, capsule.a, capsule.b);
    let v = core - sphere.center;
    let d = v.length();
    let normal = if d > TOUCH_EPS { v / d } else { perpendicular(capsule.b - capsule.a) };
    let on_other = sphere.center + normal * sphere.radius_m;
    super::separation_from_core(core, on_other, normal, d - sphere.radius_m, capsule.radius_m)
}
