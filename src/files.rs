//! Reading input files: every file flinch reads (puppets, scenarios, skeleton models, BVH clips,
//! OBJ meshes) goes through [`read_text`], and every file named over the control socket through
//! [`resolve_beneath`] first.
//!
//! A file must be a regular file under its kind's size limit. It is opened with `O_NONBLOCK`, so
//! a FIFO cannot block the open, and the open descriptor is checked (not the path, which could
//! be swapped in between); at most limit + 1 bytes are read, so a file that grows while it is
//! read is refused too. The text must be UTF-8 without NUL bytes. Errors name the file and never
//! quote its content.

use std::fmt;
use std::fs::{File, OpenOptions};
use std::io::{self, Read as _};
use std::os::unix::fs::{FileTypeExt as _, OpenOptionsExt as _};
use std::path::{Component, Path, PathBuf};

const MIB: u64 = 1 << 20;

/// What a file is read as; each kind has its own size limit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FileKind {
    /// Puppet and scenario files.
    Toml,
    /// Skeleton models: X3D or VRML97.
    Model,
    /// Motion-capture clips.
    Bvh,
    /// Wavefront OBJ meshes.
    Obj,
}

impl FileKind {
    /// The largest file of this kind flinch reads, bytes. Far above real files (the shipped
    /// and shared ones are at most a few MiB), low enough that reading one is quick.
    #[must_use]
    pub const fn limit(self) -> u64 {
        match self {
            FileKind::Toml => MIB,
            FileKind::Model => 32 * MIB,
            FileKind::Bvh | FileKind::Obj => 64 * MIB,
        }
    }

    /// The kind's name in messages ("… limit for BVH files").
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            FileKind::Toml => "TOML",
            FileKind::Model => "X3D/VRML model",
            FileKind::Bvh => "BVH",
            FileKind::Obj => "OBJ",
        }
    }
}

/// Why an input file was not read. No variant carries any of the file's content.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    // The I/O error is in the message, so it is not also a `source` (a chain would repeat it).
    /// The file cannot be opened (or, for a path from the control socket, resolved).
    #[error("cannot open {}: {cause}", path.display())]
    Open {
        /// The file, as named.
        path: PathBuf,
        /// The operating system's reason.
        cause: io::Error,
    },
    /// The path names a directory, device, FIFO or socket, not a regular file.
    #[error("{} is not a regular file ({what})", path.display())]
    NotRegular {
        /// The file, as named.
        path: PathBuf,
        /// What it is instead (`a directory`, `a FIFO`, …).
        what: &'static str,
    },
    /// The file is larger than its kind's limit ([`FileKind::limit`]).
    #[error(
        "{} is {}, over the {} MiB limit for {} files",
        path.display(), Size { bytes: *size, limit: kind.limit() }, kind.limit() / MIB, kind.name()
    )]
    TooLarge {
        /// The file, as named.
        path: PathBuf,
        /// Its size, bytes (what was read, if it grew while being read).
        size: u64,
        /// What it was read as, which sets the limit.
        kind: FileKind,
    },
    /// The file was opened but reading it failed.
    #[error("cannot read {}: {cause}", path.display())]
    Read {
        /// The file, as named.
        path: PathBuf,
        /// The operating system's reason.
        cause: io::Error,
    },
    /// The file holds a NUL byte or is not valid UTF-8.
    #[error("{} is not a text file (byte {offset} is {why})", path.display())]
    NotText {
        /// The file, as named.
        path: PathBuf,
        /// Offset of the first offending byte, 0-based, bytes.
        offset: usize,
        /// What is wrong with it (`NUL` or `not UTF-8`).
        why: &'static str,
    },
    /// A path from the control socket is absolute.
    #[error(
        "`{}` is an absolute path; a file named over the control socket must be relative to the scenario's directory",
        path.display()
    )]
    Absolute {
        /// The path, as given.
        path: PathBuf,
    },
    /// A path from the control socket contains a `..` component.
    #[error(
        "`{}` contains `..`; a file named over the control socket must be inside the scenario's directory",
        path.display()
    )]
    ParentDir {
        /// The path, as given.
        path: PathBuf,
    },
    /// A path from the control socket leads (through symlinks) outside the scenario's directory.
    #[error(
        "`{}` resolves to {}, outside the scenario's directory {}",
        path.display(), resolved.display(), base.display()
    )]
    Outside {
        /// The path, as given.
        path: PathBuf,
        /// Where it leads, canonical.
        resolved: PathBuf,
        /// The scenario's directory, canonical.
        base: PathBuf,
    },
}

/// A size for a message: MiB to one decimal, or bytes where that would not show it is over
/// `limit` (a file one byte over reads "64.0 MiB").
struct Size {
    bytes: u64,
    limit: u64,
}

impl fmt::Display for Size {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mib = self.bytes as f64 / MIB as f64;
        if self.bytes >= MIB && (mib * 10.0).round() > (self.limit as f64 / MIB as f64 * 10.0).round() {
            write!(f, "{mib:.1} MiB")
        } else {
            write!(f, "{} bytes", self.bytes)
        }
    }
}

/// Reads a whole input file of `kind` as text.
pub fn read_text(path: &Path, kind: FileKind) -> Result<String, FileError> {
    let file = open_regular(path)?;
    let limit = kind.limit();
    let size = file.metadata().map_err(|cause| FileError::Read { path: path.to_path_buf(), cause })?.len();
    if size > limit {
        return Err(FileError::TooLarge { path: path.to_path_buf(), size, kind });
    }
    // The size may change under us: read one byte past the limit to tell, and no more.
    let mut bytes = Vec::with_capacity(usize::try_from(size).unwrap_or(0).saturating_add(1));
    file.take(limit + 1)
        .read_to_end(&mut bytes)
        .map_err(|cause| FileError::Read { path: path.to_path_buf(), cause })?;
    if bytes.len() as u64 > limit {
        return Err(FileError::TooLarge { path: path.to_path_buf(), size: bytes.len() as u64, kind });
    }
    if let Some(offset) = bytes.iter().position(|&b| b == 0) {
        return Err(FileError::NotText { path: path.to_path_buf(), offset, why: "NUL" });
    }
    String::from_utf8(bytes).map_err(|e| FileError::NotText {
        path: path.to_path_buf(),
        offset: e.utf8_error().valid_up_to(),
        why: "not UTF-8",
    })
}

/// Opens `path` for reading without blocking and checks, on the open descriptor, that it is a
/// regular file.
fn open_regular(path: &Path) -> Result<File, FileError> {
    let file = OpenOptions::new()
        .read(true)
        // A FIFO's open would wait for a writer; a terminal must not become ours.
        .custom_flags(libc::O_NONBLOCK | libc::O_NOCTTY)
        .open(path)
        .map_err(|cause| FileError::Open { path: path.to_path_buf(), cause })?;
    let kind =
        file.metadata().map_err(|cause| FileError::Read { path: path.to_path_buf(), cause })?.file_type();
    if kind.is_file() {
        return Ok(file);
    }
    let what = if kind.is_dir() {
        "a directory"
    } else if kind.is_char_device() {
        "a character device"
    } else if kind.is_block_device() {
        "a block device"
    } else if kind.is_fifo() {
        "a FIFO"
    } else if kind.is_socket() {
        "a socket"
    } else {
        "an unknown kind of file"
    };
    Err(FileError::NotRegular { path: path.to_path_buf(), what })
}

/// The file `rel` names inside `base` (a scenario's directory), for a path from the control
/// socket: no absolute path, no `..`, and after following symlinks still inside `base`. The
/// result is the canonical path, so what is read is what was checked.
pub fn resolve_beneath(base: &Path, rel: &str) -> Result<PathBuf, FileError> {
    let path = Path::new(rel);
    if path.is_absolute() {
        return Err(FileError::Absolute { path: path.to_path_buf() });
    }
    if path.components().any(|c| c == Component::ParentDir) {
        return Err(FileError::ParentDir { path: path.to_path_buf() });
    }
    let base_dir = if base.as_os_str().is_empty() { Path::new(".") } else { base };
    let canonical =
        |p: &Path| p.canonicalize().map_err(|cause| FileError::Open { path: p.to_path_buf(), cause });
    let base = canonical(base_dir)?;
    let resolved = canonical(&base_dir.join(path))?;
    if !resolved.starts_with(&base) {
        return Err(FileError::Outside { path: path.to_path_buf(), resolved, base });
    }
    Ok(resolved)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("flinch-files-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn limits_leave_room_for_real_files() {
        assert!(FileKind::Bvh.limit() >= 64 * MIB && FileKind::Obj.limit() >= 64 * MIB);
        assert!(FileKind::Model.limit() >= 32 * MIB);
        assert!(FileKind::Toml.limit() >= MIB);
    }

    #[test]
    fn a_file_at_the_limit_is_read_and_one_byte_more_is_refused() {
        let dir = temp_dir("limit");
        let at = dir.join("at.toml");
        // Sparse: the size check comes first, so this reads 1 MiB of NULs at most.
        std::fs::File::create(&at).unwrap().set_len(FileKind::Toml.limit()).unwrap();
        let e = read_text(&at, FileKind::Toml).unwrap_err().to_string();
        assert!(e.ends_with("at.toml is not a text file (byte 0 is NUL)"), "{e}");
        let over = dir.join("over.toml");
        std::fs::File::create(&over).unwrap().set_len(FileKind::Toml.limit() + 1).unwrap();
        let e = read_text(&over, FileKind::Toml).unwrap_err().to_string();
        assert!(e.ends_with("over.toml is 1048577 bytes, over the 1 MiB limit for TOML files"), "{e}");
        let big = dir.join("big.bvh");
        std::fs::File::create(&big).unwrap().set_len(84_100_000).unwrap();
        let e = read_text(&big, FileKind::Bvh).unwrap_err().to_string();
        assert!(e.ends_with("big.bvh is 80.2 MiB, over the 64 MiB limit for BVH files"), "{e}");
        std::fs::write(dir.join("ok.toml"), "name = \"é\"\n").unwrap();
        assert_eq!(read_text(&dir.join("ok.toml"), FileKind::Toml).unwrap(), "name = \"é\"\n");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn devices_directories_and_binary_files_are_refused() {
        let e = read_text(Path::new("/dev/zero"), FileKind::Bvh).unwrap_err().to_string();
        assert_eq!(e, "/dev/zero is not a regular file (a character device)");
        let e = read_text(Path::new("/"), FileKind::Toml).unwrap_err().to_string();
        assert_eq!(e, "/ is not a regular file (a directory)");
        let dir = temp_dir("binary");
        std::fs::write(dir.join("b.obj"), b"v 0 0 0\n\xff\xfe secret\n").unwrap();
        let e = read_text(&dir.join("b.obj"), FileKind::Obj).unwrap_err().to_string();
        assert!(e.ends_with("b.obj is not a text file (byte 8 is not UTF-8)"), "{e}");
        let e = read_text(&dir.join("missing.obj"), FileKind::Obj).unwrap_err().to_string();
        assert!(e.starts_with("cannot open ") && e.contains("missing.obj: No such file"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn socket_paths_stay_beneath_the_base() {
        let dir = temp_dir("beneath");
        std::fs::create_dir_all(dir.join("base/sub")).unwrap();
        std::fs::write(dir.join("base/sub/a.obj"), "").unwrap();
        std::fs::write(dir.join("b.obj"), "").unwrap();
        std::os::unix::fs::symlink(dir.join("b.obj"), dir.join("base/out.obj")).unwrap();
        let base = dir.join("base");
        let ok = resolve_beneath(&base, "sub/a.obj").unwrap();
        assert_eq!(ok, base.canonicalize().unwrap().join("sub/a.obj"));
        let err = |rel: &str| resolve_beneath(&base, rel).unwrap_err();
        assert!(matches!(err("/etc/passwd"), FileError::Absolute { .. }));
        assert!(matches!(err("../b.obj"), FileError::ParentDir { .. }));
        assert!(matches!(err("sub/../../b.obj"), FileError::ParentDir { .. }));
        assert!(matches!(err("out.obj"), FileError::Outside { .. }));
        assert!(matches!(err("none.obj"), FileError::Open { .. }));
        std::fs::remove_dir_all(&dir).ok();
    }
}
