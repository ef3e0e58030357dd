//! The main motion as written in a scenario or sent over the control socket, and loading the
//! files it names (a BVH clip, retargeted for the puppet).

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::mocap::{MocapClip, MocapError, MocapOptions};
use crate::puppet::Puppet;

/// How a keyframed clip interpolates between keyframes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Interpolation {
    /// Straight lines between keyframes: velocity jumps at each keyframe.
    Linear,
    /// Catmull-Rom: continuous velocity through the keyframes.
    #[default]
    Cubic,
}

/// One keyframe: joint angles in degrees per joint, in the order of that joint's servos.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KeyframeSpec {
    /// Time of the keyframe from the clip's start, seconds.
    pub t_s: f64,
    /// Joint name (H-Anim, aliases accepted) → angles of its servos, degrees.
    pub joints_deg: BTreeMap<String, Vec<f64>>,
}

/// The main motion as written in a scenario or sent over the control socket.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum MotionSpec {
    /// Standing at rest (every joint angle zero, within limits). An empty struct, not a unit
    /// variant, so `deny_unknown_fields` applies to it (`kind = "rest"` with a stray key).
    Rest {},
    /// Keyframed joint angles over time.
    Clip {
        /// How to interpolate between keyframes (default: cubic).
        #[serde(default)]
        interpolation: Interpolation,
        /// Repeat from the start after the last keyframe.
        #[serde(default, rename = "loop")]
        looping: bool,
        /// The keyframes (`[[motion.keyframe]]`).
        keyframe: Vec<KeyframeSpec>,
    },
    /// The built-in in-place walk cycle in joint space.
    Walk {
        /// Duration of one full stride (two steps), seconds.
        #[serde(default = "default_walk_period")]
        period_s: f64,
        /// Scale of the hip/knee/ankle swing (1 = a normal walk).
        #[serde(default = "one")]
        stride: f64,
        /// Scale of the arm swing.
        #[serde(default = "one")]
        arm_swing: f64,
        /// Where in the cycle the walk starts, degrees (0: left leg starting forward, right arm
        /// at the bottom of its swing; 90: left leg forward, right arm back).
        #[serde(default)]
        phase_deg: f64,
    },
    /// A BVH motion-capture clip, retargeted onto the puppet when the scenario loads.
    Bvh(BvhSpec),
}

/// `[motion] kind = "bvh"`: which file, how to play it, and an optional name map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BvhSpec {
    /// The BVH file, relative to the scenario file.
    pub file: String,
    /// Repeat, crossfading the wrap (default); false plays once and holds the last frame.
    #[serde(default = "yes", rename = "loop")]
    pub looping: bool,
    /// Drop the root translation (a puppet on a stand; default).
    #[serde(default = "yes")]
    pub in_place: bool,
    /// Playback speed (1 = as captured; default).
    #[serde(default = "one")]
    pub speed: f64,
    /// BVH joint name → H-Anim joint name ("" ignores it), for rigs flinch does not know.
    #[serde(default)]
    pub map: BTreeMap<String, String>,
    /// Part of the file to play, seconds.
    #[serde(default)]
    pub start_s: Option<f64>,
    /// End of the part to play, seconds of the file (default: the last frame).
    #[serde(default)]
    pub end_s: Option<f64>,
    /// Metres per file unit (default: detected from the leg length).
    #[serde(default)]
    pub unit_m: Option<f64>,
    /// The retargeted clip, filled by [`MotionSpec::load`].
    #[serde(skip)]
    pub clip: Option<Arc<MocapClip>>,
}

impl BvhSpec {
    /// A spec for `file` with the defaults.
    #[must_use]
    pub fn new(file: impl Into<String>) -> BvhSpec {
        // The defaults are the player's.
        let MocapOptions { looping, in_place, speed, map, start_s, end_s, unit_m } = MocapOptions::default();
        BvhSpec { file: file.into(), looping, in_place, speed, map, start_s, end_s, unit_m, clip: None }
    }

    /// The playing options.
    #[must_use]
    pub fn options(&self) -> MocapOptions {
        MocapOptions {
            looping: self.looping,
            in_place: self.in_place,
            speed: self.speed,
            map: self.map.clone(),
            start_s: self.start_s,
            end_s: self.end_s,
            unit_m: self.unit_m,
        }
    }
}

impl MotionSpec {
    /// Loads what the motion needs from files: a `bvh` motion's clip (file relative to
    /// `base_dir`), parsed and retargeted for the puppet. Other motions need nothing.
    pub fn load(&mut self, puppet: &Puppet, base_dir: &Path) -> Result<(), MocapError> {
        if let MotionSpec::Bvh(b) = self {
            let clip = MocapClip::load(&base_dir.join(&b.file), puppet, &b.options())?;
            b.clip = Some(Arc::new(clip));
        }
        Ok(())
    }

    /// The loaded mocap clip of a `bvh` motion.
    #[must_use]
    pub fn mocap(&self) -> Option<&Arc<MocapClip>> {
        match self {
            MotionSpec::Bvh(b) => b.clip.as_ref(),
            _ => None,
        }
    }
}

fn yes() -> bool {
    true
}

fn default_walk_period() -> f64 {
    1.1
}

fn one() -> f64 {
    1.0
}
