//! The recorder: a thread fed by a bounded channel, writing a run directory.
//!
//! Only a run directory taken with [`RunDir`] is written: exclusively, for the run's life
//! ([`run_dir`] has the rule).
//!
//! The control loop hands each [`Record`] over with `try_send` and never waits: a full channel
//! is a dropped sample, which the loop counts and reports in [`RunEnd`]. The recorder writes:
//!
//! - `trajectory.csv` ([`csv`]): one row per executed cycle;
//! - `trajectory.mcap` ([`mcap`]): the same data as JSON messages on named channels, plus events;
//! - `summary.json` ([`summary`]): counts, latency percentiles, events, how the run ended.
//!
//! The two trajectory files hold only what the samples carry (times are the cycles' scheduled
//! times), so the same samples give the same bytes; wall-clock facts go to `summary.json` only.
//!
//! If writing fails, the thread logs the error and ends: the receiver goes away, the loop's
//! `try_send` fails from then on (counted as dropped), and [`RecorderHandle::finish`] returns
//! the error.

pub mod csv;
pub mod foxglove;
pub mod live;
pub mod mcap;
pub mod run_dir;
pub mod sample;
pub mod scene;
pub mod summary;

use std::fs::File;
use std::io::{self, BufWriter};
use std::path::{Path, PathBuf};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender};

use self::csv::CsvWriter;
use self::mcap::McapWriter;
pub use self::run_dir::{Access, RunDir};
use self::sample::{Record, RunEnd, RunInfo, Sample};
pub use self::summary::{LayerReports, RunSummary};
use self::summary::{RecorderStats, SummaryBuilder};
use crate::puppet::MAX_SERVOS;

/// File name of the per-cycle CSV in a run directory ([`csv`]).
pub const CSV_FILE: &str = "trajectory.csv";
/// File name of the MCAP recording in a run directory ([`mcap`]).
pub const MCAP_FILE: &str = "trajectory.mcap";
/// File name of the run's summary in a run directory ([`summary`]).
pub const SUMMARY_FILE: &str = "summary.json";

/// Output buffer per trajectory file.
const BUFFER_BYTES: usize = 256 * 1024;
/// The CSV's rows reach the file at least this often, so a killed process loses at most this
/// much of it (whole rows: it is flushed between rows).
const CSV_FLUSH_INTERVAL: Duration = Duration::from_secs(1);

/// Why recording failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The run directory (or a parent of it) could not be made.
    #[error("cannot create run directory {}", path.display())]
    CreateDir {
        /// The directory that could not be made.
        path: PathBuf,
        /// The OS's error.
        #[source]
        source: io::Error,
    },
    /// The run directory's path names something that is not a directory.
    #[error("run directory {} exists and is not a directory", path.display())]
    NotADirectory {
        /// The path given for the run directory.
        path: PathBuf,
    },
    /// The run directory already holds files (a finished run's, or not a run's) and no run
    /// holds its lock.
    #[error(
        "run directory {} already exists (it holds {}); pass another --log",
        path.display(),
        run_dir::list_entries(entries)
    )]
    Exists {
        /// The run directory.
        path: PathBuf,
        /// What it holds besides the lock file, sorted.
        entries: Vec<String>,
    },
    /// Another run holds the run directory's lock.
    #[error("run directory {} is in use by {}; pass another --log", path.display(), run_dir::holder(*pid))]
    InUse {
        /// The run directory.
        path: PathBuf,
        /// The process holding the lock, when its lock file says.
        pid: Option<u32>,
    },
    /// The run directory's entries could not be listed.
    #[error("cannot read run directory {}", path.display())]
    ReadDir {
        /// The run directory.
        path: PathBuf,
        /// The OS's error.
        #[source]
        source: io::Error,
    },
    /// The run directory's lock file could not be opened, locked or written.
    #[error("cannot lock {}", path.display())]
    Lock {
        /// The lock file.
        path: PathBuf,
        /// The OS's error.
        #[source]
        source: io::Error,
    },
    /// A file of the run could not be created.
    #[error("cannot create {}", path.display())]
    Create {
        /// The file.
        path: PathBuf,
        /// The OS's error.
        #[source]
        source: io::Error,
    },
    /// Writing or flushing a file of the run failed.
    #[error("cannot write {}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The OS's error.
        #[source]
        source: io::Error,
    },
    /// The MCAP writer failed on `trajectory.mcap`.
    #[error("cannot write {}", path.display())]
    Mcap {
        /// The MCAP file.
        path: PathBuf,
        /// The MCAP library's error.
        #[source]
        source: ::mcap::McapError,
    },
    /// The run's scene cannot be posed (its joints are not an LOA-1 tree).
    #[error("{}: {message}", path.display())]
    Scene {
        /// The file that was to show it.
        path: PathBuf,
        /// What is wrong with the scene.
        message: String,
    },
    /// `summary.json` could not be serialized.
    #[error("cannot write {}", path.display())]
    Json {
        /// The summary file.
        path: PathBuf,
        /// serde_json's error.
        #[source]
        source: serde_json::Error,
    },
    /// A CSV column name would need quoting (it is empty or holds a comma, quote or line
    /// break).
    #[error("{}: column name {name:?} would need quoting", path.display())]
    BadColumnName {
        /// The CSV file.
        path: PathBuf,
        /// The offending column name.
        name: String,
    },
    /// Two CSV columns have the same name.
    #[error("{}: column {name:?} appears twice", path.display())]
    DuplicateColumn {
        /// The CSV file.
        path: PathBuf,
        /// The repeated column name.
        name: String,
    },
    /// The run's axis names and servo IDs differ in number.
    #[error("the run has {axes} axis names for {servos} servos")]
    AxisCount {
        /// Axis names in the [`RunInfo`].
        axes: usize,
        /// Servo IDs in the [`RunInfo`].
        servos: usize,
    },
    /// The run has more servos than a [`Sample`] can carry.
    #[error("the run has {servos} servos, at most {MAX_SERVOS} can be recorded")]
    TooManyServos {
        /// Servos in the run.
        servos: usize,
    },
    /// A sample's servo count differs from the run's.
    #[error("the sample of tick {tick} has {got} servos, the run has {expected}")]
    ServoCount {
        /// The sample's tick.
        tick: u64,
        /// The sample's `n_servos`.
        got: u16,
        /// Servos in the run's [`RunInfo`].
        expected: usize,
    },
    /// A sample arrived before the [`Record::Start`].
    #[error("the sample of tick {tick} arrived before the run's start record")]
    SampleBeforeStart {
        /// The sample's tick.
        tick: u64,
    },
    /// A second [`Record::Start`] arrived.
    #[error("a second start record arrived")]
    SecondStart,
    /// The recorder thread could not be started.
    #[error("cannot start the recorder thread")]
    Spawn {
        /// The OS's error.
        #[source]
        source: io::Error,
    },
    /// The recorder thread panicked (no summary came back).
    #[error("the recorder thread panicked")]
    Panicked,
}

/// Writes one run directory, record by record, on the calling thread. [`spawn`] runs one on
/// the recorder thread.
pub struct RunWriter {
    /// Held while writing: the directory stays this run's.
    dir: RunDir,
    csv: CsvWriter<BufWriter<File>>,
    mcap: McapWriter<BufWriter<File>>,
    summary: SummaryBuilder,
    /// Servos of the run, once started.
    n_servos: Option<usize>,
    created: Instant,
    /// Time spent in this writer's methods.
    busy: Duration,
    /// When the CSV was last handed to the file.
    csv_flushed: Instant,
    /// Where the run also goes.
    outlets: Vec<std::sync::Arc<dyn Outlet>>,
}

fn create_file(path: PathBuf) -> Result<(BufWriter<File>, PathBuf), RecordError> {
    match File::create(&path) {
        Ok(f) => Ok((BufWriter::with_capacity(BUFFER_BYTES, f), path)),
        Err(source) => Err(RecordError::Create { path, source }),
    }
}

impl RunWriter {
    /// Creates the trajectory files in the taken directory `dir`.
    pub fn create(dir: &RunDir) -> Result<RunWriter, RecordError> {
        let created = Instant::now();
        let (csv_out, csv_path) = create_file(dir.path().join(CSV_FILE))?;
        let (mcap_out, mcap_path) = create_file(dir.path().join(MCAP_FILE))?;
        Ok(RunWriter {
            dir: dir.share(),
            csv: CsvWriter::new(csv_out, csv_path),
            mcap: McapWriter::new(mcap_out, mcap_path)?,
            summary: SummaryBuilder::new(),
            n_servos: None,
            created,
            busy: created.elapsed(),
            csv_flushed: created,
            outlets: Vec::new(),
        })
    }

    /// Hands the CSV rows written so far to the file when `CSV_FLUSH_INTERVAL` (1 s) has passed.
    pub fn flush_if_due(&mut self) -> Result<(), RecordError> {
        if self.csv_flushed.elapsed() >= CSV_FLUSH_INTERVAL {
            let t = Instant::now();
            self.csv.flush()?;
            self.csv_flushed = Instant::now();
            self.busy += t.elapsed();
        }
        Ok(())
    }

    /// The run directory.
    #[must_use]
    pub fn dir(&self) -> &Path {
        self.dir.path()
    }

    /// Writes the headers and channels of the run.
    pub fn start(&mut self, info: &RunInfo) -> Result<(), RecordError> {
        let t = Instant::now();
        if self.n_servos.is_some() {
            return Err(RecordError::SecondStart);
        }
        let servos = info.servo_ids.len();
        if servos > MAX_SERVOS {
            return Err(RecordError::TooManyServos { servos });
        }
        self.csv.write_header(info)?;
        self.mcap.start(info)?;
        if let Some(scene) = &info.scene {
            let path = self.dir.path().join(scene::SCENE_FILE);
            let mut text = serde_json::to_string(scene)
                .map_err(|source| RecordError::Json { path: path.clone(), source })?;
            text.push('\n');
            std::fs::write(&path, text).map_err(|source| RecordError::Write { path, source })?;
        }
        self.summary.start(info);
        for o in &self.outlets {
            o.start(info);
        }
        self.n_servos = Some(servos);
        self.busy += t.elapsed();
        Ok(())
    }

    /// Writes one cycle.
    pub fn sample(&mut self, s: &Sample) -> Result<(), RecordError> {
        let t = Instant::now();
        let Some(expected) = self.n_servos else {
            return Err(RecordError::SampleBeforeStart { tick: s.tick });
        };
        if usize::from(s.n_servos) != expected {
            return Err(RecordError::ServoCount { tick: s.tick, got: s.n_servos, expected });
        }
        self.csv.write_row(s)?;
        self.mcap.sample(s)?;
        self.summary.sample(s);
        for o in &self.outlets {
            o.sample(s);
        }
        self.busy += t.elapsed();
        self.flush_if_due()
    }

    /// Completes the trajectory files and writes `summary.json`; `end` is `None` when the run
    /// stopped without a [`RunEnd`].
    pub fn finish(self, end: Option<&RunEnd>) -> Result<RunSummary, RecordError> {
        let t = Instant::now();
        drop(self.csv.finish()?);
        drop(self.mcap.finish()?);
        let busy = self.busy + t.elapsed();
        let mut summary = self.summary.finish(
            end,
            RecorderStats { busy_s: busy.as_secs_f64(), wall_s: self.created.elapsed().as_secs_f64() },
        );
        if !self.outlets.is_empty() {
            let mut counts = std::collections::BTreeMap::new();
            for (key, n) in self.outlets.iter().flat_map(|o| o.counts()) {
                *counts.entry(key.to_owned()).or_insert(0) += n;
            }
            summary.layers.network = Some(counts);
        }
        let path = self.dir.path().join(SUMMARY_FILE);
        let mut text = serde_json::to_string_pretty(&summary)
            .map_err(|source| RecordError::Json { path: path.clone(), source })?;
        text.push('\n');
        std::fs::write(&path, text).map_err(|source| RecordError::Write { path, source })?;
        Ok(summary)
    }
}

/// The recorder thread, running until its run ends.
pub struct RecorderHandle {
    dir: PathBuf,
    thread: JoinHandle<Result<RunSummary, RecordError>>,
}

impl RecorderHandle {
    /// The run directory.
    #[must_use]
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Whether the thread has ended (after `End`, after every sender was dropped, or on error).
    #[must_use]
    pub fn is_finished(&self) -> bool {
        self.thread.is_finished()
    }

    /// Waits for the thread and returns the summary it wrote. Blocks until `End` was sent or
    /// every [`Sender`] was dropped.
    pub fn finish(self) -> Result<RunSummary, RecordError> {
        self.thread.join().map_err(|_| RecordError::Panicked)?
    }
}

/// Creates the run's files in `dir` and starts the `flinch-recorder` thread, which consumes
/// records until `End` or until every sender is dropped. `capacity` is the channel's size in
/// records (at least 1).
///
/// `dir` is the run directory this process took there with [`RunDir::take`] (handed to one
/// recorder only), or else is taken now.
pub fn spawn(dir: &Path, capacity: usize) -> Result<(Sender<Record>, RecorderHandle), RecordError> {
    spawn_serving(dir, capacity, None, Vec::new())
}

/// Where the recorder hands each run's start and samples besides its files (the network).
/// Called on the recorder thread: an outlet must not block.
pub trait Outlet: Send + Sync + std::fmt::Debug {
    /// The run starts.
    fn start(&self, info: &RunInfo);
    /// One cycle.
    fn sample(&self, s: &Sample);
    /// What it counted, for `summary.json`'s `network` (read when the recorder finishes).
    fn counts(&self) -> Vec<(&'static str, u64)> {
        Vec::new()
    }
}

/// Like [`spawn`], also serving every channel of `trajectory.mcap` on a live Foxglove server,
/// and handing the run to `outlets`.
pub fn spawn_serving(
    dir: &Path,
    capacity: usize,
    live: Option<std::sync::Arc<live::LiveServer>>,
    outlets: Vec<std::sync::Arc<dyn Outlet>>,
) -> Result<(Sender<Record>, RecorderHandle), RecordError> {
    let dir = match RunDir::hand_over(dir) {
        Some(taken) => taken,
        None => RunDir::take(dir)?,
    };
    let mut writer = RunWriter::create(&dir)?;
    if let Some(server) = live {
        writer.mcap.serve(server);
    }
    writer.outlets = outlets;
    let (tx, rx) = crossbeam_channel::bounded(capacity.max(1));
    let thread = std::thread::Builder::new()
        .name("flinch-recorder".to_owned())
        .spawn(move || {
            let result = run(&rx, writer);
            // Hang up before writing the summary, so the loop's sends fail fast from now on.
            drop(rx);
            let result = result.and_then(|(writer, end)| writer.finish(end.as_deref()));
            if let Err(err) = &result {
                tracing::error!("recorder stopped: {}", error_chain(err));
            }
            result
        })
        .map_err(|source| RecordError::Spawn { source })?;
    Ok((tx, RecorderHandle { dir: dir.path().to_path_buf(), thread }))
}

/// Consumes records until `End` (returned) or until every sender is gone (`None`).
fn run(
    rx: &Receiver<Record>,
    mut writer: RunWriter,
) -> Result<(RunWriter, Option<Box<RunEnd>>), RecordError> {
    loop {
        match rx.recv_timeout(CSV_FLUSH_INTERVAL) {
            Ok(Record::Start(info)) => writer.start(&info)?,
            Ok(Record::Sample(s)) => writer.sample(&s)?,
            Ok(Record::End(end)) => return Ok((writer, Some(end))),
            // A quiet loop (a stall, a long shutdown): what arrived still reaches the file.
            Err(crossbeam_channel::RecvTimeoutError::Timeout) => writer.flush_if_due()?,
            Err(crossbeam_channel::RecvTimeoutError::Disconnected) => return Ok((writer, None)),
        }
    }
}

/// The whole chain of an error, `a: b: c`.
#[must_use]
pub fn error_chain(err: &dyn std::error::Error) -> String {
    let mut text = err.to_string();
    let mut source = err.source();
    while let Some(e) = source {
        text.push_str(": ");
        text.push_str(&e.to_string());
        source = e.source();
    }
    text
}

/// `YYYYMMDDTHHMMSSZ` of a Unix time.
fn utc_stamp(unix_s: u64) -> String {
    let (days, secs) = (unix_s / 86_400, unix_s % 86_400);
    let (y, m, d) = civil_from_days(days as i64);
    format!("{y:04}{m:02}{d:02}T{:02}{:02}{:02}Z", secs / 3600, secs / 60 % 60, secs % 60)
}

/// The proleptic Gregorian date of a day count since 1970-01-01 (H. Hinnant, "chrono-Compatible
/// Low-Level Date Algorithms", `civil_from_days`): shift to eras of 400 years starting on
/// 0000-03-01, so the leap day ends each year.
fn civil_from_days(days: i64) -> (i64, u32, u32) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097); // day of era, [0, 146096]
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365; // [0, 399]
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100); // day of year from March 1, [0, 365]
    let mp = (5 * doy + 2) / 153; // month from March, [0, 11]
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y, m as u32, d as u32)
}

/// A synthetic run for the recorder's tests.
#[cfg(test)]
pub(crate) mod synthetic {
    use super::sample::{RunEnd, RunInfo, Sample};
    use crate::tick::{Behaviors, Event, FaultKind, ShutdownReason};

    /// A run of `n` servos at 500 Hz; the first six are named like a puppet's arms.
    pub fn info(n: usize) -> RunInfo {
        const ARMS: [(&str, &str, u8); 6] = [
            ("l_shoulder_0", "l_shoulder", 11),
            ("l_shoulder_1", "l_shoulder", 12),
            ("l_elbow_0", "l_elbow", 13),
            ("r_shoulder_0", "r_shoulder", 21),
            ("r_shoulder_1", "r_shoulder", 22),
            ("r_elbow_0", "r_elbow", 23),
        ];
        let (mut axis_names, mut joints, mut servo_ids) = (Vec::new(), Vec::new(), Vec::new());
        for k in 0..n {
            match ARMS.get(k) {
                Some(&(axis, joint, id)) => {
                    axis_names.push(axis.to_owned());
                    joints.push(joint.to_owned());
                    servo_ids.push(id);
                }
                None => {
                    axis_names.push(format!("joint{k}_0"));
                    joints.push(format!("joint{k}"));
                    servo_ids.push(100 + k as u8);
                }
            }
        }
        RunInfo {
            puppet: "test-puppet".into(),
            scenario: "synthetic".into(),
            rate_hz: 500.0,
            seed: 42,
            backend: "sim".into(),
            simulated_clock: true,
            servo_ids,
            axis_names,
            joints,
            scene: None,
        }
    }

    /// `ticks` samples: an overrun skipping 2 cycles every 250, a read timeout at 700, an
    /// e-stop (no goals) over 1000..1100, a reflex over 1500..1600, no hazards before 500, a
    /// cycle with one event too many at 1800, and a 200-cycle shutdown ending in torque off.
    pub fn samples(info: &RunInfo, ticks: u64) -> Vec<Sample> {
        let n = info.servo_ids.len();
        let period = 1.0 / info.rate_hz;
        let mut slot = 0u64;
        let shutdown_from = ticks.saturating_sub(200);
        (0..ticks)
            .map(|tick| {
                let mut s = Sample { tick, n_servos: n as u16, read_ok: true, ..Sample::default() };
                if tick % 250 == 249 {
                    slot += 2;
                    s.push_event(Event::Overrun { skipped: 2, late_us: 2.0 * period * 1e6 + 17.5 });
                }
                s.t_s = slot as f64 * period;
                slot += 1;
                s.lateness_us = 3.0 + (tick % 17) as f64 * 1.37;
                s.phase_us = [120.0 + (tick % 5) as f64, 40.5, 80.0 + (tick % 3) as f64];
                let estop = (1000..1100).contains(&tick);
                let shutdown = tick >= shutdown_from;
                // E-stop with torque off, and the torque-off cycle at the end.
                let no_goal = estop || tick + 1 == ticks;
                for k in 0..n {
                    let rad = (s.t_s * (k + 1) as f64).sin() * 0.5;
                    s.commanded_rad[k] = rad;
                    let goal = 2048 + (rad * 651.898_646_904_403_8).round() as i32;
                    s.goal[k] = (!no_goal).then_some(goal);
                    s.delivered = (!no_goal).then_some(tick != 700);
                    s.present[k] = goal - 3 + (tick % 7) as i32;
                }
                // A weight shift's sway of the pelvis.
                s.root_m = [0.02 * (s.t_s * 0.7).sin(), -0.004 * (s.t_s * 0.7).sin().abs(), 0.0];
                s.min_hazard_distance_m =
                    if tick < 500 { f64::INFINITY } else { 0.3 - 0.0001 * (tick % 1000) as f64 };
                s.behaviors = Behaviors::WALK;
                if estop {
                    s.behaviors = Behaviors::ESTOP;
                }
                if (1500..1600).contains(&tick) {
                    s.behaviors.insert(Behaviors::REFLEX);
                }
                if shutdown {
                    s.behaviors = Behaviors::SHUTDOWN;
                }
                match tick {
                    700 => {
                        s.read_ok = false;
                        s.push_event(Event::Fault {
                            kind: FaultKind::Timeout,
                            id: Some(12),
                            code: 0,
                            bus: None,
                        });
                    }
                    1000 => s.push_event(Event::EStop { torque_off: false }),
                    1100 => s.push_event(Event::Reset),
                    1500 => s.push_event(Event::BehaviorStart(Behaviors::REFLEX)),
                    1600 => s.push_event(Event::BehaviorStop(Behaviors::REFLEX)),
                    1800 => {
                        for hazard in 0..=crate::tick::MAX_EVENTS as u16 {
                            s.push_event(Event::Reflex { limb: crate::skeleton::Limb::RArm, hazard });
                        }
                    }
                    _ => {}
                }
                if tick == shutdown_from {
                    s.push_event(Event::ShutdownStart { reason: ShutdownReason::Signal });
                }
                if tick + 1 == ticks {
                    s.push_event(Event::TorqueOff);
                }
                s
            })
            .collect()
    }

    pub fn end() -> RunEnd {
        let reflex = crate::behavior::reflex::ReflexEntry {
            t_s: 3.0,
            limb: "r_arm".into(),
            segment: "r_hand".into(),
            effector: "r_radiocarpal".into(),
            hazard: "kettle".into(),
            escape: [0.0, 0.05, -0.1],
            latency_ms: 60.0,
            plan_ms: Some(0.0),
            duration_ms: Some(410.0),
            min_distance_m: Some(-0.002),
            clearance_m: None,
            limb_clearance_m: None,
            shortened: false,
            contact_point: Some([-0.3, 0.8, 0.1]),
            hazard_point: Some([-0.3, 0.79, 0.1]),
            normal: Some([0.0, 1.0, 0.0]),
        };
        RunEnd {
            reason: ShutdownReason::Signal,
            torque_off: true,
            torque_unconfirmed: Vec::new(),
            error: None,
            dropped_samples: 0,
            overruns: 24,
            events: Vec::new(),
            layers: super::LayerReports { reflexes: Some(vec![reflex]), ..super::LayerReports::default() },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::puppet::MAX_SERVOS;

    fn temp_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("flinch-record-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    fn record_run(dir: &Path, n: usize, ticks: u64) -> RunSummary {
        let info = synthetic::info(n);
        let (tx, handle) = spawn(dir, 64).unwrap();
        tx.send(Record::Start(Box::new(info.clone()))).unwrap();
        for s in synthetic::samples(&info, ticks) {
            tx.send(Record::Sample(s)).unwrap();
        }
        tx.send(Record::End(Box::new(synthetic::end()))).unwrap();
        handle.finish().unwrap()
    }

    #[test]
    fn a_run_writes_three_files() {
        let base = temp_dir("three");
        let dir = base.join("nested/run");
        let summary = record_run(&dir, 6, 3000);
        assert_eq!(summary.ticks, 3000);
        assert_eq!(summary.overruns, 24);
        assert_eq!(summary.overrun_events.count, 12);
        assert_eq!(summary.faults["timeout"], 1);
        assert_eq!(summary.failed_reads, 1);
        assert_eq!(summary.estop_events.count, 2);
        assert_eq!(summary.behavior_event_count, 2);
        assert_eq!(summary.events_lost, 1);
        let shutdown = summary.shutdown.as_ref().unwrap();
        assert_eq!((shutdown.reason.as_str(), shutdown.torque_off), ("signal", true));
        assert_eq!(shutdown.start_tick, Some(2800));
        assert_eq!(shutdown.torque_off_tick, Some(2999));
        assert_eq!(summary.layers.reflexes.as_ref().unwrap()[0].limb, "r_arm");

        let text = std::fs::read_to_string(dir.join(SUMMARY_FILE)).unwrap();
        assert_eq!(
            text,
            serde_json::to_string_pretty(&summary).unwrap() + "\n",
            "summary.json is the returned summary"
        );
        let on_disk: serde_json::Value = serde_json::from_str(&text).unwrap();
        for key in [
            "ticks",
            "rate_hz",
            "dropped_samples",
            "overruns",
            "lateness_us",
            "phase_us",
            "faults",
            "behavior_events",
            "shutdown",
            "reflexes",
        ] {
            assert!(on_disk.get(key).is_some(), "summary.json lacks {key}");
        }
        assert_eq!(summary.lateness_us.max, 3.0 + 16.0 * 1.37);
        assert_eq!(summary.phase_us.compute.p50, 40.5);
        let back: RunSummary = serde_json::from_str(&text).unwrap();
        assert_eq!(back.layers, summary.layers);

        let csv = std::fs::read_to_string(dir.join(CSV_FILE)).unwrap();
        assert_eq!(csv.lines().count(), 3001);
        let mcap = std::fs::read(dir.join(MCAP_FILE)).unwrap();
        let stats = ::mcap::Summary::read(&mcap).unwrap().unwrap().stats.unwrap();
        assert_eq!(stats.channel_count, 8);
        std::fs::remove_dir_all(base).unwrap();
    }

    #[test]
    fn the_same_run_twice_gives_identical_trajectories() {
        let (a, b) = (temp_dir("det-a"), temp_dir("det-b"));
        record_run(&a, MAX_SERVOS, 2500);
        record_run(&b, MAX_SERVOS, 2500);
        for file in [CSV_FILE, MCAP_FILE] {
            let (x, y) = (std::fs::read(a.join(file)).unwrap(), std::fs::read(b.join(file)).unwrap());
            assert!(x == y, "{file} differs between identical runs");
        }
        std::fs::remove_dir_all(a).unwrap();
        std::fs::remove_dir_all(b).unwrap();
    }

    #[test]
    fn dropping_every_sender_ends_the_run_without_shutdown() {
        let dir = temp_dir("dropped");
        let info = synthetic::info(3);
        let (tx, handle) = spawn(&dir, 16).unwrap();
        tx.send(Record::Start(Box::new(info.clone()))).unwrap();
        for s in synthetic::samples(&info, 300) {
            tx.send(Record::Sample(s)).unwrap();
        }
        drop(tx);
        let summary = handle.finish().unwrap();
        assert_eq!(summary.ticks, 300);
        assert!(summary.shutdown.is_none());
        assert_eq!(summary.overruns, 2, "from the overrun event");
        assert!(dir.join(SUMMARY_FILE).exists());
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn a_recorder_error_ends_the_thread_and_disconnects_the_channel() {
        let dir = temp_dir("error");
        let info = synthetic::info(3);
        let (tx, handle) = spawn(&dir, 16).unwrap();
        tx.send(Record::Start(Box::new(info.clone()))).unwrap();
        let mut bad = synthetic::samples(&info, 1)[0];
        bad.n_servos = 4;
        tx.send(Record::Sample(bad)).unwrap();
        // The loop's view: once the thread is gone, try_send reports a disconnection.
        while !handle.is_finished() {
            std::thread::sleep(Duration::from_millis(1));
        }
        assert!(matches!(
            tx.try_send(Record::Sample(bad)),
            Err(crossbeam_channel::TrySendError::Disconnected(_))
        ));
        let err = handle.finish().unwrap_err();
        assert_eq!(err.to_string(), "the sample of tick 0 has 4 servos, the run has 3");
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn samples_before_start_and_a_second_start_are_errors() {
        let dir = temp_dir("order");
        let taken = RunDir::take(&dir).unwrap();
        let mut w = RunWriter::create(&taken).unwrap();
        assert!(matches!(w.sample(&Sample::default()), Err(RecordError::SampleBeforeStart { tick: 0 })));
        let info = synthetic::info(2);
        w.start(&info).unwrap();
        assert!(matches!(w.start(&info), Err(RecordError::SecondStart)));
        let mut info = synthetic::info(2);
        info.servo_ids = vec![1; MAX_SERVOS + 1];
        let mut w = RunWriter::create(&taken).unwrap();
        assert_eq!(
            w.start(&info).unwrap_err().to_string(),
            "the run has 65 servos, at most 64 can be recorded"
        );
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn an_uncreatable_directory_names_the_path() {
        let dir = temp_dir("blocked");
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("file");
        std::fs::write(&file, "").unwrap();
        let Err(err) = spawn(&file.join("run"), 4) else {
            panic!("a directory under a file was created");
        };
        assert_eq!(err.to_string(), format!("cannot create run directory {}", file.join("run").display()));
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn a_run_without_start_writes_an_empty_run() {
        let dir = temp_dir("empty");
        let (tx, handle) = spawn(&dir, 4).unwrap();
        drop(tx);
        let summary = handle.finish().unwrap();
        assert_eq!(summary.ticks, 0);
        assert!(summary.run.is_none());
        assert_eq!(std::fs::read(dir.join(CSV_FILE)).unwrap(), b"");
        let mcap = std::fs::read(dir.join(MCAP_FILE)).unwrap();
        assert_eq!(::mcap::MessageStream::new(&mcap).unwrap().count(), 0);
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn utc_stamps() {
        // Cross-checked with Python's datetime.utcfromtimestamp.
        for (secs, stamp) in [
            (0, "19700101T000000Z"),
            (951_782_400, "20000229T000000Z"),
            (951_955_199, "20000301T235959Z"),
            (1_709_251_199, "20240229T235959Z"),
            (1_797_200_130, "20261213T221530Z"),
            (4_102_444_799, "20991231T235959Z"),
            (4_107_456_000, "21000228T000000Z"),
            (4_107_542_400, "21000301T000000Z"),
        ] {
            assert_eq!(utc_stamp(secs), stamp, "{secs}");
        }
    }
}
