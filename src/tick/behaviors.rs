//! Behaviours: the main motion writes target angles, the idle layer (weight shifts, scratching)
//! takes the limbs the motion leaves free, and the reflex layer, last, overrides the limbs it
//! withdraws. Each behaviour's flag and start/stop events follow the layers.

use glam::DVec3;

use super::supervisor::Mode;
use super::{Behaviors, Controller, Event};
use crate::behavior::MainMotion;
use crate::behavior::idle::{IdleInput, IdleKind, IdleLayer, Side};
use crate::behavior::reflex::ReflexInput;
use crate::puppet::Puppet;
use crate::skeleton::{Limb, LimbSet};

/// Which limbs idle behaviours may take from the main motion: every one at rest, none in the
/// walk, those of no keyframed joint in a clip. Over a mocap clip the arms (scratching overrides
/// the clip's arm and blends back into it) but not the legs (a weight shift needs the feet
/// planted, and the clip moves them).
pub(super) fn free_limbs(motion: &MainMotion, config: &Puppet) -> LimbSet {
    LimbSet::from_fn(|limb| match motion {
        MainMotion::Rest => true,
        MainMotion::Mocap(_) => limb.is_arm(),
        MainMotion::Clip(clip) => {
            let (a, b, c) = limb.joints();
            [a, b, c]
                .iter()
                .all(|j| config.joint_servos[j.index()].as_slice().iter().all(|&i| !clip.drives(i)))
        }
        _ => false,
    })
}

/// The main motion's behaviour flag.
pub(super) fn motion_flag(motion: &MainMotion) -> Behaviors {
    match motion {
        MainMotion::Rest => Behaviors::REST,
        MainMotion::Clip(_) => Behaviors::CLIP,
        MainMotion::Walk(_) => Behaviors::WALK,
        MainMotion::Mocap(_) => Behaviors::MOCAP,
    }
}

impl Controller {
    /// The behaviours' targets for this tick. The main motion's clock waits at 0 while the start
    /// ramp brings the puppet to the motion's first pose.
    pub(super) fn behave(&mut self, now_s: f64, dt: f64) {
        if self.mode == Mode::Startup {
            self.motion_t0 = now_s;
        }
        self.motion.sample(&self.config, now_s - self.motion_t0, &mut self.target);
        if self.mode == Mode::Running
            && let Some(idle) = self.idle.as_mut()
        {
            let reflexing = LimbSet::from_fn(|l| self.reflex.is_busy(l));
            idle.update(IdleInput {
                now_s,
                config: &self.config,
                targets: &mut self.target,
                commanded: &self.commanded,
                free: self.free,
                reflexing,
            });
        }
        if matches!(self.mode, Mode::Running | Mode::Startup) {
            let mut started = [None; 4];
            // During the start ramp the guard allows only a fraction of each velocity limit, and
            // a withdrawal planned for more would be clipped off its path.
            let speed_scale = if self.mode == Mode::Startup { self.safety.start_speed } else { 1.0 };
            let input = ReflexInput {
                now_s,
                config: &self.config,
                proximity: &mut self.proximity,
                commanded: &self.commanded,
                targets: &mut self.target,
                speed_scale,
                root_translation: self.idle.as_ref().map_or(DVec3::ZERO, IdleLayer::root_translation),
            };
            self.reflex.update(input, dt, |start| {
                if let Some(slot) = started.iter_mut().find(|s| s.is_none()) {
                    *slot = Some(start);
                }
            });
            for start in started.into_iter().flatten() {
                // A hazard number past u16 is shown as the largest (a run holds 256).
                let hazard = start.hazard.0.min(u32::from(u16::MAX)) as u16;
                self.push(Event::Reflex { limb: start.limb, hazard });
            }
        }
        self.update_reflex_flag();
        self.update_idle_flags();
    }

    /// Keeps the `reflex` behaviour flag and its start/stop events in step with the layer.
    fn update_reflex_flag(&mut self) {
        let active = self.reflex.is_active();
        if active != self.behaviors.contains(Behaviors::REFLEX) {
            if active {
                self.behaviors.insert(Behaviors::REFLEX);
                self.push(Event::BehaviorStart(Behaviors::REFLEX));
            } else {
                self.behaviors.remove(Behaviors::REFLEX);
                self.push(Event::BehaviorStop(Behaviors::REFLEX));
            }
        }
    }
    /// Keeps the `weight_shift` and `scratch` flags and their events in step with the idle layer.
    fn update_idle_flags(&mut self) {
        let now = match self.idle.as_ref().and_then(IdleLayer::running) {
            Some(IdleKind::WeightShift) => Behaviors::WEIGHT_SHIFT,
            Some(IdleKind::Scratch) => Behaviors::SCRATCH,
            None => Behaviors::default(),
        };
        for flag in [Behaviors::WEIGHT_SHIFT, Behaviors::SCRATCH] {
            let (was, is) = (self.behaviors.contains(flag), now.contains(flag));
            if is && !was {
                self.behaviors.insert(flag);
                self.push(Event::BehaviorStart(flag));
            } else if was && !is {
                self.behaviors.remove(flag);
                self.push(Event::BehaviorStop(flag));
            }
        }
    }

    // ---- requests from outside the tick ----

    /// Replaces the main motion; it starts from its beginning at `now_s`, reached through the
    /// velocity guard.
    pub(crate) fn set_motion(&mut self, motion: MainMotion, now_s: f64) -> MainMotion {
        self.motion_t0 = now_s;
        self.free = free_limbs(&motion, &self.config);
        std::mem::replace(&mut self.motion, motion)
    }
    /// Starts an idle behaviour on demand (the control socket's `trigger`).
    pub fn trigger_idle(&mut self, kind: IdleKind, side: Option<Side>) -> Result<(), &'static str> {
        let Some(idle) = self.idle.as_mut() else {
            return Err("this scenario has no [personality]: no idle behaviours");
        };
        if self.mode != Mode::Running {
            return Err("idle behaviours run only while the puppet runs its main motion");
        }
        let needs = match kind {
            IdleKind::WeightShift => self.free.contains_all(LimbSet::LEGS),
            IdleKind::Scratch => match side {
                Some(Side::Left) => self.free.contains(Limb::LArm),
                Some(Side::Right) => self.free.contains(Limb::RArm),
                None => self.free.intersects(LimbSet::ARMS),
            },
        };
        if !needs {
            return Err("the main motion drives the limbs it needs");
        }
        idle.trigger(kind, side)
    }
    /// Plans idle behaviours on a worker thread, so no tick waits for a plan (for the real clock;
    /// with the simulated clock planning stays in the tick, deterministic). Spawns the thread:
    /// call it before the loop thread takes a real-time priority, which threads inherit.
    pub(crate) fn plan_in_background(&mut self) -> std::io::Result<()> {
        match self.idle.as_mut() {
            Some(idle) => idle.plan_in_background(self.config.clone()),
            None => Ok(()),
        }
    }
}
