//! What a run must not let happen to others: an e-stop locked out by idle connections, an
//! existing directory's mode changed, two runs writing one run directory.

use std::collections::BTreeMap;
use std::io::Write;
use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

use crate::support::{root, stderr, temp_dir};

/// Generous deadline for things that should happen soon.
const PATIENCE: Duration = Duration::from_secs(30);

/// `flinch` with `args`, from the project root, without a runtime directory (so the socket's
/// default directory is the run directory).
fn flinch_cmd(args: &[&str]) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_flinch"));
    cmd.args(args).current_dir(root()).env_remove("XDG_RUNTIME_DIR").env_remove("FLINCH_SOCKET");
    cmd
}

fn flinch_out(args: &[&str]) -> Output {
    flinch_cmd(args).output().expect("run flinch")
}

/// Every file under `dir` with its bytes.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut files = BTreeMap::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        files.insert(path.clone(), std::fs::read(&path).unwrap());
    }
    files
}

fn mode(path: &Path) -> u32 {
    std::fs::metadata(path).unwrap().permissions().mode() & 0o7777
}

fn wait_for(path: &Path, child: &mut Child) {
    let deadline = Instant::now() + PATIENCE;
    while !path.exists() {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("flinch exited early ({status})");
        }
        assert!(Instant::now() < deadline, "{} never appeared", path.display());
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn wait_exit(child: &mut Child) -> std::process::ExitStatus {
    crate::support::wait_exit(child, PATIENCE)
}

/// `flinch run` of the default scenario for 60 s with its socket in `dir/sock` and its run
/// directory `dir/run`, once the socket is there: the child and the socket.
fn run_with_socket(dir: &Path) -> (Child, PathBuf) {
    let sock_dir = dir.join("sock");
    let mut child = flinch_cmd(&[
        "run",
        "--duration",
        "60",
        "--socket-dir",
        sock_dir.to_str().unwrap(),
        "--log",
        dir.join("run").to_str().unwrap(),
    ])
    .stdout(Stdio::null())
    .stderr(Stdio::null())
    .spawn()
    .unwrap();
    let socket = sock_dir.join("flinch.sock");
    wait_for(&socket, &mut child);
    (child, socket)
}

fn ctl(socket: &Path, json: &str) -> (Option<i32>, Value) {
    let out = flinch_out(&["ctl", "--socket", socket.to_str().unwrap(), json]);
    let reply = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("ctl {json}: {e}: stdout {:?}, {}", out.stdout, stderr(&out)));
    (out.status.code(), reply)
}

#[test]
fn ctl_prints_the_refusal_of_a_server_that_closes_at_once() {
    let dir = temp_dir("ctl-refused");
    let path = dir.join("flinch.sock");
    let listener = UnixListener::bind(&path).unwrap();
    let refusal = r#"{"ok":false,"error":"too many control connections (16 open)"}"#;
    const TRIES: usize = 20;
    // Refuses the way a full server does: one error line, closed without reading. Whether the
    // client's write comes before or after the close is a race; both must print the refusal.
    let server = std::thread::spawn(move || {
        for _ in 0..TRIES {
            let (mut stream, _) = listener.accept().unwrap();
            let _ = stream.write_all(format!("{refusal}\n").as_bytes());
        }
    });
    for _ in 0..TRIES {
        let out = flinch_out(&["ctl", "--socket", path.to_str().unwrap(), r#"{"cmd":"estop"}"#]);
        let err = stderr(&out);
        assert!(!err.contains("Broken pipe"), "{err}");
        assert_eq!(String::from_utf8_lossy(&out.stdout), format!("{refusal}\n"), "{err}");
        assert_eq!(err, "flinch: too many control connections (16 open)\n");
        assert_eq!(out.status.code(), Some(1));
    }
    server.join().unwrap();
}

#[test]
fn estop_gets_through_sixteen_idle_connections_and_a_second_flinch_is_refused() {
    let dir = temp_dir("lockout");
    let (sock_dir, log) = (dir.join("sock"), dir.join("run"));
    let (mut child, socket) = run_with_socket(&dir);
    // Sixteen clients that each asked once and then hold their connection open.
    let idle: Vec<UnixStream> = (0..16)
        .map(|_| {
            let mut s = UnixStream::connect(&socket).unwrap();
            s.set_read_timeout(Some(PATIENCE)).unwrap();
            s.write_all(b"{\"cmd\":\"status\"}\n").unwrap();
            let mut line = String::new();
            std::io::BufRead::read_line(&mut std::io::BufReader::new(&s), &mut line).unwrap();
            assert!(line.starts_with(r#"{"ok":true"#), "{line}");
            s
        })
        .collect();

    assert_eq!(ctl(&socket, r#"{"cmd":"estop"}"#), (Some(0), serde_json::json!({"ok": true})));
    let (code, status) = ctl(&socket, r#"{"cmd":"status"}"#);
    assert_eq!((code, &status["status"]["estop"]), (Some(0), &Value::Bool(true)), "{status}");
    let (code, refused) = ctl(&socket, r#"{"cmd":"reset"}"#);
    assert_eq!(code, Some(1));
    assert!(
        refused["error"].as_str().unwrap().starts_with("too many control connections (16 open)"),
        "{refused}"
    );

    // SIGUSR1 is the loop's now (it latches the e-stop), no longer the end of the process.
    // SAFETY: kill on our own child.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGUSR1) }, 0);
    assert_eq!(ctl(&socket, r#"{"cmd":"status"}"#).1["ok"], true, "flinch survived SIGUSR1");

    // A second flinch on the same socket names the one that is running.
    let other = flinch_out(&[
        "run",
        "--fast",
        "--duration",
        "0.5",
        "--socket-dir",
        sock_dir.to_str().unwrap(),
        "--log",
        dir.join("other").to_str().unwrap(),
    ]);
    assert_eq!(other.status.code(), Some(2), "{}", stderr(&other));
    assert!(
        stderr(&other).contains(&format!(
            "another flinch (pid {}) is running: it answers on {}",
            child.id(),
            socket.display()
        )),
        "{}",
        stderr(&other)
    );
    // And a second run into its run directory names it too, without touching it.
    let lock = log.join(".flinch.lock");
    assert_eq!(std::fs::read_to_string(&lock).unwrap(), format!("{}\n", child.id()));
    let clash =
        flinch_out(&["run", "--fast", "--duration", "0.5", "--no-socket", "--log", log.to_str().unwrap()]);
    assert_eq!(clash.status.code(), Some(2), "{}", stderr(&clash));
    assert!(
        stderr(&clash).contains(&format!(
            "run directory {} is in use by flinch pid {}; pass another --log",
            log.display(),
            child.id()
        )),
        "{}",
        stderr(&clash)
    );
    assert_eq!(std::fs::read_to_string(&lock).unwrap(), format!("{}\n", child.id()));

    assert_eq!(ctl(&socket, r#"{"cmd":"shutdown"}"#).1["ok"], true);
    assert_eq!(wait_exit(&mut child).code(), Some(0));
    drop(idle);
    // The run's own record, whole: every tick from 0, ended by the shutdown asked for.
    let csv = std::fs::read_to_string(log.join("trajectory.csv")).unwrap();
    for (k, row) in csv.lines().skip(1).enumerate() {
        assert_eq!(row.split(',').next(), Some(k.to_string().as_str()), "row {k}");
    }
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(log.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["shutdown"]["reason"], "requested");
}

#[test]
fn sigusr1_is_counted_for_the_loop() {
    let estops = flinch::runtime::daemon::register_estop_signal().unwrap();
    for _ in 0..2 {
        // SAFETY: raise delivers to this thread, whose handler (just registered) only counts.
        assert_eq!(unsafe { libc::raise(libc::SIGUSR1) }, 0);
    }
    assert_eq!(estops.load(std::sync::atomic::Ordering::SeqCst), 2);
}

#[test]
fn socket_directories_are_checked_never_chmodded() {
    let dir = temp_dir("sockdir");
    // A sticky world-writable directory (as /tmp) given as --socket-dir.
    let shared = dir.join("shared");
    std::fs::create_dir(&shared).unwrap();
    std::fs::set_permissions(&shared, std::fs::Permissions::from_mode(0o1777)).unwrap();
    let out = flinch_out(&[
        "run",
        "--fast",
        "--duration",
        "0.5",
        "--socket-dir",
        shared.to_str().unwrap(),
        "--log",
        dir.join("a").to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains(&format!(
            "{} has mode 1777 (group/others can write): the control socket needs a directory only you \
             can enter; choose another --socket-dir or chmod 700 it",
            shared.display()
        )),
        "{}",
        stderr(&out)
    );
    assert_eq!(mode(&shared), 0o1777);

    // A pre-made 0755 run directory, which would hold the socket: refused, left as it was.
    let premade = dir.join("premade");
    std::fs::create_dir(&premade).unwrap();
    std::fs::set_permissions(&premade, std::fs::Permissions::from_mode(0o755)).unwrap();
    let out = flinch_out(&["run", "--fast", "--duration", "0.5", "--log", premade.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("has mode 0755 (group/others can enter)"), "{}", stderr(&out));
    assert_eq!(mode(&premade), 0o755);

    // A run directory flinch makes for the socket is made private.
    let fresh = dir.join("fresh");
    let out = flinch_out(&["run", "--fast", "--duration", "0.5", "--log", fresh.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(stderr(&out).contains(&format!("control socket: {}", fresh.join("flinch.sock").display())));
    assert_eq!(mode(&fresh), 0o700);
}

#[test]
fn a_second_run_into_a_finished_run_directory_is_refused_and_changes_nothing() {
    let dir = temp_dir("twice").join("run");
    let first =
        flinch_out(&["run", "--fast", "--duration", "0.5", "--no-socket", "--log", dir.to_str().unwrap()]);
    assert!(first.status.success(), "{}", stderr(&first));
    let before = snapshot(&dir);
    // A different duration: had it written anything, the trajectories would differ.
    let second =
        flinch_out(&["run", "--fast", "--duration", "0.7", "--no-socket", "--log", dir.to_str().unwrap()]);
    assert_eq!(second.status.code(), Some(2), "{}", stderr(&second));
    assert_eq!(
        stderr(&second),
        format!(
            "flinch: run directory {} already exists (it holds scene.json, summary.json, \
             trajectory.csv, trajectory.mcap); pass another --log\n",
            dir.display()
        )
    );
    assert_eq!(snapshot(&dir), before, "the first run's files are untouched");
}

#[test]
fn sigusr1_latches_the_estop_of_a_running_loop() {
    let dir = temp_dir("usr1");
    let (mut child, socket) = run_with_socket(&dir);
    assert_eq!(ctl(&socket, r#"{"cmd":"status"}"#).1["status"]["estop"], false);
    // SAFETY: kill on our own child.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGUSR1) }, 0);
    let deadline = std::time::Instant::now() + PATIENCE;
    while ctl(&socket, r#"{"cmd":"status"}"#).1["status"]["estop"] != true {
        assert!(std::time::Instant::now() < deadline, "SIGUSR1 did not latch the e-stop");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    assert_eq!(ctl(&socket, r#"{"cmd":"shutdown"}"#).1["ok"], true);
    assert_eq!(wait_exit(&mut child).code(), Some(0));
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("run/summary.json")).unwrap()).unwrap();
    assert_eq!(summary["estop_events"]["events"][0]["type"], "estop", "{}", summary["estop_events"]);
}
