//! The puppet on a stage (`flinch run --zenoh [ENDPOINT]`): its measured joints and posed frames
//! as ROS 2 topics over Zenoh, the rmw_zenoh way ([`crate::ros`]), so a ROS 2 machine running
//! rmw_zenoh sees them.
//!
//! The recorder thread offers each cycle's sample; a bounded queue takes it to the
//! `flinch-network` thread, which encodes and puts it, and a full queue drops the sample and
//! counts it. The control loop never sees the network: a slow, flooded or unplugged network
//! costs the recorder a failed `try_send` at most.
//!
//! Topics, on the puppet's ROS name (`loa1-puppet` → `loa1_puppet`), as node `<puppet>`:
//! `/<puppet>/joint_states` (`sensor_msgs/msg/JointState`: measured positions and velocities,
//! each servo named as the revolute joint of `flinch export urdf`, `<H-Anim joint>_<axis>_id<ID>`,
//! so `robot_state_publisher` with that URDF poses the puppet's links) and `/tf` (`tf2_msgs/msg/TFMessage`: every joint's frame,
//! named `<puppet>/<joint>`, from the measured pose) and `/<puppet>/events` (`std_msgs/msg/String`:
//! each event of the run — reflexes, idle behaviours, faults — as the JSON of the MCAP's
//! `/events`, with its tick).

#[cfg(feature = "zenoh")]
mod bridge;
pub mod world;

use crate::config::scenario::NetworkSpec;
#[cfg(feature = "zenoh")]
pub use bridge::{Network, NetworkError};

/// Where `--zenoh` connects when given no endpoint: a router (or peer) on this computer at
/// Zenoh's default port, as rmw_zenoh's sessions do.
pub const DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";

/// How the puppet joins the stage.
#[derive(Debug, Clone, PartialEq)]
pub struct NetworkOptions {
    /// Endpoints to connect to (`tcp/HOST:PORT`).
    pub connect: Vec<String>,
    /// Endpoints to listen on.
    pub listen: Vec<String>,
    /// ROS domain id (`ROS_DOMAIN_ID`).
    pub domain: u32,
    /// The key hazard commands come from.
    pub hazards: String,
    /// Where the puppet stands in the world, metres.
    pub world_position: [f64; 3],
    /// How far it is turned about the world's +Y, degrees.
    pub world_yaw_deg: f64,
}

impl NetworkOptions {
    /// Where the puppet stands, for bringing world commands into its frame.
    #[must_use]
    pub fn world_pose(&self) -> world::WorldPose {
        world::WorldPose {
            position: glam::DVec3::from_array(self.world_position),
            yaw_rad: self.world_yaw_deg.to_radians(),
        }
    }
}

impl NetworkOptions {
    /// Connecting to `endpoint` only, in `domain`, at the world's origin.
    #[must_use]
    pub fn connecting(endpoint: &str, domain: u32) -> NetworkOptions {
        NetworkOptions {
            connect: vec![endpoint.to_owned()],
            listen: Vec::new(),
            domain,
            hazards: world::DEFAULT_HAZARD_KEY.to_owned(),
            world_position: [0.0; 3],
            world_yaw_deg: 0.0,
        }
    }

    /// The stage a run joins: the scenario's `[network]`, with `--zenoh`'s endpoint (`cli`)
    /// replacing its `connect`; `None` when neither asks for the network.
    #[must_use]
    pub fn of(spec: Option<&NetworkSpec>, cli: Option<&NetworkOptions>) -> Option<NetworkOptions> {
        let Some(spec) = spec else { return cli.cloned() };
        let listen = spec.listen.clone().unwrap_or_default();
        let connect = match (cli, &spec.connect) {
            (Some(c), _) => c.connect.clone(),
            (None, Some(c)) => c.clone(),
            (None, None) if listen.is_empty() => vec![DEFAULT_ENDPOINT.to_owned()],
            (None, None) => Vec::new(),
        };
        Some(NetworkOptions {
            connect,
            listen,
            domain: spec.domain.unwrap_or_else(|| cli.map_or_else(domain_from_env, |c| c.domain)),
            hazards: spec.hazards.clone().unwrap_or_else(|| world::DEFAULT_HAZARD_KEY.to_owned()),
            world_position: spec.world_position.unwrap_or([0.0; 3]),
            world_yaw_deg: spec.world_yaw_deg.unwrap_or(0.0),
        })
    }
}

/// The ROS domain id from `ROS_DOMAIN_ID`, 0 when it is unset or not a number.
#[must_use]
pub fn domain_from_env() -> u32 {
    std::env::var("ROS_DOMAIN_ID").ok().and_then(|v| v.trim().parse().ok()).unwrap_or(0)
}
