//! Taking a run directory: one run's, for as long as the run lasts.
//!
//! A run directory is taken before anything is written into it, and held until the run ends,
//! by an `flock` on [`LOCK_FILE`] inside it. The rule:
//!
//! - a directory that does not exist is made (`mkdir`; missing parents as usual);
//! - an empty one is taken: made beforehand by the user, or left by a run that stopped before
//!   recording (it then holds only an unlocked [`LOCK_FILE`]);
//! - one whose lock is held is refused, naming the pid that holds it;
//! - one holding anything else (a finished run) is refused, naming what it holds, and nothing
//!   is written into it, not even a lock file.
//!
//! Default names, `base/<UTC timestamp>`, are decided by `mkdir` itself, which fails if the
//! directory exists: two runs started in the same second get `…Z` and `…Z-2`.
//!
//! The lock file stays when the run ends: were it removed, a third run could lock a new file
//! while a second still held the old one.

use std::fs::{self, File};
use std::io;
use std::os::fd::AsRawFd;
use std::os::unix::fs::{DirBuilderExt, FileExt, MetadataExt, OpenOptionsExt};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError, Weak};
use std::time::{SystemTime, UNIX_EPOCH};

use super::{RecordError, utc_stamp};

/// The lock file in every run directory; it holds the pid of the run that took it.
pub const LOCK_FILE: &str = ".flinch.lock";
/// Where runs go by default, relative to the current directory.
pub const DEFAULT_BASE: &str = "runs";

/// Who may enter a run directory that flinch makes. An existing directory keeps its mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// As the umask allows.
    Shared,
    /// Its owner only (0700): it will hold the control socket.
    Private,
}

impl Access {
    fn mode(self) -> u32 {
        match self {
            Access::Shared => 0o777,
            Access::Private => 0o700,
        }
    }
}

/// A run directory taken by this process; the lock is released when the last handle goes.
#[derive(Debug)]
pub struct RunDir {
    held: Arc<Held>,
}

#[derive(Debug)]
struct Held {
    path: PathBuf,
    /// (device, inode) of the directory, to recognise it by any path that names it.
    id: (u64, u64),
    /// Open for the run's life: closing it releases the flock.
    _lock: File,
    /// Whether [`RunDir::hand_over`] has given it to a recorder.
    handed_over: AtomicBool,
}

/// Run directories this process holds. The daemon takes its run directory before opening the
/// bus; the loop, which has only the path, starts the recorder in it later.
static HELD: Mutex<Vec<Weak<Held>>> = Mutex::new(Vec::new());

impl RunDir {
    /// Takes the run directory `path`, as the module describes; a directory it makes is
    /// [`Access::Shared`].
    pub fn take(path: &Path) -> Result<RunDir, RecordError> {
        RunDir::take_as(path, Access::Shared)
    }

    /// [`RunDir::take`], making a missing directory with `access`.
    pub fn take_as(path: &Path, access: Access) -> Result<RunDir, RecordError> {
        make_parents(path)?;
        match fs::DirBuilder::new().mode(access.mode()).create(path) {
            Ok(()) => {}
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists => {
                if !fs::metadata(path).is_ok_and(|m| m.is_dir()) {
                    return Err(RecordError::NotADirectory { path: path.to_path_buf() });
                }
                // Looked at before anything is written: a directory that is not a run's, or a
                // finished run's, gets nothing from us.
                let entries = entries(path)?;
                if !entries.is_empty() {
                    return Err(match lock_holder(path) {
                        Some(pid) => RecordError::InUse { path: path.to_path_buf(), pid },
                        None => RecordError::Exists { path: path.to_path_buf(), entries },
                    });
                }
            }
            Err(source) => return Err(RecordError::CreateDir { path: path.to_path_buf(), source }),
        }
        lock(path)
    }

    /// A new run directory under `base` named by the current UTC time, `base/20261213T221530Z`,
    /// or `…Z-2`, `…Z-3` and so on if runs started in the same second took those.
    pub fn take_default(base: &Path) -> Result<RunDir, RecordError> {
        RunDir::take_default_as(base, Access::Shared)
    }

    /// [`RunDir::take_default`], making the directory with `access`.
    pub fn take_default_as(base: &Path, access: Access) -> Result<RunDir, RecordError> {
        let secs = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs());
        take_stamped(base, &utc_stamp(secs), access)
    }

    /// The directory.
    #[must_use]
    pub fn path(&self) -> &Path {
        &self.held.path
    }

    /// Another handle on the same taken directory (the lock lasts until every one is gone).
    pub(super) fn share(&self) -> RunDir {
        RunDir { held: Arc::clone(&self.held) }
    }

    /// The run directory at `path` that this process holds and has not handed over yet: the
    /// recorder's, given once.
    pub(super) fn hand_over(path: &Path) -> Option<RunDir> {
        let meta = fs::metadata(path).ok()?;
        let id = (meta.dev(), meta.ino());
        let held = HELD.lock().unwrap_or_else(PoisonError::into_inner);
        held.iter()
            .filter_map(Weak::upgrade)
            .find(|h| h.id == id && !h.handed_over.swap(true, Ordering::SeqCst))
            .map(|held| RunDir { held })
    }
}

fn take_stamped(base: &Path, stamp: &str, access: Access) -> Result<RunDir, RecordError> {
    fs::create_dir_all(base).map_err(|source| RecordError::CreateDir { path: base.join(stamp), source })?;
    let mut n = 1u32;
    loop {
        let path = if n == 1 { base.join(stamp) } else { base.join(format!("{stamp}-{n}")) };
        n += 1;
        match fs::DirBuilder::new().mode(access.mode()).create(&path) {
            Ok(()) => {}
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists => continue,
            Err(source) => return Err(RecordError::CreateDir { path, source }),
        }
        match lock(&path) {
            // Someone who named it (`--log`) took it between our mkdir and our lock.
            Err(RecordError::InUse { .. } | RecordError::Exists { .. }) => {}
            taken => return taken,
        }
    }
}

fn make_parents(path: &Path) -> Result<(), RecordError> {
    match path.parent().filter(|p| !p.as_os_str().is_empty()) {
        Some(parent) => fs::create_dir_all(parent)
            .map_err(|source| RecordError::CreateDir { path: path.to_path_buf(), source }),
        None => Ok(()),
    }
}

/// Locks the existing directory `path` and checks, under the lock, that it is still empty.
fn lock(path: &Path) -> Result<RunDir, RecordError> {
    let lock_path = path.join(LOCK_FILE);
    let lock_err = |source| RecordError::Lock { path: lock_path.clone(), source };
    let file = File::options()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .mode(0o644)
        .open(&lock_path)
        .map_err(lock_err)?;
    if !try_flock(&file).map_err(lock_err)? {
        return Err(RecordError::InUse { path: path.to_path_buf(), pid: read_pid(&file) });
    }
    // A run that ended between the caller's look and our lock has left its files.
    let entries = entries(path)?;
    if !entries.is_empty() {
        return Err(RecordError::Exists { path: path.to_path_buf(), entries });
    }
    file.set_len(0).map_err(lock_err)?;
    file.write_all_at(format!("{}\n", std::process::id()).as_bytes(), 0).map_err(lock_err)?;
    let meta = fs::metadata(path).map_err(lock_err)?;
    let held = Arc::new(Held {
        path: path.to_path_buf(),
        id: (meta.dev(), meta.ino()),
        _lock: file,
        handed_over: AtomicBool::new(false),
    });
    let mut all = HELD.lock().unwrap_or_else(PoisonError::into_inner);
    all.retain(|h| h.strong_count() > 0);
    all.push(Arc::downgrade(&held));
    Ok(RunDir { held })
}

/// `flock(LOCK_EX | LOCK_NB)`: false if another open file holds it.
fn try_flock(file: &File) -> io::Result<bool> {
    loop {
        // SAFETY: flock only acts on the open descriptor, which `file` keeps open.
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } == 0 {
            return Ok(true);
        }
        let e = io::Error::last_os_error();
        match e.kind() {
            io::ErrorKind::WouldBlock => return Ok(false),
            io::ErrorKind::Interrupted => {}
            _ => return Err(e),
        }
    }
}

/// Whether a run holds the lock of `dir`, found without creating anything: `Some(pid)` if it
/// does (`pid` when the lock file says).
fn lock_holder(dir: &Path) -> Option<Option<u32>> {
    let file = File::open(dir.join(LOCK_FILE)).ok()?;
    // Locked and released at once when free; `file` closes here.
    (!try_flock(&file).ok()?).then(|| read_pid(&file))
}

fn read_pid(file: &File) -> Option<u32> {
    let mut buf = [0u8; 16];
    let n = file.read_at(&mut buf, 0).ok()?;
    std::str::from_utf8(&buf[..n]).ok()?.trim().parse().ok()
}

/// What `dir` holds besides the lock file, sorted.
fn entries(dir: &Path) -> Result<Vec<String>, RecordError> {
    let read_err = |source| RecordError::ReadDir { path: dir.to_path_buf(), source };
    let mut names = Vec::new();
    for entry in fs::read_dir(dir).map_err(read_err)? {
        let name = entry.map_err(read_err)?.file_name().to_string_lossy().into_owned();
        if name != LOCK_FILE {
            names.push(name);
        }
    }
    names.sort();
    Ok(names)
}

/// Up to five names and how many more, for an error message.
pub(super) fn list_entries(entries: &[String]) -> String {
    const SHOWN: usize = 5;
    let mut text = entries.iter().take(SHOWN).map(String::as_str).collect::<Vec<_>>().join(", ");
    if entries.len() > SHOWN {
        text.push_str(&format!(" and {} more", entries.len() - SHOWN));
    }
    text
}

/// Who holds a lock, for an error message.
pub(super) fn holder(pid: Option<u32>) -> String {
    pid.map_or_else(|| "another flinch".to_owned(), |pid| format!("flinch pid {pid}"))
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeSet;
    use std::os::unix::fs::PermissionsExt;
    use std::sync::Barrier;

    use super::super::sample::Record;
    use super::super::{CSV_FILE, MCAP_FILE, RunWriter, spawn, synthetic};
    use super::*;

    fn temp_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("flinch-rundir-{}-{name}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        dir
    }

    fn mode(path: &Path) -> u32 {
        fs::metadata(path).unwrap().permissions().mode() & 0o7777
    }

    /// Every entry of `dir` with its bytes (none for a directory).
    fn snapshot(dir: &Path) -> Vec<(String, Vec<u8>)> {
        let mut files: Vec<_> = fs::read_dir(dir)
            .unwrap()
            .map(|e| {
                let path = e.unwrap().path();
                let bytes = if path.is_dir() { Vec::new() } else { fs::read(&path).unwrap() };
                (path.file_name().unwrap().to_string_lossy().into_owned(), bytes)
            })
            .collect();
        files.sort();
        files
    }

    /// Runs `take` on `n` threads released at once.
    fn at_once<T: Send + 'static>(n: usize, take: impl Fn() -> T + Send + Sync + 'static) -> Vec<T> {
        let barrier = Arc::new(Barrier::new(n));
        let take = Arc::new(take);
        let threads: Vec<_> = (0..n)
            .map(|_| {
                let (barrier, take) = (Arc::clone(&barrier), Arc::clone(&take));
                std::thread::spawn(move || {
                    barrier.wait();
                    take()
                })
            })
            .collect();
        threads.into_iter().map(|t| t.join().unwrap()).collect()
    }

    #[test]
    fn of_two_concurrent_takes_one_wins_and_the_other_touches_nothing() {
        let base = temp_dir("race");
        let me = std::process::id();
        for (k, premade) in [false, true].into_iter().enumerate() {
            let dir = base.join(format!("run{k}"));
            if premade {
                fs::create_dir_all(&dir).unwrap();
            }
            let path = dir.clone();
            let mut results = at_once(2, move || RunDir::take(&path));
            results.sort_by_key(Result::is_err);
            let (won, lost) = (results.remove(0), results.remove(0));
            let taken = won.unwrap_or_else(|e| panic!("neither take won: {e}"));
            let e = lost.unwrap_err();
            assert!(matches!(e, RecordError::InUse { .. }), "{e:?}");
            assert!(
                e.to_string().starts_with(&format!("run directory {} is in use by ", dir.display())),
                "{e}"
            );
            assert_eq!(fs::read_to_string(dir.join(LOCK_FILE)).unwrap(), format!("{me}\n"));

            // While the run writes, a third take is refused by pid and changes nothing.
            let mut writer = RunWriter::create(&taken).unwrap();
            writer.start(&synthetic::info(2)).unwrap();
            drop(writer);
            let before = snapshot(&dir);
            assert_eq!(
                RunDir::take(&dir).unwrap_err().to_string(),
                format!("run directory {} is in use by flinch pid {me}; pass another --log", dir.display())
            );
            assert_eq!(snapshot(&dir), before);
            // Once the run has ended, its files are in the way.
            drop(taken);
            assert_eq!(
                RunDir::take(&dir).unwrap_err().to_string(),
                format!(
                    "run directory {} already exists (it holds {CSV_FILE}, {MCAP_FILE}); pass another --log",
                    dir.display()
                )
            );
            assert_eq!(snapshot(&dir), before);
        }
        fs::remove_dir_all(base).unwrap();
    }

    #[test]
    fn fifty_default_takes_in_one_second_get_fifty_directories() {
        let base = temp_dir("fifty");
        let stamp = "20261213T221530Z";
        let at = base.clone();
        let taken: Vec<RunDir> = at_once(50, move || take_stamped(&at, stamp, Access::Shared))
            .into_iter()
            .map(Result::unwrap)
            .collect();
        let names: BTreeSet<String> =
            taken.iter().map(|d| d.path().file_name().unwrap().to_string_lossy().into_owned()).collect();
        let expected: BTreeSet<String> =
            std::iter::once(stamp.to_owned()).chain((2..=50).map(|n| format!("{stamp}-{n}"))).collect();
        assert_eq!(names, expected);
        drop(taken);
        // The real clock's name has the same shape.
        let now = RunDir::take_default(&base).unwrap();
        let name = now.path().file_name().unwrap().to_str().unwrap().to_owned();
        assert!(name.len() == 16 && name.starts_with("20") && name.ends_with('Z'), "{name}");
        drop(now);
        fs::remove_dir_all(base).unwrap();
    }

    #[test]
    fn a_directory_holding_something_else_gets_nothing_written() {
        let base = temp_dir("foreign");
        let dir = base.join("notes");
        fs::create_dir_all(dir.join("sub")).unwrap();
        for k in 0..6 {
            fs::write(dir.join(format!("n{k}.txt")), "mine").unwrap();
        }
        let before = snapshot(&dir);
        assert_eq!(
            RunDir::take(&dir).unwrap_err().to_string(),
            format!(
                "run directory {} already exists (it holds n0.txt, n1.txt, n2.txt, n3.txt, n4.txt and 2 \
                 more); pass another --log",
                dir.display()
            )
        );
        assert_eq!(snapshot(&dir), before);
        assert!(!dir.join(LOCK_FILE).exists());

        let file = base.join("file");
        fs::write(&file, "").unwrap();
        assert_eq!(
            RunDir::take(&file).unwrap_err().to_string(),
            format!("run directory {} exists and is not a directory", file.display())
        );
        fs::remove_dir_all(base).unwrap();
    }

    #[test]
    fn empty_directories_are_taken_and_keep_their_mode() {
        let base = temp_dir("empty");
        let premade = base.join("premade");
        fs::create_dir_all(&premade).unwrap();
        fs::set_permissions(&premade, fs::Permissions::from_mode(0o750)).unwrap();
        let taken = RunDir::take_as(&premade, Access::Private).unwrap();
        assert_eq!(mode(&premade), 0o750, "an existing directory keeps its mode");
        // A start that failed before recording leaves only the lock: the directory is free again.
        drop(taken);
        let again = RunDir::take(&premade).unwrap();
        assert_eq!(again.path(), premade);

        let private = base.join("a/b/private");
        let taken = RunDir::take_as(&private, Access::Private).unwrap();
        assert_eq!(mode(&private), 0o700);
        drop(taken);
        fs::remove_dir_all(base).unwrap();
    }

    #[test]
    fn the_recorder_gets_the_directory_this_process_took_once() {
        let base = temp_dir("handover");
        let dir = base.join("run");
        let taken = RunDir::take(&dir).unwrap();
        // By another path to the same directory.
        let (tx, recorder) = spawn(&base.join(".").join("run"), 4).unwrap();
        let e = spawn(&dir, 4).map(|_| ()).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!(
                "run directory {} is in use by flinch pid {}; pass another --log",
                dir.display(),
                std::process::id()
            )
        );
        tx.send(Record::Start(Box::new(synthetic::info(2)))).unwrap();
        drop(tx);
        recorder.finish().unwrap();
        drop(taken);
        assert!(matches!(spawn(&dir, 4).map(|_| ()), Err(RecordError::Exists { .. })));
        fs::remove_dir_all(base).unwrap();
    }
}
