//! Helpers shared by the integration tests.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The project root.
pub fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// A file of the shared test data (`../shared/data/...`).
pub fn shared_data(rel: &str) -> PathBuf {
    root().join("../shared/data").join(rel)
}

/// Runs the `flinch` binary with `args` from the project root.
pub fn flinch(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_flinch"))
        .args(args)
        .current_dir(root())
        .output()
        .expect("run flinch")
}

/// Runs `flinch`, expects success, and parses its stdout as JSON.
pub fn flinch_json(args: &[&str]) -> serde_json::Value {
    let out = flinch(args);
    assert!(
        out.status.success(),
        "flinch {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "flinch {args:?} printed invalid JSON ({e}): {}",
            String::from_utf8_lossy(&out.stdout)
        )
    })
}

/// A small deterministic generator (xorshift64*), so tests need no RNG crate.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed.max(1))
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// Uniform in [lo, hi].
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}
