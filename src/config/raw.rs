//! The puppet file as written: serde structs that mirror the TOML, no validation.

use std::collections::BTreeMap;

use serde::Deserialize;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawPuppet {
    pub name: Option<String>,
    #[serde(default)]
    pub skeleton: RawSkeleton,
    #[serde(default)]
    pub bus: RawBuses,
    #[serde(default)]
    pub control: RawControl,
    #[serde(default)]
    pub body: RawBody,
    #[serde(default)]
    pub safety: RawSafety,
    #[serde(default)]
    pub servo: Vec<RawServo>,
    #[serde(default)]
    pub ik: RawIk,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSkeleton {
    /// `"builtin"` or a path to an X3D/VRML model, relative to the puppet file.
    pub source: Option<String>,
    /// Uniform scale applied to the skeleton's joint centres (about the origin).
    pub scale: Option<f64>,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawBus {
    pub port: Option<String>,
    pub baud_rate: Option<i64>,
    pub return_delay_us: Option<i64>,
    /// The IDs of the servos on this bus (required with several buses; one bus has them all).
    pub servos: Option<Vec<i64>>,
}

/// `[bus]` (one table) or `[[bus]]` (several).
#[derive(Debug, Clone)]
pub enum RawBuses {
    One(RawBus),
    Many(Vec<RawBus>),
}

impl Default for RawBuses {
    fn default() -> Self {
        RawBuses::One(RawBus::default())
    }
}

impl RawBuses {
    /// The buses as written, and whether the file wrote an array of them.
    pub fn list(&self) -> (&[RawBus], bool) {
        match self {
            RawBuses::One(b) => (std::slice::from_ref(b), false),
            RawBuses::Many(v) => (v, true),
        }
    }
}

// By hand rather than `#[serde(untagged)]`, so that an error inside a bus (an unknown key, a
// wrong type) keeps its own message and position.
impl<'de> Deserialize<'de> for RawBuses {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visitor;
        impl<'de> serde::de::Visitor<'de> for Visitor {
            type Value = RawBuses;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a [bus] table or [[bus]] tables")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, map: A) -> Result<RawBuses, A::Error> {
                RawBus::deserialize(serde::de::value::MapAccessDeserializer::new(map)).map(RawBuses::One)
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(self, seq: A) -> Result<RawBuses, A::Error> {
                Vec::<RawBus>::deserialize(serde::de::value::SeqAccessDeserializer::new(seq))
                    .map(RawBuses::Many)
            }
        }
        d.deserialize_any(Visitor)
    }
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawControl {
    pub rate_hz: Option<f64>,
    /// SCHED_FIFO priority of the control thread, 1–99.
    pub realtime_priority: Option<i64>,
    /// CPU the control thread is pinned to.
    pub cpu: Option<i64>,
    /// mlockall the process.
    pub lock_memory: Option<bool>,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSafety {
    pub start_speed: Option<f64>,
    pub estop: Option<String>,
    pub shutdown_time_s: Option<f64>,
    pub max_failed_reads: Option<i64>,
    pub on_read_failure: Option<String>,
    pub on_alert: Option<String>,
    /// With `on_alert = "reboot"`: reboots allowed per servo within the window.
    pub alert_reboots: Option<i64>,
    pub alert_reboot_window_s: Option<f64>,
    pub watchdog_ms: Option<i64>,
    /// A servo with torque on further than this from its goal …
    pub tracking_error_deg: Option<f64>,
    /// … for this long is checked (Bus Watchdog, Hardware Error Status, Torque Enable).
    pub tracking_time_ms: Option<i64>,
    pub reconnect_interval_ms: Option<i64>,
    /// 0: no reconnecting; a lost bus ends the run at once.
    pub reconnect_timeout_s: Option<f64>,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawBody {
    /// Capsule radius per LOA-1 segment name, metres.
    #[serde(default)]
    pub radius_m: BTreeMap<String, f64>,
    /// Surface mesh per LOA-1 segment name (OBJ, in the humanoid frame at rest).
    #[serde(default)]
    pub mesh: BTreeMap<String, RawMesh>,
    /// `"none"` (default) or `"model"`: segment meshes from the model file's HAnimSegment
    /// geometry, `mesh` entries overriding.
    pub segment_geometry: Option<String>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawMesh {
    /// OBJ file, relative to the puppet file.
    pub file: String,
    pub scale: Option<f64>,
    pub translation: Option<[f64; 3]>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawServo {
    pub id: i64,
    pub model: String,
    pub joint: String,
    pub axis: Vec<f64>,
    pub sign: Option<i64>,
    pub offset_ticks: Option<i64>,
    pub min_deg: f64,
    pub max_deg: f64,
    pub velocity_limit_deg_s: Option<f64>,
}

/// `[ik.<limb>]`: the limb IK's swivel tables.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawIk {
    pub l_arm: Option<RawLimbIk>,
    pub r_arm: Option<RawLimbIk>,
    pub l_leg: Option<RawLimbIk>,
    pub r_leg: Option<RawLimbIk>,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawLimbIk {
    /// Edge of the cube centred on the limb's root, metres.
    pub cube_m: Option<f64>,
    /// Swivel at the cube's 8 corners, index 4x + 2y + z, degrees.
    pub swivel_deg: Option<Vec<f64>>,
}
