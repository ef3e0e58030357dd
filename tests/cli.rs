//! `flinch check` and `flinch skeleton`: the documented JSON, complete and exact, and errors.

use glam::{DQuat, DVec3};
use serde_json::Value;

use crate::support::{Rng, data_file, flinch, flinch_json};
use flinch::config::PuppetFile;
use flinch::puppet::Puppet;
use flinch::puppet::mapping;
use flinch::skeleton::{Joint, Pose};

fn vec3(v: &Value) -> DVec3 {
    let a: Vec<f64> = v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    DVec3::new(a[0], a[1], a[2])
}

/// Forward kinematics from `check --json` alone, by the documented convention: a servo's angle
/// is sign × (ticks − offset_ticks) × 2π / ticks_per_rev; a joint's rotation is the product of
/// R(axis, angle) over its servos in the order listed; positions compose from rest centres.
fn fk_from_json(report: &Value, ticks: &[i64]) -> Vec<(String, DVec3)> {
    let mut rotation = std::collections::HashMap::<String, DQuat>::new();
    let servos = report["servos"].as_array().unwrap();
    assert_eq!(servos.len(), ticks.len(), "a tick per servo");
    for (s, &t) in servos.iter().zip(ticks) {
        let angle = s["sign"].as_f64().unwrap()
            * (t - s["offset_ticks"].as_i64().unwrap()) as f64
            * std::f64::consts::TAU
            / s["ticks_per_rev"].as_f64().unwrap();
        let q = DQuat::from_axis_angle(vec3(&s["axis"]).normalize(), angle);
        let joint = s["joint"].as_str().unwrap().to_owned();
        let r = rotation.entry(joint).or_insert(DQuat::IDENTITY);
        *r *= q;
    }
    let joints = report["joints"].as_array().unwrap();
    let mut world: Vec<(String, DVec3, DQuat)> = Vec::new();
    for j in joints {
        let name = j["name"].as_str().unwrap().to_owned();
        let c = vec3(&j["center"]);
        let q = rotation.get(&name).copied().unwrap_or(DQuat::IDENTITY);
        let (p, r) = match j["parent"].as_str() {
            None => (c, q),
            Some(parent) => {
                // Parents are listed before children.
                let (_, pp, pr) = world.iter().find(|(n, _, _)| n == parent).expect("parent first");
                let pc = vec3(&joints.iter().find(|k| k["name"] == parent).unwrap()["center"]);
                (*pp + *pr * (c - pc), *pr * q)
            }
        };
        world.push((name, p, r));
    }
    world.into_iter().map(|(n, p, _)| (n, p)).collect()
}

fn check_fk_matches_library(args: &[&str], config: &Puppet) {
    let report = flinch_json(args);
    assert_eq!(report["servos"].as_array().unwrap().len(), config.servos.len());
    assert_eq!(report["joints"].as_array().unwrap().len(), 18);
    let mut rng = Rng::new(7);
    for _ in 0..50 {
        let ticks: Vec<i64> = config
            .servos
            .iter()
            .map(|s| {
                let (lo, hi) = s.limit_ticks();
                rng.range(lo as f64, hi as f64).round() as i64
            })
            .collect();
        let ticks32: Vec<i32> = ticks.iter().map(|&t| t as i32).collect();
        let mut angles = vec![0.0; ticks.len()];
        mapping::angles_from_ticks(config, &ticks32, &mut angles);
        let mut pose = Pose::rest();
        mapping::pose_from_servo_angles(config, &angles, &mut pose);
        let frames = config.body.frames(&pose);
        for (name, p) in fk_from_json(&report, &ticks) {
            let j = Joint::from_canonical(&name).unwrap();
            let d = (frames.position(j) - p).length();
            assert!(d < 1e-12, "{name}: JSON FK and library FK differ by {d:.3e} m");
        }
    }
}

#[test]
fn check_json_on_the_default_puppet_is_complete_and_exact() {
    let config = PuppetFile::default_puppet(None).unwrap().puppet;
    check_fk_matches_library(&["check", "--json"], &config);
    let report = flinch_json(&["check", "--json"]);
    assert_eq!(report["buses"][0]["baud_rate"], 1_000_000);
    assert_eq!(report["buses"][0]["servos"].as_array().unwrap().len(), 23);
    let s0 = &report["servos"][0];
    for key in [
        "id",
        "model",
        "joint",
        "axis",
        "sign",
        "offset_ticks",
        "ticks_per_rev",
        "min_rad",
        "max_rad",
        "velocity_limit_rad_s",
    ] {
        assert!(!s0[key].is_null(), "servo field {key} missing");
    }
    assert_eq!(s0["model"], "XM430-W350");
    assert_eq!(s0["ticks_per_rev"], 4096);
    // Canonical names everywhere, even though the puppet file says l_ankle.
    let ankle: Vec<_> = report["servos"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| s["joint"] == "l_talocrural")
        .map(|s| s["id"].as_u64().unwrap())
        .collect();
    assert_eq!(ankle, [13, 14]);
    let passive: Vec<&str> =
        report["passive_joints"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
    assert!(passive.contains(&"humanoid_root") && passive.contains(&"l_radiocarpal"));
    let root = &report["joints"][0];
    assert_eq!(root["name"], "humanoid_root");
    assert_eq!(vec3(&root["center"]), DVec3::new(0.0, 0.824, 0.0277));
}

#[test]
fn check_json_on_the_op3_puppet_is_complete_and_exact() {
    let path = crate::support::root().join("config/robotis-op3.toml");
    let config = PuppetFile::load(&path, None).unwrap().puppet;
    check_fk_matches_library(&["check", "config/robotis-op3.toml", "--json"], &config);
    let report = flinch_json(&["check", "config/robotis-op3.toml", "--json"]);
    let ids: Vec<u64> =
        report["servos"].as_array().unwrap().iter().map(|s| s["id"].as_u64().unwrap()).collect();
    assert_eq!(ids, (1..=20).collect::<Vec<_>>());
    assert_eq!(report["servos"][18]["joint"], "skullbase");
    assert_eq!(report["buses"][0]["baud_rate"], 2_000_000);
}

#[test]
fn check_table_lists_servos_and_passive_joints() {
    let out = flinch(&["check"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("23 servos"), "{text}");
    assert!(text.contains("passive joints"), "{text}");
    assert!(text.lines().any(|l| l.trim_start().starts_with("13  XL430-W250  l_talocrural")), "{text}");
}

#[test]
fn check_warns_of_faulty_segment_geometry_and_still_succeeds() {
    let dir = crate::support::temp_dir("cli-faulty-geometry");
    let jin = std::fs::read_to_string(data_file("hanim/KoreanCharacter01Jin.x3d")).unwrap();
    let model = dir.join("faulty.x3d");
    std::fs::write(&model, jin.replacen("coordIndex='0 1 2 -1", "coordIndex='0 1 99999 -1", 1)).unwrap();
    let puppet_text =
        std::fs::read_to_string(crate::support::root().join("config/loa1-puppet.toml")).unwrap();
    let puppet = dir.join("puppet.toml");
    let source = format!("source = {:?}", model.to_str().unwrap());
    std::fs::write(&puppet, puppet_text.replacen("source = \"builtin\"", &source, 1)).unwrap();
    let out = flinch(&["check", puppet.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    let warning = text.lines().find(|l| l.starts_with("warning: the model's segment geometry is faulty"));
    assert!(warning.is_some_and(|w| w.contains("faulty.x3d:") && w.contains("99999")), "{text}");
    let json = flinch_json(&["check", puppet.to_str().unwrap(), "--json"]);
    assert!(json["segment_geometry_fault"].as_str().unwrap().contains("coordIndex[2] = 99999"), "{json}");
    let fine = flinch_json(&["check", "--json"]);
    assert!(fine["segment_geometry_fault"].is_null());
}

#[test]
fn skeleton_json_on_each_shared_model() {
    for (file, count, missing) in [
        ("hanim/KoreanCharacter01Jin.x3d", 18, 0),
        ("hanim/HAnimSpecificationLOA3Invisible.x3d", 94, 0),
        ("hanim/DiamondManLOA-0.wrl", 17, 3),
    ] {
        let path = data_file(file);
        let report = flinch_json(&["skeleton", path.to_str().unwrap(), "--json"]);
        let joints = report["joints"].as_array().unwrap();
        assert_eq!(joints.len(), count, "{file}");
        assert_eq!(report["missing_loa1"].as_array().unwrap().len(), missing, "{file}");
        for j in joints {
            for key in ["name", "canonical", "parent", "center", "loa1"] {
                assert!(j.get(key).is_some(), "{file}: joint field {key} missing");
            }
        }
        let loa1 = joints.iter().filter(|j| j["loa1"] == true).count();
        assert_eq!(loa1, 18 - missing, "{file}");
    }
    // Spot values (the loaders' own tests check every centre against independent numbers).
    let jin =
        flinch_json(&["skeleton", data_file("hanim/KoreanCharacter01Jin.x3d").to_str().unwrap(), "--json"]);
    let root = jin["joints"].as_array().unwrap().iter().find(|j| j["name"] == "humanoid_root").unwrap();
    // center='0 35.799999 -0.707600' times the humanoid scale 0.0225.
    assert!((vec3(&root["center"]) - DVec3::new(0.0, 35.799999 * 0.0225, -0.7076 * 0.0225)).length() < 1e-9);
    let dm = flinch_json(&["skeleton", data_file("hanim/DiamondManLOA-0.wrl").to_str().unwrap(), "--json"]);
    let ankle = dm["joints"].as_array().unwrap().iter().find(|j| j["name"] == "l_ankle").unwrap();
    assert_eq!(ankle["canonical"], "l_talocrural");
    assert_eq!(vec3(&ankle["center"]), DVec3::new(0.1101, 0.0656, -0.0736));
}

#[test]
fn check_on_the_jin_and_loa3_models() {
    for file in ["hanim/KoreanCharacter01Jin.x3d", "hanim/HAnimSpecificationLOA3Invisible.x3d"] {
        let path = data_file(file);
        let args = ["check", "--skeleton", path.to_str().unwrap(), "--json"];
        let config = PuppetFile::default_puppet(Some(&path)).unwrap().puppet;
        check_fk_matches_library(&args, &config);
        let report = flinch_json(&args);
        let skel = flinch_json(&["skeleton", path.to_str().unwrap(), "--json"]);
        // Every LOA-1 joint's centre is the model's.
        for j in report["joints"].as_array().unwrap() {
            assert_eq!(j["synthesized"], false, "{file}: {}", j["name"]);
            let from_model =
                skel["joints"].as_array().unwrap().iter().find(|k| k["canonical"] == j["name"]).unwrap();
            assert_eq!(j["center"], from_model["center"], "{file}: {}", j["name"]);
            assert_eq!(j["parent"], from_model["loa1_parent"], "{file}: {}", j["name"]);
        }
    }
    // Jin's own tree: hips hang from the root, shoulders and vl5 from the sacroiliac.
    let jin = data_file("hanim/KoreanCharacter01Jin.x3d");
    let report = flinch_json(&["check", "--skeleton", jin.to_str().unwrap(), "--json"]);
    let parent = |n: &str| {
        report["joints"].as_array().unwrap().iter().find(|j| j["name"] == n).unwrap()["parent"].clone()
    };
    assert_eq!(parent("l_hip"), "humanoid_root");
    assert_eq!(parent("l_shoulder"), "sacroiliac");
    assert_eq!(parent("vl5"), "sacroiliac");
}

#[test]
fn check_on_diamondman_fails_naming_vl5() {
    let path = data_file("hanim/DiamondManLOA-0.wrl");
    let out = flinch(&["check", "--skeleton", path.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.contains("vl5"), "{err}");
    // file:line:column of the servo that actuates vl5, and its key.
    assert!(err.contains("config/loa1-puppet.toml:"), "{err}");
    assert!(err.contains("servo[20].joint"), "{err}");
    // The OP3 puppet does not actuate vl5 or the toes, so it runs on DiamondMan.
    let ok = flinch(&["check", "config/robotis-op3.toml", "--skeleton", path.to_str().unwrap()]);
    assert!(ok.status.success(), "{}", String::from_utf8_lossy(&ok.stderr));
}

#[test]
fn invalid_config_exits_nonzero_with_position_and_key() {
    let dir = std::env::temp_dir().join(format!("flinch-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("bad.toml");
    let text = std::fs::read_to_string(crate::support::root().join("config/loa1-puppet.toml"))
        .unwrap()
        .replacen("id = 23", "id = 1", 1);
    std::fs::write(&file, text).unwrap();
    let out = flinch(&["check", file.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.contains("bad.toml:") && err.contains("servo[22].id") && err.contains("used twice"), "{err}");
    let malformed = dir.join("malformed.x3d");
    std::fs::write(
        &malformed,
        "<X3D><Scene><HAnimHumanoid><HAnimJoint name='humanoid_root'\n center='0 1'/>",
    )
    .unwrap();
    let out = flinch(&["skeleton", malformed.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.contains("malformed.x3d:"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}
