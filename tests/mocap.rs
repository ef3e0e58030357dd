//! Mocap main motions: the three real BVH files of data/bvh/ (CMU MotionBuilder and 3dsMax naming, a
//! Blender rig) retargeted onto both shipped puppets and played on the simulator; checks on the
//! servos' state (present positions), against the source clip.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use glam::DVec3;
use serde_json::Value;

use crate::alloc_count::allocations_during;
use crate::runs::{Row, Run, run_scenario};
use crate::support::{data_file, flinch, root, temp_dir};
use flinch::behavior::MainMotion;
use flinch::behavior::{BvhSpec, MotionSpec};
use flinch::config::PuppetFile;
use flinch::config::scenario::{Scenario, load_motion};
use flinch::mocap::retarget::source_bone_direction;
use flinch::mocap::{Bvh, MocapClip, MocapOptions, rig};
use flinch::puppet::Puppet;
use flinch::puppet::mapping::{angles_from_ticks, pose_from_servo_angles};
use flinch::servo::Reading;
use flinch::skeleton::{Joint, Pose};
use flinch::tick::{Controller, Measured};

const FILES: [&str; 3] = ["cmu_02_walk.bvh", "cmu_131_01_start_walk_stop.bvh", "reactidle_003_idle.bvh"];
const PUPPETS: [&str; 2] = ["config/loa1-puppet.toml", "config/robotis-op3.toml"];

fn bvh_path(file: &str) -> PathBuf {
    data_file(&format!("bvh/{file}"))
}

fn puppet(path: &str) -> Puppet {
    PuppetFile::load(&root().join(path), None).unwrap().puppet
}

/// A scenario playing `file` on `puppet` for `duration_s`.
fn scenario(file: &str, puppet_path: &str, duration_s: f64, spec: impl FnOnce(&mut BvhSpec)) -> Scenario {
    let dir =
        temp_dir(&format!("mocap-scn-{}-{}", file.replace('.', "_"), puppet_path.replace(['/', '.'], "_")));
    let mut b = BvhSpec::new(bvh_path(file).to_string_lossy());
    spec(&mut b);
    let text = format!(
        "name = \"mocap-test\"\npuppet = {:?}\nduration_s = {duration_s}\n[motion]\n{}",
        root().join(puppet_path).to_string_lossy(),
        toml_motion(&b)
    );
    let path = dir.join("scenario.toml");
    std::fs::write(&path, &text).unwrap();
    Scenario::load(&path, None).unwrap_or_else(|e| panic!("{e}"))
}

fn toml_motion(b: &BvhSpec) -> String {
    let mut s = format!(
        "kind = \"bvh\"\nfile = {:?}\nloop = {}\nin_place = {}\nspeed = {}\n",
        b.file, b.looping, b.in_place, b.speed
    );
    if let Some(v) = b.start_s {
        s.push_str(&format!("start_s = {v}\n"));
    }
    if let Some(v) = b.end_s {
        s.push_str(&format!("end_s = {v}\n"));
    }
    s
}

fn run(scenario: Scenario, name: &str) -> Run {
    run_scenario(scenario, &format!("mocap-{name}"))
}

impl Run {
    fn clip(&self) -> &Arc<MocapClip> {
        self.scenario.motion.mocap().expect("a bvh motion")
    }

    /// When the motion clock starts: at the tick the start ramp ends, the first row not flagged
    /// `startup` (motion time of a row is its `t_s` minus this).
    fn motion_start_s(&self) -> f64 {
        let last_ramp = self
            .rows
            .iter()
            .filter(|r| r.behaviors.contains("startup"))
            .map(|r| r.t_s)
            .next_back()
            .unwrap_or(0.0);
        self.rows.iter().find(|r| r.t_s > last_ramp).map_or(last_ramp, |r| r.t_s)
    }

    /// Rows of the main motion (after the ramp, before the shutdown).
    fn playing(&self) -> impl Iterator<Item = &Row> {
        self.rows.iter().filter(|r| r.behaviors == "mocap")
    }

    fn present_angles(&self, row: &Row) -> Vec<f64> {
        let config = &self.scenario.puppet;
        let mut a = vec![0.0; config.servos.len()];
        angles_from_ticks(config, &row.present, &mut a);
        a
    }
}

fn servo_index(config: &Puppet, joint: Joint) -> usize {
    config.servos.iter().position(|s| s.joint == joint).unwrap()
}

#[test]
fn the_three_rigs_are_recognised_and_mapped() {
    type Expected = (&'static str, &'static str, [(Joint, &'static str); 9]);
    let expect: [Expected; 3] = [
        (
            "cmu_02_walk.bvh",
            "CMU MotionBuilder",
            [
                (Joint::HumanoidRoot, "Hips"),
                (Joint::Vl5, "Spine1"),
                (Joint::Skullbase, "Head"),
                (Joint::LShoulder, "LeftArm"),
                (Joint::LElbow, "LeftForeArm"),
                (Joint::LRadiocarpal, "LeftHand"),
                (Joint::RHip, "RightUpLeg"),
                (Joint::RKnee, "RightLeg"),
                (Joint::RTalocrural, "RightFoot"),
            ],
        ),
        (
            "cmu_131_01_start_walk_stop.bvh",
            "CMU 3dsMax",
            [
                (Joint::HumanoidRoot, "Hips"),
                (Joint::Vl5, "Chest2"),
                (Joint::Skullbase, "Head"),
                (Joint::LShoulder, "LeftShoulder"),
                (Joint::LElbow, "LeftElbow"),
                (Joint::LRadiocarpal, "LeftWrist"),
                (Joint::RHip, "RightHip"),
                (Joint::RKnee, "RightKnee"),
                (Joint::RTalocrural, "RightAnkle"),
            ],
        ),
        (
            "reactidle_003_idle.bvh",
            "Blender",
            [
                (Joint::HumanoidRoot, "pelvis"),
                (Joint::Vl5, "spine.001"),
                (Joint::Skullbase, "neck"),
                (Joint::LShoulder, "upper_arm.L"),
                (Joint::LElbow, "forearm.L"),
                (Joint::RShoulder, "upper_arm.R"),
                (Joint::RHip, "thigh.R"),
                (Joint::RKnee, "shin.R"),
                (Joint::RTalocrural, "foot.R"),
            ],
        ),
    ];
    for (file, scheme, pairs) in expect {
        let bvh = Bvh::parse(&std::fs::read_to_string(bvh_path(file)).unwrap()).unwrap();
        let map =
            rig::map_rig(&bvh, &Default::default(), |_| true).unwrap_or_else(|e| panic!("{file}: {}", e.1));
        assert_eq!(map.scheme, scheme, "{file}");
        assert!(map.unrecognised.is_empty(), "{file}: {:?}", map.unrecognised);
        for (joint, name) in pairs {
            let got = map.source[joint.index()].map(|s| bvh.joints[s].name.as_str());
            assert_eq!(got, Some(name), "{file}: {joint}");
        }
        // The clavicles and the CMU hip bones are not the shoulder or hip joints.
        let used: Vec<&str> = map.source.iter().flatten().map(|&s| bvh.joints[s].name.as_str()).collect();
        for not in ["LHipJoint", "LeftCollar", "shoulder.L", "pelvis.L", "lhand", "LeftFingerBase", "face"] {
            assert!(!used.contains(&not), "{file}: {not} mapped");
        }
    }
    // The MotionBuilder scheme's `LeftShoulder` is a clavicle; the 3dsMax scheme's is the
    // shoulder (checked above). A Mixamo-prefixed copy of the walk maps like the original.
    let text = std::fs::read_to_string(bvh_path("cmu_02_walk.bvh")).unwrap();
    let mixamo = text.replace("ROOT ", "ROOT mixamorig:").replace("JOINT ", "JOINT mixamorig:");
    let bvh = Bvh::parse(&mixamo).unwrap();
    let map = rig::map_rig(&bvh, &Default::default(), |_| true).unwrap();
    assert_eq!(map.scheme, "Mixamo");
    assert_eq!(bvh.joints[map.source[Joint::LKnee.index()].unwrap()].name, "mixamorig:LeftLeg");
    assert_eq!(bvh.joints[map.source[Joint::LShoulder.index()].unwrap()].name, "mixamorig:LeftArm");
}

/// The walk with its joints renamed to names nobody knows (`J00`, `J01`, …).
fn renamed_walk() -> (String, Vec<(String, String)>) {
    let text = std::fs::read_to_string(bvh_path("cmu_02_walk.bvh")).unwrap();
    let mut renames = Vec::new();
    let mut out = String::new();
    for line in text.lines() {
        let t = line.trim_start();
        let kw = ["ROOT ", "JOINT "].into_iter().find(|k| t.starts_with(k));
        if let Some(k) = kw {
            let name = t[k.len()..].trim().to_owned();
            let new = format!("J{:02}", renames.len());
            out.push_str(&line.replace(&name, &new));
            renames.push((name, new));
        } else {
            out.push_str(line);
        }
        out.push('\n');
    }
    (out, renames)
}

#[test]
fn an_unknown_rig_is_an_error_listing_what_it_could_not_map() {
    let dir = temp_dir("mocap-unknown");
    let (text, _) = renamed_walk();
    std::fs::write(dir.join("odd.bvh"), text).unwrap();
    let toml = "name = \"odd\"\n\n[motion]\nkind = \"bvh\"\nfile = \"odd.bvh\"\n";
    std::fs::write(dir.join("odd.toml"), toml).unwrap();
    let e = Scenario::load(&dir.join("odd.toml"), None).unwrap_err().to_string();
    assert!(e.contains("odd.toml:5:8: motion.file: "), "{e}");
    assert!(e.contains("cannot map the rig (unknown naming) onto the puppet"), "{e}");
    assert!(
        e.contains("no BVH joint for l_hip, l_knee, r_hip, r_knee, l_shoulder, l_elbow, r_shoulder, r_elbow"),
        "{e}"
    );
    assert!(e.contains("(not recognised: J00, J01, J02") && e.contains(" and 19 more)"), "{e}");
    assert!(e.contains("give the scenario a `map"), "{e}");
    // The same through the binary: exit 2, file:line:column.
    let out = flinch(&["run", &dir.join("odd.toml").to_string_lossy(), "--fast", "--no-socket"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("odd.toml:5:8: motion.file:"));
    // A map naming a joint the file lacks, or an H-Anim joint that does not exist.
    let bad = format!("{toml}map = {{ \"Nope\" = \"l_hip\" }}\n");
    std::fs::write(dir.join("bad.toml"), bad).unwrap();
    let e = Scenario::load(&dir.join("bad.toml"), None).unwrap_err().to_string();
    assert!(e.contains("bad.toml:6:18: motion.map.Nope: ") && e.contains("has no joint `Nope`"), "{e}");
    let bad = format!("{toml}map = {{ \"J01\" = \"l_wing\" }}\n");
    std::fs::write(dir.join("bad2.toml"), bad).unwrap();
    let e = Scenario::load(&dir.join("bad2.toml"), None).unwrap_err().to_string();
    assert!(e.contains("motion.map.J01: unknown joint `l_wing`"), "{e}");
    // A malformed file reports its own line.
    std::fs::write(dir.join("odd.bvh"), "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n").unwrap();
    let e = Scenario::load(&dir.join("odd.toml"), None).unwrap_err().to_string();
    assert!(
        e.contains("odd.toml:5:8: motion.file: ") && e.contains("odd.bvh:4: expected three numbers"),
        "{e}"
    );
}

#[test]
fn a_scenario_map_retargets_a_rig_flinch_does_not_know() {
    let dir = temp_dir("mocap-custom");
    let (text, renames) = renamed_walk();
    std::fs::write(dir.join("odd.bvh"), text).unwrap();
    let config = puppet(PUPPETS[0]);
    let original = MocapClip::load(&bvh_path("cmu_02_walk.bvh"), &config, &MocapOptions::default()).unwrap();
    // Map the renamed joints back through the original names' detected mapping.
    let mut map = String::new();
    for (j, name) in &original.report().mapped {
        let new = &renames.iter().find(|(old, _)| old == name).unwrap().1;
        if j != "sacroiliac" {
            map.push_str(&format!("{new:?} = {j:?}, "));
        }
    }
    let toml = format!(
        "name = \"odd\"\n[motion]\nkind = \"bvh\"\nfile = \"odd.bvh\"\nmap = {{ {} }}\n",
        map.trim_end_matches(", ")
    );
    std::fs::write(dir.join("odd.toml"), toml).unwrap();
    let s = Scenario::load(&dir.join("odd.toml"), None).unwrap_or_else(|e| panic!("{e}"));
    let clip = s.motion.mocap().unwrap();
    assert!(clip.report().rig.starts_with("custom"), "{}", clip.report().rig);
    assert_eq!(clip.frame_count(), original.frame_count());
    for f in 0..clip.frame_count() {
        assert_eq!(clip.frame(f), original.frame(f), "frame {f}");
    }
}

/// Every goal and present position of a run within the servos' limits, and the clip's own
/// table too.
fn assert_within_limits(run: &Run, what: &str) {
    let config = &run.scenario.puppet;
    for row in &run.rows {
        for (i, s) in config.servos.iter().enumerate() {
            let (lo, hi) = s.limit_ticks();
            if let Some(g) = row.goals[i] {
                assert!(
                    (lo..=hi).contains(&g),
                    "{what}: t={} servo {} goal {g} outside {lo}..{hi}",
                    row.t_s,
                    s.id
                );
            }
            let p = i64::from(row.present[i]);
            assert!(
                (lo - 1..=hi + 1).contains(&p),
                "{what}: t={} servo {} at {p} outside {lo}..{hi}",
                row.t_s,
                s.id
            );
        }
    }
    let clip = run.clip();
    for f in 0..clip.frame_count() {
        for (a, s) in clip.frame(f).iter().zip(&config.servos) {
            assert!(*a > s.min_rad && *a < s.max_rad, "{what}: frame {f} servo {}: {a}", s.id);
        }
    }
}

#[test]
fn every_shared_clip_plays_on_both_puppets_within_limits() {
    for file in FILES {
        for p in PUPPETS {
            let what = format!("{file} on {p}");
            let r = run(scenario(file, p, 4.0, |_| {}), &format!("{file}-{}", p.replace('/', "_")));
            assert!(r.playing().count() > 100, "{what}: the clip played");
            assert_within_limits(&r, &what);
            let m = &r.summary["mocap"];
            assert_eq!(m["frames"].as_u64().unwrap() as usize, r.clip().frame_count(), "{what}");
            assert!(m["file"].as_str().unwrap().ends_with(file), "{what}");
            assert!(m["mapped"]["l_knee"].is_string(), "{what}: {m}");
            // Every clamped servo names its excess; an excess comes with a clip time in range.
            for c in m["clamped"].as_array().unwrap() {
                assert!(c["max_excess_deg"].as_f64().unwrap() > 0.0, "{what}: {c}");
                assert!(
                    c["t_s"].as_f64().unwrap() <= m["duration_s"].as_f64().unwrap() + 1e-9,
                    "{what}: {c}"
                );
            }
            // The motion moves the puppet: some servo travels more than 5° while playing.
            let config = &r.scenario.puppet;
            let travel = (0..config.servos.len())
                .map(|i| {
                    let (lo, hi) = r.playing().fold((i32::MAX, i32::MIN), |(a, b), row| {
                        (a.min(row.present[i]), b.max(row.present[i]))
                    });
                    f64::from(hi - lo) * config.servos[i].rad_per_tick()
                })
                .fold(0.0, f64::max);
            assert!(travel > 5f64.to_radians(), "{what}: largest travel {:.1}°", travel.to_degrees());
        }
    }
}

/// The source's knee flexion (degrees) at clip time `t_s`: the angle between thigh and shin, from
/// joint positions.
fn source_knee_deg(bvh: &Bvh, map: &rig::RigMap, clip_s: f64, left: bool) -> f64 {
    let f = ((clip_s / bvh.frame_time_s).round() as usize).min(bvh.frame_count() - 1);
    let (hip, knee, ankle) = if left {
        (Joint::LHip, Joint::LKnee, Joint::LTalocrural)
    } else {
        (Joint::RHip, Joint::RKnee, Joint::RTalocrural)
    };
    let thigh = source_bone_direction(bvh, map, f, hip, knee).unwrap();
    let shin = source_bone_direction(bvh, map, f, knee, ankle).unwrap();
    thigh.angle_between(shin).to_degrees()
}

fn pearson(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum();
    cov / (va * vb).sqrt()
}

#[test]
fn the_walk_flexes_the_knees_in_phase_with_the_source_and_they_alternate() {
    let bvh = Bvh::parse(&std::fs::read_to_string(bvh_path("cmu_02_walk.bvh")).unwrap()).unwrap();
    let map = rig::map_rig(&bvh, &Default::default(), |_| true).unwrap();
    for p in PUPPETS {
        let r = run(
            scenario("cmu_02_walk.bvh", p, 7.0, |b| b.start_s = Some(0.1)),
            &format!("knees-{}", p.replace('/', "_")),
        );
        let clip = r.clip();
        let config = &r.scenario.puppet;
        let t0 = r.motion_start_s();
        let start = 0.1;
        let mut servo = [Vec::new(), Vec::new()];
        let mut source = [Vec::new(), Vec::new()];
        let mut times = Vec::new();
        for row in r.playing() {
            let (clip_s, blend) = clip.clip_time(row.t_s - t0);
            if blend.is_some() {
                continue; // the loop's crossfade is neither end of the source
            }
            let a = r.present_angles(row);
            for (k, (joint, left)) in [(Joint::LKnee, true), (Joint::RKnee, false)].into_iter().enumerate() {
                servo[k].push(a[servo_index(config, joint)].to_degrees());
                source[k].push(source_knee_deg(&bvh, &map, start + clip_s, left));
            }
            times.push(row.t_s);
        }
        assert!(times.len() > 400, "{p}: {} samples", times.len());
        for k in 0..2 {
            // The servo follows its goal a few ticks late (velocity and acceleration limits):
            // the best lag within 0.15 s must correlate, and be a short one.
            let (lag, rho) = (0..=15)
                .map(|lag| (lag, pearson(&servo[k][lag..], &source[k][..source[k].len() - lag])))
                .fold((0, f64::MIN), |b, x| if x.1 > b.1 { x } else { b });
            eprintln!("{p} knee {k}: Pearson {rho:.4} at lag {lag} ticks");
            assert!(rho > 0.9, "{p} knee {k}: Pearson {rho:.3} at lag {lag} ticks");
            assert!(lag <= 8, "{p} knee {k}: best lag {lag} ticks");
            let range = servo[k].iter().cloned().fold(f64::MIN, f64::max)
                - servo[k].iter().cloned().fold(f64::MAX, f64::min);
            assert!(range > 25.0, "{p} knee {k}: flexion range {range:.1}°");
        }
        // The knees alternate: each one's flexion peaks (swing) fall between the other's.
        let peaks = |x: &[f64]| -> Vec<f64> {
            let mean = x.iter().sum::<f64>() / x.len() as f64;
            let max = x.iter().cloned().fold(f64::MIN, f64::max);
            let threshold = mean + 0.5 * (max - mean);
            let mut out: Vec<f64> = Vec::new();
            for i in 1..x.len() - 1 {
                if x[i] > threshold
                    && x[i] >= x[i - 1]
                    && x[i] > x[i + 1]
                    && out.last().is_none_or(|&t| times[i] - t > 0.4)
                {
                    out.push(times[i]);
                }
            }
            out
        };
        let (l, rr) = (peaks(&servo[0]), peaks(&servo[1]));
        assert!(l.len() >= 4 && rr.len() >= 4, "{p}: peaks {l:?} {rr:?}");
        let mut all: Vec<(f64, usize)> =
            l.iter().map(|&t| (t, 0)).chain(rr.iter().map(|&t| (t, 1))).collect();
        all.sort_by(|a, b| a.0.total_cmp(&b.0));
        let alternations = all.windows(2).filter(|w| w[0].1 != w[1].1).count();
        assert!(alternations + 2 >= all.len(), "{p}: knee peaks do not alternate: {all:?}");
    }
}

#[test]
fn retargeted_upper_arms_and_thighs_point_where_the_source_bones_do() {
    let bones = [
        (Joint::LShoulder, Joint::LElbow),
        (Joint::RShoulder, Joint::RElbow),
        (Joint::LHip, Joint::LKnee),
        (Joint::RHip, Joint::RKnee),
    ];
    for p in PUPPETS {
        let config = puppet(p);
        for file in FILES {
            let bvh = Bvh::parse(&std::fs::read_to_string(bvh_path(file)).unwrap()).unwrap();
            let clip = MocapClip::from_bvh(&bvh, &bvh_path(file), &config, &MocapOptions::default()).unwrap();
            let map = clip.rig();
            let mut checked = 0;
            let mut worst: f64 = 0.0;
            for f in (0..clip.frame_count()).step_by(7) {
                let angles = clip.frame(f);
                let mut pose = Pose::rest();
                pose_from_servo_angles(&config, angles, &mut pose);
                let frames = config.body.frames(&pose);
                for (joint, end) in bones {
                    // Skip frames where one of the limb root's servos is in its soft band.
                    let binding = config.servos.iter().zip(angles).any(|(s, a)| {
                        s.joint == joint
                            && (a - s.min_rad < 5.5f64.to_radians() || s.max_rad - a < 5.5f64.to_radians())
                    });
                    if binding {
                        continue;
                    }
                    let puppet_dir = (frames.position(end) - frames.position(joint)).normalize();
                    let source_dir: DVec3 = source_bone_direction(&bvh, map, f, joint, end).unwrap();
                    let err = puppet_dir.angle_between(source_dir).to_degrees();
                    worst = worst.max(err);
                    assert!(err < 3.0, "{file} on {p}, frame {f}, {joint}: {err:.2}° off");
                    checked += 1;
                }
            }
            assert!(checked > 100, "{file} on {p}: {checked} bones checked");
            eprintln!("{file} on {p}: {checked} bones, worst {worst:.3}°");
        }
    }
}

#[test]
fn truncated_and_garbled_shared_files_are_errors_not_panics() {
    for file in FILES {
        let text = std::fs::read_to_string(bvh_path(file)).unwrap();
        let lines = text.lines().count();
        // Cut mid-value the last line may still hold a number per channel: cut further in.
        for cut in [10, 57, 120, 189, 400, text.len() / 3, text.len() - 40] {
            let cut = (0..=cut).rev().find(|&c| text.is_char_boundary(c)).unwrap();
            let e = Bvh::parse(&text[..cut]).expect_err("a truncated file is an error");
            assert!(e.line >= 1 && e.line as usize <= lines, "{file} cut at {cut}: {e}");
        }
        let mut rng = crate::support::Rng::new(7);
        for _ in 0..40 {
            let mut bytes = text.as_bytes().to_vec();
            for _ in 0..3 {
                let i = (rng.next_u64() as usize) % bytes.len();
                bytes[i] = b"{}x-.9 \n"[(rng.next_u64() % 8) as usize];
            }
            // Garbling may leave a valid file (a digit for a digit); it must never panic.
            if let Err(e) = Bvh::parse(&String::from_utf8_lossy(&bytes)) {
                assert!(e.line >= 1, "{e}");
            }
        }
    }
}

#[test]
fn sampling_a_clip_in_the_tick_allocates_nothing() {
    let s = scenario("cmu_131_01_start_walk_stop.bvh", PUPPETS[0], 5.0, |_| {});
    let config = Arc::new(s.puppet.clone());
    let mut c = Controller::new(config.clone(), &s.settings, MainMotion::new(&s.motion, &config));
    let r: Vec<Reading> =
        config.servos.iter().map(|s| Reading { ticks: s.offset_ticks, alert: false }).collect();
    let dt = s.settings.period_s();
    for k in 0..10 {
        c.tick(f64::from(k) * dt, Measured { readings: &r, ok: true });
    }
    let n = allocations_during(|| {
        for k in 10..3000 {
            let out = c.tick(f64::from(k) * dt, Measured { readings: &r, ok: true });
            std::hint::black_box(out.goals);
        }
    });
    assert_eq!(n, 0, "the tick allocated {n} times playing a clip");
}

#[test]
fn flinch_run_motion_plays_a_file_with_the_default_scenario() {
    let dir = temp_dir("mocap-cli");
    let file = bvh_path("reactidle_003_idle.bvh");
    let out = flinch(&[
        "run",
        "--motion",
        &file.to_string_lossy(),
        "--once",
        "--fast",
        "--no-socket",
        "--duration",
        "2",
        "--log",
        &dir.join("run").to_string_lossy(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(
        stdout.contains("mocap ") && stdout.contains("(Blender rig)") && stdout.contains(", once"),
        "{stdout}"
    );
    assert!(stdout.contains("clamped l_knee_0"), "the idle's knees hyperextend: {stdout}");
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("run/summary.json")).unwrap()).unwrap();
    assert_eq!(summary["mocap"]["looping"], false);
    assert_eq!(summary["run"]["scenario"], "default");
    // A file that is not there: exit 2 with the path.
    let out = flinch(&["run", "--motion", "no/such.bvh", "--fast", "--no-socket"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--motion no/such.bvh: cannot open no/such.bvh"));
}

#[test]
fn the_shipped_mocap_scenarios_load() {
    for name in ["mocap-walk", "mocap-idle"] {
        let s = Scenario::load(&root().join(format!("config/scenarios/{name}.toml")), None)
            .unwrap_or_else(|e| panic!("{e}"));
        let clip = s.motion.mocap().unwrap();
        assert!(clip.frame_count() > 200, "{name}");
        // A motion spec from the control socket loads the same way (relative to the scenario).
        let mut again = MotionSpec::Bvh(match &s.motion {
            MotionSpec::Bvh(b) => BvhSpec { clip: None, ..b.clone() },
            _ => unreachable!(),
        });
        load_motion(&mut again, &s.puppet, &s.base_dir).unwrap();
        assert_eq!(again.mocap().unwrap().frame(5), clip.frame(5));
    }
    let _ = Path::new("");
}

#[test]
fn a_reflex_layers_over_a_clip() {
    // A hot sphere where the walk swings the right hand forward: the hand withdraws, the clip
    // goes on.
    let config = puppet(PUPPETS[0]);
    let mut b = BvhSpec::new(bvh_path("cmu_02_walk.bvh").to_string_lossy());
    b.start_s = Some(0.1);
    let clip = MocapClip::load(&bvh_path("cmu_02_walk.bvh"), &config, &b.options()).unwrap();
    let (mut best, mut at) = (f64::MIN, DVec3::ZERO);
    for f in 0..clip.frame_count() / 2 {
        let mut pose = Pose::rest();
        pose_from_servo_angles(&config, clip.frame(f), &mut pose);
        let frames = config.body.frames(&pose);
        let (wrist, elbow) = (frames.position(Joint::RRadiocarpal), frames.position(Joint::RElbow));
        if wrist.z > best {
            best = wrist.z;
            at = wrist + (wrist - elbow).normalize() * 0.08; // the middle of the hand
        }
    }
    let dir = temp_dir("mocap-reflex");
    let text = format!(
        "name = \"mocap-reflex\"\nduration_s = 5.0\n[motion]\n{}\n[[hazard]]\nname = \"hot\"\nkind = \"heat\"\ndanger = 0.9\nmargin_m = 0.02\ntemperature_c = 60\nshape = {{ type = \"sphere\", center = [{}, {}, {}], radius_m = 0.04 }}\n",
        toml_motion(&b),
        at.x,
        at.y,
        at.z
    );
    std::fs::write(dir.join("s.toml"), text).unwrap();
    let r = run(Scenario::load(&dir.join("s.toml"), None).unwrap(), "reflex");
    let reflexes = r.summary["reflexes"].as_array().unwrap();
    assert!(!reflexes.is_empty(), "the hand met the sphere and withdrew: {}", r.summary);
    assert_eq!(reflexes[0]["limb"], "r_arm");
    assert!(r.rows.iter().any(|row| row.behaviors.contains("mocap") && row.behaviors.contains("reflex")));
    // The legs kept walking through it: the knees move while the arm withdraws.
    let knee = servo_index(&r.scenario.puppet, Joint::LKnee);
    let during: Vec<i32> =
        r.rows.iter().filter(|row| row.behaviors.contains("reflex")).map(|row| row.present[knee]).collect();
    let spread = during.iter().max().unwrap() - during.iter().min().unwrap();
    assert!(
        f64::from(spread) * r.scenario.puppet.servos[knee].rad_per_tick() > 5f64.to_radians(),
        "knee spread {spread} ticks"
    );
    assert_within_limits(&r, "mocap + reflex");
}

/// A clip that travels (`in_place = false`) takes the logged root where the source root went
/// (`MocapClip::root_at` at the motion clock, exactly); in place the root stays still.
#[test]
fn a_travelling_clip_moves_the_logged_root_and_in_place_keeps_it_still() {
    for in_place in [false, true] {
        let sc = scenario("cmu_02_walk.bvh", PUPPETS[0], 3.0, |b| {
            b.in_place = in_place;
            b.start_s = Some(0.1);
        });
        let r = run(sc, &format!("travel-{in_place}"));
        let t0 = r.motion_start_s();
        let clip = r.clip();
        let mut farthest = 0.0f64;
        let mut compared = 0;
        for row in r.rows.iter().filter(|row| row.t_s >= t0 && !row.behaviors.contains("shutdown")) {
            let want = clip.root_at(row.t_s - t0).0;
            assert!(
                (row.root - want).length() < 1e-9,
                "in_place {in_place}: root {} at {} s, clip {want}",
                row.root,
                row.t_s
            );
            farthest = farthest.max(DVec3::new(row.root.x, 0.0, row.root.z).length());
            compared += 1;
        }
        assert!(compared > 200, "{compared} rows");
        if in_place {
            assert_eq!(farthest, 0.0);
        } else {
            assert!(farthest > 0.3, "a 3 s walk travels; the root went {farthest} m");
        }
    }
}
