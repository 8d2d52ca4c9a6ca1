//! Shared plumbing of the dcm daemons (`dcm-controller`, `dcm-ingest`, `dcm-bridge`):
//! - [`Lifecycle`]: the loops' one view of their supervisor — shutdown and reload requests in,
//!   readiness, watchdog and status out; [`DaemonLifecycle`] (signals + systemd) for the
//!   binaries, [`FlagLifecycle`] (flags) for running a loop as a library;
//! - [`Signals`]: SIGTERM/SIGINT request a clean shutdown, SIGHUP a reload (signal-hook flags;
//!   the loops poll them, nothing runs in signal context);
//! - [`SdNotify`]: systemd's notify protocol (`READY=1`, `WATCHDOG=1`, `STOPPING=1`,
//!   `STATUS=...`) over `$NOTIFY_SOCKET`, a no-op when not under systemd;
//! - [`init_logging`]: tracing to stderr, filtered by `RUST_LOG` (default `info`); [`main`]:
//!   the daemons' `main` around it (logging, the error line, the exit code);
//! - [`process`]: the other side of the same contract, for launchers (`dcm-stack`,
//!   `dcm-bench`, the end-to-end tests): finding the binaries, starting them, stopping them
//!   with SIGTERM and a timeout.

#![warn(missing_docs)]

mod lifecycle;
pub mod process;

pub use lifecycle::{DaemonLifecycle, FlagLifecycle, Lifecycle};

use std::os::unix::net::UnixDatagram;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Errors of the daemon plumbing.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// Installing a signal handler failed.
    #[error("installing signal handlers: {0}")]
    Signals(std::io::Error),
}

/// Shutdown and reload requests from signals. A [`Lifecycle`] without notifications (clones
/// share the flags: a helper thread can watch them too).
#[derive(Debug, Clone)]
pub struct Signals {
    term: Arc<AtomicBool>,
    hup: Arc<AtomicBool>,
}

impl Signals {
    /// Installs flags for SIGTERM, SIGINT (shutdown) and SIGHUP (reload).
    pub fn install() -> Result<Signals, DaemonError> {
        let term = Arc::new(AtomicBool::new(false));
        let hup = Arc::new(AtomicBool::new(false));
        for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
            signal_hook::flag::register(sig, Arc::clone(&term)).map_err(DaemonError::Signals)?;
        }
        signal_hook::flag::register(signal_hook::consts::SIGHUP, Arc::clone(&hup))
            .map_err(DaemonError::Signals)?;
        Ok(Signals { term, hup })
    }
}

impl Lifecycle for Signals {
    /// Set by SIGTERM and SIGINT.
    fn shutdown_flag(&self) -> &Arc<AtomicBool> {
        &self.term
    }

    /// True once per SIGHUP.
    fn take_reload(&self) -> bool {
        self.hup.swap(false, Ordering::Relaxed)
    }
}

/// systemd's notify socket (Type=notify services).
#[derive(Debug)]
pub struct SdNotify {
    sock: Option<(UnixDatagram, String)>,
    watchdog_every: Option<Duration>,
    last_watchdog: Instant,
}

impl SdNotify {
    /// Connects to `$NOTIFY_SOCKET` if set (abstract sockets start with `@`), and reads
    /// `$WATCHDOG_USEC`: watchdog pings are then due every half period.
    pub fn from_env() -> SdNotify {
        let sock = std::env::var("NOTIFY_SOCKET").ok().and_then(|path| {
            let s = UnixDatagram::unbound().ok()?;
            // Never let a stalled reader block a daemon's loop: a full queue drops the
            // notification instead.
            s.set_nonblocking(true).ok()?;
            Some((s, path))
        });
        let watchdog_every = std::env::var("WATCHDOG_USEC")
            .ok()
            .and_then(|v| v.parse::<u64>().ok())
            .filter(|&us| us > 0)
            .map(|us| Duration::from_micros(us / 2));
        SdNotify {
            sock,
            watchdog_every,
            last_watchdog: Instant::now(),
        }
    }

    /// True when running under systemd's notify protocol.
    pub fn enabled(&self) -> bool {
        self.sock.is_some()
    }

    /// Sends one notify message (errors are ignored: notification is best effort).
    pub fn notify(&self, msg: &str) {
        if let Some((sock, path)) = &self.sock {
            if let Some(name) = path.strip_prefix('@') {
                use std::os::linux::net::SocketAddrExt;
                if let Ok(addr) =
                    std::os::unix::net::SocketAddr::from_abstract_name(name.as_bytes())
                {
                    let _ = sock.send_to_addr(msg.as_bytes(), &addr);
                }
            } else {
                let _ = sock.send_to(msg.as_bytes(), path);
            }
        }
    }

    /// `READY=1` after start-up.
    pub fn ready(&self) {
        self.notify("READY=1");
    }

    /// `STOPPING=1` at shutdown.
    pub fn stopping(&self) {
        self.notify("STOPPING=1");
    }

    /// `WATCHDOG=1` if half the watchdog period has passed since the last one; call from
    /// the main loop (cheap when nothing is due).
    pub fn watchdog(&mut self) {
        if let Some(every) = self.watchdog_every
            && self.last_watchdog.elapsed() >= every
        {
            self.notify("WATCHDOG=1");
            self.last_watchdog = Instant::now();
        }
    }

    /// `STATUS=<text>` (shown by `systemctl status`).
    pub fn status(&self, text: &str) {
        self.notify(&format!("STATUS={text}"));
    }
}

/// tracing to stderr with `RUST_LOG` (default `info`).
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

/// The body of a daemon's `main` after its arguments are parsed: [`init_logging`], then `run`;
/// an error is logged and printed to stderr prefixed with `name` (`{:#}`: with its causes)
/// and makes the exit code a failure.
pub fn main<E: std::fmt::Display>(name: &str, run: impl FnOnce() -> Result<(), E>) -> ExitCode {
    init_logging();
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            eprintln!("{name}: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// A once-per-period trigger for summary lines.
#[derive(Debug)]
pub struct Every {
    period: Duration,
    next: Instant,
}

impl Every {
    /// Fires first one period from now.
    pub fn new(period: Duration) -> Every {
        Every {
            period,
            next: Instant::now() + period,
        }
    }

    /// True when the period has elapsed (then re-arms).
    pub fn due(&mut self) -> bool {
        let now = Instant::now();
        if now >= self.next {
            self.next = now + self.period;
            true
        } else {
            false
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn notify_reaches_a_socket_and_watchdog_is_rate_limited() {
        let dir = std::env::temp_dir().join(format!("dcm-notify-{}", std::process::id()));
        let _ = std::fs::create_dir_all(&dir);
        let path = dir.join("notify.sock");
        let _ = std::fs::remove_file(&path);
        let server = UnixDatagram::bind(&path).unwrap();
        server
            .set_read_timeout(Some(Duration::from_millis(500)))
            .unwrap();
        let n = SdNotify {
            sock: Some((UnixDatagram::unbound().unwrap(), path.display().to_string())),
            watchdog_every: Some(Duration::from_secs(3600)),
            last_watchdog: Instant::now(),
        };
        n.ready();
        let mut buf = [0u8; 64];
        let k = server.recv(&mut buf).unwrap();
        assert_eq!(&buf[..k], b"READY=1");
        let mut n = n;
        n.watchdog(); // not due for an hour: nothing sent
        server.set_nonblocking(true).unwrap();
        assert!(server.recv(&mut buf).is_err());
        n.watchdog_every = Some(Duration::ZERO);
        n.watchdog();
        server.set_nonblocking(false).unwrap();
        let k = server.recv(&mut buf).unwrap();
        assert_eq!(&buf[..k], b"WATCHDOG=1");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
