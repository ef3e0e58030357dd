//! The ROS 2 messages flinch publishes, as their IDL defines them, and their CDR bytes (XCDR1
//! little-endian with the 4-byte encapsulation header, as rmw serialises them), by the `cdr`
//! crate over serde.

use serde::{Deserialize, Serialize};

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds within the second.
    pub nanosec: u32,
}

impl Time {
    /// The time `t_s` seconds after the epoch, rounded to the nanosecond; negative times are
    /// clamped to 0.
    #[must_use]
    pub fn from_secs(t_s: f64) -> Time {
        let ns = (t_s.max(0.0) * 1e9).round() as u64;
        let sec = (ns / 1_000_000_000).min(i32::MAX as u64) as i32;
        Time { sec, nanosec: (ns % 1_000_000_000) as u32 }
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Header {
    /// When the data was measured.
    pub stamp: Time,
    /// The frame the data is in.
    pub frame_id: String,
}

/// `sensor_msgs/msg/JointState`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct JointState {
    /// Stamp and frame.
    pub header: Header,
    /// One name per joint axis.
    pub name: Vec<String>,
    /// Radians.
    pub position: Vec<f64>,
    /// Radians per second.
    pub velocity: Vec<f64>,
    /// Newton-metres (empty: not measured).
    pub effort: Vec<f64>,
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Vector3 {
    /// Metres.
    pub x: f64,
    /// Metres.
    pub y: f64,
    /// Metres.
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

/// `geometry_msgs/msg/Transform`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    /// Of the child frame's origin in the parent frame.
    pub translation: Vector3,
    /// Of the child frame in the parent frame.
    pub rotation: Quaternion,
}

/// `geometry_msgs/msg/TransformStamped`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    /// Stamp and parent frame.
    pub header: Header,
    /// The frame placed.
    pub child_frame_id: String,
    /// Child in parent.
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TfMessage {
    /// The frames placed.
    pub transforms: Vec<TransformStamped>,
}

/// `std_msgs/msg/String`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct StringMsg {
    /// The text.
    pub data: String,
}

/// A message's CDR bytes, appended to `out` (cleared first).
pub fn to_cdr<T: Serialize>(msg: &T, out: &mut Vec<u8>) {
    out.clear();
    // Writing to a Vec cannot fail, nor can these types' serialisation (no maps, no bounds).
    cdr::serialize_into::<_, _, _, cdr::CdrLe>(&mut *out, msg, cdr::Infinite)
        .expect("CDR of a ROS message into memory");
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bytes of a JointState, laid out by hand from the CDR rules: the encapsulation header,
    /// then each field aligned to its size from the start of the data.
    #[test]
    fn joint_state_bytes_follow_the_cdr_rules() {
        let msg = JointState {
            header: Header { stamp: Time { sec: 3, nanosec: 5 }, frame_id: "ab".into() },
            name: vec!["q".into()],
            position: vec![1.5],
            velocity: vec![],
            effort: vec![],
        };
        let mut out = Vec::new();
        to_cdr(&msg, &mut out);
        let mut want = vec![0, 1, 0, 0]; // CDR little-endian, no options
        want.extend(3i32.to_le_bytes());
        want.extend(5u32.to_le_bytes());
        want.extend(3u32.to_le_bytes()); // "ab" with its NUL
        want.extend(b"ab\0");
        want.push(0); // pad to 4 (offset 15 → 16)
        want.extend(1u32.to_le_bytes()); // one name
        want.extend(2u32.to_le_bytes());
        want.extend(b"q\0");
        want.extend([0, 0]); // pad to 4 (26 → 28)
        want.extend(1u32.to_le_bytes()); // one position
        want.extend(1.5f64.to_le_bytes()); // at 32, aligned to 8
        want.extend(0u32.to_le_bytes()); // no velocity
        want.extend(0u32.to_le_bytes()); // no effort
        assert_eq!(out, want);
        let back: JointState = cdr::deserialize(&out).unwrap();
        assert_eq!(back, msg);
    }

    #[test]
    fn time_from_seconds() {
        assert_eq!(Time::from_secs(1.25), Time { sec: 1, nanosec: 250_000_000 });
        assert_eq!(Time::from_secs(-1.0), Time::default());
    }
}
