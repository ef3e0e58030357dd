//! Estimate: a good reading's Present Positions → joint angles → pose → joint frames, the root
//! placed where the feet or a travelling clip put it. A failed reading leaves the last
//! estimate (and counts toward the read-failure policy, see the supervisor).

use glam::DVec3;

use super::Controller;
use super::supervisor::Mode;
use crate::behavior::MainMotion;
use crate::behavior::idle::IdleLayer;
use crate::behavior::weight_shift::translate;
use crate::puppet::mapping::{angles_from_ticks, pose_from_servo_angles};
use crate::servo::Reading;
use crate::skeleton::{Limb, LimbSet};

impl Controller {
    /// Takes a good reading (one Present Position per servo, servo order) as the measured pose.
    pub(super) fn estimate(&mut self, readings: &[Reading]) {
        {
            for (t, r) in self.measured_ticks.iter_mut().zip(readings) {
                *t = r.ticks;
            }
            angles_from_ticks(&self.config, &self.measured_ticks, &mut self.measured);
            let root = self.pose.root_translation;
            pose_from_servo_angles(&self.config, &self.measured, &mut self.pose);
            self.pose.root_translation = DVec3::ZERO;
            self.config.body.fk(&self.pose, &mut self.frames);
            self.pose.root_translation = root;
            self.place_root();
            self.have_measurement = true;
        }
    }

    /// With the feet planted (idle behaviours on, legs free of the main motion), where the root
    /// is: the pelvis moves over the feet, not the feet under the pelvis. A foot under a reflex
    /// is not planted. A mocap clip that travels (not `in_place`) takes the root where the
    /// source root went; the servos never see it, proximity and the log do.
    fn place_root(&mut self) {
        let root = match self.idle.as_ref().and_then(IdleLayer::stance) {
            Some(stance) if self.free.contains_all(LimbSet::LEGS) => {
                let planted = [!self.reflex.is_busy(Limb::LLeg), !self.reflex.is_busy(Limb::RLeg)];
                stance.root_from(&self.frames, planted).unwrap_or(self.pose.root_translation)
            }
            _ => match &self.motion {
                MainMotion::Mocap(clip) if !clip.report().in_place && self.mode != Mode::Startup => {
                    // The motion clock of this tick (it starts once the start ramp is done).
                    let t = self.last_t.map_or(0.0, |now| (now - self.motion_t0).max(0.0));
                    clip.root_at(t).0
                }
                _ => DVec3::ZERO,
            },
        };
        self.pose.root_translation = root;
        translate(&mut self.frames, root);
    }
}
