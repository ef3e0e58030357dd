//! The faults a real puppet meets, end to end: a tripped Bus Watchdog, an alerted servo, an
//! unplugged adapter, a lost bus, dropped replies at shutdown, a rate the bus cannot carry.
//! Judged from the simulator's servos (the `present_` columns are what they reported) and the
//! run's records.

use std::process::Command;
use std::time::{Duration, Instant};

use serde_json::Value;

use crate::support::{
    Csv, SimServer, faults_of, puppet_with, reconnections, root, run_fast, signal, spawn_run, stderr,
    summary, temp_dir, wait_exit, wait_rows,
};
use flinch::config::PuppetFile;
use flinch::puppet::Puppet;

/// Rows whose scheduled time is in `range` and that are not part of the shutdown ramp.
fn rows_between(csv: &Csv, range: std::ops::Range<f64>) -> Vec<&Vec<String>> {
    let (t, b) = (csv.col("t_s"), csv.col("behaviors"));
    csv.rows
        .iter()
        .filter(|r| range.contains(&r[t].parse::<f64>().unwrap()) && !r[b].contains("shutdown"))
        .collect()
}

/// The largest |present − goal| over `rows` and every servo with a goal, in ticks.
fn worst_tracking(csv: &Csv, rows: &[&Vec<String>], config: &Puppet) -> i64 {
    let mut worst = 0;
    for s in &config.servos {
        let (g, p) = (csv.col(&format!("goal_{}", s.id)), csv.col(&format!("present_{}", s.id)));
        for r in rows {
            if let Ok(goal) = r[g].parse::<i64>() {
                worst = worst.max((goal - r[p].parse::<i64>().unwrap()).abs());
            }
        }
    }
    worst
}

#[test]
fn a_host_stall_trips_the_watchdog_and_the_servos_are_recovered() {
    // Before: a stall past the 200 ms Bus Watchdog left every servo ignoring its goals for the
    // rest of the run, and the run ended "completed" with no fault.
    let dir = temp_dir("stall");
    let out = run_fast(&dir, &["--duration", "5", "--faults", "stall=2s..2.5s"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let s = summary(&dir);
    assert_eq!(s["faults"]["watchdog"], 1, "{}", s["faults"]);
    let e = faults_of(&s, "watchdog");
    assert_eq!(e.len(), 1);
    assert_eq!(e[0]["code"], 23, "every servo had tripped: {}", e[0]);
    let tick = e[0]["tick"].as_u64().unwrap();
    // The simulator's 2 s are ~1.85 s of the run's scheduled time (start-up comes first).
    assert!((180..=240).contains(&tick), "found at tick {tick}, soon after the stall");
    let config = PuppetFile::default_puppet(None).unwrap().puppet;
    let csv = Csv::read(&dir.join("trajectory.csv"));
    // After the recovery the servos follow their goals again (the walk moves every limb).
    let after = rows_between(&csv, 3.5..5.0);
    assert!(after.len() > 100);
    let worst = worst_tracking(&csv, &after, &config);
    assert!(worst <= 40, "a servo is {worst} ticks off its goal after the recovery");
    assert_eq!(s["shutdown"]["reason"], "completed");
}

#[test]
fn sigstop_of_a_real_run_trips_the_watchdog_and_the_servos_are_recovered() {
    // The reproduction: a 0.5 s SIGSTOP of `flinch run` on the real clock.
    let config = PuppetFile::default_puppet(None).unwrap().puppet;
    let sim = SimServer::start(&[]);
    let dir = temp_dir("sigstop");
    let mut child = spawn_run(&[
        "--sim-pty",
        sim.path.to_str().unwrap(),
        "--duration",
        "4",
        "--no-socket",
        "--log",
        dir.to_str().unwrap(),
    ]);
    wait_rows(&dir.join("trajectory.csv"), 120, &mut child);
    signal(&child, libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(500));
    signal(&child, libc::SIGCONT);
    let status = wait_exit(&mut child, Duration::from_secs(30));
    assert_eq!(status.code(), Some(0));
    let s = summary(&dir);
    assert!(s["faults"]["watchdog"].as_u64().unwrap() >= 1, "{}", s["faults"]);
    let csv = Csv::read(&dir.join("trajectory.csv"));
    let found = faults_of(&s, "watchdog")[0]["t_s"].as_f64().unwrap();
    let after = rows_between(&csv, found + 0.8..4.0);
    assert!(after.len() > 20, "{} rows after the recovery", after.len());
    let worst = worst_tracking(&csv, &after, &config);
    assert!(worst <= 60, "a servo is {worst} ticks off its goal after the recovery");
}

#[test]
fn a_rate_slower_than_three_watchdog_periods_is_refused() {
    let dir = temp_dir("slow-rate");
    let out = run_fast(&dir, &["--rate", "2", "--duration", "1"]);
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    assert!(err.contains("--rate 2") && err.contains("watchdog_ms = 200 ms"), "{err}");
    assert!(!dir.join("trajectory.csv").exists(), "nothing ran");
    // From a file: the position of rate_hz.
    let puppet = temp_dir("slow-rate-file").join("puppet.toml");
    std::fs::write(&puppet, flinch::config::DEFAULT_PUPPET_TOML.replacen("rate_hz = 100", "rate_hz = 10", 1))
        .unwrap();
    let out = run_fast(&dir, &["--config", puppet.to_str().unwrap(), "--duration", "1"]);
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    assert!(err.contains("puppet.toml:20:11: control.rate_hz: at 10 Hz"), "{err}");
    assert!(err.contains("watchdog_ms"), "{err}");
}

#[test]
fn a_servo_limp_for_an_alert_stays_limp_through_a_fault_hold() {
    // Before: the fault hold's recovery after the disconnect gave servo 5 goals again.
    let dir = temp_dir("alert-hold");
    let out = run_fast(&dir, &["--duration", "6", "--faults", "alert=5@2s,disconnect=3s..3.5s"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let csv = Csv::read(&dir.join("trajectory.csv"));
    let (g5, g6) = (csv.col("goal_5"), csv.col("goal_6"));
    let after = rows_between(&csv, 2.2..6.0);
    assert!(after.iter().all(|r| r[g5].is_empty()), "servo 5 got goals again after its alert");
    assert!(rows_between(&csv, 4.5..6.0).iter().all(|r| !r[g6].is_empty()), "servo 6 resumed");
    assert_eq!(summary(&dir)["faults"]["alert"], 1);
}

#[test]
fn on_alert_reboot_reboots_the_servo_and_gives_up_after_its_budget() {
    let dir = temp_dir("alert-reboot");
    let puppet = puppet_with(&dir, "on_alert = \"reboot\"\nalert_reboots = 2\nalert_reboot_window_s = 60");
    let out = run_fast(
        &dir.join("run"),
        &[
            "--config",
            puppet.to_str().unwrap(),
            "--duration",
            "8",
            "--faults",
            "alert=5@2s,alert=5@4s,alert=5@6s",
        ],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let s = summary(&dir.join("run"));
    assert_eq!(s["faults"]["alert"], 3);
    let reboots: Vec<&Value> = s["fault_events"]["events"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["type"] == "alert_reboot")
        .collect();
    assert_eq!(reboots.len(), 2, "two reboots, then the budget is spent: {reboots:?}");
    assert!(reboots.iter().all(|r| r["ok"] == true && r["id"] == 5));
    let csv = Csv::read(&dir.join("run/trajectory.csv"));
    let config = PuppetFile::default_puppet(None).unwrap().puppet;
    // Between the alerts servo 5 has goals and follows them (the simulator's servo moved).
    let (g5, p5) = (csv.col("goal_5"), csv.col("present_5"));
    let between = rows_between(&csv, 2.6..3.7);
    assert!(between.iter().all(|r| !r[g5].is_empty()), "servo 5 was ramped on after its reboot");
    let moved = between.iter().map(|r| r[p5].parse::<i64>().unwrap()).max().unwrap()
        - between.iter().map(|r| r[p5].parse::<i64>().unwrap()).min().unwrap();
    assert!(moved > 50, "servo 5 walked again ({moved} ticks)");
    assert!(worst_tracking(&csv, &between, &config) <= 40);
    // After the third alert it stays limp.
    assert!(rows_between(&csv, 6.2..8.0).iter().all(|r| r[g5].is_empty()));
}

#[test]
fn an_unplugged_adapter_is_reopened_and_the_run_completes() {
    let dir = temp_dir("unplug");
    let out = run_fast(&dir, &["--duration", "5", "--faults", "unplug=2s..3s"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let s = summary(&dir);
    assert_eq!(s["shutdown"]["reason"], "completed");
    assert_eq!(s["faults"]["disconnected"], 1, "one disconnect, not one per failed attempt");
    assert_eq!(s["faults"]["timeout"], 0);
    assert_eq!(s["reconnects"], 1);
    let back = reconnections(&s);
    assert_eq!(back[0]["reopened"], true);
    let outage = back[0]["outage_ms"].as_u64().unwrap();
    assert!((900..=1600).contains(&outage), "outage {outage} ms");
    // The servos' watchdogs ran out while unplugged; they were cleared on the way back.
    assert_eq!(s["faults"]["watchdog"], 1);
    let csv = Csv::read(&dir.join("trajectory.csv"));
    let delivered = csv.col("delivered");
    // Scheduled times trail the simulator's clock by the start-up (~0.15 s).
    let during = rows_between(&csv, 2.0..2.7);
    assert!(during.iter().all(|r| r[delivered] == "0"), "goals marked undelivered while unplugged");
    assert!(rows_between(&csv, 0.5..1.7).iter().all(|r| r[delivered] == "1"));
    let config = PuppetFile::default_puppet(None).unwrap().puppet;
    let after = rows_between(&csv, back[0]["t_s"].as_f64().unwrap() + 0.8..5.0);
    assert!(worst_tracking(&csv, &after, &config) <= 40);
    assert_eq!(s["shutdown"]["torque_off"], true);
}

#[test]
fn a_bus_that_stays_lost_ends_the_run_with_bus_lost() {
    let dir = temp_dir("lost");
    let puppet = puppet_with(&dir, "reconnect_timeout_s = 2");
    let out = run_fast(
        &dir.join("run"),
        &["--config", puppet.to_str().unwrap(), "--duration", "20", "--faults", "unplug=2s..60s"],
    );
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert!(stderr(&out).contains("the bus was lost"), "{}", stderr(&out));
    let s = summary(&dir.join("run"));
    assert_eq!(s["shutdown"]["reason"], "bus_lost");
    assert_eq!(s["shutdown"]["torque_off"], false);
    assert_eq!(s["shutdown"]["torque_unconfirmed"].as_array().unwrap().len(), 23);
    let end = s["duration_s"].as_f64().unwrap();
    // The simulator's 2 s are ~1.85 s of the run's scheduled time (start-up comes first).
    assert!((3.7..4.5).contains(&end), "ended at {end} s: 2 s after the first failed read");
    // The run's time running out while the bus is lost is no success either.
    let out = run_fast(&dir.join("run2"), &["--duration", "3", "--faults", "unplug=2s..60s"]);
    assert_eq!(out.status.code(), Some(1));
    assert_eq!(summary(&dir.join("run2"))["shutdown"]["reason"], "bus_lost");
}

#[test]
fn a_restarted_pty_simulator_is_reconnected_through_its_stable_link() {
    let dir = temp_dir("relink");
    let link = dir.join("u2d2");
    let first = SimServer::start(&["--link", link.to_str().unwrap()]);
    let mut child = spawn_run(&[
        "--sim-pty",
        link.to_str().unwrap(),
        "--duration",
        "5",
        "--no-socket",
        "--log",
        dir.join("run").to_str().unwrap(),
    ]);
    wait_rows(&dir.join("run/trajectory.csv"), 100, &mut child);
    drop(first); // SIGKILL: the pty goes away
    std::thread::sleep(Duration::from_millis(700));
    let second = SimServer::start(&["--link", link.to_str().unwrap()]);
    let status = wait_exit(&mut child, Duration::from_secs(30));
    assert_eq!(status.code(), Some(0));
    let s = summary(&dir.join("run"));
    assert_eq!(s["shutdown"]["reason"], "completed");
    assert!(s["reconnects"].as_u64().unwrap() >= 1, "{}", s["fault_events"]);
    // The new simulator's servos came up fresh (torque off): set up again, ramped on, and off
    // again at the end.
    assert!(s["faults"]["servo_reset"].as_u64().unwrap() >= 1, "{}", s["faults"]);
    assert_eq!(s["shutdown"]["torque_off"], true);
    let PuppetFile { puppet: config, settings } = PuppetFile::default_puppet(None).unwrap();
    let mut bus =
        flinch::runtime::daemon::open_port(&second.path, &config.servos, &settings.buses[0]).unwrap();
    use flinch::servo::bus::{Bus, Registers};
    bus.set_read_timeout(Duration::from_millis(50)).unwrap();
    for servo in &config.servos {
        let torque = bus.read(servo.id, flinch::servo::reg::TORQUE_ENABLE).unwrap();
        assert_eq!(torque, 0, "servo {} is limp in the new simulator", servo.id);
    }
    drop(bus); // it holds the port's exclusive lock
    // Killed for good: the run ends with bus_lost once reconnect_timeout_s has passed.
    let puppet = puppet_with(&dir, "reconnect_timeout_s = 1.5");
    let mut child = spawn_run(&[
        "--sim-pty",
        link.to_str().unwrap(),
        "--config",
        puppet.to_str().unwrap(),
        "--duration",
        "60",
        "--no-socket",
        "--log",
        dir.join("run2").to_str().unwrap(),
    ]);
    wait_rows(&dir.join("run2/trajectory.csv"), 100, &mut child);
    let killed = Instant::now();
    drop(second);
    let status = wait_exit(&mut child, Duration::from_secs(20));
    assert_eq!(status.code(), Some(1));
    assert!(killed.elapsed() < Duration::from_secs(15));
    assert_eq!(summary(&dir.join("run2"))["shutdown"]["reason"], "bus_lost");
}

#[test]
fn torque_off_is_confirmed_through_dropped_and_corrupted_replies() {
    // Before: one dropped reply at the end reported `torque_off: false` with every servo limp.
    for (k, faults) in ["timeout=0.1", "crc=0.05", "garbage=0.05"].iter().enumerate() {
        let dir = temp_dir(&format!("torque-off-{k}"));
        let out = run_fast(&dir, &["--duration", "1", "--faults", faults]);
        assert!(out.status.success(), "{faults}: {}", stderr(&out));
        let s = summary(&dir);
        assert_eq!(s["shutdown"]["torque_off"], true, "{faults}");
        assert_eq!(s["shutdown"]["torque_unconfirmed"], serde_json::json!([]));
    }
}

#[test]
fn undelivered_goals_are_marked_and_a_failed_read_counts_once() {
    let dir = temp_dir("undelivered");
    let out = run_fast(&dir, &["--duration", "4", "--faults", "disconnect=2s..2.5s"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let csv = Csv::read(&dir.join("trajectory.csv"));
    // Tools that read `goal_<id>` and `present_<id>` per servo still find only those.
    for h in &csv.header {
        if let Some(id) = h.strip_prefix("goal_").or_else(|| h.strip_prefix("present_")) {
            assert!(id.parse::<u8>().is_ok(), "column {h}");
        }
    }
    let (delivered, read_ok) = (csv.col("delivered"), csv.col("read_ok"));
    // Scheduled times trail the simulator's clock by the start-up (~0.15 s).
    let during = rows_between(&csv, 1.95..2.3);
    assert!(!during.is_empty() && during.iter().all(|r| r[delivered] == "0" && r[read_ok] == "0"));
    let s = summary(&dir);
    // One disconnect; the reads and writes that failed meanwhile are not faults of their own.
    assert_eq!(s["faults"]["disconnected"], 1, "{}", s["faults"]);
    assert_eq!(s["faults"]["timeout"], 0, "{}", s["faults"]);
    let undelivered = csv.rows.iter().filter(|r| r[delivered] == "0").count();
    assert_eq!(s["undelivered"], undelivered);
}

#[test]
fn a_real_clock_disconnect_counts_as_disconnected() {
    let dir = temp_dir("rt-disconnect");
    let out = Command::new(env!("CARGO_BIN_EXE_flinch"))
        .args(["run", "--no-socket", "--duration", "2", "--faults", "disconnect=1s..1.3s", "--log"])
        .arg(&dir)
        .current_dir(root())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let s = summary(&dir);
    assert_eq!(s["faults"]["disconnected"], 1, "{}", s["faults"]);
    assert_eq!(s["faults"]["timeout"], 0, "{}", s["faults"]);
}

#[test]
fn the_csv_reaches_the_file_every_second() {
    // Before: rows sat in a 256 KiB buffer (~6 s of this run), lost with a SIGKILL.
    let dir = temp_dir("flush");
    let mut child = spawn_run(&["--duration", "30", "--no-socket", "--log", dir.to_str().unwrap()]);
    let csv = dir.join("trajectory.csv");
    let rows = || std::fs::read_to_string(&csv).map(|t| t.lines().count()).unwrap_or(0);
    let deadline = Instant::now() + Duration::from_secs(20);
    while rows() < 2 {
        assert!(Instant::now() < deadline, "no row reached the file");
        std::thread::sleep(Duration::from_millis(20));
    }
    // Watch the file for 4 s: it never goes much longer than a second without new rows.
    let (mut last_rows, mut last_growth, mut longest) = (rows(), Instant::now(), Duration::ZERO);
    let watch = Instant::now();
    while watch.elapsed() < Duration::from_secs(4) {
        std::thread::sleep(Duration::from_millis(50));
        let n = rows();
        if n > last_rows {
            longest = longest.max(last_growth.elapsed());
            (last_rows, last_growth) = (n, Instant::now());
        }
    }
    longest = longest.max(last_growth.elapsed());
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(longest < Duration::from_millis(2500), "the CSV went {longest:?} without new rows");
    let text = std::fs::read_to_string(&csv).unwrap();
    assert!(text.ends_with('\n'), "whole rows only");
}

#[test]
fn a_rate_the_bus_cannot_carry_is_refused_unless_forced() {
    let dir = temp_dir("too-fast");
    let out = run_fast(&dir.join("a"), &["--rate", "1000", "--duration", "0.5"]);
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    assert!(err.contains("takes 3.58 ms on the wire") && err.contains("--force"), "{err}");
    assert!(!dir.join("a").exists(), "refused before anything started");
    // The in-process simulator without wire time is refused too: the estimate is the bus's.
    let out = run_fast(&dir.join("b"), &["--rate", "1000", "--duration", "0.5", "--no-wire-time"]);
    assert_eq!(out.status.code(), Some(2));
    let out = run_fast(&dir.join("c"), &["--rate", "1000", "--duration", "0.5", "--force"]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(summary(&dir.join("c"))["overruns"].as_u64().unwrap() > 100);
}

#[test]
fn faults_for_a_servo_the_puppet_lacks_are_refused() {
    let dir = temp_dir("alert99");
    let out = run_fast(&dir, &["--duration", "1", "--faults", "alert=99@1s"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("has no servo 99"), "{}", stderr(&out));
    let out = crate::support::flinch(&["sim", "--pty", "--faults", "reboot=77@1s"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("has no servo 77"));
}

#[test]
fn a_failed_startup_leaves_its_run_directory_with_the_reason() {
    let sim = SimServer::start(&[]);
    let dir = temp_dir("startup-failed");
    let puppet = dir.join("puppet.toml");
    // Servo 23 renumbered to 40: the simulator has no servo 40.
    let text = flinch::config::DEFAULT_PUPPET_TOML.replacen("id = 23", "id = 40", 1);
    assert_ne!(text, flinch::config::DEFAULT_PUPPET_TOML);
    std::fs::write(&puppet, text).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_flinch"))
        .args(["run", "--no-socket", "--sim-pty", sim.path.to_str().unwrap(), "--config"])
        .arg(&puppet)
        .arg("--log")
        .arg(dir.join("run"))
        .current_dir(root())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let s = summary(&dir.join("run"));
    assert_eq!(s["shutdown"]["reason"], "startup_failed");
    let error = s["shutdown"]["error"].as_str().unwrap();
    assert!(error.contains("servo id 40 did not answer"), "{error}");
    assert_eq!(s["ticks"], 0);
    // The pings it sent for servo 40 went unanswered: timeouts, counted.
    assert!(s["faults"]["timeout"].as_u64().unwrap() >= 4, "{}", s["faults"]);
    // A port that does not open: the announced directory says so too.
    let out = Command::new(env!("CARGO_BIN_EXE_flinch"))
        .args(["run", "--no-socket", "--port", "/nonexistent/ttyUSB9", "--log"])
        .arg(dir.join("run2"))
        .current_dir(root())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let s = summary(&dir.join("run2"));
    assert_eq!(s["shutdown"]["reason"], "startup_failed");
    assert!(s["shutdown"]["error"].as_str().unwrap().contains("/nonexistent/ttyUSB9"), "{}", s["shutdown"]);
}

#[test]
fn a_servo_that_stops_following_is_found_by_the_tracking_monitor() {
    // At 250 Hz the bus has no time for the Torque Enable poll: only the tracking monitor can
    // notice servo 1 (the left shoulder, swinging in the walk) rebooted with torque off.
    let dir = temp_dir("tracking");
    let puppet = puppet_with(&dir, "tracking_error_deg = 5\ntracking_time_ms = 100");
    let out = run_fast(
        &dir.join("run"),
        &[
            "--config",
            puppet.to_str().unwrap(),
            "--rate",
            "250",
            "--duration",
            "5",
            "--faults",
            "reboot=1@2s",
        ],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let s = summary(&dir.join("run"));
    assert_eq!(s["faults"]["servo_reset"], 1, "{}", s["faults"]);
    let found = faults_of(&s, "servo_reset")[0]["t_s"].as_f64().unwrap();
    // The simulator's 2 s are ~1.85 s of the run's scheduled time.
    assert!((1.85..3.0).contains(&found), "found at {found} s");
    let csv = Csv::read(&dir.join("run/trajectory.csv"));
    let config = PuppetFile::default_puppet(None).unwrap().puppet;
    assert!(worst_tracking(&csv, &rows_between(&csv, found + 0.8..5.0), &config) <= 40);
}
