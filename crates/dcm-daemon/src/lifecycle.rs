//! How a daemon's loop learns it should stop or reload, and tells its supervisor how it is
//! doing. [`DaemonLifecycle`] is the real one (signals + systemd notify); [`FlagLifecycle`] is
//! driven by flags, for running a daemon's loop as a library (tests, embedding).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use crate::{DaemonError, SdNotify, Signals};

/// A daemon loop's view of its supervisor: shutdown and reload requests in, readiness,
/// watchdog pings and status out.
pub trait Lifecycle {
    /// The shutdown flag itself, for waits that a shutdown must cut short (a sleep that
    /// polls it).
    fn shutdown_flag(&self) -> &Arc<AtomicBool>;

    /// True once the daemon should stop.
    fn shutdown_requested(&self) -> bool {
        self.shutdown_flag().load(Ordering::Relaxed)
    }

    /// Requests the shutdown from inside the process (e.g. to end helper threads).
    fn request_shutdown(&self) {
        self.shutdown_flag().store(true, Ordering::Relaxed);
    }

    /// True once per reload request (SIGHUP); reading it clears it.
    fn take_reload(&self) -> bool;

    /// The daemon is up (`READY=1`).
    fn ready(&mut self) {}

    /// Called from every loop iteration (`WATCHDOG=1` when due).
    fn watchdog(&mut self) {}

    /// The daemon is shutting down (`STOPPING=1`).
    fn stopping(&mut self) {}

    /// A short status text (`STATUS=...`).
    fn status(&mut self, _text: &str) {}
}

/// SIGTERM/SIGINT/SIGHUP via [`Signals`], systemd notifications via [`SdNotify`].
#[derive(Debug)]
pub struct DaemonLifecycle {
    signals: Signals,
    notify: SdNotify,
}

impl DaemonLifecycle {
    /// Installs the signal flags ([`Signals::install`]) and connects to systemd's notify socket
    /// when there is one ([`SdNotify::from_env`]).
    pub fn install() -> Result<Self, DaemonError> {
        Ok(Self::new(Signals::install()?, SdNotify::from_env()))
    }

    /// Wraps installed signal flags and the notify socket.
    pub fn new(signals: Signals, notify: SdNotify) -> Self {
        Self { signals, notify }
    }

    /// The signal flags, for a helper thread that watches them too (they are shared).
    pub fn signals(&self) -> &Signals {
        &self.signals
    }
}

impl Lifecycle for DaemonLifecycle {
    fn shutdown_flag(&self) -> &Arc<AtomicBool> {
        self.signals.shutdown_flag()
    }

    fn take_reload(&self) -> bool {
        self.signals.take_reload()
    }

    fn ready(&mut self) {
        self.notify.ready();
    }

    fn watchdog(&mut self) {
        self.notify.watchdog();
    }

    fn stopping(&mut self) {
        self.notify.stopping();
    }

    fn status(&mut self, text: &str) {
        self.notify.status(text);
    }
}

/// Flags set from another thread: `shutdown`, `reload` (taken once); `ready` is set by the
/// daemon once it is up. Clones share the flags.
#[derive(Debug, Clone, Default)]
pub struct FlagLifecycle {
    /// Set to stop the daemon.
    pub shutdown: Arc<AtomicBool>,
    /// Set to make the daemon reload (cleared by the daemon).
    pub reload: Arc<AtomicBool>,
    /// Set by the daemon when it is up.
    pub ready: Arc<AtomicBool>,
}

impl FlagLifecycle {
    /// All flags clear.
    pub fn new() -> Self {
        Self::default()
    }

    /// True once the daemon said it is up.
    pub fn is_ready(&self) -> bool {
        self.ready.load(Ordering::Relaxed)
    }
}

impl Lifecycle for FlagLifecycle {
    fn shutdown_flag(&self) -> &Arc<AtomicBool> {
        &self.shutdown
    }

    fn take_reload(&self) -> bool {
        self.reload.swap(false, Ordering::Relaxed)
    }

    fn ready(&mut self) {
        self.ready.store(true, Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_drive_the_lifecycle() {
        let mut f = FlagLifecycle::new();
        let remote = f.clone();
        assert!(!f.shutdown_requested());
        assert!(!f.take_reload());
        remote.reload.store(true, Ordering::Relaxed);
        assert!(f.take_reload());
        assert!(!f.take_reload(), "taken once");
        f.ready();
        assert!(remote.is_ready());
        remote.request_shutdown();
        assert!(f.shutdown_requested());
        assert!(f.shutdown_flag().load(Ordering::Relaxed));
    }
}
