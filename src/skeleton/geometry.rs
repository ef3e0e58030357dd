//! Triangle geometry of `HAnimSegment` shapes, shared by the X3D and VRML97 loaders: the
//! connectivity of the geometry nodes read (→ triangles) and the per-segment accumulation of
//! their vertices in the humanoid frame at rest.
//!
//! Read: `IndexedFaceSet` (polygons separated by `-1`, fan-triangulated), `IndexedTriangleSet`,
//! `TriangleSet`, `IndexedTriangleFanSet`, `IndexedTriangleStripSet`, `TriangleFanSet` and
//! `TriangleStripSet`, each with a `Coordinate` (or `CoordinateDouble`) `point` list. Other
//! geometry (primitives, line and point sets, NURBS, prototype instances) is skipped.
//!
//! Triangles are wound counter-clockwise seen from the front: a node with `ccw FALSE`, or a
//! transform that mirrors (negative determinant), has its triangles turned over.

use glam::{DAffine3, DVec3};

/// Most segment geometry one model may contribute, in vertices, each placement of a geometry
/// node counting as [`NODE_WORK`] more: a file whose groups are `USE`d into each other
/// exponentially fails quickly instead of exhausting memory.
pub(super) const MAX_GEOMETRY_WORK: usize = 1 << 21;
/// What one placement of a geometry node counts against [`MAX_GEOMETRY_WORK`].
pub(super) const NODE_WORK: usize = 16;

/// The error message when a model's segment geometry exceeds [`MAX_GEOMETRY_WORK`].
pub(super) fn too_much_geometry() -> String {
    format!(
        "segment geometry exceeds {MAX_GEOMETRY_WORK} vertices (a geometry node counts {NODE_WORK}; USE fan-out?)"
    )
}

/// The geometry node types read (named as in X3D).
#[allow(clippy::enum_variant_names)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum GeometryKind {
    IndexedFaceSet,
    IndexedTriangleSet,
    TriangleSet,
    IndexedTriangleFanSet,
    IndexedTriangleStripSet,
    TriangleFanSet,
    TriangleStripSet,
}

impl GeometryKind {
    pub fn of(type_name: &str) -> Option<Self> {
        Some(match type_name {
            "IndexedFaceSet" => Self::IndexedFaceSet,
            "IndexedTriangleSet" => Self::IndexedTriangleSet,
            "TriangleSet" => Self::TriangleSet,
            "IndexedTriangleFanSet" => Self::IndexedTriangleFanSet,
            "IndexedTriangleStripSet" => Self::IndexedTriangleStripSet,
            "TriangleFanSet" => Self::TriangleFanSet,
            "TriangleStripSet" => Self::TriangleStripSet,
            _ => return None,
        })
    }

    /// The field of vertex indices, if the node has one.
    pub fn index_field(self) -> Option<&'static str> {
        match self {
            Self::IndexedFaceSet => Some("coordIndex"),
            Self::IndexedTriangleSet | Self::IndexedTriangleFanSet | Self::IndexedTriangleStripSet => {
                Some("index")
            }
            Self::TriangleSet | Self::TriangleFanSet | Self::TriangleStripSet => None,
        }
    }

    /// The field of vertex counts per fan or strip, if the node has one.
    pub fn count_field(self) -> Option<&'static str> {
        match self {
            Self::TriangleFanSet => Some("fanCount"),
            Self::TriangleStripSet => Some("stripCount"),
            _ => None,
        }
    }
}

/// Why a geometry node's connectivity is malformed. `at` is the offending value's position in
/// its field's list (0-based), so the loader can point at it in the file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(super) enum ConnectivityError {
    /// An index past the end of the point list.
    OutOfRange { field: &'static str, at: usize, index: i64, count: usize },
    /// An index below −1, or −1 where no separator is allowed.
    Negative { field: &'static str, at: usize, index: i64 },
    /// A list whose length is not a multiple of `of`.
    NotMultiple { field: &'static str, len: usize, of: usize },
    /// A fan or strip of fewer than 3 vertices.
    ShortRun { field: &'static str, at: usize, value: i64 },
    /// Fans or strips that need more points than there are.
    CountsExceed { field: &'static str, at: usize, needed: usize, count: usize },
}

impl ConnectivityError {
    /// The field and list position the error is about.
    pub fn at(&self) -> (&'static str, Option<usize>) {
        match *self {
            Self::OutOfRange { field, at, .. }
            | Self::Negative { field, at, .. }
            | Self::ShortRun { field, at, .. }
            | Self::CountsExceed { field, at, .. } => (field, Some(at)),
            Self::NotMultiple { field, .. } => (field, None),
        }
    }

    pub fn message(&self) -> String {
        match *self {
            Self::OutOfRange { field, at, index, count } => {
                format!("{field}[{at}] = {index} is out of range: there are {count} points")
            }
            Self::Negative { field, at, index } => format!("{field}[{at}] = {index} is not a vertex index"),
            Self::NotMultiple { field, len, of } => {
                format!("{field} has {len} values, not a multiple of {of}")
            }
            Self::ShortRun { field, at, value } => {
                format!("{field}[{at}] = {value}: a fan or strip needs at least 3 vertices")
            }
            Self::CountsExceed { field, at, needed, count } => {
                format!("{field}[{at}] needs {needed} points, but there are {count}")
            }
        }
    }
}

/// The triangles of a geometry node of `kind` with `vertex_count` points, from its index list
/// (`coordIndex`/`index`) and its count list (`fanCount`/`stripCount`), unread ones empty.
pub(super) fn triangles(
    kind: GeometryKind,
    index: &[i64],
    counts: &[i64],
    vertex_count: usize,
) -> Result<Vec<[u32; 3]>, ConnectivityError> {
    let field = kind.index_field().or(kind.count_field()).unwrap_or("point");
    let vertex = |at: usize, i: i64| -> Result<u32, ConnectivityError> {
        if i < 0 {
            Err(ConnectivityError::Negative { field, at, index: i })
        } else if i as u64 >= vertex_count as u64 {
            Err(ConnectivityError::OutOfRange { field, at, index: i, count: vertex_count })
        } else {
            Ok(i as u32)
        }
    };
    let mut out = Vec::new();
    match kind {
        GeometryKind::IndexedFaceSet
        | GeometryKind::IndexedTriangleFanSet
        | GeometryKind::IndexedTriangleStripSet => {
            for (start, run) in runs(index) {
                let run = run
                    .iter()
                    .enumerate()
                    .map(|(k, &i)| vertex(start + k, i))
                    .collect::<Result<Vec<_>, _>>()?;
                // Faces of fewer than three vertices have no area; they are skipped.
                if kind == GeometryKind::IndexedTriangleStripSet {
                    out.extend(strip(&run));
                } else {
                    out.extend(fan(&run));
                }
            }
        }
        GeometryKind::IndexedTriangleSet => {
            if !index.len().is_multiple_of(3) {
                return Err(ConnectivityError::NotMultiple { field, len: index.len(), of: 3 });
            }
            for (t, tri) in index.chunks_exact(3).enumerate() {
                out.push([vertex(3 * t, tri[0])?, vertex(3 * t + 1, tri[1])?, vertex(3 * t + 2, tri[2])?]);
            }
        }
        GeometryKind::TriangleSet => {
            if !vertex_count.is_multiple_of(3) {
                return Err(ConnectivityError::NotMultiple { field: "point", len: vertex_count, of: 3 });
            }
            let n = u32::try_from(vertex_count / 3).unwrap_or(u32::MAX / 3);
            out.extend((0..n).map(|t| [3 * t, 3 * t + 1, 3 * t + 2]));
        }
        GeometryKind::TriangleFanSet | GeometryKind::TriangleStripSet => {
            let mut first = 0usize;
            for (at, &n) in counts.iter().enumerate() {
                if n < 3 {
                    return Err(ConnectivityError::ShortRun { field, at, value: n });
                }
                let end = first.saturating_add(usize::try_from(n).unwrap_or(usize::MAX));
                if end > vertex_count {
                    return Err(ConnectivityError::CountsExceed {
                        field,
                        at,
                        needed: end,
                        count: vertex_count,
                    });
                }
                // end ≤ vertex_count, which the caller keeps within u32.
                let run: Vec<u32> = (first as u32..end as u32).collect();
                if kind == GeometryKind::TriangleFanSet {
                    out.extend(fan(&run));
                } else {
                    out.extend(strip(&run));
                }
                first = end;
            }
        }
    }
    Ok(out)
}

/// The `-1`-separated runs of an index list, with the position of each run's first value.
fn runs(index: &[i64]) -> impl Iterator<Item = (usize, &[i64])> {
    let mut start = 0;
    index.split(|&i| i == -1).map(move |run| {
        let s = start;
        start += run.len() + 1;
        (s, run)
    })
}

/// A polygon's or triangle fan's triangles, all around its first vertex.
fn fan(run: &[u32]) -> impl Iterator<Item = [u32; 3]> + '_ {
    (1..run.len().saturating_sub(1)).map(move |k| [run[0], run[k], run[k + 1]])
}

/// A triangle strip's triangles, every other one turned so that all keep the first's winding.
fn strip(run: &[u32]) -> impl Iterator<Item = [u32; 3]> + '_ {
    (0..run.len().saturating_sub(2)).map(move |k| {
        if k % 2 == 0 { [run[k], run[k + 1], run[k + 2]] } else { [run[k + 1], run[k], run[k + 2]] }
    })
}

/// One segment's geometry as it is collected: vertices in the humanoid frame at rest and
/// triangles indexing them, counter-clockwise seen from the front.
#[derive(Debug, Default)]
pub(super) struct Collected {
    pub vertices: Vec<DVec3>,
    pub triangles: Vec<[u32; 3]>,
}

impl Collected {
    /// Adds one geometry node's points (in the coordinates `world` maps to the humanoid frame)
    /// and triangles. `Err` gives the message when the result is not usable.
    pub fn add(
        &mut self,
        world: DAffine3,
        points: &[DVec3],
        triangles: &[[u32; 3]],
        ccw: bool,
    ) -> Result<(), String> {
        let offset = self.vertices.len();
        if offset.saturating_add(points.len()) > u32::MAX as usize {
            return Err("more than 2³² vertices in one segment".into());
        }
        for (k, &p) in points.iter().enumerate() {
            let v = world.transform_point3(p);
            if !v.is_finite() {
                return Err(format!("point {k} ({p}) is not finite in the humanoid frame: {v}"));
            }
            self.vertices.push(v);
        }
        let flip = !ccw ^ (world.matrix3.determinant() < 0.0);
        let o = offset as u32;
        self.triangles.extend(
            triangles.iter().map(
                |&[a, b, c]| {
                    if flip { [a + o, c + o, b + o] } else { [a + o, b + o, c + o] }
                },
            ),
        );
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn faces_are_fan_triangulated_and_short_faces_skipped() {
        let index = [0, 1, 2, 3, -1, 4, 5, -1, 2, 1, 5];
        let t = triangles(GeometryKind::IndexedFaceSet, &index, &[], 6).unwrap();
        assert_eq!(t, [[0, 1, 2], [0, 2, 3], [2, 1, 5]]);
        let err = triangles(GeometryKind::IndexedFaceSet, &index, &[], 5).unwrap_err();
        assert_eq!(err, ConnectivityError::OutOfRange { field: "coordIndex", at: 6, index: 5, count: 5 });
        let err = triangles(GeometryKind::IndexedFaceSet, &[0, 1, -2], &[], 5).unwrap_err();
        assert_eq!(err.at(), ("coordIndex", Some(2)));
    }

    #[test]
    fn triangle_sets_strips_and_fans() {
        use GeometryKind::*;
        assert_eq!(
            triangles(IndexedTriangleSet, &[0, 1, 2, 2, 1, 3], &[], 4).unwrap(),
            [[0, 1, 2], [2, 1, 3]]
        );
        assert!(matches!(
            triangles(IndexedTriangleSet, &[0, 1, 2, 2], &[], 4),
            Err(ConnectivityError::NotMultiple { len: 4, of: 3, .. })
        ));
        assert!(matches!(
            triangles(IndexedTriangleSet, &[0, 1, -1], &[], 4),
            Err(ConnectivityError::Negative { at: 2, .. })
        ));
        assert_eq!(triangles(TriangleSet, &[], &[], 6).unwrap(), [[0, 1, 2], [3, 4, 5]]);
        assert!(triangles(TriangleSet, &[], &[], 5).is_err());
        assert_eq!(
            triangles(IndexedTriangleStripSet, &[0, 1, 2, 3, -1, 4, 5, 6], &[], 7).unwrap(),
            [[0, 1, 2], [2, 1, 3], [4, 5, 6]]
        );
        assert_eq!(triangles(IndexedTriangleFanSet, &[0, 1, 2, 3], &[], 4).unwrap(), [[0, 1, 2], [0, 2, 3]]);
        assert_eq!(triangles(TriangleFanSet, &[], &[4, 3], 7).unwrap(), [[0, 1, 2], [0, 2, 3], [4, 5, 6]]);
        assert_eq!(triangles(TriangleStripSet, &[], &[4], 4).unwrap(), [[0, 1, 2], [2, 1, 3]]);
        assert!(matches!(
            triangles(TriangleStripSet, &[], &[4, 2], 9),
            Err(ConnectivityError::ShortRun { at: 1, value: 2, .. })
        ));
        assert!(matches!(
            triangles(TriangleFanSet, &[], &[4, 4], 7),
            Err(ConnectivityError::CountsExceed { at: 1, needed: 8, count: 7, .. })
        ));
    }

    #[test]
    fn mirroring_and_cw_turn_triangles_over() {
        let p = [DVec3::ZERO, DVec3::X, DVec3::Y];
        let mut c = Collected::default();
        c.add(DAffine3::IDENTITY, &p, &[[0, 1, 2]], true).unwrap();
        c.add(DAffine3::IDENTITY, &p, &[[0, 1, 2]], false).unwrap();
        c.add(DAffine3::from_scale(DVec3::new(-1.0, 1.0, 1.0)), &p, &[[0, 1, 2]], true).unwrap();
        c.add(DAffine3::from_scale(DVec3::new(-1.0, 1.0, 1.0)), &p, &[[0, 1, 2]], false).unwrap();
        assert_eq!(c.triangles, [[0, 1, 2], [3, 5, 4], [6, 8, 7], [9, 10, 11]]);
        assert_eq!(c.vertices[7], DVec3::NEG_X);
        let err = c.add(DAffine3::from_scale(DVec3::splat(f64::MAX)), &[DVec3::splat(2.0)], &[], true);
        assert!(err.is_err());
    }
}
