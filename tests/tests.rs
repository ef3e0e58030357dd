//! flinch's integration tests: one binary, one module per area.

mod bus;
mod cli;
mod record;
mod run;
mod support;
mod tick;
