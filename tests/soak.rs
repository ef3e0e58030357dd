//! The fault soak: ten simulated minutes (`FLINCH_SOAK_MINUTES` for more, `FLINCH_SOAK_SEED` for
//! another schedule) of the default walk on
//! the in-process simulator, with every fault kind injected at random from a seed — dropped
//! replies, CRC errors, garbage, overload alerts, spontaneous reboots, host stalls past the Bus
//! Watchdog, adapter unplugs — judged from the trajectory the simulator's servos produced and
//! against the simulator's own injection log.

use std::fmt::Write as _;

use serde_json::Value;

use crate::support::{Csv, Rng, puppet_with, run_fast, summary, temp_dir};
use flinch::config::PuppetFile;

/// A fault spec: reply faults throughout, and scheduled ones at least 8 s apart, in random
/// order, from 10 s to the last 20 s of the run.
fn random_spec(rng: &mut Rng, seconds: f64, ids: &[u8]) -> String {
    let mut spec = String::from("timeout=0.002,crc=0.002,garbage=0.002");
    let slots = ((seconds - 30.0) / 10.0).floor() as usize;
    let kinds = ["alert", "reboot", "stall", "unplug"];
    for k in 0..slots {
        let at = 10.0 + 10.0 * k as f64 + rng.range(0.0, 2.0);
        let kind = kinds[(rng.next_u64() % 4) as usize];
        let id = ids[(rng.next_u64() % ids.len() as u64) as usize];
        let _ = match kind {
            "alert" | "reboot" => write!(spec, ",{kind}={id}@{at:.3}s"),
            // Stalls past the 200 ms watchdog; unplugs past the read-failure limit.
            "stall" => write!(spec, ",stall={at:.3}s..{:.3}s", at + rng.range(0.3, 0.8)),
            _ => write!(spec, ",unplug={at:.3}s..{:.3}s", at + rng.range(0.5, 2.5)),
        };
    }
    spec
}

fn count(v: &Value, key: &str) -> u64 {
    v[key].as_u64().unwrap_or(0)
}

#[test]
fn ten_simulated_minutes_of_every_fault_at_random() {
    let minutes: f64 = std::env::var("FLINCH_SOAK_MINUTES").ok().and_then(|m| m.parse().ok()).unwrap_or(10.0);
    let seconds = 60.0 * minutes;
    let config = PuppetFile::default_puppet(None).unwrap().puppet;
    let ids: Vec<u8> = config.servos.iter().map(|s| s.id).collect();
    let seed = std::env::var("FLINCH_SOAK_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or(0x50A4);
    let spec = random_spec(&mut Rng::new(seed), seconds, &ids);
    let dir = temp_dir("soak");
    // Alerted servos are rebooted (a limp one could not show the next alert).
    let puppet = puppet_with(&dir, "on_alert = \"reboot\"\nalert_reboots = 100");
    let duration = seconds.to_string();
    let out = run_fast(
        &dir.join("run"),
        &["--config", puppet.to_str().unwrap(), "--duration", &duration, "--faults", &spec],
    );
    assert!(out.status.success(), "{spec}\n{}", String::from_utf8_lossy(&out.stderr));
    let s = summary(&dir.join("run"));
    let (faults, injected) = (&s["faults"], &s["injected"]);
    println!("faults {faults}\ninjected {injected}\nreconnects {}", s["reconnects"]);

    // Torque off, nothing lost on the way to the recorder.
    assert_eq!(s["shutdown"]["reason"], "completed");
    assert_eq!(s["shutdown"]["torque_off"], true);
    assert_eq!(s["events_lost"], 0);
    assert_eq!(s["dropped_samples"], 0);

    // Every fault the simulator injected was seen once, under its kind.
    assert_eq!(count(faults, "timeout"), count(injected, "dropped_reply"), "{spec}");
    assert_eq!(count(faults, "checksum"), count(injected, "corrupted_crc"));
    assert_eq!(count(faults, "malformed"), count(injected, "garbage"));
    assert_eq!(count(faults, "alert"), count(injected, "alert"));
    assert_eq!(count(faults, "servo_reset"), count(injected, "reboot"));
    assert_eq!(count(faults, "watchdog"), count(injected, "stall") + count(injected, "unplug"));
    assert_eq!(count(faults, "disconnected"), count(injected, "unplug"));
    assert_eq!(count(&s, "reconnects"), count(injected, "unplug"));
    for kind in ["status", "io", "tracking"] {
        assert_eq!(count(faults, kind), 0, "{kind}");
    }
    for kind in ["dropped_reply", "corrupted_crc", "garbage", "alert", "reboot", "stall", "unplug"] {
        assert!(count(injected, kind) > 0, "the soak injected no {kind}: {spec}");
    }
    // … and each is listed with its tick.
    let events = s["fault_events"]["events"].as_array().unwrap();
    assert_eq!(s["fault_events"]["count"].as_u64().unwrap() as usize, events.len(), "all listed");
    for (kind, n) in faults.as_object().unwrap() {
        let listed = events.iter().filter(|e| e["type"] == "fault" && e["kind"] == *kind).count();
        assert_eq!(listed as u64, n.as_u64().unwrap(), "{kind}");
    }
    let ticks = s["ticks"].as_u64().unwrap();
    assert!(events.iter().all(|e| e["tick"].as_u64().unwrap() < ticks));

    // The trajectory: contiguous ticks; goals inside the limits and within the velocity limit
    // of the last goal the servo received; a failed read never moves a goal faster.
    let csv = Csv::read(&dir.join("run/trajectory.csv"));
    assert_eq!(csv.rows.len() as u64, ticks);
    let (tick, t_col, read_ok, delivered) =
        (csv.col("tick"), csv.col("t_s"), csv.col("read_ok"), csv.col("delivered"));
    for (k, row) in csv.rows.iter().enumerate() {
        assert_eq!(row[tick].parse::<usize>().unwrap(), k);
    }
    let dt = PuppetFile::default_puppet(None).unwrap().settings.period_s();
    for servo in &config.servos {
        let (low, high) = servo.limit_ticks();
        let step = servo.velocity_limit_rad_s / servo.rad_per_tick();
        let g = csv.col(&format!("goal_{}", servo.id));
        let p = csv.col(&format!("present_{}", servo.id));
        let mut last_delivered: Option<(i64, f64)> = None;
        let mut previous: Option<i64> = None;
        for row in &csv.rows {
            let t: f64 = row[t_col].parse().unwrap();
            let Ok(goal) = row[g].parse::<i64>() else {
                (last_delivered, previous) = (None, None);
                continue;
            };
            assert!((low..=high).contains(&goal), "servo {}: goal {goal} at {t} s", servo.id);
            // A goal within one step of where the servo stands: how a recovery resumes (the
            // servo may not have followed the goals before it, e.g. rebooted with torque off).
            let near = ((goal - row[p].parse::<i64>().unwrap()).abs() as f64) <= step * dt + 2.0;
            let stay = row[read_ok] == "1" && near;
            if let Some((d, td)) = last_delivered.filter(|_| !stay) {
                let allowed = step * (t - td) + 2.0;
                assert!(
                    ((goal - d).abs() as f64) <= allowed,
                    "servo {}: goal {goal} at {t} s is {} ticks from the last delivered {d} ({td} s); at most {allowed:.0}",
                    servo.id,
                    (goal - d).abs()
                );
            }
            if row[read_ok] == "0"
                && let Some(p) = previous
            {
                assert!(
                    ((goal - p).abs() as f64) <= step * dt + 2.0,
                    "servo {}: a failed read moved the goal at {t} s",
                    servo.id
                );
            }
            if row[delivered] == "1" {
                last_delivered = Some((goal, t));
            }
            previous = Some(goal);
        }
    }
}
