//! Middle-joint mode (Tolani et al. 2000, §4.1.1): move the elbow or knee to a point by rotating
//! only the root, keeping the middle and end angles — the limb keeps its shape, as a withdrawal
//! from a contact on the upper arm or thigh does in the seed paper.
//!
//! The rotations taking the upper segment onto the target direction are `R(ĝ, ψ)·R_min·R_cur`,
//! where `R_min` is the shortest turn from the current middle-joint direction; ψ (the twist
//! about the upper segment) is 0 when that is within limits, else the nearest feasible twist, and
//! for a two-servo root the one its servos can make.

use glam::{DMat3, DQuat};

use super::angle::Turn;
use super::family::Family;
use super::joint_axes::hint_cost;
use super::limb::LimbSolver;
use super::limit_search::{self, Constraint};
use super::{REACHED_M, Solution, nearest};
use crate::skeleton::Frames;

impl LimbSolver {
    /// Moves the middle joint's centre to `target` (world) by rotating the root only; writes the
    /// root's servo angles into `angles` (the middle and end servos are not touched). The
    /// solution's `swivel` is the twist ψ about the upper segment.
    pub fn solve_middle(&self, frames: &Frames, target: glam::DVec3, angles: &mut [f64]) -> Solution {
        let hint = self.hint(angles);
        let origin = frames.position(self.root);
        let parent = frames.orientation(self.parent);
        let g_req = parent.inverse() * (target - origin);
        let upper = self.d1.length();
        let mut sol = self.blank(self.middle, g_req.length());
        sol.reach_m = upper;
        sol.min_reach_m = upper;
        if !g_req.is_finite() {
            sol.target_distance_m = f64::NAN;
            sol.shortfall_m = f64::INFINITY;
            sol.position_error_m = f64::INFINITY;
            return sol;
        }
        let dist = g_req.length();
        let q_cur = self.root_axes.rotation(&hint.root);
        let current = (q_cur * self.d1).normalize();
        let dir = if dist > 1e-9 * upper { g_req / dist } else { current };
        sol.shortfall_m = (dist - upper).abs();
        if sol.shortfall_m < 1e-12 {
            sol.shortfall_m = 0.0;
        }
        let b = DMat3::from_quat(DQuat::from_rotation_arc(current, dir) * q_cur);
        let family = Family { a: None, n: dir, b };
        let constraints = [Constraint { family: &family, axes: &self.root_axes, hint: hint.root }];
        let choice = if self.root_axes.count == 2 {
            sol.swivel_forced = true;
            let mut roots = [Turn::ZERO; 2];
            let n = self.root_axes.exact_roots(&family, &mut roots);
            let mut best = None;
            let mut best_cost = f64::INFINITY;
            for &psi in &roots[..n] {
                let mut out = [0.0; 3];
                if self.root_axes.fit(&family.matrix(psi), &hint.root, &mut out) {
                    let cost = hint_cost(&out, &hint.root, 2);
                    if cost < best_cost {
                        best_cost = cost;
                        best = Some((psi, out));
                    }
                }
            }
            best
        } else {
            limit_search::nearest_feasible(Turn::ZERO, &constraints).map(|psi| {
                sol.swivel_limited = psi != Turn::ZERO;
                let (m, mut out) = (family.matrix(psi), [0.0; 3]);
                if !self.root_axes.fit(&m, &hint.root, &mut out) {
                    // Rounding at a limit crossing: clamp the hair's breadth.
                    self.root_axes.clamped(&m, &hint.root, &mut out);
                }
                (psi, out)
            })
        };
        let root = match choice {
            Some((psi, out)) => {
                sol.swivel = psi;
                out
            }
            None => {
                sol.clamped = true;
                nearest::within_limits(self, nearest::Effector::Middle, g_req, hint.mid, &family, &hint).root
            }
        };
        for k in 0..self.root_axes.count {
            angles[self.root_axes.servo[k]] = root[k];
        }
        let p = origin + parent * (self.root_axes.rotation(&root) * self.d1);
        sol.position_error_m = (p - target).length();
        sol.reached = sol.position_error_m <= REACHED_M;
        sol
    }
}
