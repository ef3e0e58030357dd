//! Control tables of the simulated models, from the ROBOTIS e-manual pages of the XM430-W350
//! (Model Number 1020), XL430-W250 (1060) and XL330-M288 (1200): addresses, sizes, EEPROM or
//! RAM, access, initial values and value ranges.
//!
//! Items whose initial value the manual gives as "-" are set when the servo boots (goal
//! position = present position, goal PWM/current = their limits, goal velocity = 0).

use std::fmt;
use std::str::FromStr;
use std::sync::OnceLock;

/// Addresses of the items the simulator gives behaviour to (widths in comments).
pub mod addr {
    pub const MODEL_NUMBER: u16 = 0; // 2
    pub const MODEL_INFORMATION: u16 = 2; // 4
    pub const FIRMWARE_VERSION: u16 = 6; // 1
    pub const ID: u16 = 7; // 1
    pub const BAUD_RATE: u16 = 8; // 1
    pub const RETURN_DELAY_TIME: u16 = 9; // 1, unit 2 µs
    pub const DRIVE_MODE: u16 = 10; // 1
    pub const OPERATING_MODE: u16 = 11; // 1
    pub const SECONDARY_ID: u16 = 12; // 1
    pub const PROTOCOL_TYPE: u16 = 13; // 1
    pub const HOMING_OFFSET: u16 = 20; // 4
    pub const MOVING_THRESHOLD: u16 = 24; // 4, unit 0.229 rpm
    pub const TEMPERATURE_LIMIT: u16 = 31; // 1
    pub const MAX_VOLTAGE_LIMIT: u16 = 32; // 2
    pub const MIN_VOLTAGE_LIMIT: u16 = 34; // 2
    pub const PWM_LIMIT: u16 = 36; // 2
    pub const CURRENT_LIMIT: u16 = 38; // 2 (not on the XL430-W250)
    pub const VELOCITY_LIMIT: u16 = 44; // 4, unit 0.229 rpm
    pub const MAX_POSITION_LIMIT: u16 = 48; // 4
    pub const MIN_POSITION_LIMIT: u16 = 52; // 4
    pub const STARTUP_CONFIGURATION: u16 = 60; // 1
    pub const PWM_SLOPE: u16 = 62; // 1 (XL330-M288 only)
    pub const SHUTDOWN: u16 = 63; // 1
    pub const TORQUE_ENABLE: u16 = 64; // 1
    pub const LED: u16 = 65; // 1
    pub const STATUS_RETURN_LEVEL: u16 = 68; // 1
    pub const REGISTERED_INSTRUCTION: u16 = 69; // 1
    pub const HARDWARE_ERROR_STATUS: u16 = 70; // 1
    pub const VELOCITY_I_GAIN: u16 = 76; // 2
    pub const VELOCITY_P_GAIN: u16 = 78; // 2
    pub const POSITION_D_GAIN: u16 = 80; // 2
    pub const POSITION_I_GAIN: u16 = 82; // 2
    pub const POSITION_P_GAIN: u16 = 84; // 2
    pub const FEEDFORWARD_2ND_GAIN: u16 = 88; // 2
    pub const FEEDFORWARD_1ST_GAIN: u16 = 90; // 2
    pub const BUS_WATCHDOG: u16 = 98; // 1, unit 20 ms
    pub const GOAL_PWM: u16 = 100; // 2
    pub const GOAL_CURRENT: u16 = 102; // 2 (not on the XL430-W250)
    pub const GOAL_VELOCITY: u16 = 104; // 4
    pub const PROFILE_ACCELERATION: u16 = 108; // 4, unit 214.577 rev/min² (or ms)
    pub const PROFILE_VELOCITY: u16 = 112; // 4, unit 0.229 rpm (or ms)
    pub const GOAL_POSITION: u16 = 116; // 4
    pub const REALTIME_TICK: u16 = 120; // 2, ms
    pub const MOVING: u16 = 122; // 1
    pub const MOVING_STATUS: u16 = 123; // 1
    pub const PRESENT_PWM: u16 = 124; // 2
    pub const PRESENT_CURRENT: u16 = 126; // 2 (Present Load on the XL430-W250)
    pub const PRESENT_VELOCITY: u16 = 128; // 4
    pub const PRESENT_POSITION: u16 = 132; // 4
    pub const VELOCITY_TRAJECTORY: u16 = 136; // 4
    pub const POSITION_TRAJECTORY: u16 = 140; // 4
    pub const PRESENT_INPUT_VOLTAGE: u16 = 144; // 2, 0.1 V
    pub const PRESENT_TEMPERATURE: u16 = 146; // 1, °C
    pub const BACKUP_READY: u16 = 147; // 1
    pub const INDIRECT_ADDRESS_1: u16 = 168; // 2 each
}

/// Hardware Error Status (70) bits.
pub mod hardware_error {
    pub const INPUT_VOLTAGE: u8 = 0x01;
    pub const OVERHEATING: u8 = 0x04;
    pub const MOTOR_ENCODER: u8 = 0x08;
    pub const ELECTRICAL_SHOCK: u8 = 0x10;
    pub const OVERLOAD: u8 = 0x20;
}

/// Operating Mode (11) values.
pub mod operating_mode {
    pub const CURRENT: u8 = 0;
    pub const VELOCITY: u8 = 1;
    pub const POSITION: u8 = 3;
    pub const EXTENDED_POSITION: u8 = 4;
    pub const CURRENT_BASED_POSITION: u8 = 5;
    pub const PWM: u8 = 16;
}

/// Bus Watchdog (98) reads this (-1) after it expired.
pub const BUS_WATCHDOG_ERROR: u8 = 0xFF;

/// A servo model the simulator knows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Model {
    Xm430W350,
    Xl430W250,
    Xl330M288,
}

impl Model {
    pub const ALL: [Model; 3] = [Model::Xm430W350, Model::Xl430W250, Model::Xl330M288];

    /// Model Number, control table address 0.
    #[must_use]
    pub fn number(self) -> u16 {
        match self {
            Model::Xm430W350 => 1020,
            Model::Xl430W250 => 1060,
            Model::Xl330M288 => 1200,
        }
    }

    /// The name as ROBOTIS spells it.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Model::Xm430W350 => "XM430-W350",
            Model::Xl430W250 => "XL430-W250",
            Model::Xl330M288 => "XL330-M288",
        }
    }

    /// Parses `XM430-W350`, case-insensitively, also with the `-T`/`-R` interface suffix.
    #[must_use]
    pub fn from_name(name: &str) -> Option<Model> {
        let upper = name.trim().to_ascii_uppercase();
        let base = upper.strip_suffix("-T").or_else(|| upper.strip_suffix("-R")).unwrap_or(&upper);
        Model::ALL.into_iter().find(|m| m.name() == base)
    }

    #[must_use]
    pub fn from_number(number: u16) -> Option<Model> {
        Model::ALL.into_iter().find(|m| m.number() == number)
    }

    /// First firmware version with Fast Sync/Bulk Read, Control Table Backup and Drive Mode's
    /// "Torque On by Goal Update": X430 v45, X330 v46.
    #[must_use]
    pub fn fast_read_min_firmware(self) -> u8 {
        match self {
            Model::Xm430W350 | Model::Xl430W250 => 45,
            Model::Xl330M288 => 46,
        }
    }

    /// Baud rates selected by Baud Rate (8) values 0, 1, 2, …
    #[must_use]
    pub fn baud_rates(self) -> &'static [u32] {
        const X430: [u32; 8] =
            [9_600, 57_600, 115_200, 1_000_000, 2_000_000, 3_000_000, 4_000_000, 4_500_000];
        match self {
            Model::Xm430W350 | Model::Xl430W250 => &X430,
            Model::Xl330M288 => &X430[..7],
        }
    }

    /// The Baud Rate (8) value for `baud`, if the model supports that rate.
    #[must_use]
    pub fn baud_index(self, baud: u32) -> Option<u8> {
        self.baud_rates().iter().position(|&b| b == baud).map(|i| i as u8)
    }

    /// Present Input Voltage (144) the simulated supply gives, 0.1 V units.
    #[must_use]
    pub fn supply_voltage(self) -> u16 {
        match self {
            Model::Xm430W350 => 120,
            Model::Xl430W250 => 111,
            Model::Xl330M288 => 50,
        }
    }

    /// The model's control table.
    #[must_use]
    pub fn table(self) -> &'static ControlTable {
        static TABLES: OnceLock<[ControlTable; 3]> = OnceLock::new();
        let tables = TABLES.get_or_init(|| Model::ALL.map(ControlTable::build));
        &tables[Model::ALL.iter().position(|&m| m == self).unwrap_or(0)]
    }
}

impl fmt::Display for Model {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A model name the simulator does not know.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown servo model `{0}` (known: XM430-W350, XL430-W250, XL330-M288)")]
pub struct UnknownModel(pub String);

impl FromStr for Model {
    type Err = UnknownModel;

    fn from_str(s: &str) -> Result<Model, UnknownModel> {
        Model::from_name(s).ok_or_else(|| UnknownModel(s.to_string()))
    }
}

/// Where an item lives: EEPROM items are locked while Torque Enable is 1.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Area {
    Eeprom,
    Ram,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Access {
    ReadOnly,
    ReadWrite,
}

/// The values an item accepts on write.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ValueRange {
    /// Anything that fits (read-only items).
    Any,
    /// A fixed interval; outside it is Data Range Error.
    Fixed(i64, i64),
    /// Only these bits may be set (Drive Mode, Shutdown, Startup Configuration).
    Mask(u8),
    /// One of a list (Operating Mode, Protocol Type).
    OneOf(&'static [i64]),
    /// `-limit ..= limit` where `limit` is the item at this address (Goal PWM/Current/Velocity);
    /// outside it is Data Limit Error.
    SymmetricLimit(u16),
    /// Goal Position: Min..=Max Position Limit in Position Control Mode (else Data Limit
    /// Error), ±1,048,575 in the extended modes.
    GoalPosition,
    /// Secondary ID: 0..=252, or 255 for none.
    SecondaryId,
}

/// One item of a control table.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Item {
    pub addr: u16,
    pub size: u8,
    pub name: &'static str,
    pub area: Area,
    pub access: Access,
    pub signed: bool,
    /// Initial value (factory default); live and boot-time items are computed instead.
    pub default: i64,
    pub range: ValueRange,
}

impl Item {
    /// Addresses this item occupies.
    #[must_use]
    pub fn span(&self) -> std::ops::Range<u16> {
        self.addr..self.addr + u16::from(self.size)
    }

    /// Decodes this item's little-endian bytes.
    #[must_use]
    pub fn decode(&self, bytes: &[u8]) -> i64 {
        // The widths items have, without a copy of variable length (the motion model decodes
        // registers in every step).
        let unsigned = match *bytes {
            [a] => u64::from(a),
            [a, b] => u64::from(u16::from_le_bytes([a, b])),
            [a, b, c, d] => u64::from(u32::from_le_bytes([a, b, c, d])),
            _ => {
                let mut raw = [0u8; 8];
                raw[..bytes.len()].copy_from_slice(bytes);
                u64::from_le_bytes(raw)
            }
        };
        let bits = u32::from(self.size) * 8;
        if self.signed && bits < 64 && unsigned & (1 << (bits - 1)) != 0 {
            (unsigned | (u64::MAX << bits)) as i64
        } else {
            unsigned as i64
        }
    }

    /// Encodes `value` in this item's width (two's complement, truncated).
    #[must_use]
    pub fn encode(&self, value: i64) -> Vec<u8> {
        value.to_le_bytes()[..usize::from(self.size)].to_vec()
    }
}

/// A block of Indirect Address items and the Indirect Data bytes they redirect.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct IndirectBlock {
    /// Address of the first Indirect Address item (2 bytes each).
    pub address_base: u16,
    /// Address of the first Indirect Data byte.
    pub data_base: u16,
    pub count: u16,
}

/// The control table of one model.
#[derive(Clone, Debug)]
pub struct ControlTable {
    model: Model,
    items: Vec<Item>,
    /// Index into `items` for each address, `u16::MAX` where no item lives.
    by_addr: Vec<u16>,
    indirect: Vec<IndirectBlock>,
}

const NO_ITEM: u16 = u16::MAX;

impl ControlTable {
    #[must_use]
    pub fn model(&self) -> Model {
        self.model
    }

    /// Number of addresses (last address + 1); reads and writes past it are Access Errors.
    #[must_use]
    pub fn len(&self) -> u16 {
        self.by_addr.len() as u16
    }

    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.by_addr.is_empty()
    }

    #[must_use]
    pub fn items(&self) -> &[Item] {
        &self.items
    }

    /// The item covering `addr`, if any.
    #[must_use]
    pub fn item_at(&self, addr: u16) -> Option<&Item> {
        match self.by_addr.get(usize::from(addr)) {
            Some(&index) if index != NO_ITEM => Some(&self.items[usize::from(index)]),
            _ => None,
        }
    }

    /// The item starting at `addr`.
    #[must_use]
    pub fn item(&self, addr: u16) -> Option<&Item> {
        self.item_at(addr).filter(|item| item.addr == addr)
    }

    #[must_use]
    pub fn indirect_blocks(&self) -> &[IndirectBlock] {
        &self.indirect
    }

    /// For an Indirect Data address, the address of the Indirect Address item that redirects it.
    #[must_use]
    pub fn indirect_address_for(&self, data_addr: u16) -> Option<u16> {
        self.indirect.iter().find_map(|block| {
            let n = data_addr.checked_sub(block.data_base)?;
            (n < block.count).then_some(block.address_base + 2 * n)
        })
    }

    fn build(model: Model) -> ControlTable {
        let mut items = base_items(model);
        let (blocks, indirect_range): (&[IndirectBlock], (i64, i64)) = match model {
            Model::Xm430W350 | Model::Xl430W250 => (
                &[
                    IndirectBlock { address_base: 168, data_base: 224, count: 28 },
                    IndirectBlock { address_base: 578, data_base: 634, count: 28 },
                ],
                (64, 661),
            ),
            Model::Xl330M288 => {
                (&[IndirectBlock { address_base: 168, data_base: 208, count: 20 }], (64, 227))
            }
        };
        for block in blocks {
            for n in 0..block.count {
                items.push(Item {
                    addr: block.address_base + 2 * n,
                    size: 2,
                    name: "Indirect Address",
                    area: Area::Ram,
                    access: Access::ReadWrite,
                    signed: false,
                    default: i64::from(block.data_base + n),
                    range: ValueRange::Fixed(indirect_range.0, indirect_range.1),
                });
                items.push(Item {
                    addr: block.data_base + n,
                    size: 1,
                    name: "Indirect Data",
                    area: Area::Ram,
                    access: Access::ReadWrite,
                    signed: false,
                    default: 0,
                    range: ValueRange::Any,
                });
            }
        }
        items.sort_by_key(|item| item.addr);
        let end = items.iter().map(|item| item.span().end).max().unwrap_or(0);
        let mut by_addr = vec![NO_ITEM; usize::from(end)];
        for (index, item) in items.iter().enumerate() {
            for a in item.span() {
                debug_assert_eq!(by_addr[usize::from(a)], NO_ITEM, "{model}: overlap at {a}");
                by_addr[usize::from(a)] = index as u16;
            }
        }
        ControlTable { model, items, by_addr, indirect: blocks.to_vec() }
    }
}

/// Per-model differences in the table.
struct ModelValues {
    baud_max: i64,
    drive_mode_mask: u8,
    operating_modes: &'static [i64],
    protocol_types: &'static [i64],
    temperature_limit: i64,
    voltage: (i64, i64, i64, i64), // max default, min default, range low, range high
    current_limit: Option<i64>,
    velocity_limit: (i64, i64), // default, range high
    shutdown: i64,
    gains: [i64; 5], // velocity I, velocity P, position D, position I, position P
}

fn model_values(model: Model) -> ModelValues {
    match model {
        Model::Xm430W350 => ModelValues {
            baud_max: 7,
            drive_mode_mask: 0x0D,
            operating_modes: &[0, 1, 3, 4, 5, 16],
            protocol_types: &[1, 2],
            temperature_limit: 80,
            voltage: (160, 95, 95, 160),
            current_limit: Some(1193),
            velocity_limit: (200, 1023),
            shutdown: 52,
            gains: [1920, 100, 0, 0, 800],
        },
        Model::Xl430W250 => ModelValues {
            baud_max: 7,
            drive_mode_mask: 0x0D,
            operating_modes: &[1, 3, 4, 16],
            protocol_types: &[1, 2],
            temperature_limit: 72,
            voltage: (140, 60, 60, 140),
            current_limit: None,
            velocity_limit: (265, 1023),
            shutdown: 52,
            gains: [1000, 100, 4000, 0, 640],
        },
        Model::Xl330M288 => ModelValues {
            baud_max: 6,
            drive_mode_mask: 0x0D,
            operating_modes: &[0, 1, 3, 4, 5, 16],
            protocol_types: &[2, 22],
            temperature_limit: 70,
            voltage: (70, 35, 31, 70),
            current_limit: Some(1750),
            velocity_limit: (445, 2047),
            shutdown: 53,
            gains: [1600, 180, 0, 0, 400],
        },
    }
}

fn base_items(model: Model) -> Vec<Item> {
    use Access::{ReadOnly as R, ReadWrite as RW};
    use Area::{Eeprom as E, Ram as M};
    use ValueRange::{Any, Fixed, GoalPosition, Mask, OneOf, SecondaryId, SymmetricLimit};
    let v = model_values(model);
    let item = |addr, size, name, area, access, signed, default, range| Item {
        addr,
        size,
        name,
        area,
        access,
        signed,
        default,
        range,
    };
    #[rustfmt::skip]
    let mut items = vec![
        item(0, 2, "Model Number", E, R, false, i64::from(model.number()), Any),
        item(2, 4, "Model Information", E, R, false, 0, Any),
        item(6, 1, "Firmware Version", E, R, false, 0, Any),
        item(7, 1, "ID", E, RW, false, 1, Fixed(0, 252)),
        item(8, 1, "Baud Rate", E, RW, false, 1, Fixed(0, v.baud_max)),
        item(9, 1, "Return Delay Time", E, RW, false, 250, Fixed(0, 254)),
        item(10, 1, "Drive Mode", E, RW, false, 0, Mask(v.drive_mode_mask)),
        item(11, 1, "Operating Mode", E, RW, false, 3, OneOf(v.operating_modes)),
        item(12, 1, "Secondary ID", E, RW, false, 255, SecondaryId),
        item(13, 1, "Protocol Type", E, RW, false, 2, OneOf(v.protocol_types)),
        item(20, 4, "Homing Offset", E, RW, true, 0, Fixed(-1_044_479, 1_044_479)),
        item(24, 4, "Moving Threshold", E, RW, false, 10, Fixed(0, 1023)),
        item(31, 1, "Temperature Limit", E, RW, false, v.temperature_limit, Fixed(0, 100)),
        item(32, 2, "Max Voltage Limit", E, RW, false, v.voltage.0, Fixed(v.voltage.2, v.voltage.3)),
        item(34, 2, "Min Voltage Limit", E, RW, false, v.voltage.1, Fixed(v.voltage.2, v.voltage.3)),
        item(36, 2, "PWM Limit", E, RW, false, 885, Fixed(0, 885)),
        item(44, 4, "Velocity Limit", E, RW, false, v.velocity_limit.0, Fixed(0, v.velocity_limit.1)),
        item(48, 4, "Max Position Limit", E, RW, false, 4095, Fixed(0, 4095)),
        item(52, 4, "Min Position Limit", E, RW, false, 0, Fixed(0, 4095)),
        item(60, 1, "Startup Configuration", E, RW, false, 0, Mask(0x03)),
        item(63, 1, "Shutdown", E, RW, false, v.shutdown, Mask(0x3D)),
        item(64, 1, "Torque Enable", M, RW, false, 0, Fixed(0, 1)),
        item(65, 1, "LED", M, RW, false, 0, Fixed(0, 1)),
        item(68, 1, "Status Return Level", M, RW, false, 2, Fixed(0, 2)),
        item(69, 1, "Registered Instruction", M, R, false, 0, Any),
        item(70, 1, "Hardware Error Status", M, R, false, 0, Any),
        item(76, 2, "Velocity I Gain", M, RW, false, v.gains[0], Fixed(0, 16383)),
        item(78, 2, "Velocity P Gain", M, RW, false, v.gains[1], Fixed(0, 16383)),
        item(80, 2, "Position D Gain", M, RW, false, v.gains[2], Fixed(0, 16383)),
        item(82, 2, "Position I Gain", M, RW, false, v.gains[3], Fixed(0, 16383)),
        item(84, 2, "Position P Gain", M, RW, false, v.gains[4], Fixed(0, 16383)),
        item(88, 2, "Feedforward 2nd Gain", M, RW, false, 0, Fixed(0, 16383)),
        item(90, 2, "Feedforward 1st Gain", M, RW, false, 0, Fixed(0, 16383)),
        // Written values 0..=127; reads 0xFF (-1) after expiry. Checked by the servo.
        item(98, 1, "Bus Watchdog", M, RW, false, 0, Fixed(0, 127)),
        item(100, 2, "Goal PWM", M, RW, true, 885, SymmetricLimit(addr::PWM_LIMIT)),
        item(104, 4, "Goal Velocity", M, RW, true, 0, SymmetricLimit(addr::VELOCITY_LIMIT)),
        item(108, 4, "Profile Acceleration", M, RW, false, 0, Fixed(0, 32767)),
        item(112, 4, "Profile Velocity", M, RW, false, 0, Fixed(0, 32767)),
        item(116, 4, "Goal Position", M, RW, true, 0, GoalPosition),
        item(120, 2, "Realtime Tick", M, R, false, 0, Any),
        item(122, 1, "Moving", M, R, false, 0, Any),
        item(123, 1, "Moving Status", M, R, false, 0, Any),
        item(124, 2, "Present PWM", M, R, true, 0, Any),
        item(128, 4, "Present Velocity", M, R, true, 0, Any),
        item(132, 4, "Present Position", M, R, true, 0, Any),
        item(136, 4, "Velocity Trajectory", M, R, true, 0, Any),
        item(140, 4, "Position Trajectory", M, R, true, 0, Any),
        item(144, 2, "Present Input Voltage", M, R, false, 0, Any),
        item(146, 1, "Present Temperature", M, R, false, 0, Any),
        item(147, 1, "Backup Ready", M, R, false, 0, Any),
    ];
    match v.current_limit {
        Some(limit) => {
            items.push(item(38, 2, "Current Limit", E, RW, false, limit, Fixed(0, limit)));
            items.push(item(102, 2, "Goal Current", M, RW, true, limit, SymmetricLimit(addr::CURRENT_LIMIT)));
            items.push(item(126, 2, "Present Current", M, R, true, 0, Any));
        }
        None => items.push(item(126, 2, "Present Load", M, R, true, 0, Any)),
    }
    if model == Model::Xl330M288 {
        items.push(item(62, 1, "PWM Slope", E, RW, false, 140, Fixed(1, 255)));
    }
    items
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn model_numbers_and_names_match_the_e_manual() {
        assert_eq!(Model::Xm430W350.number(), 1020);
        assert_eq!(Model::Xl430W250.number(), 1060);
        assert_eq!(Model::Xl330M288.number(), 1200);
        assert_eq!(Model::from_name("xm430-w350-t"), Some(Model::Xm430W350));
        assert_eq!(Model::from_name("XL330-M288"), Some(Model::Xl330M288));
        assert_eq!(Model::from_name("XM430"), None);
        assert_eq!(Model::from_number(1060), Some(Model::Xl430W250));
        assert!("MX-28".parse::<Model>().is_err());
    }

    #[test]
    fn reference_items_are_where_the_reference_says() {
        // (address, size) from the reference's X-series table.
        let expected = [
            (0, 2),
            (7, 1),
            (8, 1),
            (9, 1),
            (11, 1),
            (44, 4),
            (48, 4),
            (52, 4),
            (63, 1),
            (64, 1),
            (65, 1),
            (68, 1),
            (70, 1),
            (98, 1),
            (108, 4),
            (112, 4),
            (116, 4),
            (122, 1),
            (126, 2),
            (128, 4),
            (132, 4),
            (146, 1),
        ];
        for model in Model::ALL {
            let table = model.table();
            for (a, size) in expected {
                let item = table.item(a).unwrap_or_else(|| panic!("{model}: no item at {a}"));
                assert_eq!(item.size, size, "{model}: {} size", item.name);
            }
            assert_eq!(table.item(0).unwrap().default, i64::from(model.number()));
            assert_eq!(table.item(64).unwrap().area, Area::Ram);
            assert_eq!(table.item(63).unwrap().area, Area::Eeprom);
            assert_eq!(table.item(132).unwrap().access, Access::ReadOnly);
        }
    }

    #[test]
    fn table_ends_and_gaps() {
        assert_eq!(Model::Xm430W350.table().len(), 662);
        assert_eq!(Model::Xl430W250.table().len(), 662);
        assert_eq!(Model::Xl330M288.table().len(), 228);
        let xl430 = Model::Xl430W250.table();
        assert!(xl430.item(38).is_none(), "XL430-W250 has no Current Limit");
        assert!(xl430.item(102).is_none(), "XL430-W250 has no Goal Current");
        assert_eq!(xl430.item(126).unwrap().name, "Present Load");
        assert!(xl430.item_at(66).is_none());
        assert_eq!(xl430.item_at(118).unwrap().addr, 116);
    }

    #[test]
    fn indirect_blocks() {
        let xm = Model::Xm430W350.table();
        assert_eq!(xm.item(168).unwrap().default, 224);
        assert_eq!(xm.item(222).unwrap().default, 251);
        assert_eq!(xm.item(632).unwrap().default, 661);
        assert_eq!(xm.indirect_address_for(224), Some(168));
        assert_eq!(xm.indirect_address_for(661), Some(632));
        assert_eq!(xm.indirect_address_for(223), None);
        let xl330 = Model::Xl330M288.table();
        assert_eq!(xl330.item(168).unwrap().default, 208);
        assert_eq!(xl330.indirect_address_for(227), Some(206));
    }

    #[test]
    fn signed_items_decode_negative_values() {
        let goal = Model::Xm430W350.table().item(116).unwrap();
        assert_eq!(goal.decode(&goal.encode(-1_048_575)), -1_048_575);
        let moving = Model::Xm430W350.table().item(24).unwrap();
        assert_eq!(moving.decode(&[0xFF, 0xFF, 0xFF, 0xFF]), 0xFFFF_FFFF);
    }

    #[test]
    fn baud_indices() {
        assert_eq!(Model::Xm430W350.baud_index(57_600), Some(1));
        assert_eq!(Model::Xm430W350.baud_index(4_500_000), Some(7));
        assert_eq!(Model::Xl330M288.baud_index(4_500_000), None);
        assert_eq!(Model::Xl330M288.baud_index(4_000_000), Some(6));
        assert_eq!(Model::Xm430W350.baud_index(500_000), None);
    }
}
