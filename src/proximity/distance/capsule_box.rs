//! Segment–box distance in closed form.
//!
//! In the box frame the squared distance from `x(t) = a + t·d` to the box is
//! `f(t) = Σᵢ max(0, |xᵢ(t)| − hᵢ)²`: convex and piecewise quadratic, with at most six
//! breakpoints where a coordinate crosses a face plane. On each of the ≤ 7 pieces the active
//! terms are fixed, so the piece's minimum is a clamped vertex of a parabola; the smallest of
//! them is the exact minimum. If it is zero the segment enters the box, and the depth of its
//! deepest point, `max_t minᵢ (hᵢ − |xᵢ(t)|)`, is the maximum of a minimum of six lines: it lies
//! at an end of the segment or where two of the lines cross, so those ≤ 17 candidates are
//! exact too.

use glam::DVec3;

use super::{Capsule, Obb, Separation, TOUCH_EPS};

/// Exact minimum of the squared distance from `a + t·d`, `t ∈ [0, 1]`, to the box `|xᵢ| ≤ hᵢ`:
/// (t, squared distance).
fn segment_box_min_sq(a: DVec3, d: DVec3, h: DVec3) -> (f64, f64) {
    let f = |t: f64| {
        let x = (a + d * t).abs() - h;
        x.max(DVec3::ZERO).length_squared()
    };
    let mut ts = [0.0f64; 8];
    let mut n = 0;
    ts[n] = 0.0;
    n += 1;
    for i in 0..3 {
        if d[i] != 0.0 {
            for s in [-1.0, 1.0] {
                let t = (s * h[i] - a[i]) / d[i];
                if t > 0.0 && t < 1.0 {
                    ts[n] = t;
                    n += 1;
                }
            }
        }
    }
    ts[n] = 1.0;
    n += 1;
    let ts = &mut ts[..n];
    // Insertion sort: at most eight values, no allocation.
    for i in 1..ts.len() {
        let mut j = i;
        while j > 0 && ts[j - 1] > ts[j] {
            ts.swap(j - 1, j);
            j -= 1;
        }
    }
    let mut best = (0.0, f(0.0));
    let end = f(1.0);
    if end < best.1 {
        best = (1.0, end);
    }
    for k in 0..ts.len() - 1 {
        let (t0, t1) = (ts[k], ts[k + 1]);
        if t1 <= t0 {
            continue;
        }
        let tm = 0.5 * (t0 + t1);
        let (mut aa, mut bb) = (0.0, 0.0);
        for i in 0..3 {
            let x = a[i] + d[i] * tm;
            let s = if x > h[i] {
                1.0
            } else if x < -h[i] {
                -1.0
            } else {
                continue;
            };
            let e = a[i] - s * h[i];
            aa += d[i] * d[i];
            bb += e * d[i];
        }
        let t = if aa > 0.0 { (-bb / aa).clamp(t0, t1) } else { t0 };
        let v = f(t);
        if v < best.1 {
            best = (t, v);
        }
    }
    best
}

/// The deepest point of `a + t·d` inside the box: (t, depth, face axis, face sign), where
/// depth = `minᵢ (hᵢ − |xᵢ|)` is the distance to the nearest face (negative outside).
fn segment_box_deepest(a: DVec3, d: DVec3, h: DVec3) -> (f64, f64, usize, f64) {
    // Line k = 2i + j: depth below face (axis i, sign s_j) = hᵢ − s_j·xᵢ(t) = α + β·t.
    let mut alpha = [0.0; 6];
    let mut beta = [0.0; 6];
    for i in 0..3 {
        for (j, s) in [1.0, -1.0].into_iter().enumerate() {
            alpha[2 * i + j] = h[i] - s * a[i];
            beta[2 * i + j] = -s * d[i];
        }
    }
    let g = |t: f64| {
        let mut m = f64::INFINITY;
        let mut arg = 0;
        for k in 0..6 {
            let v = alpha[k] + beta[k] * t;
            if v < m {
                m = v;
                arg = k;
            }
        }
        (m, arg)
    };
    let mut best = {
        let (m, k) = g(0.0);
        (0.0, m, k)
    };
    let mut consider = |t: f64| {
        let (m, k) = g(t);
        if m > best.1 {
            best = (t, m, k);
        }
    };
    consider(1.0);
    for k in 0..6 {
        for l in k + 1..6 {
            let db = beta[k] - beta[l];
            if db != 0.0 {
                let t = (alpha[l] - alpha[k]) / db;
                if t > 0.0 && t < 1.0 {
                    consider(t);
                }
            }
        }
    }
    let (t, depth, k) = best;
    (t, depth, k / 2, if k % 2 == 0 { 1.0 } else { -1.0 })
}

/// Signed distance between a capsule and an oriented box (exact when separated; when the core
/// enters the box the depth is that of its deepest point plus the radius, escaping through the
/// face nearest to that point).
#[must_use]
pub fn distance_capsule_box(capsule: &Capsule, obb: &Obb) -> Separation {
    let inv = obb.rotation.inverse();
    let a = inv * (capsule.a - obb.center);
    let d = inv * (capsule.b - capsule.a);
    let h = obb.half_extents_m;
    let (t, dist_sq) = segment_box_min_sq(a, d, h);
    let dist = dist_sq.sqrt();
    let (core, on_box, normal, core_distance) = if dist > TOUCH_EPS {
        let p = a + d * t;
        let q = p.clamp(-h, h);
        (p, q, (p - q) / dist, dist)
    } else {
        let (t, depth, axis, sign) = segment_box_deepest(a, d, h);
        let p = a + d * t;
        let mut q = p;
        q[axis] = sign * h[axis];
        let mut n = DVec3::ZERO;
        n[axis] = sign;
        (p, q, n, -depth.max(0.0))
    };
    let world = |p: DVec3| obb.center + obb.rotation * p;
    super::separation_from_core(
        world(core),
        world(on_box),
        obb.rotation * normal,
        core_distance,
        capsule.radius_m,
    )
}

/// Exact squared distance between the segment `a`–`b` and the axis-aligned box `min`–`max`
/// (the broad phase's lower bound for a BVH node).
#[must_use]
pub(crate) fn distance_segment_aabb_sq(a: DVec3, b: DVec3, min: DVec3, max: DVec3) -> f64 {
    let c = (min + max) * 0.5;
    let h = (max - min) * 0.5;
    segment_box_min_sq(a - c, b - a, h).1
}
