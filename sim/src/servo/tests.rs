use super::instructions::Outcome;
use super::*;
use crate::packet::{ErrorCode, Request};

fn servo(model: Model) -> Servo {
    Servo::new(&ServoSetup::new(1, model), 3, 0)
}

fn write(servo: &mut Servo, address: u16, value: i64, t_ns: u64) -> Result<(), ErrorCode> {
    let size = servo.table.item(address).unwrap().size;
    let bytes = value.to_le_bytes()[..usize::from(size)].to_vec();
    servo.write(address, &bytes, t_ns)
}

#[test]
fn boots_holding_its_position() {
    let s = servo(Model::Xm430W350);
    assert_eq!(s.present_position(), 2048);
    assert_eq!(s.goal_position(), 2048);
    assert!(!s.torque_enabled());
    assert_eq!(s.register(addr::GOAL_PWM), Some(885));
    assert_eq!(s.register(addr::GOAL_CURRENT), Some(1193));
    assert_eq!(s.register(addr::FIRMWARE_VERSION), Some(52));
    assert_eq!(s.register(addr::PRESENT_INPUT_VOLTAGE), Some(120));
}

#[test]
fn reaches_goal_at_the_velocity_limit_in_the_expected_time() {
    // Velocity Limit 200 × 0.229 rpm = 45.8 rpm = 3126.6 ticks/s; 2048 ticks take 0.655 s.
    let mut s = servo(Model::Xm430W350);
    write(&mut s, addr::TORQUE_ENABLE, 1, 0).unwrap();
    write(&mut s, addr::GOAL_POSITION, 0, 0).unwrap();
    let expected_s = 2048.0 / (200.0 * VELOCITY_UNIT_TICKS_PER_S);
    assert!((expected_s - 0.655).abs() < 0.001, "{expected_s}");
    s.advance_to(300_000_000);
    assert_eq!(s.present_velocity(), -200);
    assert!(s.moving());
    let at_300ms = 2048.0 - 0.3 * 200.0 * VELOCITY_UNIT_TICKS_PER_S;
    assert!((s.present_position_exact() - at_300ms).abs() < 1e-6);
    let arrival_ns = (expected_s * 1e9) as u64;
    s.advance_to(arrival_ns - 2 * STEP_NS);
    assert!(s.present_position() > 0, "arrived early");
    s.advance_to(arrival_ns + STEP_NS);
    assert_eq!(s.present_position(), 0);
    assert_eq!(s.present_velocity(), 0);
    assert!(!s.moving());
    assert_eq!(s.register(addr::MOVING_STATUS), Some(0x01));
}

#[test]
fn trapezoidal_profile_takes_the_textbook_time() {
    // Profile Velocity 100 (1563.3 ticks/s), Profile Acceleration 20 (4882.8 ticks/s²):
    // ramp 0.32 s over 250.2 ticks each way, cruise the rest.
    let mut s = servo(Model::Xm430W350);
    write(&mut s, addr::PROFILE_VELOCITY, 100, 0).unwrap();
    write(&mut s, addr::PROFILE_ACCELERATION, 20, 0).unwrap();
    write(&mut s, addr::TORQUE_ENABLE, 1, 0).unwrap();
    write(&mut s, addr::GOAL_POSITION, 4000, 0).unwrap();
    let v = 100.0 * VELOCITY_UNIT_TICKS_PER_S;
    let a = 20.0 * ACCELERATION_UNIT_TICKS_PER_S2;
    let d = 4000.0 - 2048.0;
    let expected_s = v / a + d / v;
    assert_eq!(s.register(addr::MOVING_STATUS).unwrap() & 0x30, 0x30);
    // 30 ms before the end it is still 0.5·a·(30 ms)² = 2.2 ticks short.
    s.advance_to(((expected_s - 0.03) * 1e9) as u64);
    let short = 4000.0 - s.present_position_exact();
    assert!((short - 2.2).abs() < 0.3, "{short} ticks short");
    s.advance_to(((expected_s + 0.001) * 1e9) as u64);
    assert_eq!(s.present_position_exact(), 4000.0);
}

#[test]
fn torque_off_servo_stores_goal_but_does_not_move() {
    let mut s = servo(Model::Xl430W250);
    write(&mut s, addr::GOAL_POSITION, 1000, 0).unwrap();
    s.advance_to(1_000_000_000);
    assert_eq!(s.present_position(), 2048);
    assert_eq!(s.goal_position(), 1000);
    write(&mut s, addr::TORQUE_ENABLE, 1, 1_000_000_000).unwrap();
    s.advance_to(3_000_000_000);
    assert_eq!(s.present_position(), 1000);
}

#[test]
fn eeprom_is_locked_while_torque_is_on() {
    let mut s = servo(Model::Xm430W350);
    write(&mut s, addr::TORQUE_ENABLE, 1, 0).unwrap();
    assert_eq!(write(&mut s, addr::RETURN_DELAY_TIME, 0, 0), Err(ErrorCode::AccessError));
    write(&mut s, addr::TORQUE_ENABLE, 0, 0).unwrap();
    write(&mut s, addr::RETURN_DELAY_TIME, 0, 0).unwrap();
    assert_eq!(s.return_delay(), Duration::ZERO);
}

#[test]
fn write_errors() {
    let mut s = servo(Model::Xm430W350);
    // Read-only, undefined address, past the end.
    assert_eq!(write(&mut s, addr::PRESENT_POSITION, 5, 0), Err(ErrorCode::AccessError));
    assert_eq!(s.write(66, &[1], 0), Err(ErrorCode::AccessError));
    assert_eq!(s.write(661, &[1, 2], 0), Err(ErrorCode::AccessError));
    // Half of Goal Position.
    assert_eq!(s.write(116, &[1, 2], 0), Err(ErrorCode::DataLengthError));
    // Fixed range and limit.
    assert_eq!(write(&mut s, addr::STATUS_RETURN_LEVEL, 3, 0), Err(ErrorCode::DataRangeError));
    assert_eq!(write(&mut s, addr::GOAL_POSITION, 4096, 0), Err(ErrorCode::DataLimitError));
    assert_eq!(write(&mut s, addr::GOAL_VELOCITY, 201, 0), Err(ErrorCode::DataLimitError));
    assert_eq!(write(&mut s, addr::OPERATING_MODE, 2, 0), Err(ErrorCode::DataRangeError));
    // A rejected write changes nothing, even the valid items in it.
    let mut bytes = 50u32.to_le_bytes().to_vec(); // Profile Velocity
    bytes.extend(5000u32.to_le_bytes()); // Goal Position beyond Max Position Limit
    assert_eq!(s.write(112, &bytes, 0), Err(ErrorCode::DataLimitError));
    assert_eq!(s.register(addr::PROFILE_VELOCITY), Some(0));
    // The XL430-W250 has no Goal Current.
    let mut xl = servo(Model::Xl430W250);
    assert_eq!(xl.write(102, &[0, 0], 0), Err(ErrorCode::AccessError));
}

#[test]
fn extended_mode_accepts_multi_turn_goals() {
    let mut s = servo(Model::Xm430W350);
    write(&mut s, addr::OPERATING_MODE, 4, 0).unwrap();
    write(&mut s, addr::GOAL_POSITION, -20_000, 0).unwrap();
    assert_eq!(write(&mut s, addr::GOAL_POSITION, 1_048_576, 0), Err(ErrorCode::DataRangeError));
}

#[test]
fn indirect_data_reads_and_writes_its_target() {
    let mut s = servo(Model::Xm430W350);
    // Indirect Address 1..4 → Goal Position 116..119.
    for n in 0..4u16 {
        write(&mut s, 168 + 2 * n, i64::from(116 + n), 0).unwrap();
    }
    assert_eq!(s.read(224, 4).unwrap(), 2048u32.to_le_bytes());
    s.write(224, &1500u32.to_le_bytes(), 0).unwrap();
    assert_eq!(s.goal_position(), 1500);
    // Two of the four bytes of the redirected item is a partial write.
    assert_eq!(s.write(224, &[0, 0], 0), Err(ErrorCode::DataLengthError));
}

#[test]
fn velocity_mode_turns_at_goal_velocity() {
    let mut s = servo(Model::Xl330M288);
    write(&mut s, addr::OPERATING_MODE, 1, 0).unwrap();
    write(&mut s, addr::TORQUE_ENABLE, 1, 0).unwrap();
    write(&mut s, addr::GOAL_VELOCITY, 100, 0).unwrap();
    s.advance_to(1_000_000_000);
    assert_eq!(s.present_velocity(), 100);
    let expected = 2048.0 + 100.0 * VELOCITY_UNIT_TICKS_PER_S;
    assert!((s.present_position_exact() - expected).abs() < 1e-6);
}

#[test]
fn time_based_profile_finishes_on_time() {
    let mut s = servo(Model::Xm430W350);
    write(&mut s, addr::DRIVE_MODE, 4, 0).unwrap();
    write(&mut s, addr::PROFILE_VELOCITY, 400, 0).unwrap(); // 400 ms in all
    write(&mut s, addr::PROFILE_ACCELERATION, 100, 0).unwrap(); // 100 ms ramps
    write(&mut s, addr::TORQUE_ENABLE, 1, 0).unwrap();
    write(&mut s, addr::GOAL_POSITION, 2548, 0).unwrap();
    // 20 ms before the end the ramp down still has 0.5·a·(20 ms)² = 3.3 ticks to go.
    s.advance_to(380_000_000);
    let short = 2548.0 - s.present_position_exact();
    assert!((short - 3.33).abs() < 0.2, "{short} ticks short");
    s.advance_to(400_500_000);
    assert_eq!(s.present_position_exact(), 2548.0);
}

#[test]
fn torque_on_by_goal_update_needs_new_firmware() {
    for (firmware, expect_torque) in [(45, true), (44, false)] {
        let mut s = Servo::new(&ServoSetup { firmware, ..ServoSetup::default() }, 3, 0);
        write(&mut s, addr::DRIVE_MODE, 0x08, 0).unwrap();
        write(&mut s, addr::GOAL_POSITION, 3000, 0).unwrap();
        assert_eq!(s.torque_enabled(), expect_torque, "firmware {firmware}");
    }
}

#[test]
fn startup_configuration_turns_torque_on_at_reboot() {
    let mut s = servo(Model::Xm430W350);
    write(&mut s, addr::STARTUP_CONFIGURATION, 1, 0).unwrap();
    s.execute(&Request::Reboot, 1_000_000);
    assert!(s.torque_enabled());
    assert_eq!(s.register(addr::REALTIME_TICK), Some(0));
    s.advance_to(6_000_000);
    assert_eq!(s.register(addr::REALTIME_TICK), Some(5));
}

#[test]
fn clear_resets_multi_turn_only_when_stopped() {
    let mut s = servo(Model::Xm430W350);
    s.set_present_position(3.0 * 4096.0 + 100.0);
    assert_eq!(
        s.execute(&Request::Clear { option: 1, key_ok: true }, 0),
        Outcome { error: 0, params: vec![] }
    );
    assert_eq!(s.present_position(), 100);
}
