//! A puppet on several buses, end to end: in process (one simulator per bus) and over one
//! pseudo-terminal per bus from `flinch sim --pty --buses N`. Judged from the run's records and
//! what the simulated servos say.

use std::path::PathBuf;

use serde_json::Value;

use crate::support::{
    Csv, SimServer, faults_of, flinch, flinch_json, reconnections, run_fast, stderr, summary, temp_dir,
};
use flinch::config::PuppetFile;

fn read_p50_us(s: &Value) -> f64 {
    s["phase_us"]["read"]["p50"].as_f64().unwrap()
}

#[test]
fn four_buses_cost_their_slowest_and_a_lost_one_leaves_the_others_driven() {
    let one = temp_dir("bus1");
    let out = run_fast(&one, &["--duration", "2"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let four = temp_dir("bus4");
    let out = run_fast(&four, &["--duration", "5", "--buses", "4", "--bus-faults", "1:unplug=2s..3s"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let s = summary(&four);
    assert_eq!(s["shutdown"]["reason"], "completed");
    assert_eq!(s["shutdown"]["torque_off"], true);

    // The read goes out on the four buses at once: it costs the slowest bus (7 of 23 servos at
    // 1 Mbps: 1.34 ms with Return Delay), not the sum of them (2.29 ms on one bus).
    let (single, split) = (read_p50_us(&summary(&one)), read_p50_us(&s));
    assert!((2200.0..2400.0).contains(&single), "one bus reads in {single} µs");
    assert!(split < 0.45 * single, "four buses read in {split} µs, one in {single} µs");

    // Bus 1 (the right leg: servos 15–20) was unplugged: one disconnect, on bus 1.
    let lost = faults_of(&s, "disconnected");
    assert_eq!(lost.len(), 1, "{lost:?}");
    assert_eq!(lost[0]["bus"], 1);
    assert!(stderr(&out).contains("read failed on bus 1"), "{}", stderr(&out));
    assert!(stderr(&out).contains("bus 1 has not answered 5 times in a row"), "{}", stderr(&out));
    // Only bus 1's servos missed their goals long enough for their Bus Watchdog to expire:
    // the other buses were written every cycle of the outage.
    let watchdog = faults_of(&s, "watchdog");
    assert_eq!(watchdog.len(), 1, "{watchdog:?}");
    assert_eq!(watchdog[0]["bus"], 1);
    assert_eq!(watchdog[0]["code"], 6, "the six servos of bus 1 tripped, no others");
    assert!(stderr(&out).contains("servo 15, 16, 17, 18, 19, 20 had expired"), "{}", stderr(&out));
    assert_eq!(s["reconnects"], 1);
    let back = reconnections(&s);
    assert_eq!(back[0]["reopened"], true, "bus 1's port was opened again");

    // After the outage every servo follows its goal again.
    let csv = Csv::read(&four.join("trajectory.csv"));
    let config = PuppetFile::default_puppet(None).unwrap().puppet;
    let (t, behaviors) = (csv.col("t_s"), csv.col("behaviors"));
    let after_s = back[0]["t_s"].as_f64().unwrap() + 0.8;
    let mut checked = 0;
    for row in csv
        .rows
        .iter()
        .filter(|r| r[t].parse::<f64>().unwrap() > after_s && !r[behaviors].contains("shutdown"))
    {
        for s in &config.servos {
            let (g, p) =
                (&row[csv.col(&format!("goal_{}", s.id))], &row[csv.col(&format!("present_{}", s.id))]);
            if let (Ok(g), Ok(p)) = (g.parse::<i64>(), p.parse::<i64>()) {
                assert!((g - p).abs() <= 40, "servo {} at {}: goal {g}, present {p}", s.id, row[t]);
                checked += 1;
            }
        }
    }
    assert!(checked > 23 * 50, "{checked} readings checked");
}

#[test]
fn a_fault_spec_for_a_bus_the_puppet_lacks_is_refused() {
    let dir = temp_dir("nobus");
    let out = run_fast(&dir, &["--duration", "1", "--buses", "2", "--bus-faults", "2:unplug=1s..2s"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("--bus-faults 2:…: the puppet has 2 bus(es), 0–1"), "{}", stderr(&out));
}

fn args<'a>(flag: &'a str, paths: &'a [PathBuf]) -> Vec<&'a str> {
    paths.iter().flat_map(|p| [flag, p.to_str().unwrap()]).collect()
}

#[test]
fn sim_serves_a_pty_per_bus_and_doctor_scan_and_run_use_them_all() {
    let sim = SimServer::start_buses(2, &["--buses", "2"]);
    assert_ne!(sim.paths[0], sim.paths[1]);
    let config = PuppetFile::default_puppet(None).unwrap();
    let mut split = config.settings.clone();
    split.split_buses(2, |id| config.puppet.bus_group(id)).unwrap();

    // scan: each bus answers with its own servos, and every servo is found once.
    let mut cmd = vec!["scan", "--baud", "1000000", "--json"];
    cmd.extend(args("--port", &sim.paths));
    let found = flinch_json(&cmd);
    for (i, bus) in split.buses.iter().enumerate() {
        let here: Vec<u64> = found
            .as_array()
            .unwrap()
            .iter()
            .filter(|f| f["port"] == sim.paths[i].to_str().unwrap())
            .map(|f| f["id"].as_u64().unwrap())
            .collect();
        let want: Vec<u64> = bus.servos.iter().map(|&id| u64::from(id)).collect();
        assert_eq!(here, want, "bus {i}");
    }

    // doctor: every bus checked and passed, the servos where the puppet has them.
    let mut cmd = vec!["doctor", "--buses", "2", "--json"];
    cmd.extend(args("--sim-pty", &sim.paths));
    let report = flinch_json(&cmd);
    assert_eq!(report["passed"], true, "{report}");
    let buses = report["buses"].as_array().unwrap();
    assert_eq!(buses.len(), 2);
    for (i, b) in buses.iter().enumerate() {
        assert_eq!(b["bus"], i);
        assert_eq!(b["passed"], true, "{b}");
    }
    // The ports in the wrong order: each servo answers on a bus the puppet does not have it on.
    let swapped = [sim.paths[1].clone(), sim.paths[0].clone()];
    let mut cmd = vec!["doctor", "--buses", "2"];
    cmd.extend(args("--sim-pty", &swapped));
    let out = flinch(&cmd);
    assert_eq!(out.status.code(), Some(1));
    let text = String::from_utf8_lossy(&out.stdout);
    let first_right_leg = split.buses[1].servos[0];
    assert!(
        text.contains(&format!("servo {first_right_leg}: answers"))
            && text.contains("give the ports in bus order"),
        "{text}"
    );

    // One pty for both buses, or scanned twice: refused before anything is opened.
    let twice = [sim.paths[0].clone(), sim.paths[0].clone()];
    for mut cmd in [vec!["run", "--no-socket", "--buses", "2"], vec!["doctor", "--buses", "2"]] {
        cmd.extend(args("--sim-pty", &twice));
        let out = flinch(&cmd);
        assert!(!out.status.success(), "{cmd:?}");
        let want = format!("--sim-pty {} is given twice", sim.paths[0].display());
        assert!(stderr(&out).contains(&want), "{cmd:?}: {}", stderr(&out));
    }
    let mut cmd = vec!["scan", "--baud", "1000000"];
    cmd.extend(args("--port", &twice));
    let out = flinch(&cmd);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("is given twice"), "{}", stderr(&out));

    // run: start-up on both, then the loop drives both ptys.
    let dir = temp_dir("pty-buses");
    let mut cmd =
        vec!["run", "--no-socket", "--duration", "2", "--buses", "2", "--log", dir.to_str().unwrap()];
    cmd.extend(args("--sim-pty", &sim.paths));
    let out = flinch(&cmd);
    assert!(out.status.success(), "{}", stderr(&out));
    let s = summary(&dir);
    assert_eq!(s["shutdown"]["reason"], "completed");
    assert_eq!(s["shutdown"]["torque_off"], true);
    let csv = Csv::read(&dir.join("trajectory.csv"));
    for id in [split.buses[0].servos[0], split.buses[1].servos[0]] {
        let present = csv.col(&format!("present_{id}"));
        let values: Vec<i64> = csv.rows.iter().filter_map(|r| r[present].parse().ok()).collect();
        assert!(values.len() > 150, "servo {id}: {} readings", values.len());
        let spread = values.iter().max().unwrap() - values.iter().min().unwrap();
        assert!(spread > 5, "servo {id} moved {spread} ticks: its bus was driven");
    }
}
