use glam::{DQuat, DVec3};

use super::*;

fn close(a: f64, b: f64, tol: f64) {
    assert!((a - b).abs() <= tol, "{a} vs {b}: off by {:.3e}", (a - b).abs());
}

fn close_v(a: DVec3, b: DVec3, tol: f64) {
    assert!((a - b).length() <= tol, "{a} vs {b}: off by {:.3e}", (a - b).length());
}

/// The invariant every separation keeps.
fn consistent(s: &Separation) {
    close((s.normal.length() - 1.0).abs(), 0.0, 1e-12);
    close_v(s.on_capsule, s.on_other + s.normal * s.distance_m, 1e-12);
}

#[test]
fn capsule_sphere_side_end_and_inside() {
    let c = Capsule::new(DVec3::ZERO, DVec3::new(0.0, 1.0, 0.0), 0.1);
    // Beside the middle: 0.5 − 0.1 − 0.2.
    let s = distance_capsule_sphere(&c, &Sphere { center: DVec3::new(0.5, 0.5, 0.0), radius_m: 0.2 });
    close(s.distance_m, 0.2, 1e-15);
    close_v(s.normal, DVec3::NEG_X, 1e-15);
    close_v(s.on_capsule, DVec3::new(0.1, 0.5, 0.0), 1e-15);
    close_v(s.on_other, DVec3::new(0.3, 0.5, 0.0), 1e-15);
    consistent(&s);
    // Past the top end, on the axis.
    let s = distance_capsule_sphere(&c, &Sphere { center: DVec3::new(0.0, 2.0, 0.0), radius_m: 0.5 });
    close(s.distance_m, 0.4, 1e-15);
    close_v(s.normal, DVec3::NEG_Y, 1e-15);
    // Centre on the core: depth = both radii.
    let s = distance_capsule_sphere(&c, &Sphere { center: DVec3::new(0.0, 0.3, 0.0), radius_m: 0.2 });
    close(s.distance_m, -0.3, 1e-15);
    consistent(&s);
}

#[test]
fn capsule_capsule_crossing_skew_and_parallel() {
    let c = Capsule::new(DVec3::new(-1.0, 0.0, 0.0), DVec3::new(1.0, 0.0, 0.0), 0.1);
    // Skew, 0.5 above: 0.5 − 0.1 − 0.05.
    let o = Capsule::new(DVec3::new(0.3, 0.5, -1.0), DVec3::new(0.3, 0.5, 1.0), 0.05);
    let s = distance_capsule_capsule(&c, &o);
    close(s.distance_m, 0.35, 1e-15);
    close_v(s.normal, DVec3::NEG_Y, 1e-15);
    close_v(s.on_capsule, DVec3::new(0.3, 0.1, 0.0), 1e-15);
    consistent(&s);
    // Parallel and overlapping in extent: 0.3 apart.
    let o = Capsule::new(DVec3::new(0.5, 0.0, 0.3), DVec3::new(3.0, 0.0, 0.3), 0.05);
    let s = distance_capsule_capsule(&c, &o);
    close(s.distance_m, 0.15, 1e-15);
    close_v(s.normal, DVec3::NEG_Z, 1e-15);
    consistent(&s);
    // Cores crossing: the normal is perpendicular to both axes.
    let o = Capsule::new(DVec3::new(0.0, -1.0, 0.0), DVec3::new(0.0, 1.0, 0.0), 0.05);
    let s = distance_capsule_capsule(&c, &o);
    close(s.distance_m, -0.15, 1e-15);
    close(s.normal.dot(DVec3::X).abs() + s.normal.dot(DVec3::Y).abs(), 0.0, 1e-15);
    consistent(&s);
}

#[test]
fn capsule_box_faces_edges_corners_and_depth() {
    let b =
        Obb { center: DVec3::ZERO, rotation: DQuat::IDENTITY, half_extents_m: DVec3::new(1.0, 0.5, 0.25) };
    // Segment above the top face, parallel to it.
    let c = Capsule::new(DVec3::new(-0.5, 1.0, 0.0), DVec3::new(0.5, 1.0, 0.0), 0.1);
    let s = distance_capsule_box(&c, &b);
    close(s.distance_m, 0.4, 1e-15);
    close_v(s.normal, DVec3::Y, 1e-15);
    consistent(&s);
    // Diagonal segment passing near the (+x, +y) edge: closest point (1.5, 1, 0) − t(1, −1)…
    // the line x + y = 2.5 is 1/√2 from the edge (1, 0.5).
    let c = Capsule::new(DVec3::new(2.0, 0.5, 0.1), DVec3::new(1.0, 1.5, 0.1), 0.05);
    let s = distance_capsule_box(&c, &b);
    close(s.distance_m, 1.0 / 2f64.sqrt() - 0.05, 1e-14);
    close_v(s.on_other, DVec3::new(1.0, 0.5, 0.1), 1e-14);
    consistent(&s);
    // Towards a corner.
    let c = Capsule::new(DVec3::new(2.0, 1.5, 1.25), DVec3::new(3.0, 2.5, 2.25), 0.0);
    let s = distance_capsule_box(&c, &b);
    close(s.distance_m, 3f64.sqrt(), 1e-14);
    close_v(s.on_other, DVec3::new(1.0, 0.5, 0.25), 1e-14);
    // Through the box along x, 0.1 below the top face: the deepest point is 0.1 deep (the
    // top face is nearest), so the distance is −(0.1 + radius).
    let c = Capsule::new(DVec3::new(-3.0, 0.4, 0.0), DVec3::new(3.0, 0.4, 0.0), 0.05);
    let s = distance_capsule_box(&c, &b);
    close(s.distance_m, -0.15, 1e-15);
    close_v(s.normal, DVec3::Y, 1e-15);
    consistent(&s);
    // Segment end inside, near the +z face: depth 0.05 at the end.
    let c = Capsule::new(DVec3::new(0.0, 0.0, 2.0), DVec3::new(0.2, 0.0, 0.2), 0.1);
    let s = distance_capsule_box(&c, &b);
    close(s.distance_m, -0.15, 1e-15);
    close_v(s.normal, DVec3::Z, 1e-15);
    consistent(&s);
}

#[test]
fn capsule_box_matches_dense_sampling_when_rotated() {
    let b = Obb {
        center: DVec3::new(0.3, 1.0, -0.2),
        rotation: DQuat::from_axis_angle(DVec3::new(1.0, 2.0, 0.5).normalize(), 0.7),
        half_extents_m: DVec3::new(0.2, 0.1, 0.3),
    };
    let point_box = |p: DVec3| {
        let l = b.rotation.inverse() * (p - b.center);
        let q = l.abs() - b.half_extents_m;
        q.max(DVec3::ZERO).length() + q.max_element().min(0.0)
    };
    let mut state = 12345u64;
    let mut rnd = || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    for _ in 0..200 {
        let a = b.center + DVec3::new(rnd(), rnd(), rnd()) * 0.8;
        let e = b.center + DVec3::new(rnd(), rnd(), rnd()) * 0.8;
        let c = Capsule::new(a, e, 0.02);
        let s = distance_capsule_box(&c, &b);
        consistent(&s);
        // The signed distance is min over the core of the box's signed distance, minus r.
        let n = 5_000;
        let sampled =
            (0..=n).map(|k| point_box(a + (e - a) * (k as f64 / n as f64))).fold(f64::INFINITY, f64::min)
                - 0.02;
        assert!(s.distance_m <= sampled + 1e-12, "{} > sampled {}", s.distance_m, sampled);
        close(s.distance_m, sampled, (e - a).length() / n as f64);
    }
}

#[test]
fn segment_triangle_pierce_edge_and_face() {
    let t = Triangle::new(DVec3::ZERO, DVec3::X, DVec3::Y);
    // Piercing the face.
    let st = distance_segment_triangle(DVec3::new(0.2, 0.2, -1.0), DVec3::new(0.2, 0.2, 1.0), &t);
    close(st.distance_sq, 0.0, 0.0);
    assert_eq!(st.feature, TriangleFeature::Face);
    close(st.s, 0.5, 1e-15);
    // Above the face, parallel, ends outside the triangle's shadow: the edge test finds it.
    let st = distance_segment_triangle(DVec3::new(0.2, -1.0, 0.5), DVec3::new(0.2, 2.0, 0.5), &t);
    close(st.distance_sq, 0.25, 1e-15);
    // Beside the hypotenuse, skew.
    let st = distance_segment_triangle(DVec3::new(1.0, 1.0, -1.0), DVec3::new(1.0, 1.0, 1.0), &t);
    close(st.distance_sq, 0.5, 1e-15);
    assert_eq!(st.feature, TriangleFeature::Edge(1));
    // A lone triangle has no inside: piercing gives −radius, normal toward the segment's middle.
    let c = Capsule::new(DVec3::new(0.2, 0.2, -0.1), DVec3::new(0.2, 0.2, 1.0), 0.05);
    let s = distance_capsule_triangle(&c, &t);
    close(s.distance_m, -0.05, 1e-15);
    close_v(s.normal, DVec3::Z, 1e-15);
    consistent(&s);
}

#[test]
fn closest_point_on_degenerate_triangle_is_on_its_edges() {
    let t = Triangle::new(DVec3::ZERO, DVec3::X, DVec3::X * 2.0);
    let (q, _) = closest_point_on_triangle(DVec3::new(1.5, 1.0, 0.0), &t);
    close_v(q, DVec3::new(1.5, 0.0, 0.0), 1e-15);
}

#[test]
fn segment_aabb_distance_is_exact() {
    // Segment skew to the unit cube's edge along z at (1, 1): distance from the line
    // x + y = 3 (z = 0.5) to that edge is 1/√2.
    let d = distance_segment_aabb_sq(
        DVec3::new(2.0, 1.0, 0.5),
        DVec3::new(1.0, 2.0, 0.5),
        DVec3::ZERO,
        DVec3::ONE,
    );
    close(d, 0.5, 1e-15);
    let d = distance_segment_aabb_sq(DVec3::splat(0.5), DVec3::splat(3.0), DVec3::ZERO, DVec3::ONE);
    close(d, 0.0, 0.0);
}
