//! The control loop: clocks, the pure tick, safety, commands and the control socket.

pub mod command;
