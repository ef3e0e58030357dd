//! Joint rotation → servo angles: the inverse of `R(a₁, θ₁) · R(a₂, θ₂) · R(a₃, θ₃)` for unit
//! axes with consecutive ones perpendicular (Davenport angles; Shuster & Markley, "Generalization
//! of Euler angles", J. Astronaut. Sci. 51, 2003). Closed form, allocation-free.

use std::f64::consts::{PI, TAU};

use glam::{DMat3, DQuat, DVec3};

/// Below this sine the middle axis is (nearly) aligned with the first: gimbal lock.
const GIMBAL_EPS: f64 = 1e-9;

/// The angles about `axes` (1–3 unit axes, consecutive ones perpendicular) whose product is
/// closest to `q`, written to `out[..axes.len()]`. Of the two solutions for three axes, the one
/// nearer `hint` (wrap-aware) is taken; in gimbal lock the first angle keeps its hint. Returns
/// the residual: the angle in radians of the rotation the axes cannot make (0 when exact).
pub fn decompose(q: DQuat, axes: &[DVec3], hint: &[f64], out: &mut [f64]) -> f64 {
    match axes.len() {
        0 => rotation_angle(q),
        1 => {
            out[0] = twist_angle(q, axes[0]);
            rotation_angle(q * DQuat::from_axis_angle(axes[0], -out[0]))
        }
        2 => {
            // The two-axis product is a three-axis one with the third angle zero: solve with the
            // completing axis and drop it.
            let third = axes[0].cross(axes[1]).normalize();
            let mut full = [0.0; 3];
            let hint3 = [hint[0], hint[1], 0.0];
            decompose3(q, [axes[0], axes[1], third], &hint3, &mut full);
            out[0] = full[0];
            out[1] = full[1];
            let made = DQuat::from_axis_angle(axes[0], out[0]) * DQuat::from_axis_angle(axes[1], out[1]);
            rotation_angle(made.inverse() * q)
        }
        3 => {
            let mut a = [0.0; 3];
            decompose3(q, [axes[0], axes[1], axes[2]], hint, &mut a);
            out[..3].copy_from_slice(&a);
            let made = DQuat::from_axis_angle(axes[0], a[0])
                * DQuat::from_axis_angle(axes[1], a[1])
                * DQuat::from_axis_angle(axes[2], a[2]);
            rotation_angle(made.inverse() * q)
        }
        n => panic!("a joint has at most 3 servos, not {n}"),
    }
}

/// The rotation angle of `q`, in [0, π].
#[must_use]
pub fn rotation_angle(q: DQuat) -> f64 {
    let q = q.normalize();
    2.0 * q.xyz().length().atan2(q.w.abs())
}

/// The angle of the twist of `q` about `axis` (swing–twist decomposition), in (−π, π].
#[must_use]
pub fn twist_angle(q: DQuat, axis: DVec3) -> f64 {
    wrap(2.0 * q.xyz().dot(axis).atan2(q.w))
}

/// Wraps an angle into (−π, π].
#[must_use]
pub fn wrap(a: f64) -> f64 {
    // Within a turn of the range by one added or subtracted turn, farther by the remainder.
    if a > -PI && a <= PI {
        return a;
    }
    if a > PI && a <= 3.0 * PI {
        return a - TAU;
    }
    if a > -3.0 * PI && a <= -PI {
        return a + TAU;
    }
    let w = a.rem_euclid(TAU);
    if w > PI { w - TAU } else { w }
}

fn decompose3(q: DQuat, n: [DVec3; 3], hint: &[f64], out: &mut [f64; 3]) {
    // Work in the basis e1 = n1, e2 = n2, e3 = n1 × n2, where the first two rotations are about
    // x and y and the third axis is m = (cos λ, 0, sin λ).
    let e3 = n[0].cross(n[1]);
    let basis = DMat3::from_cols(n[0], n[1], e3);
    let m_rot = basis.transpose() * DMat3::from_quat(q) * basis;
    let m = basis.transpose() * n[2];
    let lambda = m.z.atan2(m.x);
    // With w = R_y(θ2)·m = (cos(θ2 − λ), 0, −sin(θ2 − λ)) and v = M·m = R_x(θ1)·w: v_x gives the
    // cosine and |v_yz| the sine's magnitude (atan2 keeps full precision near the poles).
    let v = m_rot * m;
    let d = (v.y * v.y + v.z * v.z).sqrt().atan2(v.x);
    let mut best = [0.0; 3];
    let mut best_cost = f64::INFINITY;
    for theta2 in [lambda + d, lambda - d] {
        let theta2 = wrap(theta2);
        let w = DMat3::from_rotation_y(theta2) * m;
        let wyz = (w.y * w.y + w.z * w.z).sqrt();
        let theta1 =
            if wyz < GIMBAL_EPS { hint[0] } else { (w.y * v.z - w.z * v.y).atan2(w.y * v.y + w.z * v.z) };
        let first_two = DMat3::from_rotation_x(theta1) * DMat3::from_rotation_y(theta2);
        let n3 = first_two.transpose() * m_rot;
        // Any vector perpendicular to m: e2 is, because m has no y component.
        let p = DVec3::Y;
        let np = n3 * p;
        let theta3 = m.dot(p.cross(np)).atan2(p.dot(np));
        let cand = [wrap(theta1), theta2, wrap(theta3)];
        let cost: f64 = cand.iter().zip(hint).map(|(a, h)| wrap(a - h).abs()).sum();
        if cost < best_cost {
            best_cost = cost;
            best = cand;
        }
    }
    *out = best;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_rng::XorShift;

    fn compose(axes: &[DVec3], angles: &[f64]) -> DQuat {
        axes.iter().zip(angles).fold(DQuat::IDENTITY, |q, (&a, &t)| q * DQuat::from_axis_angle(a, t))
    }

    const SETS: [[DVec3; 3]; 5] = [
        // default puppet shoulder: flexion, abduction, rotation
        [DVec3::NEG_X, DVec3::Z, DVec3::NEG_Y],
        // right shoulder
        [DVec3::NEG_X, DVec3::NEG_Z, DVec3::Y],
        // OP3 hip: yaw, roll, pitch
        [DVec3::Y, DVec3::Z, DVec3::NEG_X],
        // proper Euler (first and last the same axis)
        [DVec3::Z, DVec3::X, DVec3::Z],
        // a skewed but valid set: n1 ⊥ n2, n2 ⊥ n3, n1 at 30° from n3
        [DVec3::X, DVec3::Y, DVec3::new(0.866_025_403_784_438_6, 0.0, 0.5)],
    ];

    #[test]
    fn three_axes_recover_the_rotation_and_the_angles() {
        let mut s = XorShift::new(0x1234_5678);
        for axes in SETS {
            for _ in 0..2000 {
                let angles = [
                    (s.unit() - 0.5) * 2.0 * PI,
                    (s.unit() - 0.5) * 1.6 * PI * 0.5,
                    (s.unit() - 0.5) * 2.0 * PI,
                ];
                let q = compose(&axes, &angles);
                let mut out = [0.0; 3];
                let residual = decompose(q, &axes, &angles, &mut out);
                assert!(residual < 1e-9, "{axes:?} {angles:?}: residual {residual}");
                let back = compose(&axes, &out);
                assert!(rotation_angle(back.inverse() * q) < 1e-9);
                // With the true angles as the hint, the same branch comes back.
                for (a, b) in out.iter().zip(&angles) {
                    assert!(wrap(a - b).abs() < 1e-7, "{axes:?}: {out:?} vs {angles:?}");
                }
            }
        }
    }

    #[test]
    fn gimbal_lock_keeps_the_hinted_first_angle() {
        // X-Y-Z with θ2 = 90°: θ1 and θ3 rotate about the same axis.
        let axes = [DVec3::X, DVec3::Y, DVec3::Z];
        let q = compose(&axes, &[0.3, std::f64::consts::FRAC_PI_2, 0.2]);
        let mut out = [0.0; 3];
        let r = decompose(q, &axes, &[0.1, 1.5, 0.0], &mut out);
        assert!(r < 1e-9);
        assert!((out[0] - 0.1).abs() < 1e-12);
        assert!(rotation_angle(compose(&axes, &out).inverse() * q) < 1e-9);
    }

    #[test]
    fn one_and_two_axes() {
        let axis = DVec3::NEG_X;
        let mut out = [0.0; 3];
        let r = decompose(DQuat::from_axis_angle(axis, 1.2), &[axis], &[0.0], &mut out);
        assert!(r < 1e-12 && (out[0] - 1.2).abs() < 1e-12);
        // A rotation about another axis leaves a residual of its full angle.
        let r = decompose(DQuat::from_axis_angle(DVec3::Y, 0.4), &[axis], &[0.0], &mut out);
        assert!(out[0].abs() < 1e-12 && (r - 0.4).abs() < 1e-12);
        // Two axes (an ankle: dorsiflexion then inversion).
        let axes = [DVec3::NEG_X, DVec3::NEG_Z];
        let q = compose(&axes, &[0.35, -0.2]);
        let r = decompose(q, &axes, &[0.0, 0.0], &mut out);
        assert!(r < 1e-9 && (out[0] - 0.35).abs() < 1e-9 && (out[1] + 0.2).abs() < 1e-9);
    }

    #[test]
    fn angle_helpers() {
        assert!((wrap(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap(-PI) - PI).abs() < 1e-12);
        assert!((twist_angle(DQuat::from_axis_angle(DVec3::Z, -2.5), DVec3::Z) + 2.5).abs() < 1e-12);
        assert!((rotation_angle(DQuat::from_axis_angle(DVec3::X, 3.0)) - 3.0).abs() < 1e-12);
        assert!((rotation_angle(-DQuat::from_axis_angle(DVec3::X, 3.0)) - 3.0).abs() < 1e-12);
    }
}
