//! The control loop: clocks, the pure tick, safety, commands and the control socket.

pub mod command;
pub mod notify;
pub mod rt;
pub mod socket;
