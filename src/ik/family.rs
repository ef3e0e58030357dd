//! One-parameter families of rotations `q(φ) = a·R(n, φ)·b`: the rotations IK leaves free (the
//! swivel circle of the root, the end joint's rotations under an orientation goal). Any element
//! `p·q(φ)·q'` of such a rotation is a [`Sinusoid`] `c + α cos φ + β sin φ`, which is what makes
//! the limit crossings on the circle closed form (`ik/limit_search.rs`).

use glam::{DMat3, DQuat, DVec3};

use super::angle::Turn;

/// `c + a·cos φ + b·sin φ`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sinusoid {
    pub c: f64,
    pub a: f64,
    pub b: f64,
}

impl Sinusoid {
    #[must_use]
    pub fn at(&self, phi: f64) -> f64 {
        self.c + self.a * phi.cos() + self.b * phi.sin()
    }

    /// The amplitude `√(a² + b²)`.
    #[must_use]
    pub fn amplitude(&self) -> f64 {
        (self.a * self.a + self.b * self.b).sqrt()
    }

    /// The φ where the value is `k`, written to `out`; returns how many (0–2).
    pub fn solve(&self, k: f64, out: &mut [Turn; 2]) -> usize {
        let m2 = self.a * self.a + self.b * self.b;
        if m2 < 1e-28 {
            return 0;
        }
        let r = k - self.c;
        let disc = m2 - r * r;
        if disc < -1e-12 * m2 {
            return 0;
        }
        // (cos φ, sin φ) = (a·r ∓ b·q, b·r ± a·q) / m² with q = √(m² − r²): both vectors have
        // length m²·√(r² + q²)/m = m² when |r| ≤ m, so dividing by m² makes them unit vectors.
        if disc <= 0.0 {
            out[0] = Turn::normalized(self.a * r, self.b * r);
            return 1;
        }
        let q = disc.sqrt();
        let inv = 1.0 / m2;
        out[0] = Turn { c: (self.a * r - self.b * q) * inv, s: (self.b * r + self.a * q) * inv };
        out[1] = Turn { c: (self.a * r + self.b * q) * inv, s: (self.b * r - self.a * q) * inv };
        2
    }

    /// The φ of the maximum and of the minimum.
    #[must_use]
    pub fn extrema(&self) -> [Turn; 2] {
        let t = Turn::normalized(self.a, self.b);
        [t, Turn { c: -t.c, s: -t.s }]
    }
}

/// The rotations `a · R(n, φ) · b`, φ free (as matrices).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Family {
    /// `None` for the identity (the root's swivel circles, `R(n, φ)·b`).
    pub a: Option<DMat3>,
    /// Unit axis.
    pub n: DVec3,
    pub b: DMat3,
}

impl Family {
    /// The rotation matrix at `t`.
    #[must_use]
    pub fn matrix(&self, t: Turn) -> DMat3 {
        let r = rodrigues(self.n, t) * self.b;
        match self.a {
            Some(a) => a * r,
            None => r,
        }
    }

    /// `p · q(φ)·q` as a sinusoid in φ.
    #[must_use]
    pub fn bilinear(&self, p: DVec3, q: DVec3) -> Sinusoid {
        let p = self.a.map_or(p, |a| a.transpose() * p);
        let q = self.b * q;
        let pn = p.dot(self.n);
        let qn = q.dot(self.n);
        Sinusoid { c: pn * qn, a: p.dot(q) - pn * qn, b: p.dot(self.n.cross(q)) }
    }

    /// The φ where the twist of `q(φ)` about `axis` is `angle`.
    pub fn twist_root(&self, axis: DVec3, angle: f64) -> Turn {
        // q(φ) = cos(φ/2)·Q₀ + sin(φ/2)·Q₁; the twist is `angle` where
        // (Q⃗·axis)·cos(angle/2) − Q_w·sin(angle/2) vanishes: φ/2 along (f₁, −f₀), φ its double.
        let a = self.a.map_or(DQuat::IDENTITY, |a| DQuat::from_mat3(&a));
        let b = DQuat::from_mat3(&self.b);
        let q0 = a * b;
        let q1 = a * DQuat::from_xyzw(self.n.x, self.n.y, self.n.z, 0.0) * b;
        let (s, c) = (0.5 * angle).sin_cos();
        let f = |q: DQuat| q.xyz().dot(axis) * c - q.w * s;
        let half = Turn::normalized(f(q1), -f(q0));
        Turn { c: half.c * half.c - half.s * half.s, s: 2.0 * half.c * half.s }
    }
}

/// `R(n, φ)` for unit `n` from `(cos φ, sin φ)`.
fn rodrigues(n: DVec3, t: Turn) -> DMat3 {
    let k = 1.0 - t.c;
    let (x, y, z) = (n.x, n.y, n.z);
    DMat3::from_cols(
        DVec3::new(t.c + k * x * x, k * x * y + t.s * z, k * x * z - t.s * y),
        DVec3::new(k * x * y - t.s * z, t.c + k * y * y, k * y * z + t.s * x),
        DVec3::new(k * x * z + t.s * y, k * y * z - t.s * x, t.c + k * z * z),
    )
}

#[cfg(test)]
pub(super) mod tests {
    use std::f64::consts::TAU;

    use super::*;
    use crate::puppet::decompose::{rotation_angle, twist_angle, wrap};
    use crate::test_rng::XorShift;

    pub fn unit(s: &mut XorShift) -> DVec3 {
        loop {
            let v = DVec3::new(s.unit() * 2.0 - 1.0, s.unit() * 2.0 - 1.0, s.unit() * 2.0 - 1.0);
            if v.length() > 0.1 && v.length() < 1.0 {
                return v.normalize();
            }
        }
    }

    pub fn quat(s: &mut XorShift) -> DQuat {
        DQuat::from_axis_angle(unit(s), s.unit() * TAU)
    }

    /// The family `a · R(n, φ) · b` of quaternions `a`, `b`.
    pub fn of_quats(a: DQuat, n: DVec3, b: DQuat) -> Family {
        Family { a: Some(DMat3::from_quat(a)), n, b: DMat3::from_quat(b) }
    }

    /// The family's rotation at `phi`, as a quaternion.
    fn at(f: &Family, phi: f64) -> DQuat {
        DQuat::from_mat3(&f.matrix(Turn::from_angle(phi))).normalize()
    }

    #[test]
    fn families_sinusoids_and_roots_agree_with_the_rotations() {
        let mut s = XorShift::new(7);
        for _ in 0..200 {
            let (a, n, b) = (quat(&mut s), unit(&mut s), quat(&mut s));
            let f = of_quats(a, n, b);
            let (p, q) = (unit(&mut s), unit(&mut s));
            let sin = f.bilinear(p, q);
            for k in 0..8 {
                let phi = k as f64 * 0.8 - 3.0;
                assert!((sin.at(phi) - p.dot(at(&f, phi) * q)).abs() < 1e-12);
                let direct = DMat3::from_quat(a * DQuat::from_axis_angle(f.n, phi) * b);
                assert!(f.matrix(Turn::from_angle(phi)).abs_diff_eq(direct, 1e-12));
                assert!(rotation_angle(at(&f, phi).inverse() * DQuat::from_mat3(&direct)) < 1e-9);
            }
            let mut r = [Turn::ZERO; 2];
            let target = sin.c + 0.5 * sin.amplitude();
            assert_eq!(sin.solve(target, &mut r), 2);
            for t in r {
                assert!((sin.at(t.angle()) - target).abs() < 1e-12);
            }
            let [hi, lo] = sin.extrema();
            assert!((sin.at(hi.angle()) - (sin.c + sin.amplitude())).abs() < 1e-12);
            assert!((sin.at(lo.angle()) - (sin.c - sin.amplitude())).abs() < 1e-12);
            // Twist roots.
            let axis = unit(&mut s);
            let angle = s.unit() * 2.0 - 1.0;
            let t = f.twist_root(axis, angle);
            assert!(wrap(twist_angle(at(&f, t.angle()), axis) - angle).abs() < 1e-9);
        }
    }
}
