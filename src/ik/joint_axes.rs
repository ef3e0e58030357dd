//! A joint's servos as the solver sees them ([`JointAxes`]): up to three axes with their limits,
//! the rotation they make, and a rotation decomposed back onto them within the limits.
//!
//! For orthogonal axes (`a₃ = ±a₁ × a₂`, or two axes completed by `a₁ × a₂`: every shipped
//! puppet) the servo angles are Tait–Bryan angles in the basis `(a₁, a₂, a₁ × a₂)`, read from
//! seven entries of the rotation matrix in that basis, and whether they fit the limits is tested
//! on those entries without computing the angles ([`JointAxes::fits`]). Other axes (consecutive
//! ones perpendicular) take the Davenport decomposition of [`crate::puppet::decompose`].

use std::f64::consts::{FRAC_PI_2, PI};

use glam::{DMat3, DQuat, DVec3};

use super::angle::{AngleRange, Turn, clamp_wrapped, fit};
use super::family::Family;
use crate::puppet::Puppet;
use crate::puppet::decompose::{decompose, rotation_angle, twist_angle, wrap};
use crate::skeleton::Joint;

/// Below this `cos θ₂` a three-axis joint is in gimbal lock.
const GIMBAL_COS: f64 = 1e-7;

/// A joint's servos: up to three axes (consecutive ones perpendicular), proximal-first, with
/// their limits. Two axes are completed by `a₁ × a₂` for the decomposition, whose third angle is
/// what they cannot make.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointAxes {
    pub count: usize,
    /// Indices into `config.servos`.
    pub servo: [usize; 3],
    pub axes: [DVec3; 3],
    pub lo: [f64; 3],
    pub hi: [f64; 3],
    /// Angle of the third axis from the first, in the plane of `a₁` and `a₁ × a₂`.
    lambda: f64,
    /// `a₃ = ±a₁ × a₂`: the angles are Tait–Bryan angles in the basis `basis`.
    ortho: bool,
    /// `(a₁, a₂, a₁ × a₂)` as the columns of a rotation (servo basis → the joint's parent frame).
    basis: DMat3,
    /// The sign in `a₃ = s₃·(a₁ × a₂)`.
    s3: f64,
    /// Per servo, its limits as directions.
    ranges: [AngleRange; 3],
    /// Per servo and limit, where its angle reaches the limit (`ik/limit_search.rs`).
    pub crossings: [[Crossing; 2]; 3],
}

/// Where a servo's angle reaches a limit, for the rotations `R` of a joint: `p · R·q = k`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Crossing {
    pub p: DVec3,
    pub q: DVec3,
    pub k: f64,
}

/// The entries `Mᵣ꜀` (row r, column c) of a rotation matrix in a joint's servo basis that its
/// Tait–Bryan angles need.
#[derive(Debug, Clone, Copy, PartialEq)]
struct TaitBryanEntries {
    m00: f64,
    m01: f64,
    m02: f64,
    /// `M₁₀` and `M₁₁` are only read in gimbal lock.
    m10: f64,
    m11: f64,
    m12: f64,
    m22: f64,
    /// `√(M₁₂² + M₂₂²)`, |cos θ₂|.
    cb: f64,
}

impl JointAxes {
    #[must_use]
    pub fn new(config: &Puppet, joint: Joint) -> JointAxes {
        let idx = config.joint_servos[joint.index()].as_slice();
        let mut axes = [DVec3::X, DVec3::Y, DVec3::Z];
        let mut servo = [0; 3];
        let mut lo = [0.0; 3];
        let mut hi = [0.0; 3];
        for (k, &i) in idx.iter().enumerate() {
            let s = &config.servos[i];
            servo[k] = i;
            axes[k] = s.axis;
            lo[k] = s.min_rad;
            hi[k] = s.max_rad;
        }
        JointAxes::from_axes(idx.len(), servo, axes, lo, hi)
    }

    /// From axes (the first `count` used) and limits.
    #[must_use]
    pub fn from_axes(
        count: usize,
        servo: [usize; 3],
        mut axes: [DVec3; 3],
        lo: [f64; 3],
        hi: [f64; 3],
    ) -> JointAxes {
        if count == 2 {
            axes[2] = axes[0].cross(axes[1]).normalize();
        }
        let e3 = axes[0].cross(axes[1]);
        let lambda = if count >= 2 { axes[2].dot(e3).atan2(axes[2].dot(axes[0])) } else { FRAC_PI_2 };
        // θ₁ = L ⇒ (R(a₁, L)·a₂) · R·a₃ = 0; θ₂ = L ⇒ a₁ · R·a₃ = (a₁·a₃) cos L + (a₁·(a₂×a₃)) sin L;
        // θ₃ = L ⇒ a₁ · R·(R(a₃, −L)·a₂) = 0.
        let [a1, a2, a3] = axes;
        let crossing = |k: usize, limit: f64| match k {
            0 => Crossing { p: DQuat::from_axis_angle(a1, limit) * a2, q: a3, k: 0.0 },
            1 => Crossing { p: a1, q: a3, k: a1.dot(a3) * limit.cos() + a1.dot(a2.cross(a3)) * limit.sin() },
            _ => Crossing { p: a1, q: DQuat::from_axis_angle(a3, -limit) * a2, k: 0.0 },
        };
        JointAxes {
            count,
            servo,
            axes,
            lo,
            hi,
            lambda,
            ortho: count == 2 || (count == 3 && axes[0].dot(axes[2]).abs() < 1e-12),
            basis: DMat3::from_cols(axes[0], axes[1], e3),
            s3: if axes[2].dot(e3) < 0.0 { -1.0 } else { 1.0 },
            ranges: [0, 1, 2]
                .map(|k| if k < count { AngleRange::new(lo[k], hi[k]) } else { AngleRange::new(-PI, PI) }),
            crossings: [0, 1, 2].map(|k| [crossing(k, lo[k]), crossing(k, hi[k])]),
        }
    }

    /// The rotation the servos make at `angles` (the first `count` are used).
    #[must_use]
    pub fn rotation(&self, angles: &[f64; 3]) -> DQuat {
        (0..self.count).fold(DQuat::IDENTITY, |q, k| q * DQuat::from_axis_angle(self.axes[k], angles[k]))
    }

    /// The basis `(a₁, a₂, a₁ × a₂)` in which orthogonal axes' angles are Tait–Bryan angles, as
    /// the columns of a rotation; `None` for fewer than two or non-orthogonal axes.
    #[must_use]
    pub fn basis(&self) -> Option<DMat3> {
        (self.count >= 2 && self.ortho).then_some(self.basis)
    }

    /// The servo angles making the rotation `m` within the limits, of the decomposition branch
    /// nearest `hint`, written to `out`; `false` (and `out` untouched) when no branch fits.
    /// Two servos make the branch whose missing third angle is the smaller.
    pub fn fit(&self, m: &DMat3, hint: &[f64; 3], out: &mut [f64; 3]) -> bool {
        match self.count {
            0 => true,
            1 => match fit(twist_angle(DQuat::from_mat3(m), self.axes[0]), self.lo[0], self.hi[0]) {
                Some(t) => {
                    out[0] = t;
                    true
                }
                None => false,
            },
            _ => {
                let (branches, usable) = self.branches(m, hint);
                self.pick(&branches, usable, hint, out)
            }
        }
    }

    /// Whether the angle of `t` is within servo `k`'s limits, tested on the turn.
    #[must_use]
    pub fn within(&self, k: usize, t: Turn) -> bool {
        self.ranges[k].contains(t.c, t.s, 1.0)
    }

    /// Whether some branch of `m`'s decomposition fits the limits, as [`JointAxes::fit`] decides;
    /// for orthogonal axes without the angles: each angle's direction is a vector of entries of
    /// `m`, tested against its servo's [`AngleRange`].
    #[must_use]
    pub fn fits(&self, m: &DMat3) -> bool {
        if self.count < 2 || !self.ortho {
            return self.fit(m, &[0.0; 3], &mut [0.0; 3]);
        }
        let e = self.entries(m);
        if e.cb <= GIMBAL_COS {
            return self.fit(m, &[0.0; 3], &mut [0.0; 3]);
        }
        // Branch A: θ₁ along (M₂₂, −M₁₂), θ₂ along (cb, M₀₂), θ₃ along s₃·(M₀₀, −M₀₁); branch B
        // turns θ₁ and θ₃ by π and mirrors θ₂. The vectors' lengths are known: cb, 1 (the third
        // column is a unit vector) and cb (the first row is too, and M₀₂² = 1 − cb²).
        [1.0, -1.0].into_iter().any(|sign: f64| {
            (self.count == 3 || sign * e.m00 >= 0.0)
                && self.ranges[0].contains(sign * e.m22, -sign * e.m12, e.cb)
                && self.ranges[1].contains(sign * e.cb, e.m02, 1.0)
                && (self.count == 2 || self.ranges[2].contains(sign * e.m00, -sign * e.m01 * self.s3, e.cb))
        })
    }

    /// Like [`JointAxes::fit`] but clamping instead of failing: the branch whose clamped angles
    /// make the rotation nearest `m`.
    pub fn clamped(&self, m: &DMat3, hint: &[f64; 3], out: &mut [f64; 3]) {
        let q = DQuat::from_mat3(m);
        match self.count {
            0 => {}
            1 => out[0] = clamp_wrapped(twist_angle(q, self.axes[0]), self.lo[0], self.hi[0]),
            _ => {
                let mut best_err = f64::INFINITY;
                for c in self.clamped_branches(m, hint) {
                    let err = rotation_angle(self.rotation(&c).inverse() * q);
                    if err < best_err {
                        best_err = err;
                        *out = c;
                    }
                }
            }
        }
    }

    /// Both decomposition branches of `m`, each clamped into the limits (the first `count`
    /// angles are meaningful): candidates for the nearest pose within limits.
    #[must_use]
    pub fn clamped_branches(&self, m: &DMat3, hint: &[f64; 3]) -> [[f64; 3]; 2] {
        let mut raw = match self.count {
            0 => [[0.0; 3]; 2],
            1 => [[twist_angle(DQuat::from_mat3(m), self.axes[0]), 0.0, 0.0]; 2],
            _ => self.branches(m, hint).0,
        };
        for b in &mut raw {
            for (k, x) in b.iter_mut().enumerate().take(self.count) {
                *x = clamp_wrapped(*x, self.lo[k], self.hi[k]);
            }
        }
        raw
    }

    /// The φ where the rotation of `family` is made by the two servos exactly (the completing
    /// third angle is 0 or π, i.e. 0 in one branch). Only for two-servo joints.
    pub fn exact_roots(&self, family: &Family, out: &mut [Turn; 2]) -> usize {
        debug_assert_eq!(self.count, 2);
        family.bilinear(self.axes[0], self.axes[1]).solve(0.0, out)
    }

    /// The entries of `m` (parent frame) the Tait–Bryan angles need, in the servo basis.
    fn entries(&self, m: &DMat3) -> TaitBryanEntries {
        let m = self.basis.transpose() * *m * self.basis;
        let (x, y, z) = (m.x_axis, m.y_axis, m.z_axis);
        let (m12, m22) = (z.y, z.z);
        TaitBryanEntries {
            m00: x.x,
            m01: y.x,
            m02: z.x,
            m10: x.y,
            m11: y.y,
            m12,
            m22,
            cb: (m12 * m12 + m22 * m22).sqrt(),
        }
    }

    /// Both decomposition branches of `m` (two or three axes), and which of them the servos can
    /// use (two servos: the one whose missing third angle is within ±90°; both in gimbal lock).
    /// Orthogonal axes: the Tait–Bryan angles A and B = (θ₁ + π, π − θ₂, θ₃ + π), in gimbal lock
    /// with θ₁ kept at its hint. Others: the Davenport angles nearest `hint` and
    /// (θ₁ + π, 2λ − θ₂, θ₃ + π).
    fn branches(&self, m: &DMat3, hint: &[f64; 3]) -> ([[f64; 3]; 2], [bool; 2]) {
        if !self.ortho {
            let h = [hint[0], hint[1], if self.count == 3 { hint[2] } else { 0.0 }];
            let mut a = [0.0; 3];
            decompose(DQuat::from_mat3(m), &self.axes, &h, &mut a);
            let b = [a[0] + PI, 2.0 * self.lambda - a[1], a[2] + PI];
            let usable = |x: &[f64; 3]| self.count == 3 || wrap(x[2]).abs() <= FRAC_PI_2 + 1e-12;
            return ([a, b], [usable(&a), usable(&b)]);
        }
        let TaitBryanEntries { m00, m01, m02, m10, m11, m12, m22, cb } = self.entries(m);
        let b = m02.atan2(cb);
        let locked = cb <= GIMBAL_COS;
        let (a, c) = if locked {
            // θ₁ and θ₃ turn about one axis.
            let a = hint[0];
            (a, m10.atan2(m11) - m02.signum() * a)
        } else if self.count == 3 {
            ((-m12).atan2(m22), (-m01).atan2(m00))
        } else {
            ((-m12).atan2(m22), 0.0)
        };
        // For two servos cos θ₃ ≥ 0 on the branch they use, i.e. M₀₀ ≥ 0 on branch A.
        let usable = if self.count == 3 || locked { [true; 2] } else { [m00 >= 0.0, m00 <= 0.0] };
        ([[a, b, self.s3 * c], [a + PI, PI - b, self.s3 * (c + PI)]], usable)
    }

    /// Of the `usable` branches, the one within limits nearest `hint` (shifted into the limits by
    /// whole turns), into `out`; `false` when none is within them.
    fn pick(&self, branches: &[[f64; 3]; 2], usable: [bool; 2], hint: &[f64; 3], out: &mut [f64; 3]) -> bool {
        let fitted = |k: usize| -> Option<[f64; 3]> {
            if !usable[k] {
                return None;
            }
            let mut f = [0.0; 3];
            for (j, x) in f.iter_mut().enumerate().take(self.count) {
                *x = fit(branches[k][j], self.lo[j], self.hi[j])?;
            }
            Some(f)
        };
        let chosen = match (fitted(0), fitted(1)) {
            (Some(a), Some(b)) => {
                let nearer_b = hint_cost(&b, hint, self.count) < hint_cost(&a, hint, self.count);
                Some(if nearer_b { b } else { a })
            }
            (a, b) => a.or(b),
        };
        chosen.map(|f| *out = f).is_some()
    }
}

/// Σ |wrap(θₖ − hintₖ)| over the first `count` angles.
#[must_use]
pub fn hint_cost(angles: &[f64; 3], hint: &[f64; 3], count: usize) -> f64 {
    (0..count).map(|k| wrap(angles[k] - hint[k]).abs()).sum()
}

#[cfg(test)]
mod tests {
    use std::f64::consts::TAU;

    use super::*;
    use crate::test_rng::XorShift;

    #[test]
    fn decompositions_make_the_rotation_and_fits_agrees_with_fit() {
        // Orthogonal sets (Tait–Bryan angles), a proper-Euler set (λ = 0) and a skewed one
        // (λ = 60°), three and two axes.
        let sets = [
            [DVec3::NEG_X, DVec3::Z, DVec3::NEG_Y],
            [DVec3::Y, DVec3::Z, DVec3::NEG_X],
            [DVec3::NEG_X, DVec3::NEG_Z, DVec3::Y],
            [DVec3::Z, DVec3::X, DVec3::Z],
            [DVec3::X, DVec3::Y, DVec3::new(0.5, 0.0, -(0.75f64).sqrt())],
        ];
        let mut s = XorShift::new(11);
        for axes in sets {
            for count in [3, 2] {
                let j = JointAxes::from_axes(count, [0; 3], axes, [-PI; 3], [PI; 3]);
                let narrow = JointAxes::from_axes(count, [0; 3], axes, [-1.0, -0.5, -2.0], [1.5, 1.2, 0.3]);
                for _ in 0..300 {
                    let mut angles = [0.0; 3];
                    for a in angles.iter_mut().take(count) {
                        *a = s.unit() * TAU - PI;
                    }
                    let q = j.rotation(&angles);
                    let m = DMat3::from_quat(q);
                    let mut out = [0.0; 3];
                    assert!(j.fit(&m, &angles, &mut out));
                    let made = j.rotation(&out);
                    assert!(rotation_angle(made.inverse() * q) < 1e-9, "{axes:?} {count}: {out:?}");
                    if count == 3 {
                        for b in j.branches(&m, &[0.0; 3]).0 {
                            assert!(rotation_angle(j.rotation(&b).inverse() * q) < 1e-9);
                        }
                    }
                    // Clamping a rotation the servos can make changes nothing.
                    let mut c = [0.0; 3];
                    j.clamped(&m, &angles, &mut c);
                    assert!(rotation_angle(j.rotation(&c).inverse() * q) < 1e-9, "{axes:?} {count}: {c:?}");
                    let mut o = [0.0; 3];
                    assert_eq!(narrow.fits(&m), narrow.fit(&m, &[0.0; 3], &mut o), "{axes:?} {count}");
                }
            }
        }
    }
}
