//! Behaviours: main motions (rest, keyframed clip, walk, mocap) and, layered on them, idle motions
//! and reflexes. Each writes target joint angles per servo; the controller's guard makes them
//! safe.

pub mod balance;
pub mod clip;
pub mod idle;
pub mod latency;
mod motion_spec;
pub mod path;
pub mod reflex;
pub mod scratch;
pub mod walk;
pub mod weight_shift;

use std::sync::Arc;

use crate::mocap::MocapClip;
use crate::puppet::Puppet;

pub use clip::Clip;
pub use motion_spec::{BvhSpec, Interpolation, KeyframeSpec, MotionSpec};
pub use walk::Walk;

/// A main motion, ready to sample without allocating.
#[derive(Debug, Clone, PartialEq)]
pub enum MainMotion {
    /// Standing at rest: every servo at angle 0.
    Rest,
    /// A keyframed clip.
    Clip(Clip),
    /// The built-in walk cycle.
    Walk(Walk),
    /// A retargeted BVH clip (shared: the table is built once, at load).
    Mocap(Arc<MocapClip>),
}

impl MainMotion {
    /// Builds a validated motion for the puppet. A `bvh` motion must have been loaded
    /// ([`MotionSpec::load`]); one that was not stands at rest.
    #[must_use]
    pub fn new(spec: &MotionSpec, config: &Puppet) -> MainMotion {
        match spec {
            MotionSpec::Rest {} => MainMotion::Rest,
            MotionSpec::Clip { interpolation, looping, keyframe } => {
                MainMotion::Clip(Clip::new(config, keyframe, *interpolation, *looping))
            }
            MotionSpec::Walk { period_s, stride, arm_swing, phase_deg } => MainMotion::Walk(Walk {
                period_s: *period_s,
                stride: *stride,
                arm_swing: *arm_swing,
                phase_rad: phase_deg.to_radians(),
            }),
            MotionSpec::Bvh(b) => match &b.clip {
                Some(clip) => MainMotion::Mocap(Arc::clone(clip)),
                None => {
                    tracing::error!("bvh motion {} was not loaded; standing at rest", b.file);
                    MainMotion::Rest
                }
            },
        }
    }

    /// Target angle per servo at motion time `t_s` (seconds since the motion started).
    pub fn sample(&self, config: &Puppet, t_s: f64, out: &mut [f64]) {
        match self {
            MainMotion::Rest => out.fill(0.0),
            MainMotion::Clip(c) => c.sample(t_s, out),
            MainMotion::Walk(w) => {
                out.fill(0.0);
                w.sample(config, t_s, out);
            }
            MainMotion::Mocap(m) => m.sample(t_s, out),
        }
    }
}
