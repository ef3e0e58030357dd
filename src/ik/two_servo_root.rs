//! The closed form for a two-servo root (the OP3's shoulder) under a position goal, beside the
//! general path of [`LimbSolver::solve`], which chooses the same angles (the test
//! `the_two_servo_closed_form_agrees_with_the_general_path`).
//!
//! Two servos leave no swivel free: of the swivel circle only the (at most two) rotations whose
//! missing third angle is zero remain. In the servo basis (`a₁ = e₀`, `a₂ = e₁`, `a₁ × a₂ = e₂`)
//! they solve `R(e₀, α)·R(e₁, β)·v = g` directly: `R(e₀, α)` keeps `g`'s first component, so
//! `v₀ cos β + v₂ sin β = g₀` — a sinusoid in β with two roots — and α turns `R(e₁, β)·v` about
//! `e₀` onto `g`.

use glam::DVec3;

use super::angle::{Turn, fit};
use super::joint_axes::hint_cost;
use super::limb::LimbSolver;
use super::swivel;

/// One of a two-servo root's solutions: its angles and their turns.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    root: [f64; 3],
    alpha: Turn,
    beta: Turn,
}

impl Candidate {
    /// `R(e₀, α)·R(e₁, β)·x` in the servo basis.
    fn turned(&self, x: DVec3) -> DVec3 {
        let (b, a) = (self.beta, self.alpha);
        let y = DVec3::new(x.x * b.c + x.z * b.s, x.y, x.z * b.c - x.x * b.s);
        DVec3::new(y.x, y.y * a.c - y.z * a.s, y.y * a.s + y.z * a.c)
    }
}

impl LimbSolver {
    /// The two-servo root's angles putting the rest root→end vector `v` (root's rest frame) on
    /// `g` (root's parent frame, from the root; its direction `dir`): of the two solutions within
    /// limits, the one nearest the hint, the wanted swivel breaking near-ties. Returns the
    /// swivel it makes, its angles and where they put the end joint (parent frame, from the
    /// root); `None` when neither fits the limits or `g` lies on `a₁`.
    pub(super) fn two_servo_root(
        &self,
        g: DVec3,
        v: DVec3,
        dir: DVec3,
        want: Turn,
        hint: &[f64; 3],
    ) -> Option<(Turn, [f64; 3], DVec3)> {
        let axes = &self.root_axes;
        let basis = axes.basis()?;
        let to_basis = basis.transpose();
        let (g, v_rest, v) = (to_basis * g, v, to_basis * v);
        let across = g.y * g.y + g.z * g.z;
        if across <= 1e-18 * (across + g.x * g.x) {
            return None;
        }
        // β: v₀ cos β + v₂ sin β = g₀, at (v₀g₀ ∓ v₂q, v₂g₀ ± v₀q)/m² with m² = v₀² + v₂² and
        // q = √(m² − g₀²). R(e₁, β)·v is then (g₀, v₁, ∓q), so α turns (v₁, ∓q) onto (g₁, g₂):
        // along (v₁g₁ ∓ qg₂, v₁g₂ ± qg₁), a vector of length r = √((|v|² − g₀²)·(g₁² + g₂²)).
        let m2 = v.x * v.x + v.z * v.z;
        if m2 < 1e-28 {
            return None;
        }
        let disc = m2 - g.x * g.x;
        if disc < -1e-12 * m2 {
            return None;
        }
        let r2 = (v.length_squared() - g.x * g.x) * across;
        if r2 <= 0.0 {
            // R(e₁, β)·v on e₀: no direction for α to turn.
            return None;
        }
        let (inv_m2, inv_r) = (1.0 / m2, 1.0 / r2.sqrt());
        // The solution at ∓q, when its angles are within limits: tested on their turns, then
        // the angles taken and shifted into the limits.
        let solution = |q: f64| -> Option<Candidate> {
            let beta = Turn { c: (v.x * g.x + v.z * q) * inv_m2, s: (v.z * g.x - v.x * q) * inv_m2 };
            let alpha = Turn { c: (v.y * g.y + q * g.z) * inv_r, s: (v.y * g.z - q * g.y) * inv_r };
            if !(axes.within(0, alpha) && axes.within(1, beta)) {
                return None;
            }
            let a = fit(alpha.angle(), axes.lo[0], axes.hi[0])?;
            let b = fit(beta.angle(), axes.lo[1], axes.hi[1])?;
            Some(Candidate { root: [a, b, 0.0], alpha, beta })
        };
        // At the tangent (disc ≤ 0, to rounding) the two solutions are one.
        let q = disc.max(0.0).sqrt();
        let second = if disc > 0.0 { solution(q) } else { None };
        let (a, b) = match (solution(-q), second) {
            (Some(a), b) => (a, b),
            (None, Some(b)) => (b, None),
            (None, None) => return None,
        };
        let bend = to_basis * self.bend(v_rest);
        let (u, x) = swivel::reference(self.limb, dir);
        let chosen = match b {
            Some(b) => {
                let costs = [&a, &b].map(|c| hint_cost(&c.root, hint, 2));
                let take_b = if (costs[0] - costs[1]).abs() > 2.0e-3 {
                    costs[1] < costs[0]
                } else {
                    // The wanted swivel only breaks near-ties: its term is at most 2e-3.
                    let toward = u * want.c + x * want.s;
                    let cost = |k: usize, c: &Candidate| {
                        costs[k] + 1e-3 * (1.0 - (basis * c.turned(bend)).dot(toward))
                    };
                    cost(1, &b) < cost(0, &a)
                };
                if take_b { b } else { a }
            }
            None => a,
        };
        // The bend direction is a unit vector across ĝ, so its parts along u and ĝ × u are
        // already a unit turn.
        let bend = basis * chosen.turned(bend);
        Some((Turn { c: bend.dot(u), s: bend.dot(x) }, chosen.root, basis * chosen.turned(v)))
    }
}
