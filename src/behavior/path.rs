//! Joint-space paths of one limb, shared by the layers that plan limb motions (reflexes,
//! scratching): waypoints of the limb's servo angles with the times to reach them, timed to
//! the servos' velocity limits, and the limb's clearance from the rest of the body.

use crate::ik::LimbSolver;
use crate::proximity::{BodyVolumes, PosedBody, SegmentSet};
use crate::puppet::Puppet;
use crate::puppet::mapping::{joint_rotation, pose_from_servo_angles};
use crate::skeleton::{Frames, Joint, Limb, Pose, Segment};

/// Most servos of one limb.
pub const MAX_LIMB_SERVOS: usize = 8;
/// Most waypoints of one path (including its start).
pub const MAX_PATH_POINTS: usize = 160;

/// A limb's servos: indices into the config's servo list, proximal first.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LimbServos {
    /// The servo indices; only the first `n` are the limb's.
    pub index: [usize; MAX_LIMB_SERVOS],
    /// How many servos the limb has.
    pub n: usize,
}

impl LimbServos {
    /// The servos the limb's solver writes.
    #[must_use]
    pub fn of(solver: &LimbSolver) -> LimbServos {
        let mut index = [0; MAX_LIMB_SERVOS];
        let mut n = 0;
        for i in solver.servos() {
            if n < MAX_LIMB_SERVOS {
                index[n] = i;
                n += 1;
            }
        }
        LimbServos { index, n }
    }

    /// The limb's entries of a full angle vector.
    #[must_use]
    pub fn gather(&self, all: &[f64]) -> [f64; MAX_LIMB_SERVOS] {
        let mut out = [0.0; MAX_LIMB_SERVOS];
        for (o, &i) in out.iter_mut().zip(&self.index[..self.n]) {
            *o = all[i];
        }
        out
    }

    /// Writes the limb's entries into a full angle vector.
    pub fn scatter(&self, limb: &[f64; MAX_LIMB_SERVOS], all: &mut [f64]) {
        for (&a, &i) in limb.iter().zip(&self.index[..self.n]) {
            all[i] = a;
        }
    }

    /// Seconds the largest move from `from` to `to` takes at `fraction` of each servo's velocity
    /// limit.
    #[must_use]
    pub fn move_time(
        &self,
        config: &Puppet,
        from: &[f64; MAX_LIMB_SERVOS],
        to: &[f64; MAX_LIMB_SERVOS],
        fraction: f64,
    ) -> f64 {
        let mut slowest = 0.0f64;
        for (k, &i) in self.index[..self.n].iter().enumerate() {
            let v = config.servos[i].velocity_limit_rad_s * fraction;
            slowest = slowest.max((to[k] - from[k]).abs() / v);
        }
        slowest
    }
}

/// Waypoints of a limb's servo angles and the times (from the start) to be at them; linear
/// between waypoints.
#[derive(Debug, Clone)]
pub struct LimbPath {
    angles: [[f64; MAX_LIMB_SERVOS]; MAX_PATH_POINTS],
    times: [f64; MAX_PATH_POINTS],
    len: usize,
}

impl LimbPath {
    /// An empty path, on the heap (it is large).
    #[must_use]
    pub fn boxed() -> Box<LimbPath> {
        Box::new(LimbPath {
            angles: [[0.0; MAX_LIMB_SERVOS]; MAX_PATH_POINTS],
            times: [0.0; MAX_PATH_POINTS],
            len: 0,
        })
    }

    /// Starts over at `start`, time 0.
    pub fn start(&mut self, start: &[f64; MAX_LIMB_SERVOS]) {
        self.angles[0] = *start;
        self.times[0] = 0.0;
        self.len = 1;
    }

    /// Appends a waypoint reached `dt` seconds after the previous one. False when full.
    pub fn push(&mut self, angles: &[f64; MAX_LIMB_SERVOS], dt: f64) -> bool {
        if self.len == 0 || self.len >= MAX_PATH_POINTS {
            return false;
        }
        self.angles[self.len] = *angles;
        self.times[self.len] = self.times[self.len - 1] + dt.max(0.0);
        self.len += 1;
        true
    }

    /// Drops the waypoints after the first `len`.
    pub fn truncate(&mut self, len: usize) {
        self.len = self.len.min(len);
    }

    /// Number of waypoints, the start included.
    #[must_use]
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the path has no waypoints (not even a start).
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Whether no more waypoints fit.
    #[must_use]
    pub fn is_full(&self) -> bool {
        self.len >= MAX_PATH_POINTS
    }

    /// Seconds from the start to the last waypoint (0 when empty).
    #[must_use]
    pub fn duration(&self) -> f64 {
        if self.len == 0 { 0.0 } else { self.times[self.len - 1] }
    }

    /// The start's angles, radians (limb order, as [`LimbServos`]).
    #[must_use]
    pub fn first(&self) -> &[f64; MAX_LIMB_SERVOS] {
        &self.angles[0]
    }

    /// The last waypoint's angles, radians.
    #[must_use]
    pub fn last(&self) -> &[f64; MAX_LIMB_SERVOS] {
        &self.angles[self.len.saturating_sub(1)]
    }

    /// Waypoint `k` (the last one beyond the end).
    #[must_use]
    pub fn point(&self, k: usize) -> &[f64; MAX_LIMB_SERVOS] {
        &self.angles[k.min(self.len.saturating_sub(1))]
    }

    /// Time of waypoint `k`.
    #[must_use]
    pub fn time(&self, k: usize) -> f64 {
        self.times[k.min(self.len.saturating_sub(1))]
    }

    /// Angles at time `t` since the start, linear between waypoints.
    pub fn at(&self, t: f64, out: &mut [f64; MAX_LIMB_SERVOS]) {
        if self.len == 0 {
            return;
        }
        let k = self.times[..self.len].partition_point(|&x| x <= t);
        if k >= self.len {
            *out = *self.last();
            return;
        }
        if k == 0 {
            *out = self.angles[0];
            return;
        }
        let (t0, t1) = (self.times[k - 1], self.times[k]);
        let u = if t1 > t0 { ((t - t0) / (t1 - t0)).clamp(0.0, 1.0) } else { 1.0 };
        let (a, b) = (&self.angles[k - 1], &self.angles[k]);
        for ((o, x), y) in out.iter_mut().zip(a).zip(b) {
            *o = x + (y - x) * u;
        }
    }
}

/// Scratch space for body checks of planned poses: a pose, its frames and posed capsules.
#[derive(Debug, Clone)]
pub struct PoseCheck {
    /// The joint rotations and root translation last set.
    pub pose: Pose,
    /// Forward kinematics of `pose`.
    pub frames: Frames,
    /// The body's capsules placed by `frames`.
    pub posed: PosedBody,
}

impl PoseCheck {
    /// Scratch space for `volumes`' body; meaningless until the first [`PoseCheck::set`].
    #[must_use]
    pub fn new(volumes: &BodyVolumes) -> PoseCheck {
        let frames = Frames::default();
        PoseCheck { pose: Pose::rest(), posed: volumes.pose(&frames), frames }
    }

    /// Poses the body with the servos at `angles` and the root at `root`.
    pub fn set(&mut self, volumes: &BodyVolumes, config: &Puppet, angles: &[f64], root: glam::DVec3) {
        pose_from_servo_angles(config, angles, &mut self.pose);
        self.pose.root_translation = root;
        config.body.fk(&self.pose, &mut self.frames);
        volumes.pose_into(&self.frames, &mut self.posed);
    }

    /// Re-poses only `limb` (its root joint and everything below it) for `angles`: for a body
    /// last [`PoseCheck::set`] with the same angles elsewhere and the same `root`, the result
    /// equals a full `set` at a fraction of its cost (planners move one limb at a time).
    pub fn set_limb(&mut self, volumes: &BodyVolumes, config: &Puppet, angles: &[f64], limb: Limb) {
        let mask = config.body.below(limb.joints().0);
        for j in Joint::ALL.iter().filter(|j| mask[j.index()]) {
            self.pose.rotation[j.index()] = joint_rotation(config, *j, angles);
        }
        config.body.fk_masked(&self.pose, &mut self.frames, &mask);
        volumes.pose_masked_into(&self.frames, &mut self.posed, &mask);
    }

    /// The limb's clearance from `among` (its own and adjacent segments are skipped).
    #[must_use]
    pub fn limb_clearance(&self, limb: Limb, among: SegmentSet) -> f64 {
        SegmentSet::limb(limb)
            .iter()
            .filter_map(|s| self.posed.clearance(s, among))
            .map(|c| c.separation.distance_m)
            .fold(f64::INFINITY, f64::min)
    }
}

/// What a moving limb must stay out of: the trunk and head, and the limb's twin (arms
/// against arms, legs against legs). A hanging hand brushes its thigh; the limb that is not
/// moving follows its own motion, so arm–leg contacts are left out.
#[must_use]
pub fn obstacles(limb: Limb) -> SegmentSet {
    let trunk = SegmentSet::of(&[Segment::Sacrum, Segment::Pelvis, Segment::L5, Segment::Skull]);
    trunk.union(SegmentSet::limb(twin(limb)))
}

/// The other limb of the pair.
#[must_use]
pub fn twin(limb: Limb) -> Limb {
    match limb {
        Limb::LArm => Limb::RArm,
        Limb::RArm => Limb::LArm,
        Limb::LLeg => Limb::RLeg,
        Limb::RLeg => Limb::LLeg,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Re-posing one limb gives exactly what re-posing the whole body gives, on both puppets,
    /// for every limb, with the root moved and the other limbs bent.
    #[test]
    fn set_limb_equals_a_full_set() {
        let op3 = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/robotis-op3.toml");
        for config in [
            crate::config::PuppetFile::default_puppet(None).unwrap().puppet,
            crate::config::PuppetFile::load(&op3, None).unwrap().puppet,
        ] {
            let volumes = BodyVolumes::from_puppet(&config);
            let mut rng = crate::test_rng::XorShift::new(0x51);
            let mut rnd = || rng.unit();
            let root = glam::DVec3::new(0.03, -0.01, 0.02);
            for limb in Limb::ALL {
                let solver = LimbSolver::new(&config, limb).unwrap();
                for _ in 0..50 {
                    let mut angles: Vec<f64> = config
                        .servos
                        .iter()
                        .map(|sv| sv.min_rad + (sv.max_rad - sv.min_rad) * rnd())
                        .collect();
                    let mut partial = PoseCheck::new(&volumes);
                    partial.set(&volumes, &config, &angles, root);
                    for i in solver.servos() {
                        let sv = &config.servos[i];
                        angles[i] = sv.min_rad + (sv.max_rad - sv.min_rad) * rnd();
                    }
                    partial.set_limb(&volumes, &config, &angles, limb);
                    let mut full = PoseCheck::new(&volumes);
                    full.set(&volumes, &config, &angles, root);
                    assert_eq!(partial.posed, full.posed, "{} {limb}", config.name);
                    assert_eq!(partial.frames.position, full.frames.position);
                }
            }
        }
    }
}
