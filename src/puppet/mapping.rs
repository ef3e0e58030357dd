//! Servo angles ↔ joint rotations: a joint driven by servos 1..k has the local rotation
//! `R(axis₁, θ₁) · … · R(axisₖ, θₖ)` (proximal-first), passive joints stay at rest.

use glam::{DQuat, DVec3};

use super::decompose::decompose;

use crate::puppet::Puppet;
use crate::skeleton::{Joint, Pose};

/// The local rotation of `joint` for per-servo angles (`angles[i]` belongs to
/// `config.servos[i]`).
#[must_use]
pub fn joint_rotation(config: &Puppet, joint: Joint, angles: &[f64]) -> DQuat {
    config.joint_servos[joint.index()]
        .as_slice()
        .iter()
        .fold(DQuat::IDENTITY, |q, &i| q * config.servos[i].rotation(angles[i]))
}

/// Writes every joint's rotation for per-servo angles into `pose` (the root translation is
/// left as it is). Allocation-free.
pub fn pose_from_servo_angles(config: &Puppet, angles: &[f64], pose: &mut Pose) {
    debug_assert_eq!(angles.len(), config.servos.len());
    for j in Joint::ALL {
        pose.rotation[j.index()] = joint_rotation(config, j, angles);
    }
}

/// The servo angles of `joint` that make the local rotation `q` (proximal-first Euler
/// decomposition onto the servos' axes), written into `angles` at the servos' indices; the
/// branch nearest the angles already there is chosen. Returns the residual rotation angle the
/// servos cannot make (0 for a fully actuated joint; passive joints return the whole angle).
pub fn decompose_joint(config: &Puppet, joint: Joint, q: DQuat, angles: &mut [f64]) -> f64 {
    let idx = config.joint_servos[joint.index()].as_slice();
    let mut axes = [DVec3::ZERO; 3];
    let mut hint = [0.0; 3];
    for (k, &i) in idx.iter().enumerate() {
        axes[k] = config.servos[i].axis;
        hint[k] = angles[i];
    }
    let mut out = [0.0; 3];
    let residual = decompose(q, &axes[..idx.len()], &hint[..idx.len()], &mut out);
    for (k, &i) in idx.iter().enumerate() {
        angles[i] = out[k];
    }
    residual
}

/// Per-servo joint angles from tick readings (`ticks[i]` belongs to `config.servos[i]`).
pub fn angles_from_ticks(config: &Puppet, ticks: &[i32], angles: &mut [f64]) {
    for ((a, &t), s) in angles.iter_mut().zip(ticks).zip(&config.servos) {
        *a = s.angle_from_ticks(t);
    }
}

#[cfg(test)]
mod tests {
    use std::f64::consts::FRAC_PI_2;

    use super::*;

    #[test]
    fn elbow_servo_ticks_flex_the_forearm_forward() {
        let config = crate::config::PuppetFile::default_puppet(None).unwrap().puppet;
        let elbow = config.servos.iter().position(|s| s.id == 4).unwrap();
        let mut ticks: Vec<i32> = config.servos.iter().map(|s| s.offset_ticks).collect();
        ticks[elbow] = 2048 + 1024; // +90° of flexion
        let mut angles = vec![0.0; ticks.len()];
        angles_from_ticks(&config, &ticks, &mut angles);
        assert!((angles[elbow] - FRAC_PI_2).abs() < 1e-15);
        let mut pose = Pose::rest();
        pose_from_servo_angles(&config, &angles, &mut pose);
        let f = config.body.frames(&pose);
        let forearm = f.position(Joint::LRadiocarpal) - f.position(Joint::LElbow);
        // At rest the forearm points down (-Y); flexed 90° it points forward (+Z).
        assert!(forearm.normalize().dot(DVec3::Z) > 0.99, "{forearm}");
    }

    #[test]
    fn a_joints_servos_compose_proximal_first() {
        let config = crate::config::PuppetFile::default_puppet(None).unwrap().puppet;
        let mut angles = vec![0.0; config.servos.len()];
        let idx = |id| config.servos.iter().position(|s| s.id == id).unwrap();
        angles[idx(1)] = 0.3; // flexion about -X
        angles[idx(2)] = 0.5; // abduction about +Z
        angles[idx(3)] = -0.2; // rotation about -Y
        let q = joint_rotation(&config, Joint::LShoulder, &angles);
        let expected = DQuat::from_axis_angle(DVec3::NEG_X, 0.3)
            * DQuat::from_axis_angle(DVec3::Z, 0.5)
            * DQuat::from_axis_angle(DVec3::NEG_Y, -0.2);
        // q and -q are the same rotation; compare up to sign.
        assert!(1.0 - q.dot(expected).abs() < 1e-15, "{q} vs {expected}");
        assert!(
            q.angle_between(
                DQuat::from_axis_angle(DVec3::Z, 0.5) * DQuat::from_axis_angle(DVec3::NEG_X, 0.3)
            ) > 1e-3
        );
    }
}
