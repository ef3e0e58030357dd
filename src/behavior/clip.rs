//! Keyframed joint-angle clips: per-servo tracks, linear or Catmull-Rom interpolation, looping.

use crate::behavior::{Interpolation, KeyframeSpec};
use crate::puppet::Puppet;
use crate::skeleton::Joint;

/// One servo's keys: (time s, angle rad), times increasing.
#[derive(Debug, Clone, PartialEq, Default)]
struct Track {
    keys: Vec<(f64, f64)>,
}

/// A clip ready to sample: no allocation per sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Clip {
    tracks: Vec<Track>,
    interpolation: Interpolation,
    looping: bool,
    /// Time of the last keyframe; a looping clip wraps from it back to the first.
    duration_s: f64,
}

impl Clip {
    /// Builds per-servo tracks from validated keyframes (see `validate_motion`). A servo that no
    /// keyframe mentions stays at 0.
    #[must_use]
    pub fn new(
        config: &Puppet,
        keyframes: &[KeyframeSpec],
        interpolation: Interpolation,
        looping: bool,
    ) -> Clip {
        let mut tracks = vec![Track::default(); config.servos.len()];
        for k in keyframes {
            for (name, angles) in &k.joints_deg {
                let Some(joint) = Joint::from_name(name) else {
                    continue;
                };
                for (&i, a) in config.joint_servos[joint.index()].as_slice().iter().zip(angles) {
                    tracks[i].keys.push((k.t_s, a.to_radians()));
                }
            }
        }
        let duration_s = keyframes.last().map_or(0.0, |k| k.t_s);
        Clip { tracks, interpolation, looping, duration_s }
    }

    /// Whether a keyframe moves servo `i` (config order); the others stay at 0.
    #[must_use]
    pub fn drives(&self, i: usize) -> bool {
        self.tracks.get(i).is_some_and(|t| !t.keys.is_empty())
    }

    /// Time of the last keyframe.
    #[must_use]
    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }

    /// Writes every servo's angle at clip time `t_s` into `out`.
    pub fn sample(&self, t_s: f64, out: &mut [f64]) {
        let t = if self.looping && self.duration_s > 0.0 { t_s.rem_euclid(self.duration_s) } else { t_s };
        for (track, o) in self.tracks.iter().zip(out.iter_mut()) {
            *o = track.sample(t, self.interpolation, self.looping.then_some(self.duration_s));
        }
    }
}

impl Track {
    fn sample(&self, t: f64, interpolation: Interpolation, period: Option<f64>) -> f64 {
        let keys = &self.keys;
        match keys.len() {
            0 => return 0.0,
            1 => return keys[0].1,
            _ => {}
        }
        let n = keys.len();
        if period.is_none() && t <= keys[0].0 {
            return keys[0].1;
        }
        if period.is_none() && t >= keys[n - 1].0 {
            return keys[n - 1].1;
        }
        // Segment [i, i+1]; when looping, before the first key wraps from the last one.
        let i = keys.partition_point(|&(kt, _)| kt <= t);
        let (p1, p2, i1) = if i == 0 {
            // t before the first key while looping: segment from the last key (shifted back by
            // the period) to the first.
            let p = period.unwrap_or(0.0);
            ((keys[n - 1].0 - p, keys[n - 1].1), keys[0], n - 1)
        } else if i >= n {
            let p = period.unwrap_or(0.0);
            (keys[n - 1], (keys[0].0 + p, keys[0].1), n - 1)
        } else {
            (keys[i - 1], keys[i], i - 1)
        };
        let span = p2.0 - p1.0;
        let u = if span > 0.0 { ((t - p1.0) / span).clamp(0.0, 1.0) } else { 1.0 };
        match interpolation {
            Interpolation::Linear => p1.1 + (p2.1 - p1.1) * u,
            Interpolation::Cubic => {
                // Catmull-Rom tangents from the neighbours (one-sided at the ends of an open clip).
                let prev = self.neighbour(i1, -1, period).unwrap_or(p1);
                let next = self.neighbour(i1 + 1, 1, period).unwrap_or(p2);
                let m1 = slope(prev, p2) * span;
                let m2 = slope(p1, next) * span;
                hermite(p1.1, p2.1, m1, m2, u)
            }
        }
    }

    /// The key `step` places from index `i`, wrapping (with time shifted) when looping.
    fn neighbour(&self, i: usize, step: isize, period: Option<f64>) -> Option<(f64, f64)> {
        let n = self.keys.len() as isize;
        let j = i as isize + step;
        if (0..n).contains(&j) {
            return Some(self.keys[j as usize]);
        }
        let p = period?;
        let wrapped = j.rem_euclid(n) as usize;
        let shift = if j < 0 { -p } else { p };
        Some((self.keys[wrapped].0 + shift, self.keys[wrapped].1))
    }
}

fn slope(a: (f64, f64), b: (f64, f64)) -> f64 {
    let dt = b.0 - a.0;
    if dt > 0.0 { (b.1 - a.1) / dt } else { 0.0 }
}

fn hermite(p0: f64, p1: f64, m0: f64, m1: f64, u: f64) -> f64 {
    let u2 = u * u;
    let u3 = u2 * u;
    (2.0 * u3 - 3.0 * u2 + 1.0) * p0 + (u3 - 2.0 * u2 + u) * m0 + (-2.0 * u3 + 3.0 * u2) * p1 + (u3 - u2) * m1
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use super::*;

    fn keys(frames: &[(f64, f64)]) -> Vec<KeyframeSpec> {
        frames
            .iter()
            .map(|&(t, deg)| KeyframeSpec {
                t_s: t,
                joints_deg: BTreeMap::from([("l_elbow".to_owned(), vec![deg])]),
            })
            .collect()
    }

    fn elbow_index(config: &Puppet) -> usize {
        config.servos.iter().position(|s| s.joint == Joint::LElbow).unwrap()
    }

    #[test]
    fn linear_interpolation_and_holds_at_the_ends() {
        let config = crate::config::PuppetFile::default_puppet(None).unwrap().puppet;
        let clip =
            Clip::new(&config, &keys(&[(0.0, 0.0), (1.0, 90.0), (3.0, 30.0)]), Interpolation::Linear, false);
        let e = elbow_index(&config);
        let mut out = vec![0.0; config.servos.len()];
        for (t, deg) in
            [(-1.0, 0.0), (0.0, 0.0), (0.5, 45.0), (1.0, 90.0), (2.0, 60.0), (3.0, 30.0), (9.0, 30.0)]
        {
            clip.sample(t, &mut out);
            assert!((out[e] - f64::to_radians(deg)).abs() < 1e-12, "t={t}: {}", out[e].to_degrees());
        }
        // Servos not in the clip stay at 0.
        assert!(out.iter().enumerate().all(|(i, a)| i == e || *a == 0.0));
    }

    #[test]
    fn cubic_passes_through_keys_and_is_smooth() {
        let config = crate::config::PuppetFile::default_puppet(None).unwrap().puppet;
        let clip = Clip::new(
            &config,
            &keys(&[(0.0, 0.0), (1.0, 90.0), (2.0, 30.0), (3.0, 60.0)]),
            Interpolation::Cubic,
            false,
        );
        let e = elbow_index(&config);
        let mut out = vec![0.0; config.servos.len()];
        for (t, deg) in [(0.0, 0.0), (1.0, 90.0), (2.0, 30.0), (3.0, 60.0)] {
            clip.sample(t, &mut out);
            assert!((out[e] - f64::to_radians(deg)).abs() < 1e-12);
        }
        // Velocity is continuous through a key: the slopes either side of t = 1 agree.
        let at = |t: f64| {
            let mut o = vec![0.0; config.servos.len()];
            clip.sample(t, &mut o);
            o[e]
        };
        let h = 1e-5;
        let left = (at(1.0) - at(1.0 - h)) / h;
        let right = (at(1.0 + h) - at(1.0)) / h;
        assert!((left - right).abs() < 1e-3, "{left} vs {right}");
    }

    #[test]
    fn looping_wraps_smoothly_from_the_last_key_to_the_first() {
        let config = crate::config::PuppetFile::default_puppet(None).unwrap().puppet;
        let clip =
            Clip::new(&config, &keys(&[(0.0, 10.0), (1.0, 50.0), (2.0, 10.0)]), Interpolation::Linear, true);
        let e = elbow_index(&config);
        let mut out = vec![0.0; config.servos.len()];
        clip.sample(2.5, &mut out); // = t 0.5 of the next loop
        assert!((out[e] - 30f64.to_radians()).abs() < 1e-12);
        clip.sample(-0.5, &mut out);
        assert!((out[e] - 30f64.to_radians()).abs() < 1e-12);
        let cubic =
            Clip::new(&config, &keys(&[(0.0, 10.0), (1.0, 50.0), (2.0, 10.0)]), Interpolation::Cubic, true);
        let at = |t: f64| {
            let mut o = vec![0.0; config.servos.len()];
            cubic.sample(t, &mut o);
            o[e]
        };
        assert!((at(2.0 - 1e-9) - at(2.0 + 1e-9)).abs() < 1e-6);
    }
}
