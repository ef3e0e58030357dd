//! Servos: models, the joint-axis ↔ servo mapping, the bus and its Dynamixel backend.

pub mod bus;
pub mod decompose;
pub mod dynamixel;
pub mod mapping;
pub mod model;
pub mod port;
pub mod reg;
pub mod sim;
mod spec;
pub mod startup;

pub use bus::{Bus, BusError, ErrorKind, Reading, Registers, ServoInfo};
pub use dynamixel::DynamixelBus;
pub use model::{Model, UnknownModel};
pub use spec::ServoSpec;
