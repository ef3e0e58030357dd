//! The control socket end to end: a fake loop behind it, clients in front.

use super::client::socket_path_from;
use super::dir::runtime_dir_from;
use super::server::spawn_with;
use super::*;

use std::fs;
use std::io::{Read, Write};
use std::os::unix::fs::{FileTypeExt, PermissionsExt};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::thread;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender};

use crate::runtime::command::{CommandError, Envelope, MAX_LINE_BYTES, RequestContext};

use crate::runtime::command::{Outcome, Request, Status};
use crate::tick::Behaviors;

const STATUS: Status = Status {
    tick: 42,
    t_s: 0.042,
    rate_hz: 1000.0,
    behaviors: Behaviors(Behaviors::WALK.0 | Behaviors::REFLEX.0),
    estop: false,
    shutting_down: false,
    overruns: 1,
    dropped_samples: 0,
    read_faults: 3,
    consecutive_read_faults: 0,
    hazards: 1,
    min_hazard_distance_m: Some(0.25),
};
/// Generous bound for anything that should happen "at once".
const PATIENCE: Duration = Duration::from_secs(10);

/// A fresh directory under the system temp dir, removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new(name: &str) -> TempDir {
        static NEXT: AtomicUsize = AtomicUsize::new(0);
        let n = NEXT.fetch_add(1, Ordering::Relaxed);
        let path = std::env::temp_dir().join(format!("flinch-sock-{}-{n}-{name}", std::process::id()));
        let _ = fs::remove_dir_all(&path);
        TempDir(path)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = fs::remove_dir_all(&self.0);
    }
}

fn config() -> Arc<RequestContext> {
    Arc::new(RequestContext::new(
        crate::config::PuppetFile::default_puppet(None).unwrap().puppet,
        std::path::PathBuf::from("."),
    ))
}

/// Answers as the control loop would (Status, Done, or Refused for an unknown hazard) and
/// passes on every request it got.
fn fake_loop(capacity: usize) -> (Sender<Envelope>, Receiver<Request>) {
    let (to_loop, from_socket) = crossbeam_channel::bounded::<Envelope>(capacity);
    let (seen_tx, seen_rx) = crossbeam_channel::unbounded();
    thread::spawn(move || {
        for envelope in from_socket {
            let outcome = match &envelope.request {
                Request::Status => Outcome::Status(STATUS),
                _ => Outcome::Done,
            };
            let _ = seen_tx.send(envelope.request.clone());
            let _ = envelope.reply.try_send(outcome);
        }
    });
    (to_loop, seen_rx)
}

fn serve_fake(dir: &Path) -> (SocketServer, Receiver<Request>) {
    serve_fake_with(dir, SocketOptions::default())
}

fn serve_fake_with(dir: &Path, options: SocketOptions) -> (SocketServer, Receiver<Request>) {
    let (to_loop, seen) = fake_loop(32);
    (spawn_with(dir, config(), to_loop, options).unwrap(), seen)
}

const TOO_MANY: &str = "too many control connections (16 open): only estop, status and shutdown are \
                        served until one closes; try again later";

struct Client {
    stream: UnixStream,
    pending: Vec<u8>,
}

impl Client {
    fn connect(path: &Path) -> Client {
        let stream = UnixStream::connect(path).unwrap();
        stream.set_read_timeout(Some(PATIENCE)).unwrap();
        stream.set_write_timeout(Some(PATIENCE)).unwrap();
        Client { stream, pending: Vec::new() }
    }

    fn send(&mut self, bytes: &[u8]) {
        self.stream.write_all(bytes).unwrap();
    }

    /// The next reply line, without its newline; `None` at EOF.
    fn try_line(&mut self) -> Option<String> {
        loop {
            if let Some(i) = self.pending.iter().position(|&b| b == b'\n') {
                let line: Vec<u8> = self.pending.drain(..=i).collect();
                return Some(String::from_utf8(line[..i].to_vec()).unwrap());
            }
            let mut chunk = [0u8; 4096];
            match self.stream.read(&mut chunk) {
                Ok(0) => return None,
                Ok(n) => self.pending.extend_from_slice(&chunk[..n]),
                Err(e) if e.kind() == io::ErrorKind::ConnectionReset => return None,
                Err(e) => panic!("reading a reply: {e}"),
            }
        }
    }

    fn line(&mut self) -> String {
        self.try_line().expect("the server closed the connection")
    }

    fn ask(&mut self, line: &str) -> String {
        self.send(format!("{line}\n").as_bytes());
        self.line()
    }

    fn assert_status_works(&mut self) {
        let reply = self.ask(r#"{"cmd":"status"}"#);
        assert!(reply.starts_with(r#"{"ok":true,"status":{"tick":42,"#), "{reply}");
    }
}

fn error_line(e: &CommandError) -> String {
    Reply::from_error(e).to_line().trim_end().to_owned()
}

fn error_of(reply: &str) -> String {
    let v: serde_json::Value = serde_json::from_str(reply).unwrap();
    assert_eq!(v["ok"], false, "{reply}");
    v["error"].as_str().unwrap().to_owned()
}

fn mode(path: &Path) -> u32 {
    fs::metadata(path).unwrap().permissions().mode() & 0o7777
}

#[test]
fn directory_is_0700_and_socket_0600() {
    let tmp = TempDir::new("modes");
    let dir = tmp.0.join("a").join("ctl");
    let (server, _seen) = serve_fake(&dir);
    assert_eq!(server.path(), dir.join(SOCKET_NAME));
    assert_eq!(mode(&dir), 0o700);
    assert_eq!(mode(server.path()), 0o600);
    assert!(fs::symlink_metadata(server.path()).unwrap().file_type().is_socket());
    server.stop();

    // Served again from the directory it made: the directory is the same, the socket new.
    let (server, _seen) = serve_fake(&dir);
    assert_eq!(mode(&dir), 0o700);
    assert_eq!(mode(server.path()), 0o600);
}

#[test]
fn existing_directories_keep_their_mode_and_open_ones_are_refused() {
    let tmp = TempDir::new("existing");
    for (mode_bits, why) in [
        (0o1777, "group/others can write"),
        (0o770, "group/others can write"),
        (0o755, "group/others can enter"),
        (0o701, "group/others can enter"),
        (0o740, "group/others can list it"),
    ] {
        let dir = tmp.0.join(format!("d{mode_bits:o}"));
        fs::create_dir_all(&dir).unwrap();
        fs::set_permissions(&dir, fs::Permissions::from_mode(mode_bits)).unwrap();
        let (to_loop, _seen) = fake_loop(1);
        let e = spawn(&dir, config(), to_loop).map(|s| s.path().to_path_buf()).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!(
                "{} has mode {mode_bits:04o} ({why}): the control socket needs a directory only you \
                 can enter; choose another --socket-dir or chmod 700 it",
                dir.display()
            )
        );
        assert_eq!(mode(&dir), mode_bits, "the refused directory's mode is unchanged");
        assert!(!dir.join(SOCKET_NAME).exists());
    }
    // A private existing directory is used as it is.
    let private = tmp.0.join("private");
    fs::create_dir_all(&private).unwrap();
    fs::set_permissions(&private, fs::Permissions::from_mode(0o700)).unwrap();
    let (server, _seen) = serve_fake(&private);
    Client::connect(server.path()).assert_status_works();
    assert_eq!(mode(&private), 0o700);
}

#[test]
fn estop_status_and_shutdown_get_through_when_every_slot_is_held() {
    let tmp = TempDir::new("held");
    // Long enough that, were silent clients served one after another, the requests below
    // would time out behind them.
    let options = SocketOptions { overflow_read_timeout: 4 * PATIENCE, ..SocketOptions::default() };
    let (server, seen) = serve_fake_with(&tmp.0, options);
    let _held: Vec<Client> = (0..MAX_CONNECTIONS)
        .map(|_| {
            let mut c = Client::connect(server.path());
            c.assert_status_works();
            c
        })
        .collect();
    assert_eq!(seen.try_iter().count(), MAX_CONNECTIONS);
    // More silent clients beyond the limit than it keeps waiting: the oldest are pushed out.
    let _silent: Vec<Client> = (0..MAX_OVERFLOW + 8).map(|_| Client::connect(server.path())).collect();

    assert_eq!(request(server.path(), r#"{"cmd":"estop"}"#, PATIENCE).unwrap(), "{\"ok\":true}\n");
    assert!(matches!(seen.recv_timeout(PATIENCE), Ok(Request::Estop)));
    let status = request(server.path(), r#"{"cmd":"status"}"#, PATIENCE).unwrap();
    assert!(status.starts_with(r#"{"ok":true,"status":{"tick":42,"#), "{status}");
    assert!(matches!(seen.recv_timeout(PATIENCE), Ok(Request::Status)));
    assert_eq!(request(server.path(), r#"{"cmd":"shutdown"}"#, PATIENCE).unwrap(), "{\"ok\":true}\n");
    assert!(matches!(seen.recv_timeout(PATIENCE), Ok(Request::Shutdown)));

    // Anything else from beyond the limit is refused, and never reaches the loop.
    let mut extra = Client::connect(server.path());
    let e = error_of(&extra.ask(r#"{"cmd":"set_motion","motion":{"kind":"walk","period_s":1.5}}"#));
    assert_eq!(e, TOO_MANY);
    assert_eq!(extra.try_line(), None, "closed after its one line");
    assert!(seen.try_recv().is_err());
}

#[test]
fn client_reads_the_refusal_of_a_server_that_closes_without_reading() {
    let tmp = TempDir::new("refuser");
    fs::create_dir_all(&tmp.0).unwrap();
    let path = tmp.0.join(SOCKET_NAME);
    let listener = UnixListener::bind(&path).unwrap();
    let refusal = r#"{"ok":false,"error":"too many control connections (16 open)"}"#;
    let server = thread::spawn(move || {
        let (mut stream, _) = listener.accept().unwrap();
        stream.write_all(format!("{refusal}\n").as_bytes()).unwrap();
        // Closed unread: the client's write of more than a socket buffer then fails (EPIPE).
    });
    let padded = format!(r#"{{"cmd":"estop","pad":"{}"}}"#, "x".repeat(4 << 20));
    let reply = request(&path, &padded, PATIENCE).unwrap();
    assert_eq!(reply, format!("{refusal}\n"));
    server.join().unwrap();
}

#[test]
fn every_command_kind_round_trips() {
    let tmp = TempDir::new("kinds");
    let (server, seen) = serve_fake(&tmp.0);
    let mut client = Client::connect(server.path());
    let ok = r#"{"ok":true}"#;
    let stove = r#"{"name":"stove","kind":"heat","danger":0.8,
        "shape":{"type":"sphere","center":[0.3,1.0,0.3],"radius_m":0.1}}"#
        .replace('\n', " ");
    let cases: [(String, &str); 10] = [
        (r#"{"cmd":"estop"}"#.into(), ok),
        (r#"{"cmd":"reset"}"#.into(), ok),
        (r#"{"cmd":"set_motion","motion":{"kind":"walk","period_s":1.5}}"#.into(), ok),
        (format!(r#"{{"cmd":"add_hazard","hazard":{stove}}}"#), ok),
        (r#"{"cmd":"move_hazard","name":"stove","position":[0.2,1.1,0.4]}"#.into(), ok),
        (r#"{"cmd":"remove_hazard","name":"stove"}"#.into(), ok),
        (r#"{"cmd":"remove_hazard","name":"kettle"}"#.into(), r#"{"ok":false,"error":"no such hazard"}"#),
        (r#"{"cmd":"trigger","behavior":"scratch","side":"left"}"#.into(), ok),
        (r#"{"cmd":"trigger","behavior":"weight_shift"}"#.into(), ok),
        (r#"{"cmd":"shutdown"}"#.into(), ok),
    ];
    for (line, expected) in &cases {
        assert_eq!(client.ask(line), *expected, "{line}");
    }
    let status: serde_json::Value = serde_json::from_str(&client.ask(r#"{"cmd":"status"}"#)).unwrap();
    assert_eq!(status["ok"], true);
    assert_eq!(status["status"]["tick"], 42);
    assert_eq!(status["status"]["behaviors"], "walk+reflex");
    assert_eq!(status["status"]["min_hazard_distance_m"], 0.25);

    // Hazard commands are carried out on the socket's thread: the loop never sees them.
    let seen: Vec<Request> = seen.try_iter().collect();
    assert_eq!(seen.len(), cases.len() + 1 - 4, "{seen:?}");
    assert!(matches!(seen[0], Request::Estop));
    assert!(matches!(seen[1], Request::Reset));
    assert!(matches!(seen[2], Request::SetMotion(_)));
    assert!(matches!(
        seen[3],
        Request::Trigger {
            behavior: crate::runtime::command::IdleKind::Scratch,
            side: Some(crate::runtime::command::Side::Left)
        }
    ));
    assert!(matches!(
        seen[4],
        Request::Trigger { behavior: crate::runtime::command::IdleKind::WeightShift, side: None }
    ));
    assert!(matches!(seen[5], Request::Shutdown));
    assert!(matches!(seen[6], Request::Status));
}

#[test]
fn bad_lines_get_errors_and_the_connection_keeps_working() {
    let tmp = TempDir::new("bad");
    let (server, seen) = serve_fake(&tmp.0);
    let mut client = Client::connect(server.path());

    let e = error_of(&client.ask("{"));
    assert!(e.starts_with("not valid JSON for a command: "), "{e}");
    client.assert_status_works();

    let e = error_of(&client.ask(r#"{"cmd":"dance"}"#));
    assert!(e.starts_with("not valid JSON for a command: "), "{e}");
    assert!(e.contains("dance"), "{e}");
    client.assert_status_works();

    let hazard = r#"{"cmd":"add_hazard","hazard":{"name":"stove","kind":"heat","danger":2.0,"shape":{"type":"sphere","center":[0.3,1.0,0.3],"radius_m":0.1}}}"#;
    let e = error_of(&client.ask(hazard));
    assert!(e.starts_with("hazard.danger:"), "{e}");
    let e = error_of(&client.ask(r#"{"cmd":"trigger","behavior":"dance"}"#));
    assert!(e.starts_with("behavior:"), "{e}");
    client.assert_status_works();

    client.send(b"{\"cmd\":\"st\xff\xfeatus\"}\n");
    assert_eq!(error_of(&client.line()), "not valid JSON for a command: not valid UTF-8 (at byte 10)");
    client.assert_status_works();

    // 70 KiB without a newline until the end: answered, discarded, never buffered whole.
    let mut long = vec![b'x'; 70 * 1024];
    long.push(b'\n');
    client.send(&long);
    assert_eq!(client.line(), error_line(&CommandError::TooLong));
    client.assert_status_works();

    // The limit itself: MAX_LINE_BYTES is accepted, one more byte is not.
    let command = r#"{"cmd":"status"}"#;
    let at_limit = format!("{command}{}", " ".repeat(MAX_LINE_BYTES - command.len()));
    assert_eq!(at_limit.len(), MAX_LINE_BYTES);
    assert!(client.ask(&at_limit).starts_with(r#"{"ok":true,"status""#));
    assert_eq!(client.ask(&format!("{at_limit} ")), error_line(&CommandError::TooLong));
    client.assert_status_works();

    // A line in many small writes, then two lines in one write.
    for b in br#"{"cmd": "estop"}"#.iter().chain(b"\n") {
        client.send(std::slice::from_ref(b));
    }
    assert_eq!(client.line(), r#"{"ok":true}"#);
    client.send(b"{\"cmd\":\"reset\"}\n{\"cmd\":\"status\"}\n");
    assert_eq!(client.line(), r#"{"ok":true}"#);
    assert!(client.line().starts_with(r#"{"ok":true,"status""#));

    // Blank lines get no reply.
    client.send(b"\n  \r\n\t\n");
    client.assert_status_works();

    // Deep nesting is a parse error, not a stack overflow of the connection's thread.
    for depth in [127, 5000] {
        let nested = format!(r#"{{"cmd":"status","x":{}{}}}"#, "[".repeat(depth), "]".repeat(depth));
        let e = error_of(&client.ask(&nested));
        assert!(e.starts_with("not valid JSON for a command: "), "{e}");
    }
    client.assert_status_works();

    // None of the bad lines reached the loop.
    let seen: Vec<Request> = seen.try_iter().collect();
    assert!(seen.iter().all(|r| matches!(r, Request::Status | Request::Estop | Request::Reset)), "{seen:?}");
}

#[test]
fn unanswered_request_gives_no_answer_after_the_timeout() {
    let tmp = TempDir::new("mute");
    let (to_loop, from_socket) = crossbeam_channel::bounded::<Envelope>(4);
    // Keeps every envelope (and so its reply sender) but never answers.
    let mute = thread::spawn(move || from_socket.iter().collect::<Vec<_>>());
    let server = spawn(&tmp.0, config(), to_loop).unwrap();
    let mut client = Client::connect(server.path());
    let start = Instant::now();
    assert_eq!(client.ask(r#"{"cmd":"estop"}"#), error_line(&CommandError::NoAnswer));
    let waited = start.elapsed();
    assert!(waited >= ANSWER_TIMEOUT, "{waited:?}");
    assert!(waited < ANSWER_TIMEOUT + PATIENCE, "{waited:?}");
    server.stop();
    assert_eq!(mute.join().unwrap().len(), 1);
}

#[test]
fn dropped_request_gives_no_answer_at_once() {
    let tmp = TempDir::new("drop");
    let (to_loop, from_socket) = crossbeam_channel::bounded::<Envelope>(4);
    thread::spawn(move || from_socket.iter().for_each(drop));
    let server = spawn(&tmp.0, config(), to_loop).unwrap();
    let mut client = Client::connect(server.path());
    assert_eq!(client.ask(r#"{"cmd":"status"}"#), error_line(&CommandError::NoAnswer));
    assert_eq!(client.ask(r#"{"cmd":"status"}"#), error_line(&CommandError::NoAnswer));
}

#[test]
fn full_loop_channel_gives_busy() {
    let tmp = TempDir::new("busy");
    let (to_loop, _from_socket) = crossbeam_channel::bounded::<Envelope>(1);
    let (reply, _) = crossbeam_channel::bounded(1);
    to_loop.try_send(Envelope { request: Request::Status, reply }).unwrap();
    let server = spawn(&tmp.0, config(), to_loop).unwrap();
    let mut client = Client::connect(server.path());
    for _ in 0..3 {
        assert_eq!(client.ask(r#"{"cmd":"estop"}"#), error_line(&CommandError::Busy));
    }
}

#[test]
fn gone_loop_gives_no_answer_and_closes() {
    let tmp = TempDir::new("gone");
    let (to_loop, from_socket) = crossbeam_channel::bounded::<Envelope>(1);
    drop(from_socket);
    let server = spawn(&tmp.0, config(), to_loop).unwrap();
    let mut client = Client::connect(server.path());
    assert_eq!(client.ask(r#"{"cmd":"status"}"#), error_line(&CommandError::NoAnswer));
    assert_eq!(client.try_line(), None);
}

#[test]
fn stale_socket_is_replaced_and_a_live_one_refused() {
    let tmp = TempDir::new("stale");
    fs::create_dir_all(&tmp.0).unwrap();
    fs::set_permissions(&tmp.0, fs::Permissions::from_mode(0o700)).unwrap();
    let path = tmp.0.join(SOCKET_NAME);
    drop(UnixListener::bind(&path).unwrap());
    assert!(path.exists());
    let (server, _seen) = serve_fake(&tmp.0);
    Client::connect(server.path()).assert_status_works();

    let (to_loop, _seen2) = fake_loop(1);
    match spawn(&tmp.0, config(), to_loop) {
        Err(e @ SocketError::AlreadyRunning { .. }) => {
            assert_eq!(
                e.to_string(),
                format!(
                    "another flinch (pid {}) is running: it answers on {}",
                    std::process::id(),
                    path.display()
                )
            );
        }
        other => panic!("{other:?}"),
    }
    // The refused attempt left the running one alone.
    Client::connect(server.path()).assert_status_works();
    server.stop();

    fs::write(&path, "not a socket").unwrap();
    let (to_loop, _seen3) = fake_loop(1);
    assert!(matches!(spawn(&tmp.0, config(), to_loop), Err(SocketError::NotASocket { .. })));
}

#[test]
fn a_live_socket_names_the_pid_that_serves_it() {
    let tmp = TempDir::new("peer");
    fs::create_dir_all(&tmp.0).unwrap();
    fs::set_permissions(&tmp.0, fs::Permissions::from_mode(0o700)).unwrap();
    let path = tmp.0.join(SOCKET_NAME);
    // Served by this process: the message must name this process's pid.
    let _listener = UnixListener::bind(&path).unwrap();
    let (to_loop, _seen) = fake_loop(1);
    let e = spawn(&tmp.0, config(), to_loop).map(|s| s.path().to_path_buf()).unwrap_err();
    assert_eq!(
        e.to_string(),
        format!("another flinch (pid {}) is running: it answers on {}", std::process::id(), path.display())
    );
}

#[test]
fn directory_of_another_user_is_refused() {
    // SAFETY: geteuid touches no memory.
    if unsafe { libc::geteuid() } != 0 {
        // Only root can make a directory that belongs to someone else.
        return;
    }
    let tmp = TempDir::new("foreign");
    fs::create_dir_all(&tmp.0).unwrap();
    std::os::unix::fs::chown(&tmp.0, Some(65534), Some(65534)).unwrap();
    let (to_loop, _seen) = fake_loop(1);
    match spawn(&tmp.0, config(), to_loop) {
        Err(SocketError::ForeignDir { owner: 65534, .. }) => {}
        other => panic!("{other:?}"),
    }
    assert!(!tmp.0.join(SOCKET_NAME).exists());
}

#[test]
fn stop_removes_the_socket_and_closes_connections() {
    let tmp = TempDir::new("stop");
    let (server, _seen) = serve_fake(&tmp.0);
    let path = server.path().to_path_buf();
    let mut client = Client::connect(&path);
    client.assert_status_works();
    let mut idle = Client::connect(&path);
    server.stop();
    assert!(!path.exists());
    assert_eq!(client.try_line(), None);
    assert_eq!(idle.try_line(), None);
    assert!(UnixStream::connect(&path).is_err());

    // Dropping does the same, and the directory can be served again.
    let (server, _seen) = serve_fake(&tmp.0);
    Client::connect(&path).assert_status_works();
    drop(server);
    assert!(!path.exists());
}

#[test]
fn many_concurrent_clients() {
    let tmp = TempDir::new("many");
    let (server, seen) = serve_fake(&tmp.0);
    let clients: Vec<_> = (0..MAX_CONNECTIONS)
        .map(|i| {
            let path = server.path().to_path_buf();
            thread::spawn(move || {
                let mut client = Client::connect(&path);
                for j in 0..25 {
                    if (i + j) % 2 == 0 {
                        client.assert_status_works();
                    } else {
                        let reply = client.ask(&format!(r#"{{"cmd":"remove_hazard","name":"h{i}-{j}"}}"#));
                        assert_eq!(reply, r#"{"ok":false,"error":"no such hazard"}"#);
                    }
                }
            })
        })
        .collect();
    for c in clients {
        c.join().unwrap();
    }
    // The status requests reached the loop; the hazard removals were answered here.
    let statuses: usize = (0..MAX_CONNECTIONS).map(|i| (0..25).filter(|j| (i + j) % 2 == 0).count()).sum();
    assert_eq!(seen.try_iter().count(), statuses);
}

#[test]
fn connections_beyond_the_limit_get_one_line_and_a_silent_one_is_refused_in_time() {
    let tmp = TempDir::new("limit");
    let wait = Duration::from_millis(200);
    let options = SocketOptions { overflow_read_timeout: wait, ..SocketOptions::default() };
    let (server, seen) = serve_fake_with(&tmp.0, options);
    let mut open: Vec<Client> = (0..MAX_CONNECTIONS)
        .map(|_| {
            let mut c = Client::connect(server.path());
            c.assert_status_works();
            c
        })
        .collect();
    let start = Instant::now();
    let mut silent = Client::connect(server.path());
    assert_eq!(error_of(&silent.line()), TOO_MANY);
    assert!(start.elapsed() >= wait, "refused after {:?}, before its time", start.elapsed());
    assert_eq!(silent.try_line(), None);
    // One line each, then closed; status is served, other commands are not.
    let mut extra = Client::connect(server.path());
    extra.assert_status_works();
    assert_eq!(extra.try_line(), None);
    let mut extra = Client::connect(server.path());
    assert_eq!(error_of(&extra.ask(r#"{"cmd":"remove_hazard","name":"kettle"}"#)), TOO_MANY);
    assert_eq!(extra.try_line(), None);
    // A bad line gets its own error, a blank one is skipped.
    let mut extra = Client::connect(server.path());
    extra.send(b"\n\r\n");
    assert!(error_of(&extra.ask("{")).starts_with("not valid JSON for a command: "));
    for c in &mut open {
        c.assert_status_works();
    }
    assert_eq!(seen.try_iter().count(), 2 * MAX_CONNECTIONS + 1);

    // A closed connection frees its slot (once its thread has seen the close).
    drop(open.pop());
    let start = Instant::now();
    loop {
        let mut c = Client::connect(server.path());
        let reply = c.ask(r#"{"cmd":"remove_hazard","name":"kettle"}"#);
        if reply == r#"{"ok":false,"error":"no such hazard"}"# {
            break;
        }
        assert_eq!(error_of(&reply), TOO_MANY);
        assert!(start.elapsed() < PATIENCE, "the slot was never freed");
        thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn idle_connections_are_closed_and_free_their_slots() {
    let tmp = TempDir::new("idle");
    let idle = Duration::from_millis(300);
    let (to_loop, from_socket) = crossbeam_channel::bounded::<Envelope>(4);
    // Answers nothing: the e-stop below waits the whole ANSWER_TIMEOUT.
    thread::spawn(move || {
        let kept: Vec<Envelope> = from_socket.iter().collect();
        drop(kept);
    });
    let options = SocketOptions { idle_timeout: idle, ..SocketOptions::default() };
    let server = spawn_with(&tmp.0, config(), to_loop, options).unwrap();
    let idle_line = "no complete line for 0.3 s: closing the connection";

    let start = Instant::now();
    let mut silent: Vec<Client> = (0..MAX_CONNECTIONS - 2).map(|_| Client::connect(server.path())).collect();
    // Half a line is not a line.
    let mut partial = Client::connect(server.path());
    partial.send(br#"{"cmd":"#);
    // Time spent waiting for the loop's answer does not count as idle.
    let mut waiting = Client::connect(server.path());
    let asked = Instant::now();
    assert_eq!(waiting.ask(r#"{"cmd":"estop"}"#), error_line(&CommandError::NoAnswer));
    for c in silent.iter_mut().chain([&mut partial]) {
        assert_eq!(error_of(&c.line()), idle_line);
        assert_eq!(c.try_line(), None);
    }
    assert!(start.elapsed() >= idle, "closed after {:?}", start.elapsed());
    assert_eq!(error_of(&waiting.line()), idle_line);
    assert_eq!(waiting.try_line(), None);
    let waited = asked.elapsed();
    assert!(waited >= ANSWER_TIMEOUT + idle, "closed {waited:?} after asking");

    // Every slot is free again: a hazard command is served (the socket's own thread answers
    // it), not refused as beyond the limit.
    let mut c = Client::connect(server.path());
    assert_eq!(
        c.ask(r#"{"cmd":"remove_hazard","name":"kettle"}"#),
        r#"{"ok":false,"error":"no such hazard"}"#
    );
}

#[test]
fn client_request_gets_the_reply_line() {
    let tmp = TempDir::new("client");
    let (server, seen) = serve_fake(&tmp.0);
    let reply = request(server.path(), r#"{"cmd":"estop"}"#, PATIENCE).unwrap();
    assert_eq!(reply, "{\"ok\":true}\n");
    assert!(reply_ok(&reply));
    // Pretty-printed JSON is one command.
    let pretty = "{\n  \"cmd\": \"remove_hazard\",\n  \"name\": \"kettle\"\n}\n";
    let reply = request(server.path(), pretty, PATIENCE).unwrap();
    assert_eq!(reply, "{\"ok\":false,\"error\":\"no such hazard\"}\n");
    assert!(!reply_ok(&reply));
    assert!(!reply_ok("not json"));
    assert_eq!(seen.try_iter().count(), 1, "the hazard removal is answered on the socket's thread");
    let path = server.path().to_path_buf();
    server.stop();

    assert!(matches!(request(&path, r#"{"cmd":"status"}"#, PATIENCE), Err(CtlError::NotFound { .. })));
    drop(UnixListener::bind(&path).unwrap());
    assert!(matches!(request(&path, r#"{"cmd":"status"}"#, PATIENCE), Err(CtlError::Refused { .. })));
}

#[test]
fn client_times_out_on_a_silent_server() {
    let tmp = TempDir::new("silent");
    fs::create_dir_all(&tmp.0).unwrap();
    let path = tmp.0.join(SOCKET_NAME);
    // Accepts (by backlog) but never replies.
    let _listener = UnixListener::bind(&path).unwrap();
    match request(&path, r#"{"cmd":"status"}"#, Duration::from_millis(50)) {
        Err(e @ CtlError::Timeout { .. }) => {
            assert_eq!(e.to_string(), format!("no reply from {} within 50 ms", path.display()));
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn default_dir_and_socket_path_fallbacks() {
    let tmp = TempDir::new("paths");
    fs::create_dir_all(&tmp.0).unwrap();
    let xdg = || Some(tmp.0.clone().into_os_string());
    assert_eq!(runtime_dir_from(xdg()), Some(tmp.0.join("flinch")));
    assert_eq!(runtime_dir_from(None), None);
    assert_eq!(runtime_dir_from(Some("".into())), None);
    assert_eq!(runtime_dir_from(Some("relative".into())), None);
    let missing = tmp.0.join("missing").into_os_string();
    assert_eq!(runtime_dir_from(Some(missing)), None);

    let explicit = Path::new("/x/explicit.sock");
    assert_eq!(
        socket_path_from(Some(explicit), Some("/y/env.sock".into()), xdg()),
        Some(explicit.to_path_buf())
    );
    assert_eq!(socket_path_from(None, Some("/y/env.sock".into()), xdg()), Some(PathBuf::from("/y/env.sock")));
    // The runtime directory's socket only when it exists.
    assert_eq!(socket_path_from(None, Some("".into()), xdg()), None);
    assert_eq!(socket_path_from(None, None, None), None);
    let (server, _seen) = serve_fake(&tmp.0.join("flinch"));
    assert_eq!(socket_path_from(None, None, xdg()), Some(server.path().to_path_buf()));
}
