//! A full-body proximity query: the default puppet's 18 segment capsules (at rest and in five
//! walk poses) against 8 hazards (2 spheres, 3 boxes, 2 capsules, a 5,000-triangle torus), by
//! flinch's `ProximityModel::update` and by parry3d-f64 doing the same 144 pairs (`distance`
//! per pair, and `contact` with the same trigger distance, its own BVH for the `TriMesh`).
//!
//! Also the same scene tick to tick: one walk period at 1 kHz and at 100 Hz, queried in order.
//!
//! `cargo bench --bench proximity` (FLINCH_BENCH_ROUNDS sets the rounds, default 300; parry's
//! `contact`, a hundred times slower, runs a tenth of them; each walk sequence a hundredth).

use std::hint::black_box;
use std::time::Instant;

use parry3d_f64::math::Pose as PPose;
use parry3d_f64::query;
use parry3d_f64::shape as ps;

#[path = "../tests/hazard_scene.rs"]
mod hazard_scene;

use hazard_scene::{scene, walk_frames};

use flinch::config::PuppetFile;
use flinch::proximity::{Hazard, HazardShape, ProximityModel, ProximitySettings};
use flinch::puppet::Puppet;
use flinch::skeleton::{Frames, Pose, Segment};

/// Rest and five walk poses, with the time each is queried at.
fn poses(config: &Puppet) -> Vec<(f64, Frames)> {
    let mut out = vec![(0.0, config.body.frames(&Pose::rest()))];
    out.extend((0..5).map(|k| 0.22 * k as f64).map(|t| (t, walk_frames(config, t))));
    out
}

/// A hazard as parry sees it at its offset for time `t`.
struct ParryHazard {
    shape: Box<dyn ps::Shape>,
    /// Pose at offset zero.
    pose: PPose,
    hazard: Hazard,
}

fn parry_hazards(hazards: &[Hazard]) -> Vec<ParryHazard> {
    hazards
        .iter()
        .map(|h| {
            let (shape, pose): (Box<dyn ps::Shape>, PPose) = match &h.shape {
                HazardShape::Sphere(s) => {
                    (Box::new(ps::Ball::new(s.radius_m)), PPose::from_translation(s.center))
                }
                HazardShape::Box(b) => {
                    (Box::new(ps::Cuboid::new(b.half_extents_m)), PPose::from_parts(b.center, b.rotation))
                }
                HazardShape::Capsule(c) => {
                    (Box::new(ps::Capsule::new(c.a, c.b, c.radius_m)), PPose::identity())
                }
                HazardShape::Mesh(m) => (
                    Box::new(
                        ps::TriMesh::new(m.vertices().to_vec(), m.triangle_indices().to_vec())
                            .expect("a valid mesh"),
                    ),
                    PPose::identity(),
                ),
            };
            ParryHazard { shape, pose, hazard: h.clone() }
        })
        .collect()
}

struct Stats {
    mean_us: f64,
    median_us: f64,
    p99_us: f64,
    max_us: f64,
}

fn stats(mut samples_ns: Vec<u64>) -> Stats {
    samples_ns.sort_unstable();
    let n = samples_ns.len();
    let mean = samples_ns.iter().sum::<u64>() as f64 / n as f64;
    Stats {
        mean_us: mean / 1e3,
        median_us: samples_ns[n / 2] as f64 / 1e3,
        p99_us: samples_ns[(n * 99 / 100).min(n - 1)] as f64 / 1e3,
        max_us: samples_ns[n - 1] as f64 / 1e3,
    }
}

fn time_each(rounds: usize, poses: &[(f64, Frames)], mut f: impl FnMut(f64, &Frames)) -> Stats {
    for (t, fr) in poses {
        f(*t, fr);
    }
    let mut samples = Vec::with_capacity(rounds * poses.len());
    for _ in 0..rounds {
        for (t, fr) in poses {
            let start = Instant::now();
            f(*t, fr);
            samples.push(start.elapsed().as_nanos() as u64);
        }
    }
    stats(samples)
}

fn main() {
    let rounds: usize = std::env::var("FLINCH_BENCH_ROUNDS").ok().and_then(|v| v.parse().ok()).unwrap_or(300);
    let config = PuppetFile::default_puppet(None).expect("the default puppet").puppet;
    let hazards = scene(&config);
    let poses = poses(&config);
    let triangles: usize = hazards
        .iter()
        .map(|h| match &h.shape {
            HazardShape::Mesh(m) => m.len(),
            _ => 0,
        })
        .sum();
    println!(
        "{} servos, {} segments × {} hazards ({} mesh triangles), {} poses, {} rounds",
        config.servos.len(),
        Segment::ALL.len(),
        hazards.len(),
        triangles,
        poses.len(),
        rounds
    );

    if std::env::var_os("FLINCH_BENCH_BREAKDOWN").is_some() {
        breakdown(&config, &hazards, &poses, rounds);
    }
    let volumes = flinch::proximity::BodyVolumes::from_puppet(&config);
    let near = ProximitySettings::default();
    let exact = ProximitySettings { sense_range_m: f64::INFINITY, ..near };
    let contacts_only = ProximitySettings { sense_range_m: 0.0, ..near };
    let mut contacts = 0;
    for (label, settings) in [
        ("near band 5 cm, sense range 0.5 m (default)", near),
        ("exact min distance, no range", exact),
        ("contacts only, sense range 0", contacts_only),
    ] {
        let mut model = ProximityModel::new(&config, hazards.clone(), settings).expect("the model");
        let s = time_each(rounds, &poses, |t, f| {
            model.update(f, t);
            black_box(model.contacts());
        });
        contacts = 0;
        for (t, f) in &poses {
            model.update(f, *t);
            contacts += model.contacts().len();
        }
        println!(
            "flinch update ({label}): mean {:.2} µs, median {:.2} µs, p99 {:.2} µs per full-body query; {} contacts over the poses",
            s.mean_us, s.median_us, s.p99_us, contacts
        );
    }

    // Tick to tick: one walk period sampled at 1 kHz (and at 100 Hz), in order, so each query
    // starts from the last one's nearest triangles; "fresh" forgets them before each query.
    let sequence_rounds = rounds.div_ceil(100).max(1);
    for (step_ms, count) in [(1, 1100), (10, 110)] {
        let seq: Vec<(f64, Frames)> = (0..count)
            .map(|k| f64::from(k * step_ms) / 1000.0)
            .map(|t| (t, walk_frames(&config, t)))
            .collect();
        for (label, settings) in [("default", near), ("exact min distance", exact)] {
            for fresh in [false, true] {
                let mut model = ProximityModel::new(&config, hazards.clone(), settings).expect("the model");
                let s = time_each(sequence_rounds, &seq, |t, f| {
                    if fresh {
                        model.reset_coherence();
                    }
                    model.update(f, t);
                    black_box(model.contacts());
                });
                println!(
                    "flinch update ({label}), consecutive {step_ms} ms walk poses{}: mean {:.2} µs, median {:.2} µs, p99 {:.2} µs, max {:.2} µs ({} queries)",
                    if fresh { ", searched fresh" } else { "" },
                    s.mean_us,
                    s.median_us,
                    s.p99_us,
                    s.max_us,
                    seq.len() * sequence_rounds
                );
            }
        }
    }

    let parry = parry_hazards(&hazards);
    let capsules = |f: &Frames| {
        let posed = volumes.pose(f);
        Segment::ALL.map(|s| {
            let c = posed.capsule(s);
            ps::Capsule::new(c.a, c.b, c.radius_m)
        })
    };
    let id = PPose::identity();
    let s = time_each(rounds, &poses, |t, f| {
        let caps = capsules(f);
        let mut min = f64::INFINITY;
        for h in &parry {
            let pose = PPose::from_parts(h.pose.translation + h.hazard.offset_at(t), h.pose.rotation);
            for c in &caps {
                let d = query::distance(&id, c, &pose, h.shape.as_ref()).expect("supported").distance;
                min = min.min(d);
            }
        }
        black_box(min);
    });
    println!(
        "parry3d-f64 distance, all 144 pairs: mean {:.2} µs, median {:.2} µs, p99 {:.2} µs",
        s.mean_us, s.median_us, s.p99_us
    );
    let mut parry_contacts = 0;
    let count = |t: f64, f: &Frames| {
        let caps = capsules(f);
        let mut n = 0;
        for h in &parry {
            let pose = PPose::from_parts(h.pose.translation + h.hazard.offset_at(t), h.pose.rotation);
            let prediction = h.hazard.margin_m + near.near_band_m;
            for c in &caps {
                if query::contact(&id, c, &pose, h.shape.as_ref(), prediction).expect("supported").is_some() {
                    n += 1;
                }
            }
        }
        n
    };
    for (t, f) in &poses {
        parry_contacts += count(*t, f);
    }
    let s = time_each(rounds.div_ceil(10), &poses, |t, f| {
        black_box(count(t, f));
    });
    println!(
        "parry3d-f64 contact within margin + 5 cm, all 144 pairs: mean {:.2} µs, median {:.2} µs, p99 {:.2} µs; {} contacts over the poses (flinch: {})",
        s.mean_us, s.median_us, s.p99_us, parry_contacts, contacts
    );
}

/// Time per hazard of the one-off narrow phase (`FLINCH_BENCH_BREAKDOWN=1`).
fn breakdown(config: &Puppet, hazards: &[Hazard], poses: &[(f64, Frames)], rounds: usize) {
    let volumes = flinch::proximity::BodyVolumes::from_puppet(config);
    for h in hazards {
        let start = Instant::now();
        for _ in 0..rounds {
            for (t, f) in poses {
                let posed = volumes.pose(f);
                for s in Segment::ALL {
                    black_box(flinch::proximity::distance_to_hazard(
                        posed.capsule(s),
                        &h.shape,
                        h.offset_at(*t),
                    ));
                }
            }
        }
        println!(
            "  {}: {:.2} µs per 18 segments",
            h.name,
            start.elapsed().as_secs_f64() * 1e6 / (rounds * poses.len()) as f64
        );
    }
}
