//! Configuration errors: every one names the file, line, column and key.

use std::fmt;
use std::path::PathBuf;

use super::source::KeyPath;
use crate::number::Number;
use crate::skeleton::{BodyError, ModelFileError};

/// What is wrong with a configuration value.
#[derive(Debug, thiserror::Error)]
pub enum ConfigErrorKind {
    /// The file itself could not be read (its message names it).
    #[error("{0}")]
    File(Box<crate::files::FileError>),
    #[error("TOML syntax error: {0}")]
    Syntax(String),
    /// Unknown key, wrong type, missing required key (from the deserializer).
    #[error("{0}")]
    Schema(String),
    #[error("servo id {id} is used twice (first by servo[{first}])")]
    DuplicateId { id: i64, first: usize },
    #[error("servo id {0} is outside 0–252")]
    IdOutOfRange(i64),
    #[error("unknown servo model `{0}` (known: XM430-W350, XL430-W250, XL330-M288)")]
    UnknownModel(String),
    #[error("unknown joint `{0}` (not an HAnim 2.0 joint name or alias)")]
    UnknownJoint(String),
    #[error("joint `{name}` ({canonical}) is not an LOA-1 joint; flinch actuates LOA-1 joints only")]
    NotLoa1 { name: String, canonical: &'static str },
    #[error("min_deg {min} is greater than max_deg {max}")]
    MinAboveMax { min: f64, max: f64 },
    #[error(
        "limit {angle_deg}° is tick {ticks} with offset_ticks {offset} and sign {sign}, outside the {model}'s 0–{max_ticks}"
    )]
    LimitOutsideRange {
        angle_deg: f64,
        ticks: i64,
        offset: i64,
        sign: i64,
        model: &'static str,
        max_ticks: u32,
    },
    #[error("offset_ticks {value} is outside 0–{max}")]
    OffsetOutOfRange { value: i64, max: u32 },
    #[error("sign must be 1 or -1, not {0}")]
    BadSign(i64),
    #[error("axis must have 3 components, found {0}")]
    AxisArity(usize),
    #[error("axis [{0}, {1}, {2}] has zero length")]
    ZeroAxis(f64, f64, f64),
    #[error(
        "axis is parallel to servo id {other_id}'s axis on the same joint {joint} (angle {angle_deg:.3}°)"
    )]
    ParallelAxes { other_id: u8, joint: &'static str, angle_deg: f64 },
    #[error(
        "axis is at {angle_deg:.3}° to servo id {other_id}'s axis, the previous one of joint {joint}; consecutive servo axes of a joint must be perpendicular"
    )]
    NotPerpendicular { other_id: u8, joint: &'static str, angle_deg: f64 },
    #[error("joint {joint} has {count} servos; at most 3 rotations make a joint")]
    TooManyServos { joint: &'static str, count: usize },
    #[error(
        "velocity limit {value} °/s must be positive and at most {max:.1} °/s (the {model}'s register range)"
    )]
    VelocityLimit { value: f64, max: f64, model: &'static str },
    #[error(
        "baud rate {0} is not an X-series rate (9600, 57600, 115200, 1000000, 2000000, 3000000, 4000000, 4500000)"
    )]
    BaudRate(i64),
    #[error("return delay {0} µs must be an even number of µs in 0–508")]
    ReturnDelay(i64),
    #[error("control rate {0} Hz must be in (0, 10000]")]
    Rate(f64),
    #[error("{0}")]
    WatchdogRate(String),
    #[error("only used with on_alert = \"reboot\"")]
    OnlyWithRebootPolicy,
    #[error("{count} hazards is more than a run holds ({max})")]
    TooManyHazards { count: usize, max: usize },
    #[error(
        "unknown segment `{0}` (LOA-1 segments: sacrum, pelvis, l_thigh, l_calf, l_hindfoot, l_middistal, l5, skull, l_upperarm, l_forearm, l_hand and the r_ ones)"
    )]
    UnknownSegment(String),
    #[error("skeleton scale {0} must be positive and finite")]
    Scale(f64),
    #[error("mesh: {0}")]
    Mesh(String),
    #[error(
        "segment_geometry = \"model\" needs a model file as the skeleton source; the built-in skeleton has no segment geometry"
    )]
    SegmentGeometryBuiltin,
    #[error("segment_geometry = \"model\", but the model {0} has no HAnimSegment with triangle geometry")]
    NoSegmentGeometry(String),
    /// The model's segment geometry has a fault (`file:line:column: what`); the skeleton
    /// itself loaded, and loads with `segment_geometry = "none"`.
    #[error("segment_geometry = \"model\", but the model's segment geometry is faulty: {0}")]
    SegmentGeometryFault(String),
    #[error("radius {0} m must be positive and finite")]
    Radius(f64),
    #[error("cannot load the skeleton model: {0}")]
    Model(#[source] ModelFileError),
    #[error("the skeleton model {model} has no {joint} joint, which this servo actuates")]
    MissingJoint { joint: &'static str, model: String },
    #[error("the skeleton cannot make an LOA-1 body: {0}")]
    Body(#[source] BodyError),
    #[error("{count} servos is more than one run can record ({max})")]
    PuppetTooLarge { count: usize, max: usize },
    #[error("the puppet has no servos")]
    NoServos,
    #[error("duration {0} s must be positive and finite")]
    Duration(f64),
    #[error("{} is out of range ({range})", Number(*value))]
    OutOfRange { value: f64, range: &'static str },
    /// Out of a range bounded by a constant, e.g. `within ±` [`MAX_GEOMETRY_M`](crate::proximity::MAX_GEOMETRY_M).
    #[error("{} is out of range ({range}{max} m)", Number(*value))]
    Bounded { value: f64, range: &'static str, max: f64 },
    #[error("a clip needs at least one keyframe")]
    NoKeyframes,
    #[error("time {t_s} s must be after the previous one ({previous} s) and not negative")]
    KeyframeTime { t_s: f64, previous: f64 },
    #[error("joint {joint} has {expected} servos, so it takes {expected} angles, not {found}")]
    AngleCount { joint: &'static str, expected: usize, found: usize },
    #[error("name `{name}` is already used by entry {first}")]
    DuplicateName { name: String, first: usize },
    #[error("the name must not be empty")]
    EmptyName,
    #[error("swivel_deg needs 8 values, one per cube corner (index 4x + 2y + z), found {0}")]
    SwivelCount(usize),
    #[error("`{value}` is not one of {choices}")]
    Choice { value: String, choices: &'static str },
    #[error("{0}")]
    Mocap(#[source] Box<crate::mocap::MocapError>),
}

/// A configuration error at a place in a file.
#[derive(Debug)]
pub struct ConfigError {
    pub file: PathBuf,
    pub line: u32,
    pub column: u32,
    pub key: KeyPath,
    pub kind: ConfigErrorKind,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        // A file that cannot be read names itself; one named at a key is placed there.
        if let ConfigErrorKind::File(e) = &self.kind
            && self.line == 0
        {
            return write!(f, "{e}");
        }
        write!(f, "{}:{}:{}: {}: {}", self.file.display(), self.line, self.column, self.key, self.kind)
    }
}

// The message already includes the underlying error (a model file's own position, an I/O
// error), so it is not repeated as a source.
impl std::error::Error for ConfigError {}
