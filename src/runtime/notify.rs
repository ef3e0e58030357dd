//! Service-manager notifications (`sd_notify(3)`) through the `sd-notify` crate.
//!
//! Each call is a no-op when flinch was not started by a service manager (`NOTIFY_SOCKET`
//! unset). A call opens a datagram socket and allocates, so it belongs outside the tick; a
//! failure is worth a warning, not a stop.

use std::time::Duration;

use sd_notify::NotifyState;

const NOTIFY_SOCKET: &str = "NOTIFY_SOCKET";

/// Start-up is done (`READY=1`): for `Type=notify` units, systemd considers the service started.
pub fn ready() -> std::io::Result<()> {
    sd_notify::notify(&[NotifyState::Ready])
}

/// Keeps the service watchdog from firing (`WATCHDOG=1`).
pub fn watchdog() -> std::io::Result<()> {
    sd_notify::notify(&[NotifyState::Watchdog])
}

/// Shutdown has begun (`STOPPING=1`).
pub fn stopping() -> std::io::Result<()> {
    sd_notify::notify(&[NotifyState::Stopping])
}

/// The service watchdog's timeout (`WATCHDOG_USEC`, when `WATCHDOG_PID` is absent or ours), or
/// `None` without a service manager. Ping [`watchdog`] at least twice per period.
#[must_use]
pub fn watchdog_period() -> Option<Duration> {
    std::env::var_os(NOTIFY_SOCKET)?;
    sd_notify::watchdog_enabled()
}

#[cfg(test)]
mod tests {
    use super::*;

    use std::os::unix::net::UnixDatagram;

    /// The crate reads `NOTIFY_SOCKET` at each call, so the test points it at a socket of its
    /// own. All environment changes are in this one test, so none races another of ours.
    #[test]
    fn notifications_arrive_on_notify_socket() {
        let dir = std::env::temp_dir().join(format!("flinch-notify-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("notify.sock");
        let _ = std::fs::remove_file(&path);
        let server = UnixDatagram::bind(&path).unwrap();
        server.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        let recv = || {
            let mut buf = [0u8; 256];
            let n = server.recv(&mut buf).unwrap();
            String::from_utf8(buf[..n].to_vec()).unwrap()
        };

        // SAFETY: std serialises its own environment accesses, no other test in this crate
        // reads these variables, and nothing here reads the environment from C.
        unsafe {
            std::env::remove_var(NOTIFY_SOCKET);
            std::env::remove_var("WATCHDOG_USEC");
            std::env::remove_var("WATCHDOG_PID");
        }
        ready().unwrap();
        watchdog().unwrap();
        assert_eq!(watchdog_period(), None);

        // SAFETY: as above.
        unsafe {
            std::env::set_var(NOTIFY_SOCKET, &path);
            std::env::set_var("WATCHDOG_USEC", "2000000");
            std::env::set_var("WATCHDOG_PID", std::process::id().to_string());
        }
        ready().unwrap();
        assert_eq!(recv(), "READY=1\n");
        watchdog().unwrap();
        assert_eq!(recv(), "WATCHDOG=1\n");
        stopping().unwrap();
        assert_eq!(recv(), "STOPPING=1\n");
        assert_eq!(watchdog_period(), Some(Duration::from_secs(2)));

        // SAFETY: as above.
        unsafe {
            std::env::remove_var(NOTIFY_SOCKET);
            std::env::remove_var("WATCHDOG_USEC");
            std::env::remove_var("WATCHDOG_PID");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
