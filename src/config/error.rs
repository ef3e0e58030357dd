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
    /// The text is not valid TOML; the parser's message.
    #[error("TOML syntax error: {0}")]
    Syntax(String),
    /// Unknown key, wrong type, missing required key (from the deserializer).
    #[error("{0}")]
    Schema(String),
    /// Two `[[servo]]` entries have the same id.
    #[error("servo id {id} is used twice (first by servo[{first}])")]
    DuplicateId {
        /// The servo id given twice.
        id: i64,
        /// Index (0-based) in `[[servo]]` of the entry that used it first.
        first: usize,
    },
    /// A servo id outside 0–252; the id given.
    #[error("servo id {0} is outside 0–252")]
    IdOutOfRange(i64),
    /// A servo `model` flinch does not know; the name given.
    #[error("unknown servo model `{0}` (known: XM430-W350, XL430-W250, XL330-M288)")]
    UnknownModel(String),
    /// A joint name that is neither an HAnim 2.0 joint name nor an alias; the name given.
    #[error("unknown joint `{0}` (not an HAnim 2.0 joint name or alias)")]
    UnknownJoint(String),
    /// A servo's joint is an H-Anim joint, but not one of the 18 of LOA-1.
    #[error("joint `{name}` ({canonical}) is not an LOA-1 joint; flinch actuates LOA-1 joints only")]
    NotLoa1 {
        /// The joint as written in the file.
        name: String,
        /// Its canonical HAnim 2.0 name.
        canonical: &'static str,
    },
    /// A servo's `min_deg` is above its `max_deg` (or one of them is not finite).
    #[error("min_deg {min} is greater than max_deg {max}")]
    MinAboveMax {
        /// `min_deg`, degrees.
        min: f64,
        /// `max_deg`, degrees.
        max: f64,
    },
    /// A servo's angle limit maps to a position outside the servo model's range.
    #[error(
        "limit {angle_deg}° is tick {ticks} with offset_ticks {offset} and sign {sign}, outside the {model}'s 0–{max_ticks}"
    )]
    LimitOutsideRange {
        /// The limit (`min_deg` or `max_deg`), degrees.
        angle_deg: f64,
        /// The position it maps to, ticks.
        ticks: i64,
        /// The servo's `offset_ticks`: its position at joint angle 0, ticks.
        offset: i64,
        /// The servo's `sign` (1 or -1): whether ticks grow with the joint angle or against it.
        sign: i64,
        /// The servo model's name.
        model: &'static str,
        /// The model's highest position, ticks.
        max_ticks: u32,
    },
    /// A servo's `offset_ticks` is outside the model's position range.
    #[error("offset_ticks {value} is outside 0–{max}")]
    OffsetOutOfRange {
        /// The `offset_ticks` given.
        value: i64,
        /// The model's highest position, ticks.
        max: u32,
    },
    /// A servo's `sign` is neither 1 nor -1; the value given.
    #[error("sign must be 1 or -1, not {0}")]
    BadSign(i64),
    /// A servo's `axis` does not have 3 components; the number it has.
    #[error("axis must have 3 components, found {0}")]
    AxisArity(usize),
    /// An axis of zero length (or not finite), so it has no direction; its x, y, z.
    #[error("axis [{0}, {1}, {2}] has zero length")]
    ZeroAxis(f64, f64, f64),
    /// Two servos of one joint turn about (nearly) the same axis.
    #[error(
        "axis is parallel to servo id {other_id}'s axis on the same joint {joint} (angle {angle_deg:.3}°)"
    )]
    ParallelAxes {
        /// The id (0–252) of the joint's earlier servo with that axis.
        other_id: u8,
        /// The joint's canonical name.
        joint: &'static str,
        /// The angle between the two axes, degrees.
        angle_deg: f64,
    },
    /// A servo's axis is not perpendicular to the axis of the joint's servo listed before it.
    #[error(
        "axis is at {angle_deg:.3}° to servo id {other_id}'s axis, the previous one of joint {joint}; consecutive servo axes of a joint must be perpendicular"
    )]
    NotPerpendicular {
        /// The id (0–252) of the joint's previous servo.
        other_id: u8,
        /// The joint's canonical name.
        joint: &'static str,
        /// The angle between the two axes, degrees.
        angle_deg: f64,
    },
    /// More than 3 servos are on one joint.
    #[error("joint {joint} has {count} servos; at most 3 rotations make a joint")]
    TooManyServos {
        /// The joint's canonical name.
        joint: &'static str,
        /// How many servos the file puts on it.
        count: usize,
    },
    /// A servo's `velocity_limit_deg_s` is not positive or above what the model's register holds.
    #[error(
        "velocity limit {value} °/s must be positive and at most {max:.1} °/s (the {model}'s register range)"
    )]
    VelocityLimit {
        /// The limit given, degrees per second.
        value: f64,
        /// The model's largest velocity limit, degrees per second.
        max: f64,
        /// The servo model's name.
        model: &'static str,
    },
    /// `[bus] baud_rate` is not a rate the X-series servos support; the rate given, bits per second.
    #[error(
        "baud rate {0} is not an X-series rate (9600, 57600, 115200, 1000000, 2000000, 3000000, 4000000, 4500000)"
    )]
    BaudRate(i64),
    /// `[[bus]]` is an empty array.
    #[error("no bus: give one [bus] table, or a [[bus]] table per bus")]
    NoBuses,
    /// More `[[bus]]` tables than flinch drives.
    #[error("{count} buses, at most {max}")]
    TooManyBuses {
        /// The buses given.
        count: usize,
        /// The most flinch drives.
        max: usize,
    },
    /// A bus of several names no port.
    #[error("bus {bus} has no port (several buses need one each)")]
    BusPortMissing {
        /// The bus, counted from 0.
        bus: usize,
    },
    /// Two buses name the same port.
    #[error("bus {bus}'s port {port} is bus {first}'s too")]
    BusPortShared {
        /// The bus, counted from 0.
        bus: usize,
        /// The bus that named it first.
        first: usize,
        /// The port.
        port: String,
    },
    /// A bus of several does not list its servos.
    #[error("bus {bus} lists no servos (with several buses each says which servos are on it)")]
    BusServosMissing {
        /// The bus, counted from 0.
        bus: usize,
    },
    /// A bus lists an ID no `[[servo]]` has.
    #[error("bus {bus} lists servo {id}, which no [[servo]] has")]
    BusUnknownServo {
        /// The bus, counted from 0.
        bus: usize,
        /// The ID listed.
        id: i64,
    },
    /// A servo listed on two buses (or twice on one).
    #[error("bus {bus} lists servo {id}, which is on bus {other} already")]
    BusServoTwice {
        /// The bus, counted from 0.
        bus: usize,
        /// The servo.
        id: u8,
        /// The bus it is on already.
        other: usize,
    },
    /// A servo on none of the buses.
    #[error("servo {id} is on none of the {buses} buses")]
    ServoOnNoBus {
        /// The servo.
        id: u8,
        /// How many buses there are.
        buses: usize,
    },
    /// `[bus] return_delay_us` is odd or outside 0–508; the delay given, microseconds.
    #[error("return delay {0} µs must be an even number of µs in 0–508")]
    ReturnDelay(i64),
    /// `[control] rate_hz` is not in (0, 10000]; the rate given, hertz.
    #[error("control rate {0} Hz must be in (0, 10000]")]
    Rate(f64),
    /// The control rate is too slow for the servos' Bus Watchdog (`safety.watchdog_ms`); the
    /// message says by how much and what to change.
    #[error("{0}")]
    WatchdogRate(String),
    /// `alert_reboots` or `alert_reboot_window_s` is set, but `on_alert` is not `"reboot"`.
    #[error("only used with on_alert = \"reboot\"")]
    OnlyWithRebootPolicy,
    /// A scenario has more hazards than a run can hold.
    #[error("{count} hazards is more than a run holds ({max})")]
    TooManyHazards {
        /// How many hazards the scenario lists.
        count: usize,
        /// The most a run holds.
        max: usize,
    },
    /// A name that is not an LOA-1 segment name or alias; the name given.
    #[error(
        "unknown segment `{0}` (LOA-1 segments: sacrum, pelvis, l_thigh, l_calf, l_hindfoot, l_middistal, l5, skull, l_upperarm, l_forearm, l_hand and the r_ ones)"
    )]
    UnknownSegment(String),
    /// A skeleton or mesh `scale` that is not positive and finite; the value given.
    #[error("skeleton scale {0} must be positive and finite")]
    Scale(f64),
    /// A mesh (an OBJ file or a model's segment geometry) that cannot be read or used; what is wrong.
    #[error("mesh: {0}")]
    Mesh(String),
    /// `segment_geometry = "model"` with the built-in skeleton, which has no meshes.
    #[error(
        "segment_geometry = \"model\" needs a model file as the skeleton source; the built-in skeleton has no segment geometry"
    )]
    SegmentGeometryBuiltin,
    /// `segment_geometry = "model"`, but the model has no segment with triangles; the model's file name.
    #[error("segment_geometry = \"model\", but the model {0} has no HAnimSegment with triangle geometry")]
    NoSegmentGeometry(String),
    /// The model's segment geometry has a fault (`file:line:column: what`); the skeleton
    /// itself loaded, and loads with `segment_geometry = "none"`.
    #[error("segment_geometry = \"model\", but the model's segment geometry is faulty: {0}")]
    SegmentGeometryFault(String),
    /// A `[body] radius_m` entry that is not positive and finite; the radius given, metres.
    #[error("radius {0} m must be positive and finite")]
    Radius(f64),
    /// The skeleton's model file cannot be read or parsed.
    #[error("cannot load the skeleton model: {0}")]
    Model(#[source] ModelFileError),
    /// A servo actuates a joint the skeleton model does not have.
    #[error("the skeleton model {model} has no {joint} joint, which this servo actuates")]
    MissingJoint {
        /// The joint's canonical name.
        joint: &'static str,
        /// The model's file name (`builtin` for the built-in skeleton).
        model: String,
    },
    /// The skeleton's joints do not make an LOA-1 body.
    #[error("the skeleton cannot make an LOA-1 body: {0}")]
    Body(#[source] BodyError),
    /// The puppet has more servos than a run can record.
    #[error("{count} servos is more than one run can record ({max})")]
    PuppetTooLarge {
        /// How many servos the puppet file lists.
        count: usize,
        /// The most a run records.
        max: usize,
    },
    /// The puppet file lists no `[[servo]]`.
    #[error("the puppet has no servos")]
    NoServos,
    /// A scenario's `duration_s` that is not positive and finite; the value given, seconds.
    #[error("duration {0} s must be positive and finite")]
    Duration(f64),
    /// A number outside the range its key accepts.
    #[error("{} is out of range ({range})", Number(*value))]
    OutOfRange {
        /// The value given (an integer key's value converted to `f64`).
        value: f64,
        /// The accepted range as shown to the user, with its unit (`1–99`, `(0, 1]`, `0–60 s`).
        range: &'static str,
    },
    /// Out of a range bounded by a constant, e.g. `within ±` [`MAX_GEOMETRY_M`](crate::proximity::MAX_GEOMETRY_M).
    #[error("{} is out of range ({range}{max} m)", Number(*value))]
    Bounded {
        /// The value given, metres.
        value: f64,
        /// The range up to its bound, as shown to the user (`> 0 and ≤ `).
        range: &'static str,
        /// The bound, metres.
        max: f64,
    },
    /// A `[network]` endpoint that is not `PROTOCOL/ADDRESS`; the text given.
    #[error("`{0}` is not a Zenoh endpoint (PROTOCOL/ADDRESS, e.g. tcp/127.0.0.1:7447)")]
    Endpoint(String),
    /// A `[network] hazards` key that is not a plain Zenoh key; the text given.
    #[error("`{0}` is not a plain Zenoh key (chunks of letters, digits, `_`, `-` and `.` joined by `/`)")]
    ZenohKey(String),
    /// A keyframe clip without keyframes.
    #[error("a clip needs at least one keyframe")]
    NoKeyframes,
    /// A keyframe (or path point) time that is negative or not after the one before.
    #[error("time {t_s} s must be after the previous one ({previous} s) and not negative")]
    KeyframeTime {
        /// The time given, seconds.
        t_s: f64,
        /// The previous keyframe's time, seconds (negative infinity for the first).
        previous: f64,
    },
    /// A keyframe gives a joint a different number of angles than the joint has servos.
    #[error("joint {joint} has {expected} servos, so it takes {expected} angles, not {found}")]
    AngleCount {
        /// The joint's canonical name.
        joint: &'static str,
        /// How many servos the puppet has on it.
        expected: usize,
        /// How many angles the keyframe gives.
        found: usize,
    },
    /// Two entries (hazards) have the same name.
    #[error("name `{name}` is already used by entry {first}")]
    DuplicateName {
        /// The name used twice.
        name: String,
        /// Index (0-based) of the entry that used it first.
        first: usize,
    },
    /// An empty name (or file name) where one is required.
    #[error("the name must not be empty")]
    EmptyName,
    /// An `[ik.<limb>] swivel_deg` table without exactly 8 values; the number it has.
    #[error("swivel_deg needs 8 values, one per cube corner (index 4x + 2y + z), found {0}")]
    SwivelCount(usize),
    /// A string that is not one of the values its key accepts.
    #[error("`{value}` is not one of {choices}")]
    Choice {
        /// The value given.
        value: String,
        /// The accepted values, as shown to the user.
        choices: &'static str,
    },
    /// A motion-capture (BVH) clip that cannot be loaded or mapped onto the puppet.
    #[error("{0}")]
    Mocap(#[source] Box<crate::mocap::MocapError>),
}

/// A configuration error at a place in a file.
#[derive(Debug)]
pub struct ConfigError {
    /// The file the error is in.
    pub file: PathBuf,
    /// The line, 1-based (0 when the file itself could not be read).
    pub line: u32,
    /// The column, 1-based, in characters (0 when the file itself could not be read).
    pub column: u32,
    /// The key the error concerns (the top level when none does).
    pub key: KeyPath,
    /// What is wrong.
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
