//! Retrying iceoryx2 operations that fail transiently, with dead-node cleanup in between.
//!
//! After a process crashes, its ports stay registered in the services until some process
//! cleans up the dead node. Until then creating a port can fail with
//! `ExceedsMaxSupported{Publishers,Subscribers,...}` and opening a service with
//! `ExceedsMaxNumberOfNodes`. Other processes racing to create or remove the same service give
//! `IsBeingCreatedByAnotherInstance`, `IsMarkedForDestruction` or `SystemInFlux`. All of these
//! clear up after `try_cleanup_dead_nodes()` or a short wait, so they are retried.

use std::time::Duration;

use crate::MsgError;

/// How often and how patiently to retry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Retry {
    /// Attempts in total (at least 1 is always made).
    pub attempts: u32,
    /// Pause between attempts, after the cleanup.
    pub delay: Duration,
}

impl Default for Retry {
    /// 5 attempts, 20 ms apart: under 0.1 s when nothing clears up.
    fn default() -> Self {
        Self {
            attempts: 5,
            delay: Duration::from_millis(20),
        }
    }
}

impl Retry {
    /// A single attempt, no retry.
    pub const NONE: Retry = Retry {
        attempts: 1,
        delay: Duration::ZERO,
    };

    /// Runs `op` until it succeeds, fails with an error `is_transient` rejects, or the attempts
    /// are used up. Before each retry it calls `cleanup` (dead-node cleanup) and sleeps `delay`.
    pub(crate) fn run<T, E: core::fmt::Debug>(
        &self,
        what: &str,
        op: impl FnMut() -> Result<T, E>,
        is_transient: impl Fn(&E) -> bool,
        cleanup: impl FnMut(),
    ) -> Result<T, MsgError> {
        self.attempt(op, is_transient, cleanup)
            .map_err(|(e, attempt)| {
                MsgError::Ipc(format!("{what} failed after {attempt} attempt(s): {e:?}"))
            })
    }

    /// As [`Retry::run`], but a failure keeps iceoryx2's last error and the number of attempts
    /// made, for callers that turn one error kind into a more precise [`MsgError`].
    pub(crate) fn attempt<T, E>(
        &self,
        mut op: impl FnMut() -> Result<T, E>,
        is_transient: impl Fn(&E) -> bool,
        mut cleanup: impl FnMut(),
    ) -> Result<T, (E, u32)> {
        let attempts = self.attempts.max(1);
        let mut attempt = 1;
        loop {
            match op() {
                Ok(v) => return Ok(v),
                Err(e) if is_transient(&e) && attempt < attempts => {
                    cleanup();
                    if !self.delay.is_zero() {
                        std::thread::sleep(self.delay);
                    }
                    attempt += 1;
                }
                Err(e) => return Err((e, attempt)),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, PartialEq)]
    enum E {
        Transient,
        Fatal,
    }

    #[test]
    fn retries_transient_then_succeeds() {
        let mut calls = 0;
        let mut cleanups = 0;
        let r = Retry {
            attempts: 4,
            delay: Duration::ZERO,
        }
        .run(
            "op",
            || {
                calls += 1;
                if calls < 3 {
                    Err(E::Transient)
                } else {
                    Ok(calls)
                }
            },
            |e| *e == E::Transient,
            || cleanups += 1,
        );
        assert_eq!(r, Ok(3));
        assert_eq!(cleanups, 2);
    }

    #[test]
    fn fatal_error_is_not_retried() {
        let mut calls = 0;
        let r: Result<(), _> = Retry::default().run(
            "op",
            || {
                calls += 1;
                Err(E::Fatal)
            },
            |e| *e == E::Transient,
            || {},
        );
        assert_eq!(calls, 1);
        assert!(matches!(r, Err(MsgError::Ipc(s)) if s.contains("Fatal")));
    }

    #[test]
    fn gives_up_after_attempts() {
        let mut calls = 0;
        let r: Result<(), _> = Retry {
            attempts: 3,
            delay: Duration::ZERO,
        }
        .run(
            "op",
            || {
                calls += 1;
                Err(E::Transient)
            },
            |_| true,
            || {},
        );
        assert_eq!(calls, 3);
        assert!(matches!(r, Err(MsgError::Ipc(s)) if s.contains("3 attempt")));
    }
}
