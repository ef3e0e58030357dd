//! Servo limits as intervals of the swivel angle (Tolani, Goswami & Badler 2000, §3.4–3.5).
//!
//! The rotations IK leaves free form a one-parameter family `q(φ) = a·R(n, φ)·b`. Any element
//! `p·q(φ)·q'` of such a rotation is a sinusoid `c + α cos φ + β sin φ`, and every Davenport angle
//! of a joint (consecutive axes perpendicular) reaches a value `L` only where one such sinusoid
//! takes a fixed value:
//!
//! - θ₁ = L ⇒ `(R(a₁, L)·a₂) · q(φ)·a₃ = 0` (since `R₂·a₃ ⟂ a₂`);
//! - θ₂ = L ⇒ `a₁ · q(φ)·a₃ = (a₁·a₃) cos L + (a₁·(a₂×a₃)) sin L`;
//! - θ₃ = L ⇒ `a₁ · q(φ)·(R(a₃, −L)·a₂) = 0`;
//! - a single axis: the twist `θ = 2 atan2(q⃗·a, q_w)` is `L` where a sinusoid in φ/2 vanishes.
//!
//! Each gives at most two φ (a superset of the true boundaries: the other Euler branch's
//! crossings come too). Sorted, they cut the circle into arcs on which feasibility cannot change,
//! so testing each arc's midpoint gives the feasible set exactly — the equivalent of IKAN's
//! analytic intervals, with the branch bookkeeping left to the midpoint test.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

use glam::{DQuat, DVec3};

use crate::config::Config;
use crate::servo::decompose::{decompose, rotation_angle, twist_angle, wrap};
use crate::skeleton::Joint;

/// Angles this far outside a limit count as on it (boundary roots are exact to ~1e-12).
pub const LIMIT_TOLERANCE_RAD: f64 = 1e-9;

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
        self.a.hypot(self.b)
    }

    /// The φ in [0, 2π) where the value is `k`, written to `out`; returns how many (0–2).
    pub fn solve(&self, k: f64, out: &mut [f64; 2]) -> usize {
        let m = self.amplitude();
        if m < 1e-14 {
            return 0;
        }
        let r = (k - self.c) / m;
        if r.abs() > 1.0 + 1e-12 {
            return 0;
        }
        let phase = self.b.atan2(self.a);
        let delta = r.clamp(-1.0, 1.0).acos();
        out[0] = (phase + delta).rem_euclid(TAU);
        out[1] = (phase - delta).rem_euclid(TAU);
        if delta == 0.0 { 1 } else { 2 }
    }

    /// The φ of the maximum and of the minimum.
    #[must_use]
    pub fn extrema(&self) -> [f64; 2] {
        let phase = self.b.atan2(self.a);
        [phase.rem_euclid(TAU), (phase + PI).rem_euclid(TAU)]
    }
}

/// The rotations `a · R(n, φ) · b`, φ free.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Family {
    pub a: DQuat,
    /// Unit axis.
    pub n: DVec3,
    pub b: DQuat,
}

impl Family {
    #[must_use]
    pub fn at(&self, phi: f64) -> DQuat {
        self.a * DQuat::from_axis_angle(self.n, phi) * self.b
    }

    /// `p · q(φ)·q` as a sinusoid in φ.
    #[must_use]
    pub fn bilinear(&self, p: DVec3, q: DVec3) -> Sinusoid {
        let p = self.a.inverse() * p;
        let q = self.b * q;
        let pn = p.dot(self.n);
        let qn = q.dot(self.n);
        Sinusoid { c: pn * qn, a: p.dot(q) - pn * qn, b: p.dot(self.n.cross(q)) }
    }

    /// The φ in [0, 2π) where the twist of `q(φ)` about `axis` is `angle`.
    fn twist_root(&self, axis: DVec3, angle: f64) -> f64 {
        // q(φ) = cos(φ/2)·Q₀ + sin(φ/2)·Q₁; the twist is `angle` where
        // (Q⃗·axis)·cos(angle/2) − Q_w·sin(angle/2) vanishes.
        let q0 = self.a * self.b;
        let q1 = self.a * DQuat::from_xyzw(self.n.x, self.n.y, self.n.z, 0.0) * self.b;
        let (s, c) = (0.5 * angle).sin_cos();
        let f = |q: DQuat| q.xyz().dot(axis) * c - q.w * s;
        (2.0 * (-f(q0)).atan2(f(q1))).rem_euclid(TAU)
    }
}

/// Shifts `theta` by whole turns into `[lo, hi]`, accepting [`LIMIT_TOLERANCE_RAD`] outside and
/// clamping that part; `None` when no turn of it fits.
#[must_use]
pub fn fit(theta: f64, lo: f64, hi: f64) -> Option<f64> {
    let t = theta + ((lo - theta) / TAU).ceil() * TAU; // lo <= t < lo + 2π
    if t <= hi + LIMIT_TOLERANCE_RAD {
        return Some(t.min(hi));
    }
    let below = t - TAU;
    (below >= lo - LIMIT_TOLERANCE_RAD).then_some(below.max(lo))
}

/// The turn of `theta` nearest `[lo, hi]`, clamped into it.
#[must_use]
pub fn clamp_wrapped(theta: f64, lo: f64, hi: f64) -> f64 {
    if let Some(t) = fit(theta, lo, hi) {
        return t;
    }
    let t = theta + ((lo - theta) / TAU).ceil() * TAU; // hi < t < lo + 2π
    if t - hi <= lo + TAU - t { hi } else { lo }
}

/// A joint's servos: up to three axes (consecutive ones perpendicular), proximal-first, with
/// their limits. Two axes are completed by `a₁ × a₂` for the decomposition, whose third angle is
/// what they cannot make.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointAxes {
    pub count: usize,
    /// Indices into `config.servos`.
    pub servo: [usize; 3],
    pub axes: [DVec3; 3],
    /// Angle of the third axis from the first, in the plane of `a₁` and `a₁ × a₂`.
    lambda: f64,
    pub lo: [f64; 3],
    pub hi: [f64; 3],
}

impl JointAxes {
    #[must_use]
    pub fn new(config: &Config, joint: Joint) -> JointAxes {
        let idx = config.joint_servos[joint.index()].as_slice();
        let mut j = JointAxes {
            count: idx.len(),
            servo: [0; 3],
            axes: [DVec3::X, DVec3::Y, DVec3::Z],
            lambda: FRAC_PI_2,
            lo: [0.0; 3],
            hi: [0.0; 3],
        };
        for (k, &i) in idx.iter().enumerate() {
            let s = &config.servos[i];
            j.servo[k] = i;
            j.axes[k] = s.axis;
            j.lo[k] = s.min_rad;
            j.hi[k] = s.max_rad;
        }
        if j.count == 2 {
            j.axes[2] = j.axes[0].cross(j.axes[1]).normalize();
        }
        if j.count >= 2 {
            let e3 = j.axes[0].cross(j.axes[1]);
            j.lambda = j.axes[2].dot(e3).atan2(j.axes[2].dot(j.axes[0]));
        }
        j
    }

    /// The rotation the servos make at `angles` (the first `count` are used).
    #[must_use]
    pub fn rotation(&self, angles: &[f64; 3]) -> DQuat {
        (0..self.count).fold(DQuat::IDENTITY, |q, k| q * DQuat::from_axis_angle(self.axes[k], angles[k]))
    }

    /// The servo angles making `q` within the limits, of the decomposition branch nearest `hint`,
    /// written to `out`; returns the residual rotation angle the servos cannot make, or `None`
    /// when no branch fits the limits.
    pub fn fit(&self, q: DQuat, hint: &[f64; 3], out: &mut [f64; 3]) -> Option<f64> {
        match self.count {
            0 => Some(rotation_angle(q)),
            1 => {
                let t = fit(twist_angle(q, self.axes[0]), self.lo[0], self.hi[0])?;
                out[0] = t;
                Some(rotation_angle(q * DQuat::from_axis_angle(self.axes[0], -t)))
            }
            _ => {
                let branches = self.branches(q, hint);
                let mut best = None;
                let mut best_cost = f64::INFINITY;
                for b in &branches {
                    // Two axes: only the branch whose dropped third angle is the smaller one
                    // approximates q; the other is off by more than a right angle.
                    if self.count == 2 && b[2].abs() > FRAC_PI_2 + 1e-12 {
                        continue;
                    }
                    let mut fitted = [0.0; 3];
                    let mut ok = true;
                    for k in 0..self.count {
                        match fit(b[k], self.lo[k], self.hi[k]) {
                            Some(t) => fitted[k] = t,
                            None => ok = false,
                        }
                    }
                    if !ok {
                        continue;
                    }
                    let cost = hint_cost(&fitted, hint, self.count);
                    if cost < best_cost {
                        best_cost = cost;
                        best = Some((fitted, b[2]));
                    }
                }
                let (fitted, third) = best?;
                *out = fitted;
                Some(if self.count == 2 { third.abs() } else { 0.0 })
            }
        }
    }

    /// Like [`JointAxes::fit`] but clamping instead of failing: the branch whose clamped angles
    /// make the rotation nearest `q`.
    pub fn clamped(&self, q: DQuat, hint: &[f64; 3], out: &mut [f64; 3]) {
        match self.count {
            0 => {}
            1 => out[0] = clamp_wrapped(twist_angle(q, self.axes[0]), self.lo[0], self.hi[0]),
            _ => {
                let mut best_err = f64::INFINITY;
                for b in &self.branches(q, hint) {
                    let mut c = [0.0; 3];
                    for k in 0..self.count {
                        c[k] = clamp_wrapped(b[k], self.lo[k], self.hi[k]);
                    }
                    let err = rotation_angle(self.rotation(&c).inverse() * q);
                    if err < best_err {
                        best_err = err;
                        *out = c;
                    }
                }
            }
        }
    }

    /// Both Davenport branches of `q` (two or three axes): `(θ₁, θ₂, θ₃)` nearest `hint` and
    /// `(θ₁ + π, 2λ − θ₂, θ₃ + π)`.
    fn branches(&self, q: DQuat, hint: &[f64; 3]) -> [[f64; 3]; 2] {
        let h = [hint[0], hint[1], if self.count == 3 { hint[2] } else { 0.0 }];
        let mut a = [0.0; 3];
        decompose(q, &self.axes, &h, &mut a);
        let b = [wrap(a[0] + PI), wrap(2.0 * self.lambda - a[1]), wrap(a[2] + PI)];
        [a, b]
    }

    /// Appends the φ where any of this joint's servo angles, for the rotations `family`, may
    /// reach a limit or change Euler branch.
    pub fn boundaries(&self, family: &Family, out: &mut Boundaries) {
        let [a1, a2, a3] = self.axes;
        let mut roots = [0.0; 2];
        if self.count == 1 {
            for limit in [self.lo[0], self.hi[0]] {
                if self.hi[0] - self.lo[0] < TAU {
                    out.push(family.twist_root(a1, limit));
                }
            }
            return;
        }
        if self.count == 0 {
            return;
        }
        let tilt = family.bilinear(a1, a3);
        for k in 0..self.count {
            if self.hi[k] - self.lo[k] >= TAU {
                continue;
            }
            for limit in [self.lo[k], self.hi[k]] {
                let n = match k {
                    0 => family.bilinear(DQuat::from_axis_angle(a1, limit) * a2, a3).solve(0.0, &mut roots),
                    1 => {
                        tilt.solve(a1.dot(a3) * limit.cos() + a1.dot(a2.cross(a3)) * limit.sin(), &mut roots)
                    }
                    _ => family.bilinear(a1, DQuat::from_axis_angle(a3, -limit) * a2).solve(0.0, &mut roots),
                };
                out.extend(&roots[..n]);
            }
        }
        // Gimbal lock (θ₁ and θ₃ jump) sits at the extrema of a₁·q·a₃.
        out.extend(&tilt.extrema());
        if self.count == 2 {
            // The dropped third angle passing ±90° switches the branch that is used.
            for t in [FRAC_PI_2, -FRAC_PI_2] {
                let n = family.bilinear(a1, DQuat::from_axis_angle(a3, -t) * a2).solve(0.0, &mut roots);
                out.extend(&roots[..n]);
            }
        }
    }

    /// The φ where the rotation of `family` is made by the two servos exactly (the completing
    /// third angle is 0 or π, i.e. 0 in one branch). Only for two-servo joints.
    pub fn exact_roots(&self, family: &Family, out: &mut [f64; 2]) -> usize {
        debug_assert_eq!(self.count, 2);
        family.bilinear(self.axes[0], self.axes[1]).solve(0.0, out)
    }
}

/// Σ |wrap(θₖ − hintₖ)| over the first `count` angles.
#[must_use]
pub fn hint_cost(angles: &[f64; 3], hint: &[f64; 3], count: usize) -> f64 {
    (0..count).map(|k| wrap(angles[k] - hint[k]).abs()).sum()
}

/// Candidate boundary angles on the swivel circle, fixed capacity (no allocation).
#[derive(Debug, Clone, Copy)]
pub struct Boundaries {
    len: usize,
    phi: [f64; 64],
}

impl Default for Boundaries {
    fn default() -> Self {
        Boundaries { len: 0, phi: [0.0; 64] }
    }
}

impl Boundaries {
    pub fn push(&mut self, phi: f64) {
        if self.len < self.phi.len() && phi.is_finite() {
            self.phi[self.len] = phi.rem_euclid(TAU);
            self.len += 1;
        }
    }

    pub fn extend(&mut self, phis: &[f64]) {
        for &p in phis {
            self.push(p);
        }
    }

    #[must_use]
    pub fn as_slice(&self) -> &[f64] {
        &self.phi[..self.len]
    }

    fn sort(&mut self) {
        self.phi[..self.len].sort_unstable_by(f64::total_cmp);
    }
}

/// One joint whose servos must stay within limits for the rotations of a family.
#[derive(Debug, Clone, Copy)]
pub struct Constraint<'a> {
    pub family: Family,
    pub axes: &'a JointAxes,
    pub hint: [f64; 3],
}

impl Constraint<'_> {
    fn fits(&self, phi: f64) -> bool {
        let mut out = [0.0; 3];
        self.axes.fit(self.family.at(phi), &self.hint, &mut out).is_some()
    }
}

/// True when every constrained joint can make its rotation at `phi` within limits.
#[must_use]
pub fn feasible(phi: f64, constraints: &[Constraint<'_>]) -> bool {
    constraints.iter().all(|c| c.fits(phi))
}

/// The feasible φ nearest `want` on the circle (`want` itself when feasible), or `None` when no
/// φ keeps every constrained servo within its limits.
#[must_use]
pub fn nearest_feasible(want: f64, constraints: &[Constraint<'_>]) -> Option<f64> {
    if feasible(want, constraints) {
        return Some(want);
    }
    let mut cuts = Boundaries::default();
    for c in constraints {
        c.axes.boundaries(&c.family, &mut cuts);
    }
    cuts.sort();
    let cuts = cuts.as_slice();
    let mut best: Option<f64> = None;
    let mut best_dist = f64::INFINITY;
    for (i, &lo) in cuts.iter().enumerate() {
        let hi = cuts.get(i + 1).copied().unwrap_or(cuts[0] + TAU);
        if hi - lo < 1e-12 {
            continue;
        }
        let mid = 0.5 * (lo + hi);
        if !feasible(mid, constraints) {
            continue;
        }
        for (end, inward) in [(lo, 1.0), (hi, -1.0)] {
            let dist = wrap(end - want).abs();
            if dist >= best_dist {
                continue;
            }
            // The arc is feasible inside; its ends are limit crossings, feasible up to rounding.
            // Step inward a hair if the rounding fell the wrong way.
            let nudge = (1e-9f64).min(0.25 * (hi - lo));
            let at = if feasible(end, constraints) {
                end
            } else if feasible(end + inward * nudge, constraints) {
                end + inward * nudge
            } else {
                mid
            };
            best_dist = wrap(at - want).abs();
            best = Some(wrap(at));
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    fn xorshift(s: &mut u64) -> f64 {
        *s ^= *s << 13;
        *s ^= *s >> 7;
        *s ^= *s << 17;
        (*s >> 11) as f64 / (1u64 << 53) as f64
    }

    fn unit(s: &mut u64) -> DVec3 {
        loop {
            let v = DVec3::new(xorshift(s) * 2.0 - 1.0, xorshift(s) * 2.0 - 1.0, xorshift(s) * 2.0 - 1.0);
            if v.length() > 0.1 && v.length() < 1.0 {
                return v.normalize();
            }
        }
    }

    fn quat(s: &mut u64) -> DQuat {
        DQuat::from_axis_angle(unit(s), xorshift(s) * TAU)
    }

    #[test]
    fn bilinear_matches_the_rotation() {
        let mut s = 7u64;
        for _ in 0..200 {
            let f = Family { a: quat(&mut s), n: unit(&mut s), b: quat(&mut s) };
            let (p, q) = (unit(&mut s), unit(&mut s));
            let sin = f.bilinear(p, q);
            for k in 0..8 {
                let phi = k as f64 * 0.8 - 3.0;
                assert!((sin.at(phi) - p.dot(f.at(phi) * q)).abs() < 1e-12);
            }
            // Roots are roots.
            let mut r = [0.0; 2];
            let target = sin.c + 0.5 * sin.amplitude();
            let n = sin.solve(target, &mut r);
            assert_eq!(n, 2);
            for &phi in &r[..n] {
                assert!((sin.at(phi) - target).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn the_other_branch_makes_the_same_rotation() {
        // Orthogonal sets, a proper-Euler set (λ = 0) and a skewed one (λ = 60°).
        let sets = [
            [DVec3::NEG_X, DVec3::Z, DVec3::NEG_Y],
            [DVec3::Y, DVec3::Z, DVec3::NEG_X],
            [DVec3::Z, DVec3::X, DVec3::Z],
            [DVec3::X, DVec3::Y, DVec3::new(0.5, 0.0, -(0.75f64).sqrt())],
        ];
        let mut s = 11u64;
        for axes in sets {
            let j = JointAxes {
                count: 3,
                servo: [0; 3],
                axes,
                lambda: axes[2].dot(axes[0].cross(axes[1])).atan2(axes[2].dot(axes[0])),
                lo: [-PI; 3],
                hi: [PI; 3],
            };
            for _ in 0..300 {
                let q = quat(&mut s);
                for b in j.branches(q, &[0.0; 3]) {
                    let made = j.rotation(&b);
                    assert!(rotation_angle(made.inverse() * q) < 1e-9, "{axes:?} {b:?}");
                }
            }
        }
    }

    #[test]
    fn twist_root_is_where_the_twist_reaches_the_angle() {
        let mut s = 5u64;
        for _ in 0..200 {
            let f = Family { a: quat(&mut s), n: unit(&mut s), b: quat(&mut s) };
            let axis = unit(&mut s);
            let angle = xorshift(&mut s) * 2.0 - 1.0;
            let phi = f.twist_root(axis, angle);
            assert!(wrap(twist_angle(f.at(phi), axis) - angle).abs() < 1e-9);
        }
    }

    #[test]
    fn fit_shifts_by_whole_turns_and_tolerates_rounding() {
        assert_eq!(fit(0.5, 0.0, 1.0), Some(0.5));
        assert!((fit(0.5 - TAU, 0.0, 1.0).unwrap() - 0.5).abs() < 1e-12);
        assert_eq!(fit(1.0 + 1e-10, 0.0, 1.0), Some(1.0));
        assert_eq!(fit(-1e-10, 0.0, 1.0), Some(0.0));
        assert_eq!(fit(1.5, 0.0, 1.0), None);
        // A range past ±180° (offset 0, limits 10°..350°): 200° is −160° wrapped.
        let t = fit(-160f64.to_radians(), 10f64.to_radians(), 350f64.to_radians()).unwrap();
        assert!((t - 200f64.to_radians()).abs() < 1e-12);
        assert_eq!(clamp_wrapped(1.2, 0.0, 1.0), 1.0);
        assert_eq!(clamp_wrapped(-0.2, 0.0, 1.0), 0.0);
        assert_eq!(clamp_wrapped(TAU - 0.2, 0.0, 1.0), 0.0);
    }

    #[test]
    fn nearest_feasible_agrees_with_a_dense_sweep() {
        // Random families against the default shoulder's axes and limits: the analytic boundary
        // search and a 0.05° sweep must pick the same φ (to the sweep's step).
        let config = Config::default_puppet(None).unwrap();
        let axes = JointAxes::new(&config, Joint::LShoulder);
        let mut s = 99u64;
        let mut compared = 0;
        for _ in 0..60 {
            let family = Family { a: DQuat::IDENTITY, n: unit(&mut s), b: quat(&mut s) };
            let c = [Constraint { family, axes: &axes, hint: [0.0; 3] }];
            let want = xorshift(&mut s) * TAU - PI;
            let got = nearest_feasible(want, &c);
            let step = 0.05f64.to_radians();
            let mut sweep: Option<f64> = None;
            for i in 0..7200 {
                let phi = -PI + i as f64 * step;
                if feasible(phi, &c) && sweep.is_none_or(|b| wrap(phi - want).abs() < wrap(b - want).abs()) {
                    sweep = Some(phi);
                }
            }
            match (got, sweep) {
                (Some(g), Some(w)) => {
                    assert!(feasible(g, &c));
                    assert!(
                        wrap(g - want).abs() <= wrap(w - want).abs() + 1e-9,
                        "analytic {g} is farther from {want} than the sweep's {w}"
                    );
                    assert!(wrap(g - w).abs() < 2.0 * step || wrap(g - want).abs() < 1e-12);
                    compared += 1;
                }
                (None, Some(w)) => panic!("missed the feasible φ {w}"),
                (_, None) => {}
            }
        }
        assert!(compared > 20, "only {compared} families had a feasible swivel");
    }
}
