//! The runtime around the tick: the fixed-rate loop and its recovery from bus faults
//! ([`run`]), `flinch run` as a library call ([`daemon`]), the bus link and servo health
//! ([`link`], [`health`]), wire time ([`wire`]), clocks, real-time scheduling and systemd
//! notification ([`clock`], [`rt`], [`notify`]), and the control socket ([`socket`],
//! [`command`], [`hazards`]). The tick itself is pure and lives in [`crate::tick`].

pub mod clock;
pub mod command;
pub mod daemon;
pub mod hazards;
pub mod health;
pub mod link;
pub mod network;
pub mod notify;
pub mod rt;
pub mod run;
pub mod socket;
pub mod wire;
