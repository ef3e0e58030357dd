//! Input files: every file flinch reads is a regular file under its kind's size limit, opened
//! without blocking; paths named over the control socket stay inside the scenario's directory;
//! an error about a file of the wrong kind quotes none of it.

use std::ffi::CString;
use std::os::unix::ffi::OsStrExt;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command as Process, Output, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use flinch::config::PuppetFile;
use flinch::runtime::command::{Command, CommandError, Outcome, Request, RequestContext};

use crate::support::{data_file, root, temp_dir};

/// Long enough for a debug build on a loaded machine; a blocking open never gets there.
const DEADLINE: Duration = Duration::from_secs(30);

/// Address space each child may use: an endless read fails against it in a second or two
/// instead of filling the machine's memory.
const CHILD_MEMORY_BYTES: libc::rlim_t = 3 << 30;

fn mkfifo(path: &Path) {
    let c = CString::new(path.as_os_str().as_bytes()).unwrap();
    // SAFETY: a valid NUL-terminated path.
    let rc = unsafe { libc::mkfifo(c.as_ptr(), 0o600) };
    assert_eq!(rc, 0, "mkfifo {}: {}", path.display(), std::io::Error::last_os_error());
}

/// A sparse file of `len` bytes: no disk used.
fn sparse(path: &Path, len: u64) {
    std::fs::File::create(path).unwrap().set_len(len).unwrap();
}

fn spawn(args: &[&str]) -> Child {
    let mut cmd = Process::new(env!("CARGO_BIN_EXE_flinch"));
    cmd.args(args).current_dir(root()).stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::piped());
    // SAFETY: setrlimit is async-signal-safe; nothing else runs between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            let limit = libc::rlimit { rlim_cur: CHILD_MEMORY_BYTES, rlim_max: CHILD_MEMORY_BYTES };
            if libc::setrlimit(libc::RLIMIT_AS, &limit) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    cmd.spawn().expect("start flinch")
}

/// Waits for a child until `deadline`; kills it and fails the test after that, so a
/// regression fails instead of hanging the suite.
fn finish(mut child: Child, args: &[&str], deadline: Instant) -> Output {
    loop {
        if child.try_wait().expect("wait for flinch").is_some() {
            return child.wait_with_output().expect("collect flinch's output");
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("flinch {args:?} did not finish within {DEADLINE:?}: killed");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Runs every command at once (each with its own deadline) and returns their outputs.
fn run_all(cases: &[Vec<String>]) -> Vec<(Vec<String>, Output)> {
    let deadline = Instant::now() + DEADLINE;
    let children: Vec<Child> =
        cases.iter().map(|args| spawn(&args.iter().map(String::as_str).collect::<Vec<_>>())).collect();
    cases
        .iter()
        .zip(children)
        .map(|(args, child)| {
            let a: Vec<&str> = args.iter().map(String::as_str).collect();
            (args.clone(), finish(child, &a, deadline))
        })
        .collect()
}

/// Each command exits with status 2 and says `message` on stderr; their stderr, in order.
fn assert_refused(cases: &[Vec<String>], message: &str) -> Vec<String> {
    let mut errors = Vec::new();
    for (args, out) in run_all(cases) {
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert_eq!(out.status.code(), Some(2), "flinch {args:?}: {err}");
        assert!(err.contains(message), "flinch {args:?} should say {message:?}: {err}");
        errors.push(err);
    }
    errors
}

fn args(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| (*s).to_owned()).collect()
}

fn path(p: &Path) -> String {
    p.to_string_lossy().into_owned()
}

/// `run` of a scenario on the fast simulator, logging into `dir`.
fn run_args(scenario: &Path, log: &Path, extra: &[&str]) -> Vec<String> {
    let mut a = args(&["run", &path(scenario), "--fast", "--no-socket", "--duration", "0.1", "--log"]);
    a.push(path(log));
    a.extend(args(extra));
    a
}

/// A scenario naming `puppet` (if any) and a mesh hazard of `mesh` (if any).
fn write_scenario(dir: &Path, name: &str, puppet: Option<&str>, mesh: Option<&str>) -> PathBuf {
    let mut text = format!("name = \"{name}\"\nduration_s = 0.1\n");
    if let Some(p) = puppet {
        text.push_str(&format!("puppet = {p:?}\n"));
    }
    if let Some(m) = mesh {
        text.push_str(&format!(
            "[[hazard]]\nname = \"mesh\"\ndanger = 0.5\nshape = {{ type = \"mesh\", file = {m:?} }}\n"
        ));
    }
    let file = dir.join(format!("{name}.toml"));
    std::fs::write(&file, text).unwrap();
    file
}

/// The default puppet with a `[body.mesh]` entry for the left hand.
fn write_mesh_puppet(dir: &Path, name: &str, mesh: &str) -> PathBuf {
    let text = std::fs::read_to_string(root().join("config/loa1-puppet.toml")).unwrap();
    let text = format!("{text}\n[body.mesh.l_hand]\nfile = {mesh:?}\n");
    let file = dir.join(format!("{name}.toml"));
    std::fs::write(&file, text).unwrap();
    file
}

#[test]
fn a_fifo_as_any_input_file_is_refused_promptly() {
    let dir = temp_dir("input-fifo");
    let fifo = dir.join("pipe");
    mkfifo(&fifo);
    let puppet_scenario = write_scenario(&dir, "fifo-puppet", Some("pipe"), None);
    let hazard_scenario = write_scenario(&dir, "fifo-hazard", None, Some("pipe"));
    let mesh_puppet = write_mesh_puppet(&dir, "mesh-puppet", "pipe");
    let cases = [
        args(&["check", &path(&fifo)]),
        args(&["check", "--skeleton", &path(&fifo)]),
        args(&["skeleton", &path(&fifo)]),
        args(&["check", &path(&mesh_puppet)]),
        run_args(&fifo, &dir.join("run-scenario"), &[]),
        run_args(&puppet_scenario, &dir.join("run-puppet"), &[]),
        run_args(&hazard_scenario, &dir.join("run-hazard"), &[]),
        args(&[
            "run",
            "--motion",
            &path(&fifo),
            "--fast",
            "--no-socket",
            "--log",
            &path(&dir.join("run-bvh")),
        ]),
    ];
    let errors = assert_refused(&cases, "pipe is not a regular file (a FIFO)");
    // A scenario's puppet that cannot be read is placed at the key naming it.
    assert!(errors[5].contains("fifo-puppet.toml:3:10: puppet: "), "{}", errors[5]);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn devices_and_directories_are_refused_as_not_regular_files() {
    let dir = temp_dir("input-dev");
    let log = |n: &str| path(&dir.join(n));
    let zero_cases = [
        args(&["check", "/dev/zero"]),
        args(&["check", "--skeleton", "/dev/zero"]),
        args(&["skeleton", "/dev/zero"]),
        args(&["run", "/dev/zero", "--fast", "--no-socket", "--log", &log("a")]),
        args(&["run", "--motion", "/dev/zero", "--fast", "--no-socket", "--log", &log("b")]),
        args(&["check", &path(&write_mesh_puppet(&dir, "zero-mesh", "/dev/zero"))]),
        run_args(&write_scenario(&dir, "zero-puppet", Some("/dev/zero"), None), &dir.join("c"), &[]),
        run_args(&write_scenario(&dir, "zero-hazard", None, Some("/dev/zero")), &dir.join("d"), &[]),
    ];
    assert_refused(&zero_cases, "/dev/zero is not a regular file (a character device)");
    let sub = dir.join("a-directory");
    std::fs::create_dir_all(&sub).unwrap();
    assert_refused(
        &[args(&["check", &path(&sub)]), args(&["skeleton", &path(&sub)])],
        "a-directory is not a regular file (a directory)",
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_sparse_file_just_over_its_kinds_limit_is_refused_naming_the_limit() {
    let dir = temp_dir("input-sparse");
    const MIB: u64 = 1 << 20;
    for (name, len) in [
        ("big.toml", MIB + 1),
        ("big.x3d", 32 * MIB + 1),
        ("big.bvh", 64 * MIB + 1),
        ("big.obj", 64 * MIB + 1),
    ] {
        sparse(&dir.join(name), len);
    }
    let toml = dir.join("big.toml");
    assert_refused(
        &[
            args(&["check", &path(&toml)]),
            run_args(&toml, &dir.join("a"), &[]),
            run_args(&write_scenario(&dir, "big-puppet", Some("big.toml"), None), &dir.join("b"), &[]),
        ],
        "big.toml is 1048577 bytes, over the 1 MiB limit for TOML files",
    );
    let model = path(&dir.join("big.x3d"));
    assert_refused(
        &[args(&["skeleton", &model]), args(&["check", "--skeleton", &model])],
        "big.x3d is 33554433 bytes, over the 32 MiB limit for X3D/VRML model files",
    );
    let bvh = path(&dir.join("big.bvh"));
    assert_refused(
        &[args(&["run", "--motion", &bvh, "--fast", "--no-socket", "--log", &path(&dir.join("c"))])],
        "big.bvh is 67108865 bytes, over the 64 MiB limit for BVH files",
    );
    assert_refused(
        &[
            args(&["check", &path(&write_mesh_puppet(&dir, "big-mesh", "big.obj"))]),
            run_args(&write_scenario(&dir, "big-hazard", None, Some("big.obj")), &dir.join("d"), &[]),
        ],
        "big.obj is 67108865 bytes, over the 64 MiB limit for OBJ files",
    );
    std::fs::remove_dir_all(&dir).ok();
}

// ---- the control socket's commands ----

fn context(base_dir: &Path) -> RequestContext {
    RequestContext::new(PuppetFile::default_puppet(None).unwrap().puppet, base_dir.to_path_buf())
}

fn add_mesh(file: &str) -> String {
    format!(
        r#"{{"cmd":"add_hazard","hazard":{{"name":"m","danger":0.5,"shape":{{"type":"mesh","file":{}}}}}}}"#,
        serde_json::to_string(file).unwrap()
    )
}

fn set_bvh(file: &str) -> String {
    format!(
        r#"{{"cmd":"set_motion","motion":{{"kind":"bvh","file":{}}}}}"#,
        serde_json::to_string(file).unwrap()
    )
}

/// Parses and validates a command line in a thread; fails the test if that takes longer than
/// the deadline (a blocking open), rather than hanging it.
fn request(ctx: &RequestContext, line: &str) -> Result<Request, CommandError> {
    let (tx, rx) = mpsc::channel();
    let (ctx, owned) = (ctx.clone(), line.to_owned());
    std::thread::spawn(move || {
        let _ = tx.send(Command::parse(&owned).and_then(|c| c.into_request(&ctx)));
    });
    rx.recv_timeout(DEADLINE).unwrap_or_else(|_| panic!("{line} did not return within {DEADLINE:?}"))
}

fn refusal(ctx: &RequestContext, line: &str) -> String {
    match request(ctx, line) {
        Ok(r) => panic!("{line} was accepted: {r:?}"),
        Err(e) => e.to_string(),
    }
}

/// `base/` with a mesh and a clip (and one in `base/sub/`), `outside/` beside it with the same
/// files, and symlinks from `base/` to both.
fn socket_dirs(name: &str) -> (PathBuf, PathBuf) {
    let dir = temp_dir(name);
    let (base, outside) = (dir.join("base"), dir.join("outside"));
    for d in [&base, &base.join("sub"), &outside] {
        std::fs::create_dir_all(d).unwrap();
        std::fs::copy(root().join("tests/data/hazards/tetrahedron.obj"), d.join("tetra.obj")).unwrap();
    }
    for d in [&base, &outside] {
        std::fs::copy(data_file("bvh/cmu_02_walk.bvh"), d.join("walk.bvh")).unwrap();
    }
    std::os::unix::fs::symlink(outside.join("tetra.obj"), base.join("out.obj")).unwrap();
    std::os::unix::fs::symlink(outside.join("walk.bvh"), base.join("out.bvh")).unwrap();
    std::os::unix::fs::symlink(&outside, base.join("out-dir")).unwrap();
    std::os::unix::fs::symlink(base.join("sub/tetra.obj"), base.join("in.obj")).unwrap();
    (base, outside)
}

#[test]
fn socket_paths_resolve_inside_the_scenarios_directory_only() {
    let (base, outside) = socket_dirs("input-socket-paths");
    let ctx = context(&base);
    for ok in ["tetra.obj", "sub/tetra.obj", "./sub/tetra.obj", "in.obj"] {
        // A fresh context each: the hazard is added (its name is free).
        let added = request(&context(&base), &add_mesh(ok));
        assert!(matches!(added, Ok(Request::Answered(Outcome::Done))), "{ok}: {added:?}");
    }
    assert!(matches!(request(&ctx, &set_bvh("walk.bvh")), Ok(Request::SetMotion(_))));
    let absolute = path(&base.join("tetra.obj"));
    let cases = [
        (absolute.as_str(), "is an absolute path"),
        ("../outside/tetra.obj", "contains `..`"),
        ("sub/../tetra.obj", "contains `..`"),
        ("out.obj", "outside the scenario's directory"),
        ("out-dir/tetra.obj", "outside the scenario's directory"),
    ];
    for (file, message) in cases {
        let e = refusal(&ctx, &add_mesh(file));
        assert!(e.starts_with("hazard.shape.file: ") && e.contains(message), "{file}: {e}");
    }
    let absolute = path(&base.join("walk.bvh"));
    let cases = [
        (absolute.as_str(), "is an absolute path"),
        ("../outside/walk.bvh", "contains `..`"),
        ("out.bvh", "outside the scenario's directory"),
        ("out-dir/walk.bvh", "outside the scenario's directory"),
    ];
    for (file, message) in cases {
        let e = refusal(&ctx, &set_bvh(file));
        assert!(e.starts_with("motion.file: ") && e.contains(message), "{file}: {e}");
    }
    std::fs::remove_dir_all(base.parent().unwrap()).ok();
    let _ = outside;
}

#[test]
fn the_built_in_scenarios_socket_files_are_relative_to_the_current_directory() {
    // Not the source tree's config/scenarios, which need not exist where flinch runs.
    let scenario = flinch::config::scenario::Scenario::default_scenario(None).unwrap();
    assert_eq!(scenario.base_dir, Path::new("."));
}

#[test]
fn socket_files_that_are_fifos_or_devices_are_refused_promptly() {
    let (base, _) = socket_dirs("input-socket-fifo");
    mkfifo(&base.join("pipe"));
    std::os::unix::fs::symlink("/dev/zero", base.join("zero")).unwrap();
    let ctx = context(&base);
    for line in [add_mesh("pipe"), set_bvh("pipe")] {
        let e = refusal(&ctx, &line);
        assert!(e.contains("is not a regular file (a FIFO)"), "{line}: {e}");
    }
    // A symlink out to a device is refused by where it points, before it is opened.
    for line in [add_mesh("zero"), set_bvh("zero")] {
        let e = refusal(&ctx, &line);
        assert!(e.contains("outside the scenario's directory"), "{line}: {e}");
    }
    std::fs::remove_dir_all(base.parent().unwrap()).ok();
}

#[test]
fn a_file_of_the_wrong_kind_is_refused_without_quoting_it() {
    let (base, _) = socket_dirs("input-wrong-kind");
    let secret = "XYZZY-secret:hunter2:0:0:root:/root:/bin/bash\nroot:x:0:0:root:/root:/bin/bash\n";
    std::fs::write(base.join("notes.bvh"), secret).unwrap();
    std::fs::write(base.join("notes.obj"), secret).unwrap();
    // OBJ-looking statements with secret words in them.
    std::fs::write(base.join("face.obj"), "v 0 0 0\nv XYZZY-secret 0 0\n").unwrap();
    std::fs::write(base.join("index.obj"), "v 0 0 0\nf 1 XYZZY-secret 1\n").unwrap();
    std::fs::write(base.join("binary.bvh"), b"HIERARCHY\n\xff\xfe XYZZY-secret\n").unwrap();
    let ctx = context(&base);
    let cases = [
        (set_bvh("notes.bvh"), "not a BVH file (it does not start with HIERARCHY)"),
        (set_bvh("binary.bvh"), "is not a text file"),
        (add_mesh("notes.obj"), "not an OBJ file (line 1 is not an OBJ statement)"),
        (add_mesh("face.obj"), "face.obj:2: vertex coordinate 1 is not a number"),
        (add_mesh("index.obj"), "index.obj:2: face index 2 is not an integer"),
    ];
    for (line, message) in cases {
        let e = refusal(&ctx, &line);
        assert!(e.contains(message), "{line}: {e}");
        for word in ["XYZZY", "hunter2", "bin/bash"] {
            assert!(!e.contains(word), "{line}: the error quotes the file: {e}");
        }
    }
    // The same through the command line.
    std::fs::write(base.join("notes.wrl"), secret).unwrap();
    std::fs::write(base.join("notes.x3d"), secret).unwrap();
    std::fs::write(base.join("notes.toml"), secret).unwrap();
    let b = |f: &str| path(&base.join(f));
    let cli = [
        (args(&["skeleton", &b("notes.wrl")]), "not a VRML97 file"),
        (args(&["skeleton", &b("notes.x3d")]), "not an X3D file"),
        (args(&["check", &b("notes.toml")]), "TOML syntax error"),
        (
            args(&["run", "--motion", &b("notes.bvh"), "--fast", "--no-socket", "--log", &b("r")]),
            "not a BVH file",
        ),
    ];
    let outs = run_all(&cli.iter().map(|(a, _)| a.clone()).collect::<Vec<_>>());
    for ((args, out), (_, message)) in outs.into_iter().zip(&cli) {
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(message), "{args:?}: {err}");
        for word in ["XYZZY", "hunter2", "bin/bash"] {
            assert!(!err.contains(word), "{args:?}: the error quotes the file: {err}");
        }
    }
    std::fs::remove_dir_all(base.parent().unwrap()).ok();
}

#[test]
fn a_missing_mesh_is_reported_once_at_its_key_before_the_run_starts() {
    let dir = temp_dir("input-missing-mesh");
    let scenario = write_scenario(&dir, "no-mesh", None, Some("missing.obj"));
    let puppet = write_mesh_puppet(&dir, "no-mesh-puppet", "missing-hand.obj");
    let with_puppet = write_scenario(&dir, "no-hand", Some("no-mesh-puppet.toml"), None);
    let log = dir.join("run");
    let errors = assert_refused(
        &[
            run_args(&scenario, &log, &[]),
            args(&["check", &path(&puppet)]),
            run_args(&with_puppet, &log, &[]),
        ],
        "No such file",
    );
    // `shape = { type = "mesh", file = "missing.obj" }` is line 6; the file name at column 33.
    assert!(errors[0].contains("no-mesh.toml:6:33: hazard[0].shape.file: "), "{}", errors[0]);
    assert_eq!(errors[0].matches("missing.obj").count(), 1, "{}", errors[0]);
    assert_eq!(errors[0].matches("No such file").count(), 1, "{}", errors[0]);
    for e in &errors[1..] {
        assert!(e.contains("no-mesh-puppet.toml:") && e.contains(": body.mesh.l_hand.file: "), "{e}");
        assert_eq!(e.matches("missing-hand.obj").count(), 1, "{e}");
        assert_eq!(e.matches("No such file").count(), 1, "{e}");
    }
    assert!(!log.exists(), "the scenario is refused before a run directory is made");
    std::fs::remove_dir_all(&dir).ok();
}
