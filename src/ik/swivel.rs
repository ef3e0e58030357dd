//! The swivel angle: its reference direction, and the per-limb trilinear table (Tolani et al.
//! 2000; the seed paper sets the swivel by trilinear interpolation of hand-set values at the
//! corners of a cube centred on the limb's root).
//!
//! A table ([`SwivelTable`], the puppet's) holds the swivel at the 8 corners of a cube around the
//! root joint. A target's cube coordinates are clamped to [0, 1], and `(cos φ, sin φ)` is
//! interpolated, not φ, so the wrap at ±π does not corrupt the blend.

use glam::{DQuat, DVec3};

use super::angle::Turn;
use crate::puppet::SwivelTable;
use crate::skeleton::Limb;

/// The table's swivel for a target at `offset` from the root (root's parent frame), radians in
/// (−π, π].
#[must_use]
pub fn table_swivel(table: &SwivelTable, offset: DVec3) -> f64 {
    blend(&table.swivel_rad.map(Turn::from_angle), table.cube_m, offset).angle()
}

/// The trilinear blend of corner values (as turns, corner `4x + 2y + z`) at `offset` from the
/// centre of a cube of edge `cube_m`: `(cos φ, sin φ)` interpolated, then normalised.
#[must_use]
pub fn blend(corners: &[Turn; 8], cube_m: f64, offset: DVec3) -> Turn {
    let t = (offset * (1.0 / cube_m) + DVec3::splat(0.5)).clamp(DVec3::ZERO, DVec3::ONE);
    let (mut c, mut s) = (0.0, 0.0);
    for (i, corner) in corners.iter().enumerate() {
        let w = |bit: usize, t: f64| if i & bit != 0 { t } else { 1.0 - t };
        let weight = w(4, t.x) * w(2, t.y) * w(1, t.z);
        c += weight * corner.c;
        s += weight * corner.s;
    }
    Turn::normalized(c, s)
}

/// Offset of corner `i` from the cube's centre.
#[must_use]
pub fn corner_offset(i: usize, cube_m: f64) -> DVec3 {
    let side = |bit: usize| if i & bit != 0 { 0.5 } else { -0.5 };
    DVec3::new(side(4), side(2), side(1)) * cube_m
}

/// The pole `b` and the reference `u₀` at it (module docs of [`crate::ik`]).
#[must_use]
pub fn pole(limb: Limb) -> (DVec3, DVec3) {
    match limb {
        Limb::LArm | Limb::RArm => (DVec3::Z, DVec3::NEG_Y),
        Limb::LLeg | Limb::RLeg => (DVec3::NEG_Y, DVec3::Z),
    }
}

/// The swivel reference `(u, ĝ × u)` for the unit root→end direction `dir`: `u₀` carried by the
/// shortest rotation from the pole to `dir`.
#[must_use]
pub fn reference(limb: Limb, dir: DVec3) -> (DVec3, DVec3) {
    let (b, u0) = pole(limb);
    // The shortest rotation from b to ĝ takes u₀ ⟂ b to u₀ − (ĝ·u₀)/(1 + b·ĝ)·(b + ĝ): a unit
    // vector ⟂ ĝ to rounding, which 1/(1 + b·ĝ) amplifies only near the far pole (by at most
    // ~20 ulp down to b·ĝ = −0.9). Past −0.9 it is projected and normalised again.
    let c = b.dot(dir);
    let u = if c > FAR_POLE {
        u0 - (dir.dot(u0) / (1.0 + c)) * (b + dir)
    } else {
        let u = if c > -1.0 + 1e-6 {
            u0 - (dir.dot(u0) / (1.0 + c)) * (b + dir)
        } else {
            DQuat::from_rotation_arc(b, dir) * u0
        };
        (u - u.dot(dir) * dir).normalize()
    };
    (u, dir.cross(u))
}

/// `b · ĝ` below which [`reference`] projects and normalises `u` again.
const FAR_POLE: f64 = -0.9;

/// The swivel that points the bend direction (perpendicular to `dir`, the unit root→end
/// direction in the root's parent frame) toward `prefer`: e.g. an elbow away from a hazard.
#[must_use]
pub fn swivel_toward(limb: Limb, dir: DVec3, prefer: DVec3) -> f64 {
    let (u, v) = reference(limb, dir);
    let p = prefer - prefer.dot(dir) * dir;
    p.dot(v).atan2(p.dot(u))
}

/// The bend direction for swivel `phi` about `dir`.
#[must_use]
pub fn bend_direction(limb: Limb, dir: DVec3, phi: f64) -> DVec3 {
    let (u, v) = reference(limb, dir);
    let (s, c) = phi.sin_cos();
    u * c + v * s
}

#[cfg(test)]
mod tests {
    use std::f64::consts::PI;

    use super::*;

    #[test]
    fn corners_follow_the_documented_order() {
        assert_eq!(corner_offset(0, 2.0), DVec3::new(-1.0, -1.0, -1.0));
        assert_eq!(corner_offset(7, 2.0), DVec3::new(1.0, 1.0, 1.0));
        assert_eq!(corner_offset(4, 2.0), DVec3::new(1.0, -1.0, -1.0));
        assert_eq!(corner_offset(2, 2.0), DVec3::new(-1.0, 1.0, -1.0));
        assert_eq!(corner_offset(1, 2.0), DVec3::new(-1.0, -1.0, 1.0));
    }

    #[test]
    fn interpolation_returns_corner_values_and_blends_across_the_wrap() {
        let mut table = SwivelTable { cube_m: 1.0, swivel_rad: [0.0; 8] };
        for (i, v) in table.swivel_rad.iter_mut().enumerate() {
            *v = -3.0 + 0.7 * i as f64;
        }
        for i in 0..8 {
            let got = table_swivel(&table, corner_offset(i, 1.0));
            assert!((got - table.swivel_rad[i]).abs() < 1e-12, "corner {i}");
            // Outside the cube, clamped to the nearest corner.
            let got = table_swivel(&table, corner_offset(i, 3.0));
            assert!((got - table.swivel_rad[i]).abs() < 1e-12, "beyond corner {i}");
        }
        // 170° and −170° blend to 180°, not to 0° (what averaging φ would give).
        let wrap = SwivelTable {
            cube_m: 1.0,
            swivel_rad: [
                170f64.to_radians(),
                -170f64.to_radians(),
                170f64.to_radians(),
                -170f64.to_radians(),
                170f64.to_radians(),
                -170f64.to_radians(),
                170f64.to_radians(),
                -170f64.to_radians(),
            ],
        };
        assert!((table_swivel(&wrap, DVec3::ZERO).abs() - PI).abs() < 1e-12);
    }

    #[test]
    fn reference_is_down_for_horizontal_arm_reach_and_forward_for_legs() {
        for dir in [DVec3::Z, DVec3::X, DVec3::NEG_X, DVec3::new(-0.6, 0.0, 0.8)] {
            let (u, v) = reference(Limb::LArm, dir);
            assert!((u - DVec3::NEG_Y).length() < 1e-12, "{dir}: u = {u}");
            assert!(v.dot(dir).abs() < 1e-12 && v.dot(u).abs() < 1e-12);
        }
        // Hanging arm: elbow behind; raised arm: elbow in front.
        assert!((reference(Limb::RArm, DVec3::NEG_Y).0 - DVec3::NEG_Z).length() < 1e-12);
        assert!((reference(Limb::RArm, DVec3::Y).0 - DVec3::Z).length() < 1e-12);
        let (u, _) = reference(Limb::RLeg, DVec3::NEG_Y);
        assert!((u - DVec3::Z).length() < 1e-12);
        // A leg stepping forward: knee reference tilts up, still perpendicular.
        let dir = DVec3::new(0.0, -0.8, 0.6);
        let (u, _) = reference(Limb::LLeg, dir);
        assert!(u.dot(dir).abs() < 1e-12 && u.y > 0.0 && u.z > 0.0, "{u}");
        // Round trip of the bend direction.
        let phi = swivel_toward(Limb::RArm, dir, DVec3::new(0.3, -1.0, 0.2));
        let bend = bend_direction(Limb::RArm, dir, phi);
        let want = DVec3::new(0.3, -1.0, 0.2);
        let want = (want - want.dot(dir) * dir).normalize();
        assert!((bend - want).length() < 1e-12);
    }

    #[test]
    fn reference_frames_are_orthonormal_all_round_the_sphere() {
        // Every direction, the far pole's neighbourhood included (b·ĝ down to −1, where the
        // reference is projected and normalised again only past −0.9).
        let mut rng = crate::test_rng::XorShift::new(3);
        for i in 0..200_000 {
            let z = if i % 4 == 0 { -1.0 + 0.2 * rng.unit() } else { 2.0 * rng.unit() - 1.0 };
            let a = 2.0 * PI * rng.unit();
            let r = (1.0 - z * z).max(0.0).sqrt();
            for limb in Limb::ALL {
                let (b, _) = pole(limb);
                // z along the limb's pole, the rest round it.
                let e = if b.x.abs() < 0.9 { DVec3::X } else { DVec3::Y };
                let (p, q) = (b.cross(e).normalize(), b.cross(b.cross(e)).normalize());
                let dir = (b * z + p * (r * a.cos()) + q * (r * a.sin())).normalize();
                let (u, x) = reference(limb, dir);
                assert!((u.length() - 1.0).abs() < 1e-14, "{limb} {dir}: |u| = {}", u.length());
                assert!(u.dot(dir).abs() < 1e-14 && (x.length() - 1.0).abs() < 1e-14, "{limb} {dir}");
            }
        }
    }
}
