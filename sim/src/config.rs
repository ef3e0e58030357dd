//! Where the simulated servos come from: a puppet TOML's `[[servo]]` tables (only `id`,
//! `model` and `joint` are read, and `offset_ticks`, `min_deg`, `max_deg` for a random truth to
//! start from) and `[bus] baud_rate`, or a `--servos 1-23:XM430-W350,24:XL330-M288` list; and
//! how the puppet is really assembled ([`Assembly`]): a truth file or a seed.

use std::collections::BTreeSet;
use std::io::Read as _;
use std::os::unix::fs::{FileTypeExt as _, OpenOptionsExt as _};
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::control_table::Model;
use crate::servo::ServoSetup;
use crate::truth::{Nominal, Truth, TruthError, random_truths};

/// The default flinch puppet (23 servos, ids 1–23).
pub const DEFAULT_PUPPET_TOML: &str = include_str!("../../config/loa1-puppet.toml");

/// The largest puppet file read, bytes (flinch's limit for TOML files).
pub const MAX_PUPPET_BYTES: u64 = 1 << 20;

/// A config the simulator cannot use.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read {}: {error}", path.display())]
    Read { path: PathBuf, error: std::io::Error },
    #[error("{} is not a regular file ({what})", path.display())]
    NotRegular { path: PathBuf, what: &'static str },
    #[error("{} is {size} bytes, over the 1 MiB limit for TOML files", path.display())]
    TooLarge { path: PathBuf, size: u64 },
    #[error("{} is not a text file (byte {offset} is not UTF-8 or is NUL)", path.display())]
    NotText { path: PathBuf, offset: usize },
    /// The parser's message and position only: its full report quotes the file's lines.
    #[error("{origin}:{line}:{column}: {message}")]
    Toml { origin: String, line: usize, column: usize, message: String },
    #[error("{origin}: [[servo]] #{index}: id {id} is outside 0..=252")]
    BadId { origin: String, index: usize, id: i64 },
    #[error(
        "{origin}: [[servo]] #{index} (id {id}): unknown model `{model}` (known: XM430-W350, XL430-W250, XL330-M288)"
    )]
    UnknownModel { origin: String, index: usize, id: i64, model: String },
    #[error("{origin}: servo id {id} is listed twice")]
    DuplicateId { origin: String, id: u8 },
    #[error("{origin}: no [[servo]] tables")]
    NoServos { origin: String },
    #[error("servo list item `{item}`: {reason}")]
    BadServoList { item: String, reason: String },
    #[error("{origin}: servo {id}: {error}")]
    BadTruth { origin: String, id: u8, error: TruthError },
    #[error("{origin}: servo {id} is not on the simulated bus")]
    TruthForNoServo { origin: String, id: u8 },
    #[error(
        "{origin}: the puppet has {count} buses; flinch-sim serves one: use `flinch sim --pty`, which serves a pty per bus"
    )]
    SeveralBuses { origin: String, count: usize },
}

/// Servos and line rate read from a puppet file.
#[derive(Clone, Debug, PartialEq)]
pub struct PuppetBus {
    pub servos: Vec<ServoSetup>,
    /// `[bus] baud_rate`, if the file gives one.
    pub baud_rate: Option<u32>,
    /// What the file says of each servo's offset and range (a random truth starts from it).
    pub nominal: Vec<Nominal>,
}

/// How the simulated puppet is really assembled.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Assembly {
    /// A truth file: `[[servo]]` tables with `id`, `offset_ticks`, `sign`, `min_deg` and
    /// `max_deg`, all required (other keys ignored, so a puppet file can serve); servos not
    /// listed have no truth.
    File(PathBuf),
    /// [`random_truths`] from this seed, for every servo.
    Random(u64),
}

impl Assembly {
    /// Gives `servos` their truths; `nominal` is what the client's config says (see
    /// [`random_truths`]; servos missing from it are taken as [`Nominal::centred`]). Servos
    /// whose start was not set then start at their true rest pose.
    pub fn apply(&self, servos: &mut [ServoSetup], nominal: &[Nominal]) -> Result<(), ConfigError> {
        let (truths, origin) = match self {
            Assembly::File(path) => {
                let origin = path.display().to_string();
                (truths_from_toml(&read_puppet_text(path)?, &origin)?, origin)
            }
            Assembly::Random(seed) => {
                let nominal: Vec<Nominal> = servos
                    .iter()
                    .map(|s| nominal.iter().find(|n| n.id == s.id).copied().unwrap_or(Nominal::centred(s.id)))
                    .collect();
                (random_truths(*seed, &nominal), format!("--random-truth {seed}"))
            }
        };
        for (id, truth) in truths {
            let servo = servos
                .iter_mut()
                .find(|s| s.id == id)
                .ok_or_else(|| ConfigError::TruthForNoServo { origin: origin.clone(), id })?;
            servo.truth = Some(truth);
        }
        Ok(())
    }
}

#[derive(Deserialize)]
struct RawTruthFile {
    #[serde(default)]
    servo: Vec<RawTruth>,
}

#[derive(Deserialize)]
struct RawTruth {
    id: i64,
    #[serde(flatten)]
    truth: Truth,
}

/// Reads a truth file (see [`Assembly::File`]); `origin` names it in errors.
pub fn truths_from_toml(text: &str, origin: &str) -> Result<Vec<(u8, Truth)>, ConfigError> {
    let raw: RawTruthFile = toml::from_str(text).map_err(|e| toml_error(&e, text, origin))?;
    let mut truths: Vec<(u8, Truth)> = Vec::with_capacity(raw.servo.len());
    for (n, entry) in raw.servo.iter().enumerate() {
        let id = u8::try_from(entry.id).ok().filter(|&id| id <= 252).ok_or(ConfigError::BadId {
            origin: origin.to_string(),
            index: n + 1,
            id: entry.id,
        })?;
        entry.truth.check().map_err(|error| ConfigError::BadTruth {
            origin: origin.to_string(),
            id,
            error,
        })?;
        if truths.iter().any(|&(seen, _)| seen == id) {
            return Err(ConfigError::DuplicateId { origin: origin.to_string(), id });
        }
        truths.push((id, entry.truth));
    }
    Ok(truths)
}

fn toml_error(e: &toml::de::Error, text: &str, origin: &str) -> ConfigError {
    let offset = e.span().map_or(0, |s| s.start).min(text.len());
    let before = text.get(..offset).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    ConfigError::Toml { origin: origin.to_string(), line, column, message: e.message().to_owned() }
}

#[derive(Deserialize)]
struct RawPuppet {
    #[serde(default)]
    servo: Vec<RawServo>,
    bus: Option<RawBuses>,
}

/// `[bus]`, or `[[bus]]` tables (of which flinch-sim serves only a single one).
#[derive(Deserialize)]
#[serde(untagged)]
enum RawBuses {
    One(RawBus),
    Many(Vec<RawBus>),
}

#[derive(Deserialize)]
struct RawServo {
    id: i64,
    model: String,
    joint: Option<String>,
    offset_ticks: Option<i32>,
    min_deg: Option<f64>,
    max_deg: Option<f64>,
}

#[derive(Deserialize)]
struct RawBus {
    baud_rate: Option<u32>,
}

impl PuppetBus {
    /// Reads a puppet TOML; `origin` names it in errors (a path, or "built-in puppet").
    pub fn from_toml(text: &str, origin: &str) -> Result<PuppetBus, ConfigError> {
        let raw: RawPuppet = toml::from_str(text).map_err(|e| toml_error(&e, text, origin))?;
        if raw.servo.is_empty() {
            return Err(ConfigError::NoServos { origin: origin.to_string() });
        }
        let mut servos = Vec::with_capacity(raw.servo.len());
        let mut nominal = Vec::with_capacity(raw.servo.len());
        for (n, servo) in raw.servo.iter().enumerate() {
            let index = n + 1;
            let id = u8::try_from(servo.id).ok().filter(|&id| id <= 252).ok_or(ConfigError::BadId {
                origin: origin.to_string(),
                index,
                id: servo.id,
            })?;
            let model = Model::from_name(&servo.model).ok_or_else(|| ConfigError::UnknownModel {
                origin: origin.to_string(),
                index,
                id: servo.id,
                model: servo.model.clone(),
            })?;
            servos.push(ServoSetup { joint: servo.joint.clone(), ..ServoSetup::new(id, model) });
            let centred = Nominal::centred(id);
            nominal.push(Nominal {
                id,
                offset_ticks: servo.offset_ticks.unwrap_or(centred.offset_ticks),
                min_deg: servo.min_deg.unwrap_or(centred.min_deg),
                max_deg: servo.max_deg.unwrap_or(centred.max_deg),
            });
        }
        check_unique(&servos, origin)?;
        let baud_rate = match raw.bus {
            None => None,
            Some(RawBuses::One(bus)) => bus.baud_rate,
            Some(RawBuses::Many(buses)) if buses.len() == 1 => buses[0].baud_rate,
            Some(RawBuses::Many(buses)) => {
                return Err(ConfigError::SeveralBuses { origin: origin.to_string(), count: buses.len() });
            }
        };
        Ok(PuppetBus { servos, baud_rate, nominal })
    }

    /// Reads a puppet TOML file.
    pub fn from_path(path: &Path) -> Result<PuppetBus, ConfigError> {
        let text = read_puppet_text(path)?;
        PuppetBus::from_toml(&text, &path.display().to_string())
    }

    /// The default puppet built into the binary.
    pub fn default_puppet() -> Result<PuppetBus, ConfigError> {
        PuppetBus::from_toml(DEFAULT_PUPPET_TOML, "built-in puppet config/loa1-puppet.toml")
    }
}

/// Reads a puppet file as flinch reads its input files (`flinch::files`, duplicated here because
/// the simulator stands alone): a regular file, opened without blocking (a FIFO cannot hang the
/// open) and checked on the open descriptor, at most 1 MiB, UTF-8 without NUL bytes.
fn read_puppet_text(path: &Path) -> Result<String, ConfigError> {
    let read = |error| ConfigError::Read { path: path.to_path_buf(), error };
    let file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK | libc::O_NOCTTY)
        .open(path)
        .map_err(read)?;
    let meta = file.metadata().map_err(read)?;
    let kind = meta.file_type();
    if !kind.is_file() {
        let what = match () {
            () if kind.is_dir() => "a directory",
            () if kind.is_char_device() => "a character device",
            () if kind.is_block_device() => "a block device",
            () if kind.is_fifo() => "a FIFO",
            () if kind.is_socket() => "a socket",
            () => "an unknown kind of file",
        };
        return Err(ConfigError::NotRegular { path: path.to_path_buf(), what });
    }
    if meta.len() > MAX_PUPPET_BYTES {
        return Err(ConfigError::TooLarge { path: path.to_path_buf(), size: meta.len() });
    }
    // One byte past the limit tells a file that grew since the check.
    let mut bytes = Vec::new();
    file.take(MAX_PUPPET_BYTES + 1).read_to_end(&mut bytes).map_err(read)?;
    if bytes.len() as u64 > MAX_PUPPET_BYTES {
        return Err(ConfigError::TooLarge { path: path.to_path_buf(), size: bytes.len() as u64 });
    }
    let not_text = |offset| ConfigError::NotText { path: path.to_path_buf(), offset };
    if let Some(offset) = bytes.iter().position(|&b| b == 0) {
        return Err(not_text(offset));
    }
    String::from_utf8(bytes).map_err(|e| not_text(e.utf8_error().valid_up_to()))
}

fn check_unique(servos: &[ServoSetup], origin: &str) -> Result<(), ConfigError> {
    let mut seen = BTreeSet::new();
    for servo in servos {
        if !seen.insert(servo.id) {
            return Err(ConfigError::DuplicateId { origin: origin.to_string(), id: servo.id });
        }
    }
    Ok(())
}

/// Parses `1-23:XM430-W350,24:XL330-M288`: comma-separated `ID` or `FIRST-LAST` ranges, each
/// with `:MODEL`.
pub fn parse_servo_list(spec: &str) -> Result<Vec<ServoSetup>, ConfigError> {
    let mut servos = Vec::new();
    for item in spec.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let bad =
            |reason: &str| ConfigError::BadServoList { item: item.to_string(), reason: reason.to_string() };
        let (ids, model) =
            item.split_once(':').ok_or_else(|| bad("expected IDS:MODEL, e.g. 1-23:XM430-W350"))?;
        let model = Model::from_name(model)
            .ok_or_else(|| bad("unknown model (known: XM430-W350, XL430-W250, XL330-M288)"))?;
        let parse_id = |text: &str| {
            text.trim()
                .parse::<u8>()
                .ok()
                .filter(|&id| id <= 252)
                .ok_or_else(|| bad(&format!("`{}` is not a servo id 0..=252", text.trim())))
        };
        let (first, last) = match ids.split_once('-') {
            Some((a, b)) => (parse_id(a)?, parse_id(b)?),
            None => {
                let id = parse_id(ids)?;
                (id, id)
            }
        };
        if last < first {
            return Err(bad(&format!("range {first}-{last} is empty")));
        }
        servos.extend((first..=last).map(|id| ServoSetup::new(id, model)));
    }
    if servos.is_empty() {
        return Err(ConfigError::BadServoList { item: spec.to_string(), reason: "no servos".to_string() });
    }
    check_unique(&servos, "--servos")?;
    Ok(servos)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_servos_and_baud_and_ignores_everything_else() {
        let text = r#"
            name = "test"
            [bus]
            port = "/dev/null"
            baud_rate = 4_000_000
            [[servo]]
            id = 3
            model = "XM430-W350"
            joint = "l_knee"
            axis = [1, 0, 0]
            [[servo]]
            id = 9
            model = "XL330-M288-T"
            [servo.limits]
            min_deg = -10
        "#;
        let bus = PuppetBus::from_toml(text, "test.toml").unwrap();
        assert_eq!(bus.baud_rate, Some(4_000_000));
        let knee = ServoSetup { joint: Some("l_knee".to_string()), ..ServoSetup::new(3, Model::Xm430W350) };
        assert_eq!(bus.servos, [knee, ServoSetup::new(9, Model::Xl330M288)]);
        // What a random truth starts from: the file's, else offset 2048 and the full turn.
        assert_eq!(bus.nominal, [Nominal::centred(3), Nominal::centred(9)]);
    }

    #[test]
    fn truth_files_are_read_and_checked() {
        let text = "[[servo]]\nid = 4\nmodel = \"XL430-W250\"\noffset_ticks = 2350\nsign = -1\nmin_deg = -5\nmax_deg = 140.5\n";
        let truths = truths_from_toml(text, "t.toml").unwrap();
        assert_eq!(truths, [(4, Truth { offset_ticks: 2350, sign: -1, min_deg: -5.0, max_deg: 140.5 })]);
        let errors = [
            (
                "[[servo]]\nid = 4\noffset_ticks = 2350\nsign = 1\nmin_deg = 0\n",
                "t.toml:1:1: missing field `max_deg`",
            ),
            (
                "[[servo]]\nid = 4\noffset_ticks = 2350\nsign = 2\nmin_deg = 0\nmax_deg = 1\n",
                "t.toml: servo 4: sign 2 is neither 1 nor -1",
            ),
            (
                "[[servo]]\nid = 400\noffset_ticks = 2350\nsign = 1\nmin_deg = 0\nmax_deg = 1\n",
                "t.toml: [[servo]] #1: id 400 is outside 0..=252",
            ),
        ];
        for (text, message) in errors {
            assert_eq!(truths_from_toml(text, "t.toml").unwrap_err().to_string(), message);
        }
        // The default puppet file is a valid truth file: the truth equals the config.
        let same = truths_from_toml(DEFAULT_PUPPET_TOML, "p").unwrap();
        assert_eq!(same.len(), 23);
        assert_eq!(same[3], (4, Truth { offset_ticks: 2048, sign: 1, min_deg: 0.0, max_deg: 150.0 }));
    }

    #[test]
    fn assemblies_give_truths_to_the_servos_on_the_bus() {
        let bus = PuppetBus::default_puppet().unwrap();
        let mut servos = bus.servos.clone();
        Assembly::Random(5).apply(&mut servos, &bus.nominal).unwrap();
        let expected = random_truths(5, &bus.nominal);
        for (servo, (id, truth)) in servos.iter().zip(&expected) {
            assert_eq!((servo.id, servo.truth), (*id, Some(*truth)));
            assert_eq!(servo.start_ticks(), truth.offset_ticks, "servo {id} starts at its true rest pose");
        }
        let mut few = parse_servo_list("1-2:XM430-W350").unwrap();
        let dir = std::env::temp_dir().join(format!("flinch-sim-truth-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("truth.toml");
        std::fs::write(
            &file,
            "[[servo]]\nid = 3\noffset_ticks = 2000\nsign = 1\nmin_deg = -1\nmax_deg = 1\n",
        )
        .unwrap();
        let message = Assembly::File(file.clone()).apply(&mut few, &[]).unwrap_err().to_string();
        assert_eq!(message, format!("{}: servo 3 is not on the simulated bus", file.display()));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn puppet_errors_say_which_servo() {
        let unknown = "[[servo]]\nid = 1\nmodel = \"XM430-W350\"\n[[servo]]\nid = 2\nmodel = \"AX-12\"\n";
        let message = PuppetBus::from_toml(unknown, "p.toml").unwrap_err().to_string();
        assert!(message.starts_with("p.toml: [[servo]] #2 (id 2): unknown model `AX-12`"), "{message}");
        let twice = "[[servo]]\nid = 1\nmodel = \"XM430-W350\"\n[[servo]]\nid = 1\nmodel = \"XM430-W350\"\n";
        let message = PuppetBus::from_toml(twice, "p.toml").unwrap_err().to_string();
        assert_eq!(message, "p.toml: servo id 1 is listed twice");
        let bad_id = "[[servo]]\nid = 300\nmodel = \"XM430-W350\"\n";
        let message = PuppetBus::from_toml(bad_id, "p.toml").unwrap_err().to_string();
        assert_eq!(message, "p.toml: [[servo]] #1: id 300 is outside 0..=252");
        let missing = "[[servo]]\nmodel = \"XM430-W350\"\n";
        assert!(PuppetBus::from_toml(missing, "p.toml").unwrap_err().to_string().contains("id"));
    }

    #[test]
    fn only_small_regular_text_files_are_read() {
        let dir = std::env::temp_dir().join(format!("flinch-sim-config-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let fifo = dir.join("pipe");
        let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: a valid NUL-terminated path.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        // With no writer, a blocking open would never return: fail the test instead of hanging.
        let (tx, rx) = std::sync::mpsc::channel();
        let path = fifo.clone();
        std::thread::spawn(move || tx.send(PuppetBus::from_path(&path).map_err(|e| e.to_string())));
        let result = rx.recv_timeout(std::time::Duration::from_secs(30)).expect("a FIFO blocked the read");
        let message = result.unwrap_err();
        assert!(message.ends_with("pipe is not a regular file (a FIFO)"), "{message}");
        let message = PuppetBus::from_path(Path::new("/dev/zero")).unwrap_err().to_string();
        assert_eq!(message, "/dev/zero is not a regular file (a character device)");
        let big = dir.join("big.toml");
        std::fs::File::create(&big).unwrap().set_len(MAX_PUPPET_BYTES + 1).unwrap();
        let message = PuppetBus::from_path(&big).unwrap_err().to_string();
        assert!(
            message.ends_with("big.toml is 1048577 bytes, over the 1 MiB limit for TOML files"),
            "{message}"
        );
        let secret = dir.join("secret.toml");
        std::fs::write(&secret, "[[servo]]\nid = 1\nXYZZY-secret:hunter2\n").unwrap();
        let message = PuppetBus::from_path(&secret).unwrap_err().to_string();
        assert!(message.contains("secret.toml:3:") && !message.contains("XYZZY"), "{message}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn default_puppet_has_23_servos() {
        let bus = PuppetBus::default_puppet().unwrap();
        assert_eq!(bus.servos.len(), 23);
        let ids: Vec<u8> = bus.servos.iter().map(|s| s.id).collect();
        assert_eq!(ids, (1..=23).collect::<Vec<u8>>());
        assert!(bus.servos.iter().all(|s| matches!(s.model, Model::Xm430W350 | Model::Xl430W250)));
        assert_eq!(bus.baud_rate, Some(1_000_000));
    }

    #[test]
    fn servo_lists() {
        let servos = parse_servo_list("1-3:XM430-W350, 24:XL330-M288").unwrap();
        let ids: Vec<(u8, Model)> = servos.iter().map(|s| (s.id, s.model)).collect();
        assert_eq!(
            ids,
            [(1, Model::Xm430W350), (2, Model::Xm430W350), (3, Model::Xm430W350), (24, Model::Xl330M288)]
        );
        let errors = [
            ("1-3", "servo list item `1-3`: expected IDS:MODEL"),
            ("1:XM999", "servo list item `1:XM999`: unknown model"),
            ("5-2:XM430-W350", "servo list item `5-2:XM430-W350`: range 5-2 is empty"),
            ("x:XM430-W350", "servo list item `x:XM430-W350`: `x` is not a servo id"),
            ("1:XM430-W350,1:XL430-W250", "--servos: servo id 1 is listed twice"),
        ];
        for (spec, start) in errors {
            let message = parse_servo_list(spec).unwrap_err().to_string();
            assert!(message.starts_with(start), "{spec}: `{message}`");
        }
    }
}
