//! The built-in in-place walk cycle (the paper's "walking" main motion), in joint space.
//!
//! Anatomical rotations in the H-Anim frame — hip and shoulder flexion and ankle dorsiflexion
//! about −X, knee flexion about +X, abduction about ±Z — decomposed onto whatever servos the
//! puppet has, so the same cycle drives the default puppet and the OP3.

use std::f64::consts::{PI, TAU};

use glam::{DQuat, DVec3};

use crate::puppet::Puppet;
use crate::puppet::mapping::decompose_joint;
use crate::skeleton::Joint;

/// Walk parameters (validated by the scenario).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Walk {
    /// Duration of one full stride (two steps), seconds.
    pub period_s: f64,
    /// Scale of the hip/knee/ankle swing (1 = a normal walk).
    pub stride: f64,
    /// Scale of the arm swing (1 = a normal walk).
    pub arm_swing: f64,
    /// Phase at time 0, radians.
    pub phase_rad: f64,
}

/// Peak hip flexion either side of neutral at stride 1, degrees.
const HIP_SWING_DEG: f64 = 22.0;
/// Peak knee flexion in swing at stride 1, degrees (stance keeps a slight flexion).
const KNEE_SWING_DEG: f64 = 45.0;
const KNEE_STANCE_DEG: f64 = 5.0;
const SHOULDER_SWING_DEG: f64 = 18.0;
const SHOULDER_ABDUCTION_DEG: f64 = 8.0;
const ELBOW_BASE_DEG: f64 = 15.0;
const ELBOW_SWING_DEG: f64 = 12.0;
/// Extra elbow flexion while the arm swings forward (people bend the elbow more on the way
/// forward than on the way back), degrees at the bottom of the swing.
const ELBOW_LEAD_DEG: f64 = 20.0;
/// Share of the thigh–shank pitch the ankle undoes, keeping the sole near level.
const ANKLE_LEVELLING: f64 = 0.8;

/// Anatomical angles of one side at one phase, radians.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SideAngles {
    /// About −X: positive swings the thigh forward.
    pub hip_flexion: f64,
    /// About +X: positive bends the knee (the shank back).
    pub knee_flexion: f64,
    /// About −X: positive lifts the toes.
    pub ankle_dorsiflexion: f64,
    /// About −X: positive swings the arm forward.
    pub shoulder_flexion: f64,
    /// About +Z on the left, −Z on the right: positive lifts the arm out to the side.
    pub shoulder_abduction: f64,
    /// About −X: positive bends the elbow.
    pub elbow_flexion: f64,
}

impl Walk {
    /// The left side's angles at phase `phase` (radians; the right side is half a cycle later).
    #[must_use]
    pub fn side(&self, phase: f64) -> SideAngles {
        let s = self.stride;
        let hip = (HIP_SWING_DEG * s).to_radians() * phase.sin();
        // The knee flexes while the leg swings forward: a smooth bump peaking a little after the
        // hip starts forward.
        let bump = (0.5 * (1.0 + (phase - PI / 6.0).sin())).powi(2);
        let knee = (KNEE_STANCE_DEG + KNEE_SWING_DEG * s * bump).to_radians();
        // Sole pitch = hip − knee + ankle about −X; keep it near level.
        let ankle = ANKLE_LEVELLING * (knee - hip);
        let a = self.arm_swing;
        let shoulder = -(SHOULDER_SWING_DEG * a).to_radians() * phase.sin();
        // The shoulder moves forward while cos(phase) < 0.
        let elbow = (ELBOW_BASE_DEG
            + ELBOW_SWING_DEG * a * 0.5 * (1.0 - phase.sin())
            + ELBOW_LEAD_DEG * a * 0.5 * (1.0 - phase.cos()))
        .to_radians();
        SideAngles {
            hip_flexion: hip,
            knee_flexion: knee,
            ankle_dorsiflexion: ankle,
            shoulder_flexion: shoulder,
            shoulder_abduction: SHOULDER_ABDUCTION_DEG.to_radians(),
            elbow_flexion: elbow,
        }
    }

    /// Writes every servo's angle at time `t_s` into `out` (servos of joints the walk does not
    /// move are left as they are). `out` also serves as the hint for the decomposition branch.
    pub fn sample(&self, config: &Puppet, t_s: f64, out: &mut [f64]) {
        let phase = TAU * t_s / self.period_s + self.phase_rad;
        for (left, phase) in [(true, phase), (false, phase + PI)] {
            let a = self.side(phase);
            let (hip, knee, ankle, shoulder, elbow, out_z) = if left {
                (Joint::LHip, Joint::LKnee, Joint::LTalocrural, Joint::LShoulder, Joint::LElbow, DVec3::Z)
            } else {
                (Joint::RHip, Joint::RKnee, Joint::RTalocrural, Joint::RShoulder, Joint::RElbow, DVec3::NEG_Z)
            };
            decompose_joint(config, hip, DQuat::from_axis_angle(DVec3::NEG_X, a.hip_flexion), out);
            decompose_joint(config, knee, DQuat::from_axis_angle(DVec3::X, a.knee_flexion), out);
            decompose_joint(config, ankle, DQuat::from_axis_angle(DVec3::NEG_X, a.ankle_dorsiflexion), out);
            let q = DQuat::from_axis_angle(DVec3::NEG_X, a.shoulder_flexion)
                * DQuat::from_axis_angle(out_z, a.shoulder_abduction);
            decompose_joint(config, shoulder, q, out);
            decompose_joint(config, elbow, DQuat::from_axis_angle(DVec3::NEG_X, a.elbow_flexion), out);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::puppet::mapping::pose_from_servo_angles;
    use crate::skeleton::Pose;

    fn walk() -> Walk {
        Walk { period_s: 1.0, stride: 1.0, arm_swing: 1.0, phase_rad: 0.0 }
    }

    #[test]
    fn legs_alternate_and_arms_swing_against_them() {
        let config = crate::config::PuppetFile::default_puppet(None).unwrap().puppet;
        let w = walk();
        let mut out = vec![0.0; config.servos.len()];
        // A quarter cycle in: left hip flexed forward, right hip extended, left arm back.
        w.sample(&config, 0.25, &mut out);
        let mut pose = Pose::rest();
        pose_from_servo_angles(&config, &out, &mut pose);
        let f = config.body.frames(&pose);
        let l_knee = f.position(Joint::LKnee) - f.position(Joint::LHip);
        let r_knee = f.position(Joint::RKnee) - f.position(Joint::RHip);
        assert!(l_knee.z > 0.1, "left thigh forward: {l_knee}");
        assert!(r_knee.z < -0.1, "right thigh back: {r_knee}");
        let l_elbow = f.position(Joint::LElbow) - f.position(Joint::LShoulder);
        assert!(l_elbow.z < -0.05, "left arm back: {l_elbow}");
        // The left sole stays near level: its pitch (hip − knee + ankle) is a fifth of the
        // thigh–shank pitch.
        let a = w.side(TAU * 0.25);
        assert!(
            (a.hip_flexion - a.knee_flexion + a.ankle_dorsiflexion).abs()
                < 0.2 * (a.knee_flexion - a.hip_flexion).abs() + 1e-12
        );
    }

    #[test]
    fn the_same_cycle_drives_the_op3_exactly() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/robotis-op3.toml");
        let config = crate::config::PuppetFile::load(&path, None).unwrap().puppet;
        let w = walk();
        let mut out = vec![0.0; config.servos.len()];
        for i in 0..20 {
            let t = f64::from(i) * 0.05;
            w.sample(&config, t, &mut out);
            let mut pose = Pose::rest();
            pose_from_servo_angles(&config, &out, &mut pose);
            let a = w.side(TAU * t);
            let hip = DQuat::from_axis_angle(DVec3::NEG_X, a.hip_flexion);
            assert!(1.0 - pose.get(Joint::LHip).dot(hip).abs() < 1e-12, "t={t}");
            let knee = DQuat::from_axis_angle(DVec3::X, a.knee_flexion);
            assert!(1.0 - pose.get(Joint::LKnee).dot(knee).abs() < 1e-12, "t={t}");
        }
    }

    #[test]
    fn the_cycle_is_periodic() {
        let config = crate::config::PuppetFile::default_puppet(None).unwrap().puppet;
        let w = Walk { period_s: 1.3, stride: 0.7, arm_swing: 1.2, phase_rad: 0.4 };
        let mut a = vec![0.0; config.servos.len()];
        let mut b = vec![0.0; config.servos.len()];
        w.sample(&config, 0.4, &mut a);
        w.sample(&config, 0.4 + 3.0 * 1.3, &mut b);
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 1e-9);
        }
    }
}
