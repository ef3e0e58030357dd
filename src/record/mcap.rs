//! `trajectory.mcap`: the trajectory as JSON messages (schemas in JSON Schema), zstd-compressed
//! chunks, readable by the Foxglove tools and the Python `mcap` reader.
//!
//! Channels, one message per sample unless noted (`timestamp` is `{sec, nsec}` of `t_s`):
//!
//! | topic | schema | members |
//! |---|---|---|
//! | `/joint_states` | `flinch.JointStates` | `timestamp`, `tick`, `name[]` (axis names), `position[]` (commanded rad) |
//! | `/servo/goal` | `flinch.ServoGoals` | `timestamp`, `tick`, `id[]`, `goal[]` (ticks, `null` without a goal), `delivered` (`false`: the write failed or the bus was lost; `null` without goals) |
//! | `/servo/present` | `flinch.ServoPresent` | `timestamp`, `tick`, `id[]`, `present[]` (ticks), `read_ok` |
//! | `/behaviors` | `flinch.Behaviors` | `timestamp`, `tick`, `behaviors` (`walk+reflex`), `active[]` |
//! | `/hazard_distance` | `flinch.HazardDistance` | `timestamp`, `tick`, `min_distance_m` (`null` without hazards) |
//! | `/timing` | `flinch.Timing` | `timestamp`, `tick`, `t_s`, `lateness_us` |
//! | `/root` | `flinch.Root` | `timestamp`, `tick`, `translation_m[3]` (the humanoid root: the pelvis over the planted feet) |
//! | `/events` | `flinch.Event` | one per event: `timestamp`, `tick`, `t_s`, `type`, the event's fields |
//!
//! With the run's [`Scene`](super::scene::Scene) (every run has one), two channels in
//! Foxglove's own protobuf schemas show the body in Foxglove's 3D panel:
//!
//! | topic | schema | messages |
//! |---|---|---|
//! | `/tf` | `foxglove.FrameTransforms` | one per sample: a transform per joint, from its present positions |
//! | `/scene` | `foxglove.SceneUpdate` | the body's capsules, the hazards, contacts as arrows (when they change, and every second) |
//!
//! A metadata record `run` holds the [`RunInfo`] (lists as JSON text). Log and publish times are
//! `t_s` in ns, and nothing else time-dependent is written, so the same samples give the same
//! bytes. Phase times are left out: they are the only per-sample values not fixed by the
//! scenario and seed.

use std::collections::BTreeMap;
use std::io::{Seek, Write};
use std::path::PathBuf;
use std::sync::Arc;

use ::mcap::records::{MessageHeader, Metadata};
use ::mcap::{McapError, WriteOptions, Writer};
use serde::Serialize;
use serde::ser::{SerializeSeq, Serializer};

use super::RecordError;
use super::foxglove::Foxglove;
use super::live::{self, LiveServer};
use super::sample::{RunInfo, Sample};
use super::summary::EventData;
use crate::tick::Behaviors;
use foxglove::Encode as _;

/// The topics, in the order their channels are created.
pub const TOPICS: [&str; 8] = [
    "/joint_states",
    "/servo/goal",
    "/servo/present",
    "/behaviors",
    "/hazard_distance",
    "/timing",
    "/root",
    "/events",
];

/// The topics with one message per sample (all but `/events`).
pub const PER_SAMPLE_TOPICS: usize = 7;

/// The topics in Foxglove's schemas, after [`TOPICS`], when the run has a scene.
pub const FOXGLOVE_TOPICS: [&str; 2] = ["/tf", "/scene"];

/// Channel indices of the Foxglove topics.
const TF: usize = TOPICS.len();
const SCENE: usize = TOPICS.len() + 1;
const CHANNELS: usize = TOPICS.len() + FOXGLOVE_TOPICS.len();

const TIME: &str = r#"{"type":"object","title":"time","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}}}"#;

/// Schema name and the members besides `timestamp` and `tick`, as JSON Schema properties.
const SCHEMAS: [(&str, &str); 8] = [
    (
        "flinch.JointStates",
        r#""name":{"type":"array","items":{"type":"string"},"description":"axis names"},"position":{"type":"array","items":{"type":["number","null"]},"description":"commanded angles, rad"}"#,
    ),
    (
        "flinch.ServoGoals",
        r#""id":{"type":"array","items":{"type":"integer"}},"goal":{"type":"array","items":{"type":["integer","null"]},"description":"Goal Position written, ticks; null without a goal"},"delivered":{"type":["boolean","null"],"description":"whether the goals went out on the bus; null without goals"}"#,
    ),
    (
        "flinch.ServoPresent",
        r#""id":{"type":"array","items":{"type":"integer"}},"present":{"type":"array","items":{"type":"integer"},"description":"last good Present Position, ticks"},"read_ok":{"type":"boolean"}"#,
    ),
    (
        "flinch.Behaviors",
        r#""behaviors":{"type":"string","description":"active layers joined with +"},"active":{"type":"array","items":{"type":"string"}}"#,
    ),
    (
        "flinch.HazardDistance",
        r#""min_distance_m":{"type":["number","null"],"description":"smallest signed body-hazard distance, m; null without hazards"}"#,
    ),
    (
        "flinch.Timing",
        r#""t_s":{"type":"number","description":"scheduled time, s"},"lateness_us":{"type":["number","null"]}"#,
    ),
    (
        "flinch.Root",
        r#""translation_m":{"type":"array","items":{"type":"number"},"minItems":3,"maxItems":3,"description":"humanoid root translation in the world (x left, y up, z forward), m"}"#,
    ),
    (
        "flinch.Event",
        r#""t_s":{"type":"number"},"type":{"type":"string","enum":["behavior_start","behavior_stop","fault","reconnected","alert_reboot","hardware_error","overrun","estop","reset","shutdown_start","torque_off","reflex","events_lost"]}"#,
    ),
];

/// JSON text of a list, for metadata values.
fn json<T: Serialize>(list: &[T]) -> String {
    serde_json::to_string(list).expect("a list serializes to JSON")
}

fn schema_json(name: &str, members: &str) -> String {
    format!(
        r#"{{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"{name}","type":"object","properties":{{"timestamp":{TIME},"tick":{{"type":"integer","minimum":0}},{members}}}}}"#
    )
}

#[derive(Serialize, Clone, Copy)]
struct Time {
    sec: u32,
    nsec: u32,
}

/// `t_s` in ns, rounded; negative times clamp to 0.
fn time_ns(t_s: f64) -> u64 {
    // `as` saturates (and maps NaN to 0).
    (t_s * 1e9).round() as u64
}

fn time(ns: u64) -> Time {
    Time { sec: u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX), nsec: (ns % 1_000_000_000) as u32 }
}

/// What `put_with_list` writes, for its test.
#[cfg(test)]
#[derive(Serialize)]
struct JointStatesMsg<'a> {
    timestamp: Time,
    tick: u64,
    name: &'a [String],
    position: &'a [f64],
}

/// What `put_with_list` writes, for its test.
#[cfg(test)]
#[derive(Serialize)]
struct GoalsMsg<'a> {
    timestamp: Time,
    tick: u64,
    id: &'a [u8],
    goal: &'a [Option<i32>],
    delivered: Option<bool>,
}

/// What `put_with_list` writes, for its test.
#[cfg(test)]
#[derive(Serialize)]
struct PresentMsg<'a> {
    timestamp: Time,
    tick: u64,
    id: &'a [u8],
    present: &'a [i32],
    read_ok: bool,
}

/// Serializes the flags as their names, without allocating.
struct Active(Behaviors);

impl Serialize for Active {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut seq = serializer.serialize_seq(None)?;
        for b in self.0.iter() {
            seq.serialize_element(b.name())?;
        }
        seq.end()
    }
}

/// Serializes through `Display`, without allocating.
struct Joined(Behaviors);

impl Serialize for Joined {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_str(&self.0)
    }
}

#[derive(Serialize)]
struct BehaviorsMsg {
    timestamp: Time,
    tick: u64,
    behaviors: Joined,
    active: Active,
}

#[derive(Serialize)]
struct HazardMsg {
    timestamp: Time,
    tick: u64,
    /// serde_json writes a non-finite value as `null`.
    min_distance_m: f64,
}

#[derive(Serialize)]
struct TimingMsg {
    timestamp: Time,
    tick: u64,
    t_s: f64,
    lateness_us: f64,
}

#[derive(Serialize)]
struct RootMsg {
    timestamp: Time,
    tick: u64,
    translation_m: [f64; 3],
}

#[derive(Serialize)]
struct EventMsg<'a> {
    timestamp: Time,
    tick: u64,
    t_s: f64,
    #[serde(flatten)]
    data: &'a EventData,
}

/// The MCAP writer and what encoding a message needs.
struct Out<W: Write + Seek> {
    writer: Writer<W>,
    /// The file, for error messages.
    path: PathBuf,
    /// Channel IDs, in [`TOPICS`] then [`FOXGLOVE_TOPICS`] order.
    channels: [u16; CHANNELS],
    /// Next sequence number per channel.
    sequence: [u32; CHANNELS],
    /// The message being encoded, reused.
    buf: Vec<u8>,
    /// The live server's channel per channel, with `--foxglove`.
    live: [Option<Arc<foxglove::RawChannel>>; CHANNELS],
}

impl<W: Write + Seek> Out<W> {
    fn err(&self) -> impl Fn(McapError) -> RecordError + '_ {
        |source| RecordError::Mcap { path: self.path.clone(), source }
    }

    fn put<T: Serialize>(&mut self, channel: usize, ns: u64, msg: &T) -> Result<(), RecordError> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, msg).expect("messages serialize to JSON");
        self.write(channel, ns)
    }

    /// Writes `{"timestamp":…,"tick":…,"<list>":<list>,"<values>":<values>[,"<flag>":<flag>]}`,
    /// the bytes serde_json gives the message structs, with the run's constant list (axis
    /// names, servo ids) copied in already serialized rather than escaped anew every sample.
    fn put_with_list<T: Serialize + ?Sized>(
        &mut self,
        (channel, ns, timestamp, tick): (usize, u64, Time, u64),
        list: (&str, &[u8]),
        values: (&str, &T),
        flag: Option<(&str, Option<bool>)>,
    ) -> Result<(), RecordError> {
        fn key(buf: &mut Vec<u8>, name: &str) {
            buf.extend_from_slice(b",\"");
            buf.extend_from_slice(name.as_bytes());
            buf.extend_from_slice(b"\":");
        }
        let buf = &mut self.buf;
        buf.clear();
        buf.extend_from_slice(br#"{"timestamp":"#);
        serde_json::to_writer(&mut *buf, &timestamp).expect("a time serializes to JSON");
        key(buf, "tick");
        serde_json::to_writer(&mut *buf, &tick).expect("a number serializes to JSON");
        key(buf, list.0);
        buf.extend_from_slice(list.1);
        key(buf, values.0);
        serde_json::to_writer(&mut *buf, values.1).expect("values serialize to JSON");
        if let Some((name, flag)) = flag {
            key(buf, name);
            serde_json::to_writer(&mut *buf, &flag).expect("a flag serializes to JSON");
        }
        buf.push(b'}');
        self.write(channel, ns)
    }

    /// Writes a message in a Foxglove schema (protobuf).
    fn put_protobuf<T: foxglove::Encode>(
        &mut self,
        channel: usize,
        ns: u64,
        msg: &T,
    ) -> Result<(), RecordError> {
        self.buf.clear();
        // Encoding into a growing Vec cannot run out of room.
        msg.encode(&mut self.buf).unwrap_or_else(|_| unreachable!("a Vec grows as needed"));
        self.write(channel, ns)
    }

    /// Writes the message in `buf`.
    fn write(&mut self, channel: usize, ns: u64) -> Result<(), RecordError> {
        let header = MessageHeader {
            channel_id: self.channels[channel],
            sequence: self.sequence[channel],
            log_time: ns,
            publish_time: ns,
        };
        self.sequence[channel] = self.sequence[channel].wrapping_add(1);
        if let Some(live) = &self.live[channel] {
            live::log(live, &self.buf, ns);
        }
        self.writer
            .write_to_known_channel(&header, &self.buf)
            .map_err(|source| RecordError::Mcap { path: self.path.clone(), source })
    }
}

/// Writes `trajectory.mcap` to `out`: [`McapWriter::start`] once, [`McapWriter::sample`] per
/// sample, then [`McapWriter::finish`].
pub struct McapWriter<W: Write + Seek> {
    out: Out<W>,
    /// Whether the channels exist.
    started: bool,
    n_servos: usize,
    /// The axis names and servo ids as JSON, the same in every sample.
    names_json: Vec<u8>,
    ids_json: Vec<u8>,
    /// `/tf` and `/scene`, when the run has a scene.
    foxglove: Option<Foxglove>,
    /// Serves every channel live too, from [`McapWriter::serve`].
    server: Option<Arc<LiveServer>>,
}

impl<W: Write + Seek> McapWriter<W> {
    /// Writes the MCAP header to `out`.
    pub fn new(out: W, path: impl Into<PathBuf>) -> Result<McapWriter<W>, RecordError> {
        let path = path.into();
        let writer = WriteOptions::new()
            .compression(Some(::mcap::Compression::Zstd))
            // zstd's fastest level: compression is the recorder thread's largest cost, and the
            // default level (3) makes the file only about 4 % smaller.
            .compression_level(1)
            // Single-threaded: no worker threads beside the control loop, and the output does
            // not depend on the machine's core count.
            .compression_threads(0)
            .profile("")
            .create(out)
            .map_err(|source| RecordError::Mcap { path: path.clone(), source })?;
        Ok(McapWriter {
            out: Out {
                writer,
                path,
                channels: [0; CHANNELS],
                sequence: [0; CHANNELS],
                buf: Vec::with_capacity(8192),
                live: std::array::from_fn(|_| None),
            },
            started: false,
            n_servos: 0,
            names_json: Vec::new(),
            ids_json: Vec::new(),
            foxglove: None,
            server: None,
        })
    }

    /// Also serves every channel on `server` from [`McapWriter::start`] on (`--foxglove`).
    pub fn serve(&mut self, server: Arc<LiveServer>) {
        self.server = Some(server);
    }

    /// Creates the schemas and channels and writes the `run` metadata.
    pub fn start(&mut self, info: &RunInfo) -> Result<(), RecordError> {
        let out = &mut self.out;
        let server = self.server.as_deref();
        for (i, (topic, (name, members))) in TOPICS.iter().zip(SCHEMAS).enumerate() {
            let schema = schema_json(name, members);
            let schema_id =
                out.writer.add_schema(name, "jsonschema", schema.as_bytes()).map_err(out.err())?;
            out.channels[i] =
                out.writer.add_channel(schema_id, topic, "json", &BTreeMap::new()).map_err(out.err())?;
            out.live[i] = server.and_then(|s| {
                s.channel(topic, foxglove::Schema::new(name, "jsonschema", schema.into_bytes()), "json")
            });
        }
        if let Some(scene) = &info.scene {
            let foxglove = Foxglove::new(scene)
                .map_err(|e| RecordError::Scene { path: out.path.clone(), message: e.to_string() })?;
            for (i, (topic, schema)) in FOXGLOVE_TOPICS
                .iter()
                .zip([
                    foxglove::messages::FrameTransforms::get_schema(),
                    foxglove::messages::SceneUpdate::get_schema(),
                ])
                .enumerate()
            {
                let schema = schema.expect("Foxglove's messages have schemas");
                let schema_id =
                    out.writer.add_schema(&schema.name, &schema.encoding, &schema.data).map_err(out.err())?;
                out.channels[TF + i] = out
                    .writer
                    .add_channel(schema_id, topic, "protobuf", &BTreeMap::new())
                    .map_err(out.err())?;
                out.live[TF + i] = server.and_then(|s| s.channel(topic, schema.clone(), "protobuf"));
            }
            self.foxglove = Some(foxglove);
        }
        let metadata = BTreeMap::from([
            ("puppet".to_owned(), info.puppet.clone()),
            ("scenario".to_owned(), info.scenario.clone()),
            ("rate_hz".to_owned(), info.rate_hz.to_string()),
            ("seed".to_owned(), info.seed.to_string()),
            ("backend".to_owned(), info.backend.clone()),
            ("simulated_clock".to_owned(), info.simulated_clock.to_string()),
            ("servo_ids".to_owned(), json(&info.servo_ids)),
            ("axis_names".to_owned(), json(&info.axis_names)),
            ("joints".to_owned(), json(&info.joints)),
        ]);
        out.writer.write_metadata(&Metadata { name: "run".to_owned(), metadata }).map_err(out.err())?;
        self.started = true;
        self.n_servos = info.servo_ids.len();
        self.names_json = json(&info.axis_names).into_bytes();
        self.ids_json = json(&info.servo_ids).into_bytes();
        Ok(())
    }

    /// Writes one sample's messages.
    pub fn sample(&mut self, s: &Sample) -> Result<(), RecordError> {
        if !self.started {
            return Err(RecordError::SampleBeforeStart { tick: s.tick });
        }
        let n = self.n_servos;
        if usize::from(s.n_servos) != n {
            return Err(RecordError::ServoCount { tick: s.tick, got: s.n_servos, expected: n });
        }
        let ns = time_ns(s.t_s);
        let (timestamp, tick) = (time(ns), s.tick);
        let out = &mut self.out;
        let (names, ids) = (&self.names_json[..], &self.ids_json[..]);
        let position = &s.commanded_rad[..n];
        out.put_with_list((0, ns, timestamp, tick), ("name", names), ("position", position), None)?;
        let delivered = Some(("delivered", s.delivered));
        out.put_with_list((1, ns, timestamp, tick), ("id", ids), ("goal", &s.goal[..n]), delivered)?;
        let read_ok = Some(("read_ok", Some(s.read_ok)));
        out.put_with_list((2, ns, timestamp, tick), ("id", ids), ("present", &s.present[..n]), read_ok)?;
        out.put(
            3,
            ns,
            &BehaviorsMsg { timestamp, tick, behaviors: Joined(s.behaviors), active: Active(s.behaviors) },
        )?;
        out.put(4, ns, &HazardMsg { timestamp, tick, min_distance_m: s.min_hazard_distance_m })?;
        out.put(5, ns, &TimingMsg { timestamp, tick, t_s: s.t_s, lateness_us: s.lateness_us })?;
        out.put(6, ns, &RootMsg { timestamp, tick, translation_m: s.root_m })?;
        let lost = (s.events_lost > 0).then_some(EventData::EventsLost { count: s.events_lost });
        for data in s.events().map(EventData::from_event).chain(lost) {
            out.put(7, ns, &EventMsg { timestamp, tick, t_s: s.t_s, data: &data })?;
        }
        if let Some(fox) = &mut self.foxglove {
            out.buf.clear();
            super::foxglove::encode_transforms(fox.transforms(s, ns), &mut out.buf);
            out.write(TF, ns)?;
            if let Some(update) = fox.scene_update(s, ns) {
                out.put_protobuf(SCENE, ns, &update)?;
            }
        }
        Ok(())
    }

    /// Writes the summary section and footer, flushes, and hands back the output.
    pub fn finish(self) -> Result<W, RecordError> {
        let mut out = self.out;
        out.writer.finish().map_err(out.err())?;
        let mut inner = out.writer.into_inner();
        inner.flush().map_err(|source| RecordError::Write { path: out.path, source })?;
        Ok(inner)
    }
}

#[cfg(test)]
mod tests {
    use std::io::Cursor;

    use super::*;
    use crate::puppet::MAX_SERVOS;
    use crate::record::synthetic;

    fn write(info: &RunInfo, samples: &[Sample]) -> Vec<u8> {
        let mut w = McapWriter::new(Cursor::new(Vec::new()), "trajectory.mcap").unwrap();
        w.start(info).unwrap();
        for s in samples {
            w.sample(s).unwrap();
        }
        w.finish().unwrap().into_inner()
    }

    fn json(data: &[u8]) -> serde_json::Value {
        serde_json::from_slice(data).unwrap()
    }

    /// Whether a JSON number is `x`. serde_json writes the shortest round-trip decimal, but its
    /// default parser may land one ULP off, so allow that.
    fn is(v: &serde_json::Value, x: f64) -> bool {
        v.as_f64().is_some_and(|y| y == x || (y - x).abs() <= f64::EPSILON * x.abs())
    }

    #[test]
    fn channels_counts_and_payloads_read_back() {
        let info = synthetic::info(6);
        let samples = synthetic::samples(&info, 3000);
        let bytes = write(&info, &samples);
        let n_events: usize =
            samples.iter().map(|s| s.events().count() + usize::from(s.events_lost > 0)).sum();
        assert!(n_events > 20);

        let summary = ::mcap::Summary::read(&bytes).unwrap().unwrap();
        let mut topics: Vec<&str> = summary.channels.values().map(|c| &*c.topic).collect();
        topics.sort_unstable();
        let mut expected = TOPICS.to_vec();
        expected.sort_unstable();
        assert_eq!(topics, expected);
        for c in summary.channels.values() {
            assert_eq!(c.message_encoding, "json");
            let schema = c.schema.as_ref().unwrap();
            assert_eq!(schema.encoding, "jsonschema");
            let parsed = json(&schema.data);
            assert_eq!(parsed["title"], *schema.name);
            assert!(parsed["properties"]["timestamp"].is_object());
        }
        let stats = summary.stats.unwrap();
        assert_eq!(stats.message_count, (PER_SAMPLE_TOPICS * samples.len() + n_events) as u64);
        assert_eq!(stats.message_start_time, 0);
        assert_eq!(stats.message_end_time, time_ns(samples.last().unwrap().t_s));
        assert!(stats.chunk_count >= 1);
        assert_eq!(summary.metadata_indexes.len(), 1);
        let run = ::mcap::read::metadata(&bytes, &summary.metadata_indexes[0]).unwrap();
        assert_eq!(run.name, "run");
        assert_eq!(run.metadata["servo_ids"], "[11,12,13,21,22,23]");
        assert_eq!(run.metadata["seed"], "42");

        let mut counts: BTreeMap<String, usize> = BTreeMap::new();
        let mut events = Vec::new();
        for m in ::mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            let topic = m.channel.topic.clone();
            let seq = counts.entry(topic.clone()).or_default();
            assert_eq!(m.sequence as usize, *seq, "{topic}");
            *seq += 1;
            let v = json(&m.data);
            let s = &samples[v["tick"].as_u64().unwrap() as usize];
            assert_eq!(m.log_time, time_ns(s.t_s));
            assert_eq!(
                v["timestamp"]["sec"].as_u64().unwrap() * 1_000_000_000
                    + v["timestamp"]["nsec"].as_u64().unwrap(),
                m.log_time
            );
            match &*topic {
                "/joint_states" => {
                    assert_eq!(v["name"][0], "l_shoulder_0");
                    assert_eq!(v["name"].as_array().unwrap().len(), 6);
                    assert!(is(&v["position"][2], s.commanded_rad[2]));
                }
                "/servo/goal" => {
                    assert_eq!(v["id"][3], 21);
                    for k in 0..6 {
                        assert_eq!(v["goal"][k].as_i64(), s.goal[k].map(i64::from));
                    }
                    assert_eq!(v["delivered"].as_bool(), s.delivered);
                }
                "/servo/present" => {
                    assert_eq!(v["present"][5].as_i64().unwrap(), i64::from(s.present[5]));
                    assert_eq!(v["read_ok"], s.read_ok);
                }
                "/behaviors" => {
                    assert_eq!(v["behaviors"], s.behaviors.to_string());
                    let active: Vec<&str> = s.behaviors.iter().map(|b| b.name()).collect();
                    assert_eq!(v["active"], serde_json::json!(active));
                }
                "/hazard_distance" => {
                    if s.min_hazard_distance_m.is_finite() {
                        assert!(is(&v["min_distance_m"], s.min_hazard_distance_m));
                    } else {
                        assert!(v["min_distance_m"].is_null());
                    }
                }
                "/timing" => {
                    assert!(is(&v["t_s"], s.t_s));
                    assert!(is(&v["lateness_us"], s.lateness_us));
                }
                "/root" => {
                    for k in 0..3 {
                        assert!(is(&v["translation_m"][k], s.root_m[k]), "root {k}");
                    }
                }
                "/events" => events.push(v),
                other => panic!("unexpected topic {other}"),
            }
        }
        for topic in &TOPICS[..PER_SAMPLE_TOPICS] {
            assert_eq!(counts[*topic], samples.len(), "{topic}");
        }
        assert_eq!(events.len(), n_events);
        let first_overrun = events.iter().find(|e| e["type"] == "overrun").unwrap();
        assert_eq!(first_overrun["skipped"], 2);
        assert!(first_overrun["late_us"].as_f64().unwrap() > 1000.0);
        let estop = events.iter().find(|e| e["type"] == "estop").unwrap();
        assert_eq!(estop["torque_off"], false);
        let fault = events.iter().find(|e| e["type"] == "fault").unwrap();
        assert_eq!(fault["kind"], "timeout");
        assert_eq!(fault["id"], 12);
        let start = events.iter().find(|e| e["type"] == "behavior_start").unwrap();
        assert_eq!(start["behavior"], "reflex");
        assert!(events.iter().any(|e| e["type"] == "shutdown_start" && e["reason"] == "signal"));
        assert!(events.iter().any(|e| e["type"] == "torque_off"));
        assert!(events.iter().any(|e| e["type"] == "events_lost" && e["count"] == 1));
    }

    #[test]
    fn same_stream_gives_same_bytes() {
        let info = synthetic::info(MAX_SERVOS);
        let samples = synthetic::samples(&info, 2000);
        let a = write(&info, &samples);
        assert_eq!(a, write(&info, &samples));
        // The data section is compressed.
        let summary = ::mcap::Summary::read(&a).unwrap().unwrap();
        assert!(
            summary
                .chunk_indexes
                .iter()
                .all(|c| c.compression == "zstd" && c.compressed_size < c.uncompressed_size)
        );
    }

    #[test]
    fn a_run_without_start_is_still_a_valid_file() {
        let w = McapWriter::new(Cursor::new(Vec::new()), "t.mcap").unwrap();
        let bytes = w.finish().unwrap().into_inner();
        assert_eq!(::mcap::MessageStream::new(&bytes).unwrap().count(), 0);
        let mut w = McapWriter::new(Cursor::new(Vec::new()), "t.mcap").unwrap();
        assert!(matches!(w.sample(&Sample::default()), Err(RecordError::SampleBeforeStart { tick: 0 })));
    }

    #[test]
    fn lists_copied_in_are_what_serde_json_writes() {
        let info = synthetic::info(6);
        let mut w = McapWriter::new(Cursor::new(Vec::new()), "t.mcap").unwrap();
        w.start(&info).unwrap();
        for s in synthetic::samples(&info, 200) {
            let (timestamp, tick, n) = (time(time_ns(s.t_s)), s.tick, 6);
            let (names, ids) = (w.names_json.clone(), w.ids_json.clone());
            let out = &mut w.out;
            out.put_with_list(
                (0, 0, timestamp, tick),
                ("name", &names),
                ("position", &s.commanded_rad[..n]),
                None,
            )
            .unwrap();
            let msg =
                JointStatesMsg { timestamp, tick, name: &info.axis_names, position: &s.commanded_rad[..n] };
            assert_eq!(out.buf, serde_json::to_vec(&msg).unwrap());
            let delivered = Some(("delivered", s.delivered));
            out.put_with_list((1, 0, timestamp, tick), ("id", &ids), ("goal", &s.goal[..n]), delivered)
                .unwrap();
            let msg =
                GoalsMsg { timestamp, tick, id: &info.servo_ids, goal: &s.goal[..n], delivered: s.delivered };
            assert_eq!(out.buf, serde_json::to_vec(&msg).unwrap());
            let read_ok = Some(("read_ok", Some(s.read_ok)));
            out.put_with_list((2, 0, timestamp, tick), ("id", &ids), ("present", &s.present[..n]), read_ok)
                .unwrap();
            let msg = PresentMsg {
                timestamp,
                tick,
                id: &info.servo_ids,
                present: &s.present[..n],
                read_ok: s.read_ok,
            };
            assert_eq!(out.buf, serde_json::to_vec(&msg).unwrap());
        }
    }

    #[test]
    fn times() {
        assert_eq!(time_ns(0.0005), 500_000);
        assert_eq!(time_ns(-1.0), 0);
        assert_eq!(time_ns(f64::NAN), 0);
        let t = time(time_ns(12.000_000_5));
        assert_eq!((t.sec, t.nsec), (12, 500));
    }
}
