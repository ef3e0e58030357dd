//! Reflexes end to end, judged on the simulator's servo state: contact, escape, clearance and
//! penetration are measured by the independent body of `tests/oracle.rs` (forward kinematics
//! written there from `flinch check --json`, distances from parry3d) on the recorded Present
//! Position ticks, not by flinch's own kinematics or proximity model.

use std::path::Path;

use glam::DVec3;
use serde_json::Value;

use crate::oracle::{Oracle, capsules_apart, separation, touch, triangles_at};
use crate::runs::{Row, Run, run_scenario, shipped, vec3};
use crate::support::root;
use flinch::behavior::reflex::obstacles;
use flinch::config::scenario::Scenario;
use flinch::proximity::PathPoint;
use flinch::skeleton::{Joint, Limb, Segment};

fn limb_segments(limb: Limb) -> Vec<Segment> {
    Segment::ALL.into_iter().filter(|s| s.limb_part().is_some_and(|(l, _)| l == limb)).collect()
}

/// The checks every static-hazard reflex must pass.
fn check_reflex(run: &Run, reflex: &Value) {
    check_reflex_after(run, reflex, f64::NEG_INFINITY);
}

/// Checks one reflex; the geometric contact that triggered it is the first after `after_s`.
fn check_reflex_after(run: &Run, reflex: &Value, after_s: f64) {
    check_reflex_within(run, reflex, after_s, 30.0);
}

/// [`check_reflex_after`] with the escape allowed `max_angle_deg` from the hazard normal (a
/// synergy blend leans away from it by design).
fn check_reflex_within(run: &Run, reflex: &Value, after_s: f64, max_angle_deg: f64) {
    let limb = Limb::from_name(reflex["limb"].as_str().unwrap()).unwrap();
    let segment = Segment::from_name(reflex["segment"].as_str().unwrap()).unwrap();
    let name = reflex["hazard"].as_str().unwrap();
    let hazard =
        run.scenario.hazards.iter().find(|h| h.name == name).unwrap_or_else(|| panic!("hazard {name}"));
    let period = run.period();
    let t_trigger = reflex["t_s"].as_f64().unwrap();
    let latency_s = reflex["latency_ms"].as_f64().unwrap() / 1000.0;
    let t_withdrawn = t_trigger + reflex["duration_ms"].as_f64().unwrap() / 1000.0;
    let t_hold_end = t_withdrawn + run.scenario.reflex.hold_s.unwrap_or(0.5);
    let oracle = Oracle::of(run.scenario.puppet.file.to_str());
    let posed = |row: &Row| oracle.pose(&row.present, row.root);
    let apart = |row: &Row, seg: Segment| {
        separation(oracle.capsule(&posed(row), seg.name()), hazard, &run.scenario.base_dir, row.t_s)
    };
    let segments = limb_segments(limb);
    // The limb's clearance from the trunk, head and twin limb.
    let among = obstacles(limb);
    let body_clearance = |row: &Row| {
        let p = posed(row);
        segments
            .iter()
            .flat_map(|&a| among.iter().map(move |b| (a, b)))
            .filter(|(a, b)| !oracle.excluded(a.name(), b.name()))
            .map(|(a, b)| capsules_apart(oracle.capsule(&p, a.name()), oracle.capsule(&p, b.name())))
            .fold(f64::INFINITY, f64::min)
    };
    let d: Vec<f64> = run
        .rows
        .iter()
        .map(|row| segments.iter().map(|&s| apart(row, s).0).fold(f64::INFINITY, f64::min))
        .collect();

    // Detected within one tick of geometric contact (of the servos' state).
    let first_contact = run
        .rows
        .iter()
        .zip(&d)
        .find(|(r, d)| r.t_s > after_s && **d <= hazard.margin_m)
        .map(|(r, _)| r.t_s)
        .unwrap();
    assert!(
        t_trigger <= first_contact + period + 1e-9,
        "contact at {first_contact} s, reflex at {t_trigger} s"
    );
    assert!(
        t_trigger >= first_contact - 2.0 * period,
        "reflex at {t_trigger} s before contact at {first_contact} s"
    );

    // The escape is within 30° of the hazard normal where the limb touched when it started.
    let start = run.row_at(t_trigger + latency_s);
    let (_, normal) = apart(&run.rows[start], segment);
    let escape = vec3(&reflex["escape"]);
    let angle = escape.angle_between(normal).to_degrees();
    assert!(angle < max_angle_deg, "escape {escape} is {angle:.1}° from the normal {normal}");

    // Clearance after the withdrawal (end of the hold) is the escape distance (the scenario's, or
    // its default for the body), less 5 mm.
    let wanted = run.scenario.reflex_settings().escape_m * hazard.danger;
    let end = run.row_at(t_hold_end - period);
    let (clearance, _) = apart(&run.rows[end], segment);
    if reflex["shortened"] == true {
        // The body or the limits cut the path short: the summary says so. It still ends clear of
        // the hazard, and the servos show why it stopped: one of the limb's within a tick of its
        // limit, or the limb within one waypoint (spacing_m, the planner's step) and 2 mm of the
        // trunk, head or another limb.
        assert!(clearance < wanted, "shortened, yet clearance {clearance:.4} m ≥ escape {wanted:.4} m");
        assert!(clearance > 0.0, "shortened and still touching ({clearance:.4} m)");
        let row = &run.rows[end];
        let (root_joint, middle, end_joint) = limb.joints();
        let config = &run.scenario.puppet;
        let at_limit = config.servos.iter().zip(&row.present).any(|(s, &p)| {
            let (low, high) = s.limit_ticks();
            [root_joint, middle, end_joint].contains(&s.joint)
                && (i64::from(p) - low <= 1 || high - i64::from(p) <= 1)
        });
        let body = body_clearance(row);
        let step = run.scenario.reflex_settings().spacing_m;
        assert!(
            at_limit || body <= step + 0.002,
            "shortened at {} s with no servo at a limit and the body {body:.4} m away",
            row.t_s
        );
    } else {
        assert!(clearance >= wanted - 0.005, "clearance {clearance:.4} m, escape {wanted:.4} m");
    }

    // Penetration is never deeper than the limb travels in the latency, the plan (its goals
    // held, the servos may still close on them) and one tick.
    let plan_s = reflex["plan_ms"].as_f64().unwrap() / 1000.0;
    let trigger = run.row_at(t_trigger);
    let until = run.row_at(t_trigger + latency_s + plan_s + period);
    let (_, elbow, wrist) = limb.joints();
    let mut travel = 0.0;
    for k in trigger.max(1)..=until {
        let (a, b) = (posed(&run.rows[k - 1]), posed(&run.rows[k]));
        let moved = |j: Joint| (oracle.joint(&b, j.name()) - oracle.joint(&a, j.name())).length();
        travel += moved(wrist).max(moved(elbow));
    }
    let t_end = run.row_at(t_withdrawn);
    let deepest = d[trigger..=t_end].iter().copied().fold(f64::INFINITY, f64::min);
    assert!(-deepest <= travel + 0.002, "penetrated {:.4} m; the limb travelled {travel:.4} m", -deepest);

    // The withdrawal never takes the limb into the trunk, head or twin limb.
    let before = body_clearance(&run.rows[trigger]);
    for row in &run.rows[trigger..=end] {
        let c = body_clearance(row);
        assert!(c >= before.min(0.0) - 0.002, "at {} s the {limb} is {c:.4} m from the body", row.t_s);
    }
}

/// A reflex cut off by the run's end: from its latency until the shutdown ramp starts, the
/// touching segment gets farther from the hazard, as the independent body measures it.
fn check_withdrawing(run: &Run, reflex: &Value) {
    let segment = Segment::from_name(reflex["segment"].as_str().unwrap()).unwrap();
    let name = reflex["hazard"].as_str().unwrap();
    let hazard = run.scenario.hazards.iter().find(|h| h.name == name).unwrap();
    let oracle = Oracle::of(run.scenario.puppet.file.to_str());
    let start_s = reflex["t_s"].as_f64().unwrap() + reflex["latency_ms"].as_f64().unwrap() / 1000.0;
    let distance = |row: &Row| {
        let capsule = oracle.capsule(&oracle.pose(&row.present, row.root), segment.name());
        separation(capsule, hazard, &run.scenario.base_dir, row.t_s).0
    };
    let from = run.row_at(start_s + run.period());
    let until = run.rows.iter().position(|r| r.behaviors.contains("shutdown")).unwrap_or(run.rows.len()) - 1;
    if until <= from {
        // Its latency outlasted the run: the shutdown ramp began before the withdrawal could.
        return;
    }
    let (first, last) = (distance(&run.rows[from]), distance(&run.rows[until]));
    assert!(
        last > first + 0.01,
        "cut off at the end, yet {segment:?} went from {first:.4} m to {last:.4} m of {name}"
    );
}

fn check_limits(run: &Run) {
    for (i, s) in run.scenario.puppet.servos.iter().enumerate() {
        let (low, high) = s.limit_ticks();
        for row in &run.rows {
            if let Some(g) = row.goals[i] {
                assert!(
                    (low..=high).contains(&g),
                    "servo {} goal {g} outside {low}..={high} at {}",
                    s.id,
                    row.t_s
                );
            }
        }
    }
}

#[test]
fn touch_heat_static() {
    let run = shipped("touch-heat-static");
    check_limits(&run);
    let reflexes = run.reflexes();
    assert!(!reflexes.is_empty(), "{}", run.summary);
    let r = &reflexes[0];
    assert_eq!(r["limb"], "r_arm");
    assert_eq!(r["effector"], "r_radiocarpal", "a hand contact moves the wrist");
    // Heat on the palm at 60 °C is felt after 700 ms (human latency).
    assert!((r["latency_ms"].as_f64().unwrap() - 700.0).abs() < 1e-9);
    check_reflex(&run, r);
    // The escape points up: the hand was lowered onto the kettle.
    assert!(vec3(&r["escape"]).normalize().y > 0.9);
    // After the hold and blend the clip's pose is commanded again.
    let after = run
        .row_at(r["t_s"].as_f64().unwrap() + r["duration_ms"].as_f64().unwrap() / 1000.0 + 0.5 + 0.8 + 0.05);
    let config = &run.scenario.puppet;
    let shoulder = config.servos.iter().position(|s| s.id == 5).unwrap();
    let elbow = config.servos.iter().position(|s| s.id == 8).unwrap();
    let row = &run.rows[after];
    assert!(!row.behaviors.contains("reflex"), "{}", row.behaviors);
    assert!((row.commanded[shoulder] - 30f64.to_radians()).abs() < 0.02, "{}", row.commanded[shoulder]);
    assert!((row.commanded[elbow] - 30f64.to_radians()).abs() < 0.02);
}

/// Right wrist at the end of the first reflex's hold, and the skull base (servo state).
fn withdrawn_wrist(run: &Run) -> (DVec3, DVec3) {
    let r = &run.reflexes()[0];
    let t = r["t_s"].as_f64().unwrap() + r["duration_ms"].as_f64().unwrap() / 1000.0 + 0.9;
    let f = run.frames(&run.rows[run.row_at(t)]);
    (f.position(Joint::RRadiocarpal), f.position(Joint::Skullbase))
}

#[test]
fn walking_into_heat_ends_on_opposite_sides_of_the_head() {
    let a = shipped("walk-into-heat");
    let b = shipped("walk-into-heat-midline");
    for run in [&a, &b] {
        check_limits(run);
        let r = &run.reflexes()[0];
        assert_eq!(r["limb"], "r_arm");
        check_reflex(run, r);
    }
    let (wa, head_a) = withdrawn_wrist(&a);
    let (wb, head_b) = withdrawn_wrist(&b);
    // Beside the head: raised to within 0.3 m of its base, on its left (+X) in one run and on
    // its right in the other.
    assert!(wa.x - head_a.x > 0.05, "walk-into-heat wrist {wa}, head {head_a}");
    assert!(wb.x - head_b.x < -0.05, "walk-into-heat-midline wrist {wb}, head {head_b}");
    for (w, h) in [(wa, head_a), (wb, head_b)] {
        assert!((w.y - h.y).abs() < 0.3, "wrist {w} not beside the head {h}");
    }
    // The walk resumes: after the reflex and its blend, the commanded angles are the walk's
    // again (the same as a run without the hazard). The shipped rail stays in the hand's path
    // and is met again during the blend, so here it is taken away once the hand is withdrawn.
    let path = root().join("config/scenarios/walk-into-heat.toml");
    let mut plain = Scenario::load(&path, None).unwrap();
    plain.hazards.clear();
    let base = run_scenario(plain, "walk-plain");
    let mut once = Scenario::load(&path, None).unwrap();
    once.hazards[0].path.extend([
        PathPoint { t_s: 2.0, offset: [0.0, 0.0, 0.0] },
        PathPoint { t_s: 2.01, offset: [0.0, -5.0, 0.0] },
    ]);
    let a = run_scenario(once, "walk-once");
    assert_eq!(a.reflexes().len(), 1, "{:?}", a.reflexes());
    let r = &a.reflexes()[0];
    let resumed = r["t_s"].as_f64().unwrap() + r["duration_ms"].as_f64().unwrap() / 1000.0 + 1.0 + 0.8 + 0.5;
    let second = a.reflexes().get(1).map_or(f64::INFINITY, |r| r["t_s"].as_f64().unwrap());
    let k = a.row_at(resumed);
    assert!(a.rows[k].t_s < second, "a second reflex came before the check");
    for (x, y) in a.rows[k].commanded.iter().zip(&base.rows[k].commanded) {
        assert!((x - y).abs() < 1e-6, "commanded {x} vs the plain walk's {y} at {} s", a.rows[k].t_s);
    }
}

#[test]
fn knee_bump_moves_the_knee_by_the_hip_alone() {
    let run = shipped("knee-bump");
    check_limits(&run);
    let r = &run.reflexes()[0];
    assert_eq!(r["segment"], "l_thigh");
    assert_eq!(r["effector"], "l_knee");
    check_reflex(&run, r);
    let config = &run.scenario.puppet;
    let t0 = r["t_s"].as_f64().unwrap();
    let (k0, k1) =
        (run.row_at(t0 - 0.02), run.row_at(t0 + r["duration_ms"].as_f64().unwrap() / 1000.0 + 0.1));
    for (i, s) in config.servos.iter().enumerate() {
        let moved = (run.rows[k1].commanded[i] - run.rows[k0].commanded[i]).abs();
        match s.joint {
            Joint::LHip => {}
            _ => assert!(moved < 1e-9, "servo {} ({}) moved {moved} rad", s.id, s.joint),
        }
    }
    let hip_moved: f64 = config
        .servos
        .iter()
        .enumerate()
        .filter(|(_, s)| s.joint == Joint::LHip)
        .map(|(i, _)| (run.rows[k1].commanded[i] - run.rows[k0].commanded[i]).abs())
        .sum();
    assert!(hip_moved > 0.1, "the hip moved {hip_moved} rad");
}

#[test]
fn the_predictive_trigger_withdraws_before_contact() {
    let run = shipped("moving-hazard");
    check_limits(&run);
    let r = &run.reflexes()[0];
    assert_eq!(r["limb"], "r_arm");
    let d = run.distances(&limb_segments(Limb::RArm));
    let t = r["t_s"].as_f64().unwrap();
    let at_trigger = d[run.row_at(t)];
    assert!(
        at_trigger > run.scenario.hazards[0].margin_m,
        "it triggered at {at_trigger} m, in contact already"
    );
    // The blade never reached the arm while it withdrew.
    let until = run.row_at(t + r["duration_ms"].as_f64().unwrap() / 1000.0);
    let closest = d[run.row_at(t)..=until].iter().copied().fold(f64::INFINITY, f64::min);
    assert!(closest > 0.0, "the blade reached the arm ({closest} m)");
    // Sharp: the 74 ms spinal onset.
    assert!((r["latency_ms"].as_f64().unwrap() - 74.0).abs() < 1e-9);
}

#[test]
fn two_limbs_touching_at_once_both_withdraw() {
    let toml = r#"
name = "both-hands"
duration_s = 4.0
[motion]
kind = "clip"
loop = false
[[motion.keyframe]]
t_s = 0.0
joints_deg = { r_shoulder = [0, 0, 0], r_elbow = [0], l_shoulder = [0, 0, 0], l_elbow = [0] }
[[motion.keyframe]]
t_s = 2.0
joints_deg = { r_shoulder = [30, 0, 0], r_elbow = [30], l_shoulder = [30, 0, 0], l_elbow = [30] }
[[hazard]]
name = "kettle-r"
kind = "sharp"
danger = 1.0
margin_m = 0.005
shape = { type = "sphere", center = [-0.20, 0.90, 0.47], radius_m = 0.06 }
[[hazard]]
name = "kettle-l"
kind = "sharp"
danger = 1.0
margin_m = 0.005
shape = { type = "sphere", center = [0.21, 0.90, 0.47], radius_m = 0.06 }
[reflex]
latency_ms = 0
"#;
    let scenario =
        Scenario::parse(toml, Path::new("both.toml"), &root().join("config/scenarios"), None).unwrap();
    let run = run_scenario(scenario, "both");
    check_limits(&run);
    let limbs: Vec<&str> = run.reflexes().iter().map(|r| r["limb"].as_str().unwrap()).collect();
    assert!(limbs.contains(&"l_arm") && limbs.contains(&"r_arm"), "{limbs:?}");
    let first =
        |name: &str| run.reflexes().iter().find(|r| r["limb"] == name).unwrap()["t_s"].as_f64().unwrap();
    assert!((first("l_arm") - first("r_arm")).abs() < 0.1, "the two reflexes overlap in time");
    // Each withdrawal meets the checks, judged against its own kettle.
    for limb in ["l_arm", "r_arm"] {
        check_reflex(&run, run.reflexes().iter().find(|r| r["limb"] == limb).unwrap());
    }
    // The legs, untouched, never left their main motion (rest).
    let config = &run.scenario.puppet;
    for row in &run.rows {
        for (i, s) in config.servos.iter().enumerate() {
            if matches!(s.joint, Joint::LKnee | Joint::RKnee) {
                assert!(row.commanded[i].abs() < 1e-12);
            }
        }
    }
}

fn static_with(style: &str, extra: &str) -> Run {
    let path = root().join("config/scenarios/touch-heat-static.toml");
    let text = std::fs::read_to_string(&path)
        .unwrap()
        .replace("[reflex]\n", &format!("[reflex]\nstyle = \"{style}\"\n{extra}"));
    let scenario = Scenario::parse(&text, &path, &root().join("config/scenarios"), None).unwrap();
    run_scenario(scenario, style)
}

#[test]
fn synergy_style_blends_the_normal_with_the_withdrawal_pattern() {
    let plain = shipped("touch-heat-static");
    let blended = static_with("synergy", "synergy_weight = 0.5\n");
    check_limits(&blended);
    let e0 = vec3(&plain.reflexes()[0]["escape"]);
    let e1 = vec3(&blended.reflexes()[0]["escape"]);
    let angle = e0.angle_between(e1).to_degrees();
    assert!(angle > 5.0 && angle < 80.0, "synergy escape {e1} is {angle:.1}° from the normal escape {e0}");
    // Still a withdrawal: the hand moves away from the kettle and ends clear of it, as the
    // independent body measures it (the escape leaning up to 80° off the normal).
    let r = &blended.reflexes()[0];
    check_reflex_within(&blended, r, f64::NEG_INFINITY, 80.0);
    assert!(e1.normalize().dot(e0.normalize()) > 0.0);
    assert!(r["clearance_m"].as_f64().unwrap() > 0.05, "{r}");
}

#[test]
fn triangle_centre_style_on_a_mesh_hazard() {
    // The kettle replaced by a tetrahedral block (OBJ) under the hand.
    let path = root().join("config/scenarios/touch-heat-static.toml");
    let text = std::fs::read_to_string(&path)
        .unwrap()
        .replace(
            r#"shape = { type = "sphere", center = [-0.20, 0.90, 0.47], radius_m = 0.06 }"#,
            r#"shape = { type = "mesh", file = "../../tests/data/hazards/tetrahedron.obj", translation = [-0.26, 0.75, 0.38], scale = 0.2 }"#,
        )
        .replace("[reflex]\n", "[reflex]\nstyle = \"triangle\"\n");
    let scenario = Scenario::parse(&text, &path, &root().join("config/scenarios"), None).unwrap();
    let run = run_scenario(scenario, "triangle");
    check_limits(&run);
    let reflexes = run.reflexes();
    assert!(!reflexes.is_empty(), "{}", run.summary);
    let hazard = &run.scenario.hazards[0];
    let oracle = Oracle::of(run.scenario.puppet.file.to_str());
    let mut after = f64::NEG_INFINITY;
    for r in reflexes {
        // The paper's escape, measured here on the servos' state where the reflex started: from
        // the centre of the hazard triangle the hand touches to the hand's nearest point (the
        // hand has no surface mesh, so its point stands in for its triangle).
        let segment = r["segment"].as_str().unwrap();
        let start = run.row_at(r["t_s"].as_f64().unwrap() + r["latency_ms"].as_f64().unwrap() / 1000.0);
        let row = &run.rows[start];
        let capsule = oracle.capsule(&oracle.pose(&row.present, row.root), segment);
        let touch = touch(capsule, hazard, &run.scenario.base_dir, row.t_s);
        let faces = triangles_at(hazard, &run.scenario.base_dir, row.t_s, touch.hazard_point);
        assert!(!faces.is_empty() && faces.len() <= 3, "{} faces at the contact", faces.len());
        let escape = vec3(&r["escape"]);
        let angle = faces
            .iter()
            .map(|f| escape.angle_between(touch.body_point - (f[0] + f[1] + f[2]) / 3.0).to_degrees())
            .fold(f64::INFINITY, f64::min);
        assert!(angle < 1.0, "escape {escape}: {angle:.2}° from body point − triangle centre");
        eprintln!(
            "reflex at {} s: {} face(s), escape {angle:.3}° from the oracle's, {:.1}° from the normal, depth {:.4} m",
            r["t_s"],
            faces.len(),
            escape.angle_between(touch.normal).to_degrees(),
            -touch.distance_m
        );
        // And it is a withdrawal like any other: contact, clearance and penetration as the
        // independent body measures them, the escape leaning off the normal toward the centre.
        if r["clearance_m"].is_null() {
            check_withdrawing(&run, r);
            continue;
        }
        check_reflex_within(&run, r, after, 90.0);
        after = r["t_s"].as_f64().unwrap() + r["duration_ms"].as_f64().unwrap() / 1000.0;
    }
}

/// Every reflex of the shipped scenarios, not only the first: the main motions bring the limb
/// back onto the hazard, and each contact (also while blending back) is withdrawn from again.
/// At 1 kHz the midline rail's withdrawal (three passes of 64 waypoints) is planned over several
/// ticks, each within its share, and passes every check of the 100 Hz one; the hand still ends
/// beside the head on its right.
#[test]
fn at_1_khz_a_plan_in_steps_passes_the_same_checks() {
    let path = root().join("config/scenarios/walk-into-heat-midline.toml");
    let mut scenario = Scenario::load(&path, None).unwrap();
    scenario.settings.rate_hz = 1000.0;
    scenario.settings.buses[0].baud_rate = 4_000_000;
    scenario.duration_s = 3.5;
    let run = run_scenario(scenario, "midline-1khz");
    check_limits(&run);
    let r = &run.reflexes()[0];
    assert_eq!(r["limb"], "r_arm");
    let plan_ms = r["plan_ms"].as_f64().unwrap();
    assert!((2.0..50.0).contains(&plan_ms), "planned in {plan_ms} ms");
    check_reflex(&run, r);
    let (wrist, head) = withdrawn_wrist(&run);
    assert!(wrist.x - head.x < -0.05 && (wrist.y - head.y).abs() < 0.3, "wrist {wrist}, head {head}");
    // The 100 Hz run plans in the tick it begins.
    assert_eq!(shipped("walk-into-heat-midline").reflexes()[0]["plan_ms"], 0.0);
}

#[test]
fn every_reflex_of_the_shipped_scenarios() {
    for name in ["touch-heat-static", "walk-into-heat", "walk-into-heat-midline", "knee-bump"] {
        let path = root().join(format!("config/scenarios/{name}.toml"));
        let run = run_scenario(Scenario::load(&path, None).unwrap(), &format!("every-{name}"));
        let reflexes = run.reflexes();
        assert!(reflexes.len() >= 2, "{name}: {reflexes:?}");
        let mut after = f64::NEG_INFINITY;
        for r in reflexes {
            // One cut off by the end of the run has no withdrawn pose: it is withdrawing, the
            // touching segment farther from the hazard at the last tick than when it started.
            if r["clearance_m"].is_null() {
                check_withdrawing(&run, r);
                continue;
            }
            check_reflex_after(&run, r, after);
            after = r["t_s"].as_f64().unwrap() + r["duration_ms"].as_f64().unwrap() / 1000.0;
        }
    }
}
