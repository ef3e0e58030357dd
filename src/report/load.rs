//! Reading a run directory: the I/O around [`super::run_data`]'s parsers.

use std::io;
use std::path::Path;

use super::error::ReportError;
use super::run_data::{RunData, parse_scene, parse_summary, parse_trajectory};
use crate::record::scene::SCENE_FILE;
use crate::record::{CSV_FILE, SUMMARY_FILE};

/// Reads and parses the run directory `dir`.
pub fn read_run_dir(dir: &Path) -> Result<RunData, ReportError> {
    let read = |name: &str| -> Result<(String, std::path::PathBuf), ReportError> {
        let path = dir.join(name);
        match std::fs::read_to_string(&path) {
            Ok(text) => Ok((text, path)),
            Err(e) if e.kind() == io::ErrorKind::NotFound => Err(ReportError::Missing { path }),
            Err(cause) => Err(ReportError::Read { path, cause }),
        }
    };
    let (text, path) = read(SCENE_FILE)?;
    let scene = parse_scene(&text, &path)?;
    let (text, path) = read(SUMMARY_FILE)?;
    let summary = parse_summary(&text, &path)?;
    let (text, path) = read(CSV_FILE)?;
    let trajectory = parse_trajectory(&text, &scene, &path)?;
    Ok(RunData { dir: dir.to_owned(), scene, trajectory, summary })
}
