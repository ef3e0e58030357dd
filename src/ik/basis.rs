//! The root's swivel family entry by entry, in its servos' own basis: the closed form behind the
//! common solve.
//!
//! With orthogonal root axes `a₁ ⟂ a₂` the servo angles are Tait–Bryan angles in the basis
//! `B = (a₁, a₂, a₁ × a₂)`. The root rotations reaching the goal are `R(ĝ, φ)·G·Rᵀ` with
//! `G = (ĝ, u, ĝ × u)` and `R = (v̂, w, v̂ × w)` (`LimbSolver::root_family`), and
//! `R(ĝ, φ)·G = (ĝ, u cos φ + x sin φ, x cos φ − u sin φ)` for `x = ĝ × u`. With every vector
//! written in `B`, the entry `Mᵣ꜀` of the rotation in the servo basis is
//!
//! `ĝᵣ v̂꜀ + (uᵣ w꜀ + xᵣ n꜀) cos φ + (xᵣ w꜀ − uᵣ n꜀) sin φ`, `n = v̂ × w`:
//!
//! a sinusoid whose coefficients take two products each. The angles need seven entries, so one
//! swivel costs a few dozen multiplications besides the angles' `atan2`s, where the matrix route
//! takes a Rodrigues matrix, a 3×3 product and a change of basis (two more products).

use glam::{DMat3, DVec3};

use super::limits::{Entries, Sinusoid, Turn};

/// The limb's rest geometry in its root's servo basis, so the common solves never leave it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct RootBasis {
    /// `B` (servo basis → parent frame) and `Bᵀ`.
    pub b: DMat3,
    pub t: DMat3,
    /// `d₁`, `d₂`, `a × d₂` and the middle servo's axis `a`, in the basis; `a · d₂`; the bend
    /// sign σ (`LimbSolver`).
    d1: DVec3,
    d2: DVec3,
    cross: DVec3,
    axis: DVec3,
    along: f64,
    sigma: f64,
    /// `a · v`, the same for every middle angle (a rotation about `a` keeps `a · d₂`).
    axial: f64,
    /// `v` for the middle angle θ₀ ± δ (θ₀ the law of cosines' peak) as `k₀ + k_r·cos δ ±
    /// k_q·sin δ`: the middle angle's cosine and sine go straight in, one step fewer on the
    /// solve's longest chain than through the angle's turn.
    k0: DVec3,
    kr: DVec3,
    kq: DVec3,
}

impl RootBasis {
    /// `peak` is the turn θ₀ about which the middle angle's two roots lie (`LimbSolver`).
    pub fn new(b: DMat3, d1: DVec3, d2: DVec3, axis: DVec3, sigma: f64, peak: Turn) -> RootBasis {
        let t = b.transpose();
        let along = axis.dot(d2);
        // v = (d₁ + a·(a·d₂)) + (d₂ − a·(a·d₂)) cos θ + (a × d₂) sin θ, and θ = θ₀ ± δ.
        let (k0, k1, k2) = (t * (d1 + axis * along), t * (d2 - axis * along), t * axis.cross(d2));
        RootBasis {
            b,
            t,
            d1: t * d1,
            d2: t * d2,
            cross: t * axis.cross(d2),
            axis: t * axis,
            along,
            sigma,
            axial: axis.dot(d1 + d2),
            k0,
            kr: k1 * peak.c + k2 * peak.s,
            kq: k2 * peak.c - k1 * peak.s,
        }
    }

    /// [`RootBasis::v`] for the middle angle θ₀ ± δ with `r = cos δ` and `q = ±sin δ`.
    pub fn v_at(&self, r: f64, q: f64) -> DVec3 {
        self.k0 + self.kr * r + self.kq * q
    }

    /// The rest root→end vector `d₁ + R(a, θ)·d₂` for the middle angle's turn `m`.
    pub fn v(&self, m: Turn) -> DVec3 {
        self.d1 + self.d2 * m.c + self.cross * m.s + self.axis * (self.along * (1.0 - m.c))
    }

    /// The unit bend direction `σ·(a × v)` for `v` of squared length `v_sq`:
    /// `|a × v|² = |v|² − (a · v)²`, known before `v` is.
    pub fn bend_of(&self, v: DVec3, v_sq: f64) -> DVec3 {
        self.axis.cross(v) * (self.sigma / (v_sq - self.axial * self.axial).sqrt())
    }
}

/// The rotations `R(ĝ, φ)·R₀` of one middle angle, in the servo basis.
#[derive(Debug, Clone, Copy)]
pub(super) struct BasisFamily {
    /// ĝ, u and x = ĝ × u: the goal frame at φ = 0.
    g: DVec3,
    u: DVec3,
    x: DVec3,
    /// v̂, w and n = v̂ × w: the rest frame of the limb (root→end direction, bend direction).
    v: DVec3,
    w: DVec3,
    n: DVec3,
}

impl BasisFamily {
    /// From the unit root→end direction `g` with its swivel reference `u`, and the unit rest
    /// root→end vector `v` with its unit bend direction `w`, all in the servo basis.
    pub fn new(g: DVec3, u: DVec3, v: DVec3, w: DVec3) -> BasisFamily {
        // B is a rotation, so cross products carry over.
        BasisFamily { g, u, x: g.cross(u), v, w, n: v.cross(w) }
    }

    /// `Mᵣ꜀` as a sinusoid in φ.
    pub fn sinusoid(&self, r: usize, c: usize) -> Sinusoid {
        Sinusoid {
            c: self.g[r] * self.v[c],
            a: self.u[r] * self.w[c] + self.x[r] * self.n[c],
            b: self.x[r] * self.w[c] - self.u[r] * self.n[c],
        }
    }

    /// The entries the angles need at swivel `t`.
    pub fn entries(&self, t: Turn) -> Entries {
        let u = self.u * t.c + self.x * t.s;
        let x = self.x * t.c - self.u * t.s;
        let m = |r: usize, c: usize| self.g[r] * self.v[c] + u[r] * self.w[c] + x[r] * self.n[c];
        Entries::new([m(0, 0), m(0, 1), m(0, 2), m(1, 0), m(1, 1), m(1, 2), m(2, 2)])
    }
}

#[cfg(test)]
mod tests {
    use glam::DQuat;

    use super::super::limits::Family;
    use super::*;

    #[test]
    fn entries_and_sinusoids_are_the_family_matrix_in_the_servo_basis() {
        let basis = DMat3::from_quat(DQuat::from_euler(glam::EulerRot::YXZ, 0.3, -1.1, 0.7));
        let dir = DVec3::new(0.2, -0.9, 0.4).normalize();
        let u = (DVec3::Z - DVec3::Z.dot(dir) * dir).normalize();
        let v_hat = DVec3::new(-0.1, -1.0, 0.05).normalize();
        let bend = (DVec3::Z - DVec3::Z.dot(v_hat) * v_hat).normalize();
        let rest = DMat3::from_cols(v_hat, bend, v_hat.cross(bend));
        let goal = DMat3::from_cols(dir, u, dir.cross(u));
        let family = Family::new(DMat3::IDENTITY, dir, goal * rest.transpose());
        let t = basis.transpose();
        let fast = BasisFamily::new(t * dir, t * u, t * v_hat, t * bend);
        for k in 0..32 {
            let t = Turn::from_angle(-3.1 + 0.2 * f64::from(k));
            let m = basis.transpose() * family.matrix(t) * basis;
            let want = Entries::of(&m);
            let got = fast.entries(t);
            for (a, b) in [
                (got.m00, want.m00),
                (got.m01, want.m01),
                (got.m02, want.m02),
                (got.m10, want.m10),
                (got.m11, want.m11),
                (got.m12, want.m12),
                (got.m22, want.m22),
            ] {
                assert!((a - b).abs() < 1e-14, "{a} vs {b}");
            }
            for r in 0..3 {
                for c in 0..3 {
                    let s = fast.sinusoid(r, c);
                    let at = s.c + s.a * t.c + s.b * t.s;
                    assert!((at - m.col(c)[r]).abs() < 1e-14, "M{r}{c}");
                }
            }
            // The family maps v̂ to ĝ at every swivel.
            assert!((family.matrix(t) * v_hat - dir).length() < 1e-14);
        }
    }

    #[test]
    fn rest_vectors_from_the_middle_angles_cosine_and_sine_are_the_turns() {
        let basis = DMat3::from_quat(DQuat::from_euler(glam::EulerRot::YXZ, -0.4, 0.9, 0.2));
        let (d1, d2) = (DVec3::new(0.01, -0.28, 0.02), DVec3::new(-0.02, -0.25, 0.03));
        let axis = DVec3::new(0.1, 0.05, 1.0).normalize();
        let peak = Turn::from_angle(-0.134);
        let rb = RootBasis::new(basis, d1, d2, axis, 1.0, peak);
        for k in 0..64 {
            let delta = f64::from(k) * 0.05;
            let (r, q) = (delta.cos(), delta.sin());
            for (theta, q) in [(peak.angle() + delta, q), (peak.angle() - delta, -q)] {
                let want = rb.v(Turn::from_angle(theta));
                assert!((rb.v_at(r, q) - want).length() < 1e-15, "δ {delta}: {} vs {want}", rb.v_at(r, q));
                let rest = basis.transpose() * (d1 + DQuat::from_axis_angle(axis, theta) * d2);
                assert!((want - rest).length() < 1e-15);
            }
        }
    }
}
