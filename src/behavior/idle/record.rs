//! What the run summary lists of each idle behaviour.

use glam::DVec3;
use serde::{Deserialize, Serialize};

use super::{IdleKind, Side};
use crate::skeleton::Segment;

/// One idle behaviour, for the run summary.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IdleRecord {
    /// When it started, run time in seconds.
    pub t_s: f64,
    /// Which behaviour.
    pub kind: IdleKind,
    /// The foot shifted toward, or the scratching arm.
    pub side: Side,
    /// The scratched segment.
    pub segment: Option<Segment>,
    /// Weight shift: the centre of mass's horizontal displacement; scratch: the stroke length.
    pub amplitude_m: f64,
    /// From start to the end of the return, ms.
    pub duration_ms: f64,
    /// Weight shift: whether it was a full transfer, and whether the centre of mass ended over
    /// the foot.
    pub transfer: bool,
    /// See `transfer`.
    pub over_foot: bool,
    /// Weight shift: the pelvis at the shift (root translation), metres.
    pub pelvis: DVec3,
    /// Scratch: the spot and stroke in the humanoid frame (root at the origin), the strokes.
    pub target: DVec3,
    /// Scratch: the surface normal at the spot (unit vector).
    pub normal: DVec3,
    /// Scratch: one stroke's displacement, metres.
    pub stroke: DVec3,
    /// Scratch: how many strokes.
    pub strokes: usize,
    /// Started by the control socket's `trigger`.
    pub on_demand: bool,
    /// A reflex (or an e-stop, a shutdown) took the limb before the end.
    pub aborted: bool,
}

impl IdleRecord {
    /// The record as `summary.json` lists it.
    #[must_use]
    pub fn entry(&self) -> IdleEntry {
        let v = |d: DVec3| d.to_array();
        IdleEntry {
            t_s: self.t_s,
            side: self.side.name().to_owned(),
            segment: self.segment.map(|s| s.name().to_owned()),
            amplitude_m: self.amplitude_m,
            duration_ms: self.duration_ms.is_finite().then_some(self.duration_ms),
            on_demand: self.on_demand,
            aborted: self.aborted,
            detail: match self.kind {
                IdleKind::WeightShift => IdleDetail::WeightShift {
                    transfer: self.transfer,
                    over_foot: self.over_foot,
                    pelvis_m: v(self.pelvis),
                },
                IdleKind::Scratch => IdleDetail::Scratch {
                    target: v(self.target),
                    normal: v(self.normal),
                    stroke: v(self.stroke),
                    strokes: self.strokes,
                },
            },
        }
    }
}

/// One idle behaviour as `summary.json`'s `idle` lists it: the members every kind has, and
/// `kind` with that kind's own members.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IdleEntry {
    /// When it started, run time in seconds.
    pub t_s: f64,
    /// [`Side::name`]: the foot shifted toward, or the scratching arm.
    pub side: String,
    /// The scratched segment's name (`null` for a weight shift).
    pub segment: Option<String>,
    /// Weight shift: the centre of mass's horizontal displacement; scratch: the stroke length.
    pub amplitude_m: f64,
    /// From start to the end of the return (`null` while it runs).
    pub duration_ms: Option<f64>,
    /// Started by the control socket's `trigger`.
    pub on_demand: bool,
    /// A reflex (or an e-stop, a shutdown) took the limb before the end.
    pub aborted: bool,
    /// `kind` and the kind's own members.
    #[serde(flatten)]
    pub detail: IdleDetail,
}

/// What is particular to one kind of idle behaviour; `kind` is [`IdleKind::name`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum IdleDetail {
    /// A weight shift.
    WeightShift {
        /// A full transfer (not a sway).
        transfer: bool,
        /// The centre of mass ended over the foot.
        over_foot: bool,
        /// The pelvis at the shift (root translation).
        pelvis_m: [f64; 3],
    },
    /// A scratch.
    Scratch {
        /// The spot, its surface normal and the stroke, in the humanoid frame (root at the
        /// origin).
        target: [f64; 3],
        /// The surface normal at the spot (unit vector).
        normal: [f64; 3],
        /// One stroke's displacement, metres.
        stroke: [f64; 3],
        /// How many strokes.
        strokes: usize,
    },
}
