//! Servos: models, the joint-axis ↔ servo mapping, and the bus.

pub mod mapping;
pub mod model;
mod spec;

pub use model::{Model, UnknownModel};
pub use spec::ServoSpec;
