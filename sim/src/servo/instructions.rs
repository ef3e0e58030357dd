//! What the bus asks of one servo: a unicast-style instruction executed (Ping, Read, Write, Reg
//! Write and Action, Reboot, Factory Reset, Clear, Backup), the status ERR byte with its Alert
//! bit, and the facts the bus needs about the servo (protocol, return delay, Fast Read).

use super::{RETURN_DELAY_UNIT_NS, Servo};
use crate::control_table::addr;
use crate::packet::{ALERT, ErrorCode, Request};

/// The result of executing a unicast-style instruction: the ERR byte and the parameters.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct Outcome {
    pub error: u8,
    pub params: Vec<u8>,
}

impl Servo {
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
}
