//! The reflex layer driven directly, tick by tick: perfect servos (each tick senses the pose last
//! commanded), the main motion at rest (every target 0), balls placed beside the limbs of the
//! default puppet.

use glam::DVec3;

use super::*;
use crate::behavior::path::PoseCheck;
use crate::proximity::distance::{Capsule, Sphere};
use crate::proximity::{Hazard, HazardKind, HazardMotion, HazardShape, PathPoint, ProximitySettings};
use crate::puppet::mapping::pose_from_servo_angles;
use crate::skeleton::{Frames, Pose};

const DT: f64 = 0.01;
const BALL_R: f64 = 0.05;
const MARGIN: f64 = 0.02;

struct Sim {
    config: Puppet,
    layer: ReflexLayer,
    proximity: ProximityModel,
    commanded: Vec<f64>,
    targets: Vec<f64>,
    pose: Pose,
    frames: Frames,
    t: f64,
    starts: Vec<(f64, ReflexStart)>,
}

impl Sim {
    fn new(settings: ReflexSettings, hazards: Vec<Hazard>) -> Sim {
        let config = crate::config::test_puppet(None);
        let layer = ReflexLayer::new(&config, settings);
        let proximity = ProximityModel::new(&config, hazards, ProximitySettings::default()).unwrap();
        let n = config.servos.len();
        Sim {
            layer,
            proximity,
            commanded: vec![0.0; n],
            targets: vec![0.0; n],
            pose: Pose::rest(),
            frames: config.body.frames(&Pose::rest()),
            config,
            t: 0.0,
            starts: Vec::new(),
        }
    }

    /// One tick: sense the commanded pose, the rest motion's targets, the reflexes over them;
    /// the servos then reach the targets.
    fn step(&mut self) {
        self.sense();
        self.targets.fill(0.0);
        let input = ReflexInput {
            now_s: self.t,
            config: &self.config,
            proximity: &mut self.proximity,
            commanded: &self.commanded,
            targets: &mut self.targets,
            speed_scale: 1.0,
            root_translation: DVec3::ZERO,
        };
        let (now, starts) = (self.t, &mut self.starts);
        self.layer.update(input, DT, |s| starts.push((now, s)));
        self.commanded.copy_from_slice(&self.targets);
        self.t += DT;
    }

    /// The frames and contacts of the commanded pose.
    fn sense(&mut self) {
        pose_from_servo_angles(&self.config, &self.commanded, &mut self.pose);
        self.config.body.fk(&self.pose, &mut self.frames);
        self.proximity.update(&self.frames, self.t);
    }

    fn phase(&self, limb: Limb) -> Phase {
        self.layer.limbs.iter().find(|l| l.limb == limb).unwrap().phase
    }

    fn servos(&self, limb: Limb) -> LimbServos {
        self.layer.limbs.iter().find(|l| l.limb == limb).unwrap().servos
    }

    fn capsule(&self, segment: Segment) -> Capsule {
        *self.proximity.volumes().pose(&self.frames).capsule(segment)
    }

    /// Steps until `limb` is holding its withdrawn pose (at most `max_s`).
    fn run_until_holding(&mut self, limb: Limb, max_s: f64) {
        while !matches!(self.phase(limb), Phase::Holding { .. }) {
            assert!(self.t < max_s, "{limb} not holding by {max_s} s: {:?}", self.phase(limb));
            self.step();
        }
    }
}

fn settings() -> ReflexSettings {
    ReflexSettings::defaults(1.0)
}

/// A ball whose surface is `gap` from `segment`'s surface in the rest pose, off the middle of its
/// axis toward `side` (made perpendicular to the axis). Returns it with the contact normal it
/// should give (ball → body).
fn ball_by(name: &str, segment: Segment, side: DVec3, gap: f64, danger: f64) -> (Hazard, DVec3) {
    let config = crate::config::test_puppet(None);
    let c = *BodyVolumes::from_puppet(&config).pose(&config.body.frames(&Pose::rest())).capsule(segment);
    let axis = (c.b - c.a).normalize();
    let out = (side - axis * side.dot(axis)).normalize();
    let center = (c.a + c.b) * 0.5 + out * (c.radius_m + gap + BALL_R);
    let shape = HazardShape::Sphere(Sphere { center, radius_m: BALL_R });
    (Hazard::new(name, HazardKind::Sharp, danger, MARGIN, shape), -out)
}

/// Surface distance from a capsule to a ball, computed here (closest point on the core segment).
fn capsule_ball(c: &Capsule, center: DVec3, r: f64) -> f64 {
    let ab = c.b - c.a;
    let u = ((center - c.a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0);
    (center - (c.a + ab * u)).length() - c.radius_m - r
}

fn ball_center(h: &Hazard) -> DVec3 {
    match &h.shape {
        HazardShape::Sphere(s) => s.center,
        _ => unreachable!(),
    }
}

/// The largest per-tick change of each servo over a run, as a fraction of its velocity limit.
fn speed_fractions(config: &Puppet, history: &[Vec<f64>]) -> Vec<f64> {
    let mut out = vec![0.0f64; config.servos.len()];
    for w in history.windows(2) {
        for (i, s) in config.servos.iter().enumerate() {
            out[i] = out[i].max((w[1][i] - w[0][i]).abs() / (s.velocity_limit_rad_s * DT));
        }
    }
    out
}

fn limb_indices(sim: &Sim, limb: Limb) -> Vec<usize> {
    let s = sim.servos(limb);
    s.index[..s.n].to_vec()
}

// ---- which limb, which joint, which direction, how far ----

/// A ball behind the left forearm: the left arm alone withdraws, at once (no latency), its wrist
/// moved by the escape, which lies along the contact normal; the forearm ends the escape
/// distance × danger from the ball.
#[test]
fn a_forearm_contact_withdraws_that_arm_along_the_normal() {
    let danger = 0.8;
    let (ball, normal) = ball_by("ball", Segment::LForearm, DVec3::NEG_Z, 0.01, danger);
    let center = ball_center(&ball);
    let mut sim = Sim::new(settings(), vec![ball]);
    assert_eq!(sim.layer.limbs[0].limb, Limb::LArm);
    let wrist0 = sim.frames.position(Joint::LRadiocarpal);
    sim.step();
    assert_eq!(sim.starts.len(), 1);
    assert_eq!(sim.starts[0], (0.0, ReflexStart { limb: Limb::LArm, hazard: HazardId(0) }));
    for limb in Limb::ALL {
        assert_eq!(sim.layer.is_busy(limb), limb == Limb::LArm, "{limb}");
    }
    let r = sim.layer.records()[0];
    assert_eq!((r.limb, r.segment, r.effector), (Limb::LArm, Segment::LForearm, Joint::LRadiocarpal));
    assert_eq!(r.latency_ms, 0.0);
    assert!((r.normal - normal).length() < 1e-9, "normal {} wanted {normal}", r.normal);
    assert!((r.min_distance_m - 0.01).abs() < 1e-9);
    assert!((r.contact_point - (r.hazard_point + r.normal * 0.01)).length() < 1e-9);
    // The summary's entry: names, and null for what is not measured yet.
    let e = r.entry("ball");
    assert_eq!(
        (e.limb.as_str(), e.segment.as_str(), e.effector.as_str()),
        ("l_arm", "l_forearm", "l_radiocarpal")
    );
    assert_eq!((e.hazard.as_str(), e.duration_ms, e.clearance_m), ("ball", None, None));
    assert_eq!(e.min_distance_m, Some(r.min_distance_m));

    // The escape: along the normal, at least the wanted distance plus the way back to the margin
    // (the touching point lies between the shoulder and the wrist, so the wrist goes farther).
    let wanted = 0.15 * danger;
    assert!(r.escape.normalize().dot(normal) > 1.0 - 1e-12, "escape {} normal {normal}", r.escape);
    assert!(r.escape.length() >= wanted + MARGIN - 0.01, "escape {}", r.escape.length());

    let arm = limb_indices(&sim, Limb::LArm);
    let mut history = vec![vec![0.0; sim.commanded.len()], sim.commanded.clone()];
    while !matches!(sim.phase(Limb::LArm), Phase::Holding { .. }) {
        sim.step();
        history.push(sim.commanded.clone());
        assert!(sim.t < 1.0);
    }
    sim.sense();
    // The wrist went where the escape says, pulled onto the arm's reach (the arm hangs straight at
    // rest, so a wrist moved forward would be out of reach), and nothing but the arm moved.
    let shoulder = sim.frames.position(Joint::LShoulder);
    let reach = sim.layer.limbs[0].solver.reach_m();
    let goal = wrist0 + r.escape - shoulder;
    let expected = shoulder + goal.normalize() * goal.length().min(reach);
    let wrist = sim.frames.position(Joint::LRadiocarpal);
    assert!((wrist - expected).length() < 1e-3, "wrist at {wrist}, expected {expected}");
    for h in &history {
        for (i, a) in h.iter().enumerate() {
            assert!(arm.contains(&i) || *a == 0.0, "servo {i} moved to {a}");
        }
    }
    // At most the speed fraction of any velocity limit, and the fastest servo at about it (a tick
    // spanning two waypoints whose fastest servos differ sees a little less).
    let fastest = speed_fractions(&sim.config, &history).into_iter().fold(0.0, f64::max);
    assert!(fastest <= 0.95 + 1e-9 && fastest > 0.8, "fastest servo at {fastest} of its limit");

    // Through the hold: the clearance measured at its end is the forearm's from the ball.
    let hold_end = sim.t + 0.5;
    while sim.t < hold_end + DT {
        sim.step();
    }
    let r = sim.layer.records()[0];
    assert!(!r.shortened);
    let measured = capsule_ball(&sim.capsule(Segment::LForearm), center, BALL_R);
    assert!((r.clearance_m - measured).abs() < 1e-9, "{} vs {measured}", r.clearance_m);
    assert!(r.limb_clearance_m <= r.clearance_m);
    // Not short of the escape distance, and not much past the margin's worth beyond it.
    assert!(
        r.clearance_m >= wanted - 5e-4 && r.clearance_m <= wanted + MARGIN + 0.01,
        "clearance {} for {wanted}",
        r.clearance_m
    );
}

/// A plan that does not fit a tick's budget (1 kHz's, smaller than this plan) is made
/// over several ticks within the budget each, the arm holding still meanwhile. It is the plan
/// one tick makes, and the withdrawal is that one's, the planning ticks later.
#[test]
fn a_plan_too_big_for_a_tick_is_made_in_steps_while_the_limb_holds_still() {
    let (ball, _) = ball_by("ball", Segment::LForearm, DVec3::NEG_Z, 0.01, 0.8);
    let mut whole = Sim::new(settings(), vec![ball.clone()]);
    let mut stepped = Sim::new(settings(), vec![ball]);
    let budget = PlanBudget::for_period(0.001);
    stepped.layer = ReflexLayer::new(&stepped.config, settings()).with_budget(budget);
    let arm = limb_indices(&stepped, Limb::LArm);

    whole.step();
    assert!(matches!(whole.phase(Limb::LArm), Phase::Withdrawing { start_s } if start_s == 0.0));
    let mut ticks = 0;
    let mut work = 0;
    loop {
        stepped.step();
        ticks += 1;
        let spent = stepped.layer.last_plan_work();
        assert!(spent <= budget.per_tick(), "tick {ticks}: {spent} units of {}", budget.per_tick());
        work += spent;
        if !matches!(stepped.phase(Limb::LArm), Phase::Planning { .. }) {
            break;
        }
        // Holding still at the pose the withdrawal starts from (the rest pose here).
        assert!(arm.iter().all(|&i| stepped.commanded[i] == 0.0), "tick {ticks}");
        assert!(stepped.layer.is_planning() && stepped.layer.is_active() && ticks < 100);
    }
    assert!(ticks >= 2 && work > budget.per_tick(), "{ticks} ticks, {work} units");
    assert!(matches!(stepped.phase(Limb::LArm), Phase::Withdrawing { .. }));
    assert!(!stepped.layer.is_planning());
    assert_eq!(stepped.starts.len(), 1);

    let (a, b) = (whole.layer.records()[0], stepped.layer.records()[0]);
    assert_eq!((a.escape, a.shortened, a.effector), (b.escape, b.shortened, b.effector));
    assert_eq!(a.plan_ms, 0.0);
    assert!((b.plan_ms - (ticks - 1) as f64 * DT * 1000.0).abs() < 1e-9, "{}", b.plan_ms);
    let (pa, pb) = (&whole.layer.limbs[0].plan, &stepped.layer.limbs[0].plan);
    assert_eq!(pa.len(), pb.len());
    for k in 0..pa.len() {
        assert_eq!((pa.point(k), pa.time(k)), (pb.point(k), pb.time(k)), "waypoint {k}");
    }
    // The same withdrawal, `ticks - 1` ticks later: tick `ticks` of one is tick 1 of the other.
    for _ in 0..60 {
        for &i in &arm {
            assert!((whole.commanded[i] - stepped.commanded[i]).abs() < 1e-9, "servo {i}");
        }
        whole.step();
        stepped.step();
    }
}

/// The forearm's final distance is escape_m × danger × vigour: four settings, two distances.
#[test]
fn the_escape_distance_is_escape_m_times_danger_times_vigour() {
    for (escape_m, danger, vigour) in [(0.15, 0.8, 1.0), (0.15, 0.4, 1.0), (0.15, 0.8, 0.5), (0.10, 0.6, 1.0)]
    {
        let (ball, _) = ball_by("ball", Segment::LForearm, DVec3::NEG_Z, 0.01, danger);
        let mut sim = Sim::new(ReflexSettings { escape_m, vigour, ..settings() }, vec![ball]);
        sim.run_until_holding(Limb::LArm, 1.0);
        while matches!(sim.phase(Limb::LArm), Phase::Holding { .. }) {
            sim.step();
        }
        let r = sim.layer.records()[0];
        let wanted = escape_m * danger * vigour;
        assert!(
            !r.shortened && r.clearance_m >= wanted - 5e-4 && r.clearance_m <= wanted + MARGIN + 0.01,
            "{escape_m} × {danger} × {vigour}: clearance {} shortened {}",
            r.clearance_m,
            r.shortened
        );
    }
}

/// A contact on the upper arm moves the elbow, by the shoulder alone: the elbow servo keeps the
/// main motion's angle. (Pivoting on the shoulder, the upper arm's top hardly moves, so the
/// danger is kept low enough for the escape distance to be reachable at all: 0.3 × 0.15 m.)
#[test]
fn an_upper_arm_contact_moves_the_elbow_by_the_shoulder_alone() {
    let danger = 0.3;
    let (ball, normal) = ball_by("ball", Segment::LUpperarm, DVec3::NEG_Z, 0.01, danger);
    let mut sim = Sim::new(settings(), vec![ball]);
    let elbow0 = sim.frames.position(Joint::LElbow);
    let elbow_servo = sim.config.servos.iter().position(|s| s.id == 4).unwrap();
    let shoulder: Vec<usize> =
        (0..sim.config.servos.len()).filter(|&i| (1..=3).contains(&sim.config.servos[i].id)).collect();
    while !matches!(sim.phase(Limb::LArm), Phase::Blending { .. }) {
        sim.step();
        assert_eq!(sim.targets[elbow_servo], 0.0);
        assert!(sim.t < 2.0);
    }
    let r = sim.layer.records()[0];
    assert_eq!((r.segment, r.effector), (Segment::LUpperarm, Joint::LElbow));
    assert!(shoulder.iter().any(|&i| sim.commanded[i].abs() > 0.05), "the shoulder moved");
    sim.sense();
    let moved = sim.frames.position(Joint::LElbow) - elbow0;
    assert!(moved.normalize().dot(normal) > 0.9, "elbow moved {moved}, normal {normal}");
    assert!(!r.shortened && r.clearance_m >= 0.15 * danger - 5e-4, "{r:?}");
}

// ---- when ----

/// The reflex fires on the first tick the forearm is within the margin (not at 3 cm, the near
/// band), and the arm keeps the main motion for the latency.
#[test]
fn the_withdrawal_starts_after_the_latency() {
    let (ball, normal) = ball_by("ball", Segment::LForearm, DVec3::NEG_Z, 0.03, 1.0);
    let center = ball_center(&ball);
    let s = ReflexSettings { latency: Latency::Fixed(50.0), ..settings() };
    let mut sim = Sim::new(s, vec![ball]);
    for _ in 0..10 {
        sim.step();
    }
    assert!(sim.starts.is_empty() && sim.proximity.contacts().iter().any(|c| c.segment == Segment::LForearm));
    // 2 cm nearer: 1 cm from the forearm, within the margin.
    sim.proximity.move_hazard("ball", center + normal * 0.02).unwrap();
    let t_contact = sim.t;
    sim.step();
    assert_eq!(sim.starts.len(), 1);
    let r = sim.layer.records()[0];
    assert_eq!((r.t_s, r.latency_ms), (t_contact, 50.0));
    let arm = limb_indices(&sim, Limb::LArm);
    let mut first_move = None;
    while first_move.is_none() {
        let now = sim.t;
        sim.step();
        if arm.iter().any(|&i| sim.targets[i] != 0.0) {
            first_move = Some(now);
        } else {
            assert!(sim.layer.is_busy(Limb::LArm));
        }
        assert!(now < 1.0);
    }
    // The withdrawal starts (at the commanded pose) on the first tick at or after the latency,
    // so the arm first moves a tick later.
    let first_move = first_move.unwrap();
    let start = t_contact + 0.05;
    assert!(first_move > start && first_move <= start + 2.0 * DT + 1e-9, "first move at {first_move} s");
    sim.run_until_holding(Limb::LArm, 1.0);
    assert!(sim.layer.records()[0].duration_ms > 50.0 + DT * 1000.0);
}

/// With the predictive trigger a ball closing at 0.25 m/s fires the reflex when its distance less
/// the way it closes in the latency plus the bus delay (0.25 × 0.12 s) is within the margin: at
/// 5 cm, not 2 cm.
#[test]
fn the_predictive_trigger_leads_by_the_latency_and_the_bus_delay() {
    let speed = 0.25;
    for predictive in [false, true] {
        // Starting 15.1 cm off and 2.5 mm nearer each tick: no tick lands on a threshold.
        let (mut ball, normal) = ball_by("ball", Segment::LForearm, DVec3::NEG_Z, 0.151, 1.0);
        let o = normal * speed;
        ball.motion = HazardMotion::Path {
            points: vec![
                PathPoint { t_s: 0.0, offset: [0.0; 3] },
                PathPoint { t_s: 1.0, offset: o.to_array() },
            ],
            looping: false,
        };
        let s =
            ReflexSettings { latency: Latency::Fixed(100.0), bus_delay_s: 0.02, predictive, ..settings() };
        let mut sim = Sim::new(s, vec![ball]);
        while sim.starts.is_empty() {
            sim.step();
            assert!(sim.t < 1.0);
        }
        let threshold = if predictive { MARGIN + speed * (0.1 + 0.02) } else { MARGIN };
        let d = sim.layer.records()[0].min_distance_m;
        assert!(d <= threshold && d > threshold - speed * DT, "predictive {predictive}: fired at {d} m");
    }
}

// ---- hold, return, refractory ----

/// The withdrawn pose is held `hold_s`, blended back to the main motion over `blend_s` by a
/// smoothstep (half way at the middle, 15.625 % at a quarter), then the limb is free again and
/// refractory for `refractory_s`.
#[test]
fn hold_then_a_smooth_return_then_refractory() {
    let (ball, _) = ball_by("ball", Segment::LForearm, DVec3::NEG_Z, 0.01, 1.0);
    let s = ReflexSettings { hold_s: 0.3, blend_s: 0.4, refractory_s: 0.5, ..settings() };
    let mut sim = Sim::new(s, vec![ball]);
    sim.step();
    // Out of the way, so that the return does not touch it again.
    let far = DVec3::new(3.0, 1.0, 3.0);
    sim.proximity.move_hazard("ball", far).unwrap();
    let arm = limb_indices(&sim, Limb::LArm);
    sim.run_until_holding(Limb::LArm, 1.0);
    let t_hold = sim.t - DT;
    let r = sim.layer.records()[0];
    assert!((r.duration_ms - t_hold * 1000.0).abs() < 1e-6, "{} at {t_hold}", r.duration_ms);
    let held = sim.commanded.clone();
    assert!(arm.iter().any(|&i| held[i].abs() > 0.1));
    let at = |sim: &Sim| -> Vec<f64> { arm.iter().map(|&i| sim.targets[i]).collect() };
    let mut fractions = Vec::new();
    while sim.t < t_hold + 0.3 + 0.4 + 0.5 + 3.0 * DT {
        let now = sim.t;
        sim.step();
        let since = now - t_hold;
        let a = at(&sim);
        if since < 0.3 - 1e-9 {
            assert_eq!(a, arm.iter().map(|&i| held[i]).collect::<Vec<_>>(), "held at {since}");
            assert!(sim.layer.is_active());
        } else if since > 0.3 + 1e-9 && since < 0.7 - 1e-9 {
            let u = (since - 0.3) / 0.4;
            for (k, &i) in arm.iter().enumerate() {
                let f = a[k] / held[i];
                if held[i].abs() > 0.1 && ((u - 0.5).abs() < 1e-6 || (u - 0.25).abs() < 1e-6) {
                    fractions.push((u, f));
                }
            }
        } else if since > 0.7 + 1e-9 {
            assert!(a.iter().all(|&x| x == 0.0), "back at the main motion at {since}: {a:?}");
            assert!(!sim.layer.is_active() && !sim.layer.is_busy(Limb::LArm));
            let refractory = matches!(sim.phase(Limb::LArm), Phase::Refractory { .. });
            assert_eq!(refractory, since < 1.2 - 1e-9, "at {since}: {:?}", sim.phase(Limb::LArm));
        }
    }
    // Fraction of the withdrawn angle still left: 1 − smoothstep(u).
    assert!(fractions.len() >= 2, "{fractions:?}");
    for (u, f) in fractions {
        let wanted = if u > 0.4 { 0.5 } else { 1.0 - 0.156_25 };
        assert!((f - wanted).abs() < 1e-6, "at u = {u}: {f}");
    }
    // The clearance is measured at the end of the hold, from the ball where it is then.
    let r = sim.layer.records()[0];
    assert!(r.clearance_m > 2.0, "{}", r.clearance_m);
}

/// A real contact as the arm starts blending back (the ball followed it while it held) triggers
/// again, and the blend goes on through the new latency (targets: held × (1 − smoothstep)), so no
/// servo jumps back to the main motion.
#[test]
fn a_contact_while_blending_back_triggers_again_without_a_jump() {
    let (ball, _) = ball_by("ball", Segment::LForearm, DVec3::NEG_Z, 0.01, 1.0);
    let s = ReflexSettings { latency: Latency::Fixed(80.0), ..settings() };
    let mut sim = Sim::new(s, vec![ball]);
    let mut history = vec![sim.commanded.clone()];
    while !matches!(sim.phase(Limb::LArm), Phase::Holding { .. }) {
        sim.step();
        history.push(sim.commanded.clone());
        assert!(sim.t < 1.0);
    }
    // 1 cm behind the forearm where it is held.
    sim.sense();
    let c = sim.capsule(Segment::LForearm);
    let axis = (c.b - c.a).normalize();
    let back = (DVec3::NEG_Z + axis * axis.z).normalize();
    sim.proximity.move_hazard("ball", (c.a + c.b) * 0.5 + back * (c.radius_m + 0.01 + BALL_R)).unwrap();
    let held = sim.commanded.clone();
    let arm = limb_indices(&sim, Limb::LArm);
    // (The ball may touch the thigh too: only the arm's reflexes count here.)
    let arm_records =
        |sim: &Sim| sim.layer.records().iter().filter(|r| r.limb == Limb::LArm).copied().collect::<Vec<_>>();
    let mut blend = None;
    while arm_records(&sim).len() < 2 {
        sim.step();
        history.push(sim.commanded.clone());
        if let Phase::Blending { start_s, until_s } = sim.phase(Limb::LArm) {
            blend = Some((start_s, until_s));
        }
        assert!(sim.t < 2.0);
    }
    let again = arm_records(&sim)[1];
    // Triggered on the first tick the blending limb looks for contacts (the hold does not).
    let (start, until) = blend.expect("the arm blended back");
    assert!(again.t_s > start && again.t_s <= start + DT + 1e-9, "{} vs {start}", again.t_s);
    while matches!(sim.phase(Limb::LArm), Phase::Latent { .. }) {
        let u = (sim.t - DT - start) / (until - start);
        let keep = 1.0 - u * u * (3.0 - 2.0 * u);
        for &i in &arm {
            assert!((sim.targets[i] - held[i] * keep).abs() < 1e-9, "servo {i} at u = {u}");
        }
        sim.step();
        history.push(sim.commanded.clone());
    }
    while !matches!(sim.phase(Limb::LArm), Phase::Holding { .. }) {
        sim.step();
        history.push(sim.commanded.clone());
        assert!(sim.t < 3.0);
    }
    let fastest = speed_fractions(&sim.config, &history).into_iter().fold(0.0, f64::max);
    assert!(fastest <= 0.95 + 1e-9, "a servo moved at {fastest} of its limit in one tick");
}

/// A second hazard touching the withdrawing arm changes nothing until the arm blends back:
/// the targets are those of the same run without it, and then it triggers its own reflex.
#[test]
fn a_second_contact_on_a_withdrawing_limb_waits_for_the_blend() {
    let (a, _) = ball_by("a", Segment::LForearm, DVec3::NEG_Z, 0.01, 1.0);
    let (b, _) = ball_by("b", Segment::LHand, DVec3::X, 0.01, 1.0);
    let far = DVec3::new(3.0, 1.0, 3.0);
    let mut alone = Sim::new(settings(), vec![a.clone()]);
    let mut both = Sim::new(settings(), vec![a, b]);
    both.proximity.move_hazard("b", far).unwrap();
    let b_within = |s: &Sim| {
        s.proximity.contacts().iter().any(|c| {
            c.hazard == HazardId(1) && c.within_margin && c.limb.is_some_and(|(l, _)| l == Limb::LArm)
        })
    };
    let (mut placed, mut touched) = (false, false);
    while !matches!(both.phase(Limb::LArm), Phase::Blending { .. }) {
        alone.step();
        both.step();
        assert_eq!(alone.targets, both.targets, "at {} s", both.t);
        touched |= b_within(&both);
        if !placed && both.t > 0.06 {
            // Beside the hand where it is now, 1 cm off: a contact within the margin next tick.
            let hand = both.capsule(Segment::LHand);
            let axis = (hand.b - hand.a).normalize();
            let side = (DVec3::X - axis * axis.x).normalize();
            let center = (hand.a + hand.b) * 0.5 + side * (hand.radius_m + 0.01 + BALL_R);
            both.proximity.move_hazard("b", center).unwrap();
            placed = true;
        }
        assert!(both.t < 2.0);
    }
    assert!(touched, "b never touched the withdrawing arm");
    assert_eq!(both.starts.len(), 1);
    // Blending back, the arm passes the ball again: now it triggers.
    while both.starts.len() < 2 {
        both.step();
        assert!(both.t < 3.0);
    }
    let (t, s) = both.starts[1];
    assert_eq!(s, ReflexStart { limb: Limb::LArm, hazard: HazardId(1) }, "at {t} s");
}

// ---- several limbs, cancellation ----

/// Balls behind both forearms: both arms withdraw in the same tick, each with its own record and
/// servos; the legs keep the main motion.
#[test]
fn two_limbs_touching_at_once_both_withdraw() {
    let (l, _) = ball_by("l", Segment::LForearm, DVec3::NEG_Z, 0.01, 1.0);
    let (r, _) = ball_by("r", Segment::RForearm, DVec3::NEG_Z, 0.01, 1.0);
    let mut sim = Sim::new(settings(), vec![l, r]);
    sim.step();
    let mut starts: Vec<_> = sim.starts.iter().map(|(_, s)| (s.limb, s.hazard)).collect();
    starts.sort();
    assert_eq!(starts, [(Limb::LArm, HazardId(0)), (Limb::RArm, HazardId(1))]);
    sim.run_until_holding(Limb::LArm, 1.0);
    sim.run_until_holding(Limb::RArm, 1.0);
    let (la, ra) = (limb_indices(&sim, Limb::LArm), limb_indices(&sim, Limb::RArm));
    for (i, a) in sim.commanded.iter().enumerate() {
        assert_eq!(*a != 0.0, la.contains(&i) || ra.contains(&i), "servo {i} at {a}");
    }
    for _ in 0..60 {
        sim.step();
    }
    let records = sim.layer.records();
    assert_eq!(records.len(), 2);
    for (rec, limb, segment) in
        [(records[0], Limb::LArm, Segment::LForearm), (records[1], Limb::RArm, Segment::RForearm)]
    {
        assert_eq!((rec.limb, rec.segment, rec.t_s), (limb, segment, 0.0));
        assert!(!rec.shortened && rec.clearance_m >= 0.15 - 5e-4, "{rec:?}");
    }
}

/// An e-stop or shutdown drops every reflex: the limbs are free and back at the main motion on
/// the next tick; the records stay (a withdrawal cut off has no duration, a held one its
/// clearance).
#[test]
fn cancel_drops_every_reflex_and_keeps_the_records() {
    let (l, _) = ball_by("l", Segment::LForearm, DVec3::NEG_Z, 0.01, 1.0);
    let (r, _) = ball_by("r", Segment::RForearm, DVec3::NEG_Z, 0.01, 1.0);
    let mut sim = Sim::new(settings(), vec![l, r]);
    sim.step();
    sim.step();
    assert!(matches!(sim.phase(Limb::LArm), Phase::Withdrawing { .. }));
    sim.layer.cancel(&mut sim.proximity);
    for limb in Limb::ALL {
        assert!(!sim.layer.is_busy(limb) && sim.phase(limb) == Phase::Idle);
    }
    assert!(!sim.layer.is_active());
    let entries: Vec<_> = sim.layer.records().iter().map(|r| r.entry("x")).collect();
    assert_eq!(entries.len(), 2);
    assert!(entries.iter().all(|e| e.duration_ms.is_none() && e.clearance_m.is_none()));

    // Again, now held: the clearance is measured at the cancel.
    let (l, _) = ball_by("l", Segment::LForearm, DVec3::NEG_Z, 0.01, 1.0);
    let mut sim = Sim::new(settings(), vec![l]);
    sim.run_until_holding(Limb::LArm, 1.0);
    sim.sense();
    sim.layer.cancel(&mut sim.proximity);
    let r = sim.layer.records()[0];
    assert!(r.duration_ms > 0.0 && r.clearance_m >= 0.15 - 5e-4, "{r:?}");
    // With the ball gone, the next tick leaves every target at the main motion's.
    sim.proximity.remove_hazard("l").unwrap();
    sim.step();
    assert!(sim.targets.iter().all(|&a| a == 0.0));
    assert_eq!(sim.layer.records().len(), 1);
}

// ---- shortened ----

/// A ball outside the upper arm pushes the elbow toward the trunk: the path stops before the arm
/// would go into the body, the record says shortened, and the arm ends no deeper in the body than
/// it started (the planner's 1 mm).
#[test]
fn a_withdrawal_into_the_body_is_shortened() {
    for segment in [Segment::LUpperarm, Segment::LForearm] {
        let (ball, _) = ball_by("ball", segment, DVec3::X, 0.01, 0.8);
        let mut sim = Sim::new(settings(), vec![ball]);
        let volumes = BodyVolumes::from_puppet(&sim.config);
        let mut check = PoseCheck::new(&volumes);
        check.set(&volumes, &sim.config, &sim.commanded, DVec3::ZERO);
        let before = check.limb_clearance(Limb::LArm, obstacles(Limb::LArm));
        sim.run_until_holding(Limb::LArm, 1.0);
        check.set(&volumes, &sim.config, &sim.commanded, DVec3::ZERO);
        let after = check.limb_clearance(Limb::LArm, obstacles(Limb::LArm));
        while matches!(sim.phase(Limb::LArm), Phase::Holding { .. }) {
            sim.step();
        }
        let r = sim.layer.records()[0];
        assert!(r.shortened && r.clearance_m < 0.15 * 0.8 - 5e-4, "{segment}: {r:?}");
        assert!(after >= before.min(0.0) - 1e-3 - 1e-9, "{segment}: body clearance {before} → {after}");
    }
}

/// A ball in front of the forearm with three times the vigour asks for a 45 cm escape backwards,
/// past the shoulder's extension limit (−50°): the arm goes as far as its servo limits let it (one
/// ends within a tick of its limit, none beyond), and the record says shortened.
#[test]
fn a_withdrawal_past_a_servo_limit_is_shortened() {
    let (ball, _) = ball_by("ball", Segment::LForearm, DVec3::Z, 0.01, 1.0);
    let mut sim = Sim::new(ReflexSettings { vigour: 3.0, ..settings() }, vec![ball]);
    sim.run_until_holding(Limb::LArm, 2.0);
    let arm = limb_indices(&sim, Limb::LArm);
    let mut at_limit = false;
    for &i in &arm {
        let (a, s) = (sim.commanded[i], &sim.config.servos[i]);
        assert!(a >= s.min_rad - 1e-9 && a <= s.max_rad + 1e-9, "servo {} at {a}", s.id);
        at_limit |= (a - s.min_rad).min(s.max_rad - a) < s.velocity_limit_rad_s * DT;
    }
    assert!(at_limit, "{:?}", arm.iter().map(|&i| sim.commanded[i]).collect::<Vec<_>>());
    while matches!(sim.phase(Limb::LArm), Phase::Holding { .. }) {
        sim.step();
    }
    let r = sim.layer.records().iter().find(|r| r.limb == Limb::LArm).unwrap();
    assert!(r.shortened && r.clearance_m < 0.45 - 5e-4, "{r:?}");
}

// ---- what does not trigger ----

/// A harmless hazard at a limb, and a dangerous one at the head (no limb), trigger nothing.
#[test]
fn harmless_hazards_and_trunk_contacts_trigger_nothing() {
    let (harmless, _) = ball_by("harmless", Segment::LForearm, DVec3::NEG_Z, 0.0, 0.0);
    let (head, _) = ball_by("head", Segment::Skull, DVec3::Z, 0.0, 1.0);
    let mut sim = Sim::new(settings(), vec![harmless, head]);
    for _ in 0..20 {
        sim.step();
    }
    let touching: Vec<_> =
        sim.proximity.contacts().iter().filter(|c| c.within_margin).map(|c| c.segment).collect();
    assert!(touching.contains(&Segment::LForearm) && touching.contains(&Segment::Skull), "{touching:?}");
    assert!(sim.starts.is_empty() && sim.layer.records().is_empty());
    assert!(sim.targets.iter().all(|&a| a == 0.0));
}
