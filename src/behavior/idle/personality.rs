//! A character's personality as written in a scenario (`[personality]`).

use serde::{Deserialize, Serialize};

/// A character's idle personality (used by the idle behaviours).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PersonalitySpec {
    /// Mean seconds between idle behaviours.
    #[serde(default = "default_idle_interval")]
    pub interval_s: f64,
    /// Scale of weight shifts and scratching strokes.
    #[serde(default = "one")]
    pub amplitude: f64,
    /// `left`, `right` or `either`.
    #[serde(default = "either")]
    pub preferred_hand: String,
    /// 0 (calm) to 1 (fidgety).
    #[serde(default)]
    pub nervousness: f64,
    /// Scale of reflex escape distance and speed.
    #[serde(default = "one")]
    pub reflex_vigour: f64,
}

fn default_idle_interval() -> f64 {
    8.0
}

fn either() -> String {
    "either".into()
}

fn one() -> f64 {
    1.0
}
