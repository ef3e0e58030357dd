//! Servos: models, the joint-axis ↔ servo mapping, and (later) the bus.

pub mod model;
mod spec;

pub use model::{Model, UnknownModel};
pub use spec::ServoSpec;
