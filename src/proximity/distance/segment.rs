//! Closest points between points, segments and triangles (Ericson, *Real-Time Collision
//! Detection*, §5.1.2, §5.1.5, §5.1.9), robust for degenerate and parallel input.

use glam::DVec3;

use super::{LENGTH_SQ_EPS, Triangle};

/// Where on a triangle a closest point lies: a corner, an edge (`Edge(i)` runs from corner `i`
/// to corner `(i + 1) % 3`) or the interior.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TriangleFeature {
    /// Corner `i` (0–2).
    Vertex(u8),
    /// The edge from corner `i` to corner `(i + 1) % 3`.
    Edge(u8),
    /// The interior.
    Face,
}

/// The point of segment `a`–`b` closest to `p`, as (parameter in \[0, 1\], point).
#[must_use]
pub fn closest_point_on_segment(p: DVec3, a: DVec3, b: DVec3) -> (f64, DVec3) {
    let d = b - a;
    let len_sq = d.length_squared();
    if len_sq <= LENGTH_SQ_EPS {
        return (0.0, a);
    }
    let t = ((p - a).dot(d) / len_sq).clamp(0.0, 1.0);
    (t, a + d * t)
}

/// Closest points of segments `p1`–`q1` and `p2`–`q2`, as (s, t, point on first, point on
/// second). Parallel segments get one of their (many) closest pairs.
#[must_use]
pub(crate) fn closest_points_segment_segment(
    p1: DVec3,
    q1: DVec3,
    p2: DVec3,
    q2: DVec3,
) -> (f64, f64, DVec3, DVec3) {
    let d1 = q1 - p1;
    let d2 = q2 - p2;
    let r = p1 - p2;
    let a = d1.length_squared();
    let e = d2.length_squared();
    let f = d2.dot(r);
    let (s, t);
    if a <= LENGTH_SQ_EPS && e <= LENGTH_SQ_EPS {
        s = 0.0;
        t = 0.0;
    } else if a <= LENGTH_SQ_EPS {
        s = 0.0;
        t = (f / e).clamp(0.0, 1.0);
    } else {
        let c = d1.dot(r);
        if e <= LENGTH_SQ_EPS {
            t = 0.0;
            s = (-c / a).clamp(0.0, 1.0);
        } else {
            let b = d1.dot(d2);
            let denom = a * e - b * b;
            // Parallel (sine² of the angle below 1e-14): any s works; take 0 and fit t.
            let s0 = if denom > 1e-14 * a * e { ((b * f - c * e) / denom).clamp(0.0, 1.0) } else { 0.0 };
            let t0 = (b * s0 + f) / e;
            if t0 < 0.0 {
                t = 0.0;
                s = (-c / a).clamp(0.0, 1.0);
            } else if t0 > 1.0 {
                t = 1.0;
                s = ((b - c) / a).clamp(0.0, 1.0);
            } else {
                t = t0;
                s = s0;
            }
        }
    }
    (s, t, p1 + d1 * s, p2 + d2 * t)
}

/// The point of a triangle closest to `p` and the feature it lies on. A degenerate triangle
/// is treated as its longest edge.
#[must_use]
pub fn closest_point_on_triangle(p: DVec3, tri: &Triangle) -> (DVec3, TriangleFeature) {
    let [a, b, c] = tri.vertices;
    let ab = b - a;
    let ac = c - a;
    if ab.cross(ac).length_squared() <= LENGTH_SQ_EPS * ab.length_squared().max(1.0) {
        return closest_on_degenerate(p, tri);
    }
    let ap = p - a;
    let d1 = ab.dot(ap);
    let d2 = ac.dot(ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return (a, TriangleFeature::Vertex(0));
    }
    let bp = p - b;
    let d3 = ab.dot(bp);
    let d4 = ac.dot(bp);
    if d3 >= 0.0 && d4 <= d3 {
        return (b, TriangleFeature::Vertex(1));
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return (a + ab * v, TriangleFeature::Edge(0));
    }
    let cp = p - c;
    let d5 = ab.dot(cp);
    let d6 = ac.dot(cp);
    if d6 >= 0.0 && d5 <= d6 {
        return (c, TriangleFeature::Vertex(2));
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return (a + ac * w, TriangleFeature::Edge(2));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return (b + (c - b) * w, TriangleFeature::Edge(1));
    }
    let denom = 1.0 / (va + vb + vc);
    let v = vb * denom;
    let w = vc * denom;
    (a + ab * v + ac * w, TriangleFeature::Face)
}

fn closest_on_degenerate(p: DVec3, tri: &Triangle) -> (DVec3, TriangleFeature) {
    let mut best = (f64::INFINITY, tri.vertices[0], TriangleFeature::Vertex(0));
    for i in 0..3u8 {
        let a = tri.vertices[i as usize];
        let b = tri.vertices[(i as usize + 1) % 3];
        let (t, q) = closest_point_on_segment(p, a, b);
        let d = (p - q).length_squared();
        if d < best.0 {
            best = (d, q, edge_feature(i, t));
        }
    }
    (best.1, best.2)
}

/// The feature of a point at parameter `t` along edge `i`.
pub(crate) fn edge_feature(i: u8, t: f64) -> TriangleFeature {
    if t <= 0.0 {
        TriangleFeature::Vertex(i)
    } else if t >= 1.0 {
        TriangleFeature::Vertex((i + 1) % 3)
    } else {
        TriangleFeature::Edge(i)
    }
}

/// Closest points of segment `p`–`q` and a triangle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentTriangle {
    /// Parameter of the point on the segment.
    pub s: f64,
    pub on_segment: DVec3,
    pub on_triangle: DVec3,
    /// Squared distance between them (0 when the segment pierces the triangle).
    pub distance_sq: f64,
    pub feature: TriangleFeature,
}

/// Closest points of segment `p`–`q` and a triangle: the segment either pierces the triangle
/// or the closest pair involves a segment end (vs the triangle) or a triangle edge (vs the
/// segment), so those five candidates are exact.
#[must_use]
pub fn closest_segment_triangle(p: DVec3, q: DVec3, tri: &Triangle) -> SegmentTriangle {
    let [a, b, c] = tri.vertices;
    let n = (b - a).cross(c - a);
    let dp = (p - a).dot(n);
    let dq = (q - a).dot(n);
    if n.length_squared() > LENGTH_SQ_EPS && dp * dq <= 0.0 && dp != dq {
        let s = dp / (dp - dq);
        let x = p + (q - p) * s;
        if let Some(feature) = inside_triangle(x, tri, n) {
            return SegmentTriangle { s, on_segment: x, on_triangle: x, distance_sq: 0.0, feature };
        }
    }
    let mut best = {
        let (on_triangle, feature) = closest_point_on_triangle(p, tri);
        SegmentTriangle {
            s: 0.0,
            on_segment: p,
            on_triangle,
            distance_sq: (p - on_triangle).length_squared(),
            feature,
        }
    };
    let (on_triangle, feature) = closest_point_on_triangle(q, tri);
    let d = (q - on_triangle).length_squared();
    if d < best.distance_sq {
        best = SegmentTriangle { s: 1.0, on_segment: q, on_triangle, distance_sq: d, feature };
    }
    for i in 0..3u8 {
        let e0 = tri.vertices[i as usize];
        let e1 = tri.vertices[(i as usize + 1) % 3];
        let (s, t, c1, c2) = closest_points_segment_segment(p, q, e0, e1);
        let d = (c1 - c2).length_squared();
        if d < best.distance_sq {
            best = SegmentTriangle {
                s,
                on_segment: c1,
                on_triangle: c2,
                distance_sq: d,
                feature: edge_feature(i, t),
            };
        }
    }
    best
}

/// Whether `x` (on the triangle's plane) is inside the triangle, and on which feature.
fn inside_triangle(x: DVec3, tri: &Triangle, n: DVec3) -> Option<TriangleFeature> {
    let [a, b, c] = tri.vertices;
    let w0 = (b - x).cross(c - x).dot(n);
    let w1 = (c - x).cross(a - x).dot(n);
    let w2 = (a - x).cross(b - x).dot(n);
    if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
        return None;
    }
    // Barycentric weight of corner i is w_i / |n|²; zero weights put x on an edge or corner.
    let zero = [w0 == 0.0, w1 == 0.0, w2 == 0.0];
    Some(match zero {
        [false, false, false] => TriangleFeature::Face,
        [true, false, false] => TriangleFeature::Edge(1),
        [false, true, false] => TriangleFeature::Edge(2),
        [false, false, true] => TriangleFeature::Edge(0),
        [false, true, true] => TriangleFeature::Vertex(0),
        [true, false, true] => TriangleFeature::Vertex(1),
        _ => TriangleFeature::Vertex(2),
    })
}
