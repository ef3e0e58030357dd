//! The shipped systemd unit, judged by systemd's own tools: `systemd-analyze security` rates its
//! sandbox, `systemd-analyze verify` checks it loads. Both are on the build machine; elsewhere the
//! test needs systemd's `systemd-analyze` (252 or later) and fails without it.

use std::process::Command;

use crate::support::{root, temp_dir};

/// The exposure the unit's comment and the guide state, and the bound it must stay within.
const STATED: &str = "0.8";
const BOUND: f64 = 3.0;

fn analyze(args: &[&str]) -> std::process::Output {
    Command::new("systemd-analyze").args(args).output().unwrap_or_else(|e| {
        panic!("systemd-analyze is needed (systemd 252 or later; see the guide, Running as a service): {e}")
    })
}

#[test]
fn the_unit_is_sandboxed_to_at_most_3_0_and_verifies() {
    let unit = root().join("config/system/flinch.service");
    let out = analyze(&["security", "--offline=true", unit.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    // "→ Overall exposure level for flinch.service: 0.8 SAFE 😀"
    let level = text
        .lines()
        .find_map(|l| l.split_once("Overall exposure level for flinch.service: "))
        .map(|(_, rest)| rest.split_whitespace().next().unwrap().to_owned())
        .unwrap_or_else(|| panic!("no exposure level in: {text}{}", String::from_utf8_lossy(&out.stderr)));
    let value: f64 = level.parse().unwrap();
    assert!(value <= BOUND, "exposure {value} > {BOUND}:\n{text}");
    assert_eq!(
        level, STATED,
        "the unit's comment and the guide state {STATED}; systemd-analyze says {level}"
    );
    let comment = std::fs::read_to_string(&unit).unwrap();
    assert!(comment.contains(&format!("rates it {STATED} ")), "the unit's comment states the exposure");
    let guide = std::fs::read_to_string(root().join("docs/guide.md")).unwrap();
    assert!(guide.contains(&format!("exposure {STATED}")), "the guide states the exposure");

    // verify needs the binary where ExecStart= names it: this build's, in a copy.
    let dir = temp_dir("unit");
    let copy = dir.join("flinch.service");
    std::fs::write(&copy, comment.replace("/usr/local/bin/flinch", env!("CARGO_BIN_EXE_flinch"))).unwrap();
    let out = analyze(&["verify", copy.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && err.trim().is_empty(), "systemd-analyze verify: {err}");
    let _ = std::fs::remove_dir_all(&dir);
}
