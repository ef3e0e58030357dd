//! The recorder: a thread fed by a bounded channel, writing a run directory.

pub mod sample;
