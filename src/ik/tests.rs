//! The limb solver against the puppet itself: forward kinematics of the written servo angles
//! (and of their quantised ticks) through the whole body, on both shipped puppets.
//!
//! Worst numbers are printed (`cargo test --lib ik:: -- --nocapture`) for docs/verification.md.

use std::f64::consts::{PI, TAU};

use glam::{DQuat, DVec3};

use super::*;
use crate::alloc_count::allocations_during;
use crate::puppet::Puppet;
use crate::puppet::decompose::{rotation_angle, wrap};
use crate::puppet::mapping::pose_from_servo_angles;
use crate::skeleton::{Frames, Pose};
use crate::test_rng::XorShift;

/// Targets per limb per puppet in the property tests.
const TARGETS: usize = 10_000;

fn puppets() -> [Puppet; 2] {
    [crate::config::test_puppet(None), crate::config::test_puppet(Some("config/robotis-op3.toml"))]
}

/// A uniform random point in the cube of half-edge `r` around `c`.
fn in_cube(c: DVec3, r: f64, rng: &mut XorShift) -> DVec3 {
    c + DVec3::new(rng.range(-r, r), rng.range(-r, r), rng.range(-r, r))
}

/// Random angles within limits for the limb's servos (others stay as they are).
fn random_limb_angles(config: &Puppet, solver: &LimbSolver, rng: &mut XorShift, angles: &mut [f64]) {
    for i in solver.servos() {
        let s = &config.servos[i];
        angles[i] = rng.range(s.min_rad, s.max_rad);
    }
}

fn frames_of(config: &Puppet, root_pose: &Pose, angles: &[f64]) -> Frames {
    // The root has no servo: its rotation and translation come from `root_pose`.
    let mut pose = *root_pose;
    pose_from_servo_angles(config, angles, &mut pose);
    pose.set(Joint::HumanoidRoot, root_pose.get(Joint::HumanoidRoot));
    config.body.frames(&pose)
}

fn assert_within_limits(config: &Puppet, solver: &LimbSolver, angles: &[f64], what: &str) {
    for i in solver.servos() {
        let s = &config.servos[i];
        assert!(
            angles[i] >= s.min_rad && angles[i] <= s.max_rad,
            "{what}: servo {} at {:.6} rad, limits [{:.6}, {:.6}]",
            s.id,
            angles[i],
            s.min_rad,
            s.max_rad
        );
        let (lo, hi) = s.limit_ticks();
        assert!((lo..=hi).contains(&s.ticks_from_angle(angles[i])), "{what}");
    }
}

/// FK of the angles quantised to ticks, and the bound rounding may cost: Σ half a tick × the
/// distance from the servo's joint centre to the effector.
fn quantised(config: &Puppet, solver: &LimbSolver, angles: &[f64], effector: Joint) -> (DVec3, f64) {
    let solved = frames_of(config, &Pose::rest(), angles);
    let mut q = angles.to_vec();
    let mut bound = 0.0;
    for i in solver.servos() {
        let s = &config.servos[i];
        q[i] = s.angle_from_ticks(s.ticks_from_angle(angles[i]) as i32);
        bound += PI / f64::from(s.model.ticks_per_rev())
            * (solved.position(s.joint) - solved.position(effector)).length();
    }
    (frames_of(config, &Pose::rest(), &q).position(effector), bound)
}

#[derive(Default)]
struct Worst {
    solver_m: f64,
    quantised_m: f64,
    bound_ratio: f64,
    limited: usize,
}

fn random_reachable(config: &Puppet, seed: u64) {
    let rest = config.body.frames(&Pose::rest());
    for limb in Limb::ALL {
        let solver = LimbSolver::new(config, limb).unwrap();
        let (_, _, end) = limb.joints();
        let mut rng = XorShift::new(seed ^ ((limb as u64 + 1) * 0x9E37_79B9));
        let mut worst = Worst::default();
        let mut truth = vec![0.0; config.servos.len()];
        for n in 0..TARGETS {
            random_limb_angles(config, &solver, &mut rng, &mut truth);
            let target = frames_of(config, &Pose::rest(), &truth).position(end);
            // Half from the rest pose (as `flinch ik`), half from another random pose.
            let mut angles = vec![0.0; config.servos.len()];
            if n % 2 == 1 {
                random_limb_angles(config, &solver, &mut rng, &mut angles);
            }
            let sol = solver.solve(&rest, &Goal::at(target), &mut angles);
            let what = format!("{} {limb} target {n} {target}: {sol:?}", config.name);
            assert!(sol.reached, "{what}");
            assert_eq!(sol.shortfall_m, 0.0, "{what}");
            assert_within_limits(config, &solver, &angles, &what);
            let got = frames_of(config, &Pose::rest(), &angles).position(end);
            let err = (got - target).length();
            assert!(err < 1e-6, "{what}: FK misses by {err:.3e} m");
            assert!((err - sol.position_error_m).abs() < 1e-9, "{what}");
            let (q, bound) = quantised(config, &solver, &angles, end);
            let q_err = (q - target).length();
            assert!(
                q_err <= bound + 1e-4,
                "{what}: quantised FK misses by {q_err:.3e} m, bound {bound:.3e} m"
            );
            worst.solver_m = worst.solver_m.max(err);
            worst.quantised_m = worst.quantised_m.max(q_err);
            worst.bound_ratio = worst.bound_ratio.max(q_err / bound);
            worst.limited += usize::from(sol.swivel_limited);
        }
        eprintln!(
            "{} {limb}: {TARGETS} targets, worst solver error {:.2e} m, worst quantised error {:.3} mm ({:.0} % of its bound), swivel moved by limits in {}",
            config.name,
            worst.solver_m,
            worst.quantised_m * 1e3,
            worst.bound_ratio * 100.0,
            worst.limited
        );
    }
}

#[test]
fn random_reachable_targets_on_the_default_puppet() {
    random_reachable(&puppets()[0], 0x1234_5678);
}

#[test]
fn random_reachable_targets_on_the_op3() {
    random_reachable(&puppets()[1], 0x8765_4321);
}

#[test]
fn random_targets_anywhere_keep_limits_and_report_honestly() {
    // Points in a box around each root, reachable or not: the limits hold, the reported error
    // is the true one, and an unreached target says why with the numbers.
    for config in puppets() {
        let rest = config.body.frames(&Pose::rest());
        for limb in Limb::ALL {
            let solver = LimbSolver::new(&config, limb).unwrap();
            let (root, _, end) = limb.joints();
            let c = config.body.rest_center(root);
            let r = 1.3 * solver.reach_m();
            let mut rng = XorShift::new(77 + limb as u64);
            let mut unreached = 0;
            for n in 0..2_000 {
                let target = in_cube(c, r, &mut rng);
                let mut angles = vec![0.0; config.servos.len()];
                let sol = solver.solve(&rest, &Goal::at(target), &mut angles);
                let what = format!("{} {limb} {n} {target}: {sol:?}", config.name);
                assert_within_limits(&config, &solver, &angles, &what);
                let got = frames_of(&config, &Pose::rest(), &angles).position(end);
                assert!(((got - target).length() - sol.position_error_m).abs() < 1e-9, "{what}");
                assert!(sol.position_error_m + 1e-9 >= sol.shortfall_m, "{what}");
                match sol.error() {
                    None => assert!(sol.reached && sol.position_error_m < 1e-6, "{what}"),
                    Some(e) => {
                        unreached += 1;
                        assert!(!sol.reached, "{what}");
                        let text = e.to_string();
                        assert!(text.contains(" m"), "{text}");
                    }
                }
            }
            assert!(unreached > 0 && unreached < 2_000, "{limb}: {unreached} unreached");
        }
    }
}

#[test]
fn unreachable_targets_give_the_closest_point_and_the_shortfall() {
    let config = &puppets()[0];
    let rest = config.body.frames(&Pose::rest());
    let solver = LimbSolver::new(config, Limb::LArm).unwrap();
    let s = config.body.rest_center(Joint::LShoulder);
    // Far in front: the arm points straight at it, at full reach.
    let target = s + DVec3::new(0.0, 0.0, 0.912);
    let mut angles = vec![0.0; config.servos.len()];
    let sol = solver.solve(&rest, &Goal::at(target), &mut angles);
    assert!(!sol.reached);
    assert!((sol.shortfall_m - (0.912 - solver.reach_m())).abs() < 1e-12);
    let got = frames_of(config, &Pose::rest(), &angles).position(Joint::LRadiocarpal);
    assert!(((got - s).length() - solver.reach_m()).abs() < 1e-9);
    assert!((got - s).normalize().dot(DVec3::Z) > 1.0 - 1e-12);
    assert!((sol.position_error_m - sol.shortfall_m).abs() < 1e-9);
    // The reach, derived here: the elbow's straightest allowed angle is its rest (0°, its lower
    // limit), so the wrist reaches no farther from the shoulder than it is at rest.
    let elbow = config.servos_of(Joint::LElbow).next().unwrap();
    assert_eq!(elbow.min_rad, 0.0);
    let reach = (config.body.rest_center(Joint::LRadiocarpal) - s).length();
    assert!((solver.reach_m() - reach).abs() < 1e-12, "reach {} vs {reach}", solver.reach_m());
    let text = sol.error().unwrap().to_string();
    assert_eq!(text, format!("target is 0.912 m from l_shoulder, reach is {reach:.3} m"));

    // Too near the root: as close as the elbow's limit allows, in the target's direction.
    let near = s + DVec3::new(0.0, -0.01, 0.01);
    let sol = solver.solve(&rest, &Goal::at(near), &mut angles);
    assert!(matches!(sol.error(), Some(IkError::TooClose { .. })), "{sol:?}");
    let got = frames_of(config, &Pose::rest(), &angles).position(Joint::LRadiocarpal);
    assert!(((got - s).length() - solver.min_reach_m()).abs() < 1e-9);
    assert!((sol.shortfall_m - (solver.min_reach_m() - 2f64.sqrt() * 0.01)).abs() < 1e-12);

    // At the root itself: no direction; the limb keeps its own and folds.
    let sol = solver.solve(&rest, &Goal::at(s), &mut angles);
    assert!(angles.iter().all(|a| a.is_finite()), "{sol:?}");
    assert_within_limits(config, &solver, &angles, "at the root");

    // Not a point: nothing is written.
    let mut untouched = vec![0.25; config.servos.len()];
    for bad in [DVec3::new(f64::NAN, 0.0, 0.0), DVec3::new(0.0, f64::NEG_INFINITY, 0.0), DVec3::splat(1e200)]
    {
        let sol = solver.solve(&rest, &Goal::at(bad), &mut untouched);
        // 1e200 m is finite, but its squared distance is not: no direction to take either.
        assert!(matches!(sol.error(), Some(IkError::NotFinite { .. })), "{bad}: {sol:?}");
        assert!(untouched.iter().all(|&a| a == 0.25), "{bad}");
    }
}

#[test]
fn edge_cases_full_reach_behind_the_body_and_the_swivel_pole() {
    for config in puppets() {
        let rest = config.body.frames(&Pose::rest());
        let scale = config.body.scale();
        for limb in Limb::ALL {
            let solver = LimbSolver::new(&config, limb).unwrap();
            let (root, _, end) = limb.joints();
            let c = config.body.rest_center(root);
            let lateral = if matches!(limb, Limb::LArm | Limb::LLeg) { DVec3::X } else { DVec3::NEG_X };
            // Full reach, straight down the rest direction: reached exactly.
            let down = (config.body.rest_center(end) - c).normalize();
            let target = c + down * solver.reach_m();
            let mut angles = vec![0.0; config.servos.len()];
            let sol = solver.solve(&rest, &Goal::at(target), &mut angles);
            assert!(sol.reached && sol.shortfall_m == 0.0, "{limb} full reach: {sol:?}");
            // On the root–end axis (straight below the root, half reach): fine, no pole there.
            let target = c + DVec3::NEG_Y * 0.6 * solver.reach_m();
            let sol = solver.solve(&rest, &Goal::at(target), &mut angles);
            assert!(sol.reached, "{} {limb} below the root: {sol:?}", config.name);
            // The swivel's pole (arms: straight back; legs: straight up), medial, behind the body:
            // whatever comes back is within limits, finite and honestly reported.
            let pole = if limb.is_arm() { DVec3::NEG_Z } else { DVec3::Y };
            for target in [
                c + pole * 0.5 * solver.reach_m(),
                c - lateral * 0.5 * solver.reach_m(),
                c + DVec3::new(0.0, -0.2, -0.4) * scale,
                c + DVec3::new(0.0, 0.0, -0.9) * solver.reach_m(),
            ] {
                let mut angles = vec![0.0; config.servos.len()];
                let sol = solver.solve(&rest, &Goal::at(target), &mut angles);
                let what = format!("{} {limb} {target}: {sol:?}", config.name);
                assert!(sol.swivel_rad().is_finite() && angles.iter().all(|a| a.is_finite()), "{what}");
                assert_within_limits(&config, &solver, &angles, &what);
                let got = frames_of(&config, &Pose::rest(), &angles).position(end);
                assert!(((got - target).length() - sol.position_error_m).abs() < 1e-9, "{what}");
                assert_eq!(sol.reached, sol.error().is_none(), "{what}");
            }
        }
    }
}

#[test]
fn the_swivel_is_the_feasible_one_nearest_the_table() {
    // For targets where limits moved the swivel, a sweep of requested swivels (0.2° apart)
    // finds none that is both feasible and nearer the table's value.
    let config = &puppets()[0];
    let rest = config.body.frames(&Pose::rest());
    let mut checked = 0;
    for limb in [Limb::LArm, Limb::RLeg] {
        let solver = LimbSolver::new(config, limb).unwrap();
        let (_, _, end) = limb.joints();
        let mut rng = XorShift::new(4242);
        let mut truth = vec![0.0; config.servos.len()];
        let mut limited = 0;
        while limited < 12 {
            random_limb_angles(config, &solver, &mut rng, &mut truth);
            let target = frames_of(config, &Pose::rest(), &truth).position(end);
            let mut angles = vec![0.0; config.servos.len()];
            let sol = solver.solve(&rest, &Goal::at(target), &mut angles);
            if !sol.swivel_limited {
                assert!(wrap(sol.swivel_rad() - sol.swivel_wanted_rad()).abs() < 1e-12);
                continue;
            }
            limited += 1;
            let got = wrap(sol.swivel_rad() - sol.swivel_wanted_rad()).abs();
            for i in 0..1800 {
                let phi = -PI + i as f64 * TAU / 1800.0;
                let mut a = vec![0.0; config.servos.len()];
                let s = solver.solve(&rest, &Goal::at(target).with_swivel(phi), &mut a);
                if !s.swivel_limited && !s.clamped {
                    assert!(
                        wrap(phi - sol.swivel_wanted_rad()).abs() >= got - 1e-9,
                        "{limb} {target}: swivel {phi} is feasible and nearer {} than {}",
                        sol.swivel_wanted_rad(),
                        sol.swivel_rad()
                    );
                }
            }
            checked += 1;
        }
    }
    assert_eq!(checked, 24);
}

#[test]
fn orientation_goals_on_two_servo_ankles_are_met_exactly() {
    // A leg is 3 + 1 + 2 servos: a full foot pose fixes the swivel (the ankle's missing yaw
    // must be zero). Random reachable poses come back exactly.
    for config in puppets() {
        let rest = config.body.frames(&Pose::rest());
        for limb in [Limb::LLeg, Limb::RLeg] {
            let solver = LimbSolver::new(&config, limb).unwrap();
            let (_, _, end) = limb.joints();
            let mut rng = XorShift::new(31 + limb as u64);
            let mut truth = vec![0.0; config.servos.len()];
            let mut worst = 0.0f64;
            for n in 0..TARGETS {
                random_limb_angles(&config, &solver, &mut rng, &mut truth);
                let f = frames_of(&config, &Pose::rest(), &truth);
                let goal = Goal::at(f.position(end)).with_orientation(f.orientation(end));
                let mut angles = vec![0.0; config.servos.len()];
                let sol = solver.solve(&rest, &goal, &mut angles);
                let what = format!("{} {limb} {n}: {sol:?}", config.name);
                assert!(sol.reached && sol.swivel_forced, "{what}");
                assert_eq!(sol.orientation, OrientationOutcome::Met, "{what}");
                assert_within_limits(&config, &solver, &angles, &what);
                let got = frames_of(&config, &Pose::rest(), &angles);
                assert!((got.position(end) - f.position(end)).length() < 1e-6, "{what}");
                let err = rotation_angle(got.orientation(end).inverse() * f.orientation(end));
                assert!(err < 1e-8, "{what}: orientation off by {err:.2e} rad");
                worst = worst.max(err);
            }
            eprintln!(
                "{} {limb} with foot orientation: {TARGETS} poses, worst orientation error {worst:.2e} rad",
                config.name
            );
        }
    }
}

#[test]
fn arms_without_wrist_servos_drop_the_orientation_goal() {
    let config = &puppets()[0];
    let rest = config.body.frames(&Pose::rest());
    let solver = LimbSolver::new(config, Limb::RArm).unwrap();
    let target = config.body.rest_center(Joint::RShoulder) + DVec3::new(0.0, -0.2, 0.3);
    let goal = Goal::at(target).with_orientation(DQuat::from_rotation_x(1.0));
    let mut angles = vec![0.0; config.servos.len()];
    let sol = solver.solve(&rest, &goal, &mut angles);
    assert!(sol.reached);
    assert_eq!(sol.orientation, OrientationOutcome::Dropped);
    assert!(sol.orientation_error_rad > 0.1);
}

#[test]
fn feet_stay_flat_and_planted_while_the_body_shifts_and_turns() {
    // Weight shift on a posed body: the pelvis moves and yaws, the ankles keep their world
    // positions and the soles stay level (foot orientation = identity).
    for config in puppets() {
        let scale = config.body.scale();
        let solvers = [Limb::LLeg, Limb::RLeg].map(|l| LimbSolver::new(&config, l).unwrap());
        let rest = config.body.frames(&Pose::rest());
        let mut angles = vec![0.0; config.servos.len()];
        // A slight crouch first, so the knees are bent.
        let mut body = Pose::rest();
        body.root_translation = DVec3::new(0.0, -0.04 * scale, 0.0);
        let planted = [Joint::LTalocrural, Joint::RTalocrural].map(|j| rest.position(j));
        for step in 0..=40 {
            let t = f64::from(step) / 40.0;
            body.root_translation = DVec3::new(0.03 * t, -0.04 - 0.01 * t, 0.01 * t) * scale;
            body.rotation[Joint::HumanoidRoot.index()] = DQuat::from_rotation_y(0.15 * t);
            let frames = frames_of(&config, &body, &angles);
            for (solver, &p) in solvers.iter().zip(&planted) {
                let goal = Goal::at(p).with_orientation(DQuat::IDENTITY);
                let sol = solver.solve(&frames, &goal, &mut angles);
                assert!(sol.reached, "{} step {step}: {sol:?}", config.name);
                assert_eq!(sol.orientation, OrientationOutcome::Met, "{sol:?}");
            }
            let f = frames_of(&config, &body, &angles);
            for (j, p) in [Joint::LTalocrural, Joint::RTalocrural].into_iter().zip(planted) {
                assert!((f.position(j) - p).length() < 1e-6, "{j} moved at step {step}");
                assert!(rotation_angle(f.orientation(j)) < 1e-8, "{j} tilted at step {step}");
            }
        }
    }
}

#[test]
fn targets_on_a_posed_body_are_in_world_coordinates() {
    let config = &puppets()[0];
    let mut rng = XorShift::new(5);
    let mut pose = Pose::rest();
    pose.root_translation = DVec3::new(0.3, -0.1, 0.2);
    pose.rotation[Joint::HumanoidRoot.index()] = DQuat::from_rotation_y(0.7);
    let vl5 = config.servos.iter().position(|s| s.joint == Joint::Vl5).unwrap();
    for limb in Limb::ALL {
        let solver = LimbSolver::new(config, limb).unwrap();
        let (_, _, end) = limb.joints();
        for _ in 0..500 {
            let mut truth = vec![0.0; config.servos.len()];
            truth[vl5] = rng.range(-0.6, 0.6); // a twisted torso
            random_limb_angles(config, &solver, &mut rng, &mut truth);
            let target = frames_of(config, &pose, &truth).position(end);
            let mut angles = vec![0.0; config.servos.len()];
            angles[vl5] = truth[vl5];
            let frames = frames_of(config, &pose, &angles);
            let sol = solver.solve(&frames, &Goal::at(target), &mut angles);
            assert!(sol.reached, "{limb}: {sol:?}");
            let got = frames_of(config, &pose, &angles).position(end);
            assert!((got - target).length() < 1e-6);
            assert!((solver.end_position(&frames, &angles) - target).length() < 1e-6);
        }
    }
}

#[test]
fn middle_joint_mode_moves_the_elbow_or_knee_by_the_root_alone() {
    for config in puppets() {
        let rest = config.body.frames(&Pose::rest());
        for limb in Limb::ALL {
            let solver = LimbSolver::new(&config, limb).unwrap();
            let (root, middle, _) = limb.joints();
            let mut rng = XorShift::new(900 + limb as u64);
            let mut truth = vec![0.0; config.servos.len()];
            let mut unlimited = 0;
            for n in 0..2_000 {
                random_limb_angles(&config, &solver, &mut rng, &mut truth);
                let target = frames_of(&config, &Pose::rest(), &truth).position(middle);
                let mut angles = vec![0.0; config.servos.len()];
                random_limb_angles(&config, &solver, &mut rng, &mut angles);
                let before = angles.clone();
                let sol = solver.solve_middle(&rest, target, &mut angles);
                let what = format!("{} {limb} {n}: {sol:?}", config.name);
                assert!(sol.reached && sol.effector == middle, "{what}");
                assert_within_limits(&config, &solver, &angles, &what);
                let got = frames_of(&config, &Pose::rest(), &angles).position(middle);
                assert!((got - target).length() < 1e-6, "{what}");
                for (i, (a, b)) in angles.iter().zip(&before).enumerate() {
                    if config.servos[i].joint != root {
                        assert_eq!(a, b, "{what}: servo {} moved", config.servos[i].id);
                    }
                }
                if !sol.swivel_limited && !sol.swivel_forced {
                    unlimited += 1;
                    assert_eq!(sol.swivel_rad(), 0.0, "{what}");
                }
            }
            assert!(config.name == "robotis-op3" && limb.is_arm() || unlimited > 100);
        }
    }
    // Beyond the upper segment's length: the shortfall, and the elbow on the line to the target.
    let config = &puppets()[0];
    let solver = LimbSolver::new(config, Limb::LArm).unwrap();
    let rest = config.body.frames(&Pose::rest());
    let s = rest.position(Joint::LShoulder);
    let target = s + DVec3::new(0.0, -0.1, 0.5);
    let mut angles = vec![0.0; config.servos.len()];
    let sol = solver.solve_middle(&rest, target, &mut angles);
    let upper = (rest.position(Joint::LElbow) - s).length();
    assert!((sol.shortfall_m - (target - s).length() + upper).abs() < 1e-12);
    let e = solver.middle_position(&rest, &angles);
    assert!((e - s).normalize().dot((target - s).normalize()) > 1.0 - 1e-12);
}

#[test]
fn natural_swivel_puts_elbows_down_and_out_and_knees_forward() {
    for config in puppets() {
        let scale = config.body.scale();
        let rest = config.body.frames(&Pose::rest());
        for limb in Limb::ALL {
            let solver = LimbSolver::new(&config, limb).unwrap();
            let (root, _, _) = limb.joints();
            let lateral = if matches!(limb, Limb::LArm | Limb::LLeg) { 1.0 } else { -1.0 };
            let c = rest.position(root);
            let reaches = if limb.is_arm() {
                // Forward, forward and low, forward and across.
                [
                    DVec3::new(0.0, -0.1, 0.4),
                    DVec3::new(0.05 * lateral, -0.3, 0.3),
                    DVec3::new(-0.1 * lateral, -0.05, 0.35),
                ]
            } else {
                // Standing with bent knees, stepping forward, knee raised.
                [DVec3::new(0.0, -0.75, 0.0), DVec3::new(0.0, -0.7, 0.25), DVec3::new(0.0, -0.45, 0.25)]
            };
            for offset in reaches {
                let target = c + offset * scale;
                let mut angles = vec![0.0; config.servos.len()];
                let sol = solver.solve(&rest, &Goal::at(target), &mut angles);
                assert!(sol.reached, "{} {limb} {offset}: {sol:?}", config.name);
                // Where the middle joint sits relative to the root–end line.
                let e = solver.middle_position(&rest, &angles);
                let axis = (target - c).normalize();
                let off = (e - c) - (e - c).dot(axis) * axis;
                let what = format!("{} {limb} {offset}: bend {off}, {sol:?}", config.name);
                if limb.is_arm() {
                    if solver.root_axes.count == 2 {
                        continue; // OP3: the swivel is the servos', not the table's.
                    }
                    assert!(off.y < 0.0, "elbow not below the line: {what}");
                    assert!(off.x * lateral > 0.0, "elbow not out: {what}");
                    // A hanging arm, slightly bent: the elbow behind the line and out.
                    let target = c + DVec3::new(0.0, -0.5, 0.05) * scale;
                    solver.solve(&rest, &Goal::at(target), &mut angles);
                    let e = solver.middle_position(&rest, &angles);
                    let axis = (target - c).normalize();
                    let off = (e - c) - (e - c).dot(axis) * axis;
                    assert!(off.z < 0.0 && off.x * lateral > 0.0, "hanging: {what}");
                } else {
                    assert!(off.z > 0.0, "knee not forward: {what}");
                    assert!(off.z > off.x.abs(), "knee more sideways than forward: {what}");
                }
            }
        }
    }
}

/// Largest per-step change of any of the limb's servos along a straight path in 1 mm steps,
/// degrees; every step must be reached.
fn worst_jump_deg(
    config: &Puppet,
    solver: &LimbSolver,
    from: DVec3,
    to: DVec3,
    orientation: Option<DQuat>,
) -> f64 {
    let rest = config.body.frames(&Pose::rest());
    let steps = ((to - from).length() / 1e-3).ceil() as usize;
    let mut angles = vec![0.0; config.servos.len()];
    let mut goal = Goal::at(from);
    goal.orientation = orientation;
    let first = solver.solve(&rest, &goal, &mut angles);
    assert!(first.reached, "{} start {from}: {first:?}", config.name);
    let mut worst = 0.0f64;
    for k in 1..=steps {
        let p = from + (to - from) * (k as f64 / steps as f64);
        let before = angles.clone();
        goal.position = p;
        let sol = solver.solve(&rest, &goal, &mut angles);
        assert!(sol.reached, "{} {} step {k} {p}: {sol:?}", config.name, solver.limb());
        for i in solver.servos() {
            worst = worst.max(wrap(angles[i] - before[i]).abs().to_degrees());
        }
    }
    worst
}

#[test]
fn paths_in_millimetre_steps_never_flip() {
    let mut overall = 0.0f64;
    for config in puppets() {
        let s = config.body.scale();
        for limb in Limb::ALL {
            let solver = LimbSolver::new(&config, limb).unwrap();
            let c = config.body.rest_center(limb.joints().0);
            let lat = if matches!(limb, Limb::LArm | Limb::LLeg) { 1.0 } else { -1.0 };
            let v = |x: f64, y: f64, z: f64| c + DVec3::new(x * lat, y, z) * s;
            let paths: Vec<(DVec3, DVec3, Option<DQuat>)> = if limb.is_arm() {
                vec![
                    // Bent arm at the side up to a forward reach at chest height.
                    (v(0.0, -0.5, 0.1), v(0.0, -0.05, 0.45), None),
                    // Sweep in front of the chest, lateral to medial.
                    (v(0.25, -0.2, 0.3), v(-0.15, -0.2, 0.35), None),
                    // Down and out to up and forward.
                    (v(0.2, -0.45, 0.05), v(0.1, 0.25, 0.35), None),
                ]
            } else {
                vec![
                    // Crouch, step forward, step back (feet flat), knee raise, step out.
                    (v(0.0, -0.8, 0.0), v(0.0, -0.7, 0.3), Some(DQuat::IDENTITY)),
                    (v(0.0, -0.8, 0.0), v(0.0, -0.75, -0.2), None),
                    (v(0.0, -0.78, 0.05), v(0.0, -0.45, 0.3), None),
                    (v(0.0, -0.8, 0.0), v(0.12, -0.78, 0.0), Some(DQuat::IDENTITY)),
                ]
            };
            for (from, to, orientation) in paths {
                let jump = worst_jump_deg(&config, &solver, from, to, orientation);
                eprintln!(
                    "{} {limb}: {from} -> {to}{}: worst step {jump:.3}°",
                    config.name,
                    if orientation.is_some() { " (foot flat)" } else { "" }
                );
                assert!(jump < 3.0, "{} {limb} {from} -> {to}: a joint jumped {jump:.2}°", config.name);
                overall = overall.max(jump);
            }
        }
    }
    eprintln!("continuity: worst per-millimetre joint step {overall:.3}°");
}

#[test]
fn solving_allocates_nothing() {
    for config in puppets() {
        let rest = config.body.frames(&Pose::rest());
        for limb in Limb::ALL {
            let solver = LimbSolver::new(&config, limb).unwrap();
            let (root, _, _) = limb.joints();
            let c = config.body.rest_center(root);
            let r = solver.reach_m();
            let mut angles = vec![0.0; config.servos.len()];
            let mut rng = XorShift::new(3);
            let goals: Vec<Goal> = (0..300)
                .map(|i| {
                    let g = Goal::at(in_cube(c, r, &mut rng));
                    if i % 3 == 0 { g.with_orientation(DQuat::IDENTITY) } else { g }
                })
                .collect();
            let mut clamped = 0;
            let n = allocations_during(|| {
                for g in &goals {
                    let sol = solver.solve(&rest, g, &mut angles);
                    clamped += usize::from(sol.clamped);
                    solver.solve_middle(&rest, g.position, &mut angles);
                }
            });
            assert_eq!(n, 0, "{} {limb}: solving allocated {n} times", config.name);
            assert!(clamped > 0, "the sample must include the fallback");
        }
    }
    assert!(allocations_during(|| drop(std::hint::black_box(vec![1u8; 16]))) > 0);
}

/// When no swivel reaches the goal within limits, the solution is the nearest pose within
/// limits: against the best of 4,000 random poses within limits, never worse than it by more
/// than 0.5 mm, and better in at least 57 of 60 targets per limb (measured: 479 of 480, the
/// worst 0.04 mm behind).
#[test]
fn the_fallback_within_limits_is_as_near_as_a_dense_random_search() {
    for config in puppets() {
        let rest = config.body.frames(&Pose::rest());
        for limb in Limb::ALL {
            let solver = LimbSolver::new(&config, limb).unwrap();
            let (root, _, end) = limb.joints();
            let c = config.body.rest_center(root);
            let r = solver.reach_m();
            let mut rng = XorShift::new(17);
            // The random search's poses, once per limb (only the root and middle servos move the end).
            let sample: Vec<DVec3> = (0..4000)
                .map(|_| {
                    let mut a = vec![0.0; config.servos.len()];
                    random_limb_angles(&config, &solver, &mut rng, &mut a);
                    solver.end_position(&rest, &a)
                })
                .collect();
            let (mut clamped, mut better, mut worst_excess) = (0, 0, f64::NEG_INFINITY);
            while clamped < 60 {
                let target = in_cube(c, r, &mut rng);
                let mut angles = vec![0.0; config.servos.len()];
                let sol = solver.solve(&rest, &Goal::at(target), &mut angles);
                if !sol.clamped || sol.shortfall_m > 0.0 {
                    continue;
                }
                clamped += 1;
                assert_within_limits(&config, &solver, &angles, "fallback");
                let got = frames_of(&config, &Pose::rest(), &angles).position(end);
                let err = (got - target).length();
                let searched = sample.iter().map(|p| (*p - target).length()).fold(f64::INFINITY, f64::min);
                worst_excess = worst_excess.max(err - searched);
                better += usize::from(err <= searched);
            }
            println!(
                "{} {limb}: fallback vs random search, worst excess {:.2} mm, better in {better}/60",
                config.name,
                worst_excess * 1e3
            );
            assert!(
                worst_excess < 0.5e-3,
                "{} {limb}: {:.2} mm worse than a random search",
                config.name,
                worst_excess * 1e3
            );
            assert!(
                better >= 57,
                "{} {limb}: better than the random search only {better}/60 times",
                config.name
            );
        }
    }
}

/// The closed form of a two-servo root (`super::two_servo_root`, the OP3's arms) chooses what the
/// general path chooses: same angles, swivel and flags for reachable, out-of-reach and
/// limit-bound targets, table and requested swivels, from hints along a path.
#[test]
fn the_two_servo_closed_form_agrees_with_the_general_path() {
    let mut worst = 0.0f64;
    let (mut limbs, mut closed, mut fallen_back) = (0, 0, 0);
    for config in puppets() {
        let rest = config.body.frames(&Pose::rest());
        for limb in Limb::ALL {
            let fast = LimbSolver::new(&config, limb).unwrap();
            if fast.root_axes.count != 2 {
                continue;
            }
            limbs += 1;
            let mut general = fast.clone();
            general.closed_form = false;
            let mut rng = XorShift::new(0xC105ED ^ limb as u64);
            let (mut a_fast, mut a_general) =
                (vec![0.0; config.servos.len()], vec![0.0; config.servos.len()]);
            let root = rest.position(limb.joints().0);
            for k in 0..3_000 {
                let mut angles = vec![0.0; config.servos.len()];
                random_limb_angles(&config, &fast, &mut rng, &mut angles);
                let mut target = fast.end_position(&rest, &angles);
                if k % 10 == 0 {
                    // Beyond the reach.
                    target = root + (target - root) * 1.5;
                } else if k % 10 == 1 {
                    // Anywhere near the limb: often beyond its limits.
                    target = in_cube(root, fast.reach_m(), &mut rng);
                }
                let goal = match k % 3 {
                    0 => Goal::at(target).with_swivel(rng.range(-PI, PI)),
                    _ => Goal::at(target),
                };
                // Every fourth solve starts from the previous solution (a path), else from rest.
                if k % 4 != 0 {
                    a_fast.iter_mut().for_each(|a| *a = 0.0);
                }
                a_general.copy_from_slice(&a_fast);
                let s_fast = fast.solve(&rest, &goal, &mut a_fast);
                let s_general = general.solve(&rest, &goal, &mut a_general);
                let what = format!("{} {limb} target {k}", config.name);
                assert_eq!(
                    (s_fast.reached, s_fast.clamped, s_fast.swivel_limited, s_fast.swivel_forced),
                    (s_general.reached, s_general.clamped, s_general.swivel_limited, s_general.swivel_forced),
                    "{what}"
                );
                // Within limits, or the nearest pose within them (which the closed form leaves
                // to the general path).
                if s_fast.clamped {
                    fallen_back += 1;
                } else {
                    closed += 1;
                }
                for i in fast.servos() {
                    let d = wrap(a_fast[i] - a_general[i]).abs();
                    worst = worst.max(d);
                    assert!(d < 1e-9, "{what}: servo {i} {} vs {}", a_fast[i], a_general[i]);
                }
                if !s_fast.clamped {
                    assert!(wrap(s_fast.swivel_rad() - s_general.swivel_rad()).abs() < 1e-9, "{what}");
                    assert!(
                        wrap(s_fast.swivel_wanted_rad() - s_general.swivel_wanted_rad()).abs() < 1e-9,
                        "{what}"
                    );
                    assert!((s_fast.position_error_m - s_general.position_error_m).abs() < 1e-9, "{what}");
                }
            }
        }
    }
    println!(
        "closed form vs general path: worst angle difference {worst:.1e} rad, {closed} solved in closed form, {fallen_back} beyond the limits"
    );
    assert_eq!(limbs, 2, "the OP3's arms have two-servo shoulders");
    assert!(closed > 4_000 && fallen_back > 50, "{closed} closed, {fallen_back} beyond the limits");
}
