//! The tick's safety properties, driven directly (no bus).

use std::collections::BTreeMap;

use proptest::prelude::*;

use super::supervisor::RECOVER_READS;
use super::*;
use crate::behavior::{Interpolation, KeyframeSpec, MotionSpec};
use crate::settings::{EstopMode, ReadFailurePolicy, RunSettings, Safety};

/// The default puppet, run with `safety`.
fn config_with(safety: Safety) -> (Arc<Puppet>, RunSettings) {
    let mut file = crate::config::PuppetFile::default_puppet(None).unwrap();
    file.settings.safety = safety;
    (Arc::new(file.puppet), file.settings)
}

fn readings_at(config: &Puppet, angles: &[f64]) -> Vec<Reading> {
    config
        .servos
        .iter()
        .zip(angles)
        .map(|(s, &a)| Reading { ticks: s.ticks_from_angle(a) as i32, alert: false })
        .collect()
}

fn ok(readings: &[Reading]) -> Measured<'_> {
    Measured { readings, ok: true }
}

fn failed() -> Measured<'static> {
    Measured { readings: &[], ok: false }
}

fn walk(config: &Puppet) -> MainMotion {
    MainMotion::new(&MotionSpec::Walk { period_s: 1.0, stride: 1.0, arm_swing: 1.0, phase_deg: 0.0 }, config)
}

#[test]
fn nothing_is_commanded_before_a_good_read() {
    let (config, settings) = config_with(Safety::default());
    let mut c = Controller::new(config.clone(), &settings, walk(&config));
    for k in 0..5 {
        let out = c.tick(f64::from(k) * 0.01, failed());
        assert!(out.goals.iter().all(Option::is_none));
    }
}

#[test]
fn start_ramps_from_the_measured_pose_at_reduced_speed() {
    let (config, settings) = config_with(Safety { start_speed: 0.25, ..Safety::default() });
    let n = config.servos.len();
    // The puppet starts with every joint at +20° (clamped where that is outside a limit).
    let start: Vec<f64> = config.servos.iter().map(|s| s.clamp_angle(20f64.to_radians())).collect();
    let readings = readings_at(&config, &start);
    let rest = MainMotion::Rest;
    let mut c = Controller::new(config.clone(), &settings, rest);
    let dt = settings.period_s();
    let mut prev: Option<Vec<f64>> = None;
    let mut saw_startup = false;
    for k in 0..400 {
        let out = c.tick(f64::from(k) * dt, ok(&readings));
        saw_startup |= out.behaviors.contains(Behaviors::STARTUP);
        let cmd = out.commanded.to_vec();
        if k == 0 {
            // First command: where the puppet is (within a rounding of a tick), never a jump.
            for (i, s) in config.servos.iter().enumerate() {
                let measured = s.angle_from_ticks(readings[i].ticks);
                assert!(
                    (cmd[i] - s.clamp_angle(measured)).abs() <= 0.25 * s.velocity_limit_rad_s * dt + 1e-12
                );
            }
        }
        if let Some(p) = &prev {
            for i in 0..n {
                let s = &config.servos[i];
                let limit = if out.behaviors.contains(Behaviors::STARTUP) { 0.25 } else { 1.0 }
                    * s.velocity_limit_rad_s
                    * dt;
                assert!(
                    (cmd[i] - p[i]).abs() <= limit + 1e-12,
                    "servo {} moved {} rad in one tick",
                    s.id,
                    cmd[i] - p[i]
                );
            }
        }
        prev = Some(cmd);
    }
    assert!(saw_startup);
    // After the ramp the puppet is at rest (0, or the nearest limit).
    let out = c.tick(4.0, ok(&readings));
    assert!(!out.behaviors.contains(Behaviors::STARTUP));
    for (a, s) in out.commanded.iter().zip(&config.servos) {
        assert!((a - s.clamp_angle(0.0)).abs() < 1e-9);
    }
}

#[test]
fn a_servo_outside_its_limits_gets_the_nearest_limit_and_does_not_block_the_others() {
    let (config, settings) = config_with(Safety::default());
    let elbow = config.servos.iter().position(|s| s.id == 4).unwrap();
    let mut angles = vec![0.0; config.servos.len()];
    angles[elbow] = -30f64.to_radians(); // elbow limits are 0–150°
    let readings = readings_at(&config, &angles);
    let mut c = Controller::new(config.clone(), &settings, walk(&config));
    let out = c.tick(0.0, ok(&readings));
    let s = &config.servos[elbow];
    let (low, _) = s.limit_ticks();
    // The nearest limit, plus at most one start-ramp step toward the walk's elbow angle.
    let step = (s.velocity_limit_rad_s * Safety::default().start_speed * settings.period_s()
        / s.rad_per_tick())
    .ceil() as i64;
    let g = i64::from(out.goals[elbow].unwrap());
    assert!((low..=low + step).contains(&g), "goal {g}, limit {low}");
    // The rest of the body follows the walk even though the elbow's reading stays outside.
    let mut moved = false;
    for k in 1..300 {
        let out = c.tick(f64::from(k) * 0.01, ok(&readings));
        moved |= out.commanded.iter().enumerate().any(|(i, a)| i != elbow && a.abs() > 0.05);
    }
    assert!(moved);
}

/// Keyframes as (time, [(joint, angles in degrees)]).
type KeyframeList = [(f64, Vec<(String, Vec<f64>)>)];

fn clip_of(frames: &KeyframeList) -> MotionSpec {
    MotionSpec::Clip {
        interpolation: Interpolation::Cubic,
        looping: true,
        keyframe: frames
            .iter()
            .map(|(t, joints)| KeyframeSpec {
                t_s: *t,
                joints_deg: joints.iter().cloned().collect::<BTreeMap<_, _>>(),
            })
            .collect(),
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]
    /// Whatever a motion asks (angles far outside every limit, fast changes), no goal leaves the
    /// configured limits and no servo's goal moves faster than its velocity limit allows.
    #[test]
    fn no_goal_ever_leaves_the_limits(
        keys in prop::collection::vec(prop::collection::vec(-720.0f64..720.0, 23), 2..6),
        start in prop::collection::vec(-3.0f64..3.0, 23),
    ) {
        let (config, settings) = config_with(Safety::default());
        let frames: Vec<_> = keys
            .iter()
            .enumerate()
            .map(|(k, angles)| {
                let mut joints = Vec::new();
                let mut i = 0;
                for j in crate::skeleton::Joint::ALL {
                    let n = config.servos_of(j).count();
                    if n > 0 {
                        joints.push((j.name().to_owned(), angles[i..i + n].to_vec()));
                        i += n;
                    }
                }
                (0.1 * k as f64, joints)
            })
            .collect();
        let spec = clip_of(&frames);
        crate::config::scenario::validate_motion(&spec, &config).unwrap();
        let mut c = Controller::new(config.clone(), &settings, MainMotion::new(&spec, &config));
        // Raw readings anywhere in the servo's range, even outside the limits.
        let readings: Vec<Reading> = config.servos.iter().zip(&start)
            .map(|(s, &a)| Reading { ticks: (s.offset_ticks + (a * 651.9) as i32).clamp(0, 4095), alert: false })
            .collect();
        let dt = settings.period_s();
        let mut prev: Option<Vec<Option<i32>>> = None;
        for k in 0..150 {
            let out = c.tick(f64::from(k) * dt, ok(&readings));
            for (i, (g, s)) in out.goals.iter().zip(&config.servos).enumerate() {
                let g = g.expect("a running controller sends every servo a goal");
                let (low, high) = s.limit_ticks();
                prop_assert!((low..=high).contains(&i64::from(g)), "servo {}: goal {} outside {}..={}", s.id, g, low, high);
                if let Some(p) = &prev {
                    let step_ticks = s.velocity_limit_rad_s * dt / s.rad_per_tick();
                    let moved = (i64::from(g) - i64::from(p[i].unwrap())).abs() as f64;
                    prop_assert!(moved <= step_ticks + 1.0, "servo {} moved {} ticks (max {:.1})", s.id, moved, step_ticks);
                }
            }
            prev = Some(out.goals.to_vec());
        }
    }
}

#[test]
fn estop_hold_freezes_and_reset_ramps_on() {
    let (config, settings) = config_with(Safety::default());
    let readings = readings_at(&config, &vec![0.0; config.servos.len()]);
    let mut c = Controller::new(config.clone(), &settings, walk(&config));
    for k in 0..100 {
        c.tick(f64::from(k) * 0.01, ok(&readings));
    }
    c.estop();
    let held = c.tick(1.0, ok(&readings)).goals.to_vec();
    assert!(held.iter().all(Option::is_some));
    for k in 1..50 {
        let out = c.tick(1.0 + f64::from(k) * 0.01, ok(&readings));
        assert_eq!(out.goals, &held[..], "e-stop (hold) must freeze every goal");
        assert!(out.behaviors.contains(Behaviors::ESTOP));
    }
    // A second estop changes nothing; reset clears it and ramps from the measured pose.
    c.estop();
    assert!(c.reset());
    let out = c.tick(1.6, ok(&readings));
    assert!(out.behaviors.contains(Behaviors::STARTUP) && !out.behaviors.contains(Behaviors::ESTOP));
    assert!(!c.reset(), "nothing left to reset");
}

#[test]
fn estop_torque_off_sends_no_goals_and_goes_limp() {
    let (config, settings) = config_with(Safety { estop: EstopMode::TorqueOff, ..Safety::default() });
    let readings = readings_at(&config, &vec![0.0; config.servos.len()]);
    let mut c = Controller::new(config.clone(), &settings, walk(&config));
    c.tick(0.0, ok(&readings));
    c.estop();
    let out = c.tick(0.01, ok(&readings));
    assert!(out.goals.iter().all(Option::is_none));
    assert!(out.limp.iter().all(|&l| l));
    assert!(out.events.iter().flatten().any(|e| matches!(e, Event::EStop { torque_off: true })));
    assert!(c.reset());
    let out = c.tick(0.02, ok(&readings));
    assert!(out.goals.iter().all(Option::is_some) && out.limp.iter().all(|&l| !l));
}

#[test]
fn shutdown_ramps_to_rest_within_the_time_then_torque_off() {
    let (config, settings) = config_with(Safety { shutdown_time_s: 1.5, ..Safety::default() });
    let bent: Vec<f64> = config.servos.iter().map(|s| s.clamp_angle(0.6)).collect();
    let readings = readings_at(&config, &bent);
    let mut c = Controller::new(config.clone(), &settings, MainMotion::Rest);
    // Hold the bent pose: a clip of constant angles would do; here the first tick commands the
    // measured pose, then shutdown starts at once.
    c.tick(0.0, ok(&readings));
    let dt = settings.period_s();
    c.begin_shutdown(dt, ShutdownReason::Signal);
    let mut t = dt;
    let mut finished_at = None;
    while t < 3.0 {
        let out = c.tick(t, ok(&readings));
        assert!(out.behaviors.contains(Behaviors::SHUTDOWN));
        if out.finished {
            finished_at = Some(t);
            assert!(out.goals.iter().all(Option::is_none));
            assert!(out.events.iter().flatten().any(|e| matches!(e, Event::TorqueOff)));
            break;
        }
        t += dt;
    }
    let finished_at = finished_at.expect("shutdown finishes");
    assert!(finished_at <= dt + 1.5 + 1e-9, "finished at {finished_at}");
    assert_eq!(c.shutdown_reason(), Some(ShutdownReason::Signal));
}

#[test]
fn failed_reads_hold_then_escalate_and_recover() {
    let (config, settings) = config_with(Safety { max_failed_reads: 3, ..Safety::default() });
    let readings = readings_at(&config, &vec![0.0; config.servos.len()]);
    let mut c = Controller::new(config.clone(), &settings, walk(&config));
    let mut t = 0.0;
    for _ in 0..50 {
        c.tick(t, ok(&readings));
        t += 0.01;
    }
    // Two failed reads: the walk goes on from the commanded state (no goal from a failed read).
    let before = c.tick(t, failed()).goals.to_vec();
    t += 0.01;
    let second = c.tick(t, failed()).goals.to_vec();
    t += 0.01;
    assert_ne!(before, second, "the walk continues through a transient failure");
    // The third consecutive failure escalates: hold.
    let out = c.tick(t, failed());
    t += 0.01;
    assert!(out.behaviors.contains(Behaviors::FAULT_HOLD));
    let held = out.goals.to_vec();
    for _ in 0..5 {
        assert_eq!(c.tick(t, failed()).goals, &held[..]);
        t += 0.01;
    }
    // Reads recover: after RECOVER_READS good ones it ramps on again.
    for _ in 0..RECOVER_READS {
        c.tick(t, ok(&readings));
        t += 0.01;
    }
    let out = c.tick(t, ok(&readings));
    assert!(!out.behaviors.contains(Behaviors::FAULT_HOLD));
    assert!(out.behaviors.contains(Behaviors::STARTUP) || out.behaviors.contains(Behaviors::WALK));
}

#[test]
fn read_failure_policy_stop_ends_the_run() {
    let (config, settings) = config_with(Safety {
        max_failed_reads: 2,
        on_read_failure: ReadFailurePolicy::Stop,
        ..Safety::default()
    });
    let readings = readings_at(&config, &vec![0.0; config.servos.len()]);
    let mut c = Controller::new(config.clone(), &settings, walk(&config));
    c.tick(0.0, ok(&readings));
    c.tick(0.01, failed());
    let out = c.tick(0.02, failed());
    assert!(out.behaviors.contains(Behaviors::SHUTDOWN));
    assert_eq!(c.shutdown_reason(), Some(ShutdownReason::Fault));
}

#[test]
fn an_alert_makes_only_that_servo_limp() {
    let (config, settings) = config_with(Safety::default());
    let readings = readings_at(&config, &vec![0.0; config.servos.len()]);
    let mut c = Controller::new(config.clone(), &settings, walk(&config));
    c.tick(0.0, ok(&readings));
    assert!(c.on_hardware_error(0.0, 3, 0x20));
    let out = c.tick(0.01, ok(&readings));
    assert_eq!(out.goals[3], None);
    assert!(out.limp[3]);
    assert!(out.goals.iter().enumerate().all(|(i, g)| i == 3 || g.is_some()));
    assert!(
        out.events
            .iter()
            .flatten()
            .any(|e| matches!(e, Event::HardwareError { status: 0x20, limp: true, .. }))
    );
}
