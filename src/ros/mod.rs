//! ROS 2 on Zenoh, the rmw_zenoh way: names, key expressions, liveliness tokens, type hashes,
//! attachments and messages, as text and bytes (no I/O here; the network bridge sends them).
//!
//! The formats are those of rmw_zenoh for ROS 2 Jazzy (0.2.4 and later), its design document
//! (`docs/design.md` in ros2/rmw_zenoh, "Topic and Service name mapping to Zenoh key expressions",
//! "Publishers" and "Graph Cache"):
//!
//! - data key: `<domain>/<topic without its leading slash>/<pkg>::msg::dds_::<Name>_/RIHS01_<hash>`;
//! - liveliness tokens: `@ros2_lv/<domain>/<zid>/<node id>/<entity id>/<kind>/<enclave>/
//!   <namespace>/<node>[/<topic>/<type>/<hash>/<qos>]`, with `/` in names written `%`;
//! - attachment: sequence number and source time (i64 little-endian each), then the 16-byte
//!   publisher GID with its length byte (33 bytes);
//! - type hash: REP 2011's RIHS01, SHA-256 of the type description as rosidl writes it.

pub mod msg;

use sha2::{Digest, Sha256};

/// The liveliness tokens' admin space.
pub const ADMIN_SPACE: &str = "@ros2_lv";
/// An enclave or namespace not set, as tokens write it.
pub const UNSET: &str = "%";

/// A ROS name from any text (a puppet's name): letters, digits and underscores, no repeated
/// underscores, not starting with a digit (`loa1-puppet` → `loa1_puppet`, `3 arms` → `_3_arms`).
#[must_use]
pub fn ros_name(text: &str) -> String {
    let mut out = String::with_capacity(text.len() + 1);
    for c in text.chars() {
        let c = if c.is_ascii_alphanumeric() { c } else { '_' };
        if !(c == '_' && out.ends_with('_')) {
            out.push(c);
        }
    }
    let trimmed = out.trim_end_matches('_');
    let mut name = trimmed.to_owned();
    if name.is_empty() {
        name.push_str("puppet");
    } else if name.starts_with(|c: char| c.is_ascii_digit()) {
        name.insert(0, '_');
    }
    name
}

/// A name with each `/` written `%`, as liveliness tokens carry names.
#[must_use]
pub fn mangle(name: &str) -> String {
    name.replace('/', "%")
}

/// A field's type in a type description (rosidl's `FieldType`): its id and, for nested types,
/// the type's name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FieldType {
    /// rosidl's type id (`type_description_interfaces/msg/FieldType`).
    pub id: u8,
    /// `pkg/msg/Name` of a nested type, else empty.
    pub nested: &'static str,
}

/// The type ids used here (rosidl's `FIELD_TYPE_NAME_TO_ID`): a sequence `T[]` is T + 144.
pub mod type_id {
    /// A nested message.
    pub const NESTED: u8 = 1;
    /// `int32`.
    pub const INT32: u8 = 6;
    /// `uint32`.
    pub const UINT32: u8 = 7;
    /// `float64`.
    pub const DOUBLE: u8 = 11;
    /// `string`.
    pub const STRING: u8 = 17;
    /// Added to a type's id for an unbounded sequence of it.
    pub const SEQUENCE: u8 = 144;
}

/// One message type's fields, in declaration order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TypeDescription {
    /// `pkg/msg/Name`.
    pub name: &'static str,
    /// (field name, type).
    pub fields: &'static [(&'static str, FieldType)],
}

const fn plain(id: u8) -> FieldType {
    FieldType { id, nested: "" }
}
const fn nested(name: &'static str) -> FieldType {
    FieldType { id: type_id::NESTED, nested: name }
}

/// The message types flinch sends and those they are made of (ROS 2 Jazzy definitions).
pub const TYPES: &[TypeDescription] = &[
    TypeDescription {
        name: "builtin_interfaces/msg/Time",
        fields: &[("sec", plain(type_id::INT32)), ("nanosec", plain(type_id::UINT32))],
    },
    TypeDescription {
        name: "std_msgs/msg/Header",
        fields: &[("stamp", nested("builtin_interfaces/msg/Time")), ("frame_id", plain(type_id::STRING))],
    },
    TypeDescription { name: "std_msgs/msg/String", fields: &[("data", plain(type_id::STRING))] },
    TypeDescription {
        name: "sensor_msgs/msg/JointState",
        fields: &[
            ("header", nested("std_msgs/msg/Header")),
            ("name", plain(type_id::STRING + type_id::SEQUENCE)),
            ("position", plain(type_id::DOUBLE + type_id::SEQUENCE)),
            ("velocity", plain(type_id::DOUBLE + type_id::SEQUENCE)),
            ("effort", plain(type_id::DOUBLE + type_id::SEQUENCE)),
        ],
    },
    TypeDescription {
        name: "geometry_msgs/msg/Vector3",
        fields: &[
            ("x", plain(type_id::DOUBLE)),
            ("y", plain(type_id::DOUBLE)),
            ("z", plain(type_id::DOUBLE)),
        ],
    },
    TypeDescription {
        name: "geometry_msgs/msg/Quaternion",
        fields: &[
            ("x", plain(type_id::DOUBLE)),
            ("y", plain(type_id::DOUBLE)),
            ("z", plain(type_id::DOUBLE)),
            ("w", plain(type_id::DOUBLE)),
        ],
    },
    TypeDescription {
        name: "geometry_msgs/msg/Transform",
        fields: &[
            ("translation", nested("geometry_msgs/msg/Vector3")),
            ("rotation", nested("geometry_msgs/msg/Quaternion")),
        ],
    },
    TypeDescription {
        name: "geometry_msgs/msg/TransformStamped",
        fields: &[
            ("header", nested("std_msgs/msg/Header")),
            ("child_frame_id", plain(type_id::STRING)),
            ("transform", nested("geometry_msgs/msg/Transform")),
        ],
    },
    TypeDescription {
        name: "tf2_msgs/msg/TFMessage",
        fields: &[(
            "transforms",
            FieldType {
                id: type_id::NESTED + type_id::SEQUENCE,
                nested: "geometry_msgs/msg/TransformStamped",
            },
        )],
    },
];

fn description(name: &str) -> Option<&'static TypeDescription> {
    TYPES.iter().find(|t| t.name == name)
}

/// Why a type hash could not be made.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TypeError {
    /// A type (or one it refers to) is not among [`TYPES`].
    #[error("no description of ROS type {0}")]
    Unknown(String),
}

/// REP 2011's type hash of `name` (`RIHS01_` and 64 hex digits): SHA-256 of the type description
/// as rosidl's generator writes it, with the types it refers to, each once, sorted by name, and
/// default values left out.
///
/// # Errors
/// [`TypeError::Unknown`] for a type not among [`TYPES`].
pub fn type_hash(name: &str) -> Result<String, TypeError> {
    let top = description(name).ok_or_else(|| TypeError::Unknown(name.to_owned()))?;
    let mut referenced: Vec<&'static str> = Vec::new();
    let mut todo = vec![top];
    while let Some(t) = todo.pop() {
        for (_, f) in t.fields {
            if !f.nested.is_empty() && f.nested != top.name && !referenced.contains(&f.nested) {
                referenced.push(f.nested);
                todo.push(description(f.nested).ok_or_else(|| TypeError::Unknown(f.nested.to_owned()))?);
            }
        }
    }
    referenced.sort_unstable();
    let individual = |t: &TypeDescription| {
        let fields: Vec<String> = t
            .fields
            .iter()
            .map(|(n, f)| {
                format!(
                    "{{\"name\": \"{n}\", \"type\": {{\"type_id\": {}, \"capacity\": 0, \
                     \"string_capacity\": 0, \"nested_type_name\": \"{}\"}}}}",
                    f.id, f.nested
                )
            })
            .collect();
        format!("{{\"type_name\": \"{}\", \"fields\": [{}]}}", t.name, fields.join(", "))
    };
    let refs: Vec<String> = referenced.iter().filter_map(|n| description(n)).map(individual).collect();
    let json = format!(
        "{{\"type_description\": {}, \"referenced_type_descriptions\": [{}]}}",
        individual(top),
        refs.join(", ")
    );
    let digest = Sha256::digest(json.as_bytes());
    let hex: String = digest.iter().map(|b| format!("{b:02x}")).collect();
    Ok(format!("RIHS01_{hex}"))
}

/// A type's name as DDS and rmw_zenoh write it: `pkg/msg/Name` → `pkg::msg::dds_::Name_`.
#[must_use]
pub fn dds_type_name(name: &str) -> String {
    match name.rsplit_once('/') {
        Some((ns, last)) => format!("{}::dds_::{last}_", ns.replace('/', "::")),
        None => format!("dds_::{name}_"),
    }
}

/// A topic's QoS, as far as flinch sets it: reliable, volatile, keep-last `depth`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// History depth.
    pub depth: u32,
}

impl Qos {
    /// The token's QoS field: rmw_zenoh writes only what differs from its defaults (reliable,
    /// volatile, keep-last 42, infinite durations, automatic liveliness).
    #[must_use]
    pub fn keyexpr(&self) -> String {
        let depth = if self.depth == 42 { String::new() } else { self.depth.to_string() };
        format!("::,{depth}:,:,:,,")
    }
}

/// One published topic: its ROS name, its type and QoS.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Topic {
    /// Fully qualified ROS name, e.g. `/loa1_puppet/joint_states`.
    pub name: String,
    /// `pkg/msg/Name`.
    pub type_name: &'static str,
    /// RIHS01 hash of the type.
    pub type_hash: String,
    /// Its QoS.
    pub qos: Qos,
}

impl Topic {
    /// A topic of a type among [`TYPES`].
    ///
    /// # Errors
    /// [`TypeError::Unknown`] for another type.
    pub fn new(name: &str, type_name: &'static str, depth: u32) -> Result<Topic, TypeError> {
        Ok(Topic { name: name.to_owned(), type_name, type_hash: type_hash(type_name)?, qos: Qos { depth } })
    }

    /// The key its samples are put on in `domain`.
    #[must_use]
    pub fn data_key(&self, domain: u32) -> String {
        let name = self.name.strip_prefix('/').unwrap_or(&self.name);
        let name = name.strip_suffix('/').unwrap_or(name);
        format!("{domain}/{name}/{}/{}", dds_type_name(self.type_name), self.type_hash)
    }
}

/// A ROS node on a Zenoh session, for its liveliness tokens.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Node {
    /// ROS domain id.
    pub domain: u32,
    /// The Zenoh session's id, as Zenoh prints it.
    pub zid: String,
    /// The node's id within its session.
    pub id: u32,
    /// Namespace, `/` for none.
    pub namespace: String,
    /// Node name.
    pub name: String,
}

impl Node {
    fn prefix(&self, entity: u32, kind: &str) -> String {
        let ns = if self.namespace.is_empty() || self.namespace == "/" {
            UNSET.to_owned()
        } else {
            mangle(&self.namespace)
        };
        format!(
            "{ADMIN_SPACE}/{}/{}/{}/{entity}/{kind}/{UNSET}/{ns}/{}",
            self.domain,
            self.zid,
            self.id,
            mangle(&self.name)
        )
    }

    /// The node's own liveliness token.
    #[must_use]
    pub fn token(&self) -> String {
        self.prefix(self.id, "NN")
    }

    /// The liveliness token of its publisher `entity` of `topic`.
    #[must_use]
    pub fn publisher_token(&self, entity: u32, topic: &Topic) -> String {
        self.topic_token(entity, "MP", topic)
    }

    /// The liveliness token of its subscription `entity` of `topic`.
    #[must_use]
    pub fn subscription_token(&self, entity: u32, topic: &Topic) -> String {
        self.topic_token(entity, "MS", topic)
    }

    fn topic_token(&self, entity: u32, kind: &str, topic: &Topic) -> String {
        format!(
            "{}/{}/{}/{}/{}",
            self.prefix(entity, kind),
            mangle(&topic.name),
            mangle(&dds_type_name(topic.type_name)),
            mangle(&topic.type_hash),
            topic.qos.keyexpr()
        )
    }
}

/// A publisher's GID: XXH3-128 of its liveliness token, low half then high half, little-endian.
#[must_use]
pub fn gid(token: &str) -> [u8; 16] {
    xxhash_rust::xxh3::xxh3_128(token.as_bytes()).to_le_bytes()
}

/// The attachment of one sample: sequence number (from 1), source time in ns since the Unix
/// epoch, and the publisher's GID after its length.
#[must_use]
pub fn attachment(sequence: i64, source_ns: i64, gid: &[u8; 16]) -> [u8; 33] {
    let mut out = [0u8; 33];
    out[..8].copy_from_slice(&sequence.to_le_bytes());
    out[8..16].copy_from_slice(&source_ns.to_le_bytes());
    out[16] = 16;
    out[17..].copy_from_slice(gid);
    out
}

#[cfg(test)]
mod tests;
