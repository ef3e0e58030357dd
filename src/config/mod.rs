//! Reading the files: TOML → raw serde structs (`raw`) → a validated [`PuppetFile`] (the
//! [`Puppet`] and its [`RunSettings`]) or [`scenario::Scenario`].
//!
//! A puppet file names its skeleton, its bus, its control rate, body radii and its servo table.
//! A joint's servos are listed proximal-first; that order is the joint's Euler decomposition.

mod error;
mod raw;
pub mod scenario;
pub mod source;

use std::path::Path;

use glam::DVec3;

pub use error::{ConfigError, ConfigErrorKind};
use raw::{RawPuppet, RawServo};
use source::{KeyPath, SourceMap, line_col};

use crate::puppet::{JointServos, Puppet, SegmentMesh, SwivelTables};
use crate::puppet::{ServoModel, ServoSpec, VELOCITY_UNIT_RPM, rpm_to_rad_s};
use crate::settings::{
    AlertPolicy, BusSettings, DEFAULT_ALERT_REBOOT_WINDOW_S, DEFAULT_ALERT_REBOOTS, EstopMode,
    ReadFailurePolicy, Realtime, RunSettings, Safety, X_SERIES_BAUD_RATES,
};
use crate::skeleton::{Body, JOINT_COUNT, Joint, Limb, Segment, SegmentGeometry, Skeleton};

/// The default puppet, compiled in so `flinch check` works from any directory.
pub const DEFAULT_PUPPET_TOML: &str = include_str!("../../config/loa1-puppet.toml");
/// The name the default puppet's errors are reported under.
pub const DEFAULT_PUPPET_PATH: &str = "config/loa1-puppet.toml";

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

/// A puppet file read and validated: the puppet, and how to run it.
#[derive(Debug, Clone)]
pub struct PuppetFile {
    /// The puppet: its skeleton, body and servos.
    pub puppet: Puppet,
    /// How to run it: bus, control rate, real-time and safety settings.
    pub settings: RunSettings,
}

impl PuppetFile {
    /// The built-in default puppet (`config/loa1-puppet.toml`), optionally on another skeleton.
    pub fn default_puppet(skeleton_override: Option<&Path>) -> Result<PuppetFile, ConfigError> {
        let base = Path::new(env!("CARGO_MANIFEST_DIR")).join("config");
        PuppetFile::parse(DEFAULT_PUPPET_TOML, Path::new(DEFAULT_PUPPET_PATH), &base, skeleton_override)
    }

    /// Reads and validates a puppet file. `skeleton_override` replaces its skeleton source.
    pub fn load(path: &Path, skeleton_override: Option<&Path>) -> Result<PuppetFile, ConfigError> {
        let text = read_toml(path)?;
        let base = path.parent().unwrap_or(Path::new("."));
        PuppetFile::parse(&text, path, base, skeleton_override)
    }

    /// Validates puppet TOML. Relative model paths resolve against `base_dir`.
    pub fn parse(
        text: &str,
        file: &Path,
        base_dir: &Path,
        skeleton_override: Option<&Path>,
    ) -> Result<PuppetFile, ConfigError> {
        let map = SourceMap::new(text);
        let at = |key: KeyPath, kind: ConfigErrorKind| {
            let offset = map.span_of(&key).map_or(0, |s| s.start);
            let (line, column) = line_col(text, offset);
            ConfigError { file: file.to_path_buf(), line, column, key, kind }
        };
        let raw: RawPuppet = deserialize(text, file, &map)?;
        Validator { raw: &raw, file, base_dir, skeleton_override, at: &at }.run()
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
    fn run(&self) -> Result<PuppetFile, ConfigError> {
        let at = self.at;
        let root = KeyPath::root();
        let skeleton = self.skeleton()?;
        let body = Body::from_skeleton(&skeleton)
            .map_err(|e| at(root.key("skeleton").key("source"), ConfigErrorKind::Body(e)))?;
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
        if servos.len() > crate::puppet::MAX_SERVOS {
            return Err(at(
                root.key("servo"),
                ConfigErrorKind::PuppetTooLarge { count: servos.len(), max: crate::puppet::MAX_SERVOS },
            ));
        }
        let buses = self.buses(&servos)?;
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
        let swivel = self.swivel_tables(&body)?;
        let puppet = Puppet {
            file: self.file.to_path_buf(),
            name: self.raw.name.clone().unwrap_or_else(|| {
                self.file.file_stem().map_or_else(|| "puppet".into(), |s| s.to_string_lossy().into_owned())
            }),
            skeleton,
            body,
            servos,
            joint_servos,
            radius_m,
            swivel,
            segment_meshes,
            model_segment_meshes,
        };
        Ok(PuppetFile { puppet, settings: RunSettings { buses, rate_hz, realtime, safety } })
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
            let obj = crate::proximity::obj::read_obj(&file)
                .map_err(|e| (self.at)(k.key("file"), ConfigErrorKind::Mesh(e.to_string())))?;
            let translation = DVec3::from_array(m.translation.unwrap_or([0.0; 3]));
            let vertices = obj.vertices.into_iter().map(|v| v * scale + translation).collect();
            meshes.push(SegmentMesh { segment, file, vertices, triangles: obj.triangles });
        }
        Ok(meshes)
    }

    fn swivel_tables(&self, body: &Body) -> Result<SwivelTables, ConfigError> {
        let mut tables = SwivelTables::natural(body);
        let r = &self.raw.ik;
        for (limb, raw) in Limb::ALL.into_iter().zip([&r.l_arm, &r.r_arm, &r.l_leg, &r.r_leg]) {
            let Some(raw) = raw else { continue };
            let key = KeyPath::root().key("ik").key(limb.name());
            let table = tables.table_mut(limb);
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
        Ok(tables)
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

    /// The buses, each servo of `servos` on exactly one.
    fn buses(&self, servos: &[ServoSpec]) -> Result<Vec<BusSettings>, ConfigError> {
        let at = self.at;
        let (raw, array) = self.raw.bus.list();
        let root = KeyPath::root().key("bus");
        if raw.is_empty() {
            return Err(at(root, ConfigErrorKind::NoBuses));
        }
        if raw.len() > crate::settings::MAX_BUSES {
            return Err(at(
                root,
                ConfigErrorKind::TooManyBuses { count: raw.len(), max: crate::settings::MAX_BUSES },
            ));
        }
        let mut buses: Vec<BusSettings> = Vec::with_capacity(raw.len());
        for (i, b) in raw.iter().enumerate() {
            let key = if array { root.index(i) } else { root.clone() };
            let baud = b.baud_rate.unwrap_or(1_000_000);
            let baud_rate = u32::try_from(baud)
                .ok()
                .filter(|r| X_SERIES_BAUD_RATES.contains(r))
                .ok_or_else(|| at(key.key("baud_rate"), ConfigErrorKind::BaudRate(baud)))?;
            let delay = b.return_delay_us.unwrap_or(0);
            if !(0..=508).contains(&delay) || delay % 2 != 0 {
                return Err(at(key.key("return_delay_us"), ConfigErrorKind::ReturnDelay(delay)));
            }
            let port = match &b.port {
                Some(p) => p.clone(),
                None if raw.len() == 1 => "/dev/ttyUSB0".into(),
                None => return Err(at(key.clone(), ConfigErrorKind::BusPortMissing { bus: i })),
            };
            if let Some(first) = buses.iter().position(|o| o.port == port) {
                return Err(at(key.key("port"), ConfigErrorKind::BusPortShared { bus: i, first, port }));
            }
            let ids = match &b.servos {
                None if raw.len() == 1 => servos.iter().map(|s| s.id).collect(),
                None => return Err(at(key.clone(), ConfigErrorKind::BusServosMissing { bus: i })),
                // A bus that carries nothing is a mistake (an adapter named for a limb left out).
                Some(list) if list.is_empty() => {
                    return Err(at(key.key("servos"), ConfigErrorKind::BusServosMissing { bus: i }));
                }
                Some(list) => {
                    let mut ids = Vec::with_capacity(list.len());
                    for &id in list {
                        let Some(spec) = servos.iter().find(|s| i64::from(s.id) == id) else {
                            return Err(at(
                                key.key("servos"),
                                ConfigErrorKind::BusUnknownServo { bus: i, id },
                            ));
                        };
                        if let Some(other) = buses.iter().position(|o| o.servos.contains(&spec.id)) {
                            return Err(at(
                                key.key("servos"),
                                ConfigErrorKind::BusServoTwice { bus: i, id: spec.id, other },
                            ));
                        }
                        if ids.contains(&spec.id) {
                            return Err(at(
                                key.key("servos"),
                                ConfigErrorKind::BusServoTwice { bus: i, id: spec.id, other: i },
                            ));
                        }
                        ids.push(spec.id);
                    }
                    // In the puppet's servo order, whatever the list's.
                    ids.sort_by_key(|id| servos.iter().position(|s| s.id == *id));
                    ids
                }
            };
            buses.push(BusSettings { port, servos: ids, baud_rate, return_delay_us: delay as u32 });
        }
        if let Some(s) = servos.iter().find(|s| !buses.iter().any(|b| b.servos.contains(&s.id))) {
            return Err(at(root, ConfigErrorKind::ServoOnNoBus { id: s.id, buses: buses.len() }));
        }
        Ok(buses)
    }

    fn servo(&self, key: &KeyPath, rs: &RawServo) -> Result<ServoSpec, ConfigError> {
        let at = self.at;
        let id = u8::try_from(rs.id)
            .ok()
            .filter(|&id| id <= 252)
            .ok_or_else(|| at(key.key("id"), ConfigErrorKind::IdOutOfRange(rs.id)))?;
        let model: ServoModel = rs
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
            if g.is_full() {
                let count = servos.iter().filter(|o| o.joint == s.joint).count();
                return Err((self.at)(
                    key.key("joint"),
                    ConfigErrorKind::TooManyServos { joint: s.joint.name(), count },
                ));
            }
            g.push(i);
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

/// (tests only) A shipped puppet by its path in the repository (`None`: the default puppet).
#[cfg(test)]
pub(crate) fn test_puppet(path: Option<&str>) -> crate::puppet::Puppet {
    match path {
        Some(p) => PuppetFile::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join(p), None),
        None => PuppetFile::default_puppet(None),
    }
    .unwrap_or_else(|e| panic!("{path:?}: {e}"))
    .puppet
}
