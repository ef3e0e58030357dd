//! What the run summary lists of each idle behaviour.

use glam::DVec3;

use super::{IdleKind, Side};
use crate::skeleton::Segment;

/// One idle behaviour, for the run summary.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IdleRecord {
    pub t_s: f64,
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
    pub over_foot: bool,
    /// Weight shift: the pelvis at the shift (root translation), metres.
    pub pelvis: DVec3,
    /// Scratch: the spot and stroke in the humanoid frame (root at the origin), the strokes.
    pub target: DVec3,
    pub normal: DVec3,
    pub stroke: DVec3,
    pub strokes: usize,
    /// Started by the control socket's `trigger`.
    pub on_demand: bool,
    /// A reflex (or an e-stop, a shutdown) took the limb before the end.
    pub aborted: bool,
}

impl IdleRecord {
    /// The record as `summary.json` lists it.
    #[must_use]
    pub fn to_json(&self) -> serde_json::Value {
        let v = |d: DVec3| serde_json::json!([d.x, d.y, d.z]);
        let mut m = serde_json::json!({
            "t_s": self.t_s,
            "kind": self.kind.name(),
            "side": self.side.name(),
            "segment": self.segment.map(Segment::name),
            "amplitude_m": self.amplitude_m,
            "duration_ms": if self.duration_ms.is_finite() { serde_json::json!(self.duration_ms) } else { serde_json::Value::Null },
            "on_demand": self.on_demand,
            "aborted": self.aborted,
        });
        let extra = match self.kind {
            IdleKind::WeightShift => serde_json::json!({
                "transfer": self.transfer,
                "over_foot": self.over_foot,
                "pelvis_m": v(self.pelvis),
            }),
            IdleKind::Scratch => serde_json::json!({
                "target": v(self.target),
                "normal": v(self.normal),
                "stroke": v(self.stroke),
                "strokes": self.strokes,
            }),
        };
        if let (Some(m), serde_json::Value::Object(e)) = (m.as_object_mut(), extra) {
            m.extend(e);
        }
        m
    }
}
