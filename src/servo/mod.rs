//! The hardware: the bus (one transaction per tick each way, plus setup and recovery), its
//! Dynamixel Protocol 2.0 backend over any serial port, the control table, start-up, and the
//! in-process simulated bus. It takes the puppet's servo specs and the bus settings.

pub mod bus;
pub mod dynamixel;
pub mod multi;
pub(crate) mod port;
pub mod reg;
pub mod sim;
pub mod startup;

pub use bus::{Bus, BusError, ErrorKind, Reading, Registers, ServoInfo};
pub use dynamixel::DynamixelBus;
