//! flinch's integration tests: one binary, one module per area.

mod bus;
mod cli;
mod ik;
mod proximity;
mod record;
mod reflex;
mod run;
mod support;
mod tick;
