//! Jogs on the in-process simulator, judged by its servo state.

use std::time::Duration;

use super::*;
use crate::config::PuppetFile;
use crate::servo::sim::{SimBackend, SimOptions, sim_backend};

fn setup() -> (Puppet, BusSettings, SimBackend) {
    let file = PuppetFile::default_puppet(None).unwrap();
    let sim = sim_backend(&file.puppet.servos, &file.settings.buses[0], &SimOptions::default()).unwrap();
    (file.puppet, file.settings.buses[0].clone(), sim)
}

/// A sleep on the simulator's clock, counting the time it spent.
fn sim_sleep<'a>(sim: &SimBackend, slept: &'a mut Duration) -> impl FnMut(Duration) + use<'a> {
    let (clock, shared) = (sim.clock.clone(), sim.sim.clone());
    move |d| {
        *slept += d;
        clock.advance(d);
        shared.lock().advance_to(clock.now());
    }
}

#[test]
fn names_pick_servos_by_id_axis_or_joint() {
    let (puppet, _, _) = setup();
    let elbow = puppet.servos.iter().position(|s| s.joint.name() == "l_elbow").unwrap();
    assert_eq!(resolve(&puppet, "l_elbow").unwrap(), [elbow]);
    assert_eq!(resolve(&puppet, "l_elbow_0").unwrap(), [elbow]);
    assert_eq!(resolve(&puppet, &puppet.servos[elbow].id.to_string()).unwrap(), [elbow]);
    assert_eq!(resolve(&puppet, "l_shoulder").unwrap().len(), 3);
    let err = resolve(&puppet, "l_tail").unwrap_err().to_string();
    assert!(err.contains("`l_tail` is not a servo of the puppet") && err.contains("l_shoulder_1"), "{err}");
}

#[test]
fn a_jog_moves_by_the_angle_at_the_speed_and_restores_torque() {
    let (puppet, bus_settings, mut sim) = setup();
    let spec = puppet.servos.iter().find(|s| s.joint.name() == "l_elbow").unwrap().clone();
    let mut slept = Duration::ZERO;
    let options = JogOptions { speed_deg_s: 20.0, ..JogOptions::default() };
    let done = {
        let mut sleep = sim_sleep(&sim, &mut slept);
        jog(&mut sim.bus, &spec, &bus_settings, 30.0, &options, &mut sleep).unwrap()
    };
    // 30° of joint angle in the servo's direction, from where it stood.
    let want = spec.ticks_from_angle(spec.angle_from_ticks(2048) + 30f64.to_radians()) as i32;
    assert_eq!(done.from_ticks, 2048);
    assert_eq!(done.goal_ticks, want);
    assert!((done.to_ticks - want).abs() <= 2, "{done:?}");
    assert!((done.moved_deg - 30.0).abs() < 0.2, "{done:?}");
    assert!(!done.at_limit && !done.torque_was_on);
    // At 20 °/s: 1.5 s of stepping (and a little settling).
    assert!(slept >= Duration::from_millis(1500) && slept < Duration::from_millis(2500), "{slept:?}");
    let s = sim.sim.lock();
    let servo = s.servo(spec.id).unwrap();
    assert!(!servo.torque_enabled(), "torque back off");
    // Its limits were programmed first.
    let (low, high) = spec.limit_ticks();
    assert_eq!(servo.register(52), Some(low));
    assert_eq!(servo.register(48), Some(high));
}

#[test]
fn a_jog_never_leaves_the_limits() {
    let (puppet, bus_settings, mut sim) = setup();
    for spec in puppet.servos.iter().filter(|s| s.joint.name().starts_with("l_")).cloned().collect::<Vec<_>>()
    {
        let (low, high) = spec.limit_ticks();
        for deg in [400.0, -400.0] {
            let mut slept = Duration::ZERO;
            let before = sim.sim.lock().servo(spec.id).unwrap().present_position();
            let done = {
                let mut sleep = sim_sleep(&sim, &mut slept);
                jog(
                    &mut sim.bus,
                    &spec,
                    &bus_settings,
                    deg,
                    &JogOptions { speed_deg_s: 200.0, ..JogOptions::default() },
                    &mut sleep,
                )
                .unwrap()
            };
            assert_eq!(done.from_ticks, before);
            assert!(done.at_limit, "{done:?}");
            let limit = if (deg > 0.0) == (spec.sign > 0) { high } else { low };
            assert_eq!(i64::from(done.goal_ticks), limit, "servo {} {deg}°: {done:?}", spec.id);
            let s = sim.sim.lock();
            let servo = s.servo(spec.id).unwrap();
            assert!(
                (low..=high).contains(&i64::from(servo.goal_position())),
                "servo {} goal {}",
                spec.id,
                servo.goal_position()
            );
            assert!(
                (i64::from(servo.present_position()) - limit).abs() <= 2,
                "servo {} at {}",
                spec.id,
                servo.present_position()
            );
        }
    }
}

#[test]
fn a_servo_outside_its_limits_or_in_error_is_not_moved() {
    let (puppet, bus_settings, mut sim) = setup();
    let spec = puppet.servos.iter().find(|s| s.joint.name() == "l_elbow").unwrap().clone();
    let (low, _) = spec.limit_ticks();
    sim.sim.lock().servo_mut(spec.id).unwrap().set_present_position((low - 100) as f64);
    let mut slept = Duration::ZERO;
    let err = {
        let mut sleep = sim_sleep(&sim, &mut slept);
        jog(&mut sim.bus, &spec, &bus_settings, 10.0, &JogOptions::default(), &mut sleep).unwrap_err()
    };
    assert!(matches!(err, JogError::OutsideLimits { .. }), "{err}");
    assert!(err.to_string().contains(&format!("outside its limits {low}–")), "{err}");
    sim.sim.lock().servo_mut(spec.id).unwrap().set_present_position(2048.0);
    sim.sim.lock().inject_alert(spec.id);
    let err = {
        let mut sleep = sim_sleep(&sim, &mut slept);
        jog(&mut sim.bus, &spec, &bus_settings, 10.0, &JogOptions::default(), &mut sleep).unwrap_err()
    };
    assert!(matches!(err, JogError::HardwareError { .. }), "{err}");
    assert_eq!(slept, Duration::ZERO, "nothing was stepped");
    assert!(!sim.sim.lock().servo(spec.id).unwrap().torque_enabled());
}
