//! Hazards from the network: the control socket's hazard commands (`add_hazard`, `move_hazard`,
//! `remove_hazard`, one JSON object per sample) on the stage's hazard key, in world coordinates.
//!
//! Each puppet stands at its `world_position`, turned by `world_yaw_deg` about the world's up
//! axis (+Y: the world has the humanoid frame's axes), so a point `p` of the world is
//! `R(−yaw) · (p − position)` in the puppet's frame, and a path's offsets and a box's rotation
//! turn with it. A mesh, which a hazard places by translation alone, can be added only to a
//! puppet that is not turned. A command is then checked and applied exactly as the socket's
//! would be, to the same [`HazardWorld`](crate::runtime::hazards::HazardWorld), off
//! the loop: the loop takes the newest hazard set at its next cycle, as it does for the socket.
//!
//! Zenoh's callback only parses and queues (bounded: a full queue drops the command and counts
//! it). A worker applies the queue in batches, a run of moves of one hazard as its last, so a
//! flood of moves costs one new hazard set per batch, not one per message.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use crossbeam_channel::{Receiver, Sender, TrySendError};
use glam::{DQuat, DVec3};

use crate::proximity::ShapeSpec;
use crate::runtime::command::{Command, CommandError, Outcome, Request, RequestContext};

/// The key hazard commands are taken from unless `[network] hazards` names another.
pub const DEFAULT_HAZARD_KEY: &str = "flinch/world/hazards";

/// Commands queued for the worker before further ones are dropped.
const QUEUE: usize = 4096;

/// What the world's commands did, for the run's log.
#[derive(Debug, Default)]
pub struct WorldCounts {
    /// Commands taken from the network.
    pub received: AtomicU64,
    /// Dropped because the queue was full.
    pub dropped: AtomicU64,
    /// Refused: not JSON, not a hazard command, or invalid for this run.
    pub refused: AtomicU64,
    /// Moves merged into a later move of the same hazard in the same batch.
    pub merged: AtomicU64,
}

/// Where a puppet stands in the world: its position, and its turn about the world's +Y.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldPose {
    /// Metres, world frame.
    pub position: DVec3,
    /// Radians about +Y.
    pub yaw_rad: f64,
}

impl WorldPose {
    /// The world's rotation into the puppet's frame.
    fn inverse_turn(&self) -> DQuat {
        DQuat::from_rotation_y(-self.yaw_rad)
    }

    /// A world point in the puppet's frame.
    #[must_use]
    pub fn point(&self, p: DVec3) -> DVec3 {
        self.inverse_turn() * (p - self.position)
    }

    /// A world direction or displacement in the puppet's frame.
    #[must_use]
    pub fn vector(&self, v: DVec3) -> DVec3 {
        self.inverse_turn() * v
    }
}

/// A world command in the puppet's frame, `world` being where the puppet stands.
///
/// # Errors
/// [`CommandError`] for a line that is not a hazard command, or a mesh for a turned puppet.
pub fn to_puppet_frame(line: &str, world: WorldPose) -> Result<Command, CommandError> {
    let point = |p: &mut [f64; 3]| *p = world.point(DVec3::from_array(*p)).to_array();
    match Command::parse(line)? {
        Command::AddHazard { mut hazard } => {
            match &mut hazard.shape {
                ShapeSpec::Sphere { center, .. } => point(center),
                ShapeSpec::Box { center, axis, angle_deg, .. } => {
                    point(center);
                    let q = match *axis {
                        Some(a) if DVec3::from_array(a).length() > 0.0 => {
                            DQuat::from_axis_angle(DVec3::from_array(a).normalize(), angle_deg.to_radians())
                        }
                        _ => DQuat::IDENTITY,
                    };
                    let (a, angle) = (world.inverse_turn() * q).to_axis_angle();
                    if angle.abs() > 1e-12 {
                        *axis = Some(a.to_array());
                        *angle_deg = angle.to_degrees();
                    } else {
                        (*axis, *angle_deg) = (None, 0.0);
                    }
                }
                ShapeSpec::Capsule { a, b, .. } => {
                    point(a);
                    point(b);
                }
                ShapeSpec::Mesh { translation, .. } => {
                    if world.yaw_rad != 0.0 {
                        return Err(CommandError::Invalid {
                            key: "hazard.shape".into(),
                            message: "a mesh is placed by translation alone, so it cannot be added to a \
                                      puppet turned in the world (world_yaw_deg ≠ 0)"
                                .into(),
                        });
                    }
                    point(translation);
                }
            }
            for p in &mut hazard.path {
                p.offset = world.vector(DVec3::from_array(p.offset)).to_array();
            }
            Ok(Command::AddHazard { hazard })
        }
        Command::MoveHazard { name, mut position } => {
            point(&mut position);
            Ok(Command::MoveHazard { name, position })
        }
        c @ Command::RemoveHazard { .. } => Ok(c),
        _ => Err(CommandError::Invalid {
            key: "cmd".into(),
            message: "only add_hazard, move_hazard and remove_hazard come from the network".into(),
        }),
    }
}

/// The parsing side, for the subscription's callback: queues a command or counts why not.
pub struct Intake {
    tx: Sender<Command>,
    world: WorldPose,
    counts: Arc<WorldCounts>,
}

impl Intake {
    /// One sample's payload: a command to queue, or a refusal to count.
    pub fn take(&self, payload: &[u8]) {
        self.counts.received.fetch_add(1, Ordering::Relaxed);
        let parsed = std::str::from_utf8(payload)
            .map_err(|_| CommandError::Parse("not UTF-8".into()))
            .and_then(|line| to_puppet_frame(line.trim_end(), self.world));
        match parsed {
            Ok(c) => match self.tx.try_send(c) {
                Ok(()) | Err(TrySendError::Disconnected(_)) => {}
                Err(TrySendError::Full(_)) => {
                    let n = self.counts.dropped.fetch_add(1, Ordering::Relaxed);
                    if n.is_power_of_two() || n == 0 {
                        tracing::warn!(
                            "network: hazard commands arrive faster than they apply; {} dropped",
                            n + 1
                        );
                    }
                }
            },
            Err(e) => refused(&self.counts, &e),
        }
    }
}

fn refused(counts: &WorldCounts, e: &CommandError) {
    let n = counts.refused.fetch_add(1, Ordering::Relaxed);
    if n.is_power_of_two() || n == 0 {
        tracing::warn!("network: hazard command refused ({} so far): {e}", n + 1);
    }
}

/// Starts the worker applying commands to `ctx`'s hazards; returns the intake for the callback
/// and the worker's thread.
pub fn start(
    ctx: Arc<RequestContext>,
    world: WorldPose,
    counts: Arc<WorldCounts>,
) -> std::io::Result<(Intake, std::thread::JoinHandle<()>)> {
    let (tx, rx) = crossbeam_channel::bounded(QUEUE);
    let c = counts.clone();
    let thread =
        std::thread::Builder::new().name("flinch-world".to_owned()).spawn(move || apply(&ctx, &rx, &c))?;
    Ok((Intake { tx, world, counts }, thread))
}

fn apply(ctx: &RequestContext, rx: &Receiver<Command>, counts: &WorldCounts) {
    let mut batch: Vec<Command> = Vec::with_capacity(QUEUE);
    while let Ok(first) = rx.recv() {
        batch.clear();
        batch.push(first);
        while batch.len() < QUEUE
            && let Ok(c) = rx.try_recv()
        {
            batch.push(c);
        }
        for k in 0..batch.len() {
            if let Command::MoveHazard { name, .. } = &batch[k]
                && superseded(&batch[k + 1..], name)
            {
                counts.merged.fetch_add(1, Ordering::Relaxed);
                continue;
            }
            let c = std::mem::replace(&mut batch[k], Command::Status {});
            match c.into_request(ctx) {
                Ok(Request::Answered(Outcome::Refused(why))) => {
                    refused(counts, &CommandError::Invalid { key: "name".into(), message: why.into() });
                }
                Ok(_) => {}
                Err(e) => refused(counts, &e),
            }
        }
    }
}

/// Whether a move of `name` is followed by another move of it before any other change of it.
fn superseded(rest: &[Command], name: &str) -> bool {
    for c in rest {
        match c {
            Command::MoveHazard { name: n, .. } if n == name => return true,
            Command::AddHazard { hazard } if hazard.name == name => return false,
            Command::RemoveHazard { name: n } if n == name => return false,
            _ => {}
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn world_commands_come_into_the_puppet_frame() {
        let at = WorldPose { position: DVec3::new(2.0, 0.0, -1.0), yaw_rad: 0.0 };
        let add = r#"{"cmd":"add_hazard","hazard":{"name":"b","kind":"sharp","danger":1,"margin_m":0.02,
            "shape":{"type":"sphere","center":[2.5,1.0,-1.0],"radius_m":0.1}}}"#;
        let Command::AddHazard { hazard } = to_puppet_frame(&add.replace('\n', ""), at).unwrap() else {
            panic!()
        };
        assert_eq!(hazard.shape, ShapeSpec::Sphere { center: [0.5, 1.0, 0.0], radius_m: 0.1 });
        let mv = to_puppet_frame(r#"{"cmd":"move_hazard","name":"b","position":[1,2,3]}"#, at).unwrap();
        assert_eq!(mv, Command::MoveHazard { name: "b".into(), position: [-1.0, 2.0, 4.0] });
        let e = to_puppet_frame(r#"{"cmd":"estop"}"#, at).unwrap_err();
        assert!(e.to_string().contains("only add_hazard"), "{e}");
        assert!(to_puppet_frame("{not json", at).is_err());
    }

    /// A puppet turned a quarter turn: a world point ahead of it along world +X is ahead of it
    /// (+Z) in its own frame; a box and a path turn with it; a mesh is refused.
    #[test]
    fn a_turned_puppet_sees_the_world_turned() {
        let at = WorldPose { position: DVec3::new(1.0, 0.0, 0.0), yaw_rad: std::f64::consts::FRAC_PI_2 };
        let mv = to_puppet_frame(r#"{"cmd":"move_hazard","name":"b","position":[2,1,0]}"#, at).unwrap();
        let Command::MoveHazard { position, .. } = mv else { panic!() };
        assert!((DVec3::from_array(position) - DVec3::new(0.0, 1.0, 1.0)).length() < 1e-12, "{position:?}");
        let add = r#"{"cmd":"add_hazard","hazard":{"name":"b","kind":"sharp","danger":1,"margin_m":0.02,
            "shape":{"type":"box","center":[1,1,1],"half_extents_m":[0.1,0.2,0.3]},
            "path":[{"t_s":0,"offset":[0,0,0]},{"t_s":1,"offset":[1,0,0]}]}}"#;
        let Command::AddHazard { hazard } = to_puppet_frame(add, at).unwrap() else { panic!() };
        let ShapeSpec::Box { center, axis, angle_deg, .. } = hazard.shape else { panic!() };
        assert!((DVec3::from_array(center) - DVec3::new(-1.0, 1.0, 0.0)).length() < 1e-12);
        // The box turns by −90° about +Y in the puppet's frame.
        let q = DQuat::from_axis_angle(DVec3::from_array(axis.unwrap()), angle_deg.to_radians());
        assert!(q.angle_between(DQuat::from_rotation_y(-std::f64::consts::FRAC_PI_2)) < 1e-12);
        let offset = DVec3::from_array(hazard.path[1].offset);
        assert!((offset - DVec3::new(0.0, 0.0, 1.0)).length() < 1e-12, "{offset}");
        let mesh = r#"{"cmd":"add_hazard","hazard":{"name":"m","kind":"sharp","danger":1,"margin_m":0.02,
            "shape":{"type":"mesh","file":"a.obj"}}}"#;
        let e = to_puppet_frame(mesh, at).unwrap_err();
        assert!(e.to_string().contains("cannot be added to a puppet turned"), "{e}");
    }

    #[test]
    fn only_a_move_followed_by_a_move_of_the_same_hazard_is_superseded() {
        let mv = |n: &str| Command::MoveHazard { name: n.into(), position: [0.0; 3] };
        let rm = |n: &str| Command::RemoveHazard { name: n.into() };
        assert!(superseded(&[mv("b"), mv("a")], "a"));
        assert!(!superseded(&[mv("b")], "a"));
        assert!(!superseded(&[rm("a"), mv("a")], "a"));
    }
}
