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
    let (u, v, (c, s, base)) = fold(ax, ay);
    let t = (v * c - u * s) / (u * c + v * s);
    unfold(base + atan_small(t), ax, ay, x, y)
}

/// The first octant's `(u, v)`, 0 ≤ v ≤ u, of `(|x|, |y|)`, and the sector k whose rotation by
/// −kπ/8 leaves an angle within ±π/16: `(cos kπ/8, sin kπ/8, kπ/8)`. Branch-free: the octant and
/// the sector are data, not control flow, since the IK's angles fall anywhere and a mispredicted
/// branch costs as much as the polynomial.
#[inline(always)]
fn fold(ax: f64, ay: f64) -> (f64, f64, (f64, f64, f64)) {
    // A comparison, not f64::max/min: no NaN reaches here, and their NaN rules cost a
    // dozen instructions.
    let (u, v) = if ax > ay { (ax, ay) } else { (ay, ax) };
    let k = usize::from(v > TAN_PI_16 * u) + usize::from(v > TAN_3PI_16 * u);
    (u, v, SECTORS[k])
}

/// Undoes [`fold`] for the first-octant angle `a` of `(x, y)`: a → π/2 − a past the diagonal,
/// π − a for x < 0, the sign of y.
#[inline(always)]
fn unfold(a: f64, ax: f64, ay: f64, x: f64, y: f64) -> f64 {
    let a = if ay > ax { FRAC_PI_2 - a } else { a };
    // π − a for x < 0 as −a + π, a + 0 otherwise (the sign of a zero is y's below), from x's
    // sign bit: a branch here would be taken at random.
    let negative = ((x.to_bits() as i64) >> 63) as u64;
    let a = f64::from_bits(a.to_bits() ^ (negative & SIGN)) + f64::from_bits(PI.to_bits() & negative);
    a.copysign(y)
}

const SIGN: u64 = 1 << 63;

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
    odd_series(t, &ATAN_TAYLOR)
}

/// `x·(c₀ + c₁x² + c₂x⁴ + …)` for 10 or 12 coefficients, by Estrin's scheme in x⁴ (it keeps the
/// dependency chain short). [`sse2`]'s copy for `atan` does the same operations in this order.
#[inline(always)]
fn odd_series<const N: usize>(x: f64, c: &[f64; N]) -> f64 {
    const { assert!(N == 10 || N == 12) };
    let z = x * x;
    let z2 = z * z;
    let p = |k: usize| c[k] + c[k + 1] * z;
    let z4 = z2 * z2;
    let q0 = p(0) + p(2) * z2;
    let q1 = p(4) + p(6) * z2;
    let q2 = if N == 12 { p(8) + p(10) * z2 } else { p(8) };
    let z8 = z4 * z4;
    x * (q0 + q1 * z4 + q2 * z8)
}

/// The angle of the unit vector `(c, s)` (to rounding), in [−π, π], without a division: folded
/// and rotated back by a multiple of π/8 as in [`atan2`], the rest is `asin` of the rotated
/// sine (|x| ≤ sin(π/16) ≈ 0.195), from its Taylor series (below 1e-17 after twelve terms). For
/// the middle angle, whose cosine and sine come straight from the law of cosines.
#[must_use]
#[inline]
pub fn angle_of_unit(c: f64, s: f64) -> f64 {
    let (ax, ay) = (c.abs(), s.abs());
    let (u, v, (ck, sk, base)) = fold(ax, ay);
    unfold(base + odd_series(v * ck - u * sk, &ASIN_TAYLOR), ax, ay, c, s)
}

/// (2k)! / (4ᵏ (k!)² (2k + 1)): the Taylor coefficients of `asin` (for |x| ≤ sin(π/16)).
const ASIN_TAYLOR: [f64; 12] = [
    1.0,
    1.0 / 6.0,
    3.0 / 40.0,
    15.0 / 336.0,
    105.0 / 3456.0,
    945.0 / 42240.0,
    10395.0 / 599040.0,
    135135.0 / 9676800.0,
    2027025.0 / 175472640.0,
    34459425.0 / 3530096640.0,
    654729075.0 / 78033715200.0,
    13749310575.0 / 1880240947200.0,
];

/// `[atan2(y[0], x[0]), atan2(y[1], x[1])]`, bit for bit, for about the price of one: the same
/// operations in the two lanes of an SSE2 register (part of every x86-64 CPU). The solves take
/// their angles in pairs. A pair with a zero, tiny, huge or non-finite lane takes two scalar
/// calls; other targets always do.
#[must_use]
#[inline]
pub fn atan2x2(y: [f64; 2], x: [f64; 2]) -> [f64; 2] {
    #[cfg(target_arch = "x86_64")]
    {
        // SAFETY: SSE2 is in the x86-64 baseline, so the intrinsics are always available; the
        // loads and the store go through two-element arrays.
        unsafe { sse2::atan2x2(y, x) }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        [atan2(y[0], x[0]), atan2(y[1], x[1])]
    }
}

/// `[angle_of_unit(c[0], s[0]), angle_of_unit(c[1], s[1])]`, bit for bit, two lanes at once as
/// in [`atan2x2`]: the angles of two unit vectors.
#[must_use]
#[inline]
pub fn angle_of_unit_x2(c: [f64; 2], s: [f64; 2]) -> [f64; 2] {
    #[cfg(target_arch = "x86_64")]
    {
        // SAFETY: as in atan2x2.
        unsafe { sse2::angle_of_unit_x2(c, s) }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        [angle_of_unit(c[0], s[0]), angle_of_unit(c[1], s[1])]
    }
}

#[cfg(target_arch = "x86_64")]
mod sse2 {
    //! [`super::atan2`] written out in SSE2, lane for lane the same operations in the same order
    //! (the scalar version's branches become selects), so the results are the same bits.

    use std::arch::x86_64::{
        __m128d, _mm_add_pd, _mm_and_pd, _mm_andnot_pd, _mm_castpd_si128, _mm_castsi128_pd, _mm_cmpgt_pd,
        _mm_cmplt_pd, _mm_div_pd, _mm_loadu_pd, _mm_max_pd, _mm_min_pd, _mm_movemask_pd, _mm_mul_pd,
        _mm_or_pd, _mm_set1_pd, _mm_shuffle_epi32, _mm_srai_epi32, _mm_storeu_pd, _mm_sub_pd,
    };

    use super::{
        ASIN_TAYLOR, ATAN_TAYLOR, COS_PI_8, FRAC_1_SQRT_2, FRAC_PI_2, FRAC_PI_4, FRAC_PI_8, PI, SIN_PI_8,
        TAN_3PI_16, TAN_PI_16, atan2,
    };

    #[inline]
    fn splat(x: f64) -> __m128d {
        // SAFETY: SSE2 is in the x86-64 baseline.
        unsafe { _mm_set1_pd(x) }
    }

    /// `|v|` per lane: the sign bit cleared.
    #[inline]
    unsafe fn abs(v: __m128d) -> __m128d {
        unsafe { _mm_andnot_pd(splat(-0.0), v) }
    }

    /// `m ? a : b` per lane, `m` all ones or all zeros.
    #[inline]
    unsafe fn select(m: __m128d, a: __m128d, b: __m128d) -> __m128d {
        unsafe { _mm_or_pd(_mm_and_pd(m, a), _mm_andnot_pd(m, b)) }
    }

    #[inline]
    pub(super) unsafe fn atan2x2(y: [f64; 2], x: [f64; 2]) -> [f64; 2] {
        unsafe {
            let (yv, xv) = (_mm_loadu_pd(y.as_ptr()), _mm_loadu_pd(x.as_ptr()));
            let (ax, ay) = (abs(xv), abs(yv));
            let sum = _mm_add_pd(ax, ay);
            let normal = _mm_and_pd(_mm_cmpgt_pd(sum, splat(1e-300)), _mm_cmplt_pd(sum, splat(1e300)));
            if _mm_movemask_pd(normal) != 0b11 {
                return [atan2(y[0], x[0]), atan2(y[1], x[1])];
            }
            let (u, v, (c, s, base)) = fold(ax, ay);
            let num = _mm_sub_pd(_mm_mul_pd(v, c), _mm_mul_pd(u, s));
            let den = _mm_add_pd(_mm_mul_pd(u, c), _mm_mul_pd(v, s));
            let t = _mm_div_pd(num, den);
            let a = _mm_add_pd(base, odd_series(t, &ATAN_TAYLOR));
            store(unfold(a, ax, ay, xv, yv))
        }
    }

    /// [`super::angle_of_unit`] per lane.
    #[inline]
    pub(super) unsafe fn angle_of_unit_x2(c: [f64; 2], s: [f64; 2]) -> [f64; 2] {
        unsafe {
            let (cv, sv) = (_mm_loadu_pd(c.as_ptr()), _mm_loadu_pd(s.as_ptr()));
            let (ax, ay) = (abs(cv), abs(sv));
            let (u, v, (ck, sk, base)) = fold(ax, ay);
            let x = _mm_sub_pd(_mm_mul_pd(v, ck), _mm_mul_pd(u, sk));
            store(unfold(_mm_add_pd(base, odd_series(x, &ASIN_TAYLOR)), ax, ay, cv, sv))
        }
    }

    /// [`super::fold`] per lane: `(u, v)` and the sector's `(cos kπ/8, sin kπ/8, kπ/8)`.
    #[inline]
    unsafe fn fold(ax: __m128d, ay: __m128d) -> (__m128d, __m128d, (__m128d, __m128d, __m128d)) {
        unsafe {
            let (u, v) = (_mm_max_pd(ax, ay), _mm_min_pd(ax, ay));
            // Sector 1 when v > tan(π/16)·u, 2 when v > tan(3π/16)·u (which implies 1: u > 0).
            let m1 = _mm_cmpgt_pd(v, _mm_mul_pd(splat(TAN_PI_16), u));
            let m2 = _mm_cmpgt_pd(v, _mm_mul_pd(splat(TAN_3PI_16), u));
            let sector = |k0: f64, k1: f64, k2: f64| select(m2, splat(k2), select(m1, splat(k1), splat(k0)));
            (
                u,
                v,
                (
                    sector(1.0, COS_PI_8, FRAC_1_SQRT_2),
                    sector(0.0, SIN_PI_8, FRAC_1_SQRT_2),
                    sector(0.0, FRAC_PI_8, FRAC_PI_4),
                ),
            )
        }
    }

    /// [`super::unfold`] per lane, for the first-octant angle `a` of `(x, y)`.
    #[inline]
    unsafe fn unfold(a: __m128d, ax: __m128d, ay: __m128d, xv: __m128d, yv: __m128d) -> __m128d {
        unsafe {
            let a = select(_mm_cmpgt_pd(ay, ax), _mm_sub_pd(splat(FRAC_PI_2), a), a);
            // x's sign bit across its lane (`is_sign_negative`, which sees −0).
            let neg = _mm_castsi128_pd(_mm_shuffle_epi32::<0b11_11_01_01>(_mm_srai_epi32::<31>(
                _mm_castpd_si128(xv),
            )));
            let a = select(neg, _mm_sub_pd(splat(PI), a), a);
            // copysign(a, y), a ≥ 0.
            _mm_or_pd(a, _mm_and_pd(splat(-0.0), yv))
        }
    }

    #[inline]
    unsafe fn store(a: __m128d) -> [f64; 2] {
        let mut out = [0.0; 2];
        // SAFETY: a two-element array.
        unsafe { _mm_storeu_pd(out.as_mut_ptr(), a) };
        out
    }

    /// [`super::odd_series`] per lane, the same operations in the same order.
    #[inline]
    unsafe fn odd_series<const N: usize>(x: __m128d, c: &[f64; N]) -> __m128d {
        unsafe {
            let z = _mm_mul_pd(x, x);
            let z2 = _mm_mul_pd(z, z);
            let p = |k: usize| _mm_add_pd(splat(c[k]), _mm_mul_pd(splat(c[k + 1]), z));
            let z4 = _mm_mul_pd(z2, z2);
            let q0 = _mm_add_pd(p(0), _mm_mul_pd(p(2), z2));
            let q1 = _mm_add_pd(p(4), _mm_mul_pd(p(6), z2));
            let q2 = if N == 12 { _mm_add_pd(p(8), _mm_mul_pd(p(10), z2)) } else { p(8) };
            let z8 = _mm_mul_pd(z4, z4);
            _mm_mul_pd(x, _mm_add_pd(_mm_add_pd(q0, _mm_mul_pd(q1, z4)), _mm_mul_pd(q2, z8)))
        }
    }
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

    #[test]
    fn pairs_are_the_scalar_results_bit_for_bit() {
        let mut rng = XorShift::new(0x0ddb_a11a);
        let specials =
            [0.0, -0.0, 1e-310, -1e-310, 1e305, f64::INFINITY, f64::NEG_INFINITY, f64::NAN, 1.0, -1.0];
        let value = |rng: &mut XorShift| -> f64 {
            match rng.below(8) {
                0 => specials[rng.below(specials.len())],
                _ => (rng.unit() * 2.0 - 1.0) * 10f64.powf(rng.unit() * 12.0 - 6.0),
            }
        };
        let same = |a: f64, b: f64| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan());
        for _ in 0..500_000 {
            let y = [value(&mut rng), value(&mut rng)];
            let x = [value(&mut rng), value(&mut rng)];
            let pair = atan2x2(y, x);
            for k in 0..2 {
                let one = atan2(y[k], x[k]);
                assert!(same(pair[k], one), "atan2({}, {}): pair {} vs {}", y[k], x[k], pair[k], one);
            }
        }
    }

    #[test]
    fn unit_pairs_are_the_scalar_results_bit_for_bit() {
        let mut rng = XorShift::new(0x5eed_0fa1);
        // Unit vectors all round, on the axes and the octant seams, and off unit by rounding.
        let unit = |rng: &mut XorShift| -> [f64; 2] {
            let phi = match rng.below(4) {
                0 => rng.below(16) as f64 * FRAC_PI_8 / 2.0 - PI,
                _ => (rng.unit() * 2.0 - 1.0) * PI,
            };
            let r = 1.0 + (rng.unit() - 0.5) * 1e-15;
            [r * phi.cos(), r * phi.sin()]
        };
        for _ in 0..500_000 {
            let (a, b) = (unit(&mut rng), unit(&mut rng));
            let pair = angle_of_unit_x2([a[0], b[0]], [a[1], b[1]]);
            for (k, [c, s]) in [a, b].into_iter().enumerate() {
                let one = angle_of_unit(c, s);
                assert_eq!(
                    pair[k].to_bits(),
                    one.to_bits(),
                    "angle of ({c}, {s}): pair {} vs {one}",
                    pair[k]
                );
            }
        }
    }

    #[test]
    fn angles_of_unit_vectors_agree_with_the_library() {
        let mut rng = XorShift::new(0x5eed_0f04_17ab);
        let (mut worst, mut worst_abs): (f64, f64) = (0.0, 0.0);
        for i in 0..1_000_000 {
            let phi = if i % 5 == 0 {
                // Near the octant seams and the axes.
                (rng.unit() * 32.0).floor() * FRAC_PI_8 / 2.0 - PI + (rng.unit() - 0.5) * 1e-9
            } else {
                (rng.unit() * 2.0 - 1.0) * PI
            };
            // Cosine and sine as the law of cosines gives them: c, then s = √(1 − c²).
            let c = phi.cos();
            let s = (1.0 - c * c).max(0.0).sqrt().copysign(phi.sin());
            let std = s.atan2(c);
            let d = (angle_of_unit(c, s) - std).abs();
            worst = worst.max(d / (std.abs() * f64::EPSILON).max(f64::MIN_POSITIVE));
            worst_abs = worst_abs.max(d);
        }
        assert!(worst <= 4.0, "worst difference {worst} ulp");
        assert!(worst_abs <= 4.5e-16, "worst difference {worst_abs:e} rad");
        assert_eq!(angle_of_unit(1.0, 0.0), 0.0);
        assert_eq!(angle_of_unit(-1.0, 0.0), PI);
        assert_eq!(angle_of_unit(0.0, 1.0), FRAC_PI_2);
        assert_eq!(angle_of_unit(0.0, -1.0), -FRAC_PI_2);
    }
}
