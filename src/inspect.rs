//! What `flinch check` and `flinch skeleton` print: serializable reports and their tables.
//!
//! The JSON is the documented interface for external tools: joint centres are world positions
//! at rest (metres, humanoid frame), joint frames at rest are aligned with the humanoid frame,
//! and a servo's joint angle is `sign × (ticks − offset_ticks) × 2π / ticks_per_rev`.

use std::fmt::Write as _;

use serde::Serialize;

use crate::proximity::BodyVolumes;
use crate::puppet::Puppet;
use crate::settings::RunSettings;
use crate::skeleton::{Joint, Segment, Skeleton, SkeletonSource};

/// One joint of the puppet's LOA-1 body.
#[derive(Debug, Clone, Serialize)]
pub struct JointReport {
    /// Canonical HAnim 2.0 name.
    pub name: &'static str,
    /// The parent joint in the body's tree (canonical name); null for `humanoid_root`.
    pub parent: Option<&'static str>,
    /// World centre at rest, metres.
    pub center: [f64; 3],
    /// Servo IDs driving it, proximal-first (empty = passive).
    pub servos: Vec<u8>,
    /// True when the model lacks this joint and it was placed at its default offset.
    pub synthesized: bool,
}

/// One servo of the puppet.
#[derive(Debug, Clone, Serialize)]
pub struct ServoReport {
    /// Dynamixel ID, 0–252.
    pub id: u8,
    /// The servo model's name (`XM430-W350`, …).
    pub model: &'static str,
    /// The model's Dynamixel model number (control table address 0).
    pub model_number: u16,
    /// The LOA-1 joint it drives (canonical name).
    pub joint: &'static str,
    /// Rotation axis in the joint's rest frame (aligned with the humanoid frame), unit length.
    pub axis: [f64; 3],
    /// +1 when increasing ticks turn the joint positively about `axis`, −1 otherwise.
    pub sign: i8,
    /// Tick reading at which the joint angle is zero.
    pub offset_ticks: i32,
    /// Ticks in one full turn of the servo.
    pub ticks_per_rev: u32,
    /// Lower joint angle limit, radians.
    pub min_rad: f64,
    /// Upper joint angle limit, radians.
    pub max_rad: f64,
    /// The limits in ticks, low <= high.
    pub min_ticks: i64,
    /// The higher of the two limits, ticks.
    pub max_ticks: i64,
    /// Largest joint speed the controller may command, rad/s.
    pub velocity_limit_rad_s: f64,
}

/// One LOA-1 segment of the puppet's body.
#[derive(Debug, Clone, Serialize)]
pub struct SegmentReport {
    /// The segment's LOA-1 name (`l_thigh`, …).
    pub name: &'static str,
    /// The joint that moves it (canonical name).
    pub joint: &'static str,
    /// The radius of its collision capsule, metres.
    pub radius_m: f64,
    /// The ends of the capsule's core at rest, world positions in metres (the capsule moves with
    /// its joint: posed, a point `p` is at `p_j + R_j · (p − c_j)`).
    pub capsule: [[f64; 3]; 2],
}

/// The servo bus a puppet is run on.
#[derive(Debug, Clone, Serialize)]
pub struct BusReport {
    /// The serial port (`/dev/ttyUSB0`, …).
    pub port: String,
    /// The bus speed, bits per second.
    pub baud_rate: u32,
    /// The servos' return delay, microseconds.
    pub return_delay_us: u32,
    /// The IDs of the servos on it.
    pub servos: Vec<u8>,
}

/// `flinch check --json`.
#[derive(Debug, Clone, Serialize)]
pub struct CheckReport {
    /// The puppet's name.
    pub puppet: String,
    /// The puppet file it was read from.
    pub file: String,
    /// `builtin` or the model file path.
    pub skeleton: String,
    /// The control rate, hertz.
    pub rate_hz: f64,
    /// The servo buses, in bus order.
    pub buses: Vec<BusReport>,
    /// The 18 LOA-1 joints, parents before children.
    pub joints: Vec<JointReport>,
    /// The servos, in file order.
    pub servos: Vec<ServoReport>,
    /// LOA-1 joints no servo drives, kept at rest (canonical names).
    pub passive_joints: Vec<&'static str>,
    /// The 18 LOA-1 segments, in [`Segment::ALL`] order.
    pub segments: Vec<SegmentReport>,
    /// A fault in the model file's segment geometry (`line:column: what`): the skeleton is fine,
    /// but `segment_geometry = "model"` would fail. `null` when there is none.
    pub segment_geometry_fault: Option<String>,
}

fn source_label(source: &SkeletonSource) -> String {
    match source {
        SkeletonSource::Builtin => "builtin".to_owned(),
        SkeletonSource::File(p) => p.display().to_string(),
    }
}

impl CheckReport {
    /// The report of a validated puppet and its run settings.
    #[must_use]
    pub fn new(config: &Puppet, settings: &RunSettings) -> CheckReport {
        let body = &config.body;
        let joints = body
            .order()
            .iter()
            .map(|&j| JointReport {
                name: j.name(),
                parent: body.parent(j).map(Joint::name),
                center: body.rest_center(j).to_array(),
                servos: config.servos_of(j).map(|s| s.id).collect(),
                synthesized: body.is_synthesized(j),
            })
            .collect();
        let servos = config
            .servos
            .iter()
            .map(|s| {
                let (min_ticks, max_ticks) = s.limit_ticks();
                ServoReport {
                    id: s.id,
                    model: s.model.name(),
                    model_number: s.model.model_number(),
                    joint: s.joint.name(),
                    axis: s.axis.to_array(),
                    sign: s.sign,
                    offset_ticks: s.offset_ticks,
                    ticks_per_rev: s.model.ticks_per_rev(),
                    min_rad: s.min_rad,
                    max_rad: s.max_rad,
                    min_ticks,
                    max_ticks,
                    velocity_limit_rad_s: s.velocity_limit_rad_s,
                }
            })
            .collect();
        let volumes = BodyVolumes::from_puppet(config);
        let segments = Segment::ALL
            .into_iter()
            .map(|s| {
                let (c, center) = (volumes.local_capsule(s), config.body.rest_center(s.joint()));
                SegmentReport {
                    name: s.name(),
                    joint: s.joint().name(),
                    radius_m: config.radius_m[s.index()],
                    capsule: [(c.a + center).to_array(), (c.b + center).to_array()],
                }
            })
            .collect();
        CheckReport {
            puppet: config.name.clone(),
            file: config.file.display().to_string(),
            skeleton: source_label(&config.skeleton.source),
            rate_hz: settings.rate_hz,
            buses: settings
                .buses
                .iter()
                .map(|b| BusReport {
                    port: b.port.clone(),
                    baud_rate: b.baud_rate,
                    return_delay_us: b.return_delay_us,
                    servos: b.servos.clone(),
                })
                .collect(),
            joints,
            servos,
            passive_joints: config.passive_joints().into_iter().map(Joint::name).collect(),
            segments,
            segment_geometry_fault: config.skeleton.geometry_error.as_ref().map(ToString::to_string),
        }
    }

    /// The human-readable table.
    #[must_use]
    pub fn to_table(&self) -> String {
        let mut out = String::new();
        let _ = writeln!(
            out,
            "puppet {} ({}): skeleton {}, {}, {} Hz, {} servos",
            self.puppet,
            self.file,
            self.skeleton,
            match &self.buses[..] {
                [b] => format!("bus {} at {} baud", b.port, b.baud_rate),
                buses => buses
                    .iter()
                    .enumerate()
                    .map(|(i, b)| format!(
                        "bus {i} {} at {} baud ({} servos)",
                        b.port,
                        b.baud_rate,
                        b.servos.len()
                    ))
                    .collect::<Vec<_>>()
                    .join(", "),
            },
            self.rate_hz,
            self.servos.len()
        );
        if let Some(fault) = &self.segment_geometry_fault {
            let _ = writeln!(
                out,
                "warning: the model's segment geometry is faulty at {}:{fault}; the skeleton is \
                 fine, but segment_geometry = \"model\" would fail",
                self.skeleton
            );
        }
        let _ = writeln!(
            out,
            "\n{:>3}  {:<10}  {:<24}  {:<20}  {:>4}  {:>6}  {:>8}  {:>8}  {:>9}  {:>9}  {:>8}",
            "id",
            "model",
            "joint",
            "axis",
            "sign",
            "offset",
            "min °",
            "max °",
            "min tick",
            "max tick",
            "max °/s"
        );
        for s in &self.servos {
            let axis = format!("({:.3}, {:.3}, {:.3})", s.axis[0], s.axis[1], s.axis[2]);
            let _ = writeln!(
                out,
                "{:>3}  {:<10}  {:<24}  {:<20}  {:>+4}  {:>6}  {:>8.1}  {:>8.1}  {:>9}  {:>9}  {:>8.1}",
                s.id,
                s.model,
                s.joint,
                axis,
                s.sign,
                s.offset_ticks,
                s.min_rad.to_degrees(),
                s.max_rad.to_degrees(),
                s.min_ticks,
                s.max_ticks,
                s.velocity_limit_rad_s.to_degrees()
            );
        }
        let _ = writeln!(out, "\npassive joints (kept at rest): {}", self.passive_joints.join(", "));
        let synthesized: Vec<_> = self.joints.iter().filter(|j| j.synthesized).map(|j| j.name).collect();
        if !synthesized.is_empty() {
            let _ = writeln!(
                out,
                "not in the model, placed at their default offsets: {}",
                synthesized.join(", ")
            );
        }
        out
    }
}

/// One joint of `flinch skeleton`.
#[derive(Debug, Clone, Serialize)]
pub struct SkeletonJointReport {
    /// As spelled in the model file.
    pub name: String,
    /// Canonical HAnim 2.0 name (null when the name is not an H-Anim joint).
    pub canonical: Option<&'static str>,
    /// The parent as spelled in the file.
    pub parent: Option<String>,
    /// The parent's canonical HAnim 2.0 name (null for the root, or a parent that is not an
    /// H-Anim joint).
    pub parent_canonical: Option<&'static str>,
    /// World centre at rest, metres.
    pub center: [f64; 3],
    /// Whether the joint is one of the 18 LOA-1 joints.
    pub loa1: bool,
    /// For LOA-1 joints, the nearest LOA-1 ancestor (canonical name).
    pub loa1_parent: Option<&'static str>,
    /// 1-based line of the joint in the file (0 for the built-in body).
    pub line: u32,
    /// 1-based column of the joint in the file, in characters (0 for the built-in body).
    pub column: u32,
}

/// `flinch skeleton --json`.
#[derive(Debug, Clone, Serialize)]
pub struct SkeletonReport {
    /// The humanoid's name in the model file (may be empty).
    pub model: String,
    /// `builtin` or the model file path.
    pub file: String,
    /// Every joint of the model, parents before children.
    pub joints: Vec<SkeletonJointReport>,
    /// LOA-1 joints the model lacks.
    pub missing_loa1: Vec<&'static str>,
}

impl SkeletonReport {
    /// The report of a skeleton.
    #[must_use]
    pub fn new(skeleton: &Skeleton) -> SkeletonReport {
        let joints = skeleton
            .joints
            .iter()
            .enumerate()
            .map(|(i, j)| {
                let parent = j.parent.map(|p| &skeleton.joints[p]);
                SkeletonJointReport {
                    name: j.name.clone(),
                    canonical: j.canonical,
                    parent: parent.map(|p| p.name.clone()),
                    parent_canonical: parent.and_then(|p| p.canonical),
                    center: j.center.to_array(),
                    loa1: j.loa1.is_some(),
                    loa1_parent: j.loa1.and(skeleton.loa1_ancestor(i)).map(Joint::name),
                    line: j.pos.line,
                    column: j.pos.column,
                }
            })
            .collect();
        SkeletonReport {
            model: skeleton.name.clone(),
            file: source_label(&skeleton.source),
            joints,
            missing_loa1: skeleton.missing_loa1().into_iter().map(Joint::name).collect(),
        }
    }

    /// The human-readable table.
    #[must_use]
    pub fn to_table(&self) -> String {
        let mut out = String::new();
        let _ = writeln!(out, "model {:?} ({}): {} joints", self.model, self.file, self.joints.len());
        let _ = writeln!(
            out,
            "\n{:<28}  {:<36}  {:<28}  {:>9}  {:>9}  {:>9}  LOA-1",
            "name", "HAnim 2.0 name", "parent", "x m", "y m", "z m"
        );
        for j in &self.joints {
            let _ = writeln!(
                out,
                "{:<28}  {:<36}  {:<28}  {:>9.4}  {:>9.4}  {:>9.4}  {}",
                j.name,
                j.canonical.unwrap_or("-"),
                j.parent.as_deref().unwrap_or("-"),
                j.center[0],
                j.center[1],
                j.center[2],
                if j.loa1 { "yes" } else { "" }
            );
        }
        if !self.missing_loa1.is_empty() {
            let _ = writeln!(out, "\nLOA-1 joints missing: {}", self.missing_loa1.join(", "));
        }
        out
    }
}
