#!/usr/bin/env bash
# The test command: everything the tests need, then the whole workspace's tests.
# Needs only the Rust toolchain (and python3 for the interop tests, once they exist).
# FLINCH_SKIP_LINT=1 skips the rustfmt/clippy checks.
set -euo pipefail
cd "$(dirname "$0")/.."

if [ "${FLINCH_SKIP_LINT:-0}" != 1 ]; then
    cargo fmt --all -- --check
    cargo clippy --workspace --all-targets -- -D warnings
fi
cargo test --workspace "$@"
