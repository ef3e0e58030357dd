#!/usr/bin/env bash
# Regenerates the README's pictures (docs/images/) from the shipped scenarios: the reflex
# filmstrips of walk-into-heat and walk-into-heat-midline (the paper's Figs. 8 and 9) and the
# right arm's joint angles through walk-into-heat. Deterministic: --fast runs on the simulator.
set -euo pipefail
cd "$(dirname "$0")/.."

cargo build --release --quiet
out=docs/images
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for scenario in walk-into-heat walk-into-heat-midline; do
    target/release/flinch run "config/scenarios/$scenario.toml" --fast --no-socket --log "$tmp/$scenario" >/dev/null
    target/release/flinch report "$tmp/$scenario" --out "$tmp/$scenario-report" >/dev/null
    cp "$tmp/$scenario-report/reflex-1.png" "$out/$scenario-reflex.png"
done
cp "$tmp/walk-into-heat-report/joints-r_arm.png" "$out/walk-into-heat-r_arm.png"
echo "wrote $out/walk-into-heat-reflex.png, $out/walk-into-heat-midline-reflex.png, $out/walk-into-heat-r_arm.png"
