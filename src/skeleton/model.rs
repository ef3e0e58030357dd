//! A humanoid as read from a model file (X3D or VRML97), before H-Anim name resolution.

use std::fmt;
use std::path::{Path, PathBuf};

use glam::DVec3;

use crate::files::{FileError, FileKind, read_text};

/// Where something is in a source text: 1-based line and column (columns count characters).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SourcePos {
    /// The line, 1-based.
    pub line: u32,
    /// The column, 1-based, counted in characters (not bytes).
    pub column: u32,
}

impl fmt::Display for SourcePos {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.line, self.column)
    }
}

/// The encoding a model was read from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelFormat {
    /// X3D in its XML encoding (`.x3d`, `.xml`).
    X3d,
    /// VRML97 (`.wrl`, `.vrml`; the text starts with `#VRML V2.0`).
    Vrml97,
}

/// One joint of a model file, with its world centre at rest.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelJoint {
    /// The name as spelled in the file (`l_ankle`, `HumanoidRoot`, …).
    pub name: String,
    /// Index of the parent joint in [`ModelFile::joints`]; parents always come before children.
    pub parent: Option<usize>,
    /// World centre in metres: the joint's `translation + center` carried through the
    /// transforms of every ancestor joint and of the humanoid itself.
    pub center: DVec3,
    /// Where the joint is defined in the file.
    pub pos: SourcePos,
}

/// The triangle geometry of one `HAnimSegment` (its `Shape`s' indexed face sets and triangle
/// sets, merged), in the humanoid frame at rest: carried through the transforms between the
/// segment and its shapes, its joint's and every ancestor joint's, and the humanoid's, as joint
/// centres are. Triangles are counter-clockwise seen from the front.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelSegment {
    /// The segment's `name` (or its DEF without `hanim_`; empty if it has neither).
    pub name: String,
    /// Index in [`ModelFile::joints`] of the joint the segment is attached to (the nearest above it).
    pub joint: usize,
    /// That joint's name as spelled in the file.
    pub joint_name: String,
    /// Vertex positions in metres, in the humanoid frame at rest.
    pub vertices: Vec<DVec3>,
    /// Triangles as indices into `vertices`, counter-clockwise seen from the front.
    pub triangles: Vec<[u32; 3]>,
    /// Where the segment is defined in the file.
    pub pos: SourcePos,
}

/// A humanoid read from a file: its joints in depth-first order.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelFile {
    /// The humanoid's `name` field (may be empty).
    pub name: String,
    /// The encoding the file was read in.
    pub format: ModelFormat,
    /// The humanoid's joints in depth-first order, parents before children.
    pub joints: Vec<ModelJoint>,
    /// The segments below a joint that have triangle geometry, in depth-first order (a segment
    /// without shapes, or with only other geometry, is left out).
    pub segments: Vec<ModelSegment>,
    /// The first fault in any segment's geometry. The skeleton is read all the same (a puppet
    /// that does not use the meshes loses nothing); `segments` is then empty, and asking for
    /// the meshes (`[body] segment_geometry = "model"`) reports this.
    pub geometry_error: Option<GeometryError>,
}

/// A fault in a segment's geometry, where it is in the file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GeometryError {
    /// Where the fault is in the file (line and column 0 when the error has no position).
    pub pos: SourcePos,
    /// What is wrong, without the position.
    pub message: String,
}

impl fmt::Display for GeometryError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.pos, self.message)
    }
}

impl From<ModelError> for GeometryError {
    fn from(e: ModelError) -> GeometryError {
        match e {
            ModelError::Syntax { pos, message }
            | ModelError::Invalid { pos, message }
            | ModelError::NoHumanoid { pos, message } => GeometryError { pos, message },
            e @ ModelError::File(_) => GeometryError { pos: SourcePos::default(), message: e.to_string() },
        }
    }
}

/// Why a model file could not be read. Every variant but `File` carries a position in the file.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The file itself could not be read (its message names it).
    #[error("{0}")]
    File(Box<FileError>),
    /// The text is not well-formed XML or VRML.
    #[error("{pos}: syntax error: {message}")]
    Syntax {
        /// Where the syntax error is in the file.
        pos: SourcePos,
        /// What is wrong, without the position.
        message: String,
    },
    /// Well-formed, but not a usable humanoid (bad field value, dangling USE, duplicate joint…).
    #[error("{pos}: {message}")]
    Invalid {
        /// Where the offending node or field is in the file.
        pos: SourcePos,
        /// What is wrong, without the position.
        message: String,
    },
    /// No HAnimHumanoid / Humanoid node with a skeleton was found.
    #[error("{pos}: no H-Anim humanoid found ({message})")]
    NoHumanoid {
        /// The humanoid node without joints; or, when there is no humanoid node, the document's
        /// root (or an unsupported prototype humanoid).
        pos: SourcePos,
        /// What is missing, without the position.
        message: String,
    },
}

impl ModelError {
    /// The position in the file the error refers to, when it has one.
    #[must_use]
    pub fn pos(&self) -> Option<SourcePos> {
        match self {
            Self::File(_) => None,
            Self::Syntax { pos, .. } | Self::Invalid { pos, .. } | Self::NoHumanoid { pos, .. } => Some(*pos),
        }
    }
}

/// A model error with the file it came from, printed as `file:line:column: message` (a file
/// that cannot be read is named by its own message).
#[derive(Debug)]
pub struct ModelFileError {
    /// The model file, as given.
    pub path: PathBuf,
    /// What went wrong in it.
    pub err: ModelError,
}

impl fmt::Display for ModelFileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.err {
            ModelError::File(_) => write!(f, "{}", self.err),
            err => write!(f, "{}:{err}", self.path.display()),
        }
    }
}

impl std::error::Error for ModelFileError {}

/// Reads a model file, choosing the parser by extension (`.x3d`, `.wrl`) or, failing that, by
/// the first bytes (`<` for XML, `#VRML` for VRML97).
pub fn load_model_file(path: &Path) -> Result<ModelFile, ModelFileError> {
    let wrap = |err| ModelFileError { path: path.to_path_buf(), err };
    let text = read_text(path, FileKind::Model).map_err(|e| wrap(ModelError::File(Box::new(e))))?;
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    let start = text.strip_prefix('\u{feff}').unwrap_or(&text);
    let format = match ext.as_deref() {
        Some("x3d" | "xml") => ModelFormat::X3d,
        Some("wrl" | "vrml") => ModelFormat::Vrml97,
        _ if start.trim_start().starts_with("#VRML") => ModelFormat::Vrml97,
        _ => ModelFormat::X3d,
    };
    // A file of another kind is refused before parsing, so no error quotes what it holds.
    let not =
        |message: &str| ModelError::Syntax { pos: SourcePos { line: 1, column: 1 }, message: message.into() };
    match format {
        ModelFormat::Vrml97 if !start.starts_with("#VRML") => {
            return Err(wrap(not("not a VRML97 file (it does not start with `#VRML V2.0`)")));
        }
        ModelFormat::X3d if !start.trim_start().starts_with('<') => {
            return Err(wrap(not("not an X3D file (it does not start with `<`)")));
        }
        _ => {}
    }
    parse_model(&text, format).map_err(wrap)
}

/// Parses model text in the given encoding.
pub fn parse_model(text: &str, format: ModelFormat) -> Result<ModelFile, ModelError> {
    match format {
        ModelFormat::X3d => super::x3d::parse_x3d(text),
        ModelFormat::Vrml97 => super::vrml::parse_vrml(text),
    }
}
