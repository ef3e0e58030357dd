//! Motion capture as a main motion: a BVH file retargeted onto the puppet at load, then played
//! by interpolation alone.
//!
//! `bvh` parses (from a `&str`, errors with line numbers), `rig` maps the file's joint names onto
//! LOA-1 joints, `retarget` turns every frame into servo angles within the limits. The result
//! is a [`MocapClip`]: a `frames × servos` table of angles; sampling it (Catmull-Rom between
//! frames, a crossfade where a looping clip wraps) allocates nothing.
//!
//! The root is not actuated: the puppet's root stays where the stand holds it. The clip keeps the
//! source root's orientation and (unless `in_place`) its translation from the first frame,
//! scaled to the puppet's leg length, for [`MocapClip::root_at`]; the servos never see them.

pub mod bvh;
pub mod retarget;
pub mod rig;

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

use glam::{DQuat, DVec3};
use serde::{Deserialize, Serialize};

use crate::puppet::Puppet;
use crate::skeleton::Joint;

pub use bvh::{Bvh, BvhError};
pub use rig::{RigError, RigMap};

/// Metres per unit of the CMU motion-capture database (its ASF length unit: 1/0.45 inch).
pub(crate) const CMU_UNIT_M: f64 = 0.0254 / 0.45;

/// Where a looping clip wraps, the last this-many seconds crossfade into the start (at most a
/// quarter of the clip).
pub(crate) const LOOP_BLEND_S: f64 = 0.3;

/// How a clip is played and where it comes from.
#[derive(Debug, Clone, PartialEq)]
pub struct MocapOptions {
    /// Repeat (with a crossfade at the wrap) instead of holding the last frame.
    pub looping: bool,
    /// Drop the root translation (a puppet on a stand).
    pub in_place: bool,
    /// Playback speed (1 = as captured).
    pub speed: f64,
    /// BVH joint name → H-Anim joint name ("" ignores the joint), before automatic mapping.
    pub map: BTreeMap<String, String>,
    /// Part of the clip to play, seconds of the file.
    pub start_s: Option<f64>,
    /// End of the part to play, seconds of the file (the last frame when absent).
    pub end_s: Option<f64>,
    /// Metres per file unit; detected from the leg length when absent.
    pub unit_m: Option<f64>,
}

impl Default for MocapOptions {
    fn default() -> Self {
        MocapOptions {
            looping: true,
            in_place: true,
            speed: 1.0,
            map: BTreeMap::new(),
            start_s: None,
            end_s: None,
            unit_m: None,
        }
    }
}

/// Why a clip could not be loaded. The scenario error wraps it with the key it belongs to.
#[derive(Debug, thiserror::Error)]
pub enum MocapError {
    /// The file itself could not be read (its message names it).
    #[error("{0}")]
    File(crate::files::FileError),
    /// The file is not valid BVH.
    #[error("{}:{}: {}", path.display(), source.line, source.kind)]
    Bvh {
        /// The file.
        path: PathBuf,
        /// What is wrong, and on which line.
        source: BvhError,
    },
    /// The file's rig cannot be mapped onto the puppet's joints.
    #[error("{}: {source}", path.display())]
    Rig {
        /// The file.
        path: PathBuf,
        /// Why the mapping failed.
        source: Box<RigError>,
        /// The entry of the options' `map` (its BVH joint name) at fault, if one is.
        map_key: Option<String>,
    },
    /// `start_s` or `end_s` lies outside the file's frames (or `end_s` is not after `start_s`).
    #[error("{key} {value} s is outside the clip's 0–{duration_s:.3} s (or not after start_s)")]
    Trim {
        /// Which option: `start_s` or `end_s`.
        key: &'static str,
        /// The value given, seconds.
        value: f64,
        /// The file's duration, seconds.
        duration_s: f64,
    },
    /// No `unit_m` was given and the leg length fits no known length unit.
    #[error(
        "{}: cannot tell the file's length unit from its leg ({leg:.3} units hip to ankle); give unit_m (metres per unit)",
        path.display()
    )]
    Unit {
        /// The file.
        path: PathBuf,
        /// The rest leg length, hip to ankle, in file units.
        leg: f64,
    },
}

/// The length unit for a leg of `leg` file units (hip to ankle; an adult's is 0.7–0.95 m).
#[must_use]
pub(crate) fn detect_unit_m(leg: f64) -> Option<f64> {
    [
        (1.0, 0.2, 2.0),
        (CMU_UNIT_M, 8.0, 25.0),
        (0.0254, 25.0, 50.0),
        (0.01, 50.0, 200.0),
        (0.001, 200.0, 2000.0),
    ]
    .into_iter()
    .find(|(_, lo, hi)| (*lo..*hi).contains(&leg))
    .map(|(unit, _, _)| unit)
}

/// One servo the clip wanted beyond a limit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Clamped {
    /// The servo's bus ID.
    pub id: u8,
    /// Commanded-angle column name, `<joint>_<k>`.
    pub axis: String,
    /// The largest angle beyond the limit the clip asked for, degrees.
    pub max_excess_deg: f64,
    /// Clip time of the largest excess (seconds from the played part's start, at speed 1).
    pub t_s: f64,
    /// Frames beyond the limit.
    pub frames: usize,
}

/// What was loaded, for `summary.json`'s `mocap` member.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MocapReport {
    /// The BVH file's path, as given.
    pub file: String,
    /// The naming scheme the rig was recognised as.
    pub rig: String,
    /// Frames played (after start_s/end_s) and the file's frame time.
    pub frames: usize,
    /// Seconds between frames, as in the file.
    pub frame_time_s: f64,
    /// Seconds of the played part, at speed 1.
    pub duration_s: f64,
    /// Whether the clip repeats ([`MocapOptions::looping`]).
    pub looping: bool,
    /// Whether the root translation is dropped ([`MocapOptions::in_place`]).
    pub in_place: bool,
    /// Playback speed (1 = as captured).
    pub speed: f64,
    /// Metres per file unit, given or detected.
    pub unit_m: f64,
    /// LOA-1 joint → BVH joint.
    pub mapped: BTreeMap<String, String>,
    /// Actuated joints the rig has no joint for (held at rest).
    pub held_at_rest: Vec<String>,
    /// BVH joints no name map recognised (ignored).
    pub unrecognised: Vec<String>,
    /// Servos the clip wanted beyond a limit: soft-clamped, with the largest excess.
    pub clamped: Vec<Clamped>,
}

/// A retargeted clip, ready to sample without allocating.
#[derive(Clone, PartialEq)]
pub struct MocapClip {
    servos: usize,
    frames: usize,
    frame_time_s: f64,
    /// `frames × servos`, radians, within limits.
    table: Vec<f64>,
    min_rad: Vec<f64>,
    max_rad: Vec<f64>,
    root_translation: Vec<DVec3>,
    root_rotation: Vec<DQuat>,
    looping: bool,
    speed: f64,
    blend_s: f64,
    report: MocapReport,
    map: RigMap,
}

impl fmt::Debug for MocapClip {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("MocapClip")
            .field("file", &self.report.file)
            .field("frames", &self.frames)
            .field("servos", &self.servos)
            .field("looping", &self.looping)
            .field("speed", &self.speed)
            .finish_non_exhaustive()
    }
}

impl MocapClip {
    /// Reads, parses and retargets a BVH file for the puppet.
    pub fn load(path: &Path, config: &Puppet, options: &MocapOptions) -> Result<MocapClip, MocapError> {
        let text = crate::files::read_text(path, crate::files::FileKind::Bvh).map_err(MocapError::File)?;
        let bvh = Bvh::parse(&text).map_err(|source| MocapError::Bvh { path: path.to_path_buf(), source })?;
        MocapClip::from_bvh(&bvh, path, config, options)
    }

    /// Retargets a parsed file (`path` names it in the report and in errors).
    pub fn from_bvh(
        bvh: &Bvh,
        path: &Path,
        config: &Puppet,
        options: &MocapOptions,
    ) -> Result<MocapClip, MocapError> {
        let map = rig::map_rig(bvh, &options.map, |j| !config.joint_servos[j.index()].is_empty()).map_err(
            |(map_key, source)| MocapError::Rig {
                path: path.to_path_buf(),
                source: Box::new(source),
                map_key,
            },
        )?;
        let leg = retarget::leg_length(bvh, &map);
        let unit_m = match options.unit_m {
            Some(u) => u,
            None => detect_unit_m(leg).ok_or(MocapError::Unit { path: path.to_path_buf(), leg })?,
        };
        let dt = bvh.frame_time_s;
        let total = bvh.frame_count();
        let file_duration = (total - 1) as f64 * dt;
        let first = match options.start_s {
            Some(s) if !(0.0..file_duration).contains(&s) => {
                return Err(MocapError::Trim { key: "start_s", value: s, duration_s: file_duration });
            }
            Some(s) => (s / dt).round() as usize,
            None => 0,
        };
        let end = match options.end_s {
            Some(e) if !(e <= file_duration + dt / 2.0 && e > options.start_s.unwrap_or(0.0)) => {
                return Err(MocapError::Trim { key: "end_s", value: e, duration_s: file_duration });
            }
            Some(e) => ((e / dt).round() as usize + 1).min(total),
            None => total,
        };
        let end = end.max(first + 1);
        let r = retarget::retarget(bvh, &map, config, first..end, options.in_place, unit_m);
        let frames = end - first;
        let duration_s = (frames - 1) as f64 * dt;
        let axis = config.axis_names();
        let clamped = r
            .excess
            .iter()
            .enumerate()
            .filter(|(_, e)| e.frames > 0)
            .map(|(s, e)| Clamped {
                id: config.servos[s].id,
                axis: axis[s].clone(),
                max_excess_deg: e.max_rad.to_degrees(),
                t_s: e.frame as f64 * dt,
                frames: e.frames,
            })
            .collect();
        let mapped = Joint::ALL
            .into_iter()
            .filter_map(|j| map.source[j.index()].map(|s| (j.name().to_owned(), bvh.joints[s].name.clone())))
            .collect();
        let report = MocapReport {
            file: path.display().to_string(),
            rig: map.scheme.clone(),
            frames,
            frame_time_s: dt,
            duration_s,
            looping: options.looping,
            in_place: options.in_place,
            speed: options.speed,
            unit_m,
            mapped,
            held_at_rest: r.held_at_rest.iter().map(|j| j.name().to_owned()).collect(),
            unrecognised: map.unrecognised.clone(),
            clamped,
        };
        Ok(MocapClip {
            servos: config.servos.len(),
            frames,
            frame_time_s: dt,
            table: r.angles,
            min_rad: config.servos.iter().map(|s| s.min_rad).collect(),
            max_rad: config.servos.iter().map(|s| s.max_rad).collect(),
            root_translation: r.root_translation,
            root_rotation: r.root_rotation,
            looping: options.looping,
            speed: options.speed,
            blend_s: if options.looping { LOOP_BLEND_S.min(duration_s / 4.0) } else { 0.0 },
            report,
            map,
        })
    }

    /// What was loaded, mapped and clamped.
    #[must_use]
    pub fn report(&self) -> &MocapReport {
        &self.report
    }

    /// The rig's mapping onto LOA-1 joints.
    #[must_use]
    pub fn rig(&self) -> &RigMap {
        &self.map
    }

    /// Seconds of clip played once (at speed 1).
    #[must_use]
    pub fn duration_s(&self) -> f64 {
        (self.frames - 1) as f64 * self.frame_time_s
    }

    /// Run time one pass takes at the clip's speed (the loop period after the first pass is
    /// shorter by the crossfade).
    #[must_use]
    pub fn play_time_s(&self) -> f64 {
        self.duration_s() / self.speed
    }

    /// Frames in the played part (after `start_s`/`end_s`).
    #[must_use]
    pub fn frame_count(&self) -> usize {
        self.frames
    }

    /// One frame's angles (radians, config order).
    #[must_use]
    pub fn frame(&self, f: usize) -> &[f64] {
        &self.table[f * self.servos..(f + 1) * self.servos]
    }

    /// Clip time (seconds from the played part's start, at speed 1) for motion time `t_s`, and
    /// where a loop crossfades: `(time, Some((other time, weight of the other)))`.
    #[must_use]
    pub fn clip_time(&self, t_s: f64) -> (f64, Option<(f64, f64)>) {
        let d = self.duration_s();
        let tau = (t_s * self.speed).max(0.0);
        if !self.looping || d <= 0.0 {
            return (tau.min(d), None);
        }
        let period = d - self.blend_s;
        if tau < period || period <= 0.0 {
            return (if period > 0.0 { tau } else { tau.rem_euclid(d) }, None);
        }
        let tau = (tau - period).rem_euclid(period);
        if tau < self.blend_s {
            let u = tau / self.blend_s;
            let w = u * u * (3.0 - 2.0 * u);
            (tau + period, Some((tau, w)))
        } else {
            (tau, None)
        }
    }

    /// Writes every servo's angle at motion time `t_s` (seconds since the motion started) into
    /// `out`. Allocation-free.
    pub fn sample(&self, t_s: f64, out: &mut [f64]) {
        let (a, blend) = self.clip_time(t_s);
        let (b, w) = blend.unwrap_or((a, 0.0));
        let (ia, ua) = self.position(a);
        let (ib, ub) = self.position(b);
        for (s, o) in out.iter_mut().enumerate().take(self.servos) {
            let va = self.catmull_rom(ia, ua, s);
            let v = if w > 0.0 { va + (self.catmull_rom(ib, ub, s) - va) * w } else { va };
            *o = v.clamp(self.min_rad[s], self.max_rad[s]);
        }
    }

    /// The source root's translation (puppet metres from the first frame; zero in place) and
    /// orientation at motion time `t_s`. Not actuated: for a logged or displayed pose.
    #[must_use]
    pub fn root_at(&self, t_s: f64) -> (DVec3, DQuat) {
        let (a, _) = self.clip_time(t_s);
        let (i, u) = self.position(a);
        let j = (i + 1).min(self.frames - 1);
        (
            self.root_translation[i].lerp(self.root_translation[j], u),
            self.root_rotation[i].slerp(self.root_rotation[j], u),
        )
    }

    fn position(&self, clip_s: f64) -> (usize, f64) {
        let x = (clip_s / self.frame_time_s).clamp(0.0, (self.frames - 1) as f64);
        let i = (x.floor() as usize).min(self.frames.saturating_sub(2));
        (i, (x - i as f64).clamp(0.0, 1.0))
    }

    fn catmull_rom(&self, i: usize, u: f64, s: usize) -> f64 {
        let last = self.frames - 1;
        let at = |f: usize| self.table[f.min(last) * self.servos + s];
        let p0 = at(i.saturating_sub(1));
        let p1 = at(i);
        let p2 = at(i + 1);
        let p3 = at(i + 2);
        let u2 = u * u;
        let u3 = u2 * u;
        0.5 * ((2.0 * p1)
            + (-p0 + p2) * u
            + (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3) * u2
            + (-p0 + 3.0 * p1 - 3.0 * p2 + p3) * u3)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TWO_BONES: &str = "HIERARCHY
ROOT Hips
{
  OFFSET 0 0.9 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT LeftUpLeg
  {
    OFFSET 0.1 0 0
    CHANNELS 3 Zrotation Yrotation Xrotation
    JOINT LeftLeg
    {
      OFFSET 0 -0.4 0
      CHANNELS 3 Zrotation Yrotation Xrotation
      JOINT LeftFoot
      {
        OFFSET 0 -0.4 0
        CHANNELS 3 Zrotation Yrotation Xrotation
        End Site
        {
          OFFSET 0 0 0.1
        }
      }
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.5
0 0.9 0 0 0 0 0 0 0 0 0 0 0 0 0
0 0.9 0 0 0 0 0 0 -30 0 0 60 0 0 0
0 0.9 0 0 0 0 0 0 0 0 0 0 0 0 0
";

    /// A puppet of the left leg only: hip flexion and the knee.
    fn leg_puppet() -> Puppet {
        let text = r#"
name = "leg"
[skeleton]
source = "builtin"
[bus]
port = "/dev/null"
baud_rate = 1_000_000
[control]
rate_hz = 100
[[servo]]
id = 9
model = "XM430-W350"
joint = "l_hip"
axis = [-1, 0, 0]
min_deg = -30
max_deg = 120
[[servo]]
id = 12
model = "XM430-W350"
joint = "l_knee"
axis = [1, 0, 0]
min_deg = 0
max_deg = 50
"#;
        crate::config::PuppetFile::parse(text, Path::new("leg.toml"), Path::new("."), None).unwrap().puppet
    }

    #[test]
    fn a_partial_rig_is_an_error_naming_what_is_missing() {
        let bvh = Bvh::parse(TWO_BONES).unwrap();
        let config = crate::config::PuppetFile::default_puppet(None).unwrap().puppet;
        let e =
            MocapClip::from_bvh(&bvh, Path::new("legs.bvh"), &config, &MocapOptions::default()).unwrap_err();
        let text = e.to_string();
        assert!(
            text.contains("no BVH joint for r_hip, r_knee, l_shoulder, l_elbow, r_shoulder, r_elbow"),
            "{text}"
        );
    }

    #[test]
    fn flexion_reaches_the_servos_and_the_excess_is_reported() {
        let bvh = Bvh::parse(TWO_BONES).unwrap();
        let puppet = leg_puppet();
        let clip =
            MocapClip::from_bvh(&bvh, Path::new("legs.bvh"), &puppet, &MocapOptions::default()).unwrap();
        assert_eq!(clip.report().unit_m, 1.0);
        assert_eq!(clip.report().rig, "unknown");
        let f = clip.frame(1);
        // Xrotation −30° of the thigh is flexion (forward, about −X): the servo's positive way.
        // The puppet's thigh is put along the source's, and H-Anim's rest thigh leans forward.
        let h = puppet.body.rest_center(Joint::LKnee) - puppet.body.rest_center(Joint::LHip);
        let lean = h.z.atan2(-h.y).to_degrees();
        assert!(lean > 3.0, "{lean}");
        assert!(
            (f[0].to_degrees() - (30.0 - lean)).abs() < 0.5,
            "hip flexion {} (lean {lean})",
            f[0].to_degrees()
        );
        assert!((clip.frame(0)[0].to_degrees() + lean).abs() < 0.5, "a vertical thigh: {}", clip.frame(0)[0]);
        // +60° of the shin bends the knee backward, beyond this puppet's 50°: soft-clamped below
        // the limit, the 10° excess reported.
        assert!(f[1].to_degrees() < 50.0 && f[1].to_degrees() > 45.0, "knee {}", f[1].to_degrees());
        let c = &clip.report().clamped;
        assert!(
            c.iter().any(|c| c.id == 12 && (c.max_excess_deg - 10.0).abs() < 0.05 && c.t_s == 0.5),
            "{c:?}"
        );
        // A straight knee sits at its soft lower limit, just above 0.
        let k0 = clip.frame(0)[1].to_degrees();
        assert!(k0 > 0.0 && k0 < 2.0, "{k0}");
    }

    #[test]
    fn sampling_interpolates_and_loops_with_a_crossfade() {
        let bvh = Bvh::parse(TWO_BONES).unwrap();
        let puppet = leg_puppet();
        let once = MocapOptions { looping: false, ..MocapOptions::default() };
        let clip = MocapClip::from_bvh(&bvh, Path::new("legs.bvh"), &puppet, &once).unwrap();
        let mut out = [0.0; 2];
        let (f0, f1) = (clip.frame(0)[0], clip.frame(1)[0]);
        clip.sample(0.5, &mut out);
        assert!((out[0] - f1).abs() < 1e-12);
        clip.sample(0.25, &mut out);
        assert!(out[0] > f0 && out[0] < f1, "{} between {f0} and {f1}", out[0]);
        clip.sample(99.0, &mut out);
        assert!((out[0] - clip.frame(2)[0]).abs() < 1e-12, "played once, it holds the last frame");
        let looping =
            MocapClip::from_bvh(&bvh, Path::new("legs.bvh"), &puppet, &MocapOptions::default()).unwrap();
        // Duration 1 s, crossfade 0.25 s: the loop period is 0.75 s and continuous at the wrap.
        let at = |t: f64| {
            let mut o = [0.0; 2];
            looping.sample(t, &mut o);
            o[0]
        };
        for t in [0.75, 1.5, 2.25] {
            assert!((at(t - 1e-9) - at(t + 1e-9)).abs() < 1e-6, "jump at {t}");
        }
        assert!((at(0.5) - at(0.5 + 0.75)).abs() < 1e-9, "periodic after the first pass");
        let double = MocapOptions { speed: 2.0, looping: false, ..MocapOptions::default() };
        let fast = MocapClip::from_bvh(&bvh, Path::new("legs.bvh"), &puppet, &double).unwrap();
        let mut o2 = [0.0; 2];
        fast.sample(0.25, &mut o2);
        assert!((o2[0] - f1).abs() < 1e-12, "speed 2 reaches frame 1 at 0.25 s");
    }

    #[test]
    fn trimming_plays_part_of_the_file() {
        let bvh = Bvh::parse(TWO_BONES).unwrap();
        let puppet = leg_puppet();
        let trim = MocapOptions { start_s: Some(0.5), ..MocapOptions::default() };
        let clip = MocapClip::from_bvh(&bvh, Path::new("legs.bvh"), &puppet, &trim).unwrap();
        assert_eq!(clip.frame_count(), 2);
        let whole =
            MocapClip::from_bvh(&bvh, Path::new("legs.bvh"), &puppet, &MocapOptions::default()).unwrap();
        assert_eq!(clip.frame(0), whole.frame(1));
        let bad = MocapOptions { end_s: Some(5.0), ..MocapOptions::default() };
        let e = MocapClip::from_bvh(&bvh, Path::new("legs.bvh"), &puppet, &bad).unwrap_err();
        assert!(e.to_string().contains("end_s 5 s is outside the clip's 0–1.000 s"), "{e}");
    }

    #[test]
    fn units_are_detected_from_the_leg() {
        assert_eq!(detect_unit_m(0.85), Some(1.0));
        assert_eq!(detect_unit_m(14.9), Some(CMU_UNIT_M));
        assert_eq!(detect_unit_m(33.0), Some(0.0254));
        assert_eq!(detect_unit_m(85.0), Some(0.01));
        assert_eq!(detect_unit_m(850.0), Some(0.001));
        assert_eq!(detect_unit_m(0.01), None);
    }
}
