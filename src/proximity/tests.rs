use std::path::Path;
use std::sync::Arc;

use glam::{DQuat, DVec3};

use super::distance::{Obb, Sphere};
use super::*;
use crate::config::scenario::Scenario;
use crate::proximity::HazardKind;
use crate::skeleton::{Joint, Pose};

fn config() -> Puppet {
    crate::config::PuppetFile::default_puppet(None).unwrap().puppet
}

fn rest_frames(config: &Puppet) -> Frames {
    config.body.frames(&Pose::rest())
}

fn sphere(name: &str, center: DVec3, radius_m: f64, margin_m: f64) -> Hazard {
    Hazard::new(name, HazardKind::Heat, 0.7, margin_m, HazardShape::Sphere(Sphere { center, radius_m }))
}

#[test]
fn a_ball_beside_the_left_hand_is_a_lower_arm_contact() {
    let config = config();
    let frames = rest_frames(&config);
    let volumes = BodyVolumes::from_puppet(&config);
    let hand = *volumes.pose(&frames).capsule(Segment::LHand);
    // 3 cm from the hand's surface, straight out to the left of its axis midpoint.
    let mid = (hand.a + hand.b) * 0.5;
    let out = (hand.b - hand.a).cross(DVec3::Z).normalize();
    let out = if out.x < 0.0 { -out } else { out };
    let center = mid + out * (hand.radius_m + 0.03 + 0.05);
    let mut model = ProximityModel::new(
        &config,
        vec![sphere("kettle", center, 0.05, 0.04)],
        ProximitySettings::default(),
    )
    .unwrap();
    model.update(&frames, 0.0);
    let c =
        model.contacts().iter().find(|c| c.segment == Segment::LHand).expect("the hand is within the margin");
    assert!((c.distance_m - 0.03).abs() < 1e-12, "{c:?}");
    assert!(c.within_margin);
    assert_eq!(c.limb, Some((Limb::LArm, LimbPart::Lower)));
    assert_eq!(c.kind, HazardKind::Heat);
    assert!((c.normal + out).length() < 1e-12, "escape points back toward the body");
    assert!((c.body_point - (c.hazard_point + c.normal * c.distance_m)).length() < 1e-12);
    assert_eq!(c.triangle, None);
    let m = model.min_distance().unwrap();
    assert!(m.distance_m <= c.distance_m);
    // Every reported contact is within its trigger band, and the list is ordered.
    for w in model.contacts().windows(2) {
        assert!((w[0].segment, w[0].hazard) < (w[1].segment, w[1].hazard));
    }
    assert!(model.contacts().iter().all(|c| c.distance_m <= 0.04 + model.settings().near_band_m));
}

#[test]
fn far_hazards_give_no_contact_and_min_distance_only_within_the_sense_range() {
    let config = config();
    let frames = rest_frames(&config);
    let far = sphere("sun", DVec3::new(0.0, 1.3, 3.0), 0.1, 0.05);
    let mut model = ProximityModel::new(&config, vec![far.clone()], ProximitySettings::default()).unwrap();
    model.update(&frames, 0.0);
    assert!(model.contacts().is_empty());
    assert_eq!(model.min_distance(), None);
    let mut model = ProximityModel::new(
        &config,
        vec![far],
        ProximitySettings { sense_range_m: f64::INFINITY, ..ProximitySettings::default() },
    )
    .unwrap();
    model.update(&frames, 0.0);
    let m = model.min_distance().unwrap();
    assert!(m.distance_m > 2.5 && m.distance_m < 3.0, "{m:?}");
    // The nearest segment to a point in front of the chest at that height is the trunk.
    assert_eq!(m.segment, Segment::L5);
}

#[test]
fn a_hazard_on_a_path_arrives_and_a_moved_one_leaves() {
    let config = config();
    let frames = rest_frames(&config);
    let head = config.body.rest_center(Joint::Skullbase);
    let spec = crate::proximity::HazardSpec {
        name: "swing".into(),
        kind: HazardKind::Impact,
        danger: 1.0,
        margin_m: 0.01,
        temperature_c: None,
        shape: crate::proximity::ShapeSpec::Sphere {
            center: (head + DVec3::new(0.0, 0.1, 1.0)).to_array(),
            radius_m: 0.05,
        },
        path: vec![
            crate::proximity::PathPoint { t_s: 0.0, offset: [0.0; 3] },
            crate::proximity::PathPoint { t_s: 1.0, offset: [0.0, 0.0, -1.0] },
        ],
        path_loop: false,
    };
    let hazard = Hazard::from_spec(&spec, Path::new(".")).unwrap();
    let mut model = ProximityModel::new(&config, vec![hazard], ProximitySettings::default()).unwrap();
    model.update(&frames, 0.0);
    assert!(model.contacts().is_empty());
    model.update(&frames, 1.0);
    let hit =
        model.contacts().iter().find(|c| c.segment == Segment::Skull).expect("the ball reaches the head");
    assert!(hit.distance_m < 0.0);
    assert_eq!(hit.limb, None);
    assert_eq!(model.hazard_offset(hit.hazard), Some(DVec3::new(0.0, 0.0, -1.0)));
    model.move_hazard("swing", DVec3::new(0.0, 1.0, 2.0)).unwrap();
    model.update(&frames, 1.0);
    assert!(model.contacts().is_empty());
    assert!(matches!(model.move_hazard("nothing", DVec3::ZERO), Err(ProximityError::UnknownHazard(_))));
    assert!(matches!(
        model.move_hazard("swing", DVec3::new(f64::NAN, 0.0, 0.0)),
        Err(ProximityError::NotFinite(..))
    ));
}

#[test]
fn hazards_are_added_and_removed_by_name_at_run_time() {
    let config = config();
    let frames = rest_frames(&config);
    let mut model = ProximityModel::new(&config, vec![], ProximitySettings::default()).unwrap();
    model.update(&frames, 0.0);
    assert!(model.contacts().is_empty());
    let wrist = config.body.rest_center(Joint::RRadiocarpal);
    let blade = Hazard::new(
        "blade",
        HazardKind::Sharp,
        1.0,
        0.02,
        HazardShape::Box(Obb {
            center: wrist + DVec3::new(0.0, 0.0, 0.05),
            rotation: DQuat::from_rotation_y(0.4),
            half_extents_m: DVec3::new(0.1, 0.01, 0.01),
        }),
    );
    let id = model.add_hazard(blade.clone()).unwrap();
    assert!(matches!(model.add_hazard(blade), Err(ProximityError::DuplicateName(_))));
    model.add_hazard(sphere("far", DVec3::new(5.0, 0.0, 0.0), 0.1, 0.0)).unwrap();
    model.update(&frames, 0.0);
    let segments: Vec<Segment> =
        model.contacts().iter().filter(|c| c.hazard == id && c.within_margin).map(|c| c.segment).collect();
    assert!(segments.contains(&Segment::RHand), "{segments:?}");
    assert_eq!(model.hazard(id).unwrap().name, "blade");
    assert_eq!(model.hazard_id("blade"), Some(id));
    let removed = model.remove_hazard("blade").unwrap();
    assert_eq!(removed.kind, HazardKind::Sharp);
    assert!(model.contacts().is_empty());
    model.update(&frames, 0.0);
    assert!(model.contacts().is_empty());
    assert_eq!(model.hazards().count(), 1);
}

#[test]
fn mesh_contacts_name_the_hazard_triangle() {
    let config = config();
    let frames = rest_frames(&config);
    let foot = config.body.rest_center(Joint::LTalocrural);
    // A tetrahedron (unit legs, scaled to 0.2 m) with its slanted face toward the left foot.
    let obj =
        obj::read_obj(&Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/hazards/tetrahedron.obj"))
            .unwrap();
    let mesh = TriMesh::from_obj(obj, 0.2, foot + DVec3::new(0.1, -0.05, 0.0)).unwrap();
    let hazard = Hazard::new("spikes", HazardKind::Sharp, 0.9, 0.05, HazardShape::Mesh(Arc::new(mesh)));
    let mut model = ProximityModel::new(&config, vec![hazard], ProximitySettings::default()).unwrap();
    model.update(&frames, 0.0);
    let c = model.contacts().iter().find(|c| c.segment == Segment::LHindfoot).expect("the foot is near");
    let t = c.triangle.expect("mesh contacts carry their triangle");
    let escape = c.triangle_escape().unwrap();
    assert!((escape - (c.body_point - t.center)).length() < 1e-15);
    assert!(c.normal.x < 0.0, "away from the mesh, toward the body: {c:?}");
    // The exact one-off query agrees.
    let (_, h) = model.hazards().next().unwrap();
    let (sep, tri) = distance_to_hazard(model.body().capsule(Segment::LHindfoot), &h.shape, DVec3::ZERO);
    assert_eq!(sep.distance_m, c.distance_m);
    assert_eq!(tri.map(|t| t.index), Some(t.index));
}

#[test]
fn scenario_hazards_build_the_model() {
    let text = r#"
        name = "kitchen"
        [[hazard]]
        name = "stove"
        kind = "heat"
        danger = 0.9
        margin_m = 0.03
        temperature_c = 70.0
        shape = { type = "box", center = [0.35, 0.85, 0.25], half_extents_m = [0.2, 0.02, 0.2] }
        [[hazard]]
        name = "spikes"
        kind = "sharp"
        danger = 0.5
        shape = { type = "mesh", file = "tetrahedron.obj", translation = [0.5, 1.0, 0.5], scale = 0.1 }
        path = [{ t_s = 0.0, offset = [0.0, 0.0, 0.0] }, { t_s = 2.0, offset = [0.0, 0.0, 1.0] }]
        loop = true
    "#;
    let base = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/hazards");
    let scenario = Scenario::parse(text, Path::new("kitchen.toml"), &base, None).unwrap();
    let model = scenario.proximity_model(ProximitySettings::default()).unwrap();
    let names: Vec<&str> = model.hazards().map(|(_, h)| h.name.as_str()).collect();
    assert_eq!(names, ["stove", "spikes"]);
    let spikes = model.hazard(model.hazard_id("spikes").unwrap()).unwrap();
    assert!((spikes.offset_at(3.0).z - 0.5).abs() < 1e-12);
    assert_eq!(model.hazard(model.hazard_id("stove").unwrap()).unwrap().temperature_c, Some(70.0));
}

#[test]
fn a_segment_mesh_gives_the_body_triangle_and_follows_the_joint() {
    let config = config();
    let frames = rest_frames(&config);
    let wrist = config.body.rest_center(Joint::LRadiocarpal);
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/hazards/tetrahedron.obj");
    // A 6 cm tetrahedron as the hand's surface, just below the wrist; a hazard mesh beside it.
    let mut volumes = BodyVolumes::from_puppet(&config);
    volumes.load_segment_obj(Segment::LHand, &fixture, 0.06, wrist + DVec3::new(-0.03, -0.1, -0.03)).unwrap();
    let hazard_mesh =
        TriMesh::from_obj(obj::read_obj(&fixture).unwrap(), 0.1, wrist + DVec3::new(0.06, -0.12, -0.05))
            .unwrap();
    let hazard = Hazard::new("grill", HazardKind::Heat, 1.0, 0.05, HazardShape::Mesh(Arc::new(hazard_mesh)));
    let mut model =
        ProximityModel::with_volumes(volumes, vec![hazard], ProximitySettings::default()).unwrap();
    model.update(&frames, 0.0);
    let c = model.contacts().iter().find(|c| c.segment == Segment::LHand).expect("the hand is near");
    let body = c.body_triangle.expect("the hand has a mesh");
    let hazard = c.triangle.expect("the hazard is a mesh");
    assert_eq!(c.triangle_escape(), Some(body.center - hazard.center));
    let mesh = model.volumes().segment_mesh(Segment::LHand).unwrap();
    let gap = |i: u32| {
        let t = model.volumes().segment_triangle(Segment::LHand, i, &frames).unwrap();
        let (q, _) = distance::closest_point_on_triangle(c.hazard_point, &t);
        (q - c.hazard_point).length()
    };
    let nearest = (0..mesh.len() as u32).map(gap).fold(f64::INFINITY, f64::min);
    assert!(gap(body.index) - nearest < 1e-12, "the body triangle is one nearest the hazard point");
    let center = model.volumes().segment_triangle(Segment::LHand, body.index, &frames).unwrap().center();
    assert!((center - body.center).length() < 1e-12);
    // Segments without a mesh leave it empty.
    assert!(
        model.contacts().iter().filter(|c| c.segment != Segment::LHand).all(|c| c.body_triangle.is_none())
    );
    // The mesh moves with its joint: flex the elbow and the triangle centre turns with it.
    let mut pose = Pose::rest();
    pose.set(Joint::LElbow, DQuat::from_axis_angle(DVec3::NEG_X, std::f64::consts::FRAC_PI_2));
    let bent = config.body.frames(&pose);
    let rest_tri = model.volumes().segment_triangle(Segment::LHand, 0, &frames).unwrap();
    let bent_tri = model.volumes().segment_triangle(Segment::LHand, 0, &bent).unwrap();
    let elbow = config.body.rest_center(Joint::LElbow);
    let turn = DQuat::from_axis_angle(DVec3::NEG_X, std::f64::consts::FRAC_PI_2);
    assert!((bent_tri.center() - (elbow + turn * (rest_tri.center() - elbow))).length() < 1e-12);
}
