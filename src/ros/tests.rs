//! Against what rmw_zenoh publishes (its design document's examples) and what its own code and
//! rosbags produce for the same inputs.

use super::msg::*;
use super::*;

/// From rmw_zenoh's design document (String) and its interop listings (the others).
#[test]
fn type_hashes_are_those_ros_2_jazzy_uses() {
    for (name, hash) in [
        ("std_msgs/msg/String", "df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"),
        ("builtin_interfaces/msg/Time", "b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197"),
        ("std_msgs/msg/Header", "f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01"),
        ("sensor_msgs/msg/JointState", "a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e"),
        (
            "geometry_msgs/msg/TransformStamped",
            "0a241f87d04668d94099cbb5ba11691d5ad32c2f29682e4eb5653424bd275206",
        ),
        ("tf2_msgs/msg/TFMessage", "e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"),
    ] {
        assert_eq!(type_hash(name).unwrap(), format!("RIHS01_{hash}"), "{name}");
    }
    assert_eq!(type_hash("nav_msgs/msg/Odometry"), Err(TypeError::Unknown("nav_msgs/msg/Odometry".into())));
}

#[test]
fn keys_and_tokens_are_written_as_rmw_zenoh_writes_them() {
    let chatter = Topic::new("/chatter", "std_msgs/msg/String", 7).unwrap();
    let hash = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18";
    assert_eq!(chatter.data_key(0), format!("0/chatter/std_msgs::msg::dds_::String_/{hash}"));
    let robot1 = Topic::new("/robot1/chatter", "std_msgs/msg/String", 7).unwrap();
    assert_eq!(robot1.data_key(0), format!("0/robot1/chatter/std_msgs::msg::dds_::String_/{hash}"));
    let talker = Node {
        domain: 2,
        zid: "8b20917502ee955ac4476e0266340d5c".into(),
        id: 0,
        namespace: "/".into(),
        name: "talker".into(),
    };
    assert_eq!(
        talker.publisher_token(10, &chatter),
        format!(
            "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/\
             std_msgs::msg::dds_::String_/{hash}/::,7:,:,:,,"
        )
    );
    let listener = Node { zid: "aac3178e146ba6f1fc6e6a4085e77f21".into(), name: "listener".into(), ..talker };
    assert_eq!(listener.token(), "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener");
    let heard = Topic::new("/chatter", "std_msgs/msg/String", 10).unwrap();
    assert_eq!(
        listener.subscription_token(10, &heard),
        format!(
            "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/10/MS/%/%/listener/%chatter/\
             std_msgs::msg::dds_::String_/{hash}/::,10:,:,:,,"
        )
    );
    // A namespace is mangled; the default depth is left out.
    let ns = Node { namespace: "/loa1_puppet".into(), ..listener };
    assert!(ns.token().ends_with("/NN/%/%loa1_puppet/listener"));
    assert_eq!(Qos { depth: 42 }.keyexpr(), "::,:,:,:,,");
}

/// The JointState publisher's GID and one sample's attachment, as rmw_zenoh's xxh3 and
/// zenoh-ext's serializer give them for the same token and values.
#[test]
fn gid_and_attachment_bytes() {
    let joints = Topic::new("/loa1_puppet/joint_states", "sensor_msgs/msg/JointState", 10).unwrap();
    assert_eq!(
        joints.data_key(0),
        "0/loa1_puppet/joint_states/sensor_msgs::msg::dds_::JointState_/\
         RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e"
    );
    let node = Node {
        domain: 0,
        zid: "8b20917502ee955ac4476e0266340d5c".into(),
        id: 0,
        namespace: "/".into(),
        name: "loa1_puppet".into(),
    };
    let token = node.publisher_token(1, &joints);
    assert_eq!(
        token,
        "@ros2_lv/0/8b20917502ee955ac4476e0266340d5c/0/1/MP/%/%/loa1_puppet/%loa1_puppet%joint_states/\
         sensor_msgs::msg::dds_::JointState_/\
         RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e/::,10:,:,:,,"
    );
    let g = gid(&token);
    let hex: String = g.iter().map(|b| format!("{b:02x}")).collect();
    assert_eq!(hex, "cc48bf0ded6d48629bd696341b967071");
    let a = attachment(1, 1_700_000_000_123_456_789, &g);
    assert_eq!(&a[..17], &[1, 0, 0, 0, 0, 0, 0, 0, 0x15, 0xcd, 0x85, 0x3d, 0xfe, 0x9c, 0x97, 0x17, 0x10]);
    assert_eq!(&a[17..], &g);
}

#[test]
fn ros_names_from_puppet_names() {
    assert_eq!(ros_name("loa1-puppet"), "loa1_puppet");
    assert_eq!(ros_name("robotis op3"), "robotis_op3");
    assert_eq!(ros_name("3 arms--x__"), "_3_arms_x");
    assert_eq!(ros_name("--"), "puppet");
    assert_eq!(ros_name("ok_name"), "ok_name");
    assert_eq!(dds_type_name("tf2_msgs/msg/TFMessage"), "tf2_msgs::msg::dds_::TFMessage_");
}

/// The two messages' bytes, as rosbags 0.11.9 serialises the same values for ROS 2 Jazzy.
#[test]
fn cdr_bytes_equal_rosbags() {
    let js = JointState {
        header: Header { stamp: Time { sec: 1_700_000_000, nanosec: 123_456_789 }, frame_id: String::new() },
        name: vec!["neck_yaw".into(), "neck_pitch".into()],
        position: vec![0.5, -0.25],
        velocity: vec![],
        effort: vec![],
    };
    let mut out = Vec::new();
    to_cdr(&js, &mut out);
    let hex = "0001000000f1536515cd5b07010000000000000002000000090000006e65636b5f79617700000000\
               0b0000006e65636b5f7069746368000002000000000000000000e03f000000000000d0bf\
               0000000000000000";
    assert_eq!(out.len(), 84);
    assert_eq!(to_hex(&out), hex.replace(' ', ""));
    let tf = TfMessage {
        transforms: vec![TransformStamped {
            header: Header { stamp: Time { sec: 1_700_000_000, nanosec: 5 }, frame_id: "world".into() },
            child_frame_id: "head".into(),
            transform: Transform {
                translation: Vector3 { x: 0.0, y: 0.0, z: 1.0 },
                rotation: Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 },
            },
        }],
    };
    to_cdr(&tf, &mut out);
    assert_eq!(out.len(), 100);
    let mut want = vec![0, 1, 0, 0, 1, 0, 0, 0, 0x00, 0xf1, 0x53, 0x65, 5, 0, 0, 0, 6, 0, 0, 0];
    want.extend(b"world\0\0\0");
    want.extend([5, 0, 0, 0]);
    want.extend(b"head\0");
    want.extend([0; 7]);
    for v in [0.0f64, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0] {
        want.extend(v.to_le_bytes());
    }
    assert_eq!(out, want);
    let back: TfMessage = cdr::deserialize(&out).unwrap();
    assert_eq!(back, tf);
}

fn to_hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}
