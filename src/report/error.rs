//! What can go wrong making a report. Every message names the file, and the line (and column)
//! where the input is malformed; no message quotes more than a cell of the input.

use std::io;
use std::path::PathBuf;

use crate::record::scene::SceneError;

/// Why a report could not be written.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A run file is not there (not a run directory, or a run that never started).
    #[error("{} is missing: is this a run directory (flinch run --log DIR)?", path.display())]
    Missing {
        /// The file.
        path: PathBuf,
    },
    /// A run file could not be read.
    #[error("cannot read {}: {cause}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The operating system's reason.
        cause: io::Error,
    },
    /// `trajectory.csv` is malformed.
    #[error("{}:{line}: {what}", path.display())]
    Csv {
        /// The file.
        path: PathBuf,
        /// 1-based line (the header is line 1).
        line: usize,
        /// What is wrong.
        what: String,
    },
    /// `scene.json` or `summary.json` is not the JSON a run writes.
    #[error("{}:{line}:{column}: {what}", path.display())]
    Json {
        /// The file.
        path: PathBuf,
        /// 1-based line (0 when the error is not at a place).
        line: usize,
        /// 1-based column.
        column: usize,
        /// What is wrong, as serde_json says it.
        what: String,
    },
    /// `scene.json` parses but its puppet cannot be posed.
    #[error("{}: {source}", path.display())]
    Scene {
        /// The file.
        path: PathBuf,
        /// Why.
        source: SceneError,
    },
    /// A time asked for with `--at` is not a time of the run.
    #[error("--at {t_s} s is outside the run, which spans {first_s} to {last_s} s")]
    At {
        /// The time asked for, s.
        t_s: f64,
        /// The run's first row, s.
        first_s: f64,
        /// Its last row, s.
        last_s: f64,
    },
    /// An output file could not be written.
    #[error("cannot write {}: {cause}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The operating system's reason.
        cause: io::Error,
    },
    /// A figure could not be drawn (a bug: the figures are made from checked data).
    #[error("figure {figure}: {what}")]
    Figure {
        /// The figure's file stem.
        figure: String,
        /// What the drawing or rendering library said.
        what: String,
    },
}

impl ReportError {
    /// A JSON error of `path`, placed where serde_json found it.
    pub(crate) fn json(path: PathBuf, err: &serde_json::Error) -> ReportError {
        // serde_json's Display appends " at line L column C"; the place is in the prefix instead.
        let text = err.to_string();
        let what = match text.rfind(" at line ") {
            Some(k) => text[..k].to_owned(),
            None => text,
        };
        ReportError::Json { path, line: err.line(), column: err.column(), what }
    }

    /// A drawing error of figure `figure`.
    pub(crate) fn figure(figure: &str, what: impl std::fmt::Display) -> ReportError {
        ReportError::Figure { figure: figure.to_owned(), what: what.to_string() }
    }
}
