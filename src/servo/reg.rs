//! X-series control table addresses flinch uses (ROBOTIS e-manual, XM430-W350 / XL430-W250 /
//! XL330-M288 pages). Widths in bytes in the comments.

/// Model Number (2, EEPROM, read-only).
pub const MODEL_NUMBER: u8 = 0;
/// Firmware Version (1, EEPROM, read-only).
pub const FIRMWARE_VERSION: u8 = 6;
/// Return Delay Time (1, EEPROM), 2 µs units.
pub const RETURN_DELAY_TIME: u8 = 9;
/// Operating Mode (1, EEPROM): 3 = position control.
pub const OPERATING_MODE: u8 = 11;
/// Velocity Limit (4, EEPROM), 0.229 rpm units.
pub const VELOCITY_LIMIT: u8 = 44;
/// Max Position Limit (4, EEPROM).
pub const MAX_POSITION_LIMIT: u8 = 48;
/// Min Position Limit (4, EEPROM).
pub const MIN_POSITION_LIMIT: u8 = 52;
/// Torque Enable (1, RAM). EEPROM writes are refused while it is 1.
pub const TORQUE_ENABLE: u8 = 64;
/// Status Return Level (1, RAM): 0 ping only, 1 ping + read, 2 all.
pub const STATUS_RETURN_LEVEL: u8 = 68;
/// Hardware Error Status (1, RAM, read-only).
pub const HARDWARE_ERROR_STATUS: u8 = 70;
/// Bus Watchdog (1, RAM), 20 ms units, 0 = off.
pub const BUS_WATCHDOG: u8 = 98;
/// Profile Acceleration (4, RAM).
pub const PROFILE_ACCELERATION: u8 = 108;
/// Profile Velocity (4, RAM), 0.229 rpm units, 0 = unlimited.
pub const PROFILE_VELOCITY: u8 = 112;
/// Goal Position (4, RAM).
pub const GOAL_POSITION: u8 = 116;
/// Moving (1, RAM, read-only).
pub const MOVING: u8 = 122;
/// Present Velocity (4, RAM, read-only).
pub const PRESENT_VELOCITY: u8 = 128;
/// Present Position (4, RAM, read-only).
pub const PRESENT_POSITION: u8 = 132;
/// Present Temperature (1, RAM, read-only), °C.
pub const PRESENT_TEMPERATURE: u8 = 146;

/// Operating Mode value for position control.
pub const MODE_POSITION: u8 = 3;
/// Status Return Level value: reply to every instruction.
pub const STATUS_RETURN_ALL: u8 = 2;
/// Bus Watchdog unit.
pub const BUS_WATCHDOG_UNIT_MS: u32 = 20;

/// Hardware Error Status bits.
pub mod hw {
    pub const INPUT_VOLTAGE: u8 = 1 << 0;
    pub const OVERHEATING: u8 = 1 << 2;
    pub const ENCODER: u8 = 1 << 3;
    pub const ELECTRICAL_SHOCK: u8 = 1 << 4;
    pub const OVERLOAD: u8 = 1 << 5;

    /// The names of the bits set in a Hardware Error Status value.
    #[must_use]
    pub fn describe(status: u8) -> String {
        let names: Vec<&str> = [
            (INPUT_VOLTAGE, "input voltage"),
            (OVERHEATING, "overheating"),
            (ENCODER, "motor encoder"),
            (ELECTRICAL_SHOCK, "electrical shock"),
            (OVERLOAD, "overload"),
        ]
        .into_iter()
        .filter(|(bit, _)| status & bit != 0)
        .map(|(_, name)| name)
        .collect();
        if names.is_empty() { format!("0x{status:02X}") } else { names.join(", ") }
    }
}
