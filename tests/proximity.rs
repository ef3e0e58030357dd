//! The proximity model against parry3d (f64) as an oracle, and its steady-state allocation.

use std::f64::consts::TAU;
use std::sync::Arc;

use glam::{DQuat, DVec3};
use parry3d_f64::math::Pose as PPose;
use parry3d_f64::query;
use parry3d_f64::shape as ps;

use crate::hazard_scene::{scene, torus, walk_frames};
use flinch::config::PuppetFile;
use flinch::proximity::HazardKind;
use flinch::proximity::distance::{
    Capsule, Obb, Separation, Sphere, Triangle, distance_capsule_box, distance_capsule_capsule,
    distance_capsule_sphere, distance_capsule_triangle,
};
use flinch::proximity::{Hazard, HazardShape, ProximityModel, ProximitySettings};
use flinch::puppet::Puppet;
use flinch::skeleton::{Frames, Pose};

/// Distances of separated pairs must agree with parry to this, metres.
const TOL: f64 = 1e-5;
const PAIRS: usize = 10_000;

/// SplitMix64: deterministic, no dependency.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
    fn point(&mut self, half: f64) -> DVec3 {
        DVec3::new(self.range(-half, half), self.range(-half, half), self.range(-half, half))
    }
    fn unit(&mut self) -> DVec3 {
        loop {
            let v = self.point(1.0);
            let l = v.length();
            if l > 0.1 && l <= 1.0 {
                return v / l;
            }
        }
    }
    fn rotation(&mut self) -> DQuat {
        DQuat::from_axis_angle(self.unit(), self.range(0.0, TAU))
    }
    fn capsule(&mut self) -> Capsule {
        let a = self.point(0.5);
        // Some near-degenerate (sphere-like) capsules too.
        let len = if self.next() < 0.05 { self.range(0.0, 1e-9) } else { self.range(0.0, 0.6) };
        Capsule::new(a, a + self.unit() * len, self.range(0.005, 0.1))
    }
}

fn parry_capsule(c: &Capsule) -> ps::Capsule {
    ps::Capsule::new(c.a, c.b, c.radius_m)
}

/// Worst disagreements of one shape-pair type.
#[derive(Debug, Default)]
struct Report {
    separated: usize,
    penetrating: usize,
    /// Largest |ours − parry| where the capsule's core is clear of the other shape.
    max_distance_error: f64,
    /// Largest distance between our closest core points and parry's (core clear of the other
    /// shape).
    max_point_error: f64,
    /// Core inside the other shape: how much shallower our depth is than parry's MTD.
    max_depth_shortfall: f64,
    /// parry's own capsule query (GJK on the rounded shape) against ours, for the record.
    max_parry_capsule_gjk_error: f64,
    /// Capsule–box, core inside: |ours − the deepest core point's depth and the radius|.
    max_depth_error: f64,
    core_inside: usize,
}

/// Parry's answers for one pair.
struct Oracle {
    /// Distance from the capsule's core segment to the other shape (for a capsule, to its
    /// core), by parry: closed form or GJK on polytopes, both exact up to rounding.
    core_distance: f64,
    /// Radii to subtract from `core_distance` for the surface distance.
    radii: f64,
    /// parry's closest points of the core and the other shape (its core, for a capsule).
    core_points: Option<(DVec3, DVec3)>,
    /// parry's distance and contact of the full (rounded) shapes.
    distance: f64,
    contact: Option<query::Contact>,
}

/// Checks one pair: our points are on (or, penetrating, within) the shapes and consistent
/// with our distance; where the core is clear of the other shape the distance is the core
/// distance minus the radii (exact for convex shapes, penetrating or not); where the core
/// enters it, ours is a penetration no deeper than parry's minimum translation distance (and
/// equal to it when `exact_depth`).
fn check(
    report: &mut Report,
    ours: &Separation,
    capsule: &Capsule,
    oracle: Oracle,
    on_other_surface: impl Fn(DVec3) -> f64,
    exact_depth: bool,
) {
    let Oracle { core_distance, radii, core_points, distance, contact } = oracle;
    let why = || format!("{capsule:?}: ours {ours:?}, parry core {core_distance}, {contact:?}");
    assert!((ours.normal.length() - 1.0).abs() < 1e-9, "{}", why());
    assert!((ours.on_capsule - (ours.on_other + ours.normal * ours.distance_m)).length() < 1e-9, "{}", why());
    let (_, core) =
        flinch::proximity::distance::closest_point_on_segment(ours.on_capsule, capsule.a, capsule.b);
    let from_core = (ours.on_capsule - core).length();
    assert!(from_core <= capsule.radius_m + 1e-9, "body point outside the capsule: {}", why());
    assert!(on_other_surface(ours.on_other) < 1e-9, "hazard point off its surface: {}", why());
    if distance > 0.0 {
        report.separated += 1;
        assert!((from_core - capsule.radius_m).abs() < 1e-9, "body point off the capsule surface: {}", why());
        report.max_parry_capsule_gjk_error =
            report.max_parry_capsule_gjk_error.max((ours.distance_m - distance).abs());
    } else {
        report.penetrating += 1;
    }
    if core_distance > 0.0 {
        let e = (ours.distance_m - (core_distance - radii)).abs();
        report.max_distance_error = report.max_distance_error.max(e);
        assert!(e <= TOL, "distance off by {e:.3e}: {}", why());
        let (p1, p2) = core_points.expect("parry finds the closest points within its margin");
        let ours_core = ours.on_capsule + ours.normal * capsule.radius_m;
        let ours_other = ours.on_other - ours.normal * (radii - capsule.radius_m);
        let pe = (p1 - ours_core).length().max((p2 - ours_other).length());
        report.max_point_error = report.max_point_error.max(pe);
    } else {
        assert!(ours.distance_m <= TOL, "parry sees overlap: {}", why());
        let c = contact.expect("parry reports overlapping shapes' contact");
        let shortfall = ours.distance_m - c.dist;
        assert!(shortfall >= -TOL, "deeper than parry's MTD: {}", why());
        report.max_depth_shortfall = report.max_depth_shortfall.max(shortfall);
        if exact_depth {
            assert!(shortfall <= TOL, "depth off by {shortfall:.3e}: {}", why());
        }
    }
}

fn run_pairs(name: &str, seed: u64, mut pair: impl FnMut(&mut Rng, &mut Report)) -> Report {
    let mut rng = Rng(seed);
    let mut report = Report::default();
    for _ in 0..PAIRS {
        pair(&mut rng, &mut report);
    }
    eprintln!("{name}: {report:?}");
    assert!(report.separated > PAIRS / 5 && report.penetrating > PAIRS / 50, "{name}: {report:?}");
    // Closest points agree with parry's wherever they are unique (random pairs almost always).
    assert!(report.max_point_error < 1e-6, "{name}: {report:?}");
    report
}

/// Parry's distance and contact for the full shapes, and its distance for the core segment.
fn oracle(
    capsule: &Capsule,
    other: &dyn ps::Shape,
    other_pose: &PPose,
    other_core: Option<&dyn ps::Shape>,
    radii: f64,
) -> Oracle {
    let id = PPose::identity();
    let full = parry_capsule(capsule);
    let segment = ps::Segment::new(capsule.a, capsule.b);
    let other_core = other_core.unwrap_or(other);
    let core_distance = query::distance(&id, &segment, other_pose, other_core).unwrap().distance;
    let core_points = match query::closest_points(&id, &segment, other_pose, other_core, 10.0) {
        Ok(query::ClosestPoints::WithinMargin(p1, p2)) => Some((p1, p2)),
        _ => None,
    };
    Oracle {
        core_distance,
        radii,
        core_points,
        distance: query::distance(&id, &full, other_pose, other).unwrap().distance,
        contact: query::contact(&id, &full, other_pose, other, 10.0).unwrap(),
    }
}

#[test]
fn capsule_sphere_agrees_with_parry() {
    run_pairs("capsule–sphere", 1, |rng, report| {
        let c = rng.capsule();
        let s = Sphere { center: rng.point(0.5), radius_m: rng.range(0.01, 0.3) };
        let ours = distance_capsule_sphere(&c, &s);
        let ball = ps::Ball::new(s.radius_m);
        let o = oracle(&c, &ball, &PPose::from_translation(s.center), None, c.radius_m);
        check(report, &ours, &c, o, |p| ((p - s.center).length() - s.radius_m).abs(), true);
    });
}

#[test]
fn capsule_capsule_agrees_with_parry() {
    run_pairs("capsule–capsule", 2, |rng, report| {
        let c = rng.capsule();
        let o = rng.capsule();
        let ours = distance_capsule_capsule(&c, &o);
        let core = ps::Segment::new(o.a, o.b);
        let id = PPose::identity();
        let or = oracle(&c, &parry_capsule(&o), &id, Some(&core), c.radius_m + o.radius_m);
        let surface = |x: DVec3| {
            let (_, q) = flinch::proximity::distance::closest_point_on_segment(x, o.a, o.b);
            ((x - q).length() - o.radius_m).abs()
        };
        check(report, &ours, &c, or, surface, true);
    });
}

#[test]
fn capsule_box_agrees_with_parry() {
    let report = run_pairs("capsule–box", 3, |rng, report| {
        let c = rng.capsule();
        let b = Obb {
            center: rng.point(0.5),
            rotation: rng.rotation(),
            half_extents_m: DVec3::new(rng.range(0.01, 0.3), rng.range(0.01, 0.3), rng.range(0.01, 0.3)),
        };
        let ours = distance_capsule_box(&c, &b);
        let cuboid = ps::Cuboid::new(b.half_extents_m);
        let o = oracle(&c, &cuboid, &PPose::from_parts(b.center, b.rotation), None, c.radius_m);
        let surface = |x: DVec3| {
            let l = (b.rotation.inverse() * (x - b.center)).abs() - b.half_extents_m;
            (l.max(DVec3::ZERO).length() + l.max_element().min(0.0)).abs()
        };
        let core_inside = o.core_distance <= 0.0;
        check(report, &ours, &c, o, surface, false);
        if core_inside {
            // Flinch's depth is its core's deepest point's below the box surface, plus the radius
            // (escaping through that point's nearest face), not parry's minimum translation: checked
            // exactly against the deepest point found here. A point's depth (parry's projection)
            // is concave along the core, so a ternary search finds its maximum.
            let pose = PPose::from_parts(b.center, b.rotation);
            let depth = |t: f64| {
                let p = c.a.lerp(c.b, t);
                let proj = parry3d_f64::query::PointQuery::project_point(&cuboid, &pose, p, false);
                if proj.is_inside { (p - proj.point).length() } else { -(p - proj.point).length() }
            };
            let (mut lo, mut hi) = (0.0, 1.0);
            for _ in 0..200 {
                let (m1, m2) = (lo + (hi - lo) / 3.0, hi - (hi - lo) / 3.0);
                if depth(m1) < depth(m2) {
                    lo = m1;
                } else {
                    hi = m2;
                }
            }
            let deepest = depth(0.0).max(depth(1.0)).max(depth((lo + hi) / 2.0));
            let e = (ours.distance_m + deepest + c.radius_m).abs();
            assert!(
                e <= 1e-9,
                "depth off by {e:.3e}: ours {}, deepest core point {deepest}",
                ours.distance_m
            );
            report.max_depth_error = report.max_depth_error.max(e);
            report.core_inside += 1;
        }
    });
    assert!(report.core_inside > PAIRS / 100, "{report:?}");
}

#[test]
fn capsule_triangle_agrees_with_parry() {
    run_pairs("capsule–triangle", 4, |rng, report| {
        let c = rng.capsule();
        let t = Triangle::new(rng.point(0.5), rng.point(0.5), rng.point(0.5));
        let ours = distance_capsule_triangle(&c, &t);
        let [a, b, v] = t.vertices;
        let o = oracle(&c, &ps::Triangle::new(a, b, v), &PPose::identity(), None, c.radius_m);
        let surface = |x: DVec3| {
            let (q, _) = flinch::proximity::distance::closest_point_on_triangle(x, &t);
            (x - q).length()
        };
        // Our depth is the radius minus the core's distance; parry's is the full MTD, which
        // differs only when the core pierces the triangle.
        let pierced = ours.distance_m <= -c.radius_m + 1e-12;
        check(report, &ours, &c, o, surface, !pierced);
    });
}

/// Inside the solid torus, exactly (not the mesh's facets).
fn inside_torus(p: DVec3, major: f64, minor: f64) -> f64 {
    let ring = (p.x * p.x + p.z * p.z).sqrt() - major;
    (ring * ring + p.y * p.y).sqrt() - minor
}

#[test]
fn capsule_mesh_agrees_with_parry_outside_and_knows_inside() {
    let (major, minor) = (0.3, 0.1);
    let mesh = torus(DVec3::ZERO, major, minor, 40, 20);
    let outward = mesh.triangle_indices().iter().enumerate().all(|(i, _)| {
        let c = mesh.triangle(i as u32).center();
        let ring = DVec3::new(c.x, 0.0, c.z).normalize() * major;
        mesh.face_normal(i as u32).dot(c - ring) > 0.0
    });
    assert!(outward, "the test torus is wound outward");
    let trimesh = ps::TriMesh::new(mesh.vertices().to_vec(), mesh.triangle_indices().to_vec()).unwrap();
    let shape = HazardShape::Mesh(Arc::new(mesh));
    let mut rng = Rng(5);
    let (mut outside, mut inside, mut max_error) = (0, 0, 0.0f64);
    for _ in 0..2_000 {
        let c = rng.capsule();
        let (ours, tri) = flinch::proximity::distance_to_hazard(&c, &shape, DVec3::ZERO);
        let tri = tri.expect("mesh contacts carry a triangle");
        let p = PPose::identity();
        let core = ps::Segment::new(c.a, c.b);
        let d = query::distance(&p, &core, &p, &trimesh).unwrap().distance - c.radius_m;
        assert!((ours.on_capsule - (ours.on_other + ours.normal * ours.distance_m)).length() < 1e-9);
        if ours.distance_m > 0.0 {
            outside += 1;
            let e = (ours.distance_m - d).abs();
            max_error = max_error.max(e);
            assert!(e <= TOL, "{c:?}: ours {ours:?}, parry {d}, triangle {tri:?}");
        } else {
            inside += 1;
            // Penetrating: the capsule reaches into the solid (some core end or the closest
            // point lies inside the torus, allowing for the facets' chordal error).
            let deepest = [c.a, c.b, ours.on_capsule + ours.normal * c.radius_m]
                .into_iter()
                .map(|x| inside_torus(x, major, minor))
                .fold(f64::INFINITY, f64::min);
            assert!(deepest < c.radius_m + 0.01, "{c:?}: {ours:?}, deepest {deepest}");
            if d > 0.0 {
                // Clear of the surface but penetrating: wholly inside.
                assert!(inside_torus(c.a, major, minor) < 0.01, "{c:?}: {ours:?}");
            }
        }
    }
    eprintln!("capsule–mesh: {outside} outside (max error {max_error:.3e}), {inside} inside");
    assert!(outside > 500 && inside > 50);
}

#[test]
fn the_update_allocates_nothing_after_warm_up() {
    let config = PuppetFile::default_puppet(None).unwrap().puppet;
    let hazards = scene(&config);
    assert_eq!(config.servos.len(), 23);
    for settings in
        [ProximitySettings::default(), ProximitySettings { near_band_m: 0.1, sense_range_m: f64::INFINITY }]
    {
        let mut model = ProximityModel::new(&config, hazards.clone(), settings).unwrap();
        // A surface mesh on the right hand, which the walk swings near the coil.
        let wrist = config.body.rest_center(flinch::skeleton::Joint::RRadiocarpal);
        let hand = torus(wrist + DVec3::new(0.0, -0.08, 0.0), 0.03, 0.015, 12, 8);
        model.set_segment_mesh(flinch::skeleton::Segment::RHand, &hand).unwrap();
        let frames: Vec<Frames> = (0..12).map(|k| walk_frames(&config, k as f64 * 0.1)).collect();
        model.update(&frames[0], 0.0);
        let (mut seen, mut body_triangles) = (0, 0);
        let n = crate::alloc_count::allocations_during(|| {
            for (k, f) in frames.iter().enumerate() {
                model.update(f, k as f64 * 0.1);
                seen += model.contacts().len();
                body_triangles += model.contacts().iter().filter(|c| c.body_triangle.is_some()).count();
                let _ = model.body().limb_clearance(flinch::skeleton::Limb::LArm);
            }
        });
        assert_eq!(n, 0, "allocations in {} updates", frames.len());
        assert!(seen > 0, "the walk brings the body near the hazards");
        assert!(body_triangles > 0, "the hand's mesh was searched");
        if settings.sense_range_m.is_infinite() {
            assert!(model.min_distance().is_some());
        }
    }
}

/// Tick to tick at 1 kHz, through the walk's swing of the right hand into the coil, the update
/// (each mesh search starting from the last tick's nearest triangle) finds what measuring every
/// pair from scratch finds: the same contacts at the same distances, the same closest pair; and
/// parry agrees on the mesh contacts' distances.
#[test]
fn coherent_updates_find_what_every_pair_measured_from_scratch_finds() {
    let config = PuppetFile::default_puppet(None).unwrap().puppet;
    let hazards = scene(&config);
    let parry: Vec<Option<ps::TriMesh>> = hazards
        .iter()
        .map(|h| match &h.shape {
            HazardShape::Mesh(m) => {
                Some(ps::TriMesh::new(m.vertices().to_vec(), m.triangle_indices().to_vec()).unwrap())
            }
            _ => None,
        })
        .collect();
    let near = ProximitySettings::default();
    let (mut mesh_contacts, mut parry_checked, mut mins) = (0, 0, 0);
    for settings in [near, ProximitySettings { sense_range_m: f64::INFINITY, ..near }] {
        let mut model = ProximityModel::new(&config, hazards.clone(), settings).unwrap();
        // 0.25 s at 1 kHz, and every tenth tick of the rest of the walk's period.
        let times = (0..250).map(|k| 0.2 + f64::from(k) * 0.001).chain((0..110).map(|k| f64::from(k) * 0.01));
        for t in times {
            let frames = walk_frames(&config, t);
            model.update(&frames, t);
            let mut expected = Vec::new();
            let mut min: Option<(f64, usize)> = None;
            for (si, segment) in flinch::skeleton::Segment::ALL.into_iter().enumerate() {
                let capsule = *model.body().capsule(segment);
                for (hi, h) in hazards.iter().enumerate() {
                    let offset = h.offset_at(t);
                    let (sep, tri) = flinch::proximity::distance_to_hazard(&capsule, &h.shape, offset);
                    if sep.distance_m <= settings.sense_range_m && min.is_none_or(|(d, _)| sep.distance_m < d)
                    {
                        min = Some((sep.distance_m, si));
                    }
                    if sep.distance_m <= h.margin_m + settings.near_band_m {
                        expected.push((segment, hi, sep.distance_m, tri.map(|t| t.index)));
                        if let Some(trimesh) = &parry[hi]
                            && sep.distance_m > 0.0
                        {
                            let pose = PPose::from_translation(offset);
                            let core = ps::Segment::new(capsule.a, capsule.b);
                            let d =
                                query::distance(&PPose::identity(), &core, &pose, trimesh).unwrap().distance
                                    - capsule.radius_m;
                            assert!(
                                (d - sep.distance_m).abs() <= TOL,
                                "t {t}: {segment}: ours {sep:?}, parry {d}"
                            );
                            parry_checked += 1;
                        }
                    }
                }
            }
            let got: Vec<_> = model
                .contacts()
                .iter()
                .map(|c| (c.segment, c.hazard.0 as usize, c.distance_m, c.triangle.map(|t| t.index)))
                .collect();
            assert_eq!(got.len(), expected.len(), "t {t}: {got:?} against {expected:?}");
            for (g, e) in got.iter().zip(&expected) {
                assert!(
                    (g.0, g.1, g.3) == (e.0, e.1, e.3) && (g.2 - e.2).abs() <= 1e-9,
                    "t {t}: {g:?} against {e:?}"
                );
            }
            mesh_contacts += got.iter().filter(|c| c.3.is_some()).count();
            match (model.min_distance(), min) {
                (None, None) => {}
                (Some(m), Some((d, si))) => {
                    assert!((m.distance_m - d).abs() <= 1e-9, "t {t}: {m:?} against {d} ({si})");
                    mins += 1;
                }
                (m, e) => panic!("t {t}: closest pair {m:?} against {e:?}"),
            }
        }
    }
    assert!(
        mesh_contacts > 100 && parry_checked > 100 && mins > 300,
        "{mesh_contacts} {parry_checked} {mins}"
    );
}

/// A one-servo puppet on the Jin model with its segment geometry as segment meshes.
fn jin_with_segment_geometry() -> Puppet {
    let jin = crate::support::data_file("hanim/KoreanCharacter01Jin.x3d");
    let text = format!(
        "name = \"jin\"\n[skeleton]\nsource = {:?}\n[body]\nsegment_geometry = \"model\"\n\
         [[servo]]\nid = 1\nmodel = \"XM430-W350\"\njoint = \"l_elbow\"\naxis = [-1, 0, 0]\nmin_deg = 0\nmax_deg = 150\n",
        jin.to_str().unwrap()
    );
    PuppetFile::parse(&text, std::path::Path::new("jin.toml"), std::path::Path::new("."), None)
        .unwrap()
        .puppet
}

#[test]
fn model_segment_geometry_gives_every_segment_a_mesh_near_its_capsule() {
    use flinch::proximity::BodyVolumes;
    use flinch::skeleton::Segment;
    let config = jin_with_segment_geometry();
    let volumes = BodyVolumes::from_puppet_with_meshes(&config).unwrap();
    let skeleton_segments = &config.skeleton.segments;
    for seg in Segment::ALL {
        let mesh = volumes.segment_mesh(seg).unwrap_or_else(|| panic!("{seg} has no mesh"));
        let source = skeleton_segments.iter().find(|s| config.skeleton.loa1_segment(s) == Some(seg)).unwrap();
        assert_eq!(mesh.vertices().len(), source.vertices.len(), "{seg}");
        assert!(
            mesh.len() <= source.triangles.len() && mesh.len() * 10 >= source.triangles.len() * 9,
            "{seg}"
        );
        // The mesh is stored in the joint's frame, like the capsule: each vertex plus the joint's
        // rest centre is the model's vertex in the humanoid frame at rest, exactly.
        let o = config.body.rest_center(seg.joint());
        let vertices = mesh.vertices();
        assert_eq!(vertices.len(), source.vertices.len());
        for (i, (&v, &w)) in vertices.iter().zip(&source.vertices).enumerate() {
            assert!(
                (v + o - w).length() < 1e-12,
                "{seg}: vertex {i} at {} in the joint frame, {w} at rest",
                v
            );
        }
        // And the model's geometry is where the capsule is: the capsule core's midpoint lies
        // within one radius of the mesh's bounding box. With the humanoid's scale or the
        // segments' Transforms ignored, the mesh would be metres away or of another size.
        let k = volumes.local_capsule(seg);
        let (lo, hi) = vertices
            .iter()
            .fold((DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        let mid = (k.a + k.b) / 2.0;
        let gap = (lo - mid).max(mid - hi).max_element();
        assert!(
            gap <= k.radius_m,
            "{seg}: the capsule's middle is {gap:.4} m outside the mesh's box (radius {:.4} m)",
            k.radius_m
        );
    }
    // Through the proximity model: a hot sphere beside the left forearm's mesh is a contact
    // whose body triangle is one of the forearm's, near the hazard.
    let mut model = ProximityModel::new(&config, Vec::new(), ProximitySettings::default()).unwrap();
    assert!(model.volumes().segment_mesh(Segment::Skull).is_some());
    let elbow = config.body.rest_center(flinch::skeleton::Joint::LElbow);
    let wrist = config.body.rest_center(flinch::skeleton::Joint::LRadiocarpal);
    let beside = (elbow + wrist) / 2.0 + DVec3::new(0.07, 0.0, 0.0);
    let hazard = Hazard::new(
        "iron",
        HazardKind::Heat,
        1.0,
        0.02,
        HazardShape::Sphere(Sphere { center: beside, radius_m: 0.02 }),
    );
    model.add_hazard(hazard).unwrap();
    let frames = config.body.frames(&Pose::rest());
    model.update(&frames, 0.0);
    let c = model.contacts().iter().find(|c| c.segment == Segment::LForearm).expect("the forearm is near");
    let body = c.body_triangle.expect("the forearm has a mesh");
    let gap = |i: u32| {
        let t = model.volumes().segment_triangle(Segment::LForearm, i, &frames).unwrap();
        (flinch::proximity::distance::closest_point_on_triangle(c.hazard_point, &t).0 - c.hazard_point)
            .length()
    };
    let mesh = model.volumes().segment_mesh(Segment::LForearm).unwrap();
    let nearest = (0..mesh.len() as u32).map(gap).fold(f64::INFINITY, f64::min);
    assert!(gap(body.index) - nearest < 1e-12, "the body triangle is one nearest the hazard point");
    assert!(nearest < 0.03, "the forearm's surface is {nearest} m from the hazard point");
    assert!(body.center.x > elbow.x.min(wrist.x), "the triangle faces the hazard: {}", body.center);
}
