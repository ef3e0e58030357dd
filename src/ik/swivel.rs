//! The swivel angle: its reference direction, and the per-limb trilinear table (Tolani et al.
//! 2000; the seed paper sets the swivel by trilinear interpolation of hand-set values at the
//! corners of a cube centred on the limb's root).
//!
//! A table holds the swivel at the 8 corners of an axis-aligned cube of edge `cube_m` centred on
//! the root joint, in the root's parent frame. Corner `4x + 2y + z` (x, y, z ∈ {0, 1}) is the one
//! on the +X side when x = 1 (the humanoid's left), the +Y side (up) when y = 1 and the +Z side
//! (front) when z = 1; corner 0 is right–down–back, corner 7 left–up–front. A target's cube
//! coordinates are clamped to [0, 1], and `(cos φ, sin φ)` is interpolated, not φ, so the wrap at
//! ±π does not corrupt the blend.

use glam::{DQuat, DVec3};

use super::limits::Turn;
use crate::skeleton::{Body, Limb};

/// Per-limb swivel tables (`[ik.l_arm]` … `[ik.r_leg]` in the puppet file).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkConfig {
    /// Indexed like [`Limb::ALL`].
    pub tables: [SwivelTable; 4],
}

impl IkConfig {
    /// The natural tables for a body.
    #[must_use]
    pub fn natural(body: &Body) -> IkConfig {
        IkConfig { tables: Limb::ALL.map(|l| SwivelTable::natural(l, body)) }
    }

    #[must_use]
    pub fn table(&self, limb: Limb) -> &SwivelTable {
        &self.tables[limb_index(limb)]
    }
}

pub(crate) fn limb_index(limb: Limb) -> usize {
    match limb {
        Limb::LArm => 0,
        Limb::RArm => 1,
        Limb::LLeg => 2,
        Limb::RLeg => 3,
    }
}

/// Natural cube edges for the default (1.75 m) body, metres: twice each limb's reach, so the
/// cube spans the workspace. Scaled with the body.
pub const NATURAL_ARM_CUBE_M: f64 = 1.2;
pub const NATURAL_LEG_CUBE_M: f64 = 1.7;

/// Swivel values at the corners of a cube centred on a limb's root.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwivelTable {
    /// Edge length, metres.
    pub cube_m: f64,
    /// Swivel at corner `4x + 2y + z`, radians.
    pub swivel_rad: [f64; 8],
}

impl SwivelTable {
    /// The natural table: elbows down and slightly out — 15° out from the reference on the
    /// cube's lower corners, 30° on its upper ones, as the elbow swings out more for a high reach
    /// — and knees forward, 5° out; on a cube scaled with the body.
    ///
    /// The reference itself is already natural (module docs of [`crate::ik`]): φ = 0 puts the
    /// elbow below the line for a horizontal reach, behind it for a hanging arm and in front of
    /// it for a raised one, and the knee in front of the line. "Out" is +φ for the left arm and
    /// −φ for the right one (v = ĝ × u points to the humanoid's left for a forward reach), and
    /// the other way round for the legs.
    #[must_use]
    pub fn natural(limb: Limb, body: &Body) -> SwivelTable {
        let left = matches!(limb, Limb::LArm | Limb::LLeg);
        let mut swivel_rad = [0.0; 8];
        let cube = if limb.is_arm() {
            let out = if left { 1.0 } else { -1.0 };
            for (i, phi) in swivel_rad.iter_mut().enumerate() {
                let high = i & 2 != 0;
                *phi = out * if high { 30f64 } else { 15f64 }.to_radians();
            }
            NATURAL_ARM_CUBE_M
        } else {
            let out = if left { -1.0 } else { 1.0 };
            swivel_rad = [out * 5f64.to_radians(); 8];
            NATURAL_LEG_CUBE_M
        };
        SwivelTable { cube_m: cube * body.scale(), swivel_rad }
    }

    /// The swivel for a target at `offset` from the root (root's parent frame), radians in
    /// (−π, π].
    #[must_use]
    pub fn swivel_at(&self, offset: DVec3) -> f64 {
        blend(&self.swivel_rad.map(Turn::from_angle), self.cube_m, offset).angle()
    }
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

/// [`blend`] precomputed for one table: the trilinear form as a polynomial in the cube
/// coordinates `(x, y, z) ∈ [0, 1]³`, `k₀ + kₓx + k_y y + k_z z + k_xy xy + k_xz xz + k_yz yz +
/// k_xyz xyz` for the cosine and the sine parts, and a table whose corners are all equal (the
/// natural legs') as that one turn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TableBlend {
    inv_cube_m: f64,
    uniform: Option<Turn>,
    /// Coefficients in the order 1, x, y, z, xy, xz, yz, xyz.
    c: [f64; 8],
    s: [f64; 8],
}

impl TableBlend {
    #[must_use]
    pub fn new(table: &SwivelTable) -> TableBlend {
        let corners = table.swivel_rad.map(Turn::from_angle);
        let poly = |f: [f64; 8]| {
            // f[4i + 2j + k] is the value at x = i, y = j, z = k.
            [
                f[0],
                f[4] - f[0],
                f[2] - f[0],
                f[1] - f[0],
                f[6] - f[4] - f[2] + f[0],
                f[5] - f[4] - f[1] + f[0],
                f[3] - f[2] - f[1] + f[0],
                f[7] - f[6] - f[5] - f[3] + f[4] + f[2] + f[1] - f[0],
            ]
        };
        let uniform = table.swivel_rad.iter().all(|&phi| phi == table.swivel_rad[0]).then_some(corners[0]);
        TableBlend {
            inv_cube_m: 1.0 / table.cube_m,
            uniform,
            c: poly(corners.map(|t| t.c)),
            s: poly(corners.map(|t| t.s)),
        }
    }

    /// The table's swivel at `offset` from the root, as [`blend`] gives it.
    #[must_use]
    pub fn at(&self, offset: DVec3) -> Turn {
        if let Some(t) = self.uniform {
            return t;
        }
        let t = (offset * self.inv_cube_m + DVec3::splat(0.5)).clamp(DVec3::ZERO, DVec3::ONE);
        let (xy, xz, yz) = (t.x * t.y, t.x * t.z, t.y * t.z);
        let xyz = xy * t.z;
        let eval = |k: &[f64; 8]| {
            k[0] + k[1] * t.x + k[2] * t.y + k[3] * t.z + k[4] * xy + k[5] * xz + k[6] * yz + k[7] * xyz
        };
        Turn::normalized(eval(&self.c), eval(&self.s))
    }
}

/// Offset of corner `i` from the cube's centre.
#[must_use]
pub fn corner_offset(i: usize, cube_m: f64) -> DVec3 {
    let side = |bit: usize| if i & bit != 0 { 0.5 } else { -0.5 };
    DVec3::new(side(4), side(2), side(1)) * cube_m
}

/// The pole `b` and the reference `u₀` at it (module docs of [`crate::ik`]).
#[must_use]
#[inline]
pub fn pole(limb: Limb) -> (DVec3, DVec3) {
    match limb {
        Limb::LArm | Limb::RArm => (DVec3::Z, DVec3::NEG_Y),
        Limb::LLeg | Limb::RLeg => (DVec3::NEG_Y, DVec3::Z),
    }
}

/// The swivel reference `(u, ĝ × u)` for the unit root→end direction `dir`: `u₀` carried by the
/// shortest rotation from the pole to `dir`.
#[must_use]
#[inline]
pub fn reference(limb: Limb, dir: DVec3) -> (DVec3, DVec3) {
    // One copy per pole (the arms', the legs'), so the pole's zeros fold away.
    match limb {
        Limb::LArm | Limb::RArm => reference_at(pole(Limb::LArm), dir),
        Limb::LLeg | Limb::RLeg => reference_at(pole(Limb::LLeg), dir),
    }
}

/// `b · ĝ` below which [`reference`] projects and normalises `u` again.
const FAR_POLE: f64 = -0.9;

/// [`reference`] about pole `b` with reference `u0` there.
#[inline(always)]
fn reference_at((b, u0): (DVec3, DVec3), dir: DVec3) -> (DVec3, DVec3) {
    // The shortest rotation from b to ĝ takes u₀ ⟂ b to u₀ − (ĝ·u₀)/(1 + b·ĝ)·(b + ĝ): a unit
    // vector ⟂ ĝ to rounding, which 1/(1 + b·ĝ) amplifies only near the far pole (by at most
    // ~20 ulp down to b·ĝ = −0.9), where it is projected and normalised again. Beyond −0.9
    // only: the test then rarely goes that way, so it is predicted (directions fall anywhere).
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

/// [`reference`]'s `u` for the unnormalised root→end vector `g` of length `dist` (direction
/// `dir`): the same vector, with its one division taken on `g` and `dist` rather than after
/// `dir` (it is on the solve's critical path).
#[must_use]
#[inline]
pub fn reference_u(limb: Limb, g: DVec3, dist: f64, dir: DVec3) -> DVec3 {
    match limb {
        Limb::LArm | Limb::RArm => reference_u_at(pole(Limb::LArm), g, dist, dir),
        Limb::LLeg | Limb::RLeg => reference_u_at(pole(Limb::LLeg), g, dist, dir),
    }
}

/// [`reference_u`] about pole `b` with reference `u0` there.
#[inline(always)]
fn reference_u_at((b, u0): (DVec3, DVec3), g: DVec3, dist: f64, dir: DVec3) -> DVec3 {
    // u₀ − (ĝ·u₀)/(1 + b·ĝ)·(b + ĝ) with ĝ = g/|g|, multiplied out.
    let along = dist + b.dot(g);
    if along > (1.0 + FAR_POLE) * dist {
        u0 - (g.dot(u0) / (dist * along)) * (b * dist + g)
    } else {
        reference_at((b, u0), dir).0
    }
}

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
            let got = table.swivel_at(corner_offset(i, 1.0));
            assert!((got - table.swivel_rad[i]).abs() < 1e-12, "corner {i}");
            // Outside the cube, clamped to the nearest corner.
            let got = table.swivel_at(corner_offset(i, 3.0));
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
        assert!((wrap.swivel_at(DVec3::ZERO).abs() - PI).abs() < 1e-12);
    }

    #[test]
    fn the_precomputed_blend_is_the_blend() {
        let mut tables = vec![SwivelTable { cube_m: 0.7, swivel_rad: [0.4; 8] }];
        let mut table = SwivelTable { cube_m: 1.3, swivel_rad: [0.0; 8] };
        for (i, v) in table.swivel_rad.iter_mut().enumerate() {
            *v = -3.0 + 0.77 * i as f64;
        }
        tables.push(table);
        let body = Body::builtin();
        tables.extend(Limb::ALL.map(|l| SwivelTable::natural(l, &body)));
        let mut rng = crate::test_rng::XorShift::new(11);
        let mut next = || rng.range(-1.0, 1.0);
        for table in &tables {
            let fast = TableBlend::new(table);
            let corners = table.swivel_rad.map(Turn::from_angle);
            for _ in 0..2_000 {
                // Inside the cube and beyond it (clamped).
                let offset = DVec3::new(next(), next(), next()) * table.cube_m;
                let (a, b) = (fast.at(offset), blend(&corners, table.cube_m, offset));
                assert!((a.c - b.c).abs() < 1e-12 && (a.s - b.s).abs() < 1e-12, "{a:?} vs {b:?}");
            }
        }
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
        for dir in [DVec3::new(0.3, -0.8, 0.52), DVec3::new(-0.9, 0.1, -0.42), DVec3::NEG_Z, DVec3::Y] {
            for limb in Limb::ALL {
                let dir = dir.normalize();
                let (u, _) = reference(limb, dir);
                let g = dir * 0.37;
                assert!((reference_u(limb, g, 0.37, dir) - u).length() < 1e-15, "{limb} {dir}");
            }
        }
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
                let g = dir * 0.37;
                assert!((reference_u(limb, g, 0.37, dir) - u).length() < 1e-14, "{limb} {dir}");
            }
        }
    }

    #[test]
    fn natural_tables_scale_with_the_body_and_mirror_left_to_right() {
        let body = Body::builtin();
        let l = SwivelTable::natural(Limb::LArm, &body);
        let r = SwivelTable::natural(Limb::RArm, &body);
        assert_eq!(l.cube_m, NATURAL_ARM_CUBE_M);
        assert_eq!(SwivelTable::natural(Limb::LLeg, &body).cube_m, NATURAL_LEG_CUBE_M);
        // Mirroring x flips the right-hand rule: corner 4x+2y+z of the left arm is corner
        // 4(1−x)+2y+z of the right one, with the opposite sign.
        for i in 0..8 {
            let mirrored = i ^ 4;
            assert!(
                (l.swivel_rad[i] + r.swivel_rad[mirrored]).abs() < 1e-12,
                "corner {i}: {} vs {}",
                l.swivel_rad[i],
                r.swivel_rad[mirrored]
            );
        }
    }
}
