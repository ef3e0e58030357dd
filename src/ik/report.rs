//! What `flinch ik` prints: the joint angles, the servo goal ticks, and where forward kinematics
//! of those ticks puts the end joint. The target is in the humanoid frame of `flinch check
//! --json`, on the rest pose with the root at its rest centre.

use std::collections::BTreeMap;
use std::f64::consts::PI;
use std::fmt::Write as _;

use glam::DVec3;
use serde::Serialize;

use super::{Goal, IkError, LimbSolver};
use crate::puppet::Puppet;
use crate::puppet::mapping::{angles_from_ticks, pose_from_servo_angles};
use crate::skeleton::{Limb, Pose};

/// One servo's goal.
#[derive(Debug, Clone, Serialize)]
pub struct ServoGoal {
    /// The servo's Dynamixel ID.
    pub id: u8,
    /// H-Anim name of the joint it drives.
    pub joint: &'static str,
    /// Joint angle the solver asked for, radians.
    pub angle_rad: f64,
    /// That angle in ticks, rounded and kept within the servo's limit ticks.
    pub goal_ticks: i64,
}

/// `flinch ik --json`.
#[derive(Debug, Clone, Serialize)]
pub struct IkReport {
    /// The puppet's name.
    pub puppet: String,
    /// The limb solved, e.g. `l_arm`.
    pub limb: &'static str,
    /// Goal for the end joint's centre, metres.
    pub target: [f64; 3],
    /// The joint placed on the target (wrist or ankle).
    pub effector: &'static str,
    /// The solver's solution is within [`REACHED_M`](super::REACHED_M) of the target.
    pub reached: bool,
    /// How far the target lies outside the reachable shell (0 when inside), metres.
    pub shortfall_m: f64,
    /// Distance from the limb's root joint to the target, metres.
    pub target_distance_m: f64,
    /// The effector's farthest distance from the root, metres.
    pub reach_m: f64,
    /// The swivel used, radians in (−π, π] (convention of the [`ik`](super) module docs).
    pub swivel_rad: f64,
    /// The swivel wanted (requested, or the table's), radians in (−π, π].
    pub swivel_wanted_rad: f64,
    /// The swivel was set by the servo layout (a two-servo root), not by the table or request.
    pub swivel_forced: bool,
    /// Servo limits moved the swivel away from the wanted one.
    pub swivel_limited: bool,
    /// No swivel kept every servo within its limits: the angles are the nearest pose within
    /// limits.
    pub clamped: bool,
    /// Joint name → its servos' angles, proximal-first, radians.
    pub joints: BTreeMap<&'static str, Vec<f64>>,
    /// The limb's servos: root proximal-first, middle, end.
    pub servos: Vec<ServoGoal>,
    /// The end joint's centre by forward kinematics of the goal ticks, metres.
    pub fk_point: [f64; 3],
    /// Distance from the solver's unquantised solution to the target, metres.
    pub solver_error_m: f64,
    /// Distance from `fk_point` to the target, metres.
    pub fk_error_m: f64,
    /// Σ over the limb's servos of half a tick times the distance from the servo's joint centre
    /// to the effector: what rounding to ticks may cost, metres.
    pub quantisation_bound_m: f64,
    /// Why the target was not reached.
    pub error: Option<String>,
}

impl IkReport {
    /// Solves `limb` for `target` on the rest pose (hint: every servo at 0).
    pub fn new(
        config: &Puppet,
        limb: Limb,
        target: DVec3,
        swivel_rad: Option<f64>,
    ) -> Result<IkReport, IkError> {
        let solver = LimbSolver::new(config, limb)?;
        let rest = config.body.frames(&Pose::rest());
        let mut angles = vec![0.0; config.servos.len()];
        let goal = match swivel_rad {
            Some(phi) => Goal::at(target).with_swivel(phi),
            None => Goal::at(target),
        };
        let sol = solver.solve(&rest, &goal, &mut angles);

        let mut ticks: Vec<i32> = config.servos.iter().map(|s| s.offset_ticks).collect();
        let mut servos = Vec::new();
        let mut joints: BTreeMap<&'static str, Vec<f64>> = BTreeMap::new();
        let (_, _, end) = limb.joints();
        let mut pose = Pose::rest();
        pose_from_servo_angles(config, &angles, &mut pose);
        let solved = config.body.frames(&pose);
        let effector = solved.position(end);
        let mut bound = 0.0;
        for i in solver.servos() {
            let s = &config.servos[i];
            let (lo, hi) = s.limit_ticks();
            let t = s.ticks_from_angle(angles[i]).clamp(lo, hi);
            ticks[i] = i32::try_from(t).expect("limit ticks fit the servo's range");
            servos.push(ServoGoal { id: s.id, joint: s.joint.name(), angle_rad: angles[i], goal_ticks: t });
            joints.entry(s.joint.name()).or_default().push(angles[i]);
            bound += PI / f64::from(s.model.ticks_per_rev()) * (solved.position(s.joint) - effector).length();
        }
        let (root, middle, _) = limb.joints();
        for j in [root, middle, end] {
            joints.entry(j.name()).or_default();
        }
        let mut tick_angles = vec![0.0; config.servos.len()];
        angles_from_ticks(config, &ticks, &mut tick_angles);
        pose_from_servo_angles(config, &tick_angles, &mut pose);
        let fk_point = config.body.frames(&pose).position(end);
        Ok(IkReport {
            puppet: config.name.clone(),
            limb: limb.name(),
            target: target.to_array(),
            effector: end.name(),
            reached: sol.reached,
            shortfall_m: sol.shortfall_m,
            target_distance_m: sol.target_distance_m,
            reach_m: sol.reach_m,
            swivel_rad: sol.swivel_rad(),
            swivel_wanted_rad: sol.swivel_wanted_rad(),
            swivel_forced: sol.swivel_forced,
            swivel_limited: sol.swivel_limited,
            clamped: sol.clamped,
            joints,
            servos,
            fk_point: fk_point.to_array(),
            solver_error_m: sol.position_error_m,
            fk_error_m: (fk_point - target).length(),
            quantisation_bound_m: bound,
            error: sol.error().map(|e| e.to_string()),
        })
    }

    /// The human-readable table.
    #[must_use]
    pub fn to_table(&self) -> String {
        let mut out = String::new();
        let [x, y, z] = self.target;
        let _ = writeln!(
            out,
            "{} {}: target ({x:.4}, {y:.4}, {z:.4}) m for {}, {:.4} m from the root (reach {:.4} m)",
            self.puppet, self.limb, self.effector, self.target_distance_m, self.reach_m
        );
        let swivel = if self.swivel_forced {
            format!("swivel {:.1}° (set by the servos)", self.swivel_rad.to_degrees())
        } else {
            format!(
                "swivel {:.1}° (wanted {:.1}°{})",
                self.swivel_rad.to_degrees(),
                self.swivel_wanted_rad.to_degrees(),
                if self.swivel_limited { ", moved by limits" } else { "" }
            )
        };
        let short = if self.shortfall_m > 0.0 {
            format!(", short by {:.4} m", self.shortfall_m)
        } else {
            String::new()
        };
        let _ = writeln!(out, "reached: {}{short}, {swivel}", if self.reached { "yes" } else { "no" });
        let _ = writeln!(
            out,
            "{:>4}  {:<16}  {:>10}  {:>9}  {:>5}",
            "id", "joint", "angle_deg", "angle_rad", "ticks"
        );
        for s in &self.servos {
            let _ = writeln!(
                out,
                "{:>4}  {:<16}  {:>10.3}  {:>9.5}  {:>5}",
                s.id,
                s.joint,
                s.angle_rad.to_degrees(),
                s.angle_rad,
                s.goal_ticks
            );
        }
        let [x, y, z] = self.fk_point;
        let _ = writeln!(
            out,
            "FK of the ticks: ({x:.4}, {y:.4}, {z:.4}) m, {:.3} mm from the target (rounding to ticks may cost up to {:.3} mm)",
            self.fk_error_m * 1e3,
            self.quantisation_bound_m * 1e3
        );
        out
    }
}

/// Parses `X,Y,Z` (metres) for `--target`.
pub fn parse_point(text: &str) -> Result<DVec3, String> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    let [x, y, z] = parts[..] else {
        return Err(format!("`{text}` is not X,Y,Z: three comma-separated numbers, metres"));
    };
    let mut v = [0.0; 3];
    for (out, p) in v.iter_mut().zip([x, y, z]) {
        *out = p
            .parse::<f64>()
            .ok()
            .filter(|f| f.is_finite())
            .ok_or_else(|| format!("`{p}` in `{text}` is not a finite number"))?;
    }
    Ok(DVec3::from_array(v))
}

/// Parses `--swivel`: radians, a finite number (NaN would slip through every comparison).
pub fn parse_swivel(text: &str) -> Result<f64, String> {
    text.trim()
        .parse::<f64>()
        .ok()
        .filter(|f| f.is_finite())
        .ok_or_else(|| format!("`{text}` is not a finite number of radians"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_parse_and_bad_ones_say_why() {
        assert_eq!(parse_point("0.2,-1.0, 0.3"), Ok(DVec3::new(0.2, -1.0, 0.3)));
        assert!(parse_point("1,2").unwrap_err().contains("X,Y,Z"));
        assert!(parse_point("1,x,2").unwrap_err().contains("`x`"));
        assert!(parse_point("1,inf,2").is_err());
        assert_eq!(parse_swivel("-0.4"), Ok(-0.4));
        for bad in ["nan", "inf", "-inf", "x"] {
            assert!(parse_swivel(bad).unwrap_err().contains(&format!("`{bad}` is not a finite number")));
        }
    }

    #[test]
    fn report_ticks_are_within_limits_and_fk_within_the_bound() {
        let config = crate::config::PuppetFile::default_puppet(None).unwrap().puppet;
        let target = DVec3::new(0.25, 1.1, 0.25);
        let r = IkReport::new(&config, Limb::LArm, target, None).unwrap();
        assert!(r.reached, "{}", r.to_table());
        assert_eq!(r.servos.iter().map(|s| s.id).collect::<Vec<_>>(), [1, 2, 3, 4]);
        assert!(r.fk_error_m <= r.quantisation_bound_m + 1e-4, "{}", r.to_table());
        assert!(r.quantisation_bound_m > 0.0);
        for s in &r.servos {
            let spec = config.servo(s.id).unwrap();
            let (lo, hi) = spec.limit_ticks();
            assert!((lo..=hi).contains(&s.goal_ticks));
        }
        assert_eq!(r.joints["l_shoulder"].len(), 3);
        assert!(r.joints["l_radiocarpal"].is_empty());
        assert!(r.to_table().contains("FK of the ticks"));
    }
}
