//! A limb's swivel table: the swivel angle at the 8 corners of an axis-aligned cube of edge
//! `cube_m` centred on the limb's root joint, in the root's parent frame (Tolani et al. 2000; the
//! seed paper sets the swivel by trilinear interpolation of hand-set corner values). Corner
//! `4x + 2y + z` (x, y, z ∈ {0, 1}) is the one on the +X side when x = 1 (the humanoid's left),
//! the +Y side (up) when y = 1 and the +Z side (front) when z = 1; corner 0 is right–down–back,
//! corner 7 left–up–front. The IK blends them.

use crate::skeleton::{Body, Limb};

/// Per-limb swivel tables (`[ik.l_arm]` … `[ik.r_leg]` in the puppet file).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwivelTables([SwivelTable; 4]);

impl SwivelTables {
    /// The natural tables for a body.
    #[must_use]
    pub fn natural(body: &Body) -> SwivelTables {
        SwivelTables(Limb::ALL.map(|l| SwivelTable::natural(l, body)))
    }

    /// The table of one limb.
    #[must_use]
    pub fn table(&self, limb: Limb) -> &SwivelTable {
        &self.0[limb.index()]
    }

    /// The table of one limb, to edit.
    pub fn table_mut(&mut self, limb: Limb) -> &mut SwivelTable {
        &mut self.0[limb.index()]
    }
}

/// Natural cube edges for the default (1.75 m) body, metres: twice each limb's reach, so the
/// cube spans the workspace. Scaled with the body.
pub const NATURAL_ARM_CUBE_M: f64 = 1.2;
/// The legs' natural cube edge, metres (see [`NATURAL_ARM_CUBE_M`]).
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
    /// The reference itself is already natural (the swivel convention of the IK): φ = 0 puts the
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
}

#[cfg(test)]
mod tests {
    use super::*;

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
