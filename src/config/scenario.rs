//! Scenario files: which puppet, which main motion, which hazards and personality, for how long,
//! with which seed. TOML → raw serde structs → validated [`Scenario`]; errors name file, line,
//! column and key like the puppet file's.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::source::{KeyPath, SourceMap, line_col};
use super::{ConfigError, ConfigErrorKind, PuppetFile};
use crate::behavior::MotionSpec;
use crate::behavior::idle::PersonalitySpec;
use crate::behavior::latency::Latency;
use crate::behavior::reflex::{EscapeStyle, ReflexSettings};
use crate::mocap::MocapError;
use crate::proximity::{
    Hazard, HazardSpec, InvalidSpec, MAX_GEOMETRY_M, ProximityError, ProximityModel, ProximitySettings,
    ShapeSpec, SpecProblem,
};
use crate::puppet::Puppet;
use crate::settings::RunSettings;
use crate::skeleton::Joint;

/// The default scenario, compiled in.
pub const DEFAULT_SCENARIO_TOML: &str = include_str!("../../config/scenarios/default.toml");
/// The name the default scenario's errors are reported under.
pub const DEFAULT_SCENARIO_PATH: &str = "config/scenarios/default.toml";

/// The reflex layer's settings (`[reflex]`); unset keys take the defaults.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReflexSpec {
    /// `"human"`: latency by hazard kind, temperature and skin; otherwise see `latency_ms`.
    pub latency: Option<String>,
    /// A fixed latency, ms (0 = as fast as the hardware; the default).
    pub latency_ms: Option<f64>,
    /// Escape distance at danger 1, metres (default 0.15 × the body's scale).
    pub escape_m: Option<f64>,
    /// Waypoint spacing, metres (default 0.01 × scale).
    pub spacing_m: Option<f64>,
    /// How long a withdrawn limb holds its escape pose before blending back, seconds
    /// (0–60; default 0.5).
    pub hold_s: Option<f64>,
    /// How long the limb takes to blend back into the main motion, seconds (0–60; default 0.8).
    pub blend_s: Option<f64>,
    /// After blending back, how long only a real contact (not a prediction) triggers the
    /// limb again, seconds (0–60; default 1.0).
    pub refractory_s: Option<f64>,
    /// `normal` (the paper), `triangle` (the paper's triangle-centre variant), `synergy`.
    pub style: Option<String>,
    /// Weight of the human withdrawal pattern in the `synergy` style, 0–1 (default 0.5).
    pub synergy_weight: Option<f64>,
    /// Trigger on the distance predicted at the end of the latency and bus delay.
    pub predictive: Option<bool>,
}

/// How the puppet joins a stage over Zenoh (`[network]`); its presence turns the network on, as
/// `flinch run --zenoh` does.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetworkSpec {
    /// Endpoints to connect to (`tcp/HOST:PORT`); default `tcp/127.0.0.1:7447` when `listen` is
    /// not given either.
    pub connect: Option<Vec<String>>,
    /// Endpoints to listen on.
    pub listen: Option<Vec<String>>,
    /// ROS domain id, 0–232 (default: `ROS_DOMAIN_ID`, else 0).
    pub domain: Option<u32>,
    /// The key hazard commands in world coordinates come from (default `flinch/world/hazards`).
    pub hazards: Option<String>,
    /// Where the puppet stands in the world, metres (the humanoid frame's axes; default the
    /// origin).
    pub world_position: Option<[f64; 3]>,
    /// How far the puppet is turned about the world's up axis (+Y), degrees (default 0: it
    /// faces the world's +Z).
    pub world_yaw_deg: Option<f64>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScenario {
    name: Option<String>,
    /// Puppet file, relative to the scenario; default: the built-in default puppet.
    puppet: Option<String>,
    duration_s: Option<f64>,
    seed: Option<u64>,
    motion: Option<MotionSpec>,
    #[serde(default)]
    hazard: Vec<HazardSpec>,
    personality: Option<PersonalitySpec>,
    reflex: Option<ReflexSpec>,
    network: Option<NetworkSpec>,
}

/// A validated scenario.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// The scenario file it was read from (the compiled-in default's name for the default).
    pub file: PathBuf,
    /// The scenario's `name`, or else the file name without its extension.
    pub name: String,
    /// The puppet it runs …
    pub puppet: Puppet,
    /// … and how.
    pub settings: RunSettings,
    /// How long a run lasts, seconds (default 10).
    pub duration_s: f64,
    /// Seed of the run's random choices (idle behaviours, simulated servos); default 1.
    pub seed: u64,
    /// The main motion (`[motion]`; default: rest), with any clip file it names loaded.
    pub motion: MotionSpec,
    /// The hazards (`[[hazard]]`), validated but not yet built ([`Scenario::build_hazards`]).
    pub hazards: Vec<HazardSpec>,
    /// The idle-behaviour personality (`[personality]`); `None` for no idle behaviours.
    pub personality: Option<PersonalitySpec>,
    /// The reflex layer's settings as written (`[reflex]`); see [`Scenario::reflex_settings`].
    pub reflex: ReflexSpec,
    /// The stage (`[network]`), if the puppet joins one.
    pub network: Option<NetworkSpec>,
    /// Directory relative paths in the scenario resolve against.
    pub base_dir: PathBuf,
}

impl Scenario {
    /// The built-in default scenario (`config/scenarios/default.toml`).
    pub fn default_scenario(config_override: Option<&Path>) -> Result<Scenario, ConfigError> {
        let base = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/scenarios");
        let mut scenario =
            Scenario::parse(DEFAULT_SCENARIO_TOML, Path::new(DEFAULT_SCENARIO_PATH), &base, config_override)?;
        // It names no files of its own; files named over the control socket are the user's,
        // relative to the current directory (the source tree may not exist where flinch runs).
        scenario.base_dir = PathBuf::from(".");
        Ok(scenario)
    }

    /// Reads and validates a scenario file; `config_override` replaces its puppet.
    pub fn load(path: &Path, config_override: Option<&Path>) -> Result<Scenario, ConfigError> {
        let text = super::read_toml(path)?;
        let base = path.parent().unwrap_or(Path::new("."));
        Scenario::parse(&text, path, base, config_override)
    }

    /// The reflex layer's settings: `[reflex]` on the puppet's scale, with the personality's
    /// vigour and the bus delay of the control rate.
    #[must_use]
    pub fn reflex_settings(&self) -> ReflexSettings {
        let r = &self.reflex;
        let d = ReflexSettings::defaults(self.puppet.body.scale());
        let latency = match (r.latency.as_deref(), r.latency_ms) {
            (Some("human"), _) => Latency::Human,
            (_, Some(ms)) => Latency::Fixed(ms),
            _ => d.latency,
        };
        let style = match r.style.as_deref() {
            Some("triangle") => EscapeStyle::TriangleCentre,
            Some("synergy") => EscapeStyle::Synergy(r.synergy_weight.unwrap_or(0.5)),
            _ => EscapeStyle::Normal,
        };
        ReflexSettings {
            latency,
            escape_m: r.escape_m.unwrap_or(d.escape_m),
            spacing_m: r.spacing_m.unwrap_or(d.spacing_m),
            hold_s: r.hold_s.unwrap_or(d.hold_s),
            blend_s: r.blend_s.unwrap_or(d.blend_s),
            refractory_s: r.refractory_s.unwrap_or(d.refractory_s),
            style,
            predictive: r.predictive.unwrap_or(false),
            // A reading's goal reaches the servos about two periods later (read, tick, write).
            bus_delay_s: 2.0 * self.settings.period_s(),
            vigour: self.personality.as_ref().map_or(1.0, |p| p.reflex_vigour),
            speed_fraction: d.speed_fraction,
        }
    }

    /// The scenario's hazards, built (mesh files relative to the scenario).
    pub fn build_hazards(&self) -> Result<Vec<Hazard>, ProximityError> {
        self.hazards.iter().map(|h| Hazard::from_spec(h, &self.base_dir)).collect()
    }

    /// The proximity model of the scenario's puppet and hazards.
    pub fn proximity_model(&self, settings: ProximitySettings) -> Result<ProximityModel, ProximityError> {
        ProximityModel::new(&self.puppet, self.build_hazards()?, settings)
    }

    /// Validates scenario TOML.
    pub fn parse(
        text: &str,
        file: &Path,
        base_dir: &Path,
        config_override: Option<&Path>,
    ) -> Result<Scenario, ConfigError> {
        let map = SourceMap::new(text);
        let at = |key: KeyPath, kind: ConfigErrorKind| {
            let offset = map.span_of(&key).map_or(0, |s| s.start);
            let (line, column) = line_col(text, offset);
            ConfigError { file: file.to_path_buf(), line, column, key, kind }
        };
        let raw: RawScenario = super::deserialize(text, file, &map)?;
        let root = KeyPath::root();
        let PuppetFile { puppet: config, settings } = match (config_override, raw.puppet.as_deref()) {
            (Some(p), _) => PuppetFile::load(p, None)?,
            // A puppet file that cannot be read at all is reported at the key naming it; an error
            // inside it keeps its own position.
            (None, Some(rel)) => PuppetFile::load(&base_dir.join(rel), None).map_err(|e| match e.kind {
                ConfigErrorKind::File(_) => at(root.key("puppet"), e.kind),
                _ => e,
            })?,
            (None, None) => PuppetFile::default_puppet(None)?,
        };
        let duration_s = raw.duration_s.unwrap_or(10.0);
        if !(duration_s.is_finite() && duration_s > 0.0) {
            return Err(at(root.key("duration_s"), ConfigErrorKind::Duration(duration_s)));
        }
        let mut motion = raw.motion.unwrap_or(MotionSpec::Rest {});
        validate_motion(&motion, &config).map_err(|(key, kind)| at(root.key("motion").join(&key), kind))?;
        load_motion(&mut motion, &config, base_dir)
            .map_err(|(key, kind)| at(root.key("motion").join(&key), kind))?;
        if raw.hazard.len() > crate::proximity::MAX_HAZARDS {
            return Err(at(
                root.key("hazard").index(crate::proximity::MAX_HAZARDS),
                ConfigErrorKind::TooManyHazards {
                    count: raw.hazard.len(),
                    max: crate::proximity::MAX_HAZARDS,
                },
            ));
        }
        for (i, h) in raw.hazard.iter().enumerate() {
            let key = root.key("hazard").index(i);
            validate_hazard(h).map_err(|(k, kind)| at(key.join(&k), kind))?;
            if matches!(h.shape, ShapeSpec::Mesh { .. }) {
                // Build it now, so a missing or bad mesh file is reported at its key, before a
                // run starts (the run builds it again from the spec).
                Hazard::from_spec(h, base_dir).map_err(|e| match e {
                    ProximityError::InvalidHazard { key: k, message, .. } => {
                        at(key.join(&KeyPath::parse(&k)), ConfigErrorKind::Mesh(message))
                    }
                    e => at(key.key("shape").key("file"), ConfigErrorKind::Mesh(e.to_string())),
                })?;
            }
            if let Some(j) = raw.hazard[..i].iter().position(|o| o.name == h.name) {
                return Err(at(
                    root.key("hazard").index(i).key("name"),
                    ConfigErrorKind::DuplicateName { name: h.name.clone(), first: j },
                ));
            }
        }
        if let Some(p) = &raw.personality {
            validate_personality(p).map_err(|(key, kind)| at(root.key("personality").join(&key), kind))?;
        }
        let reflex = raw.reflex.clone().unwrap_or_default();
        validate_reflex(&reflex).map_err(|(key, kind)| at(root.key("reflex").join(&key), kind))?;
        if let Some(n) = &raw.network {
            validate_network(n).map_err(|(key, kind)| at(root.key("network").join(&key), kind))?;
        }
        Ok(Scenario {
            file: file.to_path_buf(),
            name: raw.name.clone().unwrap_or_else(|| {
                file.file_stem().map_or_else(|| "scenario".into(), |s| s.to_string_lossy().into_owned())
            }),
            puppet: config,
            settings,
            duration_s,
            seed: raw.seed.unwrap_or(1),
            motion,
            hazards: raw.hazard,
            personality: raw.personality,
            reflex,
            network: raw.network,
            base_dir: base_dir.to_path_buf(),
        })
    }
}

/// A validation failure inside a structure: the key path below it and what is wrong.
pub type Invalid = (KeyPath, ConfigErrorKind);

/// Checks a main motion against the puppet (keyframe joints exist and are actuated, angle counts
/// match, times increase).
pub fn validate_motion(motion: &MotionSpec, config: &Puppet) -> Result<(), Invalid> {
    let root = KeyPath::root();
    match motion {
        MotionSpec::Rest {} => Ok(()),
        MotionSpec::Walk { period_s, stride, arm_swing, phase_deg } => {
            if !phase_deg.is_finite() {
                return Err((
                    root.key("phase_deg"),
                    ConfigErrorKind::OutOfRange { value: *phase_deg, range: "finite degrees" },
                ));
            }
            if !(period_s.is_finite() && *period_s >= 0.2) {
                return Err((
                    root.key("period_s"),
                    ConfigErrorKind::OutOfRange { value: *period_s, range: "≥ 0.2 s" },
                ));
            }
            for (key, v) in [("stride", stride), ("arm_swing", arm_swing)] {
                if !(v.is_finite() && (0.0..=2.0).contains(v)) {
                    return Err((root.key(key), ConfigErrorKind::OutOfRange { value: *v, range: "0–2" }));
                }
            }
            Ok(())
        }
        MotionSpec::Bvh(b) => {
            if b.file.is_empty() {
                return Err((root.key("file"), ConfigErrorKind::EmptyName));
            }
            if !(b.speed.is_finite() && b.speed > 0.0 && b.speed <= 10.0) {
                return Err((
                    root.key("speed"),
                    ConfigErrorKind::OutOfRange { value: b.speed, range: "(0, 10]" },
                ));
            }
            if let Some(v) = b.start_s
                && !(v.is_finite() && v >= 0.0)
            {
                return Err((root.key("start_s"), ConfigErrorKind::OutOfRange { value: v, range: "≥ 0 s" }));
            }
            if let Some(v) = b.end_s
                && !(v.is_finite() && v > b.start_s.unwrap_or(0.0))
            {
                return Err((
                    root.key("end_s"),
                    ConfigErrorKind::OutOfRange { value: v, range: "after start_s" },
                ));
            }
            if let Some(v) = b.unit_m
                && !(v.is_finite() && v > 0.0 && v <= MAX_GEOMETRY_M)
            {
                return Err((
                    root.key("unit_m"),
                    ConfigErrorKind::Bounded { value: v, range: "> 0 and ≤ ", max: MAX_GEOMETRY_M },
                ));
            }
            for (name, joint) in &b.map {
                if !joint.is_empty() && Joint::from_name(joint).is_none() {
                    return Err((root.key("map").key(name), ConfigErrorKind::UnknownJoint(joint.clone())));
                }
            }
            Ok(())
        }
        MotionSpec::Clip { keyframe, .. } => {
            if keyframe.is_empty() {
                return Err((root.key("keyframe"), ConfigErrorKind::NoKeyframes));
            }
            let mut last = f64::NEG_INFINITY;
            for (i, k) in keyframe.iter().enumerate() {
                let key = root.key("keyframe").index(i);
                if !(k.t_s.is_finite() && k.t_s >= 0.0 && k.t_s > last) {
                    return Err((
                        key.key("t_s"),
                        ConfigErrorKind::KeyframeTime { t_s: k.t_s, previous: last },
                    ));
                }
                last = k.t_s;
                for (name, angles) in &k.joints_deg {
                    let jkey = key.key("joints_deg").key(name);
                    let joint = Joint::from_name(name)
                        .ok_or((jkey.clone(), ConfigErrorKind::UnknownJoint(name.clone())))?;
                    let n = config.servos_of(joint).count();
                    if angles.len() != n {
                        return Err((
                            jkey,
                            ConfigErrorKind::AngleCount {
                                joint: joint.name(),
                                expected: n,
                                found: angles.len(),
                            },
                        ));
                    }
                    if let Some(a) = angles.iter().find(|a| !a.is_finite()) {
                        return Err((
                            jkey,
                            ConfigErrorKind::OutOfRange { value: *a, range: "finite degrees" },
                        ));
                    }
                }
            }
            Ok(())
        }
    }
}

/// Loads what a validated motion needs from files ([`MotionSpec::load`]), a failure placed at
/// the key it concerns.
pub fn load_motion(motion: &mut MotionSpec, config: &Puppet, base_dir: &Path) -> Result<(), Invalid> {
    let root = KeyPath::root();
    motion.load(config, base_dir).map_err(|e| {
        let key = match &e {
            MocapError::Rig { map_key: Some(k), .. } => root.key("map").key(k),
            MocapError::Trim { key, .. } => root.key(key),
            _ => root.key("file"),
        };
        (key, ConfigErrorKind::Mocap(Box::new(e)))
    })
}

fn positive(key: KeyPath, v: f64) -> Result<(), Invalid> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err((key, ConfigErrorKind::OutOfRange { value: v, range: "> 0" }))
    }
}

/// A size or length: in (0, [`MAX_GEOMETRY_M`]].
fn size(key: KeyPath, v: f64) -> Result<(), Invalid> {
    if v.is_finite() && v > 0.0 && v <= MAX_GEOMETRY_M {
        Ok(())
    } else {
        Err((key, ConfigErrorKind::Bounded { value: v, range: "> 0 and ≤ ", max: MAX_GEOMETRY_M }))
    }
}

/// Checks a hazard's numbers ([`HazardSpec::validate`]).
pub fn validate_hazard(h: &HazardSpec) -> Result<(), Invalid> {
    h.validate().map_err(|e| spec_invalid(&KeyPath::root(), e))
}

/// A hazard spec's refusal as a config error at `base` and the key below it.
fn spec_invalid(base: &KeyPath, e: InvalidSpec) -> Invalid {
    let kind = match e.problem {
        SpecProblem::EmptyName => ConfigErrorKind::EmptyName,
        SpecProblem::OutOfRange { value, range } => ConfigErrorKind::OutOfRange { value, range },
        SpecProblem::Bounded { value, range, max } => ConfigErrorKind::Bounded { value, range, max },
        SpecProblem::ZeroAxis(x, y, z) => ConfigErrorKind::ZeroAxis(x, y, z),
        SpecProblem::PathTime { t_s, previous } => ConfigErrorKind::KeyframeTime { t_s, previous },
    };
    (base.join(&KeyPath::parse(&e.key)), kind)
}

/// Whether `e` has a Zenoh endpoint's form, `PROTOCOL/ADDRESS` (`tcp/127.0.0.1:7447`): Zenoh
/// itself checks the rest when the session opens.
#[must_use]
pub fn is_endpoint(e: &str) -> bool {
    e.split_once('/').is_some_and(|(proto, addr)| {
        !proto.is_empty() && proto.chars().all(|c| c.is_ascii_alphanumeric()) && !addr.is_empty()
    }) && !e.chars().any(char::is_whitespace)
}

/// Checks `[network]`: endpoints are `PROTOCOL/ADDRESS`, the domain is ROS's, the hazard key a
/// plain key, the world position finite and within the geometry bound.
pub fn validate_network(n: &NetworkSpec) -> Result<(), Invalid> {
    let root = KeyPath::root();
    for (name, list) in [("connect", &n.connect), ("listen", &n.listen)] {
        for (i, e) in list.iter().flatten().enumerate() {
            if !is_endpoint(e) {
                return Err((root.key(name).index(i), ConfigErrorKind::Endpoint(e.clone())));
            }
        }
    }
    if let Some(d) = n.domain
        && d > 232
    {
        return Err((
            root.key("domain"),
            ConfigErrorKind::OutOfRange { value: f64::from(d), range: "0–232" },
        ));
    }
    if let Some(k) = &n.hazards {
        let chunk_ok =
            |c: &str| !c.is_empty() && c.chars().all(|ch| ch.is_ascii_alphanumeric() || "_-.".contains(ch));
        if !k.split('/').all(chunk_ok) {
            return Err((root.key("hazards"), ConfigErrorKind::ZenohKey(k.clone())));
        }
    }
    if let Some(y) = n.world_yaw_deg
        && !(y.is_finite() && y.abs() <= 360.0)
    {
        return Err((
            root.key("world_yaw_deg"),
            ConfigErrorKind::OutOfRange { value: y, range: "−360–360°" },
        ));
    }
    for (i, v) in n.world_position.iter().flatten().enumerate() {
        if !(v.is_finite() && v.abs() <= MAX_GEOMETRY_M) {
            return Err((
                root.key("world_position").index(i),
                ConfigErrorKind::Bounded { value: *v, range: "within ±", max: MAX_GEOMETRY_M },
            ));
        }
    }
    Ok(())
}

fn validate_reflex(r: &ReflexSpec) -> Result<(), Invalid> {
    let root = KeyPath::root();
    match (r.latency.as_deref(), r.latency_ms) {
        (Some(_), Some(_)) => {
            return Err((
                root.key("latency_ms"),
                ConfigErrorKind::Choice {
                    value: "both".into(),
                    choices: "latency = \"human\" or latency_ms, not both",
                },
            ));
        }
        (Some("human") | None, _) => {}
        (Some(other), _) => {
            return Err((
                root.key("latency"),
                ConfigErrorKind::Choice { value: other.into(), choices: "human (or give latency_ms)" },
            ));
        }
    }
    if let Some(ms) = r.latency_ms
        && !(ms.is_finite() && (0.0..=10_000.0).contains(&ms))
    {
        return Err((root.key("latency_ms"), ConfigErrorKind::OutOfRange { value: ms, range: "0–10000 ms" }));
    }
    for (key, v) in [("escape_m", r.escape_m), ("spacing_m", r.spacing_m)] {
        if let Some(v) = v {
            size(root.key(key), v)?;
        }
    }
    for (key, v) in [("hold_s", r.hold_s), ("blend_s", r.blend_s), ("refractory_s", r.refractory_s)] {
        if let Some(v) = v
            && !(v.is_finite() && (0.0..=60.0).contains(&v))
        {
            return Err((root.key(key), ConfigErrorKind::OutOfRange { value: v, range: "0–60 s" }));
        }
    }
    if let Some(style) = r.style.as_deref()
        && !matches!(style, "normal" | "triangle" | "synergy")
    {
        return Err((
            root.key("style"),
            ConfigErrorKind::Choice { value: style.into(), choices: "normal, triangle, synergy" },
        ));
    }
    if let Some(w) = r.synergy_weight
        && !(0.0..=1.0).contains(&w)
    {
        return Err((root.key("synergy_weight"), ConfigErrorKind::OutOfRange { value: w, range: "0–1" }));
    }
    Ok(())
}

fn validate_personality(p: &PersonalitySpec) -> Result<(), Invalid> {
    let root = KeyPath::root();
    positive(root.key("interval_s"), p.interval_s)?;
    if !(p.amplitude.is_finite() && (0.0..=3.0).contains(&p.amplitude)) {
        return Err((
            root.key("amplitude"),
            ConfigErrorKind::OutOfRange { value: p.amplitude, range: "0–3" },
        ));
    }
    if !matches!(p.preferred_hand.as_str(), "left" | "right" | "either") {
        return Err((
            root.key("preferred_hand"),
            ConfigErrorKind::Choice { value: p.preferred_hand.clone(), choices: "left, right, either" },
        ));
    }
    if !(0.0..=1.0).contains(&p.nervousness) {
        return Err((
            root.key("nervousness"),
            ConfigErrorKind::OutOfRange { value: p.nervousness, range: "0–1" },
        ));
    }
    if !(p.reflex_vigour.is_finite() && (0.0..=3.0).contains(&p.reflex_vigour)) {
        return Err((
            root.key("reflex_vigour"),
            ConfigErrorKind::OutOfRange { value: p.reflex_vigour, range: "0–3" },
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::proximity::HazardKind;

    /// A scenario with one hazard given as TOML (the `[[hazard]]` table's body), and a
    /// personality and reflex section.
    fn scenario(hazard: &str, extra: &str) -> Result<Scenario, ConfigError> {
        let text = format!("name = \"b\"\n[[hazard]]\nname = \"h\"\ndanger = 0.5\n{hazard}\n{extra}");
        Scenario::parse(&text, Path::new("b.toml"), Path::new("."), None)
    }

    const SPHERE: &str = "shape = { type = \"sphere\", center = [0.3, 1.0, 0.3], radius_m = 0.1 }";

    #[test]
    fn hazard_geometry_is_bounded_and_every_number_finite() {
        scenario(SPHERE, "").unwrap();
        let cases = [
            (
                "shape = { type = \"sphere\", center = [1e308, 1.0, 0.3], radius_m = 0.1 }",
                "",
                "hazard[0].shape.center",
            ),
            (
                "shape = { type = \"sphere\", center = [0.3, 1.0, 0.3], radius_m = 1e308 }",
                "",
                "hazard[0].shape.radius_m",
            ),
            (
                "shape = { type = \"sphere\", center = [0.3, 1.0, 0.3], radius_m = 101 }",
                "",
                "hazard[0].shape.radius_m",
            ),
            (
                "shape = { type = \"sphere\", center = [0.3, -101, 0.3], radius_m = 0.1 }",
                "",
                "hazard[0].shape.center",
            ),
            (&format!("margin_m = 1e308\n{SPHERE}"), "", "hazard[0].margin_m"),
            (&format!("temperature_c = nan\n{SPHERE}"), "", "hazard[0].temperature_c"),
            (&format!("temperature_c = inf\n{SPHERE}"), "", "hazard[0].temperature_c"),
            (
                "shape = { type = \"box\", center = [0, 1, 0], half_extents_m = [0.1, 1e308, 0.1] }",
                "",
                "hazard[0].shape.half_extents_m",
            ),
            (
                "shape = { type = \"box\", center = [0, 1, 0], half_extents_m = [0.1, 0.1, 0.1], angle_deg = nan }",
                "",
                "hazard[0].shape.angle_deg",
            ),
            (
                "shape = { type = \"capsule\", a = [0, 1, 0], b = [0, -inf, 0], radius_m = 0.1 }",
                "",
                "hazard[0].shape.b",
            ),
            (
                "shape = { type = \"capsule\", a = [0, 1e308, 0], b = [0, 1, 0], radius_m = 0.1 }",
                "",
                "hazard[0].shape.a",
            ),
            (
                "shape = { type = \"mesh\", file = \"m.obj\", translation = [1e308, 0, 0] }",
                "",
                "hazard[0].shape.translation",
            ),
            ("shape = { type = \"mesh\", file = \"m.obj\", scale = 1e308 }", "", "hazard[0].shape.scale"),
            (
                &format!(
                    "{SPHERE}\npath = [{{ t_s = 0, offset = [0, 0, 0] }}, {{ t_s = 1, offset = [0, 1e308, 0] }}]"
                ),
                "",
                "hazard[0].path[1].offset",
            ),
            (SPHERE, "[reflex]\nescape_m = 1e308", "reflex.escape_m"),
            (SPHERE, "[reflex]\nspacing_m = 1e308", "reflex.spacing_m"),
            (SPHERE, "[reflex]\nsynergy_weight = nan", "reflex.synergy_weight"),
            (SPHERE, "[personality]\nnervousness = nan", "personality.nervousness"),
            (SPHERE, "[personality]\ninterval_s = inf", "personality.interval_s"),
            (SPHERE, "[motion]\nkind = \"walk\"\nphase_deg = nan", "motion.phase_deg"),
            (SPHERE, "[motion]\nkind = \"bvh\"\nfile = \"c.bvh\"\nunit_m = 1e308", "motion.unit_m"),
        ];
        for (hazard, extra, key) in cases {
            let Err(e) = scenario(hazard, extra) else { panic!("{hazard} {extra} must be refused") };
            assert_eq!(e.key.to_string(), key, "{hazard} {extra}: {e}");
            assert!(!e.to_string().contains("0000000000"), "a long number: {e}");
        }
        let e = scenario("shape = { type = \"sphere\", center = [1e308, 1.0, 0.3], radius_m = 0.1 }", "")
            .unwrap_err()
            .to_string();
        assert!(e.ends_with("hazard[0].shape.center: 1e308 is out of range (within ±100 m)"), "{e}");
        assert_eq!(MAX_GEOMETRY_M, 100.0);
    }

    /// `[network]` errors name their key, with the line and column, and say what is wrong.
    #[test]
    fn network_errors_name_their_key() {
        let ok =
            scenario(SPHERE, "[network]\nconnect = [\"tcp/10.0.0.2:7447\"]\nworld_yaw_deg = 90").unwrap();
        assert_eq!(ok.network.unwrap().world_yaw_deg, Some(90.0));
        for (extra, key, says) in [
            (
                "[network]\nconnect = [\"tcp/a:1\", \"nonsense\"]",
                "network.connect[1]",
                "not a Zenoh endpoint",
            ),
            ("[network]\nlisten = [\"tcp/ a:1\"]", "network.listen[0]", "not a Zenoh endpoint"),
            ("[network]\ndomain = 233", "network.domain", "out of range (0–232)"),
            ("[network]\nhazards = \"flinch/**\"", "network.hazards", "not a plain Zenoh key"),
            ("[network]\nhazards = \"a//b\"", "network.hazards", "not a plain Zenoh key"),
            ("[network]\nworld_position = [0, 1e308, 0]", "network.world_position[1]", "within ±100 m"),
            ("[network]\nworld_yaw_deg = nan", "network.world_yaw_deg", "out of range"),
            ("[network]\nport = 7447", "network", "unknown field `port`"),
        ] {
            let e = scenario(SPHERE, extra).unwrap_err();
            let text = e.to_string();
            let at: Vec<&str> = text.splitn(4, ':').collect();
            assert!(
                at[0] == "b.toml" && at[1].parse::<u32>().is_ok() && at[2].parse::<u32>().is_ok(),
                "{text}"
            );
            assert!(e.key.to_string().starts_with(key) && text.contains(says), "{extra}: {text}");
        }
    }

    #[test]
    fn a_scenario_holds_at_most_max_hazards() {
        let hazard = |k: usize| {
            format!(
                "[[hazard]]\nname = \"h{k}\"\ndanger = 0.5\nshape = {{ type = \"sphere\", center = [0.3, 1.0, {}], radius_m = 0.01 }}\n",
                k as f64 * 0.01
            )
        };
        let text = |n: usize| format!("name = \"many\"\n{}", (0..n).map(hazard).collect::<String>());
        let max = crate::proximity::MAX_HAZARDS;
        Scenario::parse(&text(max), Path::new("m.toml"), Path::new("."), None).unwrap();
        let e = Scenario::parse(&text(max + 1), Path::new("m.toml"), Path::new("."), None).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!("m.toml:{}:1: hazard[256]: 257 hazards is more than a run holds (256)", 2 + 4 * max)
        );
    }

    #[test]
    fn a_rest_motion_refuses_unknown_keys_like_every_other_motion() {
        scenario(SPHERE, "[motion]\nkind = \"rest\"").unwrap();
        let Err(e) = scenario(SPHERE, "[motion]\nkind = \"rest\"\nspeed = 2") else {
            panic!("kind = \"rest\" took an unknown key")
        };
        assert!(e.to_string().contains("unknown field `speed`"), "{e}");
        assert_eq!((e.line, e.key.to_string().as_str()), (6, "motion"), "{e}");
    }

    #[test]
    fn socket_hazards_are_held_to_the_same_bounds() {
        let spec = |shape: ShapeSpec, margin_m: f64, temperature_c: Option<f64>| HazardSpec {
            name: "h".into(),
            kind: HazardKind::Heat,
            danger: 0.5,
            margin_m,
            temperature_c,
            shape,
            path: Vec::new(),
            path_loop: false,
        };
        let sphere = |center: [f64; 3], radius_m: f64| ShapeSpec::Sphere { center, radius_m };
        assert!(validate_hazard(&spec(sphere([0.0, 1.0, 0.0], 0.1), 0.01, Some(60.0))).is_ok());
        for (h, key) in [
            (spec(sphere([1e308, 1.0, 0.0], 0.1), 0.0, None), "shape.center"),
            (spec(sphere([0.0, 1.0, 0.0], 1e308), 0.0, None), "shape.radius_m"),
            (spec(sphere([0.0, 1.0, 0.0], 0.1), 1e308, None), "margin_m"),
            (spec(sphere([0.0, 1.0, 0.0], 0.1), 0.0, Some(f64::NAN)), "temperature_c"),
        ] {
            let (k, _) = validate_hazard(&h).expect_err(key);
            assert_eq!(k.to_string(), key);
        }
    }
}
