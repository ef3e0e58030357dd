//! X3D/VRML97 `Transform` semantics shared by the model loaders, and the strict number syntax of
//! their float fields.
//!
//! A Transform maps a point `P` of its children to `P' = T·C·R·SR·S·SR⁻¹·C⁻¹·P` (ISO/IEC
//! 19775-1 §10.4.4, VRML97 §6.52): `T` and `C` translate by `translation` and `center`, `R` and
//! `SR` rotate by `rotation` and `scaleOrientation`, `S` scales by `scale`. HAnimHumanoid,
//! HAnimJoint and HAnimSite have the same five fields with the same meaning.

use glam::{DAffine3, DQuat, DVec3};

/// The five transform fields of a node, with the X3D defaults when absent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct TransformFields {
    pub translation: DVec3,
    pub rotation: DQuat,
    pub scale: DVec3,
    pub scale_orientation: DQuat,
    pub center: DVec3,
}

impl Default for TransformFields {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl TransformFields {
    /// `translation 0 0 0`, `rotation 0 0 1 0`, `scale 1 1 1`, `scaleOrientation 0 0 1 0`,
    /// `center 0 0 0`.
    pub const IDENTITY: Self = Self {
        translation: DVec3::ZERO,
        rotation: DQuat::IDENTITY,
        scale: DVec3::ONE,
        scale_orientation: DQuat::IDENTITY,
        center: DVec3::ZERO,
    };

    /// The matrix taking the node's children's coordinates to its parent's.
    #[must_use]
    pub fn matrix(&self) -> DAffine3 {
        let sr = DAffine3::from_quat(self.scale_orientation);
        DAffine3::from_translation(self.translation + self.center)
            * DAffine3::from_quat(self.rotation)
            * sr
            * DAffine3::from_scale(self.scale)
            * sr.inverse()
            * DAffine3::from_translation(-self.center)
    }

    /// A joint's centre in its parent's coordinates: `translation + center`. The joint's own
    /// rotation and scale turn about its centre, so they leave it where it is.
    #[must_use]
    pub fn joint_center(&self) -> DVec3 {
        self.translation + self.center
    }
}

/// An SFRotation `x y z angle` (axis need not be unit length) as a quaternion. A zero axis with
/// a zero angle is the identity; a zero axis with any other angle is meaningless and gives `None`.
#[must_use]
pub(super) fn rotation_from_axis_angle([x, y, z, angle]: [f64; 4]) -> Option<DQuat> {
    let axis = DVec3::new(x, y, z);
    // Divide by the largest component first so that squaring 1e200 cannot overflow.
    let largest = axis.abs().max_element();
    if largest == 0.0 {
        return (angle == 0.0).then_some(DQuat::IDENTITY);
    }
    Some(DQuat::from_axis_angle((axis / largest).normalize(), angle))
}

/// Parses one float in the syntax X3D and VRML97 share (ANSI C without hex):
/// `[+-]? (digits [. digits?] | . digits) ([eE] [+-]? digits)?`. Rust's own parser also takes
/// `inf`, `NaN` and `infinity`, which are not numbers here; out-of-range values are rejected too.
#[must_use]
pub(super) fn parse_float(token: &str) -> Option<f64> {
    let b = token.as_bytes();
    let mut i = 0;
    if matches!(b.first(), Some(b'+' | b'-')) {
        i += 1;
    }
    let int_digits = count_digits(&b[i..]);
    i += int_digits;
    let mut frac_digits = 0;
    if b.get(i) == Some(&b'.') {
        i += 1;
        frac_digits = count_digits(&b[i..]);
        i += frac_digits;
    }
    if int_digits + frac_digits == 0 {
        return None;
    }
    if matches!(b.get(i), Some(b'e' | b'E')) {
        i += 1;
        if matches!(b.get(i), Some(b'+' | b'-')) {
            i += 1;
        }
        let exp_digits = count_digits(&b[i..]);
        if exp_digits == 0 {
            return None;
        }
        i += exp_digits;
    }
    if i != b.len() {
        return None;
    }
    token.parse::<f64>().ok().filter(|v| v.is_finite())
}

fn count_digits(b: &[u8]) -> usize {
    b.iter().take_while(|c| c.is_ascii_digit()).count()
}

/// Helpers shared by the loaders' tests: expected-joint tables and a seeded fuzzer.
#[cfg(test)]
pub(super) mod test_support {
    use std::ops::Range;
    use std::panic::{AssertUnwindSafe, catch_unwind};

    use super::super::model::{ModelError, ModelFile};
    use crate::test_rng::XorShift;

    /// A joint as an independent computation gives it: name, parent name, world centre (m).
    pub type Expected = (&'static str, Option<&'static str>, [f64; 3]);

    /// A model whose segment geometry is faulty: the skeleton loaded, without meshes, and the
    /// fault kept, as `("Invalid", position, message)` like the loaders' error helpers.
    pub fn geometry_fault(
        parsed: Result<ModelFile, ModelError>,
    ) -> (&'static str, super::super::model::SourcePos, String) {
        let m = parsed.unwrap_or_else(|e| panic!("the skeleton should load: {e}"));
        assert!(!m.joints.is_empty() && m.segments.is_empty());
        let g = m.geometry_error.expect("a geometry fault");
        ("Invalid", g.pos, g.message)
    }

    /// The model has exactly these joints, in this (depth-first) order, with centres within 1e-9 m.
    pub fn assert_joints(model: &ModelFile, expected: &[Expected]) {
        let names: Vec<&str> = model.joints.iter().map(|j| j.name.as_str()).collect();
        let want: Vec<&str> = expected.iter().map(|e| e.0).collect();
        assert_eq!(names, want, "joint names in depth-first order");
        for (joint, &(name, parent, center)) in model.joints.iter().zip(expected) {
            let got_parent = joint.parent.map(|p| model.joints[p].name.as_str());
            assert_eq!(got_parent, parent, "parent of {name}");
            let diff = (joint.center - glam::DVec3::from(center)).abs().max_element();
            assert!(diff < 1e-9, "{name}: centre {} != {center:?} (off by {diff:e})", joint.center);
        }
    }

    /// Calls `parse` on every prefix of `text` that ends on a character boundary.
    pub fn every_prefix(text: &str, parse: impl Fn(&str) -> Result<ModelFile, ModelError>) {
        for end in (0..=text.len()).filter(|&e| text.is_char_boundary(e)) {
            let prefix = &text[..end];
            if catch_unwind(AssertUnwindSafe(|| drop(parse(prefix)))).is_err() {
                panic!("parser panicked on the first {end} bytes");
            }
        }
    }

    /// Applies `count` seeded random mutations (each 1–4 byte edits) to `text` and parses each
    /// result. Half the edits land in `hot` (byte ranges the loader reads), the rest anywhere.
    /// Returns how many of the mutants still loaded.
    pub fn mutations(
        text: &str,
        hot: &[Range<usize>],
        seed: u64,
        count: usize,
        parse: impl Fn(&str) -> Result<ModelFile, ModelError>,
    ) -> usize {
        const ALPHABET: &[u8] = b"0123456789 .,-+eE\"'<>/=#{}[]\\\nxDEFUSEIS&;!?:";
        let mut rng = XorShift::new(seed);
        let mut loaded = 0;
        for case in 0..count {
            let mut bytes = text.as_bytes().to_vec();
            for _ in 0..1 + rng.below(4) {
                let at = if !hot.is_empty() && rng.below(2) == 0 {
                    let r = &hot[rng.below(hot.len())];
                    r.start + rng.below((r.end - r.start).max(1))
                } else {
                    rng.below(bytes.len().max(1))
                }
                .min(bytes.len());
                match rng.below(5) {
                    0 if at < bytes.len() => drop(bytes.remove(at)),
                    1 => bytes.insert(at, ALPHABET[rng.below(ALPHABET.len())]),
                    2 if at < bytes.len() => bytes[at] = rng.next() as u8,
                    3 => {
                        let len = rng.below(64).min(bytes.len() - at);
                        let chunk = bytes[at..at + len].to_vec();
                        bytes.splice(at..at, chunk);
                    }
                    _ if at < bytes.len() => bytes[at] = ALPHABET[rng.below(ALPHABET.len())],
                    _ => {}
                }
            }
            let mutated = String::from_utf8_lossy(&bytes);
            match catch_unwind(AssertUnwindSafe(|| parse(&mutated))) {
                Ok(result) => loaded += usize::from(result.is_ok()),
                Err(_) => panic!("parser panicked on mutation {case} of seed {seed}"),
            }
        }
        loaded
    }

    /// The byte ranges of the lines of `text` that contain `needle`.
    pub fn lines_with(text: &str, needle: &str) -> Vec<Range<usize>> {
        let mut start = 0;
        let mut out = Vec::new();
        for line in text.split_inclusive('\n') {
            if line.contains(needle) {
                out.push(start..start + line.len());
            }
            start += line.len();
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use std::f64::consts::FRAC_PI_2;

    use super::*;

    fn assert_near(actual: DVec3, expected: DVec3) {
        let diff = (actual - expected).abs().max_element();
        assert!(diff < 1e-12, "{actual} != {expected} (off by {diff:e})");
    }

    fn rot(axis_angle: [f64; 4]) -> DQuat {
        rotation_from_axis_angle(axis_angle).unwrap()
    }

    /// World centre of a joint under a chain of ancestor transforms, as the loaders compute it.
    fn world_center(ancestors: &[TransformFields], joint: &TransformFields) -> DVec3 {
        let m = ancestors.iter().fold(DAffine3::IDENTITY, |m, t| m * t.matrix());
        m.transform_point3(joint.joint_center())
    }

    #[test]
    fn nested_translations_add() {
        // Parent: translation (1 0 0), center (0 1 0) → its centre is at (1 1 0). Its matrix is
        // T·C·C⁻¹ = translate(1 0 0), so a child with translation (0 0 2), center (0 0 1) sits at
        // (0 0 3) + (1 0 0).
        let parent = TransformFields {
            translation: DVec3::new(1.0, 0.0, 0.0),
            center: DVec3::new(0.0, 1.0, 0.0),
            ..TransformFields::IDENTITY
        };
        let child = TransformFields {
            translation: DVec3::new(0.0, 0.0, 2.0),
            center: DVec3::new(0.0, 0.0, 1.0),
            ..TransformFields::IDENTITY
        };
        assert_near(world_center(&[], &parent), DVec3::new(1.0, 1.0, 0.0));
        assert_near(world_center(&[parent], &child), DVec3::new(1.0, 0.0, 3.0));
    }

    #[test]
    fn parent_rotation_about_y_moves_child_centre() {
        // Parent centre (0 1 0), rotation 0 1 0 π/2. The child's centre (1 1 0) is (1 0 0) from
        // the parent centre; a quarter turn about +Y takes +X to −Z, so the child ends at (0 1 −1).
        let parent = TransformFields {
            center: DVec3::new(0.0, 1.0, 0.0),
            rotation: rot([0.0, 1.0, 0.0, FRAC_PI_2]),
            ..TransformFields::IDENTITY
        };
        let child = TransformFields { center: DVec3::new(1.0, 1.0, 0.0), ..TransformFields::IDENTITY };
        assert_near(world_center(&[parent], &child), DVec3::new(0.0, 1.0, -1.0));
        // The parent's own centre does not move with its own rotation.
        assert_near(world_center(&[], &parent), DVec3::new(0.0, 1.0, 0.0));
    }

    #[test]
    fn scale_about_centre() {
        // Scale 2 about centre (1 0 0): P ↦ C + 2(P − C).
        let t = TransformFields {
            center: DVec3::new(1.0, 0.0, 0.0),
            scale: DVec3::splat(2.0),
            ..TransformFields::IDENTITY
        };
        let m = t.matrix();
        assert_near(m.transform_point3(DVec3::new(2.0, 0.0, 0.0)), DVec3::new(3.0, 0.0, 0.0));
        assert_near(m.transform_point3(DVec3::new(0.0, 1.0, 0.0)), DVec3::new(-1.0, 2.0, 0.0));
        assert_near(m.transform_point3(DVec3::new(1.0, 0.0, 0.0)), DVec3::new(1.0, 0.0, 0.0));
    }

    #[test]
    fn scale_orientation_turns_the_scale_axes() {
        // scale (2 1 1) with scaleOrientation 0 0 1 π/2: SR⁻¹ takes +Y to +X, S doubles it, SR
        // takes it back to +Y; so the stretch is along Y and X is left alone.
        let t = TransformFields {
            scale: DVec3::new(2.0, 1.0, 1.0),
            scale_orientation: rot([0.0, 0.0, 1.0, FRAC_PI_2]),
            ..TransformFields::IDENTITY
        };
        let m = t.matrix();
        assert_near(m.transform_point3(DVec3::new(0.0, 1.0, 0.0)), DVec3::new(0.0, 2.0, 0.0));
        assert_near(m.transform_point3(DVec3::new(1.0, 0.0, 0.0)), DVec3::new(1.0, 0.0, 0.0));
        assert_near(m.transform_point3(DVec3::new(1.0, 1.0, 3.0)), DVec3::new(1.0, 2.0, 3.0));
    }

    #[test]
    fn all_fields_together() {
        // T (1 2 3), C (0 1 0), R = ½ turn about Z, S (2 2 2): P ↦ T + C + R·2(P − C).
        // P = (1 1 0): P − C = (1 0 0) → ×2 (2 0 0) → R (−2 0 0) → + (1 3 3) = (−1 3 3).
        let t = TransformFields {
            translation: DVec3::new(1.0, 2.0, 3.0),
            center: DVec3::new(0.0, 1.0, 0.0),
            rotation: rot([0.0, 0.0, 1.0, std::f64::consts::PI]),
            scale: DVec3::splat(2.0),
            scale_orientation: rot([1.0, 0.0, 0.0, 0.3]), // uniform scale: no effect
        };
        assert_near(t.matrix().transform_point3(DVec3::new(1.0, 1.0, 0.0)), DVec3::new(-1.0, 3.0, 3.0));
        assert_near(t.matrix().transform_point3(t.center), t.joint_center());
    }

    #[test]
    fn axis_angle_edge_cases() {
        assert_eq!(rotation_from_axis_angle([0.0, 0.0, 0.0, 0.0]), Some(DQuat::IDENTITY));
        assert_eq!(rotation_from_axis_angle([0.0, 0.0, 0.0, 1.0]), None);
        // The axis is normalised: (0 2 0) is +Y, and a huge axis does not overflow.
        let q = rot([0.0, 2.0, 0.0, FRAC_PI_2]);
        assert_near(q * DVec3::X, DVec3::new(0.0, 0.0, -1.0));
        let q = rot([0.0, 1e300, 0.0, FRAC_PI_2]);
        assert_near(q * DVec3::X, DVec3::new(0.0, 0.0, -1.0));
    }

    #[test]
    fn float_syntax() {
        for (text, value) in [
            ("0", 0.0),
            ("-1", -1.0),
            ("+2.5", 2.5),
            ("3.", 3.0),
            (".5", 0.5),
            ("-.5e1", -5.0),
            ("1E-2", 0.01),
            ("35.799999", 35.799999),
        ] {
            assert_eq!(parse_float(text), Some(value), "{text}");
        }
        for text in
            ["", "-", ".", "e5", "1e", "1e+", "inf", "NaN", "infinity", "0x10", "1,0", "1.2.3", "1e999", " 1"]
        {
            assert_eq!(parse_float(text), None, "{text:?}");
        }
    }
}
