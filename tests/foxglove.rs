//! The run in Foxglove's schemas: `/tf` and `/scene` in `trajectory.mcap`, read back with the
//! PyPI mcap reader and Foxglove's published protobuf schemas, `/tf` checked against forward
//! kinematics rebuilt in Python from `flinch check --json` and the logged present ticks.

use std::process::Command;

use serde_json::Value;

use crate::support::{flinch, python, root};

fn check_run(scenario: &str, duration: &str) -> Value {
    let dir = std::env::temp_dir().join(format!("flinch-it-foxglove-{}-{scenario}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let path = format!("config/scenarios/{scenario}.toml");
    let log = dir.join("run");
    let out = flinch(&[
        "run",
        &path,
        "--fast",
        "--no-socket",
        "--duration",
        duration,
        "--log",
        log.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let check = flinch(&["check", "--json"]);
    assert!(check.status.success());
    let check_path = dir.join("check.json");
    std::fs::write(&check_path, &check.stdout).unwrap();
    let out = Command::new(python())
        .arg(root().join("tests/python/check_foxglove.py"))
        .arg(log.join("trajectory.mcap"))
        .arg(&check_path)
        .output()
        .expect("run check_foxglove.py");
    assert!(out.status.success(), "check_foxglove.py: {}", String::from_utf8_lossy(&out.stderr));
    let _ = std::fs::remove_dir_all(&dir);
    serde_json::from_slice(&out.stdout).unwrap()
}

fn assert_tf_is_the_body(r: &Value) {
    let ticks = r["counts"]["/servo/present"].as_u64().unwrap();
    assert!(ticks > 100, "{r}");
    assert_eq!(r["tf_messages"].as_u64(), Some(ticks), "one /tf message per recorded tick: {r}");
    assert_eq!(r["tf_in_order"], true);
    assert_eq!(r["tf_times_match_samples"], true, "/tf log times are the ticks' times");
    assert_eq!(r["frames_ok"], true, "frames are the joints, parented as in check --json");
    let err = r["position_error_m"].as_f64().unwrap();
    assert!(err <= 1e-6, "joint positions from /tf differ from FK of the present ticks by {err} m");
    let entities: Vec<&str> =
        r["scene_entities"].as_array().unwrap().iter().map(|e| e.as_str().unwrap()).collect();
    assert_eq!(entities.iter().filter(|e| e.starts_with("body/")).count(), 18, "{entities:?}");
}

#[test]
fn a_reflex_run_shows_the_body_hazard_and_contact_in_foxglove_schemas() {
    let r = check_run("walk-into-heat", "3");
    assert_tf_is_the_body(&r);
    let entities = r["scene_entities"].as_array().unwrap();
    assert!(entities.iter().any(|e| e == "hazard/hot-rail"), "{entities:?}");
    assert!(entities.iter().any(|e| e.as_str().unwrap().starts_with("contact/r_hand/")), "{entities:?}");
}

#[test]
fn tf_follows_the_root_through_a_weight_shift() {
    // idle-calm shifts the weight from 0.5 s: the root moves over the planted feet.
    let r = check_run("idle-calm", "4");
    assert_tf_is_the_body(&r);
    let travel = r["root_travel_m"].as_f64().unwrap();
    assert!(travel > 0.01, "the root moved {travel} m");
}

#[test]
fn the_shipped_layout_shows_topics_the_run_writes() {
    let text = std::fs::read_to_string(root().join("config/foxglove/flinch.json")).unwrap();
    let layout: Value = serde_json::from_str(&text).unwrap();
    let panels = layout["configById"].as_object().unwrap();
    assert!(panels.keys().any(|k| k.starts_with("3D!")), "a 3D panel");
    let topics: Vec<&str> =
        flinch::record::mcap::TOPICS.iter().chain(&flinch::record::mcap::FOXGLOVE_TOPICS).copied().collect();
    let mut plotted = 0;
    for (id, panel) in panels {
        for path in panel["paths"].as_array().into_iter().flatten() {
            let value = path["value"].as_str().unwrap();
            let topic = value.split('.').next().unwrap();
            assert!(topics.contains(&topic), "{id} plots {value}, a topic the run does not write");
            plotted += 1;
        }
        for topic in panel["topics"].as_object().into_iter().flat_map(|t| t.keys()) {
            assert!(topics.contains(&topic.as_str()), "{id} shows {topic}");
        }
    }
    assert!(plotted >= 4, "joint plots");
    // The 3D view's frame is one /tf has.
    let follow = panels.values().find_map(|p| p["followTf"].as_str()).unwrap();
    assert_eq!(follow, flinch::record::foxglove::BASE_FRAME);
}

#[test]
fn a_foxglove_websocket_client_receives_the_body_while_the_puppet_runs() {
    use std::io::{BufRead, BufReader};
    let dir = std::env::temp_dir().join(format!("flinch-it-foxglove-live-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    // A real-clock run: the viewer connects while it goes.
    let mut child = Command::new(env!("CARGO_BIN_EXE_flinch"))
        .args(["run", "--duration", "4", "--no-socket", "--foxglove", "127.0.0.1:0", "--log"])
        .arg(dir.join("run"))
        .current_dir(root())
        .stderr(std::process::Stdio::piped())
        .stdout(std::process::Stdio::null())
        .spawn()
        .expect("start flinch run");
    let mut stderr = BufReader::new(child.stderr.take().unwrap());
    let mut url = None;
    let mut line = String::new();
    while url.is_none() && stderr.read_line(&mut line).unwrap() > 0 {
        url = line.split_whitespace().find(|w| w.starts_with("ws://")).map(str::to_owned);
        line.clear();
    }
    let url = url.expect("flinch says where it serves");
    // Keep reading stderr so the child never blocks on a full pipe.
    let drain = std::thread::spawn(move || std::io::copy(&mut stderr, &mut std::io::sink()));
    let out = Command::new(python())
        .arg(root().join("tests/python/foxglove_live.py"))
        .args([&url, "1.5"])
        .output()
        .expect("run foxglove_live.py");
    let status = child.wait().unwrap();
    let _ = drain.join();
    assert!(out.status.success(), "foxglove_live.py: {}", String::from_utf8_lossy(&out.stderr));
    assert!(status.success(), "flinch run --foxglove: {status}");
    let r: Value = serde_json::from_slice(&out.stdout).unwrap();
    let topics: Vec<(String, String)> = serde_json::from_value(r["topics"].clone()).unwrap();
    for topic in flinch::record::mcap::TOPICS {
        assert!(topics.contains(&(topic.to_owned(), "json".to_owned())), "{topic} advertised: {topics:?}");
    }
    for topic in flinch::record::mcap::FOXGLOVE_TOPICS {
        assert!(
            topics.contains(&(topic.to_owned(), "protobuf".to_owned())),
            "{topic} advertised: {topics:?}"
        );
    }
    // About 150 at 100 Hz in 1.5 s; any steady stream will do.
    let tf = r["counts"]["/tf"].as_u64().unwrap_or(0);
    assert!(tf >= 50, "/tf messages received: {r}");
    assert!(r["counts"]["/joint_states"].as_u64().unwrap_or(0) >= 50, "{r}");
    assert_eq!(r["tf_ok"], true, "every /tf decodes as foxglove.FrameTransforms with every joint");
    assert_eq!(r["tf_in_order"], true);
    let frames = r["frames"].as_array().unwrap();
    for j in flinch::skeleton::Joint::ALL {
        assert!(frames.iter().any(|f| f == j.name()), "{} in /tf", j.name());
    }
    let _ = std::fs::remove_dir_all(&dir);
}
