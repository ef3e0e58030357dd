//! What the control loop sends the recorder: one [`Sample`] per executed cycle (fixed-size, so
//! sending it never allocates), bracketed by a [`RunInfo`] and a [`RunEnd`].

use crate::puppet::MAX_SERVOS;
use crate::skeleton::Segment;
use crate::tick::{Behaviors, Event, MAX_EVENTS, ShutdownReason};

/// Most contacts one sample carries (the closest first); a limb has few segments to touch with.
pub const MAX_CONTACTS: usize = 4;

/// A body segment within a hazard's margin in a cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactSample {
    /// The touching segment.
    pub segment: Segment,
    /// The hazard's id in the run.
    pub hazard: u32,
    /// Signed surface distance, metres (negative: penetration depth).
    pub distance_m: f64,
    /// The closest point on the hazard's surface, metres (humanoid frame).
    pub hazard_point: [f64; 3],
    /// The escape normal: unit vector from the hazard toward the body.
    pub normal: [f64; 3],
}

/// One executed control cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Executed cycles so far, from 0; never skips.
    pub tick: u64,
    /// The cycle's scheduled time since the start of the run, seconds (an overrun shows as a gap).
    pub t_s: f64,
    /// How late the cycle started, µs.
    pub lateness_us: f64,
    /// Number of servos; the arrays below are valid up to it, in config order.
    pub n_servos: u16,
    /// Commanded joint angle per servo axis, radians.
    pub commanded_rad: [f64; MAX_SERVOS],
    /// Goal written per servo (ticks); `None` when the servo got no goal (torque off, e-stop).
    pub goal: [Option<i32>; MAX_SERVOS],
    /// Whether this cycle's goals went out on the bus: `Some(false)` when the write failed or was
    /// not attempted (the bus is lost), `None` when there were no goals to send.
    pub delivered: Option<bool>,
    /// Present Position per servo (ticks): the last good reading.
    pub present: [i32; MAX_SERVOS],
    /// Whether this cycle's read succeeded (false: `present` holds older values).
    pub read_ok: bool,
    /// Behaviour layers active in the cycle (the CSV's `behaviors` column).
    pub behaviors: Behaviors,
    /// Smallest signed distance from the body to any hazard, metres (infinite without hazards).
    pub min_hazard_distance_m: f64,
    /// The humanoid root's translation in the world, metres: where the controller placed the
    /// pelvis this tick (over the planted feet during a weight shift, where a travelling mocap
    /// clip takes it; zero when it stays put).
    pub root_m: [f64; 3],
    /// Time spent reading, computing and writing, µs (from the loop's clock).
    pub phase_us: [f64; 3],
    /// Segments within a hazard's margin, closest first; the filled slots come first.
    pub contacts: [Option<ContactSample>; MAX_CONTACTS],
    /// What happened in the cycle, in order: the filled slots come first, the rest are `None`
    /// (add with [`Sample::push_event`]).
    pub events: [Option<Event>; MAX_EVENTS],
    /// Events that did not fit.
    pub events_lost: u16,
}

impl Default for Sample {
    fn default() -> Self {
        Sample {
            tick: 0,
            t_s: 0.0,
            lateness_us: 0.0,
            n_servos: 0,
            commanded_rad: [0.0; MAX_SERVOS],
            goal: [None; MAX_SERVOS],
            delivered: None,
            present: [0; MAX_SERVOS],
            read_ok: false,
            behaviors: Behaviors::default(),
            min_hazard_distance_m: f64::INFINITY,
            root_m: [0.0; 3],
            phase_us: [0.0; 3],
            contacts: [None; MAX_CONTACTS],
            events: [None; MAX_EVENTS],
            events_lost: 0,
        }
    }
}

impl Sample {
    /// Adds an event, or counts it lost when the cycle's slots are full.
    pub fn push_event(&mut self, event: Event) {
        match self.events.iter_mut().find(|e| e.is_none()) {
            Some(slot) => *slot = Some(event),
            None => self.events_lost = self.events_lost.saturating_add(1),
        }
    }

    /// The events of this cycle.
    pub fn events(&self) -> impl Iterator<Item = &Event> {
        self.events.iter().flatten()
    }
}

/// Static facts of a run, sent once before the first sample.
#[derive(Debug, Clone, PartialEq)]
pub struct RunInfo {
    /// The puppet's name (`name` in its file).
    pub puppet: String,
    /// The scenario's name (`name` in its file, else the file's stem).
    pub scenario: String,
    /// Control rate, cycles per second (Hz).
    pub rate_hz: f64,
    /// The scenario's random seed (idle behaviours, simulated faults).
    pub seed: u64,
    /// `sim`, `sim-pty` or `hardware`.
    pub backend: String,
    /// Whether times come from the simulated clock (`--fast`).
    pub simulated_clock: bool,
    /// Servo IDs in config order.
    pub servo_ids: Vec<u8>,
    /// Name of each servo's commanded-angle column, in config order: `<joint>_<k>` with k the
    /// servo's place among its joint's servos (e.g. `l_shoulder_0`).
    pub axis_names: Vec<String>,
    /// Canonical joint name of each servo, in config order.
    pub joints: Vec<String>,
    /// The puppet's body and the hazards, for pictures of the run (`scene.json`).
    pub scene: Option<super::scene::Scene>,
}

/// Sent once after the last sample.
#[derive(Debug, Clone, PartialEq)]
pub struct RunEnd {
    /// Why the run ended.
    pub reason: ShutdownReason,
    /// Whether torque was confirmed off at the end, on every servo.
    pub torque_off: bool,
    /// Servos whose torque could not be confirmed off.
    pub torque_unconfirmed: Vec<u8>,
    /// Why the run could not start, for `startup_failed`.
    pub error: Option<String>,
    /// Samples the loop could not hand to the recorder (channel full).
    pub dropped_samples: u64,
    /// Cycles skipped by overruns.
    pub overruns: u64,
    /// Events after the last sample (faults while turning torque off, or of a failed start-up),
    /// counted with the last sample's tick.
    pub events: Vec<Event>,
    /// What the layers above the loop report, for `summary.json` (`reflexes`, `idle`, …).
    pub layers: super::summary::LayerReports,
}

/// A message to the recorder thread. Samples travel by value: a bounded channel's slots are
/// allocated once, so sending one never touches the heap.
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)]
pub enum Record {
    /// The run's static facts; first, and only once.
    Start(Box<RunInfo>),
    /// One executed cycle.
    Sample(Sample),
    /// The run's end; the recorder writes `summary.json` and stops.
    End(Box<RunEnd>),
}
