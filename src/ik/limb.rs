//! The limb solver: geometry from the puppet, and the analytic solve (Tolani et al. 2000, §3).

use std::f64::consts::TAU;

use glam::{DMat3, DQuat, DVec3};

use super::angle::{Turn, fit};
use super::family::{Family, Sinusoid};
use super::joint_axes::{JointAxes, hint_cost};
use super::limit_search::{self, Constraint};
use super::swivel;
use super::{Goal, IkError, OrientationOutcome, REACHED_M, Solution, Swivel, nearest};
use crate::puppet::Puppet;
use crate::puppet::SwivelTable;
use crate::puppet::decompose::{rotation_angle, wrap};
use crate::skeleton::{Frames, Joint, Limb, Segment};

/// An analytic solver for one root–middle–end limb of one puppet.
///
/// Built once per limb (checking the servo layout); [`solve`] and [`solve_middle`] do not
/// allocate. Servo angles go in and out through a slice indexed like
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
    /// θ₀, where the distance term peaks (the straightest limb), as an angle and a turn.
    mid_peak: f64,
    mid_peak_turn: Turn,
    /// `|d₁|² + |d₂|²`.
    lengths_sq: f64,
    pub(super) reach_max: f64,
    pub(super) reach_min: f64,
    /// Sign making `σ·(a × v)` point from the root–end line toward the middle joint.
    sigma: f64,
    table: SwivelTable,
    /// The table's corner values as turns, for [`swivel::blend`].
    table_turns: [Turn; 8],
    /// A two-servo root solves a position goal in closed form ([`super::two_servo_root`]); the
    /// tests turn this off to compare it with the general path.
    pub(super) closed_form: bool,
}

/// The swivel chosen within limits and the servo angles it gives.
#[derive(Debug, Clone, Copy)]
struct Chosen {
    turn: Turn,
    /// The root rotation at `turn`.
    m_root: DMat3,
    root: [f64; 3],
    end: [f64; 3],
    /// The end joint's angles fit its limits (else they are to be clamped).
    end_fits: bool,
}

impl Chosen {
    fn new(turn: Turn, constraints: &[Constraint<'_>]) -> Chosen {
        let end = constraints.get(1).map_or([0.0; 3], |e| e.hint);
        Chosen { turn, m_root: DMat3::IDENTITY, root: constraints[0].hint, end, end_fits: true }
    }
}

/// The limb's current angles, read from the caller's slice: the hint of a solve.
#[derive(Debug, Clone, Copy)]
pub(super) struct CurrentAngles {
    pub root: [f64; 3],
    pub mid: f64,
    pub end: [f64; 3],
}

impl LimbSolver {
    /// The solver for `limb` on `config`'s body, servos and swivel table.
    pub fn new(config: &Puppet, limb: Limb) -> Result<LimbSolver, IkError> {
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
        let table = *config.swivel.table(limb);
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
            mid_peak: mid_term.b.atan2(mid_term.a),
            mid_peak_turn: Turn::normalized(mid_term.a, mid_term.b),
            lengths_sq,
            reach_max,
            reach_min,
            sigma,
            table,
            table_turns: table.swivel_rad.map(Turn::from_angle),
            closed_form: true,
        })
    }

    /// The limb this solver solves.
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
        let dist_sq = g_req.length_squared();
        let mut sol = self.blank(self.end, dist_sq.sqrt());
        // One test for a NaN or infinite target, and for one too far for its squared distance
        // (beyond 1e154 m), which would leave no direction either.
        if !dist_sq.is_finite() {
            sol.target_distance_m = f64::NAN;
            sol.shortfall_m = f64::INFINITY;
            sol.position_error_m = f64::INFINITY;
            return sol;
        }
        let dist = sol.target_distance_m;
        let dir = if dist > 1e-9 * self.reach_max {
            g_req * (1.0 / dist)
        } else {
            // At the root itself: keep the limb's current direction.
            (self.root_axes.rotation(&hint.root) * self.v(hint.mid)).normalize()
        };
        let d = dist.clamp(self.reach_min, self.reach_max);
        sol.shortfall_m = (dist - self.reach_max).max(self.reach_min - dist).max(0.0);
        // The goal, moved onto the reachable shell when it is off it.
        let g = if d == dist { g_req } else { dir * d };

        let (theta_mid, mid_turn) = self.middle_angle(d * d, hint.mid);
        // The rest root→end vector.
        let v = self.v_at(mid_turn);
        let two_servo_root = self.root_axes.count == 2;
        let want = match goal.swivel {
            Swivel::Angle(phi) => Turn::from_angle(phi),
            // A two-servo root sets the swivel itself: the table has no say.
            Swivel::Table if two_servo_root => Turn::ZERO,
            Swivel::Table => swivel::blend(&self.table_turns, self.table.cube_m, g),
        };
        sol.swivel_wanted = want;

        if self.closed_form
            && two_servo_root
            && goal.orientation.is_none()
            && let Some((phi, root, end)) = self.two_servo_root(g, v, dir, want, &hint.root)
        {
            sol.swivel_forced = true;
            sol.swivel = phi;
            if goal.swivel == Swivel::Table {
                sol.swivel_wanted = phi;
            }
            self.write(angles, &root, theta_mid, None);
            sol.position_error_m = (end - g_req).length();
            sol.reached = sol.position_error_m <= REACHED_M;
            return sol;
        }

        // The general path: the swivel family as matrices, any constraint (orientation goals,
        // three root servos, non-orthogonal axes), and the nearest pose within limits.
        let root_family = self.root_family(dir, v);
        let end_family = match goal.orientation {
            Some(_) if self.end_axes.count == 0 => {
                sol.orientation = OrientationOutcome::Dropped;
                None
            }
            Some(target) => Some(Family {
                a: Some(DMat3::from_axis_angle(self.mid_axis, -theta_mid) * root_family.b.transpose()),
                n: -dir,
                b: DMat3::from_quat(parent.inverse() * target),
            }),
            None => None,
        };
        let root_c = Constraint { family: &root_family, axes: &self.root_axes, hint: hint.root };
        let end_c =
            end_family.as_ref().map(|f| Constraint { family: f, axes: &self.end_axes, hint: hint.end });
        let storage = [root_c, end_c.unwrap_or(root_c)];
        let constraints = &storage[..1 + usize::from(end_c.is_some())];
        let two_servo_end = end_family.filter(|_| self.end_axes.count == 2);

        let mut end = hint.end;
        let (root, mid, exact) = match self.choose_swivel(want, constraints, two_servo_end, &mut sol) {
            Some(ch) => {
                sol.swivel = ch.turn;
                end = ch.end;
                if let Some(f) = end_family.filter(|_| !ch.end_fits) {
                    // Position comes first: the end joint's limits could not be kept as well, so
                    // its angles are clamped and the orientation goal is met only in part.
                    self.end_axes.clamped(&f.matrix(ch.turn), &hint.end, &mut end);
                }
                (ch.root, theta_mid, Some(ch.m_root))
            }
            None if !goal.nearest_fallback => {
                sol.clamped = true;
                sol.position_error_m = f64::INFINITY;
                return sol;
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
                sol.swivel = Turn::from_angle(near.swivel);
                if let Some(target) = goal.orientation.filter(|_| end_family.is_some()) {
                    let q_root = self.root_axes.rotation(&near.root);
                    let q_mid = DQuat::from_axis_angle(self.mid_axis, near.mid);
                    let local = (parent * q_root * q_mid).inverse() * target;
                    self.end_axes.clamped(&DMat3::from_quat(local), &hint.end, &mut end);
                }
                (near.root, near.mid, None)
            }
        };
        if two_servo_root && goal.swivel == Swivel::Table {
            sol.swivel_wanted = sol.swivel;
        }
        self.write(angles, &root, mid, end_family.is_some().then_some(&end));

        // Residuals. On the exact path the servo angles make the solved root rotation to within
        // the decomposition's rounding (< 1e-9 rad), so its end point stands for theirs.
        let p_local = match exact {
            Some(m_root) => m_root * v,
            None => self.root_axes.rotation(&root) * self.v(mid),
        };
        sol.position_error_m = (p_local - g_req).length();
        if let Some(target) = goal.orientation {
            let q_mid = DQuat::from_axis_angle(self.mid_axis, mid);
            let made = parent * self.root_axes.rotation(&root) * q_mid * self.end_axes.rotation(&end);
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
    /// end joint, else the wanted one; always within the root's limits, and the end joint's when
    /// it can be. `None` when no swivel keeps the root within limits.
    fn choose_swivel(
        &self,
        want: Turn,
        constraints: &[Constraint<'_>],
        two_servo_end: Option<Family>,
        sol: &mut Solution,
    ) -> Option<Chosen> {
        let mut roots = [Turn::ZERO; 2];
        let root_only = &constraints[..1];
        if self.root_axes.count == 2 {
            // A two-servo root has no other swivel that reaches the target.
            sol.swivel_forced = true;
            let n = self.root_axes.exact_roots(constraints[0].family, &mut roots);
            return self.cheapest(&roots[..n], want, constraints).or_else(|| {
                let ch = self.cheapest(&roots[..n], want, root_only)?;
                // The end joint was not decomposed: its angles are to be clamped.
                Some(Chosen { end_fits: constraints.len() == 1, ..ch })
            });
        }
        let mut want = want;
        if let Some(end_family) = two_servo_end {
            sol.swivel_forced = true;
            let n = self.end_axes.exact_roots(&end_family, &mut roots);
            if let Some(ch) = self.cheapest(&roots[..n], want, constraints) {
                return Some(ch);
            }
            // Neither exact swivel is within limits: the feasible one nearest the better of them.
            sol.swivel_limited = true;
            want = roots[..n]
                .iter()
                .copied()
                .max_by(|a, b| a.closeness(want).total_cmp(&b.closeness(want)))
                .unwrap_or(want);
        }
        // The wanted swivel itself: one decomposition decides and gives the angles.
        let mut ch = Chosen::new(want, constraints);
        if self.evaluate(&mut ch, constraints) && ch.end_fits {
            return Some(ch);
        }
        sol.swivel_limited = true;
        // `want` was just found infeasible (for the root, or for the end joint).
        let turn = match limit_search::nearest_feasible_other(want, constraints) {
            Some(t) => t,
            None if constraints.len() > 1 => limit_search::nearest_feasible(want, root_only)?,
            None => return None,
        };
        ch.turn = turn;
        if !self.evaluate(&mut ch, constraints) {
            // Rounding at a limit crossing: clamp the hair's breadth.
            self.root_axes.clamped(&ch.m_root, &constraints[0].hint, &mut ch.root);
        }
        Some(ch)
    }

    /// Decomposes the constrained joints' rotations at `ch.turn` into `ch`; `false` when the
    /// root's do not fit its limits (`ch.end_fits` says whether the end joint's did).
    fn evaluate(&self, ch: &mut Chosen, constraints: &[Constraint<'_>]) -> bool {
        let c = &constraints[0];
        ch.m_root = c.family.matrix(ch.turn);
        if !c.axes.fit(&ch.m_root, &c.hint, &mut ch.root) {
            return false;
        }
        ch.end_fits = match constraints.get(1) {
            Some(e) => e.axes.fit(&e.family.matrix(ch.turn), &e.hint, &mut ch.end),
            None => true,
        };
        true
    }

    /// Of the candidate swivels that are feasible for every constraint, the one whose servo
    /// angles are nearest the hint (ties toward `want`).
    fn cheapest(&self, candidates: &[Turn], want: Turn, constraints: &[Constraint<'_>]) -> Option<Chosen> {
        let mut best = None;
        let mut best_cost = f64::INFINITY;
        for &turn in candidates {
            let mut ch = Chosen::new(turn, constraints);
            if !self.evaluate(&mut ch, constraints) || !ch.end_fits {
                continue;
            }
            let mut cost = 1e-3 * (1.0 - turn.closeness(want))
                + hint_cost(&ch.root, &constraints[0].hint, self.root_axes.count);
            if let Some(e) = constraints.get(1) {
                cost += hint_cost(&ch.end, &e.hint, e.axes.count);
            }
            if cost < best_cost {
                best_cost = cost;
                best = Some(ch);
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
        Family { a: None, n: dir, b: goal * rest.transpose() }
    }

    /// The unit bend direction `σ·(a × v)` in the root's rest frame.
    pub(super) fn bend(&self, v: DVec3) -> DVec3 {
        (self.mid_axis.cross(v) * self.sigma).normalize()
    }

    /// Root→end vector in the root's rest frame for middle angle `theta`.
    pub(super) fn v(&self, theta: f64) -> DVec3 {
        self.v_at(Turn::from_angle(theta))
    }

    /// [`LimbSolver::v`] for the middle angle's turn `t`: `d₁ + R(a, θ)·d₂` by Rodrigues' formula.
    fn v_at(&self, t: Turn) -> DVec3 {
        let (a, d2) = (self.mid_axis, self.d2);
        self.d1 + d2 * t.c + a.cross(d2) * t.s + a * (a.dot(d2) * (1.0 - t.c))
    }

    /// The middle angle putting the end at distance `√d_sq` from the root (within reach), within
    /// limits, nearest `hint`; and its turn.
    fn middle_angle(&self, d_sq: f64, hint: f64) -> (f64, Turn) {
        // The law of cosines: L₁² + L₂² + 2(c + M cos(θ − θ₀)) = d², so θ = θ₀ ± δ with cos δ = r.
        let k = 0.5 * (d_sq - self.lengths_sq);
        let r = ((k - self.mid_term.c) / self.mid_term.amplitude()).clamp(-1.0, 1.0);
        let (delta, q) = (r.acos(), (1.0 - r * r).max(0.0).sqrt());
        // The root θ₀ ± δ when it is within limits; its turn is θ₀'s turned by (cos δ, ±sin δ).
        let root = |sign: f64| {
            let theta = fit(self.mid_peak + sign * delta, self.mid_lo, self.mid_hi)?;
            Some((theta, self.mid_peak_turn.plus(Turn { c: r, s: sign * q })))
        };
        // Usually one root is within limits; of two, the one nearer the hint.
        match (root(1.0), root(-1.0)) {
            (Some(a), None) => a,
            (None, Some(b)) => b,
            (Some(a), Some(b)) => {
                if wrap(b.0 - hint).abs() < wrap(a.0 - hint).abs() {
                    b
                } else {
                    a
                }
            }
            // Only rounding at the ends of the reach can leave no root inside: take the limit
            // whose distance is nearest.
            (None, None) => {
                let err = |t: f64| (self.mid_term.at(t) - k).abs();
                let t = if err(self.mid_lo) <= err(self.mid_hi) { self.mid_lo } else { self.mid_hi };
                (t, Turn::from_angle(t))
            }
        }
    }

    pub(super) fn hint(&self, angles: &[f64]) -> CurrentAngles {
        let mut h = CurrentAngles { root: [0.0; 3], mid: angles[self.mid_servo], end: [0.0; 3] };
        for k in 0..self.root_axes.count {
            h.root[k] = angles[self.root_axes.servo[k]];
        }
        for k in 0..self.end_axes.count {
            h.end[k] = angles[self.end_axes.servo[k]];
        }
        h
    }

    /// Writes the root's and middle servos' angles, and the end joint's when given.
    pub(super) fn write(&self, angles: &mut [f64], root: &[f64; 3], mid: f64, end: Option<&[f64; 3]>) {
        for k in 0..self.root_axes.count {
            angles[self.root_axes.servo[k]] = root[k];
        }
        angles[self.mid_servo] = mid;
        if let Some(end) = end {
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
            swivel: Turn::ZERO,
            swivel_wanted: Turn::ZERO,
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
    let t_max = s.b.atan2(s.a);
    let t_min = t_max + std::f64::consts::PI;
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
