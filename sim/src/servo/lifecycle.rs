//! A servo's life apart from motion: power-on and Reboot (RAM to its defaults, or restored from
//! a backup by Startup Configuration), Factory Reset, Clear (the multi-turn count), Control
//! Table Backup, the Bus Watchdog running out, and hardware errors.

use super::registers::span;
use super::{BUS_WATCHDOG_UNIT_NS, Servo, TICKS_PER_REV};
use crate::control_table::{Access, Area, BUS_WATCHDOG_ERROR, addr};
use crate::packet::ErrorCode;

/// Startup Configuration (60) bits.
const STARTUP_TORQUE_ON: i64 = 0x01;
const STARTUP_RESTORE_RAM: i64 = 0x02;
/// RAM items a Control Table Backup keeps besides the EEPROM (e-manual, Backup 0x20).
const BACKED_UP_RAM: [u16; 9] = [76, 78, 80, 82, 84, 88, 90, 108, 112];

impl Servo {
    /// Sets Hardware Error Status bits; a bit also in Shutdown (63) clears Torque Enable.
    pub fn raise_hardware_error(&mut self, bits: u8) {
        self.mem[usize::from(addr::HARDWARE_ERROR_STATUS)] |= bits;
        if self.get(addr::SHUTDOWN) as u8 & bits != 0 {
            self.torque_off();
        }
    }

    pub(super) fn watchdog_deadline(&self) -> Option<u64> {
        let period = self.mem[usize::from(addr::BUS_WATCHDOG)];
        if period == 0 || period == BUS_WATCHDOG_ERROR || !self.torque_enabled() {
            return None;
        }
        Some(self.last_instruction_ns + u64::from(period) * BUS_WATCHDOG_UNIT_NS)
    }

    pub(super) fn expire_watchdog(&mut self, at_ns: u64) {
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

    pub(super) fn factory_reset(&mut self, option: u8, t_ns: u64) -> Result<(), ErrorCode> {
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

    pub(super) fn clear(&mut self, option: u8, key_ok: bool) -> Result<(), ErrorCode> {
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

    pub(super) fn backup(&mut self, option: u8, key_ok: bool, t_ns: u64) -> Result<(), ErrorCode> {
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
    pub(super) fn boot(&mut self, t_ns: u64, wrap_turns: bool) {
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
}
