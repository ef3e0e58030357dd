//! One servo's place in the puppet: which joint axis it drives, and the conversion between its
//! ticks and the joint angle (`angle = sign × (ticks − offset) × 2π / ticks_per_rev`).

use std::f64::consts::TAU;

use glam::{DQuat, DVec3};

use super::servo_model::ServoModel;
use crate::skeleton::Joint;

/// A validated servo entry of the puppet configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct ServoSpec {
    /// Dynamixel ID, 0–252.
    pub id: u8,
    /// Which X-series model it is (resolution, velocity units).
    pub model: ServoModel,
    /// The LOA-1 joint it drives.
    pub joint: Joint,
    /// Rotation axis in the joint's rest frame, unit length.
    pub axis: DVec3,
    /// +1 when increasing ticks turn the joint positively about `axis`, −1 otherwise.
    pub sign: i8,
    /// Tick reading at which the joint angle is zero.
    pub offset_ticks: i32,
    /// Joint angle limits, radians (`min_rad <= max_rad`), inside the servo's tick range.
    pub min_rad: f64,
    /// Upper joint angle limit, radians.
    pub max_rad: f64,
    /// Largest joint speed the controller may command, rad/s.
    pub velocity_limit_rad_s: f64,
}

impl ServoSpec {
    /// Radians per tick.
    #[must_use]
    pub fn rad_per_tick(&self) -> f64 {
        TAU / f64::from(self.model.ticks_per_rev())
    }

    /// Joint angle for a tick reading.
    #[must_use]
    pub fn angle_from_ticks(&self, ticks: i32) -> f64 {
        f64::from(self.sign) * f64::from(ticks - self.offset_ticks) * self.rad_per_tick()
    }

    /// Tick value for a joint angle, rounded to the nearest tick (not clamped).
    #[must_use]
    pub fn ticks_from_angle(&self, angle_rad: f64) -> i64 {
        let ticks = f64::from(self.sign) * angle_rad / self.rad_per_tick();
        i64::from(self.offset_ticks) + ticks.round() as i64
    }

    /// The limits in ticks, as (low, high) with low <= high whatever the sign.
    #[must_use]
    pub fn limit_ticks(&self) -> (i64, i64) {
        let a = self.ticks_from_angle(self.min_rad);
        let b = self.ticks_from_angle(self.max_rad);
        (a.min(b), a.max(b))
    }

    /// The joint rotation this servo contributes at `angle_rad`.
    #[must_use]
    pub fn rotation(&self, angle_rad: f64) -> DQuat {
        DQuat::from_axis_angle(self.axis, angle_rad)
    }

    /// Clamps an angle into the configured limits.
    #[must_use]
    pub fn clamp_angle(&self, angle_rad: f64) -> f64 {
        angle_rad.clamp(self.min_rad, self.max_rad)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(sign: i8) -> ServoSpec {
        ServoSpec {
            id: 4,
            model: ServoModel::Xm430W350,
            joint: Joint::LElbow,
            axis: DVec3::NEG_X,
            sign,
            offset_ticks: 2048,
            min_rad: 0.0,
            max_rad: 150f64.to_radians(),
            velocity_limit_rad_s: 3.0,
        }
    }

    #[test]
    fn ticks_and_angles_follow_the_documented_convention() {
        let s = spec(1);
        assert_eq!(s.angle_from_ticks(2048), 0.0);
        assert!((s.angle_from_ticks(3072) - std::f64::consts::FRAC_PI_2).abs() < 1e-15);
        assert_eq!(s.ticks_from_angle(std::f64::consts::FRAC_PI_2), 3072);
        let r = spec(-1);
        assert!((r.angle_from_ticks(1024) - std::f64::consts::FRAC_PI_2).abs() < 1e-15);
        assert_eq!(r.ticks_from_angle(std::f64::consts::FRAC_PI_2), 1024);
        // 150° = 1706.67 ticks -> 1707 from the offset.
        assert_eq!(s.limit_ticks(), (2048, 3755));
        assert_eq!(r.limit_ticks(), (341, 2048));
    }

    #[test]
    fn round_trip_is_within_half_a_tick() {
        let s = spec(-1);
        for t in 0..4096 {
            assert_eq!(s.ticks_from_angle(s.angle_from_ticks(t)), i64::from(t));
        }
    }
}
