//! The Zenoh side of [`super`]: the session, its liveliness tokens and publishers, and the
//! thread that encodes and puts each sample.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::thread::JoinHandle;

use crossbeam_channel::{Receiver, Sender, TrySendError};
use zenoh::Wait;

/// Samples queued for the network thread before further ones are dropped (a second at 1 kHz).
const QUEUE: usize = 1024;
/// History depths the tokens announce, as ROS's own publishers of these topics use.
const JOINT_STATES_DEPTH: u32 = 10;
const TF_DEPTH: u32 = 100;
const EVENTS_DEPTH: u32 = 100;

/// The frame every puppet of a stage stands in on `/tf` (ROS's axes: +Z up).
pub const STAGE_FRAME: &str = "world";

/// Where a puppet's `base_link` is in the stage's frame: its world position and turn, from the
/// humanoid frame's axes (+Y up, +Z front, +X left) into ROS's (+Z up, +X front, +Y left).
fn stage_frame(pose: WorldPose) -> Transform {
    let p = pose.position;
    let q = glam::DQuat::from_rotation_z(pose.yaw_rad);
    Transform {
        translation: Vector3 { x: p.z, y: p.x, z: p.y },
        rotation: Quaternion { x: q.x, y: q.y, z: q.z, w: q.w },
    }
}

/// An event as `/<puppet>/events` carries it: the tick, its time, and the event as the MCAP's
/// `/events` and `summary.json` write it.
#[derive(serde::Serialize)]
struct EventText<'a> {
    tick: u64,
    t_s: f64,
    #[serde(flatten)]
    data: &'a EventData,
}

use super::NetworkOptions;
use super::world::{WorldCounts, WorldPose};
use crate::record::foxglove::Foxglove;
use crate::record::sample::{RunInfo, Sample};
use crate::record::summary::EventData;
use crate::ros::msg::{
    Header, JointState, Quaternion, StringMsg, TfMessage, Time, Transform, TransformStamped, Vector3, to_cdr,
};
use crate::ros::{Node, Topic, attachment, gid, ros_name};
use crate::runtime::command::RequestContext;

/// Why the network could not start.
#[derive(Debug, thiserror::Error)]
pub enum NetworkError {
    /// Zenoh refused the configuration (an endpoint that does not parse, say).
    #[error("zenoh configuration {key} = {value}: {message}")]
    Config {
        /// The configuration key.
        key: &'static str,
        /// The value given.
        value: String,
        /// Zenoh's error.
        message: String,
    },
    /// The session did not open (nothing listening at a `connect` endpoint, a port taken).
    #[error("zenoh session did not open: {0}")]
    Open(String),
    /// The thread could not start.
    #[error("cannot start the network thread: {0}")]
    Spawn(std::io::Error),
}

enum Message {
    Start(Box<RunInfo>),
    Sample(Box<Sample>),
}

/// The running network side of a puppet.
pub struct Network {
    session: zenoh::Session,
    tx: Sender<Message>,
    thread: Option<JoinHandle<()>>,
    /// The hazard subscription and its worker, once taken.
    world: std::sync::Mutex<Option<(zenoh::pubsub::Subscriber<()>, JoinHandle<()>)>>,
    counts: Arc<WorldCounts>,
    dropped: Arc<AtomicU64>,
    zid: String,
}

impl std::fmt::Debug for Network {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Network").field("zid", &self.zid).finish_non_exhaustive()
    }
}

impl Network {
    /// Opens a Zenoh session (peer mode, multicast scouting off) and starts the network thread.
    ///
    /// # Errors
    /// [`NetworkError`] when Zenoh refuses the configuration or the session does not open.
    pub fn open(options: &NetworkOptions) -> Result<Network, NetworkError> {
        let mut config = zenoh::Config::default();
        let json = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".to_owned());
        let settings = [
            ("mode", "\"peer\"".to_owned()),
            ("scouting/multicast/enabled", "false".to_owned()),
            ("connect/endpoints", json(&options.connect)),
            ("listen/endpoints", json(&options.listen)),
        ];
        for (key, value) in settings {
            config.insert_json5(key, &value).map_err(|e| NetworkError::Config {
                key,
                value: value.clone(),
                message: e.to_string(),
            })?;
        }
        let session = zenoh::open(config).wait().map_err(|e| NetworkError::Open(e.to_string()))?;
        let zid = session.zid().to_string();
        let (tx, rx) = crossbeam_channel::bounded(QUEUE);
        let domain = options.domain;
        let pose = options.world_pose();
        let id = zid.clone();
        let s = session.clone();
        let thread = std::thread::Builder::new()
            .name("flinch-network".to_owned())
            .spawn(move || serve(&s, &id, domain, pose, &rx))
            .map_err(NetworkError::Spawn)?;
        Ok(Network {
            session,
            tx,
            thread: Some(thread),
            world: std::sync::Mutex::new(None),
            counts: Arc::new(WorldCounts::default()),
            dropped: Arc::new(AtomicU64::new(0)),
            zid,
        })
    }

    /// Takes hazard commands from `key` (world coordinates; the puppet stands at `world`) into
    /// `ctx`'s hazards ([`super::world`]).
    ///
    /// # Errors
    /// [`NetworkError`] when the subscription or its worker cannot start.
    pub fn take_hazards(
        &self,
        ctx: Arc<RequestContext>,
        key: &str,
        world: super::world::WorldPose,
    ) -> Result<(), NetworkError> {
        let (intake, worker) =
            super::world::start(ctx, world, self.counts.clone()).map_err(NetworkError::Spawn)?;
        let subscriber = self
            .session
            .declare_subscriber(key.to_owned())
            .callback(move |sample| intake.take(&sample.payload().to_bytes()))
            .wait()
            .map_err(|e| NetworkError::Open(format!("subscribing to {key}: {e}")))?;
        *self.world.lock().unwrap_or_else(std::sync::PoisonError::into_inner) = Some((subscriber, worker));
        Ok(())
    }

    /// What the hazard commands from the network did so far.
    #[must_use]
    pub fn world_counts(&self) -> &WorldCounts {
        &self.counts
    }

    /// The Zenoh session's id.
    #[must_use]
    pub fn zid(&self) -> &str {
        &self.zid
    }

    /// For the recorder: the run starts (the topics are declared from it).
    pub fn start(&self, info: &RunInfo) {
        self.offer(Message::Start(Box::new(info.clone())));
    }

    /// For the recorder: one cycle's sample; dropped and counted when the queue is full.
    pub fn sample(&self, s: &Sample) {
        self.offer(Message::Sample(Box::new(*s)));
    }

    fn offer(&self, m: Message) {
        match self.tx.try_send(m) {
            Ok(()) | Err(TrySendError::Disconnected(_)) => {}
            Err(TrySendError::Full(_)) => {
                if self.dropped.fetch_add(1, Ordering::Relaxed) == 0 {
                    tracing::warn!("network: the queue to the network is full; samples are dropped");
                }
            }
        }
    }

    /// Samples dropped because the network thread fell behind.
    #[must_use]
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

impl Drop for Network {
    fn drop(&mut self) {
        // The subscription first: its callback holds the worker's queue, so the worker ends.
        let world = self.world.lock().unwrap_or_else(std::sync::PoisonError::into_inner).take();
        if let Some((subscriber, worker)) = world {
            if let Err(e) = subscriber.undeclare().wait() {
                tracing::debug!("network: undeclaring the hazard subscription: {e}");
            }
            let _ = worker.join();
            let c = &self.counts;
            let n = |a: &AtomicU64| a.load(Ordering::Relaxed);
            tracing::info!(
                "network: {} hazard commands received, {} merged into later moves, {} dropped, {} refused",
                n(&c.received),
                n(&c.merged),
                n(&c.dropped),
                n(&c.refused)
            );
        }
        // Hang up: the thread ends once it has sent what is queued.
        let (dead, _) = crossbeam_channel::bounded(1);
        drop(std::mem::replace(&mut self.tx, dead));
        if let Some(t) = self.thread.take()
            && t.join().is_err()
        {
            tracing::error!("network: the network thread panicked");
        }
        let dropped = self.dropped();
        if dropped > 0 {
            tracing::warn!("network: {dropped} samples were not sent: the network thread fell behind");
        }
    }
}

/// A publisher of one topic: its key, GID and sequence number.
struct Outlet {
    publisher: zenoh::pubsub::Publisher<'static>,
    gid: [u8; 16],
    sequence: i64,
    _token: zenoh::liveliness::LivelinessToken,
}

impl Outlet {
    fn declare(session: &zenoh::Session, node: &Node, entity: u32, topic: &Topic) -> zenoh::Result<Outlet> {
        let token_key = node.publisher_token(entity, topic);
        let token = session.liveliness().declare_token(token_key.clone()).wait()?;
        let publisher = session
            .declare_publisher(topic.data_key(node.domain))
            .congestion_control(zenoh::qos::CongestionControl::Drop)
            .wait()?;
        Ok(Outlet { publisher, gid: gid(&token_key), sequence: 0, _token: token })
    }

    fn put(&mut self, payload: &[u8]) {
        self.sequence += 1;
        let now_ns = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX));
        let att = attachment(self.sequence, now_ns, &self.gid);
        if let Err(e) = self.publisher.put(payload.to_vec()).attachment(att.to_vec()).wait() {
            tracing::debug!("network: put on {} failed: {e}", self.publisher.key_expr());
        }
    }
}

/// The declared topics of a started run.
struct Stage {
    joints: Outlet,
    tf: Outlet,
    events: Outlet,
    names: Vec<String>,
    /// Per servo: sign × 2π / ticks per turn, and the offset.
    scale: Vec<(f64, i32)>,
    previous: Option<(f64, Vec<f64>)>,
    poser: Option<Foxglove>,
    prefix: String,
    /// The stage's `world` → this puppet's `base_link`.
    stage_frame: Transform,
    /// Unix time of the run's start: messages are stamped with it plus the cycle's run time, as
    /// ROS tools expect of a stamp (and a `--fast` run's stamps advance faster than the clock).
    epoch_s: f64,
    msg: JointState,
    tf_msg: TfMessage,
    bytes: Vec<u8>,
    _node_token: zenoh::liveliness::LivelinessToken,
}

fn serve(session: &zenoh::Session, zid: &str, domain: u32, pose: WorldPose, rx: &Receiver<Message>) {
    let mut stage: Option<Stage> = None;
    while let Ok(m) = rx.recv() {
        match m {
            Message::Start(info) => match declare(session, zid, domain, pose, &info) {
                Ok(s) => stage = Some(s),
                Err(e) => tracing::error!("network: cannot declare the puppet's topics: {e}"),
            },
            Message::Sample(s) => {
                if let Some(stage) = stage.as_mut() {
                    stage.publish(&s);
                }
            }
        }
    }
}

fn declare(
    session: &zenoh::Session,
    zid: &str,
    domain: u32,
    pose: WorldPose,
    info: &RunInfo,
) -> zenoh::Result<Stage> {
    let name = ros_name(&info.puppet);
    let node = Node { domain, zid: zid.to_owned(), id: 0, namespace: "/".into(), name: name.clone() };
    let node_token = session.liveliness().declare_token(node.token()).wait()?;
    let joints_topic =
        Topic::new(&format!("/{name}/joint_states"), "sensor_msgs/msg/JointState", JOINT_STATES_DEPTH)?;
    let tf_topic = Topic::new("/tf", "tf2_msgs/msg/TFMessage", TF_DEPTH)?;
    let joints = Outlet::declare(session, &node, 1, &joints_topic)?;
    let tf = Outlet::declare(session, &node, 2, &tf_topic)?;
    let events_topic = Topic::new(&format!("/{name}/events"), "std_msgs/msg/String", EVENTS_DEPTH)?;
    let events = Outlet::declare(session, &node, 3, &events_topic)?;
    let scale = info.scene.as_ref().map_or_else(Vec::new, |scene| {
        scene
            .servos
            .iter()
            .map(|s| (f64::from(s.sign) * std::f64::consts::TAU / f64::from(s.ticks_per_rev), s.offset_ticks))
            .collect()
    });
    let poser = info.scene.as_ref().and_then(|scene| Foxglove::new(scene).ok());
    Ok(Stage {
        joints,
        tf,
        events,
        names: info
            .axis_names
            .iter()
            .zip(&info.servo_ids)
            .map(|(axis, &id)| crate::urdf::servo_joint_name(axis, id))
            .collect(),
        scale,
        previous: None,
        poser,
        prefix: format!("{name}/"),
        stage_frame: stage_frame(pose),
        epoch_s: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0.0, |d| d.as_secs_f64()),
        msg: JointState::default(),
        tf_msg: TfMessage::default(),
        bytes: Vec::new(),
        _node_token: node_token,
    })
}

impl Stage {
    fn publish(&mut self, s: &Sample) {
        let n = usize::from(s.n_servos).min(self.scale.len());
        let stamp = Time::from_secs(self.epoch_s + s.t_s);
        let position: Vec<f64> =
            (0..n).map(|i| self.scale[i].0 * f64::from(s.present[i] - self.scale[i].1)).collect();
        let velocity = match &self.previous {
            Some((t, p)) if s.t_s > *t && p.len() == n => {
                position.iter().zip(p).map(|(x, y)| (x - y) / (s.t_s - t)).collect()
            }
            _ => vec![0.0; n],
        };
        if s.read_ok {
            self.previous = Some((s.t_s, position.clone()));
        }
        self.msg.header = Header { stamp, frame_id: String::new() };
        if self.msg.name.len() != n {
            self.msg.name = self.names.iter().take(n).cloned().collect();
        }
        self.msg.position = position;
        self.msg.velocity = velocity;
        to_cdr(&self.msg, &mut self.bytes);
        self.joints.put(&self.bytes);
        for e in s.events() {
            let data = EventData::from_event(e);
            let text = EventText { tick: s.tick, t_s: s.t_s, data: &data };
            if let Ok(json) = serde_json::to_string(&text) {
                to_cdr(&StringMsg { data: json }, &mut self.bytes);
                self.events.put(&self.bytes);
            }
        }

        let Some(poser) = self.poser.as_mut() else { return };
        let ns = (s.t_s.max(0.0) * 1e9) as u64;
        let frames = poser.transforms(s, ns);
        self.tf_msg.transforms.clear();
        self.tf_msg.transforms.push(TransformStamped {
            header: Header { stamp, frame_id: STAGE_FRAME.to_owned() },
            child_frame_id: format!("{}base_link", self.prefix),
            transform: self.stage_frame,
        });
        for t in &frames.transforms {
            let (tr, q) = (t.translation.unwrap_or_default(), t.rotation.unwrap_or_default());
            self.tf_msg.transforms.push(TransformStamped {
                header: Header { stamp, frame_id: format!("{}{}", self.prefix, t.parent_frame_id) },
                child_frame_id: format!("{}{}", self.prefix, t.child_frame_id),
                transform: Transform {
                    translation: Vector3 { x: tr.x, y: tr.y, z: tr.z },
                    rotation: Quaternion { x: q.x, y: q.y, z: q.z, w: q.w },
                },
            });
        }
        to_cdr(&self.tf_msg, &mut self.bytes);
        self.tf.put(&self.bytes);
    }
}

impl crate::record::Outlet for Network {
    fn start(&self, info: &RunInfo) {
        Network::start(self, info);
    }
    fn sample(&self, s: &Sample) {
        Network::sample(self, s);
    }
    fn counts(&self) -> Vec<(&'static str, u64)> {
        let c = &self.counts;
        let n = |a: &AtomicU64| a.load(Ordering::Relaxed);
        vec![
            ("hazard_commands_received", n(&c.received)),
            ("hazard_commands_merged", n(&c.merged)),
            ("hazard_commands_dropped", n(&c.dropped)),
            ("hazard_commands_refused", n(&c.refused)),
            ("samples_unsent", self.dropped()),
        ]
    }
}
