//! The control socket's protocol: JSON lines in ([`Command`]), JSON lines out ([`Reply`]).
//!
//! The socket thread parses and validates a command against the puppet, turns it into a
//! [`Request`] the control loop can apply without allocating, and waits for the loop's answer.

use serde::{Deserialize, Serialize};

use std::path::PathBuf;
use std::sync::Arc;

use super::hazards::HazardWorld;
use crate::behavior::MainMotion;
use crate::behavior::MotionSpec;
use crate::config::scenario::{load_motion, validate_hazard, validate_motion};
use crate::files::resolve_beneath;
use crate::proximity::Hazard;
use crate::proximity::{HazardSpec, MAX_GEOMETRY_M, ShapeSpec};
use crate::puppet::Puppet;
use crate::tick::Behaviors;

/// Lines longer than this are refused.
pub const MAX_LINE_BYTES: usize = 64 * 1024;

/// A command as sent by a client, e.g. `{"cmd": "estop"}`.
///
/// The commands without arguments are empty struct variants, not unit ones: serde's
/// `deny_unknown_fields` does not reach a unit variant of an internally tagged enum, and
/// `{"cmd":"estop","dry_run":true}` latched the e-stop.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(tag = "cmd", rename_all = "snake_case", deny_unknown_fields)]
pub enum Command {
    /// The loop's state.
    Status {},
    /// Latch the e-stop (hold or torque off, as configured).
    Estop {},
    /// Clear a latched e-stop; the puppet ramps from where it is to the commanded pose.
    Reset {},
    /// Replace the main motion.
    SetMotion {
        /// The new main motion, as a scenario's `[motion]` gives it.
        motion: MotionSpec,
    },
    /// Add a hazard to the run.
    AddHazard {
        /// The hazard, as a scenario's `[[hazard]]` gives it (a mesh file must be inside the
        /// scenario's directory).
        hazard: HazardSpec,
    },
    /// Move a hazard so its reference point is at `position` (metres, humanoid frame).
    MoveHazard {
        /// The hazard's name.
        name: String,
        /// Where its reference point goes, metres (humanoid frame).
        position: [f64; 3],
    },
    /// Remove a hazard from the run.
    RemoveHazard {
        /// The hazard's name.
        name: String,
    },
    /// Start an idle behaviour now: `weight_shift` or `scratch`, optionally on a side.
    Trigger {
        /// `weight_shift` or `scratch`.
        behavior: String,
        /// `left` or `right`; absent: the behaviour picks.
        #[serde(default)]
        side: Option<String>,
    },
    /// End the run as a signal would: ramp to rest, torque off.
    Shutdown {},
}

/// What the loop is asked to do: validated, owning everything it needs.
#[derive(Debug, Clone)]
pub enum Request {
    /// Answer with the loop's [`Status`].
    Status,
    /// Latch the e-stop.
    Estop,
    /// Clear a latched e-stop.
    Reset,
    /// Built in the socket thread, so the loop does not allocate for it.
    SetMotion(Box<MainMotion>),
    /// Already carried out on the socket's thread (hazard changes, see
    /// [`super::hazards::HazardWorld`]): the answer to give.
    Answered(Outcome),
    /// Start an idle behaviour now.
    Trigger {
        /// Which behaviour.
        behavior: IdleKind,
        /// On which side; `None`: the behaviour picks.
        side: Option<Side>,
    },
    /// Ramp to rest and turn torque off, as a signal would.
    Shutdown,
}

/// What a command is validated against: the puppet, and the directory the files a command names
/// (BVH clips, hazard meshes) must be in (the scenario's).
#[derive(Debug, Clone)]
pub struct RequestContext {
    /// The puppet commands are checked against.
    pub config: Puppet,
    /// The scenario's directory: files that commands name must be inside it.
    pub base_dir: PathBuf,
    /// The run's hazards, which hazard commands change here and hand to the loop ready.
    pub hazards: Arc<HazardWorld>,
}

impl RequestContext {
    /// A context for `config` with its files under `base_dir` and no hazards.
    #[must_use]
    pub fn new(config: Puppet, base_dir: PathBuf) -> RequestContext {
        RequestContext { config, base_dir, hazards: Arc::new(HazardWorld::new(Vec::new(), 0)) }
    }
}

/// Idle behaviours that can be triggered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum IdleKind {
    /// Shift the weight toward one foot (`weight_shift`).
    WeightShift,
    /// Scratch a spot of the body with one hand (`scratch`).
    Scratch,
}

/// The side of a triggered idle behaviour: the foot a weight shift goes toward first, or the
/// scratching hand.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    /// The humanoid's left, +X (`left`).
    Left,
    /// The humanoid's right, −X (`right`).
    Right,
}

/// Why a command was refused before reaching the loop.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CommandError {
    /// The line is longer than [`MAX_LINE_BYTES`].
    #[error("line is longer than {MAX_LINE_BYTES} bytes")]
    TooLong,
    /// The line is not a command's JSON; serde_json's message.
    #[error("not valid JSON for a command: {0}")]
    Parse(String),
    /// The command is well-formed but names something invalid for this puppet or run.
    #[error("{key}: {message}")]
    Invalid {
        /// Where in the command, e.g. `motion.period_s` or `side`.
        key: String,
        /// What is wrong there.
        message: String,
    },
    /// The loop's request queue is full.
    #[error("the control loop is busy; try again")]
    Busy,
    /// The loop did not answer within [`ANSWER_TIMEOUT`](super::socket::ANSWER_TIMEOUT).
    #[error("the control loop did not answer")]
    NoAnswer,
}

impl Command {
    /// Parses one line.
    pub fn parse(line: &str) -> Result<Command, CommandError> {
        if line.len() > MAX_LINE_BYTES {
            return Err(CommandError::TooLong);
        }
        serde_json::from_str(line).map_err(|e| CommandError::Parse(e.to_string()))
    }

    /// Validates against the puppet and converts to a request for the loop, building what the
    /// loop needs (a motion, a hazard with its mesh loaded) here rather than in the loop.
    pub fn into_request(self, ctx: &RequestContext) -> Result<Request, CommandError> {
        let config = &ctx.config;
        let invalid = |prefix: &str, (key, kind): crate::config::scenario::Invalid| CommandError::Invalid {
            key: format!("{prefix}{}", if key.0.is_empty() { String::new() } else { format!(".{key}") }),
            message: kind.to_string(),
        };
        Ok(match self {
            Command::Status {} => Request::Status,
            Command::Estop {} => Request::Estop,
            Command::Reset {} => Request::Reset,
            Command::Shutdown {} => Request::Shutdown,
            Command::SetMotion { mut motion } => {
                validate_motion(&motion, config).map_err(|e| invalid("motion", e))?;
                if let MotionSpec::Bvh(b) = &mut motion {
                    b.file = beneath(ctx, &b.file, "motion.file")?;
                }
                // A bvh clip is read and retargeted here, in the socket thread.
                load_motion(&mut motion, config, &ctx.base_dir).map_err(|e| invalid("motion", e))?;
                Request::SetMotion(Box::new(MainMotion::new(&motion, config)))
            }
            Command::AddHazard { mut hazard } => {
                validate_hazard(&hazard).map_err(|e| invalid("hazard", e))?;
                if let ShapeSpec::Mesh { file, .. } = &mut hazard.shape {
                    *file = beneath(ctx, file, "hazard.shape.file")?;
                }
                let built = Hazard::from_spec(&hazard, &ctx.base_dir)
                    .map_err(|e| CommandError::Invalid { key: "hazard".into(), message: e.to_string() })?;
                Request::Answered(answer(ctx.hazards.add(built)))
            }
            Command::MoveHazard { name, position } => {
                if position.iter().any(|v| !(v.is_finite() && v.abs() <= MAX_GEOMETRY_M)) {
                    return Err(CommandError::Invalid {
                        key: "position".into(),
                        message: format!("must be finite and within ±{MAX_GEOMETRY_M} m"),
                    });
                }
                Request::Answered(answer(ctx.hazards.move_to(&name, glam::DVec3::from_array(position))))
            }
            Command::RemoveHazard { name } => Request::Answered(answer(ctx.hazards.remove(&name))),
            Command::Trigger { behavior, side } => {
                let behavior = match behavior.as_str() {
                    "weight_shift" => IdleKind::WeightShift,
                    "scratch" => IdleKind::Scratch,
                    other => {
                        return Err(CommandError::Invalid {
                            key: "behavior".into(),
                            message: format!("`{other}` is not weight_shift or scratch"),
                        });
                    }
                };
                let side = match side.as_deref() {
                    None => None,
                    Some("left") => Some(Side::Left),
                    Some("right") => Some(Side::Right),
                    Some(other) => {
                        return Err(CommandError::Invalid {
                            key: "side".into(),
                            message: format!("`{other}` is not left or right"),
                        });
                    }
                };
                Request::Trigger { behavior, side }
            }
        })
    }
}

fn answer(result: Result<(), &'static str>) -> Outcome {
    match result {
        Ok(()) => Outcome::Done,
        Err(why) => Outcome::Refused(why),
    }
}

/// A file named by a client, checked to be inside the scenario's directory, as the canonical
/// path to read (so what is read is what was checked).
fn beneath(ctx: &RequestContext, file: &str, key: &str) -> Result<String, CommandError> {
    let invalid = |message: String| CommandError::Invalid { key: key.into(), message };
    let path = resolve_beneath(&ctx.base_dir, file).map_err(|e| invalid(e.to_string()))?;
    path.into_os_string()
        .into_string()
        .map_err(|p| invalid(format!("{} is not a UTF-8 path", std::path::Path::new(&p).display())))
}

/// The loop's state, as `status` reports it. Plain data: the loop fills it without allocating.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Status {
    /// Cycles executed so far.
    pub tick: u64,
    /// The current cycle's scheduled time since the start of the run, s.
    pub t_s: f64,
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Active behaviour layers, joined with `+` (e.g. `walk+reflex`).
    #[serde(serialize_with = "behaviors_as_string")]
    pub behaviors: Behaviors,
    /// Whether the e-stop is latched.
    pub estop: bool,
    /// Whether the shutdown ramp (or torque off) has begun.
    pub shutting_down: bool,
    /// Cycles skipped by overruns so far.
    pub overruns: u64,
    /// Samples the loop could not hand to the recorder so far.
    pub dropped_samples: u64,
    /// Failed position reads so far.
    pub read_faults: u64,
    /// Failed position reads in a row, up to now.
    pub consecutive_read_faults: u32,
    /// Hazards in the loop's model.
    pub hazards: usize,
    /// Smallest body–hazard distance of the last cycle, metres; `None` when no hazard is within
    /// the sense range.
    pub min_hazard_distance_m: Option<f64>,
}

fn behaviors_as_string<S: serde::Serializer>(b: &Behaviors, s: S) -> Result<S::Ok, S::Error> {
    s.collect_str(b)
}

/// The loop's answer to a request.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Carried out.
    Done,
    /// The answer to [`Request::Status`].
    Status(Status),
    /// Not carried out, and why (e.g. "no such hazard").
    Refused(&'static str),
}

/// One reply line: `{"ok": true, ...}` or `{"ok": false, "error": "..."}`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Reply {
    /// Whether the command was carried out.
    pub ok: bool,
    /// Why not, when `ok` is false.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// The loop's state, for `status`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub status: Option<Status>,
}

impl Reply {
    /// The reply for the loop's answer.
    #[must_use]
    pub fn from_outcome(outcome: Outcome) -> Reply {
        match outcome {
            Outcome::Done => Reply { ok: true, error: None, status: None },
            Outcome::Status(s) => Reply { ok: true, error: None, status: Some(s) },
            Outcome::Refused(why) => Reply { ok: false, error: Some(why.to_owned()), status: None },
        }
    }

    /// The reply for a command refused before reaching the loop.
    #[must_use]
    pub fn from_error(e: &CommandError) -> Reply {
        Reply { ok: false, error: Some(e.to_string()), status: None }
    }

    /// The reply as one JSON line (with the newline).
    #[must_use]
    pub fn to_line(&self) -> String {
        let mut s = serde_json::to_string(self)
            .unwrap_or_else(|_| r#"{"ok":false,"error":"unserializable reply"}"#.into());
        s.push('\n');
        s
    }
}

/// A request on its way to the loop, with where to send the answer. The loop answers with
/// `try_send` on a channel of capacity one, so it never blocks.
#[derive(Debug)]
pub struct Envelope {
    /// What the loop is asked to do.
    pub request: Request,
    /// Where the loop sends its answer.
    pub reply: crossbeam_channel::Sender<Outcome>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_parse_and_validate() {
        let config =
            RequestContext::new(crate::config::PuppetFile::default_puppet(None).unwrap().puppet, ".".into());
        assert_eq!(Command::parse(r#"{"cmd":"estop"}"#).unwrap(), Command::Estop {});
        let walk = Command::parse(r#"{"cmd":"set_motion","motion":{"kind":"walk","period_s":1.5}}"#).unwrap();
        match walk.into_request(&config).unwrap() {
            Request::SetMotion(m) => {
                assert!(matches!(*m, MainMotion::Walk(w) if w.period_s == 1.5))
            }
            other => panic!("{other:?}"),
        }
        let bad = Command::parse(r#"{"cmd":"set_motion","motion":{"kind":"walk","period_s":0.01}}"#).unwrap();
        let e = bad.into_request(&config).unwrap_err();
        assert!(e.to_string().starts_with("motion.period_s:"), "{e}");
        assert!(matches!(Command::parse(r#"{"cmd":"dance"}"#), Err(CommandError::Parse(_))));
        assert!(matches!(Command::parse("{"), Err(CommandError::Parse(_))));
        assert_eq!(Command::parse(&"x".repeat(MAX_LINE_BYTES + 1)), Err(CommandError::TooLong));
        let hazard = r#"{"cmd":"add_hazard","hazard":{"name":"stove","kind":"heat","danger":2.0,
            "shape":{"type":"sphere","center":[0.3,1.0,0.3],"radius_m":0.1}}}"#;
        let e = Command::parse(hazard).unwrap().into_request(&config).unwrap_err();
        assert!(e.to_string().starts_with("hazard.danger:"), "{e}");
        let t = Command::parse(r#"{"cmd":"trigger","behavior":"scratch","side":"left"}"#).unwrap();
        assert!(matches!(
            t.into_request(&config).unwrap(),
            Request::Trigger { behavior: IdleKind::Scratch, side: Some(Side::Left) }
        ));
    }

    #[test]
    fn every_command_refuses_unknown_fields_and_keeps_its_spelling() {
        let hazard =
            r#""hazard":{"name":"s","danger":0.5,"shape":{"type":"sphere","center":[0,1,0],"radius_m":0.1}}"#;
        // Each command as clients send it, and the same with one unknown field added.
        let cases = [
            (r#"{"cmd":"status"}"#.to_owned(), r#"{"cmd":"status","verbose":true}"#.to_owned(), "verbose"),
            (r#"{"cmd":"estop"}"#.into(), r#"{"cmd":"estop","dry_run":true}"#.into(), "dry_run"),
            (r#"{"cmd":"reset"}"#.into(), r#"{"force":1,"cmd":"reset"}"#.into(), "force"),
            (r#"{"cmd":"shutdown"}"#.into(), r#"{"cmd":"shutdown","now":null}"#.into(), "now"),
            (
                r#"{"cmd":"set_motion","motion":{"kind":"walk"}}"#.into(),
                r#"{"cmd":"set_motion","motion":{"kind":"walk"},"blend_s":1}"#.into(),
                "blend_s",
            ),
            (
                r#"{"cmd":"set_motion","motion":{"kind":"rest"}}"#.into(),
                r#"{"cmd":"set_motion","motion":{"kind":"rest","speed":2}}"#.into(),
                "speed",
            ),
            (
                r#"{"cmd":"set_motion","motion":{"kind":"walk","stride":1}}"#.into(),
                r#"{"cmd":"set_motion","motion":{"kind":"walk","strides":1}}"#.into(),
                "strides",
            ),
            (
                r#"{"cmd":"set_motion","motion":{"kind":"bvh","file":"a.bvh"}}"#.into(),
                r#"{"cmd":"set_motion","motion":{"kind":"bvh","file":"a.bvh","fps":30}}"#.into(),
                "fps",
            ),
            (
                format!(r#"{{"cmd":"add_hazard",{hazard}}}"#),
                format!(r#"{{"cmd":"add_hazard",{hazard},"replace":true}}"#),
                "replace",
            ),
            (
                r#"{"cmd":"move_hazard","name":"s","position":[0,1,0]}"#.into(),
                r#"{"cmd":"move_hazard","name":"s","position":[0,1,0],"relative":true}"#.into(),
                "relative",
            ),
            (
                r#"{"cmd":"remove_hazard","name":"s"}"#.into(),
                r#"{"cmd":"remove_hazard","name":"s","all":true}"#.into(),
                "all",
            ),
            (
                r#"{"cmd":"trigger","behavior":"scratch","side":"left"}"#.into(),
                r#"{"cmd":"trigger","behavior":"scratch","sides":"left"}"#.into(),
                "sides",
            ),
        ];
        for (good, bad, field) in cases {
            assert!(Command::parse(&good).is_ok(), "{good}");
            match Command::parse(&bad) {
                Err(CommandError::Parse(m)) => {
                    assert!(m.contains(&format!("unknown field `{field}`")), "{bad}: {m}")
                }
                other => panic!("{bad} must be refused, got {other:?}"),
            }
        }
    }

    #[test]
    fn hazard_positions_are_bounded() {
        let ctx =
            RequestContext::new(crate::config::PuppetFile::default_puppet(None).unwrap().puppet, ".".into());
        let request = |line: &str| Command::parse(line).and_then(|c| c.into_request(&ctx));
        // Valid: carried out against the (empty) hazard world, which has no `h`.
        let ok = request(r#"{"cmd":"move_hazard","name":"h","position":[0.3,1.0,-0.2]}"#);
        assert!(matches!(ok, Ok(Request::Answered(Outcome::Refused(_)))), "{ok:?}");
        for p in ["[1e308,0,0]", "[0,100.5,0]", "[0,0,-1e200]"] {
            let e = request(&format!(r#"{{"cmd":"move_hazard","name":"h","position":{p}}}"#)).unwrap_err();
            assert!(e.to_string().starts_with("position: ") && e.to_string().contains("100 m"), "{p}: {e}");
        }
        let far = r#"{"cmd":"add_hazard","hazard":{"name":"far","danger":0.5,
            "shape":{"type":"sphere","center":[1e308,1,0],"radius_m":0.1}}}"#;
        let e = request(far).unwrap_err().to_string();
        assert!(e.starts_with("hazard.shape.center: 1e308 is out of range (within ±100 m)"), "{e}");
    }

    #[test]
    fn replies_are_json_lines() {
        assert_eq!(Reply::from_outcome(Outcome::Done).to_line(), "{\"ok\":true}\n");
        assert_eq!(
            Reply::from_outcome(Outcome::Refused("no such hazard")).to_line(),
            "{\"ok\":false,\"error\":\"no such hazard\"}\n"
        );
    }
}
