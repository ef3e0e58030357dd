//! The puppet configuration: TOML → raw serde structs (`raw`) → a validated [`Config`].
//!
//! A puppet file names its skeleton, its bus, its control rate, body radii and its servo table.
//! A joint's servos are listed proximal-first; that order is the joint's Euler decomposition.

mod error;
mod raw;
pub mod scenario;
pub mod source;

use std::path::{Path, PathBuf};

use glam::DVec3;

pub use error::{ConfigError, ConfigErrorKind};
use raw::{RawPuppet, RawServo};
use source::{KeyPath, SourceMap, line_col};

use crate::ik::{IkConfig, SwivelTable};
use crate::servo::{Model, ServoSpec, model::VELOCITY_UNIT_RPM, model::rpm_to_rad_s};
use crate::skeleton::{Body, JOINT_COUNT, Joint, Limb, Segment, SegmentGeometry, Skeleton};

/// The default puppet, compiled in so `flinch check` works from any directory.
pub const DEFAULT_PUPPET_TOML: &str = include_str!("../../config/loa1-puppet.toml");
/// The name the default puppet's errors are reported under.
pub const DEFAULT_PUPPET_PATH: &str = "config/loa1-puppet.toml";

/// Baud rates the X-series Baud Rate register (8) can select.
pub const X_SERIES_BAUD_RATES: [u32; 8] =
    [9_600, 57_600, 115_200, 1_000_000, 2_000_000, 3_000_000, 4_000_000, 4_500_000];

/// The serial bus.
#[derive(Debug, Clone, PartialEq)]
pub struct BusConfig {
    /// Serial device, e.g. `/dev/ttyUSB0`.
    pub port: String,
    pub baud_rate: u32,
    /// Return Delay Time to program into every servo, µs (even, 0–508).
    pub return_delay_us: u32,
}

/// What an e-stop does to the servos.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EstopMode {
    /// Hold the last commanded pose with torque on.
    Hold,
    /// Turn torque off (the puppet goes limp).
    TorqueOff,
}

/// What repeated failed reads lead to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReadFailurePolicy {
    /// Keep the last commanded pose until reads recover, then ramp on.
    Hold,
    /// Turn torque off until reads recover.
    TorqueOff,
    /// End the run (ramp to rest, torque off).
    Stop,
}

/// What a servo Alert (latched hardware error) leads to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AlertPolicy {
    /// That servo goes limp (until `reset`); the others carry on.
    ServoLimp,
    /// Every servo goes limp.
    AllLimp,
    /// End the run.
    Stop,
    /// Reboot the servo (clears the error), run its start-up again and ramp it on from where it
    /// is; after `max` reboots within `window_s`, it stays limp like `servo_limp`.
    Reboot { max: u32, window_s: f64 },
}

/// Reboots per servo within the window, by default (`alert_reboots`, `alert_reboot_window_s`).
pub const DEFAULT_ALERT_REBOOTS: u32 = 3;
pub const DEFAULT_ALERT_REBOOT_WINDOW_S: f64 = 300.0;

/// Safety settings (`[safety]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Safety {
    /// Fraction of each velocity limit used while ramping from the measured pose at start.
    pub start_speed: f64,
    pub estop: EstopMode,
    /// Time allowed to ramp to rest after a signal, before torque goes off.
    pub shutdown_time_s: f64,
    /// Consecutive failed reads before `on_read_failure` applies.
    pub max_failed_reads: u32,
    pub on_read_failure: ReadFailurePolicy,
    pub on_alert: AlertPolicy,
    /// Bus Watchdog period programmed into the servos; 0 = off.
    pub watchdog_ms: u32,
    /// A servo with torque on this far from its last delivered goal (rad) …
    pub tracking_error_rad: f64,
    /// … for this long (s) is checked: Bus Watchdog, Hardware Error Status, Torque Enable.
    pub tracking_time_s: f64,
    /// How often a vanished port is opened again (s) …
    pub reconnect_interval_s: f64,
    /// … and for how long before the run ends with `bus_lost` (s; 0: at once).
    pub reconnect_timeout_s: f64,
}

/// Periods per Bus Watchdog the control rate must allow, so a late cycle or two never trips it.
pub const WATCHDOG_PERIODS: f64 = 3.0;

impl Default for Safety {
    fn default() -> Self {
        Safety {
            start_speed: 0.25,
            estop: EstopMode::Hold,
            shutdown_time_s: 2.0,
            max_failed_reads: 5,
            on_read_failure: ReadFailurePolicy::Hold,
            on_alert: AlertPolicy::ServoLimp,
            watchdog_ms: 200,
            tracking_error_rad: 20f64.to_radians(),
            tracking_time_s: 0.3,
            reconnect_interval_s: 0.5,
            reconnect_timeout_s: 10.0,
        }
    }
}

impl Safety {
    /// Why `rate_hz` is too slow for the Bus Watchdog (its period is not well inside it), if it is.
    #[must_use]
    pub fn rate_too_slow_for_watchdog(&self, rate_hz: f64) -> Option<String> {
        if self.watchdog_ms == 0 {
            return None;
        }
        let period_ms = 1000.0 / rate_hz;
        (f64::from(self.watchdog_ms) < WATCHDOG_PERIODS * period_ms).then(|| {
            format!(
                "at {rate_hz} Hz a cycle takes {period_ms:.1} ms, but the servos' Bus Watchdog \
                 (safety.watchdog_ms = {} ms) must span at least {WATCHDOG_PERIODS} cycles, or a late \
                 cycle makes every servo ignore its goals: use a rate of at least {:.1} Hz, or raise \
                 safety.watchdog_ms to at least {:.0} ms (0 turns the watchdog off)",
                self.watchdog_ms,
                WATCHDOG_PERIODS * 1000.0 / f64::from(self.watchdog_ms),
                (WATCHDOG_PERIODS * period_ms / 20.0).ceil() * 20.0,
            )
        })
    }
}

/// Real-time settings of the control thread (`[control]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Realtime {
    pub priority: Option<u8>,
    pub cpu: Option<usize>,
    pub lock_memory: bool,
}

/// A segment's surface mesh (`[body.mesh]`): an OBJ file placed in the humanoid frame at rest.
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentMesh {
    pub segment: Segment,
    pub file: PathBuf,
    pub scale: f64,
    pub translation: DVec3,
}

/// Up to three servos driving one joint, proximal-first (indices into [`Config::servos`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct JointServos {
    idx: [usize; 3],
    len: usize,
}

impl JointServos {
    #[must_use]
    pub fn as_slice(&self) -> &[usize] {
        &self.idx[..self.len]
    }

    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

/// A validated puppet.
#[derive(Debug, Clone)]
pub struct Config {
    /// The file it was read from.
    pub file: PathBuf,
    pub name: String,
    pub skeleton: Skeleton,
    pub body: Body,
    /// Servos in file order.
    pub servos: Vec<ServoSpec>,
    /// Per LOA-1 joint, its servos proximal-first; empty for passive joints.
    pub joint_servos: [JointServos; JOINT_COUNT],
    pub bus: BusConfig,
    pub rate_hz: f64,
    pub realtime: Realtime,
    pub safety: Safety,
    /// Capsule radius per LOA-1 segment, metres.
    pub radius_m: [f64; JOINT_COUNT],
    /// Optional surface meshes of segments (scratch targets, the triangle-centre escape).
    pub segment_meshes: Vec<SegmentMesh>,
    /// With `[body] segment_geometry = "model"`: surface meshes from the model file's segment
    /// geometry (humanoid frame at rest, scaled with the skeleton), one per LOA-1 segment that
    /// has some and no `[body.mesh]` entry.
    pub model_segment_meshes: Vec<SegmentGeometry>,
    /// Limb IK swivel tables (`[ik.<limb>]`), natural defaults scaled with the body.
    pub ik: IkConfig,
}

/// Default segment radii for the default (1.75 m) body, metres; scaled with the body.
const DEFAULT_RADIUS_M: [(Segment, f64); JOINT_COUNT] = [
    (Segment::Sacrum, 0.10),
    (Segment::Pelvis, 0.11),
    (Segment::LThigh, 0.075),
    (Segment::LCalf, 0.05),
    (Segment::LHindfoot, 0.04),
    (Segment::LMiddistal, 0.03),
    (Segment::RThigh, 0.075),
    (Segment::RCalf, 0.05),
    (Segment::RHindfoot, 0.04),
    (Segment::RMiddistal, 0.03),
    (Segment::L5, 0.13),
    (Segment::Skull, 0.10),
    (Segment::LUpperarm, 0.045),
    (Segment::LForearm, 0.037),
    (Segment::LHand, 0.04),
    (Segment::RUpperarm, 0.045),
    (Segment::RForearm, 0.037),
    (Segment::RHand, 0.04),
];

/// Axes closer than this to parallel (sine of the angle) cannot make two independent rotations.
const PARALLEL_SINE: f64 = 1e-3;
/// Consecutive axes of a joint must be perpendicular to this (cosine), for the closed-form
/// decomposition of joint rotations onto servo angles.
const PERPENDICULAR_COSINE: f64 = 1e-6;

impl Config {
    /// The built-in default puppet (`config/loa1-puppet.toml`), optionally on another skeleton.
    pub fn default_puppet(skeleton_override: Option<&Path>) -> Result<Config, ConfigError> {
        let base = Path::new(env!("CARGO_MANIFEST_DIR")).join("config");
        Config::parse(DEFAULT_PUPPET_TOML, Path::new(DEFAULT_PUPPET_PATH), &base, skeleton_override)
    }

    /// Reads and validates a puppet file. `skeleton_override` replaces its skeleton source.
    pub fn load(path: &Path, skeleton_override: Option<&Path>) -> Result<Config, ConfigError> {
        let text = read_toml(path)?;
        let base = path.parent().unwrap_or(Path::new("."));
        Config::parse(&text, path, base, skeleton_override)
    }

    /// Validates puppet TOML. Relative model paths resolve against `base_dir`.
    pub fn parse(
        text: &str,
        file: &Path,
        base_dir: &Path,
        skeleton_override: Option<&Path>,
    ) -> Result<Config, ConfigError> {
        let map = SourceMap::new(text);
        let at = |key: KeyPath, kind: ConfigErrorKind| {
            let offset = map.span_of(&key).map_or(0, |s| s.start);
            let (line, column) = line_col(text, offset);
            ConfigError { file: file.to_path_buf(), line, column, key, kind }
        };
        let raw: RawPuppet = deserialize(text, file, &map)?;
        Validator { raw: &raw, file, base_dir, skeleton_override, at: &at }.run()
    }

    /// The servos of a joint, proximal-first.
    pub fn servos_of(&self, joint: Joint) -> impl Iterator<Item = &ServoSpec> {
        self.joint_servos[joint.index()].as_slice().iter().map(|&i| &self.servos[i])
    }

    /// Joints with no servo (kept at rest).
    #[must_use]
    pub fn passive_joints(&self) -> Vec<Joint> {
        Joint::ALL.into_iter().filter(|j| self.joint_servos[j.index()].is_empty()).collect()
    }

    /// The servo with this ID.
    #[must_use]
    pub fn servo(&self, id: u8) -> Option<&ServoSpec> {
        self.servos.iter().find(|s| s.id == id)
    }

    /// Control period, seconds.
    #[must_use]
    pub fn period_s(&self) -> f64 {
        1.0 / self.rate_hz
    }
}

/// Reads a TOML file (a regular file under the TOML size limit).
fn read_toml(path: &Path) -> Result<String, ConfigError> {
    crate::files::read_text(path, crate::files::FileKind::Toml).map_err(|e| ConfigError {
        file: path.to_path_buf(),
        line: 0,
        column: 0,
        key: KeyPath::root(),
        kind: ConfigErrorKind::File(Box::new(e)),
    })
}

/// Deserializes TOML into a raw struct, mapping syntax and schema errors to their position.
fn deserialize<T: serde::de::DeserializeOwned>(
    text: &str,
    file: &Path,
    map: &SourceMap<'_>,
) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|e| {
        let offset = e.span().map_or(0, |s| s.start);
        let (line, column) = line_col(text, offset);
        let message = e.message().to_owned();
        let kind = if toml::de::DeTable::parse(text).is_err() {
            ConfigErrorKind::Syntax(message)
        } else {
            ConfigErrorKind::Schema(message)
        };
        ConfigError { file: file.to_path_buf(), line, column, key: map.path_at(offset), kind }
    })
}

struct Validator<'a, F: Fn(KeyPath, ConfigErrorKind) -> ConfigError> {
    raw: &'a RawPuppet,
    file: &'a Path,
    base_dir: &'a Path,
    skeleton_override: Option<&'a Path>,
    at: &'a F,
}

impl<F: Fn(KeyPath, ConfigErrorKind) -> ConfigError> Validator<'_, F> {
    fn run(&self) -> Result<Config, ConfigError> {
        let at = self.at;
        let root = KeyPath::root();
        let skeleton = self.skeleton()?;
        let body = Body::from_skeleton(&skeleton)
            .map_err(|e| at(root.key("skeleton").key("source"), ConfigErrorKind::Body(e)))?;
        let bus = self.bus()?;
        let rate_hz = self.raw.control.rate_hz.unwrap_or(100.0);
        if !(rate_hz > 0.0 && rate_hz <= 10_000.0) {
            return Err(at(root.key("control").key("rate_hz"), ConfigErrorKind::Rate(rate_hz)));
        }
        if self.raw.servo.is_empty() {
            return Err(at(root, ConfigErrorKind::NoServos));
        }
        let mut servos: Vec<ServoSpec> = Vec::with_capacity(self.raw.servo.len());
        for (i, rs) in self.raw.servo.iter().enumerate() {
            let key = KeyPath::root().key("servo").index(i);
            if let Some(first) = self.raw.servo[..i].iter().position(|o| o.id == rs.id) {
                return Err(at(key.key("id"), ConfigErrorKind::DuplicateId { id: rs.id, first }));
            }
            let spec = self.servo(&key, rs)?;
            if body.is_synthesized(spec.joint) {
                return Err(at(
                    key.key("joint"),
                    ConfigErrorKind::MissingJoint {
                        joint: spec.joint.name(),
                        model: skeleton_label(&skeleton),
                    },
                ));
            }
            servos.push(spec);
        }
        if servos.len() > crate::record::sample::MAX_SERVOS {
            return Err(at(
                root.key("servo"),
                ConfigErrorKind::PuppetTooLarge {
                    count: servos.len(),
                    max: crate::record::sample::MAX_SERVOS,
                },
            ));
        }
        let joint_servos = self.group(&servos)?;
        let radius_m = self.radii(&body)?;
        let realtime = self.realtime()?;
        let safety = self.safety()?;
        if let Some(why) = safety.rate_too_slow_for_watchdog(rate_hz) {
            // Point at whichever of the two the file sets (the rate first).
            let key = if self.raw.control.rate_hz.is_some() || self.raw.safety.watchdog_ms.is_none() {
                root.key("control").key("rate_hz")
            } else {
                root.key("safety").key("watchdog_ms")
            };
            return Err(at(key, ConfigErrorKind::WatchdogRate(why)));
        }
        let segment_meshes = self.meshes()?;
        let model_segment_meshes = self.model_meshes(&skeleton)?;
        let ik = self.ik(&body)?;
        Ok(Config {
            file: self.file.to_path_buf(),
            name: self.raw.name.clone().unwrap_or_else(|| {
                self.file.file_stem().map_or_else(|| "puppet".into(), |s| s.to_string_lossy().into_owned())
            }),
            skeleton,
            body,
            servos,
            joint_servos,
            bus,
            rate_hz,
            realtime,
            safety,
            radius_m,
            ik,
            segment_meshes,
            model_segment_meshes,
        })
    }

    /// `[body] segment_geometry`: the model's segment meshes not overridden by `[body.mesh]`.
    fn model_meshes(&self, skeleton: &Skeleton) -> Result<Vec<SegmentGeometry>, ConfigError> {
        let key = KeyPath::root().key("body").key("segment_geometry");
        match self.raw.body.segment_geometry.as_deref() {
            None | Some("none") => return Ok(Vec::new()),
            Some("model") => {}
            Some(v) => {
                return Err((self.at)(
                    key,
                    ConfigErrorKind::Choice { value: v.into(), choices: "none, model" },
                ));
            }
        }
        if skeleton.source == crate::skeleton::SkeletonSource::Builtin {
            return Err((self.at)(key, ConfigErrorKind::SegmentGeometryBuiltin));
        }
        if let Some(e) = &skeleton.geometry_error {
            let file = match &skeleton.source {
                crate::skeleton::SkeletonSource::File(p) => p.display().to_string(),
                crate::skeleton::SkeletonSource::Builtin => "builtin".into(),
            };
            return Err((self.at)(key, ConfigErrorKind::SegmentGeometryFault(format!("{file}:{e}"))));
        }
        let all = skeleton.segment_geometry();
        if all.is_empty() {
            return Err((self.at)(key, ConfigErrorKind::NoSegmentGeometry(skeleton_label(skeleton))));
        }
        let overridden: Vec<Segment> =
            self.raw.body.mesh.keys().filter_map(|name| Segment::from_name(name)).collect();
        let mut meshes = Vec::new();
        for g in all.into_iter().filter(|g| !overridden.contains(&g.segment)) {
            // Build it now, so a mesh flinch cannot use is reported against this key.
            crate::proximity::TriMesh::new(g.vertices.clone(), g.triangles.clone()).map_err(|e| {
                (self.at)(
                    key.clone(),
                    ConfigErrorKind::Mesh(format!(
                        "segment {} (from {}): {e}",
                        g.segment,
                        g.parts.join(", ")
                    )),
                )
            })?;
            meshes.push(g);
        }
        Ok(meshes)
    }

    fn meshes(&self) -> Result<Vec<SegmentMesh>, ConfigError> {
        let key = KeyPath::root().key("body").key("mesh");
        let mut meshes = Vec::new();
        for (name, m) in &self.raw.body.mesh {
            let k = key.key(name);
            let segment = Segment::from_name(name)
                .ok_or_else(|| (self.at)(k.clone(), ConfigErrorKind::UnknownSegment(name.clone())))?;
            let scale = m.scale.unwrap_or(1.0);
            if !(scale.is_finite() && scale > 0.0) {
                return Err((self.at)(k.key("scale"), ConfigErrorKind::Scale(scale)));
            }
            let file = self.base_dir.join(&m.file);
            // Read it now, so a bad file is reported against this key.
            crate::proximity::obj::read_obj(&file)
                .map_err(|e| (self.at)(k.key("file"), ConfigErrorKind::Mesh(e.to_string())))?;
            meshes.push(SegmentMesh {
                segment,
                file,
                scale,
                translation: DVec3::from_array(m.translation.unwrap_or([0.0; 3])),
            });
        }
        Ok(meshes)
    }

    fn ik(&self, body: &Body) -> Result<IkConfig, ConfigError> {
        let mut ik = IkConfig::natural(body);
        let r = &self.raw.ik;
        for (limb, raw) in Limb::ALL.into_iter().zip([&r.l_arm, &r.r_arm, &r.l_leg, &r.r_leg]) {
            let Some(raw) = raw else { continue };
            let key = KeyPath::root().key("ik").key(limb.name());
            let table: &mut SwivelTable = &mut ik.tables[crate::ik::swivel::limb_index(limb)];
            if let Some(cube) = raw.cube_m {
                if !(cube.is_finite() && cube > 0.0) {
                    return Err((self.at)(
                        key.key("cube_m"),
                        ConfigErrorKind::OutOfRange { value: cube, range: "> 0 m" },
                    ));
                }
                table.cube_m = cube;
            }
            if let Some(values) = &raw.swivel_deg {
                if values.len() != 8 {
                    return Err((self.at)(key.key("swivel_deg"), ConfigErrorKind::SwivelCount(values.len())));
                }
                for (i, &deg) in values.iter().enumerate() {
                    if !deg.is_finite() {
                        return Err((self.at)(
                            key.key("swivel_deg").index(i),
                            ConfigErrorKind::OutOfRange { value: deg, range: "finite degrees" },
                        ));
                    }
                    table.swivel_rad[i] = deg.to_radians();
                }
            }
        }
        Ok(ik)
    }

    fn realtime(&self) -> Result<Realtime, ConfigError> {
        let key = KeyPath::root().key("control");
        let c = &self.raw.control;
        let priority = match c.realtime_priority {
            None => None,
            Some(p @ 1..=99) => Some(p as u8),
            Some(p) => {
                return Err((self.at)(
                    key.key("realtime_priority"),
                    ConfigErrorKind::OutOfRange { value: p as f64, range: "1–99" },
                ));
            }
        };
        let cpu = match c.cpu {
            None => None,
            Some(n) if n >= 0 && (n as usize) < 1024 => Some(n as usize),
            Some(n) => {
                return Err((self.at)(
                    key.key("cpu"),
                    ConfigErrorKind::OutOfRange { value: n as f64, range: "0–1023" },
                ));
            }
        };
        Ok(Realtime { priority, cpu, lock_memory: c.lock_memory.unwrap_or(false) })
    }

    fn safety(&self) -> Result<Safety, ConfigError> {
        let key = KeyPath::root().key("safety");
        let r = &self.raw.safety;
        let d = Safety::default();
        let at = self.at;
        let start_speed = r.start_speed.unwrap_or(d.start_speed);
        if !(start_speed > 0.0 && start_speed <= 1.0) {
            return Err(at(
                key.key("start_speed"),
                ConfigErrorKind::OutOfRange { value: start_speed, range: "(0, 1]" },
            ));
        }
        let estop = match r.estop.as_deref() {
            None => d.estop,
            Some("hold") => EstopMode::Hold,
            Some("torque_off") => EstopMode::TorqueOff,
            Some(v) => {
                return Err(at(
                    key.key("estop"),
                    ConfigErrorKind::Choice { value: v.into(), choices: "hold, torque_off" },
                ));
            }
        };
        let shutdown_time_s = r.shutdown_time_s.unwrap_or(d.shutdown_time_s);
        if !(shutdown_time_s.is_finite() && (0.0..=60.0).contains(&shutdown_time_s)) {
            return Err(at(
                key.key("shutdown_time_s"),
                ConfigErrorKind::OutOfRange { value: shutdown_time_s, range: "0–60 s" },
            ));
        }
        let max_failed_reads = match r.max_failed_reads {
            None => d.max_failed_reads,
            Some(n @ 1..=100_000) => n as u32,
            Some(n) => {
                return Err(at(
                    key.key("max_failed_reads"),
                    ConfigErrorKind::OutOfRange { value: n as f64, range: "1–100000" },
                ));
            }
        };
        let on_read_failure = match r.on_read_failure.as_deref() {
            None => d.on_read_failure,
            Some("hold") => ReadFailurePolicy::Hold,
            Some("torque_off") => ReadFailurePolicy::TorqueOff,
            Some("stop") => ReadFailurePolicy::Stop,
            Some(v) => {
                return Err(at(
                    key.key("on_read_failure"),
                    ConfigErrorKind::Choice { value: v.into(), choices: "hold, torque_off, stop" },
                ));
            }
        };
        let alert_reboots = match r.alert_reboots {
            None => DEFAULT_ALERT_REBOOTS,
            Some(n @ 1..=100) => n as u32,
            Some(n) => {
                return Err(at(
                    key.key("alert_reboots"),
                    ConfigErrorKind::OutOfRange { value: n as f64, range: "1–100" },
                ));
            }
        };
        let window_s = r.alert_reboot_window_s.unwrap_or(DEFAULT_ALERT_REBOOT_WINDOW_S);
        if !(window_s.is_finite() && window_s > 0.0 && window_s <= 86_400.0) {
            return Err(at(
                key.key("alert_reboot_window_s"),
                ConfigErrorKind::OutOfRange { value: window_s, range: "(0, 86400] s" },
            ));
        }
        let on_alert = match r.on_alert.as_deref() {
            None => d.on_alert,
            Some("servo_limp") => AlertPolicy::ServoLimp,
            Some("all_limp") => AlertPolicy::AllLimp,
            Some("stop") => AlertPolicy::Stop,
            Some("reboot") => AlertPolicy::Reboot { max: alert_reboots, window_s },
            Some(v) => {
                return Err(at(
                    key.key("on_alert"),
                    ConfigErrorKind::Choice {
                        value: v.into(),
                        choices: "servo_limp, all_limp, stop, reboot",
                    },
                ));
            }
        };
        if !matches!(on_alert, AlertPolicy::Reboot { .. }) {
            for (name, set) in [
                ("alert_reboots", r.alert_reboots.is_some()),
                ("alert_reboot_window_s", r.alert_reboot_window_s.is_some()),
            ] {
                if set {
                    return Err(at(key.key(name), ConfigErrorKind::OnlyWithRebootPolicy));
                }
            }
        }
        let tracking_error_deg = r.tracking_error_deg.unwrap_or(d.tracking_error_rad.to_degrees());
        if !(tracking_error_deg.is_finite() && tracking_error_deg > 0.0 && tracking_error_deg <= 180.0) {
            return Err(at(
                key.key("tracking_error_deg"),
                ConfigErrorKind::OutOfRange { value: tracking_error_deg, range: "(0, 180] °" },
            ));
        }
        let tracking_time_s = match r.tracking_time_ms {
            None => d.tracking_time_s,
            Some(n @ 1..=60_000) => n as f64 / 1000.0,
            Some(n) => {
                return Err(at(
                    key.key("tracking_time_ms"),
                    ConfigErrorKind::OutOfRange { value: n as f64, range: "1–60000 ms" },
                ));
            }
        };
        let reconnect_interval_s = match r.reconnect_interval_ms {
            None => d.reconnect_interval_s,
            Some(n @ 10..=60_000) => n as f64 / 1000.0,
            Some(n) => {
                return Err(at(
                    key.key("reconnect_interval_ms"),
                    ConfigErrorKind::OutOfRange { value: n as f64, range: "10–60000 ms" },
                ));
            }
        };
        let reconnect_timeout_s = r.reconnect_timeout_s.unwrap_or(d.reconnect_timeout_s);
        if !(reconnect_timeout_s.is_finite() && (0.0..=3600.0).contains(&reconnect_timeout_s)) {
            return Err(at(
                key.key("reconnect_timeout_s"),
                ConfigErrorKind::OutOfRange { value: reconnect_timeout_s, range: "0–3600 s" },
            ));
        }
        let watchdog_ms = match r.watchdog_ms {
            None => d.watchdog_ms,
            Some(n @ 0..=2540) => n as u32,
            Some(n) => {
                return Err(at(
                    key.key("watchdog_ms"),
                    ConfigErrorKind::OutOfRange {
                        value: n as f64,
                        range: "0–2540 ms (20 ms units, at most 127)",
                    },
                ));
            }
        };
        Ok(Safety {
            start_speed,
            estop,
            shutdown_time_s,
            max_failed_reads,
            on_read_failure,
            on_alert,
            watchdog_ms,
            tracking_error_rad: tracking_error_deg.to_radians(),
            tracking_time_s,
            reconnect_interval_s,
            reconnect_timeout_s,
        })
    }

    fn skeleton(&self) -> Result<Skeleton, ConfigError> {
        let key = KeyPath::root().key("skeleton").key("source");
        let scale_key = KeyPath::root().key("skeleton").key("scale");
        let scale = self.raw.skeleton.scale.unwrap_or(1.0);
        if !(scale.is_finite() && scale > 0.0) {
            return Err((self.at)(scale_key, ConfigErrorKind::Scale(scale)));
        }
        let path = match (self.skeleton_override, self.raw.skeleton.source.as_deref()) {
            (Some(p), _) => p.to_path_buf(),
            (None, None | Some("builtin")) => return Ok(Skeleton::builtin().scaled(scale)),
            (None, Some(rel)) => self.base_dir.join(rel),
        };
        let skeleton = Skeleton::from_file(&path).map_err(|e| (self.at)(key, ConfigErrorKind::Model(e)))?;
        Ok(skeleton.scaled(scale))
    }

    fn bus(&self) -> Result<BusConfig, ConfigError> {
        let key = KeyPath::root().key("bus");
        let b = &self.raw.bus;
        let baud = b.baud_rate.unwrap_or(1_000_000);
        let baud_rate = u32::try_from(baud)
            .ok()
            .filter(|r| X_SERIES_BAUD_RATES.contains(r))
            .ok_or_else(|| (self.at)(key.key("baud_rate"), ConfigErrorKind::BaudRate(baud)))?;
        let delay = b.return_delay_us.unwrap_or(0);
        if !(0..=508).contains(&delay) || delay % 2 != 0 {
            return Err((self.at)(key.key("return_delay_us"), ConfigErrorKind::ReturnDelay(delay)));
        }
        Ok(BusConfig {
            port: b.port.clone().unwrap_or_else(|| "/dev/ttyUSB0".into()),
            baud_rate,
            return_delay_us: delay as u32,
        })
    }

    fn servo(&self, key: &KeyPath, rs: &RawServo) -> Result<ServoSpec, ConfigError> {
        let at = self.at;
        let id = u8::try_from(rs.id)
            .ok()
            .filter(|&id| id <= 252)
            .ok_or_else(|| at(key.key("id"), ConfigErrorKind::IdOutOfRange(rs.id)))?;
        let model: Model = rs
            .model
            .parse()
            .map_err(|_| at(key.key("model"), ConfigErrorKind::UnknownModel(rs.model.clone())))?;
        let joint = match crate::skeleton::names::canonical(&rs.joint) {
            None => {
                return Err(at(key.key("joint"), ConfigErrorKind::UnknownJoint(rs.joint.clone())));
            }
            Some(c) => Joint::from_canonical(c).ok_or_else(|| {
                at(key.key("joint"), ConfigErrorKind::NotLoa1 { name: rs.joint.clone(), canonical: c })
            })?,
        };
        let axis = match rs.axis[..] {
            [x, y, z] => DVec3::new(x, y, z),
            _ => {
                return Err(at(key.key("axis"), ConfigErrorKind::AxisArity(rs.axis.len())));
            }
        };
        if !(axis.is_finite() && axis.length() > 1e-9) {
            return Err(at(key.key("axis"), ConfigErrorKind::ZeroAxis(axis.x, axis.y, axis.z)));
        }
        let sign = rs.sign.unwrap_or(1);
        if sign != 1 && sign != -1 {
            return Err(at(key.key("sign"), ConfigErrorKind::BadSign(sign)));
        }
        let max_ticks = model.max_position_ticks();
        let offset = rs.offset_ticks.unwrap_or(i64::from(model.ticks_per_rev() / 2));
        if !(0..=i64::from(max_ticks)).contains(&offset) {
            return Err(at(
                key.key("offset_ticks"),
                ConfigErrorKind::OffsetOutOfRange { value: offset, max: max_ticks },
            ));
        }
        if rs.min_deg > rs.max_deg || !rs.min_deg.is_finite() || !rs.max_deg.is_finite() {
            return Err(at(
                key.key("min_deg"),
                ConfigErrorKind::MinAboveMax { min: rs.min_deg, max: rs.max_deg },
            ));
        }
        let max_units = model.velocity_limit_register_max();
        let max_deg_s = rpm_to_rad_s(f64::from(max_units) * VELOCITY_UNIT_RPM).to_degrees();
        let vel = rs.velocity_limit_deg_s.unwrap_or_else(|| model.max_speed_rad_s().to_degrees());
        if !(vel > 0.0 && vel <= max_deg_s) {
            return Err(at(
                key.key("velocity_limit_deg_s"),
                ConfigErrorKind::VelocityLimit { value: vel, max: max_deg_s, model: model.name() },
            ));
        }
        let spec = ServoSpec {
            id,
            model,
            joint,
            axis: axis.normalize(),
            sign: sign as i8,
            offset_ticks: offset as i32,
            min_rad: rs.min_deg.to_radians(),
            max_rad: rs.max_deg.to_radians(),
            velocity_limit_rad_s: vel.to_radians(),
        };
        for (name, deg, rad) in [("min_deg", rs.min_deg, spec.min_rad), ("max_deg", rs.max_deg, spec.max_rad)]
        {
            let ticks = spec.ticks_from_angle(rad);
            if !(0..=i64::from(max_ticks)).contains(&ticks) {
                return Err(at(
                    key.key(name),
                    ConfigErrorKind::LimitOutsideRange {
                        angle_deg: deg,
                        ticks,
                        offset,
                        sign,
                        model: model.name(),
                        max_ticks,
                    },
                ));
            }
        }
        Ok(spec)
    }

    fn group(&self, servos: &[ServoSpec]) -> Result<[JointServos; JOINT_COUNT], ConfigError> {
        let mut groups = [JointServos::default(); JOINT_COUNT];
        for (i, s) in servos.iter().enumerate() {
            let key = KeyPath::root().key("servo").index(i);
            let g = &mut groups[s.joint.index()];
            for &j in g.as_slice() {
                let other = &servos[j];
                let sine = s.axis.cross(other.axis).length();
                if sine < PARALLEL_SINE {
                    return Err((self.at)(
                        key.key("axis"),
                        ConfigErrorKind::ParallelAxes {
                            other_id: other.id,
                            joint: s.joint.name(),
                            angle_deg: sine.asin().to_degrees(),
                        },
                    ));
                }
            }
            if let Some(&prev) = g.as_slice().last() {
                let other = &servos[prev];
                let cosine = s.axis.dot(other.axis);
                if cosine.abs() > PERPENDICULAR_COSINE {
                    return Err((self.at)(
                        key.key("axis"),
                        ConfigErrorKind::NotPerpendicular {
                            other_id: other.id,
                            joint: s.joint.name(),
                            angle_deg: cosine.clamp(-1.0, 1.0).acos().to_degrees(),
                        },
                    ));
                }
            }
            if g.len == 3 {
                let count = servos.iter().filter(|o| o.joint == s.joint).count();
                return Err((self.at)(
                    key.key("joint"),
                    ConfigErrorKind::TooManyServos { joint: s.joint.name(), count },
                ));
            }
            g.idx[g.len] = i;
            g.len += 1;
        }
        Ok(groups)
    }

    fn radii(&self, body: &Body) -> Result<[f64; JOINT_COUNT], ConfigError> {
        let mut radius = [0.0; JOINT_COUNT];
        for (segment, r) in DEFAULT_RADIUS_M {
            radius[segment.index()] = r * body.scale();
        }
        let key = KeyPath::root().key("body").key("radius_m");
        for (name, &r) in &self.raw.body.radius_m {
            let segment = Segment::from_name(name)
                .ok_or_else(|| (self.at)(key.key(name), ConfigErrorKind::UnknownSegment(name.clone())))?;
            if !(r.is_finite() && r > 0.0) {
                return Err((self.at)(key.key(name), ConfigErrorKind::Radius(r)));
            }
            radius[segment.index()] = r;
        }
        Ok(radius)
    }
}

fn skeleton_label(skeleton: &Skeleton) -> String {
    match &skeleton.source {
        crate::skeleton::SkeletonSource::Builtin => "builtin".into(),
        crate::skeleton::SkeletonSource::File(p) => {
            p.file_name().map_or_else(|| p.display().to_string(), |n| n.to_string_lossy().into_owned())
        }
    }
}

#[cfg(test)]
mod tests;
