//! Angles on the circle: [`Turn`], an angle carried as its unit vector `(cos φ, sin φ)`; a
//! servo's limits `[lo, hi]` as a range of angles ([`fit`], [`clamp_wrapped`]: which turn of an
//! angle lies in them) and as a range of directions ([`AngleRange`]: whether a vector's direction
//! lies in them, without its angle).

use std::f64::consts::{PI, TAU};

/// Angles this far outside a limit count as on it (boundary roots are exact to ~1e-12).
pub const LIMIT_TOLERANCE_RAD: f64 = 1e-9;

/// An angle carried as its unit vector `(cos φ, sin φ)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Turn {
    /// cos φ.
    pub c: f64,
    /// sin φ.
    pub s: f64,
}

impl Turn {
    /// The angle 0: `(1, 0)`.
    pub const ZERO: Turn = Turn { c: 1.0, s: 0.0 };

    /// The turn of the angle `phi`, radians.
    #[must_use]
    pub fn from_angle(phi: f64) -> Turn {
        let (s, c) = phi.sin_cos();
        Turn { c, s }
    }

    /// The angle, in (−π, π].
    #[must_use]
    pub fn angle(self) -> f64 {
        self.s.atan2(self.c)
    }

    /// The unit vector of `(c, s)`, or [`Turn::ZERO`] when it has no direction.
    #[must_use]
    pub fn normalized(c: f64, s: f64) -> Turn {
        let r = (c * c + s * s).sqrt();
        if r > 1e-300 {
            let inv = 1.0 / r;
            Turn { c: c * inv, s: s * inv }
        } else {
            Turn::ZERO
        }
    }

    /// The cosine of the angle between: 1 when equal, −1 when opposite.
    #[must_use]
    pub fn closeness(self, o: Turn) -> f64 {
        self.c * o.c + self.s * o.s
    }

    /// The sum of the two angles.
    #[must_use]
    pub fn plus(self, o: Turn) -> Turn {
        Turn { c: self.c * o.c - self.s * o.s, s: self.s * o.c + self.c * o.s }
    }

    /// This angle less `o`'s.
    #[must_use]
    pub fn minus(self, o: Turn) -> Turn {
        Turn { c: self.c * o.c + self.s * o.s, s: self.s * o.c - self.c * o.s }
    }

    /// Turned by a small angle `eps` (radians).
    pub(super) fn nudged(self, eps: f64) -> Turn {
        Turn::normalized(self.c - self.s * eps, self.s + self.c * eps)
    }

    /// A number in [0, 4) increasing with the angle over [0, 2π) (the "diamond angle"): orders
    /// turns as their angles would.
    pub(super) fn pseudo_angle(self) -> f64 {
        let (x, y) = (self.c, self.s);
        if y >= 0.0 {
            if x >= 0.0 { y / (x + y) } else { 1.0 - x / (-x + y) }
        } else if x < 0.0 {
            2.0 - y / (-x - y)
        } else {
            3.0 + x / (x - y)
        }
    }
}

/// Shifts `theta` by whole turns into `[lo, hi]`, accepting [`LIMIT_TOLERANCE_RAD`] outside and
/// clamping that part; `None` when no turn of it fits.
#[must_use]
pub fn fit(theta: f64, lo: f64, hi: f64) -> Option<f64> {
    let t = into_turn_from(theta, lo); // lo <= t < lo + 2π (to rounding)
    if t <= hi + LIMIT_TOLERANCE_RAD {
        return Some(t.clamp(lo, hi));
    }
    let below = t - TAU;
    (below >= lo - LIMIT_TOLERANCE_RAD).then_some(below.max(lo))
}

/// The turn of `theta` nearest `[lo, hi]`, clamped into it.
#[must_use]
pub fn clamp_wrapped(theta: f64, lo: f64, hi: f64) -> f64 {
    if let Some(t) = fit(theta, lo, hi) {
        return t;
    }
    let t = into_turn_from(theta, lo); // hi < t < lo + 2π
    if t - hi <= lo + TAU - t { hi } else { lo }
}

/// `theta` shifted by whole turns into `[lo, lo + 2π)` (to rounding). Within one turn of the
/// range by a single addition or subtraction of 2π, so an angle already in it comes back
/// unchanged, to the bit.
fn into_turn_from(theta: f64, lo: f64) -> f64 {
    let hi = lo + TAU;
    if theta >= lo && theta < hi {
        theta
    } else if theta >= hi && theta - TAU < hi {
        theta - TAU
    } else if theta < lo && theta + TAU >= lo {
        theta + TAU
    } else {
        theta + ((lo - theta) / TAU).ceil() * TAU
    }
}

/// A servo's limits `[lo, hi]` as an arc of directions on the circle (widened by
/// [`LIMIT_TOLERANCE_RAD`] at both ends), to test whether a vector's direction lies within them
/// without computing its angle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AngleRange {
    /// The direction of the middle of the limits.
    mid: Turn,
    /// Cosine of half the range plus the tolerance.
    cos_half: f64,
    /// The limits span a whole turn: every direction is within them.
    full: bool,
}

impl AngleRange {
    #[must_use]
    pub fn new(lo: f64, hi: f64) -> AngleRange {
        let half = 0.5 * (hi - lo);
        AngleRange {
            mid: Turn::from_angle(0.5 * (lo + hi)),
            cos_half: (half + LIMIT_TOLERANCE_RAD).min(PI).cos(),
            full: hi - lo >= TAU,
        }
    }

    /// Whether the direction of `(x, y)`, a vector of length `r`, lies in the range.
    #[must_use]
    pub fn contains(&self, x: f64, y: f64, r: f64) -> bool {
        self.full || x * self.mid.c + y * self.mid.s >= self.cos_half * r
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::puppet::decompose::wrap;
    use crate::test_rng::XorShift;

    #[test]
    fn turns_order_and_combine_like_angles() {
        let mut last = -1.0;
        for i in 0..360 {
            let t = Turn::from_angle(f64::from(i).to_radians());
            let p = t.pseudo_angle();
            assert!(p > last && (0.0..4.0).contains(&p), "{i}°");
            last = p;
        }
        let (a, b) = (Turn::from_angle(2.5), Turn::from_angle(-2.9));
        assert!((a.plus(b).angle() - wrap(2.5 - 2.9)).abs() < 1e-12);
        assert!((a.minus(b).angle() - wrap(2.5 + 2.9)).abs() < 1e-12);
        assert!((Turn::from_angle(0.3).nudged(1e-6).angle() - (0.3 + 1e-6)).abs() < 1e-15);
        assert_eq!(Turn::normalized(0.0, 0.0), Turn::ZERO);
    }

    #[test]
    fn fit_shifts_by_whole_turns_and_tolerates_rounding() {
        assert_eq!(fit(0.5, 0.0, 1.0), Some(0.5));
        assert!((fit(0.5 - TAU, 0.0, 1.0).unwrap() - 0.5).abs() < 1e-12);
        assert!((fit(0.5 + 3.0 * TAU, 0.0, 1.0).unwrap() - 0.5).abs() < 1e-12);
        assert_eq!(fit(1.0 + 1e-10, 0.0, 1.0), Some(1.0));
        assert_eq!(fit(-1e-10, 0.0, 1.0), Some(0.0));
        assert_eq!(fit(1.5, 0.0, 1.0), None);
        // A range past ±180° (offset 0, limits 10°..350°): 200° is −160° wrapped.
        let t = fit(-160f64.to_radians(), 10f64.to_radians(), 350f64.to_radians()).unwrap();
        assert!((t - 200f64.to_radians()).abs() < 1e-12);
        let range = AngleRange::new(10f64.to_radians(), 350f64.to_radians());
        assert!(range.contains(-2.0, 0.0, 2.0) && !range.contains(1.0, 0.0, 1.0));
        assert_eq!(clamp_wrapped(1.2, 0.0, 1.0), 1.0);
        assert_eq!(clamp_wrapped(-0.2, 0.0, 1.0), 0.0);
        assert_eq!(clamp_wrapped(TAU - 0.2, 0.0, 1.0), 0.0);
    }

    #[test]
    fn a_range_holds_the_directions_of_the_angles_that_fit() {
        let mut s = XorShift::new(11);
        let (mut held, mut compared) = (0, 0);
        for _ in 0..200_000 {
            // Limits of every width and centre a servo may have, angles within 2π of zero.
            let lo = (s.unit() * 2.0 - 1.0) * 1.2 * PI;
            let hi = lo + s.unit() * 2.2 * PI;
            let theta = (s.unit() * 2.0 - 1.0) * TAU;
            // Away from the ends (where the two tests' roundings of the tolerance differ).
            let off_end = |limit: f64| wrap(theta - limit).abs() > 1e-6;
            if !off_end(lo) || !off_end(hi) {
                continue;
            }
            let range = AngleRange::new(lo, hi);
            let r = 0.5 + s.unit();
            let inside = range.contains(r * theta.cos(), r * theta.sin(), r);
            assert_eq!(inside, fit(theta, lo, hi).is_some(), "θ {theta} in [{lo}, {hi}]");
            compared += 1;
            held += usize::from(inside);
        }
        assert!(held > 50_000 && compared - held > 50_000, "{held} of {compared}");
    }
}
