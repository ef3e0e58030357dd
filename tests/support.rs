//! Helpers shared by the integration tests.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

/// The project root.
pub fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// A file of the repository's real test data (`data/...`, see `data/README.md`).
pub fn data_file(rel: &str) -> PathBuf {
    root().join("data").join(rel)
}

/// Runs the `flinch` binary with `args` from the project root.
pub fn flinch(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_flinch")).args(args).current_dir(root()).output().expect("run flinch")
}

/// Runs `flinch`, expects success, and parses its stdout as JSON.
pub fn flinch_json(args: &[&str]) -> serde_json::Value {
    let out = flinch(args);
    assert!(out.status.success(), "flinch {args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!("flinch {args:?} printed invalid JSON ({e}): {}", String::from_utf8_lossy(&out.stdout))
    })
}

/// A small deterministic generator (xorshift64*), so tests need no RNG crate.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed.max(1))
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// Uniform in [lo, hi].
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// The Python interpreter of the test venv (set by scripts/test.sh).
pub fn python() -> String {
    std::env::var("FLINCH_PYTHON").unwrap_or_else(|_| {
        panic!("FLINCH_PYTHON is not set: run the tests with scripts/test.sh, which creates the Python venv")
    })
}

/// A `flinch sim --pty` server, killed on drop.
pub struct SimServer {
    pub child: std::process::Child,
    pub path: PathBuf,
    /// Every bus's pty, in bus order (`path` is the first).
    pub paths: Vec<PathBuf>,
}

impl SimServer {
    /// Starts `flinch sim --pty` with extra arguments and waits for its path.
    pub fn start(extra: &[&str]) -> SimServer {
        SimServer::start_buses(1, extra)
    }

    /// Starts `flinch sim --pty` with extra arguments that give its puppet `buses` buses and
    /// waits for their paths, one a line.
    pub fn start_buses(buses: usize, extra: &[&str]) -> SimServer {
        use std::io::BufRead;
        let mut child = Command::new(env!("CARGO_BIN_EXE_flinch"))
            .args(["sim", "--pty"])
            .args(extra)
            .current_dir(root())
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("start flinch sim --pty");
        let mut stdout = std::io::BufReader::new(child.stdout.take().unwrap());
        let mut paths = Vec::new();
        for _ in 0..buses {
            let mut line = String::new();
            stdout.read_line(&mut line).expect("read the pty path");
            let path = PathBuf::from(line.trim());
            assert!(path.exists(), "flinch sim printed {line:?}");
            paths.push(path);
        }
        SimServer { child, path: paths[0].clone(), paths }
    }
}

impl Drop for SimServer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A fresh empty directory under the system temp dir.
pub fn temp_dir(name: &str) -> PathBuf {
    // Unique per call: tests running at once may ask for the same name (two tests running one
    // shipped scenario once clobbered each other's run directory).
    static CALLS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let call = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("flinch-test-{name}-{}-{call}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A run's `trajectory.csv`, split into cells.
pub struct Csv {
    pub header: Vec<String>,
    pub rows: Vec<Vec<String>>,
}

impl Csv {
    pub fn read(path: &Path) -> Csv {
        let text = std::fs::read_to_string(path).unwrap();
        let mut lines = text.lines();
        let header = lines.next().unwrap().split(',').map(str::to_owned).collect();
        let rows = lines.map(|l| l.split(',').map(str::to_owned).collect()).collect();
        Csv { header, rows }
    }

    pub fn col(&self, name: &str) -> usize {
        self.header.iter().position(|h| h == name).unwrap_or_else(|| panic!("no column {name}"))
    }
}

/// A run's `summary.json`.
pub fn summary(dir: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

/// `flinch run --fast --no-socket --log DIR ARGS`.
pub fn run_fast(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_flinch"))
        .args(["run", "--fast", "--no-socket", "--log"])
        .arg(dir)
        .args(args)
        .current_dir(root())
        .output()
        .unwrap()
}

/// [`run_fast`], which must succeed.
pub fn run_fast_ok(dir: &Path, args: &[&str]) {
    let out = run_fast(dir, args);
    assert!(out.status.success(), "flinch run failed: {}", String::from_utf8_lossy(&out.stderr));
}

/// Starts `flinch run ARGS` (stdout discarded, stderr piped).
pub fn spawn_run(args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_flinch"))
        .arg("run")
        .args(args)
        .current_dir(root())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Waits for a child to exit, failing the test after `limit`.
pub fn wait_exit(child: &mut Child, limit: Duration) -> std::process::ExitStatus {
    let deadline = Instant::now() + limit;
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        assert!(Instant::now() < deadline, "flinch did not exit within {limit:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Waits until the run's CSV has at least `rows` data rows.
pub fn wait_rows(csv: &Path, rows: usize, child: &mut Child) {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let n = std::fs::read_to_string(csv).map(|t| t.lines().count()).unwrap_or(0);
        if n > rows {
            return;
        }
        if let Some(status) = child.try_wait().unwrap() {
            let mut err = String::new();
            let _ = std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err);
            panic!("flinch exited early ({status}): {err}");
        }
        assert!(Instant::now() < deadline, "the run did not record {rows} rows");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Sends `sig` to a child.
pub fn signal(child: &Child, sig: i32) {
    // SAFETY: kill on our own child.
    unsafe {
        libc::kill(child.id() as i32, sig);
    }
}

/// The default puppet with `safety` lines added to a `[safety]` table, written to `dir`.
pub fn puppet_with(dir: &Path, safety: &str) -> PathBuf {
    let text =
        flinch::config::DEFAULT_PUPPET_TOML.replacen("[bus]", &format!("[safety]\n{safety}\n[bus]"), 1);
    let path = dir.join("puppet.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// A command's stderr as text.
pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// The summary's fault events of `kind`.
pub fn faults_of<'a>(s: &'a serde_json::Value, kind: &str) -> Vec<&'a serde_json::Value> {
    s["fault_events"]["events"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["type"] == "fault" && e["kind"] == kind)
        .collect()
}

/// The summary's `reconnected` events.
pub fn reconnections(s: &serde_json::Value) -> Vec<&serde_json::Value> {
    s["fault_events"]["events"].as_array().unwrap().iter().filter(|e| e["type"] == "reconnected").collect()
}
