//! One simulated servo: its control table, motion model, Bus Watchdog and hardware-error state.
//!
//! Motion is integrated in fixed steps of [`STEP_NS`] on a grid anchored at time 0, so the
//! trajectory depends only on what was written when, never on how often the servo is polled.
//! A write between two grid points takes effect from the next step; a read reports the state at
//! the last grid point.

use std::time::Duration;

use crate::control_table::{
    Access, Area, BUS_WATCHDOG_ERROR, ControlTable, Item, Model, ValueRange, addr, operating_mode,
};
use crate::packet::{ALERT, ErrorCode, Request};

/// Motion integration step.
pub const STEP_NS: u64 = 500_000;
const STEP_S: f64 = STEP_NS as f64 * 1e-9;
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
/// Goal Position range in the extended position modes.
const EXTENDED_GOAL_LIMIT: i64 = 1_048_575;
/// Drive Mode (10) bits.
const DRIVE_MODE_TIME_BASED: i64 = 0x04;
const DRIVE_MODE_TORQUE_ON_BY_GOAL: i64 = 0x08;
/// Startup Configuration (60) bits.
const STARTUP_TORQUE_ON: i64 = 0x01;
const STARTUP_RESTORE_RAM: i64 = 0x02;
/// Items computed from the servo's state rather than stored (see `live_value`).
const LIVE_ITEMS: [u16; 13] = [
    addr::REGISTERED_INSTRUCTION,
    addr::REALTIME_TICK,
    addr::MOVING,
    addr::MOVING_STATUS,
    addr::PRESENT_PWM,
    addr::PRESENT_CURRENT,
    addr::PRESENT_VELOCITY,
    addr::PRESENT_POSITION,
    addr::VELOCITY_TRAJECTORY,
    addr::POSITION_TRAJECTORY,
    addr::PRESENT_INPUT_VOLTAGE,
    addr::PRESENT_TEMPERATURE,
    addr::BACKUP_READY,
];
/// RAM items a Control Table Backup keeps besides the EEPROM (e-manual, Backup 0x20).
const BACKED_UP_RAM: [u16; 9] = [76, 78, 80, 82, 84, 88, 90, 108, 112];

/// How one servo on the simulated bus starts.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ServoSetup {
    pub id: u8,
    pub model: Model,
    /// Present Position at start, in ticks (2048 = centre).
    pub initial_position_ticks: i32,
    /// Firmware Version (6). Fast Sync/Bulk Read needs 45+ (X430) or 46+ (X330).
    pub firmware: u8,
    /// Return Delay Time (9) stored in EEPROM, unit 2 µs (factory default 250 = 500 µs).
    pub return_delay_time: u8,
}

impl Default for ServoSetup {
    fn default() -> ServoSetup {
        ServoSetup {
            id: 1,
            model: Model::Xm430W350,
            initial_position_ticks: 2048,
            firmware: 52,
            return_delay_time: 250,
        }
    }
}

impl ServoSetup {
    /// A servo with this id and model, the other fields at their defaults.
    #[must_use]
    pub fn new(id: u8, model: Model) -> ServoSetup {
        ServoSetup { id, model, ..ServoSetup::default() }
    }
}

/// Motion profile computed when a goal is set (velocity override keeps the present velocity).
#[derive(Clone, Copy, Debug)]
struct Plan {
    /// Target in raw encoder ticks (Goal Position minus Homing Offset).
    target: f64,
    vmax: f64,
    /// ticks/s²; infinite when Profile Acceleration is 0.
    accel: f64,
    /// Moving Status bits 4–5: 0 step, 1 rectangular, 2 triangular, 3 trapezoidal.
    profile_type: u8,
}

/// The result of executing a unicast-style instruction: the ERR byte and the parameters.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct Outcome {
    pub error: u8,
    pub params: Vec<u8>,
}

/// A simulated servo. Its `&self` methods are the read-only view tests use.
#[derive(Clone, Debug)]
pub struct Servo {
    model: Model,
    table: &'static ControlTable,
    firmware: u8,
    mem: Vec<u8>,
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
}

impl Servo {
    /// A freshly powered servo. `baud_index` is its Baud Rate (8) value.
    pub(crate) fn new(setup: &ServoSetup, baud_index: u8, now_ns: u64) -> Servo {
        let table = setup.model.table();
        let mut servo = Servo {
            model: setup.model,
            table,
            firmware: setup.firmware,
            mem: Vec::new(),
            pos: f64::from(setup.initial_position_ticks),
            vel: 0.0,
            stepped_ns: now_ns - now_ns % STEP_NS,
            now_ns,
            plan: Plan {
                target: f64::from(setup.initial_position_ticks),
                vmax: 0.0,
                accel: f64::INFINITY,
                profile_type: 0,
            },
            velocity_target: 0.0,
            velocity_accel: f64::INFINITY,
            last_instruction_ns: now_ns,
            watchdog_expired_at: None,
            registered: None,
            backup: None,
            boot_ns: now_ns,
        };
        servo.mem = servo.factory_defaults();
        servo.set(addr::ID, i64::from(setup.id));
        servo.set(addr::BAUD_RATE, i64::from(baud_index));
        servo.set(addr::RETURN_DELAY_TIME, i64::from(setup.return_delay_time));
        // Power-on keeps the multi-turn count the setup asked for.
        servo.boot(now_ns, false);
        servo
    }

    // ----- read-only view -----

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
        self.get(addr::TORQUE_ENABLE) == 1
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

    /// The item starting at `address`, decoded (live items included).
    #[must_use]
    pub fn register(&self, address: u16) -> Option<i64> {
        let item = self.table.item(address)?;
        Some(self.live_value(item.addr).unwrap_or_else(|| self.get(item.addr)))
    }

    /// Raw bytes as a Read would return them, without the Read's error checks (indirect data
    /// resolved). `None` past the end of the table.
    #[must_use]
    pub fn peek(&self, address: u16, len: u16) -> Option<Vec<u8>> {
        let end = usize::from(address) + usize::from(len);
        if end > usize::from(self.table.len()) {
            return None;
        }
        let mut mem = self.mem.clone();
        self.write_live(&mut mem);
        Some((address..address + len).map(|a| mem[self.resolve(a)]).collect())
    }

    // ----- test controls -----

    /// Writes bytes straight into the table, bypassing access and range checks, then applies
    /// the side effects of the items it touched (torque, goals, watchdog).
    pub fn poke(&mut self, address: u16, bytes: &[u8]) {
        let start = usize::from(address).min(self.mem.len());
        let end = (start + bytes.len()).min(self.mem.len());
        let old = self.mem.clone();
        self.mem[start..end].copy_from_slice(&bytes[..end - start]);
        let touched: Vec<u16> =
            (start..end).filter_map(|a| self.table.item_at(a as u16).map(|item| item.addr)).collect();
        let now = self.now_ns;
        self.apply_side_effects(&old, &touched, now);
    }

    /// Moves the shaft as an external force would (torque off, or a hand on the horn).
    pub fn set_present_position(&mut self, ticks: f64) {
        self.pos = ticks - self.get(addr::HOMING_OFFSET) as f64;
        self.vel = 0.0;
    }

    /// Sets Hardware Error Status bits; a bit also in Shutdown (63) clears Torque Enable.
    pub fn raise_hardware_error(&mut self, bits: u8) {
        self.mem[usize::from(addr::HARDWARE_ERROR_STATUS)] |= bits;
        if self.get(addr::SHUTDOWN) as u8 & bits != 0 {
            self.torque_off();
        }
    }

    // ----- bus-facing behaviour -----

    pub(crate) fn return_delay_ns(&self) -> u64 {
        u64::from(self.mem[usize::from(addr::RETURN_DELAY_TIME)]) * RETURN_DELAY_UNIT_NS
    }

    /// The servo listens to Protocol 2.0 (Protocol Type 2).
    pub(crate) fn speaks_protocol2(&self) -> bool {
        self.mem[usize::from(addr::PROTOCOL_TYPE)] == 2
    }

    pub(crate) fn supports_fast_read(&self) -> bool {
        self.firmware >= self.model.fast_read_min_firmware()
    }

    fn alert_bits(&self) -> u8 {
        if self.alert() { ALERT } else { 0 }
    }

    /// A valid instruction packet for this servo (its ID or broadcast) arrived at `at_ns`.
    pub(crate) fn note_instruction(&mut self, at_ns: u64) {
        self.last_instruction_ns = at_ns;
    }

    /// Integrates motion and runs the Bus Watchdog up to `t_ns`.
    pub(crate) fn advance_to(&mut self, t_ns: u64) {
        loop {
            let next = self.stepped_ns + STEP_NS;
            if next > t_ns {
                break;
            }
            if self.at_rest() {
                let last_grid = t_ns - t_ns % STEP_NS;
                match self.watchdog_deadline().map(grid_ceil) {
                    Some(grid) if grid <= last_grid => {
                        if grid > next {
                            self.stepped_ns = grid - STEP_NS;
                        }
                    }
                    _ => {
                        self.stepped_ns = last_grid;
                        break;
                    }
                }
            }
            let at = self.stepped_ns + STEP_NS;
            self.step(STEP_S);
            self.stepped_ns = at;
            if let Some(deadline) = self.watchdog_deadline()
                && at >= deadline
            {
                self.expire_watchdog(at);
            }
        }
        self.now_ns = self.now_ns.max(t_ns);
    }

    /// Executes a unicast-style instruction (the bus handles Sync and Bulk ones).
    pub(crate) fn execute(&mut self, request: &Request, t_ns: u64) -> Outcome {
        let result = match request {
            Request::Ping => {
                let mut params = self.model.number().to_le_bytes().to_vec();
                params.push(self.firmware);
                Ok(params)
            }
            Request::Read { addr, len } => self.read(*addr, *len),
            Request::Write { addr, data } => self.write(*addr, data, t_ns).map(|()| Vec::new()),
            Request::RegWrite { addr, data } => self.reg_write(*addr, data).map(|()| Vec::new()),
            Request::Action => match self.registered.take() {
                Some((address, data)) => self.write(address, &data, t_ns).map(|()| Vec::new()),
                None => Err(ErrorCode::InstructionError),
            },
            Request::Reboot => {
                // The reply goes out before the reboot, with the alert it still has.
                let alert = self.alert_bits();
                self.reboot(t_ns);
                return Outcome { error: alert, params: Vec::new() };
            }
            Request::FactoryReset { option } => {
                let alert = self.alert_bits();
                return match self.factory_reset(*option, t_ns) {
                    Ok(()) => Outcome { error: alert, params: Vec::new() },
                    Err(e) => Outcome { error: alert | e.code(), params: Vec::new() },
                };
            }
            Request::Clear { option, key_ok } => self.clear(*option, *key_ok).map(|()| Vec::new()),
            Request::Backup { option, key_ok } if self.supports_fast_read() => {
                let alert = self.alert_bits();
                let result = self.backup(*option, *key_ok, t_ns);
                return Outcome {
                    error: alert | result.err().map_or(0, ErrorCode::code),
                    params: Vec::new(),
                };
            }
            _ => Err(ErrorCode::InstructionError),
        };
        match result {
            Ok(params) => Outcome { error: self.alert_bits(), params },
            Err(e) => Outcome { error: self.alert_bits() | e.code(), params: Vec::new() },
        }
    }

    /// ERR byte for an error the servo reports about a packet (CRC Error), alert included.
    pub(crate) fn error_byte(&self, error: ErrorCode) -> u8 {
        self.alert_bits() | error.code()
    }

    /// ERR byte of a successful read, alert included.
    pub(crate) fn ok_byte(&self) -> u8 {
        self.alert_bits()
    }

    /// Read (0x02): `len` bytes from `address`.
    pub(crate) fn read(&mut self, address: u16, len: u16) -> Result<Vec<u8>, ErrorCode> {
        if len == 0 {
            return Err(ErrorCode::DataLengthError);
        }
        if usize::from(address) + usize::from(len) > usize::from(self.table.len()) {
            return Err(ErrorCode::AccessError);
        }
        self.refresh_live();
        Ok((address..address + len).map(|a| self.mem[self.resolve(a)]).collect())
    }

    /// Write (0x03): validates every item the bytes touch, then applies them all or none.
    pub(crate) fn write(&mut self, address: u16, data: &[u8], t_ns: u64) -> Result<(), ErrorCode> {
        let (staged, touched) = self.stage_write(address, data)?;
        let old = std::mem::replace(&mut self.mem, staged);
        if old[usize::from(addr::BUS_WATCHDOG)] == BUS_WATCHDOG_ERROR
            && self.mem[usize::from(addr::BUS_WATCHDOG)] != 0
        {
            // Only 0 clears a Bus Watchdog Error; other values are ignored meanwhile.
            self.mem[usize::from(addr::BUS_WATCHDOG)] = BUS_WATCHDOG_ERROR;
        }
        self.apply_side_effects(&old, &touched, t_ns);
        Ok(())
    }

    fn reg_write(&mut self, address: u16, data: &[u8]) -> Result<(), ErrorCode> {
        self.stage_write(address, data)?;
        self.registered = Some((address, data.to_vec()));
        Ok(())
    }

    /// The table as it would be after the write, and the items touched (by start address).
    fn stage_write(&self, address: u16, data: &[u8]) -> Result<(Vec<u8>, Vec<u16>), ErrorCode> {
        if data.is_empty() {
            return Err(ErrorCode::DataLengthError);
        }
        if usize::from(address) + data.len() > usize::from(self.table.len()) {
            return Err(ErrorCode::AccessError);
        }
        let mut staged = self.mem.clone();
        // (item start, bytes of it covered)
        let mut covered: Vec<(u16, u8)> = Vec::new();
        for (offset, &byte) in data.iter().enumerate() {
            let physical = self.resolve(address + offset as u16);
            let item = self.table.item_at(physical as u16).ok_or(ErrorCode::AccessError)?;
            staged[physical] = byte;
            let bit = 1u8 << (physical as u16 - item.addr);
            match covered.iter_mut().find(|(start, _)| *start == item.addr) {
                Some((_, mask)) => *mask |= bit,
                None => covered.push((item.addr, bit)),
            }
        }
        covered.sort_by_key(|&(start, _)| start);
        let items: Vec<&Item> = covered.iter().filter_map(|&(start, _)| self.table.item(start)).collect();
        let torque_on = self.torque_enabled();
        for item in &items {
            if item.access == Access::ReadOnly || (item.area == Area::Eeprom && torque_on) {
                return Err(ErrorCode::AccessError);
            }
        }
        for (item, &(_, mask)) in items.iter().zip(&covered) {
            let full = ((1u16 << item.size) - 1) as u8;
            if mask != full {
                return Err(ErrorCode::DataLengthError);
            }
        }
        for item in &items {
            let value = item.decode(&staged[span(item)]);
            self.check_value(item, value, &staged)?;
        }
        Ok((staged, covered.iter().map(|&(start, _)| start).collect()))
    }

    fn check_value(&self, item: &Item, value: i64, staged: &[u8]) -> Result<(), ErrorCode> {
        let is_goal = matches!(
            item.addr,
            addr::GOAL_PWM | addr::GOAL_CURRENT | addr::GOAL_VELOCITY | addr::GOAL_POSITION
        );
        if is_goal && self.watchdog_expired() {
            return Err(ErrorCode::DataRangeError);
        }
        let staged_value = |a: u16| self.table.item(a).map_or(0, |item| item.decode(&staged[span(item)]));
        let ok = match item.range {
            ValueRange::Any => true,
            ValueRange::Fixed(low, high) => (low..=high).contains(&value),
            ValueRange::Mask(mask) => value & !i64::from(mask) == 0,
            ValueRange::OneOf(values) => values.contains(&value),
            ValueRange::SecondaryId => (0..=252).contains(&value) || value == 255,
            ValueRange::SymmetricLimit(limit_addr) => {
                if value.abs() > staged_value(limit_addr) {
                    return Err(ErrorCode::DataLimitError);
                }
                true
            }
            ValueRange::GoalPosition => {
                let mode = staged_value(addr::OPERATING_MODE) as u8;
                if mode == operating_mode::POSITION {
                    let low = staged_value(addr::MIN_POSITION_LIMIT);
                    let high = staged_value(addr::MAX_POSITION_LIMIT);
                    if !(low..=high).contains(&value) {
                        return Err(ErrorCode::DataLimitError);
                    }
                    true
                } else {
                    value.abs() <= EXTENDED_GOAL_LIMIT
                }
            }
        };
        if ok { Ok(()) } else { Err(ErrorCode::DataRangeError) }
    }

    fn apply_side_effects(&mut self, old: &[u8], touched: &[u16], t_ns: u64) {
        let old_value =
            |a: u16| -> i64 { self.table.item(a).map_or(0, |item| item.decode(&old[span(item)])) };
        for &item_addr in touched {
            match item_addr {
                addr::TORQUE_ENABLE => {
                    let (was, now) = (old_value(addr::TORQUE_ENABLE), self.get(addr::TORQUE_ENABLE));
                    self.set(addr::TORQUE_ENABLE, was);
                    match (was, now) {
                        (0, 1) => self.torque_on(t_ns),
                        (1, 0) => self.torque_off(),
                        _ => {}
                    }
                }
                addr::GOAL_POSITION | addr::GOAL_VELOCITY | addr::GOAL_PWM | addr::GOAL_CURRENT => {
                    let by_goal = self.get(addr::DRIVE_MODE) & DRIVE_MODE_TORQUE_ON_BY_GOAL != 0;
                    if !self.torque_enabled() && by_goal && self.supports_fast_read() {
                        self.torque_on(t_ns);
                    } else if self.torque_enabled() {
                        self.replan();
                    }
                }
                addr::BUS_WATCHDOG => match self.get(addr::BUS_WATCHDOG) as u8 {
                    0 => self.watchdog_expired_at = None,
                    BUS_WATCHDOG_ERROR => {}
                    _ => self.last_instruction_ns = t_ns,
                },
                addr::OPERATING_MODE if old_value(addr::OPERATING_MODE) != self.get(addr::OPERATING_MODE) => {
                    if self.operating_mode() == operating_mode::POSITION {
                        self.pos = self.pos.rem_euclid(TICKS_PER_REV);
                    }
                    self.hold_present();
                }
                _ => {}
            }
        }
    }

    fn torque_on(&mut self, t_ns: u64) {
        if self.hardware_error() & self.get(addr::SHUTDOWN) as u8 != 0 {
            // A tripped shutdown keeps torque off until a reboot.
            return;
        }
        self.set(addr::TORQUE_ENABLE, 1);
        self.last_instruction_ns = t_ns;
        self.replan();
    }

    fn torque_off(&mut self) {
        self.set(addr::TORQUE_ENABLE, 0);
        self.vel = 0.0;
    }

    /// Goal := present, standing still.
    fn hold_present(&mut self) {
        self.set(addr::GOAL_POSITION, i64::from(self.present_position()));
        self.set(addr::GOAL_VELOCITY, 0);
        self.vel = 0.0;
        self.replan();
    }

    fn is_position_mode(&self) -> bool {
        matches!(
            self.operating_mode(),
            operating_mode::POSITION
                | operating_mode::EXTENDED_POSITION
                | operating_mode::CURRENT_BASED_POSITION
        )
    }

    fn velocity_cap(&self) -> f64 {
        let limit = self.get(addr::VELOCITY_LIMIT);
        let limit =
            if limit > 0 { limit } else { self.table.item(addr::VELOCITY_LIMIT).map_or(200, |i| i.default) };
        limit as f64 * VELOCITY_UNIT_TICKS_PER_S
    }

    /// Recomputes the profile from the goal and profile registers.
    fn replan(&mut self) {
        let cap = self.velocity_cap();
        let profile_velocity = self.get(addr::PROFILE_VELOCITY);
        let profile_acceleration = self.get(addr::PROFILE_ACCELERATION);
        let time_based = self.get(addr::DRIVE_MODE) & DRIVE_MODE_TIME_BASED != 0;
        let target = (self.get(addr::GOAL_POSITION) - self.get(addr::HOMING_OFFSET)) as f64;
        let distance = (target - self.pos).abs();
        let (vmax, accel, profile_type) = if time_based {
            let total_ms = profile_velocity as f64;
            let accel_ms = (profile_acceleration as f64).min(total_ms / 2.0);
            if total_ms == 0.0 {
                (cap, f64::INFINITY, 0)
            } else {
                let cruise_s = (total_ms - accel_ms) / 1000.0;
                let vmax = if distance > 0.0 { (distance / cruise_s).min(cap) } else { cap };
                if accel_ms == 0.0 {
                    (vmax, f64::INFINITY, 1)
                } else {
                    let kind = if accel_ms * 2.0 == total_ms { 2 } else { 3 };
                    (vmax, vmax / (accel_ms / 1000.0), kind)
                }
            }
        } else {
            let vmax = if profile_velocity == 0 {
                cap
            } else {
                (profile_velocity as f64 * VELOCITY_UNIT_TICKS_PER_S).min(cap)
            };
            if profile_velocity == 0 {
                let accel = if profile_acceleration == 0 {
                    f64::INFINITY
                } else {
                    profile_acceleration as f64 * ACCELERATION_UNIT_TICKS_PER_S2
                };
                (vmax, accel, 0)
            } else if profile_acceleration == 0 {
                (vmax, f64::INFINITY, 1)
            } else {
                let accel = profile_acceleration as f64 * ACCELERATION_UNIT_TICKS_PER_S2;
                let kind = if distance < vmax * vmax / accel { 2 } else { 3 };
                (vmax, accel, kind)
            }
        };
        self.plan = Plan { target, vmax, accel, profile_type };
        let goal_velocity = self.get(addr::GOAL_VELOCITY) as f64 * VELOCITY_UNIT_TICKS_PER_S;
        self.velocity_target = goal_velocity.clamp(-cap, cap);
        self.velocity_accel = if time_based {
            if profile_acceleration == 0 {
                f64::INFINITY
            } else {
                (self.velocity_target - self.vel).abs() / (profile_acceleration as f64 / 1000.0)
            }
        } else if profile_acceleration == 0 {
            f64::INFINITY
        } else {
            profile_acceleration as f64 * ACCELERATION_UNIT_TICKS_PER_S2
        };
    }

    fn profile_ongoing(&self) -> bool {
        self.torque_enabled() && self.is_position_mode() && (self.pos != self.plan.target || self.vel != 0.0)
    }

    fn at_rest(&self) -> bool {
        if !self.torque_enabled() {
            return self.vel == 0.0;
        }
        if self.is_position_mode() {
            self.pos == self.plan.target && self.vel == 0.0
        } else if self.operating_mode() == operating_mode::VELOCITY {
            self.vel == 0.0 && self.velocity_target == 0.0
        } else {
            self.vel == 0.0
        }
    }

    fn step(&mut self, dt: f64) {
        if !self.torque_enabled() {
            self.vel = 0.0;
        } else if self.is_position_mode() {
            self.step_position(dt);
        } else if self.operating_mode() == operating_mode::VELOCITY {
            let target = self.velocity_target;
            let accel = self.velocity_accel;
            self.vel = if accel.is_infinite() {
                target
            } else {
                self.vel + (target - self.vel).clamp(-accel * dt, accel * dt)
            };
            self.pos += self.vel * dt;
        } else {
            // Current and PWM control need a load model; the shaft stays where it is.
            self.vel = 0.0;
        }
    }

    fn step_position(&mut self, dt: f64) {
        let Plan { target, vmax, accel, .. } = self.plan;
        let d = target - self.pos;
        if d.abs() < 1e-9 && self.vel.abs() < 1e-9 {
            self.pos = target;
            self.vel = 0.0;
            return;
        }
        let direction = if d > 0.0 {
            1.0
        } else if d < 0.0 {
            -1.0
        } else {
            0.0
        };
        if accel.is_infinite() {
            self.vel = direction * vmax.min(d.abs() / dt);
        } else {
            // Fastest speed from which steps of decelerating by accel·dt still stop within d:
            // v²/(2a) + v·dt/2 = d. (The continuous √(2ad) would arrive several steps early.)
            let stopping_speed = accel * (-dt / 2.0 + (dt * dt / 4.0 + 2.0 * d.abs() / accel).sqrt());
            let desired = direction * vmax.min(stopping_speed);
            self.vel += (desired - self.vel).clamp(-accel * dt, accel * dt);
        }
        let next = self.pos + self.vel * dt;
        let crossed = (d > 0.0 && next >= target) || (d < 0.0 && next <= target);
        if crossed || (target - next).abs() < 1e-9 {
            self.pos = target;
            self.vel = 0.0;
        } else {
            self.pos = next;
        }
    }

    fn watchdog_deadline(&self) -> Option<u64> {
        let period = self.mem[usize::from(addr::BUS_WATCHDOG)];
        if period == 0 || period == BUS_WATCHDOG_ERROR || !self.torque_enabled() {
            return None;
        }
        Some(self.last_instruction_ns + u64::from(period) * BUS_WATCHDOG_UNIT_NS)
    }

    fn expire_watchdog(&mut self, at_ns: u64) {
        // Stops at once: profile velocity and acceleration are applied as 0 (e-manual).
        self.hold_present();
        self.mem[usize::from(addr::BUS_WATCHDOG)] = BUS_WATCHDOG_ERROR;
        self.watchdog_expired_at = Some(at_ns);
    }

    pub(crate) fn reboot(&mut self, t_ns: u64) {
        let table = self.table;
        let defaults = self.factory_defaults();
        for item in table.items().iter().filter(|i| i.area == Area::Ram) {
            let s = span(item);
            self.mem[s.clone()].copy_from_slice(&defaults[s]);
        }
        self.boot(t_ns, true);
    }

    fn factory_reset(&mut self, option: u8, t_ns: u64) -> Result<(), ErrorCode> {
        let (keep_id, keep_baud) = match option {
            0xFF => (false, false),
            0x01 => (true, false),
            0x02 => (true, true),
            _ => return Err(ErrorCode::DataRangeError),
        };
        let (id, baud) = (self.get(addr::ID), self.get(addr::BAUD_RATE));
        self.mem = self.factory_defaults();
        if keep_id {
            self.set(addr::ID, id);
        }
        if keep_baud {
            self.set(addr::BAUD_RATE, baud);
        }
        self.boot(t_ns, true);
        Ok(())
    }

    fn clear(&mut self, option: u8, key_ok: bool) -> Result<(), ErrorCode> {
        if option != 0x01 || !key_ok {
            return Err(ErrorCode::DataRangeError);
        }
        if self.vel != 0.0 || self.profile_ongoing() {
            return Err(ErrorCode::ResultFail);
        }
        self.pos = self.pos.rem_euclid(TICKS_PER_REV);
        self.hold_present();
        Ok(())
    }

    fn backup(&mut self, option: u8, key_ok: bool, t_ns: u64) -> Result<(), ErrorCode> {
        if !key_ok || !matches!(option, 0x01 | 0x02) {
            return Err(ErrorCode::DataRangeError);
        }
        if self.torque_enabled() {
            return Err(ErrorCode::ResultFail);
        }
        if option == 0x01 {
            self.backup = Some(self.mem.clone());
            return Ok(());
        }
        let Some(saved) = self.backup.clone() else {
            return Err(ErrorCode::ResultFail);
        };
        let table = self.table;
        for item in table.items().iter().filter(|i| i.area == Area::Eeprom && i.access == Access::ReadWrite) {
            let s = span(item);
            self.mem[s.clone()].copy_from_slice(&saved[s]);
        }
        self.reboot(t_ns);
        Ok(())
    }

    /// Power-on or reboot: torque off, errors cleared, goals at the present state.
    fn boot(&mut self, t_ns: u64, wrap_turns: bool) {
        if wrap_turns {
            // The absolute encoder knows one revolution; multi-turn counts are lost.
            self.pos = self.pos.rem_euclid(TICKS_PER_REV);
        }
        self.vel = 0.0;
        self.registered = None;
        self.watchdog_expired_at = None;
        self.boot_ns = t_ns;
        self.last_instruction_ns = t_ns;
        self.mem[usize::from(addr::HARDWARE_ERROR_STATUS)] = 0;
        self.set(addr::TORQUE_ENABLE, 0);
        self.set(addr::BUS_WATCHDOG, 0);
        let pwm_limit = self.get(addr::PWM_LIMIT);
        self.set(addr::GOAL_PWM, pwm_limit);
        if self.table.item(addr::CURRENT_LIMIT).is_some() {
            let current_limit = self.get(addr::CURRENT_LIMIT);
            self.set(addr::GOAL_CURRENT, current_limit);
        }
        let startup = self.get(addr::STARTUP_CONFIGURATION);
        if startup & STARTUP_RESTORE_RAM != 0
            && let Some(saved) = self.backup.clone()
        {
            let table = self.table;
            let indirect = table.items().iter().filter(|i| i.name == "Indirect Address");
            for address in BACKED_UP_RAM.into_iter().chain(indirect.map(|i| i.addr)) {
                if let Some(item) = table.item(address) {
                    let s = span(item);
                    self.mem[s.clone()].copy_from_slice(&saved[s]);
                }
            }
        }
        self.hold_present();
        if startup & STARTUP_TORQUE_ON != 0 {
            self.torque_on(t_ns);
        }
    }

    fn factory_defaults(&self) -> Vec<u8> {
        let mut mem = vec![0u8; usize::from(self.table.len())];
        for item in self.table.items() {
            mem[span(item)].copy_from_slice(&item.encode(item.default));
        }
        mem[usize::from(addr::FIRMWARE_VERSION)] = self.firmware;
        mem
    }

    /// Address actually read or written for `address`: Indirect Data follows its Indirect
    /// Address (one level; pointing at another Indirect Data reads the byte itself).
    fn resolve(&self, address: u16) -> usize {
        if let Some(indirect) = self.table.indirect_address_for(address) {
            let target = self.get(indirect);
            if let Ok(target) = u16::try_from(target)
                && target < self.table.len()
                && self.table.indirect_address_for(target).is_none()
            {
                return usize::from(target);
            }
        }
        usize::from(address)
    }

    fn live_value(&self, address: u16) -> Option<i64> {
        let value = match address {
            addr::REGISTERED_INSTRUCTION => i64::from(self.registered.is_some()),
            addr::REALTIME_TICK => (self.now_ns.saturating_sub(self.boot_ns) / 1_000_000 % 32_768) as i64,
            addr::MOVING => i64::from(self.moving()),
            addr::MOVING_STATUS => i64::from(self.moving_status()),
            addr::PRESENT_PWM | addr::PRESENT_CURRENT => 0,
            addr::PRESENT_VELOCITY | addr::VELOCITY_TRAJECTORY => i64::from(self.present_velocity()),
            addr::PRESENT_POSITION | addr::POSITION_TRAJECTORY => i64::from(self.present_position()),
            addr::PRESENT_INPUT_VOLTAGE => i64::from(self.model.supply_voltage()),
            addr::PRESENT_TEMPERATURE => TEMPERATURE_C,
            addr::BACKUP_READY => i64::from(self.backup.is_some()),
            _ => return None,
        };
        Some(value)
    }

    fn moving_status(&self) -> u8 {
        if !self.is_position_mode() {
            return 0;
        }
        let mut status = 0;
        if self.present_position() == self.goal_position() {
            status |= 0x01;
        }
        if self.profile_ongoing() {
            status |= 0x02;
        }
        status | (self.plan.profile_type << 4)
    }

    fn write_live(&self, mem: &mut [u8]) {
        for &address in &LIVE_ITEMS {
            if let (Some(item), Some(value)) = (self.table.item(address), self.live_value(address)) {
                mem[span(item)].copy_from_slice(&value.to_le_bytes()[..usize::from(item.size)]);
            }
        }
    }

    /// Writes the live items into the table before a read.
    fn refresh_live(&mut self) {
        for &address in &LIVE_ITEMS {
            if let (Some(item), Some(value)) = (self.table.item(address), self.live_value(address)) {
                let s = span(item);
                let size = usize::from(item.size);
                self.mem[s].copy_from_slice(&value.to_le_bytes()[..size]);
            }
        }
    }

    fn get(&self, address: u16) -> i64 {
        self.table.item(address).map_or(0, |item| item.decode(&self.mem[span(item)]))
    }

    fn set(&mut self, address: u16, value: i64) {
        if let Some(item) = self.table.item(address) {
            self.mem[span(item)].copy_from_slice(&item.encode(value));
        }
    }
}

fn span(item: &Item) -> std::ops::Range<usize> {
    usize::from(item.addr)..usize::from(item.addr) + usize::from(item.size)
}

fn grid_ceil(t_ns: u64) -> u64 {
    t_ns.div_ceil(STEP_NS) * STEP_NS
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
