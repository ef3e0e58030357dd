//! The control loop: clocks, the pure tick, safety, commands and the control socket.

pub mod clock;
pub mod command;
pub mod controller;
pub mod notify;
pub mod rt;
pub mod run;
pub mod socket;
