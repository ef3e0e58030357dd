//! Analytic inverse kinematics for the root–middle–end limbs (shoulder–elbow–wrist,
//! hip–knee–ankle), after IKAN: Tolani, Goswami & Badler, "Real-time inverse kinematics
//! techniques for anthropomorphic limbs", Graphical Models 62 (2000).
//!
//! The solver works on the puppet's own geometry (joint centres from the skeleton, servo axes
//! and limits from the config), in the frame of the limb root's parent joint taken from the
//! current [`Frames`](crate::skeleton::Frames), so a posed, walking or twisting body is fine.
//!
//! # Steps (Tolani et al. §3)
//!
//! 1. The middle joint's angle from the root–end distance: `|d₁ + R(a, θ)·d₂|²` is
//!    `L₁² + L₂² + 2(A + B cos θ + C sin θ)` for the middle servo's axis `a` (the law of cosines
//!    on the real, slightly non-planar limb), so θ is closed form; of its two roots the one within
//!    the servo limits and nearest the current angle is taken.
//! 2. The swivel circle: every root rotation that puts the end joint on the goal is
//!    `R(ĝ, φ)·R₀` for the root→goal direction ĝ. The swivel φ comes from a request or from the
//!    trilinear table ([`swivel`]).
//! 3. Joint limits: each servo angle of the root (and of the end joint under an orientation goal)
//!    crosses a limit where a sinusoid `c + a cos φ + b sin φ` takes a fixed value, so the limit
//!    boundaries on the circle are closed form (`limit_search.rs`); φ is the feasible one nearest
//!    the wanted φ.
//! 4. Rotations decompose onto the servos' axes in their configured order (`joint_axes.rs`). A
//!    two-servo root (OP3's shoulder) fixes φ where the missing third angle is zero; so does a
//!    two-servo end joint (an ankle) under an orientation goal; an end joint without servos drops
//!    the orientation goal and says so.
//!
//! A two-servo root under a position goal takes a closed form of the same steps
//! (`two_servo_root.rs`: `R(a₁, α)·R(a₂, β)·v = g` solved directly, a sinusoid in β, then α);
//! everything else, and whatever the closed form cannot settle (no solution within limits, `g`
//! on `a₁`), takes the general path; both choose the same angles (a test).
//!
//! # Files
//!
//! - `limb.rs`: [`LimbSolver`], its geometry and the general solve; `two_servo_root.rs` the
//!   closed form; `middle.rs` middle-joint mode; `nearest.rs` the nearest pose within limits
//!   when no swivel reaches the goal.
//! - `angle.rs`: angles on the circle ([`Turn`], a servo's limits as angles and as directions).
//! - `family.rs`: one-parameter families of rotations (the swivel circle) and the sinusoids
//!   their entries are.
//! - `joint_axes.rs`: a joint's servo axes and limits, and rotations decomposed onto them.
//! - `limit_search.rs`: where the servos reach their limits on the swivel circle, and the search
//!   for the feasible swivel nearest the wanted one.
//! - `swivel.rs`: the swivel's reference direction and the trilinear table; `report.rs` what
//!   `flinch ik` prints.
//!
//! # Swivel convention
//!
//! φ is measured about the root→end axis ĝ (right-hand rule), in the root's parent frame (the
//! torso for arms, the pelvis for legs), from a reference direction `u(ĝ)` to the limb's bend
//! direction: the unit vector `σ·(a × v)` carried by the root rotation, where `v` is the
//! root→end vector and `a` the middle servo's axis — for the near-planar human limb that is the
//! direction from the root–end line to the elbow or knee, and it stays defined when the limb is
//! straight. `u(ĝ)` is `u₀` carried by the shortest rotation from a pole `b` to ĝ:
//!
//! | limb | pole `b` | `u₀` | φ = 0 means | undefined at |
//! |---|---|---|---|---|
//! | arms | forward (+Z) | down (−Y) | elbow below the line for a horizontal reach (forward, sideways, across the body), behind it for a hanging arm, in front of it for a raised one | a wrist straight behind the shoulder |
//! | legs | down (−Y) | forward (+Z) | knee in front of the line | an ankle straight above the hip |
//!
//! Both poles sit where the limb's limits hardly let it go, and the reference stays natural over
//! the workspace, so the table's values are small offsets: positive φ turns the bend toward
//! `ĝ × u`, the humanoid's left for a forward reach or a standing leg.
//!
//! # Not done
//!
//! Only the limb is solved: no whole-body balance, no self-collision (a solution may put the wrist
//! inside the torso), and no redundancy beyond the swivel.

mod angle;
mod family;
mod joint_axes;
mod limb;
mod limit_search;
mod middle;
mod nearest;
pub mod report;
pub mod swivel;
mod two_servo_root;

#[cfg(test)]
mod tests;

use glam::{DQuat, DVec3};

pub use angle::Turn;
pub use limb::LimbSolver;

use crate::skeleton::{Joint, Limb};

/// A solution within this distance of its goal counts as reached, metres.
pub const REACHED_M: f64 = 1e-6;

/// Where the end joint (wrist or ankle) should go.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Goal {
    /// World position of the end joint's centre, metres.
    pub position: DVec3,
    /// World orientation of the end joint's frame (what [`Frames::orientation`] of the end joint
    /// would be), e.g. `DQuat::IDENTITY` for a sole flat on level ground.
    ///
    /// [`Frames::orientation`]: crate::skeleton::Frames::orientation
    pub orientation: Option<DQuat>,
    /// Which swivel to aim for.
    pub swivel: Swivel,
    /// When no swivel reaches the goal within limits, search for the nearest pose within
    /// limits (the default), or give up at once: the angles are left as they were, the solution
    /// says `clamped` and its `position_error_m` is infinite. Planners that discard such
    /// solutions save the search (tens of microseconds).
    pub nearest_fallback: bool,
}

impl Goal {
    /// A position goal with the table's swivel and no orientation goal.
    #[must_use]
    pub fn at(position: DVec3) -> Goal {
        Goal { position, orientation: None, swivel: Swivel::Table, nearest_fallback: true }
    }

    /// The same goal with an orientation goal for the end joint's frame (see
    /// [`Goal::orientation`]).
    #[must_use]
    pub fn with_orientation(self, orientation: DQuat) -> Goal {
        Goal { orientation: Some(orientation), ..self }
    }

    /// The same goal aiming for the swivel `swivel_rad`, radians (see [`Swivel::Angle`]).
    #[must_use]
    pub fn with_swivel(self, swivel_rad: f64) -> Goal {
        Goal { swivel: Swivel::Angle(swivel_rad), ..self }
    }

    /// Without the search for the nearest pose within limits (see [`Goal::nearest_fallback`]).
    #[must_use]
    pub fn exact_only(self) -> Goal {
        Goal { nearest_fallback: false, ..self }
    }
}

/// Which swivel to aim for. Limits may move it; a two-servo root ignores it (its servos fix the
/// swivel), and an orientation goal on a two-servo end joint takes precedence over it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Swivel {
    /// Trilinear interpolation of the limb's table at the target.
    Table,
    /// This angle, radians, in the convention of the module docs.
    Angle(f64),
}

/// What became of an orientation goal.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OrientationOutcome {
    /// No orientation goal was given.
    NotRequested,
    /// Met exactly.
    Met,
    /// The end joint's servos (or their limits) could not make all of it; see
    /// [`Solution::orientation_error_rad`].
    Partial,
    /// The end joint has no servos: the goal was ignored.
    Dropped,
}

/// The outcome of one solve. The servo angles themselves are written into the caller's slice.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Solution {
    /// The limb solved.
    pub limb: Limb,
    /// The joint whose centre was placed: the end joint, or the middle joint in middle-joint mode.
    pub effector: Joint,
    /// The effector is within [`REACHED_M`] of the goal (from the unquantised angles).
    pub reached: bool,
    /// Distance from the limb's root joint to the goal, metres.
    pub target_distance_m: f64,
    /// The effector's farthest and nearest distances from the root, metres.
    pub reach_m: f64,
    /// See `reach_m`.
    pub min_reach_m: f64,
    /// How far the goal lies outside the reachable shell (0 when inside), metres.
    pub shortfall_m: f64,
    /// The swivel used and the one wanted (table, request or orientation; for a two-servo root
    /// without a request, the one its servos make), as `(cos φ, sin φ)`; the angles are
    /// [`Solution::swivel_rad`] and [`Solution::swivel_wanted_rad`].
    pub swivel: Turn,
    /// See `swivel`.
    pub swivel_wanted: Turn,
    /// The swivel was set by the servo layout (a two-servo root) or by an orientation goal on a
    /// two-servo end joint, not by the table or the request.
    pub swivel_forced: bool,
    /// Servo limits moved the swivel away from the wanted one.
    pub swivel_limited: bool,
    /// No swivel kept every servo within its limits: the angles are the nearest solution within
    /// limits, and the goal is missed by `position_error_m`.
    pub clamped: bool,
    /// What became of the orientation goal.
    pub orientation: OrientationOutcome,
    /// Distance from the effector to the goal, metres: forward kinematics of the solved joint
    /// rotations, which the written angles make to within 1e-9 rad (of the angles themselves
    /// when the solution is clamped).
    pub position_error_m: f64,
    /// Angle between the end joint's orientation and the orientation goal, radians (0 when none).
    pub orientation_error_rad: f64,
}

impl Solution {
    /// The swivel used, radians in (−π, π].
    #[must_use]
    pub fn swivel_rad(&self) -> f64 {
        self.swivel.angle()
    }

    /// The swivel wanted, radians in (−π, π].
    #[must_use]
    pub fn swivel_wanted_rad(&self) -> f64 {
        self.swivel_wanted.angle()
    }

    /// Why the goal was not reached, with the numbers; `None` when it was.
    #[must_use]
    pub fn error(&self) -> Option<IkError> {
        let root = self.limb.joints().0;
        if !self.target_distance_m.is_finite() {
            return Some(IkError::NotFinite { limb: self.limb });
        }
        if self.shortfall_m > 0.0 {
            return Some(if self.target_distance_m > self.reach_m {
                IkError::Unreachable {
                    limb: self.limb,
                    root,
                    target_distance_m: self.target_distance_m,
                    reach_m: self.reach_m,
                }
            } else {
                IkError::TooClose {
                    limb: self.limb,
                    root,
                    effector: self.effector,
                    target_distance_m: self.target_distance_m,
                    min_reach_m: self.min_reach_m,
                }
            });
        }
        (!self.reached).then_some(IkError::Limits { limb: self.limb, error_m: self.position_error_m })
    }
}

/// Why a limb cannot be solved, or why a goal was not reached.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IkError {
    /// The goal is farther from the limb's root than the effector can reach.
    #[error("target is {target_distance_m:.3} m from {root}, reach is {reach_m:.3} m")]
    Unreachable {
        /// The limb.
        limb: Limb,
        /// The limb's root joint (shoulder or hip).
        root: Joint,
        /// Distance from the root's centre to the goal, metres.
        target_distance_m: f64,
        /// The effector's farthest distance from the root, metres.
        reach_m: f64,
    },
    /// The goal is nearer the limb's root than the effector can come.
    #[error(
        "target is {target_distance_m:.3} m from {root}, the {effector} comes no closer than {min_reach_m:.3} m"
    )]
    TooClose {
        /// The limb.
        limb: Limb,
        /// The limb's root joint (shoulder or hip).
        root: Joint,
        /// The joint placed on the goal.
        effector: Joint,
        /// Distance from the root's centre to the goal, metres.
        target_distance_m: f64,
        /// The effector's nearest distance from the root, metres.
        min_reach_m: f64,
    },
    /// The goal is within reach, but no pose within the servo limits reaches it.
    #[error(
        "no pose of {limb} within its servo limits reaches the target; the nearest misses it by {error_m:.4} m"
    )]
    Limits {
        /// The limb.
        limb: Limb,
        /// Distance from the nearest pose's effector to the goal, metres.
        error_m: f64,
    },
    /// The goal position is NaN or infinite.
    #[error("the target of {limb} is not a finite point")]
    NotFinite {
        /// The limb.
        limb: Limb,
    },
    /// A joint of the limb has a number of servos the solver cannot work with.
    #[error("{limb}: {joint} has {found} servos; the limb solver needs {needed}")]
    Servos {
        /// The limb.
        limb: Limb,
        /// The joint (the root or the middle joint).
        joint: Joint,
        /// Servos the puppet has on it.
        found: usize,
        /// What the solver needs, in words.
        needed: &'static str,
    },
    /// The body does not chain the limb's joints: `joint`'s parent is not `expected` (for the
    /// root joint: it has no parent).
    #[error("{limb}: {joint}'s parent in this body is not {expected}")]
    Topology {
        /// The limb.
        limb: Limb,
        /// The joint whose parent is wrong.
        joint: Joint,
        /// The parent it should have.
        expected: Joint,
    },
    /// The middle joint's servo axis cannot bend the limb: turning it leaves the root–end
    /// distance unchanged (or the bend direction undefined).
    #[error("{limb}: the {joint} servo's axis cannot change the distance from {root} to {end}")]
    Degenerate {
        /// The limb.
        limb: Limb,
        /// The middle joint (elbow or knee).
        joint: Joint,
        /// The limb's root joint.
        root: Joint,
        /// The limb's end joint.
        end: Joint,
    },
}
