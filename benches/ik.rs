//! flinch's analytic limb IK against `k`'s Jacobian solver (openrr/k, `JacobianIkSolver`) on the
//! same chains — each limb's root servos and middle servo, axes, offsets and limits from the
//! puppet — and the same random reachable targets (forward kinematics of random angles within
//! limits), at the same tolerance: a solve succeeds when forward kinematics of its angles puts the
//! wrist or ankle within 1 mm of the target with every angle within limits. Both start from the
//! rest pose for every target.
//!
//! `cargo bench --bench ik` (FLINCH_BENCH_TARGETS sets targets per chain, default 2000).
//! Prints a Markdown table; times are thread CPU time, the best of several rounds (the success counts are the
//! same every round: both solvers are deterministic).

use std::path::Path;

use glam::{DQuat, DVec3};
use k::InverseKinematicsSolver as _;
use k::nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};

use flinch::config::PuppetFile;
use flinch::ik::{Goal, LimbSolver};
use flinch::puppet::Puppet;
use flinch::skeleton::{Frames, Limb, Pose};

const TOLERANCE_M: f64 = 1e-3;
/// Timed rounds per solver setting; the best counts (k's times on a shared machine need many).
const ROUNDS: usize = 15;

/// This thread's CPU time, seconds: the machine may be shared, and time spent preempted is
/// neither solver's.
fn cpu_s() -> f64 {
    let mut t = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes the timespec it is given; CLOCK_THREAD_CPUTIME_ID exists on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut t) };
    assert_eq!(rc, 0, "clock_gettime(CLOCK_THREAD_CPUTIME_ID)");
    t.tv_sec as f64 + t.tv_nsec as f64 * 1e-9
}

struct Rng(u64);

impl Rng {
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        lo + (hi - lo) * ((self.0 >> 11) as f64 / (1u64 << 53) as f64)
    }
}

/// The limb's position chain: root servos, then the middle servo, then the end joint's centre.
struct Chain {
    /// Indices into `config.servos`.
    servos: Vec<usize>,
    limits: Vec<(f64, f64)>,
    axes: Vec<DVec3>,
    root: DVec3,
    d1: DVec3,
    d2: DVec3,
}

impl Chain {
    fn new(config: &Puppet, limb: Limb) -> Chain {
        let (root, middle, end) = limb.joints();
        let servos: Vec<usize> =
            [root, middle].iter().flat_map(|j| config.joint_servos[j.index()].as_slice().to_vec()).collect();
        let body = &config.body;
        Chain {
            limits: servos.iter().map(|&i| (config.servos[i].min_rad, config.servos[i].max_rad)).collect(),
            axes: servos.iter().map(|&i| config.servos[i].axis).collect(),
            servos,
            root: body.rest_center(root),
            d1: body.rest_center(middle) - body.rest_center(root),
            d2: body.rest_center(end) - body.rest_center(middle),
        }
    }

    /// The end joint's centre for the chain's angles (the rest pose elsewhere).
    fn fk(&self, angles: &[f64]) -> DVec3 {
        let n_root = angles.len() - 1;
        let q_root =
            (0..n_root).fold(DQuat::IDENTITY, |q, k| q * DQuat::from_axis_angle(self.axes[k], angles[k]));
        let q_mid = DQuat::from_axis_angle(self.axes[n_root], angles[n_root]);
        self.root + q_root * (self.d1 + q_mid * self.d2)
    }

    fn within_limits(&self, angles: &[f64]) -> bool {
        angles.iter().zip(&self.limits).all(|(a, (lo, hi))| *a >= lo - 1e-9 && *a <= hi + 1e-9)
    }

    /// The same chain in `k`: one rotational node per servo, the end a fixed node.
    fn to_k(&self) -> k::SerialChain<f64> {
        let n_root = self.servos.len() - 1;
        let v = |d: DVec3| Translation3::new(d.x, d.y, d.z);
        let nodes: Vec<k::Node<f64>> = (0..self.servos.len())
            .map(|i| {
                let offset = match i {
                    0 => self.root,
                    i if i == n_root => self.d1,
                    _ => DVec3::ZERO,
                };
                let a = self.axes[i];
                let (lo, hi) = self.limits[i];
                k::NodeBuilder::new()
                    .name(&format!("servo{i}"))
                    .translation(v(offset))
                    .joint_type(k::JointType::Rotational {
                        axis: Unit::new_normalize(Vector3::new(a.x, a.y, a.z)),
                    })
                    .limits(Some(k::joint::Range::new(lo, hi)))
                    .finalize()
                    .into()
            })
            .collect();
        let end: k::Node<f64> = k::NodeBuilder::new()
            .name("end")
            .translation(v(self.d2))
            .joint_type(k::JointType::Fixed)
            .finalize()
            .into();
        for pair in nodes.windows(2) {
            pair[1].set_parent(&pair[0]);
        }
        end.set_parent(nodes.last().expect("a chain has servos"));
        k::SerialChain::from_end(&end)
    }
}

struct Row {
    puppet: String,
    limb: Limb,
    dof: usize,
    ours_ns: f64,
    ours_ok: usize,
    k_runs: Vec<(usize, f64, usize)>,
    n: usize,
}

fn bench(config: &Puppet, limb: Limb, n: usize) -> Row {
    let chain = Chain::new(config, limb);
    let solver = LimbSolver::new(config, limb).expect("the puppet's limbs are solvable");
    let rest: Frames = config.body.frames(&Pose::rest());
    let mut rng = Rng(0x5EED ^ (limb as u64 + 1));
    let targets: Vec<DVec3> = (0..n)
        .map(|_| {
            let angles: Vec<f64> = chain.limits.iter().map(|&(lo, hi)| rng.range(lo, hi)).collect();
            chain.fk(&angles)
        })
        .collect();

    // flinch: one pass for the success count, then enough passes to time.
    let mut angles = vec![0.0; config.servos.len()];
    let mut ours_ok = 0;
    for t in &targets {
        angles.iter_mut().for_each(|a| *a = 0.0);
        solver.solve(&rest, &Goal::at(*t), &mut angles);
        let chain_angles: Vec<f64> = chain.servos.iter().map(|&i| angles[i]).collect();
        if (chain.fk(&chain_angles) - *t).length() <= TOLERANCE_M && chain.within_limits(&chain_angles) {
            ours_ok += 1;
        }
    }
    // Best of several rounds (the machine may be shared), interleaved with k's below.
    // Each solve starts from the rest pose: the limb's servos are reset, as k's chain is below
    // (the solver reads no others).
    let limb_servos: Vec<usize> = solver.servos().collect();
    let time_ours = |angles: &mut Vec<f64>| {
        let start = cpu_s();
        for t in &targets {
            for &i in &limb_servos {
                angles[i] = 0.0;
            }
            std::hint::black_box(solver.solve(&rest, std::hint::black_box(&Goal::at(*t)), angles));
        }
        (cpu_s() - start) * 1e9 / n as f64
    };
    let mut ours_ns = f64::INFINITY;

    // k: the default solver (1 mm, 0.005 rad, step 0.5, 10 tries), then 100 tries.
    let arm = chain.to_k();
    let zeros = vec![0.0; chain.servos.len()];
    let constraints =
        k::Constraints { rotation_x: false, rotation_y: false, rotation_z: false, ..Default::default() };
    let mut k_runs = Vec::new();
    for tries in [10, 100] {
        let ik = k::JacobianIkSolver::new(TOLERANCE_M, 0.005, 0.5, tries);
        let k_target =
            |t: &DVec3| Isometry3::from_parts(Translation3::new(t.x, t.y, t.z), UnitQuaternion::identity());
        // One pass for the success count (checked as flinch's are), then the timed rounds.
        let mut ok = 0;
        for t in &targets {
            arm.set_joint_positions(&zeros).expect("dof matches");
            let solved = ik.solve_with_constraints(&arm, &k_target(t), &constraints).is_ok();
            let p = arm.joint_positions();
            if solved && (chain.fk(&p) - *t).length() <= TOLERANCE_M && chain.within_limits(&p) {
                ok += 1;
            }
        }
        let mut best_ns = f64::INFINITY;
        for _ in 0..ROUNDS {
            for _ in 0..4 {
                ours_ns = ours_ns.min(time_ours(&mut angles));
            }
            let start = cpu_s();
            for t in &targets {
                arm.set_joint_positions(&zeros).expect("dof matches");
                std::hint::black_box(ik.solve_with_constraints(&arm, &k_target(t), &constraints).is_ok());
            }
            best_ns = best_ns.min((cpu_s() - start) * 1e9 / n as f64);
        }
        k_runs.push((tries, best_ns, ok));
    }
    Row { puppet: config.name.clone(), limb, dof: chain.servos.len(), ours_ns, ours_ok, k_runs, n }
}

fn main() {
    let n: usize = std::env::var("FLINCH_BENCH_TARGETS").ok().and_then(|v| v.parse().ok()).unwrap_or(2000);
    let op3 = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/robotis-op3.toml");
    let configs = [
        PuppetFile::default_puppet(None).expect("default puppet").puppet,
        PuppetFile::load(&op3, None).expect("OP3 puppet").puppet,
    ];
    // Check the k chain is the puppet's: same end point for random angles.
    for config in &configs {
        for limb in Limb::ALL {
            let chain = Chain::new(config, limb);
            let arm = chain.to_k();
            let mut rng = Rng(9);
            for _ in 0..100 {
                let a: Vec<f64> = chain.limits.iter().map(|&(lo, hi)| rng.range(lo, hi)).collect();
                arm.set_joint_positions(&a).expect("dof matches");
                let e = arm.end_transform().translation.vector;
                let ours = chain.fk(&a);
                assert!((DVec3::new(e.x, e.y, e.z) - ours).length() < 1e-12, "k chain differs");
                let mut angles = vec![0.0; config.servos.len()];
                for (&i, &x) in chain.servos.iter().zip(&a) {
                    angles[i] = x;
                }
                let mut pose = Pose::rest();
                flinch::puppet::mapping::pose_from_servo_angles(config, &angles, &mut pose);
                let end = config.body.frames(&pose).position(limb.joints().2);
                assert!((end - ours).length() < 1e-12, "bench chain differs from the body");
            }
        }
    }
    println!(
        "{n} random reachable targets per chain, tolerance {} mm, every solve from the rest pose\n",
        TOLERANCE_M * 1e3
    );
    println!(
        "| puppet | limb | servos | flinch µs/solve | flinch success | k (10 tries) µs/solve | k success | k (100 tries) µs/solve | k success | speed-up vs k (10) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for config in &configs {
        for limb in Limb::ALL {
            let r = bench(config, limb, n);
            let pct = |ok: usize| 100.0 * ok as f64 / r.n as f64;
            let (_, k10_ns, k10_ok) = r.k_runs[0];
            let (_, k100_ns, k100_ok) = r.k_runs[1];
            println!(
                "| {} | {} | {} | {:.3} | {:.1} % | {:.1} | {:.1} % | {:.1} | {:.1} % | {:.0}× |",
                r.puppet,
                r.limb,
                r.dof,
                r.ours_ns / 1e3,
                pct(r.ours_ok),
                k10_ns / 1e3,
                pct(k10_ok),
                k100_ns / 1e3,
                pct(k100_ok),
                k10_ns / r.ours_ns
            );
        }
    }
}
