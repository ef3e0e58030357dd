//! The control loop: clocks, the pure tick, safety, commands and the control socket.

pub mod clock;
pub mod command;
pub mod hazards;
pub mod health;
pub mod link;
pub mod notify;
pub mod rt;
pub mod run;
pub mod socket;
pub mod wire;
