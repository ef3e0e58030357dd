//! The proximity benchmark's scene, shared by `benches/proximity.rs` and the allocation test in
//! `tests/proximity.rs`: 8 hazards around the default puppet (one a 5,000-triangle torus) and
//! the walk that brings the body near them.

use std::f64::consts::TAU;
use std::sync::Arc;

use glam::{DQuat, DVec3};

use flinch::behavior::MainMotion;
use flinch::behavior::MotionSpec;
use flinch::proximity::distance::{Capsule, Obb, Sphere};
use flinch::proximity::{Hazard, HazardMotion, HazardShape, TriMesh};
use flinch::proximity::{HazardKind, PathPoint};
use flinch::puppet::Puppet;
use flinch::puppet::mapping::pose_from_servo_angles;
use flinch::skeleton::{Frames, Joint, Pose};

/// A torus in the XZ plane: `n` segments around, `m` around the tube, 2·n·m triangles, wound
/// counter-clockwise seen from outside.
pub fn torus(center: DVec3, major: f64, minor: f64, n: usize, m: usize) -> TriMesh {
    let mut v = Vec::with_capacity(n * m);
    for i in 0..n {
        let u = TAU * i as f64 / n as f64;
        for j in 0..m {
            let w = TAU * j as f64 / m as f64;
            let ring = major + minor * w.cos();
            v.push(center + DVec3::new(ring * u.cos(), minor * w.sin(), ring * u.sin()));
        }
    }
    let k = |i: usize, j: usize| ((i % n) * m + j % m) as u32;
    let mut t = Vec::with_capacity(2 * n * m);
    for i in 0..n {
        for j in 0..m {
            t.push([k(i, j), k(i, j + 1), k(i + 1, j + 1)]);
            t.push([k(i, j), k(i + 1, j + 1), k(i + 1, j)]);
        }
    }
    TriMesh::new(v, t).expect("a valid torus")
}

/// 2 spheres, 3 boxes, 2 capsules and a torus mesh, placed where a walk brings hands, feet and
/// head near them.
pub fn scene(config: &Puppet) -> Vec<Hazard> {
    let c = |j: Joint| config.body.rest_center(j);
    let sphere = |name: &str, center: DVec3, r: f64| {
        Hazard::new(name, HazardKind::Heat, 0.8, 0.03, HazardShape::Sphere(Sphere { center, radius_m: r }))
    };
    let boxed = |name: &str, center: DVec3, half: DVec3, rotation: DQuat| {
        Hazard::new(
            name,
            HazardKind::Sharp,
            0.6,
            0.02,
            HazardShape::Box(Obb { center, rotation, half_extents_m: half }),
        )
    };
    let capsule = |name: &str, a: DVec3, b: DVec3, r: f64| {
        Hazard::new(name, HazardKind::Impact, 0.5, 0.02, HazardShape::Capsule(Capsule::new(a, b, r)))
    };
    let mut kettle = sphere("kettle", c(Joint::LRadiocarpal) + DVec3::new(0.1, -0.05, 0.1), 0.06);
    kettle.motion = HazardMotion::Path {
        points: vec![
            PathPoint { t_s: 0.0, offset: [0.0; 3] },
            PathPoint { t_s: 1.0, offset: [0.0, 0.0, -0.15] },
            PathPoint { t_s: 2.0, offset: [0.0; 3] },
        ],
        looping: true,
    };
    vec![
        kettle,
        sphere("lamp", c(Joint::Skullbase) + DVec3::new(0.0, 0.3, 0.15), 0.08),
        boxed(
            "stove",
            c(Joint::RHip) + DVec3::new(-0.1, 0.0, 0.3),
            DVec3::new(0.2, 0.02, 0.15),
            DQuat::IDENTITY,
        ),
        boxed(
            "table",
            c(Joint::RRadiocarpal) + DVec3::new(-0.1, -0.1, 0.0),
            DVec3::new(0.05, 0.3, 0.4),
            DQuat::from_rotation_y(0.5),
        ),
        boxed(
            "plate",
            c(Joint::LTalocrural) + DVec3::new(0.0, -0.07, 0.05),
            DVec3::new(0.15, 0.01, 0.2),
            DQuat::from_rotation_x(0.05),
        ),
        capsule(
            "pipe",
            c(Joint::LKnee) + DVec3::new(0.3, -0.2, 0.15),
            c(Joint::RKnee) + DVec3::new(-0.3, -0.2, 0.15),
            0.03,
        ),
        capsule(
            "rail",
            c(Joint::LShoulder) + DVec3::new(0.15, -0.4, -0.1),
            c(Joint::LShoulder) + DVec3::new(0.15, 0.4, -0.1),
            0.02,
        ),
        Hazard::new(
            "coil",
            HazardKind::Electric,
            1.0,
            0.03,
            HazardShape::Mesh(Arc::new(torus(
                c(Joint::RRadiocarpal) + DVec3::new(0.0, 0.0, 0.2),
                0.15,
                0.04,
                50,
                50,
            ))),
        ),
    ]
}

/// The default puppet at time `t_s` of the benchmark's walk.
pub fn walk_frames(config: &Puppet, t_s: f64) -> Frames {
    let walk = MainMotion::new(
        &MotionSpec::Walk { period_s: 1.1, stride: 1.0, arm_swing: 1.5, phase_deg: 0.0 },
        config,
    );
    let mut angles = vec![0.0; config.servos.len()];
    walk.sample(config, t_s, &mut angles);
    let mut pose = Pose::rest();
    pose_from_servo_angles(config, &angles, &mut pose);
    config.body.frames(&pose)
}
