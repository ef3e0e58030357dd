#!/usr/bin/env bash
# The test command: sets up what the tests need, then runs the whole workspace's tests.
#
# - A Python virtual environment in .venv with the pinned packages of
#   tests/python/requirements.txt (the official ROBOTIS SDK, the MCAP reader, a URDF reader,
#   Foxglove's schemas), for the interop tests; they find it through FLINCH_PYTHON.
# - rustfmt, clippy and rustdoc checks (FLINCH_SKIP_LINT=1 skips them).
# - cargo-deny's licence and duplicate checks (deny.toml), installing cargo-deny if missing.
set -euo pipefail
cd "$(dirname "$0")/.."

venv=.venv
req=tests/python/requirements.txt
if [ ! -x "$venv/bin/python" ] || ! cmp -s "$req" "$venv/requirements.txt"; then
    python3 -m venv --clear "$venv"
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check --no-deps -r "$req"
    "$venv/bin/python" -m pip check
    cp "$req" "$venv/requirements.txt"
fi
export FLINCH_PYTHON="$PWD/$venv/bin/python"

if [ "${FLINCH_SKIP_LINT:-0}" != 1 ]; then
    cargo fmt --all -- --check
    cargo clippy --workspace --all-targets -- -D warnings
    # The build without the network (cargo feature `zenoh` off) stays clean too.
    cargo clippy --workspace --all-targets --no-default-features -- -D warnings
    RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --quiet
fi

# Every dependency's licence within deny.toml's allow-list; duplicate major versions reported.
# cargo-deny is installed once per machine when missing.
if ! command -v cargo-deny > /dev/null; then
    cargo install --locked cargo-deny
fi
cargo deny --offline check licenses bans
cargo test --workspace "$@"
