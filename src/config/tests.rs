//! Every invalid-config case names file, line, column and key; the shipped puppets validate.

use std::path::Path;

use super::*;

const BASE: &str = r#"name = "t"

[bus]
baud_rate = 1_000_000

[[servo]]
id = 1
model = "XM430-W350"
joint = "l_elbow"
axis = [-1, 0, 0]
min_deg = 0
max_deg = 150

[[servo]]
id = 2
model = "XL430-W250"
joint = "l_wrist"
axis = [1, 0, 0]
min_deg = -60
max_deg = 60

[[servo]]
id = 3
model = "XL430-W250"
joint = "l_radiocarpal"
axis = [0, 0, 1]
min_deg = -20
max_deg = 30
"#;

fn parse(text: &str) -> Result<PuppetFile, ConfigError> {
    PuppetFile::parse(text, Path::new("puppet.toml"), Path::new("."), None)
}

/// Replaces the first occurrence of `from` (which must exist) and expects an error.
fn error_with(from: &str, to: &str) -> ConfigError {
    assert!(BASE.contains(from), "fixture lacks {from:?}");
    let text = BASE.replacen(from, to, 1);
    match parse(&text) {
        Ok(_) => panic!("config with {to:?} was accepted"),
        Err(e) => e,
    }
}

fn assert_at(err: &ConfigError, line: u32, column: u32, key: &str) {
    assert_eq!((err.line, err.column, err.key.to_string().as_str()), (line, column, key), "{err}");
    let text = err.to_string();
    assert!(text.starts_with(&format!("puppet.toml:{line}:{column}: {key}: ")), "{text}");
}

#[test]
fn the_fixture_is_valid_and_aliases_resolve() {
    let c = parse(BASE).unwrap();
    assert_eq!(c.puppet.servos.len(), 3);
    assert_eq!(c.puppet.servos[1].joint, Joint::LRadiocarpal);
    let wrist: Vec<u8> = c.puppet.servos_of(Joint::LRadiocarpal).map(|s| s.id).collect();
    assert_eq!(wrist, [2, 3], "proximal-first in file order");
    assert_eq!(c.settings.rate_hz, 100.0);
    assert_eq!(c.puppet.servos[0].offset_ticks, 2048);
    assert!(
        (c.puppet.servos[0].velocity_limit_rad_s - ServoModel::Xm430W350.max_speed_rad_s()).abs() < 1e-12
    );
    assert!(c.puppet.passive_joints().contains(&Joint::LShoulder));
}

#[test]
fn toml_syntax_error() {
    let e = error_with("id = 2\n", "id = = 2\n");
    assert!(matches!(e.kind, ConfigErrorKind::Syntax(_)), "{e}");
    assert_eq!(e.line, 15, "{e}");
}

#[test]
fn unknown_key() {
    let e = error_with("min_deg = -60", "min_degree = -60");
    assert!(matches!(&e.kind, ConfigErrorKind::Schema(m) if m.contains("min_degree")), "{e}");
    assert_at(&e, 19, 1, "servo[1].min_degree");
    let e = error_with("[bus]", "[buss]");
    assert!(matches!(&e.kind, ConfigErrorKind::Schema(m) if m.contains("buss")), "{e}");
    assert_eq!(e.line, 3);
}

#[test]
fn wrong_type() {
    let e = error_with("max_deg = 150", "max_deg = \"150\"");
    assert!(matches!(e.kind, ConfigErrorKind::Schema(_)), "{e}");
    assert_eq!(e.line, 12);
}

#[test]
fn duplicate_servo_id() {
    let e = error_with("id = 3", "id = 1");
    assert!(matches!(e.kind, ConfigErrorKind::DuplicateId { id: 1, first: 0 }), "{e}");
    assert_at(&e, 23, 6, "servo[2].id");
}

#[test]
fn id_outside_0_to_252() {
    let e = error_with("id = 2", "id = 253");
    assert!(matches!(e.kind, ConfigErrorKind::IdOutOfRange(253)), "{e}");
    assert_at(&e, 15, 6, "servo[1].id");
    let e = error_with("id = 2", "id = -1");
    assert!(matches!(e.kind, ConfigErrorKind::IdOutOfRange(-1)), "{e}");
}

#[test]
fn unknown_joint_name() {
    let e = error_with("\"l_elbow\"", "\"l_elbw\"");
    assert!(matches!(&e.kind, ConfigErrorKind::UnknownJoint(n) if n == "l_elbw"), "{e}");
    assert_at(&e, 9, 9, "servo[0].joint");
}

#[test]
fn non_loa1_joint() {
    let e = error_with("\"l_elbow\"", "\"vl1\"");
    assert!(matches!(e.kind, ConfigErrorKind::NotLoa1 { canonical: "vl1", .. }), "{e}");
    assert_at(&e, 9, 9, "servo[0].joint");
}

#[test]
fn unknown_model() {
    let e = error_with("\"XM430-W350\"", "\"MX-28\"");
    assert!(matches!(e.kind, ConfigErrorKind::UnknownModel(_)), "{e}");
    assert_at(&e, 8, 9, "servo[0].model");
}

#[test]
fn min_above_max() {
    let e = error_with("min_deg = -20", "min_deg = 40");
    assert!(matches!(e.kind, ConfigErrorKind::MinAboveMax { min: 40.0, max: 30.0 }), "{e}");
    assert_at(&e, 27, 11, "servo[2].min_deg");
}

#[test]
fn limits_outside_the_servo_range() {
    // 190° from the centre is tick 2048 + 2162 = 4210 > 4095.
    let e = error_with("max_deg = 150", "max_deg = 190");
    match e.kind {
        ConfigErrorKind::LimitOutsideRange { ticks, max_ticks, .. } => {
            assert_eq!((ticks, max_ticks), (4210, 4095));
        }
        ref k => panic!("{k}"),
    }
    assert_at(&e, 12, 11, "servo[0].max_deg");
    // The same limit is fine with the zero moved.
    let ok = BASE.replacen("max_deg = 150", "max_deg = 190\noffset_ticks = 1000", 1);
    assert!(parse(&ok).is_ok());
    // A negative sign flips which tick limit overflows.
    let e = error_with("min_deg = 0\n", "min_deg = -190\n");
    assert!(matches!(e.kind, ConfigErrorKind::LimitOutsideRange { ticks: -114, .. }), "{e}");
}

#[test]
fn zero_axis() {
    let e = error_with("axis = [1, 0, 0]", "axis = [0, 0, 0]");
    assert!(matches!(e.kind, ConfigErrorKind::ZeroAxis(..)), "{e}");
    assert_at(&e, 18, 8, "servo[1].axis");
    let e = error_with("axis = [1, 0, 0]", "axis = [1, 0]");
    assert!(matches!(e.kind, ConfigErrorKind::AxisArity(2)), "{e}");
}

#[test]
fn parallel_axes_on_one_joint() {
    let e = error_with("axis = [0, 0, 1]", "axis = [-2, 0, 0.0005]");
    assert!(
        matches!(e.kind, ConfigErrorKind::ParallelAxes { other_id: 2, joint: "l_radiocarpal", .. }),
        "{e}"
    );
    assert_at(&e, 26, 8, "servo[2].axis");
    // Parallel axes on different joints are fine.
    assert!(parse(&BASE.replacen("axis = [0, 0, 1]", "axis = [0, 1, 0]", 1)).is_ok());
    let other_joint = BASE.replacen("joint = \"l_radiocarpal\"", "joint = \"r_wrist\"", 1);
    assert!(parse(&other_joint.replacen("axis = [0, 0, 1]", "axis = [1, 0, 0]", 1)).is_ok());
}

#[test]
fn consecutive_axes_must_be_perpendicular() {
    let e = error_with("axis = [0, 0, 1]", "axis = [1, 0, 1]");
    match e.kind {
        ConfigErrorKind::NotPerpendicular { other_id: 2, angle_deg, .. } => {
            assert!((angle_deg - 45.0).abs() < 1e-9)
        }
        ref k => panic!("{k}"),
    }
    assert_at(&e, 26, 8, "servo[2].axis");
}

#[test]
fn bus_and_rate_values() {
    let e = error_with("baud_rate = 1_000_000", "baud_rate = 250000");
    assert!(matches!(e.kind, ConfigErrorKind::BaudRate(250_000)), "{e}");
    assert_at(&e, 4, 13, "bus.baud_rate");
    let e = error_with("[bus]", "[control]\nrate_hz = 0\n[bus]");
    assert!(matches!(e.kind, ConfigErrorKind::Rate(_)), "{e}");
    assert_at(&e, 4, 11, "control.rate_hz");
}

#[test]
fn segment_radii() {
    let e = error_with("[bus]", "[body.radius_m]\nl_uperarm = 0.04\n[bus]");
    assert!(matches!(e.kind, ConfigErrorKind::UnknownSegment(_)), "{e}");
    assert_at(&e, 4, 13, "body.radius_m.l_uperarm");
    let c = parse(&BASE.replacen("[bus]", "[body.radius_m]\nl_carpal = 0.05\n[bus]", 1)).unwrap();
    assert_eq!(c.puppet.radius_m[Segment::LHand.index()], 0.05);
}

#[test]
fn missing_file_names_it() {
    let e = PuppetFile::load(Path::new("/nonexistent/p.toml"), None).unwrap_err();
    assert!(matches!(e.kind, ConfigErrorKind::File(_)));
    assert!(e.to_string().starts_with("cannot open /nonexistent/p.toml: "), "{e}");
}

#[test]
fn shipped_puppets_validate() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let default = PuppetFile::default_puppet(None).unwrap();
    assert_eq!(default.puppet.servos.len(), 23);
    assert_eq!(default.settings.buses[0].baud_rate, 1_000_000);
    let count = |c: &PuppetFile, j| c.puppet.servos_of(j).count();
    for (j, n) in [
        (Joint::LShoulder, 3),
        (Joint::RShoulder, 3),
        (Joint::LElbow, 1),
        (Joint::RElbow, 1),
        (Joint::LHip, 3),
        (Joint::RHip, 3),
        (Joint::LKnee, 1),
        (Joint::RKnee, 1),
        (Joint::LTalocrural, 2),
        (Joint::RTalocrural, 2),
        (Joint::Vl5, 1),
        (Joint::Skullbase, 2),
    ] {
        assert_eq!(count(&default, j), n, "{j}");
    }
    let from_file = PuppetFile::load(&root.join("config/loa1-puppet.toml"), None).unwrap().puppet;
    assert_eq!(from_file.servos, default.puppet.servos);

    let op3 = PuppetFile::load(&root.join("config/robotis-op3.toml"), None).unwrap();
    assert_eq!(op3.puppet.servos.len(), 20);
    assert!(op3.puppet.servos.iter().all(|s| s.model == ServoModel::Xm430W350));
    let ids = |j| op3.puppet.servos_of(j).map(|s| s.id).collect::<Vec<_>>();
    assert_eq!(ids(Joint::RShoulder), [1, 3]);
    assert_eq!(ids(Joint::LShoulder), [2, 4]);
    assert_eq!(ids(Joint::RElbow), [5]);
    assert_eq!(ids(Joint::RHip), [7, 9, 11]);
    assert_eq!(ids(Joint::LHip), [8, 10, 12]);
    assert_eq!(ids(Joint::LKnee), [14]);
    assert_eq!(ids(Joint::RTalocrural), [15, 17]);
    assert_eq!(ids(Joint::Skullbase), [19, 20]);
    assert!((op3.puppet.body.scale() - 0.29).abs() < 1e-12);
}

#[test]
fn safety_and_realtime_settings() {
    let c = parse(BASE).unwrap();
    assert_eq!(c.settings.safety, Safety::default());
    assert_eq!(c.settings.realtime, Realtime::default());
    let text = BASE.replacen("[bus]", "[safety]\nestop = \"torque_off\"\non_alert = \"all_limp\"\nmax_failed_reads = 3\n[control]\nrealtime_priority = 80\ncpu = 1\n[bus]", 1);
    let c = parse(&text).unwrap();
    assert_eq!(c.settings.safety.estop, EstopMode::TorqueOff);
    assert_eq!(c.settings.safety.on_alert, AlertPolicy::AllLimp);
    assert_eq!(c.settings.safety.max_failed_reads, 3);
    assert_eq!(c.settings.realtime, Realtime { priority: Some(80), cpu: Some(1), lock_memory: false });
    let e = error_with("[bus]", "[safety]\non_read_failure = \"panic\"\n[bus]");
    assert!(matches!(e.kind, ConfigErrorKind::Choice { .. }), "{e}");
    assert_at(&e, 4, 19, "safety.on_read_failure");
    let e = error_with("[bus]", "[control]\nrealtime_priority = 120\n[bus]");
    assert_at(&e, 4, 21, "control.realtime_priority");
}

#[test]
fn ik_swivel_tables_default_to_natural_ones_and_errors_name_the_key() {
    let c = parse(BASE).unwrap();
    assert_eq!(c.puppet.swivel, SwivelTables::natural(&c.puppet.body));
    let half = parse(&BASE.replace("[bus]", "[skeleton]\nscale = 0.5\n\n[bus]")).unwrap();
    assert!(
        (half.puppet.swivel.table(Limb::LLeg).cube_m - 0.5 * c.puppet.swivel.table(Limb::LLeg).cube_m).abs()
            < 1e-12
    );
    assert_eq!(half.puppet.swivel.table(Limb::LLeg).swivel_rad, c.puppet.swivel.table(Limb::LLeg).swivel_rad);

    let with = |table: &str| format!("{BASE}\n[ik.r_arm]\n{table}");
    let given = parse(&with("cube_m = 0.8\nswivel_deg = [0, 10, 20, 30, 40, 50, 60, 70]\n")).unwrap();
    let t = given.puppet.swivel.table(Limb::RArm);
    assert_eq!(t.cube_m, 0.8);
    assert!((t.swivel_rad[7] - 70f64.to_radians()).abs() < 1e-15);
    assert_eq!(given.puppet.swivel.table(Limb::LArm), c.puppet.swivel.table(Limb::LArm));
    // Only the cube given: the natural values stay.
    let cube_only = parse(&with("cube_m = 0.5\n")).unwrap();
    assert_eq!(
        cube_only.puppet.swivel.table(Limb::RArm).swivel_rad,
        c.puppet.swivel.table(Limb::RArm).swivel_rad
    );

    let err = |table: &str| match parse(&with(table)) {
        Ok(_) => panic!("{table:?} was accepted"),
        Err(e) => e,
    };
    let e = err("swivel_deg = [1, 2, 3]\n");
    assert!(matches!(e.kind, ConfigErrorKind::SwivelCount(3)), "{e}");
    assert_at(&e, 31, 14, "ik.r_arm.swivel_deg");
    let e = err("cube_m = 0.8\ncube_m_x = 1\n");
    assert!(matches!(&e.kind, ConfigErrorKind::Schema(m) if m.contains("cube_m_x")), "{e}");
    let e = err("cube_m = 0\n");
    assert!(matches!(e.kind, ConfigErrorKind::OutOfRange { .. }), "{e}");
    assert_at(&e, 31, 10, "ik.r_arm.cube_m");
    let e = err("swivel_deg = [0, 10, nan, 30, 40, 50, 60, 70]\n");
    assert_at(&e, 31, 22, "ik.r_arm.swivel_deg[2]");
    let e = match parse(&format!("{BASE}\n[ik.l_hand]\ncube_m = 1\n")) {
        Ok(_) => panic!("l_hand accepted"),
        Err(e) => e,
    };
    assert!(matches!(&e.kind, ConfigErrorKind::Schema(m) if m.contains("l_hand")), "{e}");
}

#[test]
fn segment_meshes_are_read_and_bad_files_named() {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/hazards");
    let text = BASE.replacen(
        "[bus]",
        "[body.mesh]\nl_hand = { file = \"tetrahedron.obj\", scale = 0.05 }\n[bus]",
        1,
    );
    let c = PuppetFile::parse(&text, Path::new("puppet.toml"), &data, None).unwrap();
    assert_eq!(c.puppet.segment_meshes.len(), 1);
    assert_eq!(c.puppet.segment_meshes[0].segment, Segment::LHand);
    assert_eq!(c.puppet.segment_meshes[0].file, data.join("tetrahedron.obj"));
    let missing = BASE.replacen("[bus]", "[body.mesh]\nl_hand = { file = \"nope.obj\" }\n[bus]", 1);
    let e = PuppetFile::parse(&missing, Path::new("puppet.toml"), &data, None).unwrap_err();
    assert!(matches!(e.kind, ConfigErrorKind::Mesh(_)), "{e}");
    assert_eq!((e.line, e.key.to_string().as_str()), (4, "body.mesh.l_hand.file"), "{e}");
    let bad = BASE.replacen("[bus]", "[body.mesh]\nl_hnd = { file = \"tetrahedron.obj\" }\n[bus]", 1);
    assert!(matches!(
        PuppetFile::parse(&bad, Path::new("p.toml"), &data, None).unwrap_err().kind,
        ConfigErrorKind::UnknownSegment(_)
    ));
}

#[test]
fn segment_geometry_from_the_model_with_obj_overrides() {
    let hanim = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/hanim");
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/hazards");
    let puppet = |model: &str, body: &str| {
        let skeleton = format!("[skeleton]\nsource = {:?}\n", hanim.join(model).to_str().unwrap());
        BASE.replacen("[bus]", &format!("{skeleton}[body]\n{body}\n[bus]"), 1)
    };
    let load = |text: &str| PuppetFile::parse(text, Path::new("puppet.toml"), &data, None);
    // Jin: every LOA-1 segment has a mesh, in Segment order; by default none is used.
    let c = load(&puppet("KoreanCharacter01Jin.x3d", "segment_geometry = \"model\"")).unwrap();
    let segments: Vec<Segment> = c.puppet.model_segment_meshes.iter().map(|m| m.segment).collect();
    assert_eq!(segments, Segment::ALL);
    let hand = &c.puppet.model_segment_meshes[Segment::LHand.index()];
    assert_eq!(hand.parts, ["l_carpal"]);
    assert!(load(&puppet("KoreanCharacter01Jin.x3d", "")).unwrap().puppet.model_segment_meshes.is_empty());
    // A [body.mesh] entry takes its segment over (here under its HAnim 2.0 name).
    let text = puppet(
        "KoreanCharacter01Jin.x3d",
        "segment_geometry = \"model\"\n[body.mesh]\nl_carpal = { file = \"tetrahedron.obj\", scale = 0.05 }",
    );
    let c = load(&text).unwrap();
    assert_eq!(c.puppet.model_segment_meshes.len(), 17);
    assert!(c.puppet.model_segment_meshes.iter().all(|m| m.segment != Segment::LHand));
    assert_eq!(c.puppet.segment_meshes[0].segment, Segment::LHand);
    // The skeleton's scale scales the meshes too.
    let scaled = load(&puppet("KoreanCharacter01Jin.x3d", "segment_geometry = \"model\"").replacen(
        "[body]",
        "scale = 2.0\n[body]",
        1,
    ))
    .unwrap();
    let one = load(&puppet("KoreanCharacter01Jin.x3d", "segment_geometry = \"model\"")).unwrap();
    let (a, b) =
        (&one.puppet.model_segment_meshes[3].vertices, &scaled.puppet.model_segment_meshes[3].vertices);
    assert!(a.iter().zip(b).all(|(&a, &b)| (a * 2.0 - b).length() < 1e-12));
    // DiamondMan has a single diamond, on the pelvis.
    let c = load(&puppet("DiamondManLOA-0.wrl", "segment_geometry = \"model\"")).unwrap();
    assert_eq!(c.puppet.model_segment_meshes.len(), 1);
    assert_eq!(
        (c.puppet.model_segment_meshes[0].segment, c.puppet.model_segment_meshes[0].triangles.len()),
        (Segment::Pelvis, 8)
    );
}

#[test]
fn segment_geometry_errors_name_the_key() {
    // With the built-in skeleton there is no model geometry.
    let e = error_with("[bus]", "[body]\nsegment_geometry = \"model\"\n[bus]");
    assert!(matches!(e.kind, ConfigErrorKind::SegmentGeometryBuiltin), "{e}");
    assert_at(&e, 4, 20, "body.segment_geometry");
    let e = error_with("[bus]", "[body]\nsegment_geometry = \"obj\"\n[bus]");
    assert!(matches!(&e.kind, ConfigErrorKind::Choice { value, .. } if value == "obj"), "{e}");
    assert_at(&e, 4, 20, "body.segment_geometry");
    let e = error_with("[bus]", "[body]\nsegment_geometry = \"none\"\nsegment_geometri = 1\n[bus]");
    assert!(matches!(&e.kind, ConfigErrorKind::Schema(m) if m.contains("segment_geometri")), "{e}");
    assert_eq!(e.line, 5, "{e}");
    // A model file without shapes has nothing to give.
    let loa3 = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/hanim/HAnimSpecificationLOA3Invisible.x3d");
    let text = BASE.replacen(
        "[bus]",
        &format!(
            "[skeleton]\nsource = {:?}\n[body]\nsegment_geometry = \"model\"\n[bus]",
            loa3.to_str().unwrap()
        ),
        1,
    );
    let e = parse(&text).unwrap_err();
    assert!(matches!(&e.kind, ConfigErrorKind::NoSegmentGeometry(m) if m.contains("LOA3")), "{e}");
    assert_at(&e, 6, 20, "body.segment_geometry");
    // "none" is the default, and fine with the built-in skeleton.
    let c = parse(&BASE.replacen("[bus]", "[body]\nsegment_geometry = \"none\"\n[bus]", 1)).unwrap();
    assert!(c.puppet.model_segment_meshes.is_empty());
}

/// A fault in a model's segment geometry costs only the meshes: the puppet loads without them,
/// and asking for them names the file, line and column of the fault under the key.
#[test]
fn faulty_segment_geometry_fails_only_when_the_meshes_are_asked_for() {
    let jin = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("data/hanim/KoreanCharacter01Jin.x3d"),
    )
    .unwrap();
    let faulty = jin.replacen("coordIndex='0 1 2 -1", "coordIndex='0 1 99999 -1", 1);
    assert_ne!(faulty, jin);
    let line = jin[..jin.find("coordIndex='0 1 2 -1").unwrap()].lines().count();
    let dir = std::env::temp_dir().join(format!("flinch-config-faulty-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let model = dir.join("jin-faulty.x3d");
    std::fs::write(&model, faulty).unwrap();
    let puppet = |body: &str| {
        let skeleton = format!("[skeleton]\nsource = {:?}\n", model.to_str().unwrap());
        BASE.replacen("[bus]", &format!("{skeleton}[body]\n{body}\n[bus]"), 1)
    };
    let c = parse(&puppet("segment_geometry = \"none\"")).unwrap();
    assert!(c.puppet.model_segment_meshes.is_empty());
    assert!(parse(&puppet("")).is_ok(), "the default uses no meshes");
    let e = parse(&puppet("segment_geometry = \"model\"")).unwrap_err();
    assert!(matches!(e.kind, ConfigErrorKind::SegmentGeometryFault(_)), "{e}");
    assert_eq!(e.key.to_string(), "body.segment_geometry", "{e}");
    let text = e.to_string();
    assert!(text.contains(&format!("jin-faulty.x3d:{line}:")), "{text}");
    assert!(text.contains("99999"), "{text}");
    std::fs::remove_dir_all(dir).unwrap();
}

/// `[bus]` replaced by two `[[bus]]` tables with `first` and `second` as their bodies.
fn two_buses(first: &str, second: &str) -> String {
    BASE.replacen("[bus]\nbaud_rate = 1_000_000\n", &format!("[[bus]]\n{first}\n\n[[bus]]\n{second}\n"), 1)
}

#[test]
fn several_buses_each_with_port_rate_and_servos() {
    let text = two_buses(
        "port = \"/dev/ttyUSB0\"\nbaud_rate = 4_000_000\nservos = [3, 1]",
        "port = \"/dev/ttyUSB1\"\nservos = [2]",
    );
    let c = parse(&text).unwrap();
    let buses: Vec<(&str, u32, &[u8])> =
        c.settings.buses.iter().map(|b| (b.port.as_str(), b.baud_rate, b.servos.as_slice())).collect();
    // A bus's servos are kept in the puppet's servo order, whatever the list's.
    assert_eq!(buses, [("/dev/ttyUSB0", 4_000_000, &[1, 3][..]), ("/dev/ttyUSB1", 1_000_000, &[2][..])]);
    assert_eq!(c.settings.bus_of(2).port, "/dev/ttyUSB1");
}

#[test]
fn several_buses_errors_name_the_bus() {
    let cases: [(String, u32, u32, &str, &str); 6] = [
        (
            two_buses("port = \"/dev/a\"\nservos = [1, 2]", "servos = [3]"),
            7,
            1,
            "bus[1]",
            "bus 1 has no port",
        ),
        (
            two_buses("port = \"/dev/a\"\nservos = [1, 2]", "port = \"/dev/a\"\nservos = [3]"),
            8,
            8,
            "bus[1].port",
            "bus 1's port /dev/a is bus 0's too",
        ),
        (
            two_buses("port = \"/dev/a\"\nservos = [1, 2]", "port = \"/dev/b\""),
            7,
            1,
            "bus[1]",
            "bus 1 lists no servos",
        ),
        (
            two_buses("port = \"/dev/a\"\nservos = [1, 2]", "port = \"/dev/b\"\nservos = [3, 9]"),
            9,
            10,
            "bus[1].servos",
            "bus 1 lists servo 9, which no [[servo]] has",
        ),
        (
            two_buses("port = \"/dev/a\"\nservos = [1, 2]", "port = \"/dev/b\"\nservos = [2, 3]"),
            9,
            10,
            "bus[1].servos",
            "bus 1 lists servo 2, which is on bus 0 already",
        ),
        (
            two_buses("port = \"/dev/a\"\nservos = [1]", "port = \"/dev/b\"\nservos = [3]"),
            3,
            1,
            "bus",
            "servo 2 is on none of the 2 buses",
        ),
    ];
    for (text, line, column, key, message) in cases {
        let e = parse(&text).map(|_| ()).unwrap_err();
        assert!(e.to_string().contains(message), "{e}");
        assert_at(&e, line, column, key);
    }
    let e = parse(&two_buses("port = \"/dev/a\"\nservos = [1, 2, 3]", "port = \"/dev/b\"\nservos = []"))
        .map(|_| ())
        .unwrap_err();
    assert!(e.to_string().contains("bus 1 lists no servos"), "{e}");
    assert_at(&e, 9, 10, "bus[1].servos");
    let e = error_with("[bus]\nbaud_rate = 1_000_000", "bus = []");
    assert!(matches!(e.kind, ConfigErrorKind::NoBuses), "{e}");
}
