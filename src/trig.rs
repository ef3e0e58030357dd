//! `atan2` for the IK hot path.
//!
//! Every solve turns rotation-matrix entries into four or five servo angles, and glibc's
//! correctly rounded `atan2` (and the fdlibm one of the `libm` crate, with its two divisions)
//! was a quarter of a solve. This one needs a single division: the vector is folded into the
//! first octant, rotated back by the nearest multiple of π/8 so the remaining angle is within
//! ±π/16, and `atan` of the ratio is summed from its Taylor series, which at |t| ≤ tan(π/16)
//! ≈ 0.199 is below 1e-16 after ten terms. Error against the correctly rounded value: at most
//! 4 units in the last place and 4.5e-16 rad (tested below). Zeros, infinities and NaN go to `f64::atan2`.

use std::f64::consts::{FRAC_1_SQRT_2, FRAC_PI_2, FRAC_PI_4, FRAC_PI_8, PI};

/// tan(π/16) and tan(3π/16): where the nearest multiple of π/8 changes.
const TAN_PI_16: f64 = 0.198_912_367_379_658_02;
const TAN_3PI_16: f64 = 0.668_178_637_919_298_9;
/// cos and sin of π/8.
const COS_PI_8: f64 = 0.923_879_532_511_286_7;
const SIN_PI_8: f64 = 0.382_683_432_365_089_8;

/// The angle of `(x, y)`, in [−π, π], like `y.atan2(x)`.
#[must_use]
#[inline]
pub fn atan2(y: f64, x: f64) -> f64 {
    let (ax, ay) = (x.abs(), y.abs());
    // Both zero, tiny, huge, infinite or NaN (which fails both comparisons): the library's IEEE
    // semantics.
    let sum = ax + ay;
    if !(sum > 1e-300 && sum < 1e300) {
        return y.atan2(x);
    }
    // Branch-free: the octant and the sector are data, not control flow, since the IK's angles
    // fall anywhere and a mispredicted branch costs as much as the polynomial.
    // First octant: 0 ≤ v ≤ u.
    let (u, v) = (ax.max(ay), ax.min(ay));
    // Rotate back by kπ/8, k the nearest: the rest is within ±π/16.
    let k = usize::from(v > TAN_PI_16 * u) + usize::from(v > TAN_3PI_16 * u);
    let (c, s, base) = SECTORS[k];
    let t = (v * c - u * s) / (u * c + v * s);
    let a = base + atan_small(t);
    // Undo the fold: a → π/2 − a past the diagonal, π − a for x < 0, the sign of y.
    let a = if ay > ax { FRAC_PI_2 - a } else { a };
    let a = if x.is_sign_negative() { PI - a } else { a };
    a.copysign(y)
}

/// Per sector k: cos kπ/8, sin kπ/8, kπ/8.
const SECTORS: [(f64, f64, f64); 3] =
    [(1.0, 0.0, 0.0), (COS_PI_8, SIN_PI_8, FRAC_PI_8), (FRAC_1_SQRT_2, FRAC_1_SQRT_2, FRAC_PI_4)];

/// (−1)ᵏ / (2k + 1).
const ATAN_TAYLOR: [f64; 10] = [
    1.0,
    -1.0 / 3.0,
    1.0 / 5.0,
    -1.0 / 7.0,
    1.0 / 9.0,
    -1.0 / 11.0,
    1.0 / 13.0,
    -1.0 / 15.0,
    1.0 / 17.0,
    -1.0 / 19.0,
];

/// `atan(t)` for |t| ≤ tan(π/16): t − t³/3 + t⁵/5 − … to t¹⁹ (the next term is < 1e-16·t).
#[inline]
fn atan_small(t: f64) -> f64 {
    let z = t * t;
    // Estrin's scheme in z² keeps the dependency chain short.
    let z2 = z * z;
    let c = |k: usize| ATAN_TAYLOR[k];
    let p01 = c(0) + c(1) * z;
    let p23 = c(2) + c(3) * z;
    let p45 = c(4) + c(5) * z;
    let p67 = c(6) + c(7) * z;
    let p89 = c(8) + c(9) * z;
    let z4 = z2 * z2;
    let q0 = p01 + p23 * z2;
    let q1 = p45 + p67 * z2;
    let z8 = z4 * z4;
    t * (q0 + q1 * z4 + p89 * z8)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_rng::XorShift;

    #[test]
    fn agrees_with_the_library_everywhere() {
        let mut rng = XorShift::new(0x1234_5678_9abc_def0);
        let mut next = || rng.unit();
        let (mut worst, mut worst_abs): (f64, f64) = (0.0, 0.0);
        for i in 0..2_000_000 {
            // Directions all round, magnitudes over many decades, and near the octant seams.
            let phi = (next() * 2.0 - 1.0) * PI;
            let r = 10f64.powf(next() * 40.0 - 20.0);
            let (mut x, mut y) = (r * phi.cos(), r * phi.sin());
            if i % 7 == 0 {
                let seam = (next() * 16.0).floor() * FRAC_PI_8 / 2.0 + (next() - 0.5) * 1e-12;
                (x, y) = (r * seam.cos(), r * seam.sin());
            }
            let std = y.atan2(x);
            // In units of the last place of the library's value.
            let d = (atan2(y, x) - std).abs();
            worst = worst.max(d / (std.abs() * f64::EPSILON).max(f64::MIN_POSITIVE));
            worst_abs = worst_abs.max(d);
        }
        assert!(worst <= 4.0, "worst difference {worst} ulp");
        assert!(worst_abs <= 4.5e-16, "worst difference {worst_abs:e} rad");
    }

    #[test]
    fn special_values_follow_ieee() {
        for (y, x) in [
            (0.0, 1.0),
            (-0.0, 1.0),
            (0.0, -1.0),
            (-0.0, -1.0),
            (0.0, 0.0),
            (-0.0, -0.0),
            (1.0, 0.0),
            (-1.0, -0.0),
            (f64::INFINITY, 1.0),
            (1.0, f64::NEG_INFINITY),
            (f64::INFINITY, f64::INFINITY),
            (1e-310, 1.0),
            (1.0, 1e-310),
            (1e305, 1e305),
        ] {
            let (ours, std) = (atan2(y, x), y.atan2(x));
            assert!(ours == std || (ours - std).abs() < 4e-16, "atan2({y}, {x}): {ours} vs {std}");
            assert_eq!(ours.is_sign_negative(), std.is_sign_negative(), "atan2({y}, {x}) sign");
        }
        assert!(atan2(f64::NAN, 1.0).is_nan() && atan2(1.0, f64::NAN).is_nan());
    }

    #[test]
    fn exact_at_the_axes_and_diagonals() {
        assert_eq!(atan2(0.0, 2.0), 0.0);
        assert_eq!(atan2(2.0, 0.0), FRAC_PI_2);
        assert_eq!(atan2(0.0, -2.0), PI);
        assert!((atan2(3.0, 3.0) - FRAC_PI_4).abs() <= f64::EPSILON);
        assert!((atan2(-3.0, -3.0) + 3.0 * FRAC_PI_4).abs() <= 2.0 * f64::EPSILON);
    }
}
