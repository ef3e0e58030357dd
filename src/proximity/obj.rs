//! A minimal Wavefront OBJ reader: `v` vertices and `f` faces (polygons fan-triangulated,
//! `i`, `i/t`, `i//n`, `i/t/n` and negative indices), `#` comments; every other OBJ statement
//! (`vt`, `vn`, `o`, `g`, `s`, `usemtl`, `mtllib`, `l`, …) is skipped. A line that is no OBJ
//! statement means the file is not OBJ. Errors quote nothing of the file (it may be any file
//! named over the control socket): they say which line, and which word on it.

use std::path::{Path, PathBuf};

use glam::DVec3;

use crate::files::{FileError, FileKind, read_text};

/// The statements of the OBJ format (Wavefront's specification, geometry and attributes).
const STATEMENTS: [&str; 39] = [
    "v",
    "vt",
    "vn",
    "vp",
    "f",
    "l",
    "p",
    "o",
    "g",
    "s",
    "mg",
    "usemtl",
    "mtllib",
    "cstype",
    "deg",
    "bmat",
    "step",
    "curv",
    "curv2",
    "surf",
    "parm",
    "trim",
    "hole",
    "scrv",
    "sp",
    "end",
    "con",
    "bevel",
    "c_interp",
    "d_interp",
    "lod",
    "shadow_obj",
    "trace_obj",
    "ctech",
    "stech",
    "maplib",
    "usemap",
    "call",
    "csh",
];

/// An OBJ file that cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum ObjError {
    /// The file itself could not be read (its message names it).
    #[error("{0}")]
    File(FileError),
    /// The file is something else (a line no OBJ file has).
    #[error("{}: not an OBJ file (line {line} is not an OBJ statement)", file.display())]
    NotObj {
        /// The file.
        file: PathBuf,
        /// The first line that is not OBJ (1-based).
        line: usize,
    },
    /// A statement that cannot be read (a bad number, a face naming no vertex).
    #[error("{}:{line}: {message}", file.display())]
    Syntax {
        /// The file.
        file: PathBuf,
        /// The line (1-based).
        line: usize,
        /// What is wrong with it.
        message: String,
    },
    /// The file has no face.
    #[error("{}: no faces", file.display())]
    Empty {
        /// The file.
        file: PathBuf,
    },
}

/// Vertices and triangles read from an OBJ file.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ObjMesh {
    /// Vertex positions, in the file's units.
    pub vertices: Vec<DVec3>,
    /// Triangles (polygons fanned), as 0-based indices into `vertices`.
    pub triangles: Vec<[u32; 3]>,
}

/// Reads an OBJ file.
pub(crate) fn read_obj(path: &Path) -> Result<ObjMesh, ObjError> {
    let text = read_text(path, FileKind::Obj).map_err(ObjError::File)?;
    parse_obj(&text, path)
}

/// Parses OBJ text; `file` names it in errors.
pub fn parse_obj(text: &str, file: &Path) -> Result<ObjMesh, ObjError> {
    let mut mesh = ObjMesh::default();
    let mut polygon: Vec<u32> = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let err = |message: String| ObjError::Syntax { file: file.to_path_buf(), line, message };
        let content = raw.split('#').next().unwrap_or("");
        let mut words = content.split_whitespace();
        match words.next() {
            Some("v") => {
                let mut c = [0.0; 3];
                for (k, slot) in c.iter_mut().enumerate() {
                    let w =
                        words.next().ok_or_else(|| err(format!("vertex has {k} coordinates, needs 3")))?;
                    *slot = w
                        .parse::<f64>()
                        .ok()
                        .filter(|v| v.is_finite())
                        .ok_or_else(|| err(format!("vertex coordinate {} is not a number", k + 1)))?;
                }
                mesh.vertices.push(DVec3::from_array(c));
            }
            Some("f") => {
                polygon.clear();
                for (k, w) in words.enumerate() {
                    let index = w.split('/').next().unwrap_or("");
                    let n: i64 =
                        index.parse().map_err(|_| err(format!("face index {} is not an integer", k + 1)))?;
                    let count = mesh.vertices.len() as i64;
                    let resolved = match n {
                        0 => return Err(err("face index 0 (OBJ indices start at 1)".into())),
                        n if n > 0 => n - 1,
                        n => count + n,
                    };
                    if !(0..count).contains(&resolved) {
                        return Err(err(format!("face index {n} refers to no vertex ({count} so far)")));
                    }
                    polygon.push(resolved as u32);
                }
                if polygon.len() < 3 {
                    return Err(err(format!("face has {} vertices, needs at least 3", polygon.len())));
                }
                for k in 1..polygon.len() - 1 {
                    mesh.triangles.push([polygon[0], polygon[k], polygon[k + 1]]);
                }
            }
            Some(word) if !STATEMENTS.contains(&word) => {
                return Err(ObjError::NotObj { file: file.to_path_buf(), line });
            }
            _ => {}
        }
    }
    if mesh.triangles.is_empty() {
        return Err(ObjError::Empty { file: file.to_path_buf() });
    }
    Ok(mesh)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quads_are_fanned_and_slash_forms_and_negative_indices_resolve() {
        let text = "# a unit square and a triangle\n\
                    o thing\n\
                    v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0 # corner\n\
                    vt 0 0\nvn 0 0 1\n\
                    f 1/1/1 2/1/1 3//1 4\n\
                    f -1 -2 -3\n";
        let m = parse_obj(text, Path::new("t.obj")).unwrap();
        assert_eq!(m.vertices.len(), 4);
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3], [3, 2, 1]]);
    }

    #[test]
    fn errors_name_file_and_line() {
        let bad = |text: &str| parse_obj(text, Path::new("h.obj")).unwrap_err().to_string();
        assert_eq!(bad("v 0 0 0\nv 1 0\n"), "h.obj:2: vertex has 2 coordinates, needs 3");
        assert_eq!(
            bad("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n"),
            "h.obj:4: face index 4 refers to no vertex (3 so far)"
        );
        assert_eq!(bad("v 0 0 0\nf 0 1 1\n"), "h.obj:2: face index 0 (OBJ indices start at 1)");
        assert_eq!(bad("v 0 0 0\nv 1 0 0\nf 1 2\n"), "h.obj:3: face has 2 vertices, needs at least 3");
        assert_eq!(bad("v 0 x 0\n"), "h.obj:1: vertex coordinate 2 is not a number");
        assert_eq!(bad("v 0 0 0\nf 1 1 one\n"), "h.obj:2: face index 3 is not an integer");
        assert_eq!(bad("v 0 0 0\nroot:x:0:0\n"), "h.obj: not an OBJ file (line 2 is not an OBJ statement)");
        assert_eq!(bad("v 0 0 0\n"), "h.obj: no faces");
        let missing = read_obj(Path::new("/nonexistent/m.obj")).unwrap_err().to_string();
        assert!(missing.starts_with("cannot open /nonexistent/m.obj: "), "{missing}");
    }
}
