//! The socket's directory: where it goes, and that only its owner can enter it.

use std::ffi::OsString;
use std::fs;
use std::io::{self};
use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};

use super::*;

/// `$XDG_RUNTIME_DIR/flinch` when that variable is set and the directory exists, else `run_dir`.
#[must_use]
pub fn default_dir(run_dir: &Path) -> PathBuf {
    runtime_dir().unwrap_or_else(|| run_dir.to_path_buf())
}

/// `$XDG_RUNTIME_DIR/flinch` when that variable is set and the directory exists: the socket's
/// directory unless `--socket-dir` says otherwise; without it, the run directory is.
#[must_use]
pub fn runtime_dir() -> Option<PathBuf> {
    runtime_dir_from(std::env::var_os("XDG_RUNTIME_DIR"))
}

pub(super) fn runtime_dir_from(xdg_runtime_dir: Option<OsString>) -> Option<PathBuf> {
    let xdg = PathBuf::from(xdg_runtime_dir?);
    (xdg.is_absolute() && xdg.is_dir()).then(|| xdg.join("flinch"))
}

/// Makes `dir` (0700; missing parents as usual) or checks that the existing one is this user's
/// and closed to everyone else. An existing directory's mode is its owner's choice: it is never
/// changed (pointed at /tmp, a chmod would lock every other user out of it).
pub(super) fn prepare_dir(dir: &Path) -> Result<(), SocketError> {
    let create_err = |source| SocketError::CreateDir { path: dir.to_path_buf(), source };
    if let Some(parent) = dir.parent().filter(|p| !p.as_os_str().is_empty()) {
        fs::create_dir_all(parent).map_err(create_err)?;
    }
    match fs::DirBuilder::new().mode(DIR_MODE).create(dir) {
        Ok(()) => return Ok(()),
        Err(e) if e.kind() == io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(create_err(e)),
    }
    let meta = fs::metadata(dir).map_err(create_err)?;
    if !meta.is_dir() {
        return Err(SocketError::NotADirectory { path: dir.to_path_buf() });
    }
    // SAFETY: geteuid cannot fail and touches no memory.
    let uid = unsafe { libc::geteuid() };
    if meta.uid() != uid {
        return Err(SocketError::ForeignDir { path: dir.to_path_buf(), owner: meta.uid(), uid });
    }
    let mode = meta.permissions().mode() & 0o7777;
    let access = if mode & 0o022 != 0 {
        "write"
    } else if mode & 0o011 != 0 {
        "enter"
    } else if mode & 0o044 != 0 {
        "list it"
    } else {
        return Ok(());
    };
    Err(SocketError::OpenDir { path: dir.to_path_buf(), mode, access })
}

pub(super) fn set_mode(path: &Path, mode: u32) -> Result<(), SocketError> {
    fs::set_permissions(path, fs::Permissions::from_mode(mode)).map_err(|source| SocketError::Chmod {
        path: path.to_path_buf(),
        mode,
        source,
    })
}
