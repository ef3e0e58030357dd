//! Servo limits as intervals of the swivel angle (Tolani, Goswami & Badler 2000, §3.4–3.5): the
//! feasible swivel nearest the wanted one.
//!
//! The rotations IK leaves free form a [`Family`] `q(φ) = a·R(n, φ)·b`. Any element
//! `p·q(φ)·q'` of such a rotation is a sinusoid `c + α cos φ + β sin φ`, and every Davenport angle
//! of a joint (consecutive axes perpendicular) reaches a value `L` only where one such sinusoid
//! takes a fixed value (`JointAxes::crossings`):
//!
//! - θ₁ = L ⇒ `(R(a₁, L)·a₂) · q(φ)·a₃ = 0` (since `R₂·a₃ ⟂ a₂`);
//! - θ₂ = L ⇒ `a₁ · q(φ)·a₃ = (a₁·a₃) cos L + (a₁·(a₂×a₃)) sin L`;
//! - θ₃ = L ⇒ `a₁ · q(φ)·(R(a₃, −L)·a₂) = 0`;
//! - a single axis: the twist `θ = 2 atan2(q⃗·a, q_w)` is `L` where a sinusoid in φ/2 vanishes.
//!
//! Each gives at most two φ (a superset of the true boundaries: the other Euler branch's
//! crossings come too). They cut the circle into arcs on which feasibility cannot change, so
//! testing an arc's midpoint decides the whole arc — the equivalent of IKAN's analytic intervals,
//! with the branch bookkeeping left to the midpoint test. Arcs are tested nearest the wanted φ
//! first, and the first feasible one gives the answer.
//!
//! φ is carried as a unit vector ([`Turn`]), and the midpoint tests are
//! [`JointAxes::fits`]: for orthogonal axes, straight from the rotation matrix's entries.

use std::f64::consts::TAU;

use super::angle::Turn;
use super::family::Family;
use super::joint_axes::JointAxes;

/// Candidate boundaries on the swivel circle, in a fixed capacity (no allocation): a joint has
/// at most 14 (two roots per limit of three servos, and the two gimbal-lock extrema).
#[derive(Debug, Clone, Copy)]
pub struct Boundaries {
    len: usize,
    turn: [Turn; 64],
}

impl Default for Boundaries {
    fn default() -> Self {
        Boundaries { len: 0, turn: [Turn::ZERO; 64] }
    }
}

impl Boundaries {
    pub fn push(&mut self, t: Turn) {
        if self.len < self.turn.len() && t.c.is_finite() && t.s.is_finite() {
            self.turn[self.len] = t;
            self.len += 1;
        }
    }

    pub fn extend(&mut self, turns: &[Turn]) {
        for &t in turns {
            self.push(t);
        }
    }

    #[must_use]
    pub fn as_slice(&self) -> &[Turn] {
        &self.turn[..self.len]
    }
}

/// One joint whose servos must stay within limits for the rotations of a family.
#[derive(Debug, Clone, Copy)]
pub struct Constraint<'a> {
    pub family: &'a Family,
    pub axes: &'a JointAxes,
    pub hint: [f64; 3],
}

/// True when every constrained joint can make its rotation at `t` within limits.
#[must_use]
pub fn feasible(t: Turn, constraints: &[Constraint<'_>]) -> bool {
    constraints.iter().all(|c| c.axes.fits(&c.family.matrix(t)))
}

/// The feasible φ nearest `want` on the circle (`want` itself when feasible), or `None` when no
/// φ keeps every constrained servo within its limits.
#[must_use]
pub fn nearest_feasible(want: Turn, constraints: &[Constraint<'_>]) -> Option<Turn> {
    if feasible(want, constraints) {
        return Some(want);
    }
    nearest_feasible_other(want, constraints)
}

/// [`nearest_feasible`] for a `want` already known to be infeasible.
#[must_use]
pub fn nearest_feasible_other(want: Turn, constraints: &[Constraint<'_>]) -> Option<Turn> {
    let mut cuts = Boundaries::default();
    for c in constraints {
        c.axes.boundaries(c.family, &mut cuts);
    }
    search_arcs(want, &cuts, |t| feasible(t, constraints))
}

impl JointAxes {
    /// Appends the φ where any of this joint's servo angles, for the rotations `family`, may
    /// reach a limit or change Euler branch.
    pub fn boundaries(&self, family: &Family, out: &mut Boundaries) {
        let [a1, _, a3] = self.axes;
        let mut roots = [Turn::ZERO; 2];
        if self.count == 1 {
            if self.hi[0] - self.lo[0] < TAU {
                for limit in [self.lo[0], self.hi[0]] {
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
            for x in &self.crossings[k] {
                // θ₂'s crossings are all of a₁ · q·a₃.
                let equation = if k == 1 { tilt } else { family.bilinear(x.p, x.q) };
                let n = equation.solve(x.k, &mut roots);
                out.extend(&roots[..n]);
            }
        }
        // Gimbal lock (θ₁ and θ₃ jump) sits at the extrema of a₁·q·a₃.
        out.extend(&tilt.extrema());
        if self.count == 2 {
            // The dropped third angle passing ±90° switches the branch that is used.
            // θ₃ = ±90° where a₁·q·(R(a₃, ∓90°)·a₂) = a₁·q·(±a₁) vanishes.
            let n = family.bilinear(a1, a1).solve(0.0, &mut roots);
            out.extend(&roots[..n]);
        }
    }
}

/// The feasible φ nearest an infeasible `want`, given every φ where feasibility may change.
fn search_arcs(want: Turn, cuts: &Boundaries, feasible: impl Fn(Turn) -> bool) -> Option<Turn> {
    // Relative to `want`, ordered counter-clockwise from it.
    let mut rel = [(0.0, Turn::ZERO); 64];
    let n = cuts.len;
    for (r, t) in rel.iter_mut().zip(cuts.as_slice()) {
        let d = t.minus(want);
        *r = (d.pseudo_angle(), d);
    }
    let rel = &mut rel[..n];
    rel.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
    // Arcs between consecutive boundaries (the last one, through `want`, is infeasible), tried
    // in order of their nearer end's distance from `want`: counter-clockwise from the first
    // boundary and clockwise from the last, two ordered runs merged.
    if n < 2 {
        return None;
    }
    let (mut ccw, mut cw) = (0, n - 2);
    for _ in 0..n - 1 {
        let i = if rel[ccw].1.c >= rel[cw + 1].1.c {
            ccw += 1;
            ccw - 1
        } else {
            cw = cw.wrapping_sub(1);
            cw.wrapping_add(1)
        };
        let ((p0, e0), (p1, e1)) = (rel[i], rel[i + 1]);
        if p1 - p0 < 1e-15 {
            continue;
        }
        let mid = bisector(e0, e1, p1 - p0 > 2.0);
        if !feasible(mid.plus(want)) {
            continue;
        }
        // The arc is feasible inside; its ends are limit crossings, feasible up to rounding.
        // Step inward a hair if the rounding fell the wrong way.
        let (end, inward) = if e0.c >= e1.c { (e0, 1.0) } else { (e1, -1.0) };
        for candidate in [end, end.nudged(inward * 1e-9), mid] {
            let t = candidate.plus(want);
            if feasible(t) {
                return Some(t);
            }
        }
    }
    None
}

/// The direction halfway along the counter-clockwise arc from `a` to `b`.
fn bisector(a: Turn, b: Turn, longer_than_half: bool) -> Turn {
    let (c, s) = (a.c + b.c, a.s + b.s);
    if c * c + s * s < 1e-24 {
        return Turn { c: -a.s, s: a.c };
    }
    if longer_than_half { Turn::normalized(-c, -s) } else { Turn::normalized(c, s) }
}

#[cfg(test)]
mod tests {
    use std::f64::consts::PI;

    use glam::DQuat;

    use super::super::family::tests::{of_quats, quat, unit};
    use super::*;
    use crate::puppet::decompose::wrap;
    use crate::skeleton::Joint;
    use crate::test_rng::XorShift;

    #[test]
    fn bisectors_halve_short_and_long_arcs() {
        let m = bisector(Turn::from_angle(0.2), Turn::from_angle(1.0), false);
        assert!((m.angle() - 0.6).abs() < 1e-12);
        let m = bisector(Turn::from_angle(0.2), Turn::from_angle(-0.4), true);
        assert!((wrap(m.angle() - (0.2 + (TAU - 0.6) / 2.0))).abs() < 1e-12);
    }

    #[test]
    fn nearest_feasible_agrees_with_a_dense_sweep() {
        // Random families against the default shoulder's axes and limits: the analytic boundary
        // search and a 0.05° sweep must pick the same φ (to the sweep's step).
        let config = crate::config::PuppetFile::default_puppet(None).unwrap().puppet;
        let axes = JointAxes::new(&config, Joint::LShoulder);
        let mut s = XorShift::new(99);
        let mut compared = 0;
        for _ in 0..60 {
            let family = of_quats(DQuat::IDENTITY, unit(&mut s), quat(&mut s));
            let c = [Constraint { family: &family, axes: &axes, hint: [0.0; 3] }];
            let want = s.unit() * TAU - PI;
            let got = nearest_feasible(Turn::from_angle(want), &c).map(Turn::angle);
            let step = 0.05f64.to_radians();
            let mut sweep: Option<f64> = None;
            for i in 0..7200 {
                let phi = -PI + f64::from(i) * step;
                if feasible(Turn::from_angle(phi), &c)
                    && sweep.is_none_or(|b| wrap(phi - want).abs() < wrap(b - want).abs())
                {
                    sweep = Some(phi);
                }
            }
            match (got, sweep) {
                (Some(g), Some(w)) => {
                    assert!(feasible(Turn::from_angle(g), &c));
                    assert!(
                        wrap(g - want).abs() <= wrap(w - want).abs() + 1e-9,
                        "analytic {g} is farther from {want} than the sweep's {w}"
                    );
                    assert!(wrap(g - w).abs() < 2.0 * step || wrap(g - want).abs() < 1e-12);
                    compared += 1;
                }
                (None, Some(w)) => panic!("missed the feasible φ {w}"),
                (Some(g), None) => assert!(feasible(Turn::from_angle(g), &c)),
                (None, None) => {}
            }
        }
        assert!(compared > 20, "only {compared} families had a feasible swivel");
    }
}
