//! Hazards: a shape in the humanoid frame at rest, a danger level, a trigger margin and an
//! optional motion (a path of offsets over time, or a position set at run time).

use std::path::Path;
use std::sync::Arc;

use glam::{DQuat, DVec3};

use super::ProximityError;
use super::distance::{Capsule, Obb, Sphere};
use super::mesh::TriMesh;
use super::obj;
use super::spec::{HazardKind, HazardSpec, MAX_GEOMETRY_M, PathPoint, ShapeSpec};

/// A hazard's volume at rest (before its path's offset).
#[derive(Debug, Clone)]
pub enum HazardShape {
    /// A sphere.
    Sphere(Sphere),
    /// An oriented box.
    Box(Obb),
    /// A capsule (a segment swept by a sphere).
    Capsule(Capsule),
    /// A closed, outward-wound mesh (shared: moving a hazard never copies it).
    Mesh(Arc<TriMesh>),
}

impl HazardShape {
    /// Bounds (min, max) at rest.
    #[must_use]
    pub(crate) fn aabb(&self) -> (DVec3, DVec3) {
        match self {
            HazardShape::Sphere(s) => {
                (s.center - DVec3::splat(s.radius_m), s.center + DVec3::splat(s.radius_m))
            }
            HazardShape::Box(b) => b.aabb(),
            HazardShape::Capsule(c) => c.aabb(0.0),
            HazardShape::Mesh(m) => m.aabb(),
        }
    }

    /// The point a run-time move places: the centre (sphere, box), the middle of the axis
    /// (capsule), the centre of the bounds (mesh).
    #[must_use]
    pub(crate) fn reference_point(&self) -> DVec3 {
        match self {
            HazardShape::Sphere(s) => s.center,
            HazardShape::Box(b) => b.center,
            HazardShape::Capsule(c) => (c.a + c.b) * 0.5,
            HazardShape::Mesh(m) => {
                let (min, max) = m.aabb();
                (min + max) * 0.5
            }
        }
    }
}

/// How a hazard moves.
#[derive(Debug, Clone, PartialEq)]
pub enum HazardMotion {
    /// Offsets over time, linear between points, held before the first and after the last
    /// (or repeated with period `last.t_s − first.t_s` when looping).
    Path {
        /// The path's points, in increasing time.
        points: Vec<PathPoint>,
        /// Whether the path repeats.
        looping: bool,
    },
    /// Held at a fixed offset (a run-time move).
    Fixed(DVec3),
}

/// A hazard.
#[derive(Debug, Clone)]
pub struct Hazard {
    /// Unique among the run's hazards.
    pub name: String,
    /// What it is (sets the reflex's latency under `latency = "human"`).
    pub kind: HazardKind,
    /// 0 (harmless) to 1.
    pub danger: f64,
    /// Contact is declared when the signed distance falls below this, metres.
    pub margin_m: f64,
    /// Surface temperature of a heat hazard, °C.
    pub temperature_c: Option<f64>,
    /// Its volume at rest.
    pub shape: HazardShape,
    /// How it moves from there.
    pub motion: HazardMotion,
}

impl Hazard {
    /// A still hazard.
    #[must_use]
    pub fn new(
        name: impl Into<String>,
        kind: HazardKind,
        danger: f64,
        margin_m: f64,
        shape: HazardShape,
    ) -> Hazard {
        Hazard {
            name: name.into(),
            kind,
            danger,
            margin_m,
            temperature_c: None,
            shape,
            motion: HazardMotion::Fixed(DVec3::ZERO),
        }
    }

    /// Builds a hazard from its scenario (or control socket) form; mesh files resolve against
    /// `base_dir`.
    pub(crate) fn from_spec(spec: &HazardSpec, base_dir: &Path) -> Result<Hazard, ProximityError> {
        spec.validate().map_err(|e| ProximityError::InvalidHazard {
            name: spec.name.clone(),
            key: e.key,
            message: e.problem.to_string(),
        })?;
        let v = DVec3::from_array;
        let shape = match &spec.shape {
            ShapeSpec::Sphere { center, radius_m } => {
                HazardShape::Sphere(Sphere { center: v(*center), radius_m: *radius_m })
            }
            ShapeSpec::Box { center, half_extents_m, axis, angle_deg } => HazardShape::Box(Obb {
                center: v(*center),
                rotation: match axis {
                    Some(a) => DQuat::from_axis_angle(v(*a).normalize(), angle_deg.to_radians()),
                    None => DQuat::IDENTITY,
                },
                half_extents_m: v(*half_extents_m),
            }),
            ShapeSpec::Capsule { a, b, radius_m } => {
                HazardShape::Capsule(Capsule::new(v(*a), v(*b), *radius_m))
            }
            ShapeSpec::Mesh { file, translation, scale } => {
                let path = base_dir.join(file);
                let mesh = obj::read_obj(&path)?;
                let mesh = TriMesh::from_obj(mesh, *scale, v(*translation))
                    .map_err(|source| ProximityError::Mesh { file: path.clone(), source })?;
                // Only now is the mesh's extent known; it is held to the bound on all geometry.
                let (min, max) = mesh.aabb();
                let reach = min.abs().max(max.abs()).max_element();
                if reach > MAX_GEOMETRY_M {
                    return Err(ProximityError::InvalidHazard {
                        name: spec.name.clone(),
                        key: "shape.scale".into(),
                        message: format!(
                            "the scaled mesh reaches {reach:.1} m from the origin, beyond the ±{MAX_GEOMETRY_M} m bound"
                        ),
                    });
                }
                HazardShape::Mesh(Arc::new(mesh))
            }
        };
        Ok(Hazard {
            name: spec.name.clone(),
            kind: spec.kind,
            danger: spec.danger,
            margin_m: spec.margin_m,
            temperature_c: spec.temperature_c,
            shape,
            motion: if spec.path.is_empty() {
                HazardMotion::Fixed(DVec3::ZERO)
            } else {
                HazardMotion::Path { points: spec.path.clone(), looping: spec.path_loop }
            },
        })
    }

    /// The offset from the rest shape at time `t_s`.
    #[must_use]
    pub fn offset_at(&self, t_s: f64) -> DVec3 {
        match &self.motion {
            HazardMotion::Fixed(o) => *o,
            HazardMotion::Path { points, looping } => path_offset(points, *looping, t_s),
        }
    }

    /// Stops following the path and holds the reference point at `position`.
    pub(crate) fn move_to(&mut self, position: DVec3) {
        self.motion = HazardMotion::Fixed(position - self.shape.reference_point());
    }
}

/// A path's offset at `t_s`: linear between points, held before the first and after the last, or
/// repeated with period `last.t_s − first.t_s` when `looping`.
#[must_use]
pub fn path_offset(points: &[PathPoint], looping: bool, t_s: f64) -> DVec3 {
    let (Some(first), Some(last)) = (points.first(), points.last()) else {
        return DVec3::ZERO;
    };
    let period = last.t_s - first.t_s;
    let t = if looping && period > 0.0 { first.t_s + (t_s - first.t_s).rem_euclid(period) } else { t_s };
    if t <= first.t_s {
        return DVec3::from_array(first.offset);
    }
    // Points are few; a linear scan beats a search and keeps this allocation-free.
    for w in points.windows(2) {
        let (p, q) = (&w[0], &w[1]);
        if t <= q.t_s {
            let u = (t - p.t_s) / (q.t_s - p.t_s);
            return DVec3::from_array(p.offset).lerp(DVec3::from_array(q.offset), u);
        }
    }
    DVec3::from_array(last.offset)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sphere_spec(path: Vec<PathPoint>, looping: bool) -> HazardSpec {
        HazardSpec {
            name: "stove".into(),
            kind: HazardKind::Heat,
            danger: 0.8,
            margin_m: 0.02,
            temperature_c: Some(60.0),
            shape: ShapeSpec::Sphere { center: [0.3, 1.0, 0.3], radius_m: 0.05 },
            path,
            path_loop: looping,
        }
    }

    fn p(t_s: f64, x: f64) -> PathPoint {
        PathPoint { t_s, offset: [x, 0.0, 0.0] }
    }

    #[test]
    fn path_is_linear_held_at_the_ends_or_looped() {
        let h = Hazard::from_spec(
            &sphere_spec(vec![p(1.0, 0.0), p(2.0, 1.0), p(4.0, -1.0)], false),
            Path::new("."),
        )
        .unwrap();
        for (t, x) in [(0.0, 0.0), (1.0, 0.0), (1.5, 0.5), (3.0, 0.0), (4.0, -1.0), (9.0, -1.0)] {
            assert!((h.offset_at(t).x - x).abs() < 1e-12, "t = {t}");
        }
        let h = Hazard::from_spec(
            &sphere_spec(vec![p(1.0, 0.0), p(2.0, 1.0), p(3.0, 0.0)], true),
            Path::new("."),
        )
        .unwrap();
        for (t, x) in [(1.5, 0.5), (3.5, 0.5), (4.0, 1.0), (0.5, 0.5), (103.25, 0.25)] {
            assert!((h.offset_at(t).x - x).abs() < 1e-9, "t = {t}: {}", h.offset_at(t).x);
        }
    }

    #[test]
    fn move_to_places_the_reference_point_and_stops_the_path() {
        let mut h =
            Hazard::from_spec(&sphere_spec(vec![p(0.0, 0.0), p(1.0, 1.0)], false), Path::new(".")).unwrap();
        h.move_to(DVec3::new(0.0, 1.2, 0.4));
        assert!((h.offset_at(0.5) - DVec3::new(-0.3, 0.2, 0.1)).length() < 1e-15);
        assert!(matches!(h.motion, HazardMotion::Fixed(_)));
    }

    #[test]
    fn box_rotation_and_mesh_file_come_from_the_spec() {
        let mut spec = sphere_spec(vec![], false);
        spec.shape = ShapeSpec::Box {
            center: [0.0, 1.0, 0.0],
            half_extents_m: [0.1, 0.2, 0.3],
            axis: Some([0.0, 2.0, 0.0]),
            angle_deg: 90.0,
        };
        let h = Hazard::from_spec(&spec, Path::new(".")).unwrap();
        let (min, max) = h.shape.aabb();
        assert!((max - min - DVec3::new(0.6, 0.4, 0.2)).length() < 1e-12, "{min} {max}");
        let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/hazards");
        spec.shape =
            ShapeSpec::Mesh { file: "tetrahedron.obj".into(), translation: [1.0, 0.0, 0.0], scale: 2.0 };
        let h = Hazard::from_spec(&spec, &data).unwrap();
        let HazardShape::Mesh(m) = &h.shape else { panic!("a mesh") };
        assert_eq!(m.len(), 4);
        assert_eq!(m.aabb(), (DVec3::new(1.0, 0.0, 0.0), DVec3::new(3.0, 2.0, 2.0)));
        // Scale 200 puts the tetrahedron's far corners 200 m out: beyond the bound.
        spec.shape = ShapeSpec::Mesh { file: "tetrahedron.obj".into(), translation: [0.0; 3], scale: 200.0 };
        let e = Hazard::from_spec(&spec, &data).unwrap_err().to_string();
        assert!(e.contains("shape.scale: the scaled mesh reaches 200.0 m"), "{e}");
        spec.shape = ShapeSpec::Mesh { file: "missing.obj".into(), translation: [0.0; 3], scale: 1.0 };
        let e = Hazard::from_spec(&spec, &data).unwrap_err().to_string();
        assert!(e.contains("missing.obj"), "{e}");
        spec.danger = 2.0;
        let e = Hazard::from_spec(&spec, &data).unwrap_err().to_string();
        assert!(e.contains("danger"), "{e}");
    }
}
