//! The idle layer: subconscious motions on top of the main motion, shaped by a personality.
//!
//! While the puppet stands, a seeded scheduler starts, one at a time, weight shifts
//! ([`super::weight_shift`]; needs both legs free of the main motion) and scratching
//! ([`super::scratch`]; needs an arm free). Gaps between behaviours are exponential with the
//! personality's mean `interval_s` (the human figures of minutes, compressed to seconds); the
//! personality's `nervousness` makes scratching likelier, sways commoner than full transfers,
//! moves quicker, holds shorter and strokes more and faster; `amplitude` scales sways and strokes.
//! Reflexes take priority: a limb under a reflex is never started on, and a behaviour whose limb
//! a reflex takes is abandoned (a weight shift returns the pelvis). The same seed gives the same
//! behaviours. Nothing here allocates after construction.
//!
//! Planning a scratch (IK and body checks for every waypoint) takes 0.1–1 ms, too long for a
//! tick. With the simulated clock it runs in the tick, one spot a tick, so runs are
//! deterministic; on the real clock ([`IdleLayer::plan_in_background`]) a worker thread plans
//! and the tick only picks the plan up when it is ready. Either way a plan is a job seeded
//! from the layer's generator and planned from the pose when it was asked for, so both give the
//! same scratches, the worker's starting a few ticks later.
//!
//! Its files: `scheduler.rs` has the layer itself ([`IdleLayer`]: when to start which
//! behaviour, and running it each tick); `planner.rs` where scratches are planned (in the tick,
//! or on the worker thread) and the planning job; `record.rs` what the run summary lists of
//! each behaviour ([`IdleRecord`]); `personality.rs` the scenario's `[personality]`. This file has the vocabulary they share and the settings.

mod personality;
mod planner;
mod record;
mod scheduler;

pub use personality::PersonalitySpec;
pub use record::{IdleDetail, IdleEntry, IdleRecord};
pub use scheduler::{IdleInput, IdleLayer};

use super::balance::Foot;
use crate::skeleton::Limb;

/// Which idle behaviour.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IdleKind {
    /// Shifting the weight toward one foot (a sway or a full transfer).
    WeightShift,
    /// Scratching a spot of the body with one hand.
    Scratch,
}

impl IdleKind {
    /// The name `summary.json` and the control socket use: `weight_shift` or `scratch`.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            IdleKind::WeightShift => "weight_shift",
            IdleKind::Scratch => "scratch",
        }
    }
}

/// Left or right (a foot or an arm).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// The humanoid's left (+X).
    Left,
    /// The humanoid's right (−X).
    Right,
}

impl Side {
    /// `left` or `right`, as `summary.json` lists it.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Side::Left => "left",
            Side::Right => "right",
        }
    }

    fn foot(self) -> Foot {
        match self {
            Side::Left => Foot::Left,
            Side::Right => Foot::Right,
        }
    }

    fn arm(self) -> Limb {
        match self {
            Side::Left => Limb::LArm,
            Side::Right => Limb::RArm,
        }
    }

    fn other(self) -> Side {
        match self {
            Side::Left => Side::Right,
            Side::Right => Side::Left,
        }
    }
}

/// A character's idle personality, validated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IdleSettings {
    /// Mean seconds between idle behaviours.
    pub interval_s: f64,
    /// Scale of sways and scratching strokes.
    pub amplitude: f64,
    /// Preferred scratching hand (`None`: either).
    pub preferred_hand: Option<Side>,
    /// 0 (calm) to 1 (fidgety).
    pub nervousness: f64,
    /// Seed of the scheduler's random generator: the same seed gives the same behaviours.
    pub seed: u64,
}

impl IdleSettings {
    /// The settings of a scenario's `[personality]` (nervousness clamped to 0–1; a
    /// `preferred_hand` other than `left` or `right` prefers neither), with the run's seed.
    #[must_use]
    pub fn from_personality(p: &PersonalitySpec, seed: u64) -> IdleSettings {
        let preferred_hand = match p.preferred_hand.as_str() {
            "left" => Some(Side::Left),
            "right" => Some(Side::Right),
            _ => None,
        };
        IdleSettings {
            interval_s: p.interval_s,
            amplitude: p.amplitude,
            preferred_hand,
            nervousness: p.nervousness.clamp(0.0, 1.0),
            seed,
        }
    }
}
