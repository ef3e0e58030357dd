//! The servo bus over real pseudo-terminals: the official ROBOTIS SDK against `flinch sim --pty`,
//! flinch's own backend on the real serial path, an unplugged pty, and `flinch scan`.

use std::process::Command;
use std::time::{Duration, Instant};

use serde_json::Value;

use crate::support::{SimServer, flinch_json, python, root};
use flinch::config::PuppetFile;
use flinch::runtime::daemon::open_port;
use flinch::servo::bus::{Bus, ErrorKind, Reading, Registers};
use flinch::servo::reg;
use flinch::servo::startup::{StartupOptions, prepare};

#[test]
fn official_sdk_pings_writes_and_reads_the_simulated_puppet() {
    let PuppetFile { puppet: config, settings } = PuppetFile::default_puppet(None).unwrap();
    let sim = SimServer::start(&[]);
    // Goals chosen here, each inside its servo's limits and none at the start position (2048),
    // all different, so a script that wrote nothing, or one goal to all, cannot pass.
    let goals: Vec<i32> = config
        .servos
        .iter()
        .enumerate()
        .map(|(k, s)| {
            let (lo, hi) = s.limit_ticks();
            let g = (lo + 30 + 11 * k as i64).min(hi - 1) as i32;
            if g == 2048 { g + 1 } else { g }
        })
        .collect();
    let mut distinct = goals.clone();
    distinct.sort_unstable();
    distinct.dedup();
    assert_eq!(distinct.len(), goals.len(), "goals all different: {goals:?}");
    let arg: Vec<String> = config.servos.iter().zip(&goals).map(|(s, g)| format!("{}:{g}", s.id)).collect();
    let out = Command::new(python())
        .arg(root().join("tests/python/interop_sdk.py"))
        .arg(&sim.path)
        .arg(settings.bus.baud_rate.to_string())
        .arg(arg.join(","))
        .output()
        .expect("run the SDK script");
    assert!(
        out.status.success(),
        "SDK script failed: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    // The pinned SDK, from the test venv, not a copy lying in the repository.
    let pinned = std::fs::read_to_string(root().join("tests/python/requirements.txt")).unwrap();
    let version = v["sdk"]["version"].as_str().unwrap();
    assert!(
        pinned.lines().any(|l| l == format!("dynamixel-sdk=={version}")),
        "imported dynamixel-sdk {version}"
    );
    let sdk_path = std::path::Path::new(v["sdk"]["path"].as_str().unwrap());
    let installed = sdk_path.components().any(|c| c.as_os_str() == "site-packages");
    assert!(installed, "dynamixel_sdk imported from {}, not an installed package", sdk_path.display());
    for (s, &goal) in config.servos.iter().zip(&goals) {
        let id = s.id.to_string();
        assert_eq!(v["models"][&id], u64::from(s.model.model_number()), "servo {id}'s model number");
        assert_eq!(v["start"][&id], 2048, "servo {id} started at the centre");
        assert_eq!(v["goals_read"][&id], i64::from(goal), "servo {id}'s Goal Position read by the SDK");
        for mode in ["sync_read", "fast_sync_read"] {
            let present = v[mode][&id].as_i64().unwrap();
            assert!((present - i64::from(goal)).abs() <= 1, "{mode}: servo {id} at {present}, goal {goal}");
        }
    }
    // Then flinch's own backend on the same simulated servos: what they hold is what was chosen.
    let mut bus = open_port(&sim.path, &config.servos, &settings.bus).unwrap();
    bus.set_read_timeout(Duration::from_millis(50)).unwrap();
    for (s, &goal) in config.servos.iter().zip(&goals) {
        assert_eq!(bus.read(s.id, reg::GOAL_POSITION).unwrap(), goal, "servo {}'s Goal Position", s.id);
        let present = bus.read(s.id, reg::PRESENT_POSITION).unwrap();
        assert!((present - goal).abs() <= 1, "servo {} at {present}, goal {goal}", s.id);
    }
}

#[test]
fn flinch_backend_drives_the_sim_over_a_pty() {
    let PuppetFile { puppet: config, settings } = PuppetFile::default_puppet(None).unwrap();
    let sim = SimServer::start(&[]);
    let mut bus = open_port(&sim.path, &config.servos, &settings.bus).unwrap();
    let prepared = prepare(&mut bus, &config.servos, &settings.bus, StartupOptions::default()).unwrap();
    assert!(prepared.fast_sync_read);
    assert_eq!(prepared.servos.len(), 23);
    bus.set_read_timeout(Duration::from_millis(50)).unwrap();
    let ids: Vec<u8> = config.servos.iter().map(|s| s.id).collect();
    // Goals inside each servo's limits, 60 ticks above the low limit.
    let goals: Vec<i32> = config.servos.iter().map(|s| s.limit_ticks().0 as i32 + 60).collect();
    bus.write_goals(&ids, &goals).unwrap();
    let mut out = vec![Reading::default(); ids.len()];
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        bus.read_positions(&ids, &mut out).unwrap();
        if out.iter().zip(&goals).all(|(r, g)| (r.ticks - g).abs() <= 1) {
            break;
        }
        assert!(Instant::now() < deadline, "servos did not reach their goals: {out:?}");
        std::thread::sleep(Duration::from_millis(20));
        bus.write_goals(&ids, &goals).unwrap();
    }
    // Goals outside the limits are clamped by the backend, so the servos (whose Position Limits
    // start-up programmed) accept them instead of silently ignoring them.
    let wild: Vec<i32> = vec![9999; ids.len()];
    bus.write_goals(&ids, &wild).unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        bus.read_positions(&ids, &mut out).unwrap();
        let done =
            out.iter().zip(&config.servos).all(|(r, s)| (i64::from(r.ticks) - s.limit_ticks().1).abs() <= 1);
        if done {
            break;
        }
        assert!(Instant::now() < deadline, "servos did not reach their upper limits: {out:?}");
        std::thread::sleep(Duration::from_millis(20));
        bus.write_goals(&ids, &wild).unwrap();
    }
}

#[test]
fn a_killed_sim_is_a_disconnected_error_not_a_hang() {
    let PuppetFile { puppet: config, settings } = PuppetFile::default_puppet(None).unwrap();
    let mut sim = SimServer::start(&[]);
    let mut bus = open_port(&sim.path, &config.servos, &settings.bus).unwrap();
    prepare(&mut bus, &config.servos, &settings.bus, StartupOptions::default()).unwrap();
    bus.set_read_timeout(Duration::from_millis(20)).unwrap();
    let ids: Vec<u8> = config.servos.iter().map(|s| s.id).collect();
    let mut out = vec![Reading::default(); ids.len()];
    bus.read_positions(&ids, &mut out).unwrap();
    sim.child.kill().unwrap();
    sim.child.wait().unwrap();
    let start = Instant::now();
    let mut kinds = Vec::new();
    for _ in 0..5 {
        match bus.read_positions(&ids, &mut out) {
            Ok(()) => panic!("a read succeeded with the sim gone"),
            Err(e) => kinds.push(e.kind()),
        }
    }
    assert!(kinds.iter().all(|k| *k == ErrorKind::Disconnected), "{kinds:?}");
    assert!(start.elapsed() < Duration::from_secs(2), "reads took {:?}", start.elapsed());
    let w = bus.write_goals(&ids, &vec![2048; ids.len()]).unwrap_err();
    assert_eq!(w.kind(), ErrorKind::Disconnected, "{w}");
}

#[test]
fn scan_lists_every_servo_with_its_model() {
    let config = PuppetFile::default_puppet(None).unwrap().puppet;
    let sim = SimServer::start(&[]);
    let start = Instant::now();
    let found = flinch_json(&["scan", "--port", sim.path.to_str().unwrap(), "--baud", "1000000", "--json"]);
    assert!(start.elapsed() < Duration::from_secs(10), "scan took {:?}", start.elapsed());
    let list = found.as_array().unwrap();
    assert_eq!(list.len(), config.servos.len());
    for (f, s) in list.iter().zip(&config.servos) {
        assert_eq!(f["id"], u64::from(s.id));
        assert_eq!(f["model"], s.model.name());
        assert_eq!(f["model_number"], u64::from(s.model.model_number()));
        assert_eq!(f["baud"], 1_000_000);
        assert!(f["firmware"].as_u64().unwrap() >= 45);
    }
}

#[test]
fn sim_rejects_a_bad_fault_spec_naming_it() {
    let out = crate::support::flinch(&["sim", "--pty", "--faults", "timeout=2"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("timeout"), "{err}");
}
