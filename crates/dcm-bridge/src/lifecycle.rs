//! How the loop learns it should stop or reload, and tells its supervisor how it is doing.
//! [`DaemonLifecycle`] is the real one (signals + systemd notify); [`FlagLifecycle`] is driven
//! by flags, for running the bridge as a library (tests, embedding).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use dcm_daemon::{SdNotify, Signals};

/// The bridge loop's view of its supervisor.
pub trait Lifecycle {
    /// True once the bridge should stop the robots and exit.
    fn shutdown_requested(&self) -> bool;
    /// True once per reload request (SIGHUP).
    fn take_reload(&self) -> bool;
    /// The socket and IPC ports are up (`READY=1`).
    fn ready(&mut self) {}
    /// Called every loop iteration (`WATCHDOG=1` when due).
    fn watchdog(&mut self) {}
    /// The bridge is shutting down (`STOPPING=1`).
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
    /// Wraps installed signal flags and the notify socket.
    pub fn new(signals: Signals, notify: SdNotify) -> Self {
        Self { signals, notify }
    }
}

impl Lifecycle for DaemonLifecycle {
    fn shutdown_requested(&self) -> bool {
        self.signals.shutdown_requested()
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
/// bridge once it is up.
#[derive(Debug, Clone, Default)]
pub struct FlagLifecycle {
    /// Set to stop the bridge.
    pub shutdown: Arc<AtomicBool>,
    /// Set to make the bridge re-read its site file (cleared by the bridge).
    pub reload: Arc<AtomicBool>,
    /// Set by the bridge when its ports are up.
    pub ready: Arc<AtomicBool>,
}

impl FlagLifecycle {
    /// All flags clear.
    pub fn new() -> Self {
        Self::default()
    }
}

impl Lifecycle for FlagLifecycle {
    fn shutdown_requested(&self) -> bool {
        self.shutdown.load(Ordering::Relaxed)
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
        assert!(remote.ready.load(Ordering::Relaxed));
        remote.shutdown.store(true, Ordering::Relaxed);
        assert!(f.shutdown_requested());
    }
}
