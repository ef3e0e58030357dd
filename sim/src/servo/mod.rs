//! One simulated servo: its control table, motion model, Bus Watchdog and hardware-error state.
//!
//! Motion is integrated in fixed steps of [`STEP_NS`] on a grid anchored at time 0, so the
//! trajectory depends only on what was written when, never on how often the servo is polled.
//! A write between two grid points takes effect from the next step; a read reports the state at
//! the last grid point.
//!
//! The files: this one has the servo, how it starts and its read-only view; `registers.rs` the
//! control table (reads and writes with their checks and side effects, Indirect Data, the live
//! items computed from the state); `motion.rs` torque and the motion model (profiles, velocity
//! control, the fixed-step integration); `lifecycle.rs` power-on and reboot, factory reset,
//! clear and backup, the Bus Watchdog and hardware errors; `instructions.rs` what the bus asks
//! of one servo (an instruction executed, its status byte).

mod instructions;
mod lifecycle;
mod motion;
mod registers;
#[cfg(test)]
mod tests;

use std::time::Duration;

use crate::control_table::{ControlTable, Model, addr};
use crate::truth::Truth;
use motion::Plan;

/// Motion integration step.
pub const STEP_NS: u64 = 500_000;
/// Encoder ticks per revolution.
pub const TICKS_PER_REV: f64 = 4096.0;
/// One unit of velocity registers (0.229 rev/min) in ticks per second.
pub const VELOCITY_UNIT_TICKS_PER_S: f64 = 0.229 * TICKS_PER_REV / 60.0;
/// One unit of Profile Acceleration (214.577 rev/min²) in ticks per second².
pub const ACCELERATION_UNIT_TICKS_PER_S2: f64 = 214.577 * TICKS_PER_REV / 3600.0;
/// One unit of Bus Watchdog (98).
pub const BUS_WATCHDOG_UNIT_NS: u64 = 20_000_000;
/// One unit of Return Delay Time (9).
pub const RETURN_DELAY_UNIT_NS: u64 = 2_000;
/// Present Temperature (146) of every simulated servo, °C.
pub const TEMPERATURE_C: i64 = 30;

/// How one servo on the simulated bus starts.
#[derive(Clone, Debug, PartialEq)]
pub struct ServoSetup {
    pub id: u8,
    pub model: Model,
    /// Present Position at start, in ticks; `None`: at the true rest pose (the truth's
    /// `offset_ticks`), or 2048 (centre) without a truth.
    pub initial_position_ticks: Option<i32>,
    /// Firmware Version (6). Fast Sync/Bulk Read needs 45+ (X430) or 46+ (X330).
    pub firmware: u8,
    /// Return Delay Time (9) stored in EEPROM, unit 2 µs (factory default 250 = 500 µs).
    pub return_delay_time: u8,
    /// How the servo is really mounted (see [`crate::truth`]): hard stops the shaft cannot
    /// pass, by hand or by motor, and the true joint angle the hand works in. `None`: no stops,
    /// angles as if offset 2048 and sign +1.
    pub truth: Option<Truth>,
    /// The joint the servo drives (a puppet file's `joint`), for a hand's pose by joint name;
    /// servos of one joint are its angles in configuration order.
    pub joint: Option<String>,
}

impl Default for ServoSetup {
    fn default() -> ServoSetup {
        ServoSetup {
            id: 1,
            model: Model::Xm430W350,
            initial_position_ticks: None,
            firmware: 52,
            return_delay_time: 250,
            truth: None,
            joint: None,
        }
    }
}

impl ServoSetup {
    /// A servo with this id and model, the other fields at their defaults.
    #[must_use]
    pub fn new(id: u8, model: Model) -> ServoSetup {
        ServoSetup { id, model, ..ServoSetup::default() }
    }

    /// Present Position at start: as asked, else at the true rest pose, else 2048.
    #[must_use]
    pub fn start_ticks(&self) -> i32 {
        self.initial_position_ticks.or(self.truth.map(|t| t.offset_ticks)).unwrap_or(2048)
    }
}

/// A simulated servo. Its `&self` methods are the read-only view tests use.
#[derive(Clone, Debug)]
pub struct Servo {
    model: Model,
    table: &'static ControlTable,
    firmware: u8,
    mem: Vec<u8>,
    /// The table as a write being checked would leave it, then the table before it (reused).
    staged: Vec<u8>,
    /// The items a write touches (start address, a bit per byte covered), reused.
    covered: Vec<(u16, u8)>,
    /// Raw encoder position (Present Position minus Homing Offset), ticks.
    pos: f64,
    /// ticks/s.
    vel: f64,
    stepped_ns: u64,
    now_ns: u64,
    plan: Plan,
    velocity_target: f64,
    velocity_accel: f64,
    last_instruction_ns: u64,
    watchdog_expired_at: Option<u64>,
    registered: Option<(u16, Vec<u8>)>,
    backup: Option<Vec<u8>>,
    boot_ns: u64,
    truth: Option<Truth>,
    joint: Option<String>,
}

impl Servo {
    /// A freshly powered servo. `baud_index` is its Baud Rate (8) value.
    pub(crate) fn new(setup: &ServoSetup, baud_index: u8, now_ns: u64) -> Servo {
        let table = setup.model.table();
        let start = f64::from(setup.start_ticks());
        let mut servo = Servo {
            model: setup.model,
            table,
            firmware: setup.firmware,
            mem: Vec::new(),
            staged: Vec::new(),
            covered: Vec::new(),
            pos: start,
            vel: 0.0,
            stepped_ns: now_ns - now_ns % STEP_NS,
            now_ns,
            plan: Plan { target: start, vmax: 0.0, accel: f64::INFINITY, profile_type: 0 },
            velocity_target: 0.0,
            velocity_accel: f64::INFINITY,
            last_instruction_ns: now_ns,
            watchdog_expired_at: None,
            registered: None,
            backup: None,
            boot_ns: now_ns,
            truth: setup.truth,
            joint: setup.joint.clone(),
        };
        servo.mem = servo.factory_defaults();
        servo.set(addr::ID, i64::from(setup.id));
        servo.set(addr::BAUD_RATE, i64::from(baud_index));
        servo.set(addr::RETURN_DELAY_TIME, i64::from(setup.return_delay_time));
        // Power-on keeps the multi-turn count the setup asked for.
        servo.boot(now_ns, false);
        servo
    }

    // ----- read-only view (also `register` and `peek` in registers.rs) -----

    #[must_use]
    pub fn id(&self) -> u8 {
        self.mem[usize::from(addr::ID)]
    }

    #[must_use]
    pub fn model(&self) -> Model {
        self.model
    }

    #[must_use]
    pub fn firmware(&self) -> u8 {
        self.firmware
    }

    /// Present Position (132), ticks.
    #[must_use]
    pub fn present_position(&self) -> i32 {
        let present = (self.pos + self.get(addr::HOMING_OFFSET) as f64).round();
        present.clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
    }

    /// Present position before rounding to ticks.
    #[must_use]
    pub fn present_position_exact(&self) -> f64 {
        self.pos + self.get(addr::HOMING_OFFSET) as f64
    }

    /// Goal Position (116), ticks.
    #[must_use]
    pub fn goal_position(&self) -> i32 {
        self.get(addr::GOAL_POSITION) as i32
    }

    /// Present Velocity (128), unit 0.229 rev/min.
    #[must_use]
    pub fn present_velocity(&self) -> i32 {
        (self.vel / VELOCITY_UNIT_TICKS_PER_S).round() as i32
    }

    /// Velocity in ticks per second.
    #[must_use]
    pub fn velocity_ticks_per_s(&self) -> f64 {
        self.vel
    }

    #[must_use]
    pub fn torque_enabled(&self) -> bool {
        self.mem[usize::from(addr::TORQUE_ENABLE)] == 1
    }

    /// Hardware Error Status (70).
    #[must_use]
    pub fn hardware_error(&self) -> u8 {
        self.mem[usize::from(addr::HARDWARE_ERROR_STATUS)]
    }

    /// Whether status packets carry the Alert bit.
    #[must_use]
    pub fn alert(&self) -> bool {
        self.hardware_error() != 0
    }

    #[must_use]
    pub fn operating_mode(&self) -> u8 {
        self.mem[usize::from(addr::OPERATING_MODE)]
    }

    #[must_use]
    pub fn status_return_level(&self) -> u8 {
        self.mem[usize::from(addr::STATUS_RETURN_LEVEL)]
    }

    /// Return Delay Time (9) as a duration.
    #[must_use]
    pub fn return_delay(&self) -> Duration {
        Duration::from_nanos(self.return_delay_ns())
    }

    /// The baud rate its Baud Rate (8) register selects.
    #[must_use]
    pub fn baud_rate(&self) -> Option<u32> {
        let index = usize::from(self.mem[usize::from(addr::BAUD_RATE)]);
        self.model.baud_rates().get(index).copied()
    }

    /// Bus Watchdog (98) has expired and reads 0xFF.
    #[must_use]
    pub fn watchdog_expired(&self) -> bool {
        self.watchdog_expired_at.is_some()
    }

    /// When the Bus Watchdog expired, if it has.
    #[must_use]
    pub fn watchdog_expired_at(&self) -> Option<Duration> {
        self.watchdog_expired_at.map(Duration::from_nanos)
    }

    /// Moving (122).
    #[must_use]
    pub fn moving(&self) -> bool {
        let threshold = self.get(addr::MOVING_THRESHOLD);
        i64::from(self.present_velocity()).abs() > threshold || self.profile_ongoing()
    }

    /// A Reg Write is waiting for Action.
    #[must_use]
    pub fn has_registered_instruction(&self) -> bool {
        self.registered.is_some()
    }

    // ----- test controls (also `poke` in registers.rs, `raise_hardware_error` in lifecycle.rs) -----

    /// Moves the shaft as an external force would, whatever the torque and the hard stops (a
    /// test's shortcut; [`crate::Sim::move_by_hand`] is a hand).
    pub fn set_present_position(&mut self, ticks: f64) {
        self.pos = ticks - self.get(addr::HOMING_OFFSET) as f64;
        self.vel = 0.0;
    }

    // ----- the puppet around the servo (see crate::truth) -----

    /// How the servo is really mounted, if the puppet was assembled with a truth.
    #[must_use]
    pub fn truth(&self) -> Option<&Truth> {
        self.truth.as_ref()
    }

    /// The joint it drives, if the setup named one.
    #[must_use]
    pub fn joint(&self) -> Option<&str> {
        self.joint.as_deref()
    }

    /// Raw encoder position (Present Position minus Homing Offset), ticks, before rounding.
    #[must_use]
    pub fn raw_position(&self) -> f64 {
        self.pos
    }

    /// True joint angle, degrees; without a truth, as if offset 2048 and sign +1.
    #[must_use]
    pub fn true_angle_deg(&self) -> f64 {
        match &self.truth {
            Some(truth) => truth.angle_at(self.pos),
            None => (self.pos - 2048.0) * 360.0 / TICKS_PER_REV,
        }
    }

    /// Homing Offset (20), ticks.
    pub(crate) fn homing_offset(&self) -> f64 {
        self.get(addr::HOMING_OFFSET) as f64
    }

    /// Puts the shaft at raw ticks `raw`, or at the hard stop on the way; returns whether a
    /// stop held it. The caller checks torque.
    pub(crate) fn place_by_hand(&mut self, raw: f64) -> bool {
        let placed = self.truth.map_or(raw, |t| t.clamp(raw));
        self.pos = placed;
        self.vel = 0.0;
        placed != raw
    }
}
