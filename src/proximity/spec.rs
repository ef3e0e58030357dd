//! Hazards as written in a scenario or sent over the control socket, and the bounds they are
//! held to before one is built ([`HazardSpec::validate`]).

use serde::{Deserialize, Serialize};

use crate::number::Number;

/// The bound on hazard geometry and reflex lengths, metres: coordinates within ±this, sizes,
/// radii and margins at most this. A puppet reaches a metre or two; far beyond that a number
/// is a mistake, and huge ones overflow the geometry (1e308 gave NaN escape directions).
pub const MAX_GEOMETRY_M: f64 = 100.0;

/// The largest scale of a hazard mesh (a mesh in kilometres is not one).
pub(crate) const MAX_MESH_SCALE: f64 = 1000.0;

/// Surface temperatures a hazard may give, °C.
pub(crate) const TEMPERATURE_RANGE_C: std::ops::RangeInclusive<f64> = -273.15..=2000.0;

/// What a hazard is, for the reflex's latency and style.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HazardKind {
    /// Something hot: with human latency, felt after a delay that shrinks with `temperature_c`.
    #[default]
    Heat,
    /// Something that cuts or pricks (felt at pain onset, as are the kinds below).
    Sharp,
    /// Something cold.
    Cold,
    /// A live conductor.
    Electric,
    /// Something that strikes the body.
    Impact,
    /// Anything else to withdraw from.
    Other,
}

/// A hazard's shape, in the humanoid frame at rest (metres).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum ShapeSpec {
    /// A sphere.
    Sphere {
        /// Centre, metres.
        center: [f64; 3],
        /// Radius, metres.
        radius_m: f64,
    },
    /// An oriented box: centre, half extents, and a rotation (axis, degrees).
    Box {
        /// Centre, metres.
        center: [f64; 3],
        /// Half the box's size along its own x, y and z, metres.
        half_extents_m: [f64; 3],
        /// Rotation axis (any length but zero); none: axis-aligned.
        #[serde(default)]
        axis: Option<[f64; 3]>,
        /// Rotation about `axis`, degrees.
        #[serde(default)]
        angle_deg: f64,
    },
    /// The points within `radius_m` of the segment from `a` to `b`.
    Capsule {
        /// One end of the axis, metres.
        a: [f64; 3],
        /// The other end of the axis, metres.
        b: [f64; 3],
        /// Radius, metres.
        radius_m: f64,
    },
    /// A triangle mesh from an OBJ file (relative to the scenario), placed by translation and scale.
    Mesh {
        /// The OBJ file.
        file: String,
        /// Added to every vertex after scaling, metres.
        #[serde(default)]
        translation: [f64; 3],
        /// Factor on the file's coordinates (default 1).
        #[serde(default = "one")]
        scale: f64,
    },
}

fn one() -> f64 {
    1.0
}

/// A point of a hazard's path: where its reference point is at `t_s`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PathPoint {
    /// Seconds since the run started.
    pub t_s: f64,
    /// The shape's displacement from where it is written, metres.
    pub offset: [f64; 3],
}

/// A hazard as written in a scenario or sent over the control socket.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HazardSpec {
    /// Unique among the run's hazards; commands name hazards by it.
    pub name: String,
    /// What it is (default heat).
    #[serde(default)]
    pub kind: HazardKind,
    /// 0 (harmless) to 1; scales the escape distance.
    pub danger: f64,
    /// Contact is declared when the signed distance falls below this, metres.
    #[serde(default)]
    pub margin_m: f64,
    /// Surface temperature for heat hazards, °C (hotter is felt sooner).
    #[serde(default)]
    pub temperature_c: Option<f64>,
    /// Its shape at rest.
    pub shape: ShapeSpec,
    /// Optional motion: offsets of the shape over time (linear between points).
    #[serde(default)]
    pub path: Vec<PathPoint>,
    /// Repeat the path (`loop` in files) instead of stopping at its last point.
    #[serde(default, rename = "loop")]
    pub path_loop: bool,
}

/// What is wrong with a number or name of a hazard spec.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SpecProblem {
    /// The name is empty.
    #[error("the name must not be empty")]
    EmptyName,
    /// A number outside its range.
    #[error("{} is out of range ({range})", Number(*value))]
    OutOfRange {
        /// The number given.
        value: f64,
        /// The range it must lie in, as text (e.g. `0–1`).
        range: &'static str,
    },
    /// Out of a range bounded by [`MAX_GEOMETRY_M`].
    #[error("{} is out of range ({range}{max} m)", Number(*value))]
    Bounded {
        /// The number given.
        value: f64,
        /// The start of the range, as text (e.g. `> 0 and ≤ `).
        range: &'static str,
        /// The bound, metres.
        max: f64,
    },
    /// A box's rotation axis of zero length (x, y, z given).
    #[error("axis [{0}, {1}, {2}] has zero length")]
    ZeroAxis(f64, f64, f64),
    /// A path point's time that does not increase.
    #[error("time {t_s} s must be after the previous one ({previous} s) and not negative")]
    PathTime {
        /// The point's time, seconds.
        t_s: f64,
        /// The previous point's time, seconds.
        previous: f64,
    },
}

/// A hazard spec refused: the key below the hazard (`shape.center`, `path[1].t_s`) and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{key}: {problem}")]
pub struct InvalidSpec {
    /// The key below the hazard, e.g. `shape.radius_m`.
    pub key: String,
    /// What is wrong with it.
    pub problem: SpecProblem,
}

fn invalid(key: impl Into<String>, problem: SpecProblem) -> InvalidSpec {
    InvalidSpec { key: key.into(), problem }
}

/// A point: every coordinate finite and within ±[`MAX_GEOMETRY_M`].
fn coordinates(key: impl Into<String>, v: &[f64]) -> Result<(), InvalidSpec> {
    match v.iter().find(|x| !(x.is_finite() && x.abs() <= MAX_GEOMETRY_M)) {
        Some(&value) => {
            Err(invalid(key, SpecProblem::Bounded { value, range: "within ±", max: MAX_GEOMETRY_M }))
        }
        None => Ok(()),
    }
}

/// A size or radius: in (0, [`MAX_GEOMETRY_M`]].
fn size(key: impl Into<String>, value: f64) -> Result<(), InvalidSpec> {
    if value.is_finite() && value > 0.0 && value <= MAX_GEOMETRY_M {
        Ok(())
    } else {
        Err(invalid(key, SpecProblem::Bounded { value, range: "> 0 and ≤ ", max: MAX_GEOMETRY_M }))
    }
}

impl HazardSpec {
    /// Checks the hazard's numbers: every one finite, geometry within ±[`MAX_GEOMETRY_M`],
    /// danger 0–1, path times increasing. A mesh's extent is checked when it is built
    /// (when the hazard is built from the spec), as only then is it known.
    pub fn validate(&self) -> Result<(), InvalidSpec> {
        use SpecProblem::{Bounded, OutOfRange};
        if self.name.is_empty() {
            return Err(invalid("name", SpecProblem::EmptyName));
        }
        if !(0.0..=1.0).contains(&self.danger) {
            return Err(invalid("danger", OutOfRange { value: self.danger, range: "0–1" }));
        }
        if !(self.margin_m.is_finite() && (0.0..=MAX_GEOMETRY_M).contains(&self.margin_m)) {
            return Err(invalid(
                "margin_m",
                Bounded { value: self.margin_m, range: "≥ 0 and ≤ ", max: MAX_GEOMETRY_M },
            ));
        }
        if let Some(t) = self.temperature_c
            && !TEMPERATURE_RANGE_C.contains(&t)
        {
            return Err(invalid("temperature_c", OutOfRange { value: t, range: "−273.15–2000 °C" }));
        }
        match &self.shape {
            ShapeSpec::Sphere { center, radius_m } => {
                coordinates("shape.center", center)?;
                size("shape.radius_m", *radius_m)?;
            }
            ShapeSpec::Box { center, half_extents_m, axis, angle_deg } => {
                coordinates("shape.center", center)?;
                for v in half_extents_m {
                    size("shape.half_extents_m", *v)?;
                }
                if let Some(a) = axis {
                    let len = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
                    if !(len.is_finite() && len > 1e-9) {
                        return Err(invalid("shape.axis", SpecProblem::ZeroAxis(a[0], a[1], a[2])));
                    }
                }
                if !angle_deg.is_finite() {
                    return Err(invalid(
                        "shape.angle_deg",
                        OutOfRange { value: *angle_deg, range: "finite" },
                    ));
                }
            }
            ShapeSpec::Capsule { a, b, radius_m } => {
                coordinates("shape.a", a)?;
                coordinates("shape.b", b)?;
                size("shape.radius_m", *radius_m)?;
            }
            ShapeSpec::Mesh { file, translation, scale } => {
                if file.is_empty() {
                    return Err(invalid("shape.file", SpecProblem::EmptyName));
                }
                coordinates("shape.translation", translation)?;
                // A millimetre mesh takes 0.001.
                if !(scale.is_finite() && *scale > 0.0 && *scale <= MAX_MESH_SCALE) {
                    return Err(invalid("shape.scale", OutOfRange { value: *scale, range: "(0, 1000]" }));
                }
            }
        }
        let mut last = f64::NEG_INFINITY;
        for (i, p) in self.path.iter().enumerate() {
            if !(p.t_s.is_finite() && p.t_s > last) {
                return Err(invalid(
                    format!("path[{i}].t_s"),
                    SpecProblem::PathTime { t_s: p.t_s, previous: last },
                ));
            }
            last = p.t_s;
            coordinates(format!("path[{i}].offset"), &p.offset)?;
        }
        Ok(())
    }
}
