//! The control table: Read and Write with their access, length and range checks (a write is
//! staged and applied whole or not at all), the side effects of writing Torque Enable, the goals,
//! Bus Watchdog and Operating Mode, Indirect Data, the live items computed from the state, the
//! factory defaults, and the tests' direct view (`register`, `peek`, `poke`).

use super::{Servo, TEMPERATURE_C, TICKS_PER_REV};
use crate::control_table::{Access, Area, BUS_WATCHDOG_ERROR, Item, ValueRange, addr, operating_mode};
use crate::packet::ErrorCode;

/// Goal Position range in the extended position modes.
const EXTENDED_GOAL_LIMIT: i64 = 1_048_575;
const DRIVE_MODE_TORQUE_ON_BY_GOAL: i64 = 0x08;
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

impl Servo {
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
        self.apply_side_effects(&old, touched, now);
    }

    /// Read (0x02): `len` bytes from `address`.
    pub(crate) fn read(&mut self, address: u16, len: u16) -> Result<Vec<u8>, ErrorCode> {
        let mut out = Vec::with_capacity(usize::from(len));
        self.read_into(address, len, &mut out)?;
        Ok(out)
    }

    /// Read (0x02) appending the `len` bytes from `address` to `out`; on an error `out` is left
    /// as it was.
    pub(crate) fn read_into(&mut self, address: u16, len: u16, out: &mut Vec<u8>) -> Result<(), ErrorCode> {
        if len == 0 {
            return Err(ErrorCode::DataLengthError);
        }
        if usize::from(address) + usize::from(len) > usize::from(self.table.len()) {
            return Err(ErrorCode::AccessError);
        }
        out.reserve(usize::from(len));
        // Live items are written into the table as they are read (the others keep whatever the
        // last read of them left: nothing but a read looks at their bytes).
        let mut refreshed = None;
        for a in address..address + len {
            let physical = self.resolve(a);
            if let Some(item) = self.table.item_at(physical as u16)
                && refreshed != Some(item.addr)
            {
                refreshed = Some(item.addr);
                self.refresh_live_item(item);
            }
            out.push(self.mem[physical]);
        }
        Ok(())
    }

    /// Write (0x03): validates every item the bytes touch, then applies them all or none.
    pub(crate) fn write(&mut self, address: u16, data: &[u8], t_ns: u64) -> Result<(), ErrorCode> {
        self.stage_write(address, data)?;
        std::mem::swap(&mut self.mem, &mut self.staged);
        if self.staged[usize::from(addr::BUS_WATCHDOG)] == BUS_WATCHDOG_ERROR
            && self.mem[usize::from(addr::BUS_WATCHDOG)] != 0
        {
            // Only 0 clears a Bus Watchdog Error; other values are ignored meanwhile.
            self.mem[usize::from(addr::BUS_WATCHDOG)] = BUS_WATCHDOG_ERROR;
        }
        let old = std::mem::take(&mut self.staged);
        let covered = std::mem::take(&mut self.covered);
        self.apply_side_effects(&old, covered.iter().map(|&(start, _)| start), t_ns);
        self.staged = old;
        self.covered = covered;
        Ok(())
    }

    pub(super) fn reg_write(&mut self, address: u16, data: &[u8]) -> Result<(), ErrorCode> {
        self.stage_write(address, data)?;
        self.registered = Some((address, data.to_vec()));
        Ok(())
    }

    /// Stages a write: `staged` becomes the table as it would be after it, `covered` the items
    /// it touches (start address and a bit per byte covered), in address order.
    fn stage_write(&mut self, address: u16, data: &[u8]) -> Result<(), ErrorCode> {
        let mut staged = std::mem::take(&mut self.staged);
        let mut covered = std::mem::take(&mut self.covered);
        let result = self.stage_into(address, data, &mut staged, &mut covered);
        self.staged = staged;
        self.covered = covered;
        result
    }

    fn stage_into(
        &self,
        address: u16,
        data: &[u8],
        staged: &mut Vec<u8>,
        covered: &mut Vec<(u16, u8)>,
    ) -> Result<(), ErrorCode> {
        if data.is_empty() {
            return Err(ErrorCode::DataLengthError);
        }
        if usize::from(address) + data.len() > usize::from(self.table.len()) {
            return Err(ErrorCode::AccessError);
        }
        staged.clear();
        staged.extend_from_slice(&self.mem);
        covered.clear();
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
        let items = || covered.iter().filter_map(|&(start, mask)| Some((self.table.item(start)?, mask)));
        let torque_on = self.torque_enabled();
        for (item, _) in items() {
            if item.access == Access::ReadOnly || (item.area == Area::Eeprom && torque_on) {
                return Err(ErrorCode::AccessError);
            }
        }
        for (item, mask) in items() {
            let full = ((1u16 << item.size) - 1) as u8;
            if mask != full {
                return Err(ErrorCode::DataLengthError);
            }
        }
        for (item, _) in items() {
            let value = item.decode(&staged[span(item)]);
            self.check_value(item, value, staged)?;
        }
        Ok(())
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

    fn apply_side_effects(&mut self, old: &[u8], touched: impl IntoIterator<Item = u16>, t_ns: u64) {
        let table = self.table;
        let old_value = |a: u16| -> i64 { table.item(a).map_or(0, |item| item.decode(&old[span(item)])) };
        for item_addr in touched {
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

    pub(super) fn factory_defaults(&self) -> Vec<u8> {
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

    /// Writes `item` into the table if it is a live item.
    fn refresh_live_item(&mut self, item: &Item) {
        if let Some(value) = self.live_value(item.addr) {
            self.mem[span(item)].copy_from_slice(&value.to_le_bytes()[..usize::from(item.size)]);
        }
    }

    pub(super) fn get(&self, address: u16) -> i64 {
        self.table.item(address).map_or(0, |item| item.decode(&self.mem[span(item)]))
    }

    pub(super) fn set(&mut self, address: u16, value: i64) {
        if let Some(item) = self.table.item(address) {
            self.mem[span(item)].copy_from_slice(&item.encode(value));
        }
    }
}

pub(super) fn span(item: &Item) -> std::ops::Range<usize> {
    usize::from(item.addr)..usize::from(item.addr) + usize::from(item.size)
}
