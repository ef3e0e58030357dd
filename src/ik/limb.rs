//! The limb solver: geometry from the puppet, and the analytic solve (Tolani et al. 2000, §3).

use std::f64::consts::TAU;

use glam::{DMat3, DQuat, DVec3};

use super::limits::{self, Constraint, Family, JointAxes, Sinusoid, fit, hint_cost};
use super::swivel::{self, SwivelTable};
use super::{Goal, IkError, OrientationOutcome, REACHED_M, Solution, Swivel, nearest};
use crate::config::Config;
use crate::servo::decompose::{rotation_angle, wrap};
use crate::skeleton::{Frames, Joint, Limb, Segment};

/// An analytic solver for one root–middle–end limb of one puppet.
///
/// Built once per limb (this may allocate nothing, but it checks the servo layout); [`solve`]
/// and [`solve_middle`] do not allocate. Servo angles go in and out through a slice indexed like
/// `config.servos`: on entry the limb's entries are the current angles (the hint that keeps
/// consecutive solves on one branch), on return the solution; other entries are not touched.
///
/// [`solve`]: LimbSolver::solve
/// [`solve_middle`]: LimbSolver::solve_middle
#[derive(Debug, Clone)]
pub struct LimbSolver {
    pub(super) limb: Limb,
    pub(super) root: Joint,
    pub(super) middle: Joint,
    pub(super) end: Joint,
    /// The root's parent joint: its frame is the frame of the swivel and the table.
    pub(super) parent: Joint,
    /// Rest offsets root→middle and middle→end (root-local = rest frame).
    pub(super) d1: DVec3,
    pub(super) d2: DVec3,
    pub(super) root_axes: JointAxes,
    pub(super) end_axes: JointAxes,
    pub(super) mid_servo: usize,
    pub(super) mid_axis: DVec3,
    pub(super) mid_lo: f64,
    pub(super) mid_hi: f64,
    /// `d₁ · R(a, θ)·d₂`: the distance term of the law of cosines.
    mid_term: Sinusoid,
    /// `|d₁|² + |d₂|²`.
    lengths_sq: f64,
    pub(super) reach_max: f64,
    pub(super) reach_min: f64,
    /// Sign making `σ·(a × v)` point from the root–end line toward the middle joint.
    sigma: f64,
    table: SwivelTable,
}

/// The limb's current angles, read from the caller's slice.
#[derive(Debug, Clone, Copy)]
pub(super) struct Hint {
    pub root: [f64; 3],
    pub mid: f64,
    pub end: [f64; 3],
}

impl LimbSolver {
    /// The solver for `limb` on `config`'s body, servos and swivel table.
    pub fn new(config: &Config, limb: Limb) -> Result<LimbSolver, IkError> {
        let (root, middle, end) = limb.joints();
        let body = &config.body;
        for (joint, expected) in [(middle, root), (end, middle)] {
            if body.parent(joint) != Some(expected) {
                return Err(IkError::Topology { limb, joint, expected });
            }
        }
        let parent = body.parent(root).ok_or(IkError::Topology {
            limb,
            joint: root,
            expected: Joint::HumanoidRoot,
        })?;
        let root_axes = JointAxes::new(config, root);
        if root_axes.count < 2 {
            return Err(IkError::Servos {
                limb,
                joint: root,
                found: root_axes.count,
                needed: "2 or 3 (a point in space takes 3 degrees of freedom with the middle joint)",
            });
        }
        let mid = config.joint_servos[middle.index()].as_slice();
        if mid.len() != 1 {
            return Err(IkError::Servos {
                limb,
                joint: middle,
                found: mid.len(),
                needed: "exactly 1 (a hinge)",
            });
        }
        let mid_servo = mid[0];
        let spec = &config.servos[mid_servo];
        let (a, lo, hi) = (spec.axis, spec.min_rad, spec.max_rad);
        let d1 = body.rest_center(middle) - body.rest_center(root);
        let d2 = body.rest_center(end) - body.rest_center(middle);
        // d₁ · R(a, θ)·d₂ = (d₁·a)(a·d₂) + cos θ (d₁·d₂ − (d₁·a)(a·d₂)) + sin θ d₁·(a × d₂)
        let along = d1.dot(a) * d2.dot(a);
        let mid_term = Sinusoid { c: along, a: d1.dot(d2) - along, b: d1.dot(a.cross(d2)) };
        let degenerate = IkError::Degenerate { limb, joint: middle, root, end };
        if mid_term.amplitude() < 1e-9 * d1.length_squared().max(1e-12) {
            return Err(degenerate);
        }
        let lengths_sq = d1.length_squared() + d2.length_squared();
        let (t_min, t_max) = term_range(&mid_term, lo, hi);
        let reach_max = (lengths_sq + 2.0 * t_max).max(0.0).sqrt();
        let reach_min = (lengths_sq + 2.0 * t_min).max(0.0).sqrt();
        // The root→end vector keeps its component along the hinge; if that is all of it, the
        // bend direction a × v is undefined.
        let axial = (d1.dot(a) + d2.dot(a)).abs();
        if axial > 0.999 * reach_min.max(1e-12) && reach_min > 0.0 {
            return Err(degenerate);
        }
        // Bend sign from the middle of the hinge's range.
        let theta = if hi - lo >= TAU { 1.0 } else { 0.5 * (lo + hi) };
        let v = d1 + DQuat::from_axis_angle(a, theta) * d2;
        let perp = d1 - d1.dot(v) / v.length_squared() * v;
        let sigma = if a.cross(v).dot(perp) < 0.0 { -1.0 } else { 1.0 };
        Ok(LimbSolver {
            limb,
            root,
            middle,
            end,
            parent,
            d1,
            d2,
            root_axes,
            end_axes: JointAxes::new(config, end),
            mid_servo,
            mid_axis: a,
            mid_lo: lo,
            mid_hi: hi,
            mid_term,
            lengths_sq,
            reach_max,
            reach_min,
            sigma,
            table: *config.ik.table(limb),
        })
    }

    #[must_use]
    pub fn limb(&self) -> Limb {
        self.limb
    }

    /// (root, middle, end) joints.
    #[must_use]
    pub fn joints(&self) -> (Joint, Joint, Joint) {
        (self.root, self.middle, self.end)
    }

    /// The root's parent joint, whose frame holds the swivel reference and the table's cube.
    #[must_use]
    pub fn parent_joint(&self) -> Joint {
        self.parent
    }

    /// The end joint's parent (the middle joint): an orientation goal `G` for the end joint is
    /// its world frame, `frames.orientation(middle) · q_end`.
    #[must_use]
    pub fn end_parent(&self) -> Joint {
        self.middle
    }

    /// The segment the end joint moves (hand, hindfoot).
    #[must_use]
    pub fn end_segment(&self) -> Segment {
        self.end.segment()
    }

    /// Farthest distance of the end joint from the root within the middle servo's limits, metres.
    #[must_use]
    pub fn reach_m(&self) -> f64 {
        self.reach_max
    }

    /// Nearest distance of the end joint from the root within the middle servo's limits, metres.
    #[must_use]
    pub fn min_reach_m(&self) -> f64 {
        self.reach_min
    }

    /// The swivel table in use.
    #[must_use]
    pub fn table(&self) -> &SwivelTable {
        &self.table
    }

    /// The limb's servos (indices into `config.servos`): root proximal-first, middle, end.
    pub fn servos(&self) -> impl Iterator<Item = usize> + '_ {
        let root = &self.root_axes.servo[..self.root_axes.count];
        let end = &self.end_axes.servo[..self.end_axes.count];
        root.iter().copied().chain(std::iter::once(self.mid_servo)).chain(end.iter().copied())
    }

    /// World position of the end joint for servo `angles`, with the parent frame of `frames`.
    #[must_use]
    pub fn end_position(&self, frames: &Frames, angles: &[f64]) -> DVec3 {
        let h = self.hint(angles);
        frames.position(self.root)
            + frames.orientation(self.parent) * (self.root_axes.rotation(&h.root) * self.v(h.mid))
    }

    /// World position of the middle joint for servo `angles`, with the parent frame of `frames`.
    #[must_use]
    pub fn middle_position(&self, frames: &Frames, angles: &[f64]) -> DVec3 {
        let h = self.hint(angles);
        frames.position(self.root)
            + frames.orientation(self.parent) * (self.root_axes.rotation(&h.root) * self.d1)
    }

    /// The swivel of the limb at servo `angles`, radians (the bend direction about the root→end
    /// axis; see the module docs). Pass it back as [`Goal::with_swivel`] to keep a limb's swivel
    /// while its end moves.
    #[must_use]
    pub fn swivel_of(&self, angles: &[f64]) -> f64 {
        let h = self.hint(angles);
        self.swivel_for(&h.root, h.mid)
    }

    /// The swivel of root servo angles `root` and middle angle `mid`.
    pub(super) fn swivel_for(&self, root: &[f64; 3], mid: f64) -> f64 {
        let q = self.root_axes.rotation(root);
        let v = self.v(mid);
        let dir = (q * v).normalize();
        let bend = q * self.bend(v);
        let (u, w) = swivel::reference(self.limb, dir);
        bend.dot(w).atan2(bend.dot(u))
    }

    /// Solves for the end joint's centre (and orientation, if asked) in world coordinates, with
    /// the root's parent frame taken from `frames` (forward kinematics of the current pose).
    /// Writes the limb's servo angles into `angles`; without an orientation goal the end joint's
    /// servos are left as they are (they do not move the end joint's centre).
    pub fn solve(&self, frames: &Frames, goal: &Goal, angles: &mut [f64]) -> Solution {
        let hint = self.hint(angles);
        let origin = frames.position(self.root);
        let parent = frames.orientation(self.parent);
        let g_req = parent.inverse() * (goal.position - origin);
        let mut sol = self.blank(self.end, g_req.length());
        if !g_req.is_finite() {
            sol.target_distance_m = f64::NAN;
            sol.shortfall_m = f64::INFINITY;
            sol.position_error_m = f64::INFINITY;
            return sol;
        }
        let dist = g_req.length();
        let dir = if dist > 1e-9 * self.reach_max {
            g_req / dist
        } else {
            // At the root itself: keep the limb's current direction.
            (self.root_axes.rotation(&hint.root) * self.v(hint.mid)).normalize()
        };
        let d = dist.clamp(self.reach_min, self.reach_max);
        sol.shortfall_m = (dist - self.reach_max).max(self.reach_min - dist).max(0.0);
        let g = dir * d;

        let theta_mid = self.middle_angle(d, hint.mid);
        let q_mid = DQuat::from_axis_angle(self.mid_axis, theta_mid);
        let v = self.d1 + q_mid * self.d2;
        let root_family = self.root_family(dir, v);
        sol.swivel_wanted_rad = match goal.swivel {
            Swivel::Angle(phi) => wrap(phi),
            Swivel::Table => self.table.swivel_at(g),
        };

        let end_family = match goal.orientation {
            Some(_) if self.end_axes.count == 0 => {
                sol.orientation = OrientationOutcome::Dropped;
                None
            }
            Some(target) => Some(Family {
                a: q_mid.inverse() * root_family.b.inverse(),
                n: -dir,
                b: parent.inverse() * target,
            }),
            None => None,
        };
        let mut constraints = [Constraint { family: root_family, axes: &self.root_axes, hint: hint.root }; 2];
        let n_constraints = if let Some(f) = end_family {
            constraints[1] = Constraint { family: f, axes: &self.end_axes, hint: hint.end };
            2
        } else {
            1
        };
        let constraints = &constraints[..n_constraints];

        let choice = self.choose_swivel(
            sol.swivel_wanted_rad,
            constraints,
            end_family.filter(|_| self.end_axes.count == 2),
            &mut sol,
        );
        let mut root = [0.0; 3];
        let mut end = hint.end;
        let mut mid = theta_mid;
        match choice {
            Some(phi) => {
                sol.swivel_rad = phi;
                // φ was checked feasible for the root.
                self.root_axes
                    .fit(root_family.at(phi), &hint.root, &mut root)
                    .expect("the chosen swivel is feasible for the root");
                if let Some(f) = end_family {
                    // Position comes first: if the end joint's limits could not be kept as well,
                    // its angles are clamped and the orientation goal is met only in part.
                    let local = f.at(phi);
                    if self.end_axes.fit(local, &hint.end, &mut end).is_none() {
                        self.end_axes.clamped(local, &hint.end, &mut end);
                    }
                }
            }
            None => {
                sol.clamped = true;
                let near = nearest::within_limits(
                    self,
                    nearest::Effector::End,
                    g_req,
                    theta_mid,
                    &root_family,
                    &hint,
                );
                root = near.root;
                mid = near.mid;
                sol.swivel_rad = near.swivel;
                if end_family.is_some() {
                    let target = goal.orientation.unwrap_or(DQuat::IDENTITY);
                    let q_root = self.root_axes.rotation(&root);
                    let q_mid = DQuat::from_axis_angle(self.mid_axis, mid);
                    let local = (parent * q_root * q_mid).inverse() * target;
                    self.end_axes.clamped(local, &hint.end, &mut end);
                }
            }
        }
        self.write(angles, &root, mid, end_family.is_some(), &end);

        // Residuals from what the servos actually make.
        let q_root = self.root_axes.rotation(&root);
        let q_mid = DQuat::from_axis_angle(self.mid_axis, mid);
        let p_end = origin + parent * (q_root * (self.d1 + q_mid * self.d2));
        sol.position_error_m = (p_end - goal.position).length();
        if let Some(target) = goal.orientation {
            let made = parent * q_root * q_mid * self.end_axes.rotation(&end);
            sol.orientation_error_rad = rotation_angle(made.inverse() * target);
            if sol.orientation != OrientationOutcome::Dropped {
                sol.orientation = if sol.orientation_error_rad < 1e-9 {
                    OrientationOutcome::Met
                } else {
                    OrientationOutcome::Partial
                };
            }
        }
        sol.reached = sol.position_error_m <= REACHED_M;
        sol
    }

    /// Picks the swivel: forced by a two-servo root, or by an orientation goal on a two-servo
    /// end joint, else the wanted one; always within limits. `None` when no swivel is feasible.
    fn choose_swivel(
        &self,
        want: f64,
        constraints: &[Constraint<'_>],
        two_servo_end: Option<Family>,
        sol: &mut Solution,
    ) -> Option<f64> {
        let mut roots = [0.0; 2];
        let root_only = &constraints[..1];
        if self.root_axes.count == 2 {
            // A two-servo root has no other swivel that reaches the target.
            sol.swivel_forced = true;
            let n = self.root_axes.exact_roots(&constraints[0].family, &mut roots);
            let phi = self.cheapest(&roots[..n], want, constraints);
            return phi.or_else(|| self.cheapest(&roots[..n], want, root_only));
        }
        let mut want = want;
        if let Some(end_family) = two_servo_end {
            sol.swivel_forced = true;
            let n = self.end_axes.exact_roots(&end_family, &mut roots);
            if let Some(phi) = self.cheapest(&roots[..n], want, constraints) {
                return Some(phi);
            }
            // Neither exact swivel is within limits: the feasible one nearest the better of them.
            sol.swivel_limited = true;
            want = roots[..n]
                .iter()
                .copied()
                .min_by(|a, b| wrap(a - want).abs().total_cmp(&wrap(b - want).abs()))
                .unwrap_or(want);
        }
        let phi = match limits::nearest_feasible(want, constraints) {
            Some(phi) => phi,
            None if constraints.len() > 1 => limits::nearest_feasible(want, root_only)?,
            None => return None,
        };
        if wrap(phi - want).abs() > 1e-12 {
            sol.swivel_limited = true;
        }
        Some(phi)
    }

    /// Of the candidate swivels that are feasible, the one whose servo angles are nearest the
    /// hint (ties toward `want`).
    fn cheapest(&self, candidates: &[f64], want: f64, constraints: &[Constraint<'_>]) -> Option<f64> {
        let mut best = None;
        let mut best_cost = f64::INFINITY;
        for &phi in candidates {
            let mut cost = 1e-3 * wrap(phi - want).abs();
            let mut ok = true;
            for c in constraints {
                let mut out = [0.0; 3];
                match c.axes.fit(c.family.at(phi), &c.hint, &mut out) {
                    Some(_) => cost += hint_cost(&out, &c.hint, c.axes.count),
                    None => ok = false,
                }
            }
            if ok && cost < best_cost {
                best_cost = cost;
                best = Some(wrap(phi));
            }
        }
        best
    }

    /// The root rotations putting the end joint (rest-local vector `v`) on direction `dir`, with
    /// φ the swivel of the module docs: `R(dir, φ) · R₀`, where `R₀` maps (v̂, bend) to (dir, u).
    pub(super) fn root_family(&self, dir: DVec3, v: DVec3) -> Family {
        let v_hat = v.normalize();
        let w = self.bend(v);
        let (u, _) = swivel::reference(self.limb, dir);
        let rest = DMat3::from_cols(v_hat, w, v_hat.cross(w));
        let goal = DMat3::from_cols(dir, u, dir.cross(u));
        Family { a: DQuat::IDENTITY, n: dir, b: DQuat::from_mat3(&(goal * rest.transpose())).normalize() }
    }

    /// The unit bend direction `σ·(a × v)` in the root's rest frame.
    fn bend(&self, v: DVec3) -> DVec3 {
        (self.mid_axis.cross(v) * self.sigma).normalize()
    }

    /// Root→end vector in the root's rest frame for middle angle `theta`.
    pub(super) fn v(&self, theta: f64) -> DVec3 {
        self.d1 + DQuat::from_axis_angle(self.mid_axis, theta) * self.d2
    }

    /// The middle angle putting the end at distance `d` from the root (clamped into reach),
    /// within limits, nearest `hint`.
    fn middle_angle(&self, d: f64, hint: f64) -> f64 {
        let k = 0.5 * (d * d - self.lengths_sq);
        let mut roots = [0.0; 2];
        let n = self.mid_term.solve(k, &mut roots);
        let mut best = None;
        let mut best_cost = f64::INFINITY;
        for &r in &roots[..n] {
            if let Some(t) = fit(r, self.mid_lo, self.mid_hi) {
                let cost = wrap(t - hint).abs();
                if cost < best_cost {
                    best_cost = cost;
                    best = Some(t);
                }
            }
        }
        // Only rounding at the ends of the reach can leave no root inside: take the limit whose
        // distance is nearest.
        best.unwrap_or_else(|| {
            let err = |t: f64| (self.mid_term.at(t) - k).abs();
            if err(self.mid_lo) <= err(self.mid_hi) { self.mid_lo } else { self.mid_hi }
        })
    }

    pub(super) fn hint(&self, angles: &[f64]) -> Hint {
        let mut h = Hint { root: [0.0; 3], mid: angles[self.mid_servo], end: [0.0; 3] };
        for k in 0..self.root_axes.count {
            h.root[k] = angles[self.root_axes.servo[k]];
        }
        for k in 0..self.end_axes.count {
            h.end[k] = angles[self.end_axes.servo[k]];
        }
        h
    }

    pub(super) fn write(
        &self,
        angles: &mut [f64],
        root: &[f64; 3],
        mid: f64,
        with_end: bool,
        end: &[f64; 3],
    ) {
        for k in 0..self.root_axes.count {
            angles[self.root_axes.servo[k]] = root[k];
        }
        angles[self.mid_servo] = mid;
        if with_end {
            for k in 0..self.end_axes.count {
                angles[self.end_axes.servo[k]] = end[k];
            }
        }
    }

    pub(super) fn blank(&self, effector: Joint, target_distance_m: f64) -> Solution {
        Solution {
            limb: self.limb,
            effector,
            reached: false,
            target_distance_m,
            reach_m: self.reach_max,
            min_reach_m: self.reach_min,
            shortfall_m: 0.0,
            swivel_rad: 0.0,
            swivel_wanted_rad: 0.0,
            swivel_forced: false,
            swivel_limited: false,
            clamped: false,
            orientation: OrientationOutcome::NotRequested,
            position_error_m: 0.0,
            orientation_error_rad: 0.0,
        }
    }
}

/// The range of `c + a cos θ + b sin θ` over `θ ∈ [lo, hi]`.
fn term_range(s: &Sinusoid, lo: f64, hi: f64) -> (f64, f64) {
    let [t_max, t_min] = s.extrema();
    let mut min = s.at(lo).min(s.at(hi));
    let mut max = s.at(lo).max(s.at(hi));
    if fit(t_max, lo, hi).is_some() {
        max = s.c + s.amplitude();
    }
    if fit(t_min, lo, hi).is_some() {
        min = s.c - s.amplitude();
    }
    (min, max)
}
