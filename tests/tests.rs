//! flinch's integration tests: one binary, one module per area.

mod cli;
mod record;
mod support;
