//! The recorder end to end: a run through the channel into a temp directory, its MCAP read by
//! the PyPI `mcap` reader (tests/python/read_mcap.py), its CSV and summary.json checked here.

use std::ffi::{OsStr, OsString};
use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::{Value, json};

use crate::support::{Rng, root};
use flinch::behavior::idle::{IdleDetail, IdleEntry};
use flinch::record::sample::{Record, RunEnd, RunInfo, Sample};
use flinch::record::{CSV_FILE, LayerReports, MCAP_FILE, SUMMARY_FILE, spawn};
use flinch::tick::{Behaviors, Event, FaultKind, ShutdownReason};

const SERVOS: [(u8, &str, &str); 5] = [
    (1, "l_hip_0", "l_hip"),
    (2, "l_hip_1", "l_hip"),
    (3, "l_knee_0", "l_knee"),
    (7, "skullbase_0", "skullbase"),
    (8, "skullbase_1", "skullbase"),
];
const TICKS: u64 = 4000;
const RATE_HZ: f64 = 1000.0;

fn info() -> RunInfo {
    RunInfo {
        puppet: "bench".into(),
        scenario: "walk-hazard".into(),
        rate_hz: RATE_HZ,
        seed: 7,
        backend: "sim".into(),
        simulated_clock: true,
        servo_ids: SERVOS.iter().map(|s| s.0).collect(),
        axis_names: SERVOS.iter().map(|s| s.1.to_owned()).collect(),
        joints: SERVOS.iter().map(|s| s.2.to_owned()).collect(),
        scene: None,
    }
}

/// A walk with random lateness, an overrun of 3 cycles every 500, an e-stop with torque off
/// (no goals) over 2000..2100, no hazards in the first second, and a shutdown over the last 100
/// cycles ending in torque off.
fn samples() -> Vec<Sample> {
    let mut rng = Rng::new(0xF11C);
    let mut slot = 0u64;
    (0..TICKS)
        .map(|tick| {
            let mut s = Sample {
                tick,
                n_servos: SERVOS.len() as u16,
                read_ok: true,
                lateness_us: rng.range(2.0, 40.0),
                phase_us: [rng.range(100.0, 200.0), 30.0, rng.range(50.0, 90.0)],
                behaviors: Behaviors::WALK,
                min_hazard_distance_m: if tick < 1000 { f64::INFINITY } else { rng.range(-0.01, 0.4) },
                ..Sample::default()
            };
            if tick % 500 == 499 {
                slot += 3;
                s.lateness_us = 3400.0;
                s.push_event(Event::Overrun { skipped: 3, late_us: 3400.0 });
            }
            s.t_s = slot as f64 / RATE_HZ;
            slot += 1;
            let estop = (2000..2100).contains(&tick);
            let shutdown = tick >= TICKS - 100;
            for k in 0..SERVOS.len() {
                s.commanded_rad[k] = rng.range(-1.0, 1.0);
                let goal = 2048 + (s.commanded_rad[k] * 651.9) as i32;
                s.goal[k] = (!estop && tick + 1 != TICKS).then_some(goal);
                s.present[k] = goal + rng.range(-5.0, 5.0) as i32;
            }
            if estop {
                s.behaviors = Behaviors::ESTOP;
            }
            if shutdown {
                s.behaviors = Behaviors::SHUTDOWN;
            }
            match tick {
                0 => s.push_event(Event::BehaviorStart(Behaviors::WALK)),
                1234 => {
                    s.read_ok = false;
                    s.push_event(Event::Fault { kind: FaultKind::Checksum, id: Some(3), code: 0, bus: None });
                }
                2000 => s.push_event(Event::EStop { torque_off: true }),
                2100 => s.push_event(Event::Reset),
                t if t == TICKS - 100 => {
                    s.push_event(Event::BehaviorStop(Behaviors::WALK));
                    s.push_event(Event::ShutdownStart { reason: ShutdownReason::Completed });
                }
                t if t == TICKS - 1 => s.push_event(Event::TorqueOff),
                _ => {}
            }
            s
        })
        .collect()
}

fn temp_dir() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("flinch-it-record-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// The interpreter with the pinned Python `mcap` reader.
fn python() -> OsString {
    std::env::var_os("FLINCH_PYTHON").unwrap_or_else(|| {
        panic!(
            "FLINCH_PYTHON is not set: run scripts/test.sh, which creates .venv with the pinned \
             Python mcap reader and sets it (or set FLINCH_PYTHON=.venv/bin/python yourself)"
        )
    })
}

/// Reads `path` with tests/python/read_mcap.py.
fn read_mcap_with_python(python: &OsStr, path: &Path) -> Value {
    let out = Command::new(python)
        .arg(root().join("tests/python/read_mcap.py"))
        .arg(path)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", python.to_string_lossy()));
    assert!(out.status.success(), "read_mcap.py failed: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn a_recorded_run_reads_back_with_the_python_mcap_reader() {
    let python = python();
    let base = temp_dir();
    let dir = base.join("run");
    let samples = samples();
    let (tx, handle) = spawn(&dir, 256).unwrap();
    tx.send(Record::Start(Box::new(info()))).unwrap();
    for s in &samples {
        tx.send(Record::Sample(*s)).unwrap();
    }
    let idle = IdleEntry {
        t_s: 0.1,
        side: "left".into(),
        segment: Some("r_thigh".into()),
        amplitude_m: 0.03,
        duration_ms: None,
        on_demand: false,
        aborted: true,
        detail: IdleDetail::Scratch {
            target: [0.1, 0.5, 0.05],
            normal: [0.0, 0.0, 1.0],
            stroke: [0.03, 0.0, 0.0],
            strokes: 4,
        },
    };
    tx.send(Record::End(Box::new(RunEnd {
        reason: ShutdownReason::Completed,
        torque_off: true,
        torque_unconfirmed: Vec::new(),
        error: None,
        dropped_samples: 0,
        overruns: 24,
        events: Vec::new(),
        layers: LayerReports { idle: Some(vec![idle]), ..LayerReports::default() },
    })))
    .unwrap();
    let summary = handle.finish().unwrap();
    assert_eq!(summary.ticks, TICKS);

    // MCAP, through the Python reader.
    let m = read_mcap_with_python(&python, &dir.join(MCAP_FILE));
    assert_eq!(m["errors"], json!([]), "{:#}", m["errors"]);
    let n_events = samples.iter().map(|s| s.events().count()).sum::<usize>();
    assert_eq!(n_events, 8 + 7);
    let total = 7 * TICKS as usize + n_events;
    assert_eq!(m["statistics"]["message_count"], total);
    assert_eq!(m["linear_count"], total);
    assert_eq!(m["statistics"]["channel_count"], 8);
    assert_eq!(m["statistics"]["metadata_count"], 1);
    assert_eq!(m["statistics"]["message_start_time"], 0);
    assert_eq!(m["statistics"]["message_end_time"], (samples.last().unwrap().t_s * 1e9).round() as u64);
    assert_eq!(m["compression"], json!(["zstd"]));
    let channels = m["channels"].as_object().unwrap();
    let topics: Vec<&str> = channels.keys().map(String::as_str).collect();
    assert_eq!(
        topics,
        [
            "/behaviors",
            "/events",
            "/hazard_distance",
            "/joint_states",
            "/root",
            "/servo/goal",
            "/servo/present",
            "/timing"
        ]
    );
    for (topic, schema) in [
        ("/joint_states", "flinch.JointStates"),
        ("/servo/goal", "flinch.ServoGoals"),
        ("/servo/present", "flinch.ServoPresent"),
        ("/behaviors", "flinch.Behaviors"),
        ("/hazard_distance", "flinch.HazardDistance"),
        ("/timing", "flinch.Timing"),
        ("/root", "flinch.Root"),
        ("/events", "flinch.Event"),
    ] {
        let c = &channels[topic];
        assert_eq!(c["schema"], schema);
        assert_eq!(c["schema_title"], schema);
        assert_eq!(c["schema_encoding"], "jsonschema");
        assert_eq!(c["message_encoding"], "json");
        if topic != "/events" {
            assert_eq!(c["count"], TICKS, "{topic}");
        }
    }
    assert_eq!(channels["/events"]["count"], n_events);

    let js = &channels["/joint_states"]["first"];
    assert_eq!(js["name"], json!(["l_hip_0", "l_hip_1", "l_knee_0", "skullbase_0", "skullbase_1"]));
    assert_eq!(js["timestamp"], json!({"sec": 0, "nsec": 0}));
    assert!((js["position"][3].as_f64().unwrap() - samples[0].commanded_rad[3]).abs() < 1e-15);
    let last_goal = &channels["/servo/goal"]["last"];
    assert_eq!(last_goal["id"], json!([1, 2, 3, 7, 8]));
    assert_eq!(last_goal["goal"], json!([null, null, null, null, null]));
    assert_eq!(channels["/behaviors"]["last"]["behaviors"], "shutdown");
    assert_eq!(channels["/behaviors"]["last"]["active"], json!(["shutdown"]));
    assert_eq!(channels["/hazard_distance"]["first"]["min_distance_m"], Value::Null);
    assert_eq!(channels["/events"]["first"]["type"], "behavior_start");
    assert_eq!(channels["/events"]["first"]["behavior"], "walk");
    assert_eq!(channels["/events"]["last"]["type"], "torque_off");
    assert_eq!(
        m["event_types"],
        json!({"behavior_start": 1, "behavior_stop": 1, "fault": 1, "estop": 1, "reset": 1,
               "overrun": 8, "shutdown_start": 1, "torque_off": 1})
    );
    let run = &m["metadata"]["run"];
    assert_eq!(run["servo_ids"], "[1,2,3,7,8]");
    assert_eq!(run["scenario"], "walk-hazard");
    assert_eq!(run["simulated_clock"], "true");

    // CSV: header, one row per cycle, gaps in t_s only, empty cells.
    let csv = std::fs::read_to_string(dir.join(CSV_FILE)).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "tick,t_s,lateness_us,l_hip_0_rad,l_hip_1_rad,l_knee_0_rad,skullbase_0_rad,\
         skullbase_1_rad,goal_1,goal_2,goal_3,goal_7,goal_8,present_1,present_2,present_3,\
         present_7,present_8,behaviors,min_hazard_distance_m,root_x_m,root_y_m,root_z_m,read_ok,delivered,\
         read_us,compute_us,write_us"
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), TICKS as usize);
    let mut gaps = 0;
    for (i, row) in rows.iter().enumerate() {
        assert_eq!(row[0].parse::<usize>().unwrap(), i);
        assert_eq!(row[1].parse::<f64>().unwrap(), samples[i].t_s);
        if i > 0 {
            let dt = samples[i].t_s - samples[i - 1].t_s;
            if dt > 1.5 / RATE_HZ {
                gaps += 1;
                assert!((dt - 4.0 / RATE_HZ).abs() < 1e-9, "a 3-cycle overrun at {i}");
            }
        }
    }
    assert_eq!(gaps, 8);
    assert!(rows[2050][8..13].iter().all(|c| c.is_empty()), "e-stop");
    assert_eq!(rows[2050][18], "estop");
    assert_eq!(rows[5][19], "", "no hazards");
    assert_eq!(rows[3950][18], "shutdown");

    // summary.json.
    let s: Value = serde_json::from_str(&std::fs::read_to_string(dir.join(SUMMARY_FILE)).unwrap()).unwrap();
    assert_eq!(s["ticks"], TICKS);
    assert_eq!(s["rate_hz"], RATE_HZ);
    assert_eq!(s["dropped_samples"], 0);
    assert_eq!(s["overruns"], 24);
    assert_eq!(s["overrun_events"]["count"], 8);
    assert_eq!(s["faults"]["checksum"], 1);
    assert_eq!(s["failed_reads"], 1);
    assert_eq!(s["estop_events"]["count"], 2);
    assert_eq!(
        s["shutdown"],
        json!({"reason": "completed", "torque_off": true, "torque_unconfirmed": [],
               "start_tick": TICKS - 100, "torque_off_tick": TICKS - 1})
    );
    assert_eq!(s["behavior_events"][1]["event"], "stop");
    assert_eq!(s["idle"][0]["kind"], "scratch");
    assert_eq!(s["idle"][0]["segment"], "r_thigh");
    assert!(s["idle"][0]["duration_ms"].is_null());
    assert!(s.get("reflexes").is_none() && s.get("mocap").is_none(), "unreported layers are left out");
    let late = &s["lateness_us"];
    assert_eq!(late["max"], 3400.0);
    assert!(late["p50"].as_f64().unwrap() > 15.0 && late["p50"].as_f64().unwrap() < 27.0);
    assert!(late["p99"].as_f64().unwrap() <= late["p99_9"].as_f64().unwrap());
    assert!(s["phase_us"]["read"]["p50"].as_f64().unwrap() > 100.0);

    std::fs::remove_dir_all(base).unwrap();
}
