//! The command watchdog: stop the motors when commands stop arriving. Pure logic, injected clock.

use std::time::Duration;

/// What the robot loop must do after [`CommandWatchdog::poll`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WatchdogAction {
    /// A valid command is in force: keep driving.
    Drive,
    /// The command in force has just expired: stop the motors now. Returned once per expiry.
    StopNow,
    /// No command in force (never had one, already expired, or stopped explicitly).
    Idle,
}

/// Tracks the deadline of the newest command.
///
/// Times are a monotonic clock given by the caller (e.g. time since the loop started). A
/// command received at `t` with validity `v` ms is in force for `now < t + eff`, where
/// `eff = min(v, timeout)` if `v > 0`, else `timeout`. A newer command replaces the deadline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CommandWatchdog {
    timeout: Duration,
    deadline: Option<Duration>,
}

impl CommandWatchdog {
    /// The default command timeout, 250 ms.
    pub const DEFAULT_TIMEOUT: Duration = Duration::from_millis(250);

    /// A watchdog with the given timeout and no command in force.
    pub const fn new(timeout: Duration) -> Self {
        Self {
            timeout,
            deadline: None,
        }
    }

    /// The configured timeout.
    pub const fn timeout(&self) -> Duration {
        self.timeout
    }

    /// The instant the command in force expires, if any.
    pub const fn deadline(&self) -> Option<Duration> {
        self.deadline
    }

    /// A valid (accepted) command arrived at `now` carrying `validity_ms` (0 = timeout only).
    pub fn on_command(&mut self, now: Duration, validity_ms: u16) {
        let own = Duration::from_millis(u64::from(validity_ms));
        let effective = if validity_ms == 0 {
            self.timeout
        } else {
            own.min(self.timeout)
        };
        self.deadline = Some(now.saturating_add(effective));
    }

    /// The motors were stopped on purpose (Stop packet, brake flag, failure): no command is in
    /// force and no [`WatchdogAction::StopNow`] will follow.
    pub fn on_stop(&mut self) {
        self.deadline = None;
    }

    /// Evaluates the watchdog at `now`.
    pub fn poll(&mut self, now: Duration) -> WatchdogAction {
        match self.deadline {
            Some(deadline) if now >= deadline => {
                self.deadline = None;
                WatchdogAction::StopNow
            }
            Some(_) => WatchdogAction::Drive,
            None => WatchdogAction::Idle,
        }
    }
}

impl Default for CommandWatchdog {
    fn default() -> Self {
        Self::new(Self::DEFAULT_TIMEOUT)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    /// Oracle, written from the specification in PROTOCOL.md section 6: the command may be
    /// applied until t + min(validity or timeout, timeout).
    fn effective_ms(timeout_ms: u64, validity_ms: u16) -> u64 {
        let v = u64::from(validity_ms);
        if v == 0 {
            timeout_ms
        } else {
            v.min(timeout_ms)
        }
    }

    #[test]
    fn default_is_250_ms_and_idle() {
        let mut w = CommandWatchdog::default();
        assert_eq!(w.timeout(), ms(250));
        assert_eq!(w.poll(ms(0)), WatchdogAction::Idle);
        assert_eq!(w.poll(ms(10_000)), WatchdogAction::Idle);
    }

    #[test]
    fn exhaustive_boundaries_at_every_ms() {
        let timeouts = [0u64, 1, 2, 3, 10, 249, 250, 251, 1000];
        for &t_ms in &timeouts {
            let validities: Vec<u16> = [0u64, 1, 2, t_ms.saturating_sub(1), t_ms, t_ms + 1, 65_535]
                .iter()
                .map(|&v| u16::try_from(v).unwrap_or(u16::MAX))
                .collect();
            for &v in &validities {
                for &t0 in &[0u64, 7, 1_000_000] {
                    let eff = effective_ms(t_ms, v);
                    let mut w = CommandWatchdog::new(ms(t_ms));
                    w.on_command(ms(t0), v);
                    let mut stops = 0;
                    for k in 0..=eff + 3 {
                        let action = w.poll(ms(t0 + k));
                        let expected = if k < eff {
                            WatchdogAction::Drive
                        } else if k == eff {
                            WatchdogAction::StopNow
                        } else {
                            WatchdogAction::Idle
                        };
                        assert_eq!(
                            action, expected,
                            "timeout {t_ms} validity {v} t0 {t0} k {k}"
                        );
                        stops += usize::from(action == WatchdogAction::StopNow);
                    }
                    assert_eq!(stops, 1);
                }
            }
        }
    }

    #[test]
    fn stop_is_reported_at_the_first_poll_after_a_late_wakeup() {
        let mut w = CommandWatchdog::new(ms(250));
        w.on_command(ms(100), 0);
        assert_eq!(w.poll(ms(349)), WatchdogAction::Drive);
        assert_eq!(w.poll(ms(900)), WatchdogAction::StopNow);
        assert_eq!(w.poll(ms(901)), WatchdogAction::Idle);
    }

    #[test]
    fn sub_millisecond_boundary() {
        let mut w = CommandWatchdog::new(ms(250));
        w.on_command(Duration::from_micros(500), 0);
        assert_eq!(
            w.poll(Duration::from_micros(250_499)),
            WatchdogAction::Drive
        );
        assert_eq!(
            w.poll(Duration::from_micros(250_500)),
            WatchdogAction::StopNow
        );
    }

    #[test]
    fn newer_command_replaces_the_deadline_both_ways() {
        let mut w = CommandWatchdog::new(ms(250));
        w.on_command(ms(0), 0);
        w.on_command(ms(200), 0); // extends to 450
        assert_eq!(w.poll(ms(449)), WatchdogAction::Drive);
        assert_eq!(w.poll(ms(450)), WatchdogAction::StopNow);
        w.on_command(ms(500), 0); // 750
        w.on_command(ms(510), 20); // shortens to 530
        assert_eq!(w.poll(ms(529)), WatchdogAction::Drive);
        assert_eq!(w.poll(ms(530)), WatchdogAction::StopNow);
    }

    #[test]
    fn explicit_stop_cancels_without_a_second_stop() {
        let mut w = CommandWatchdog::new(ms(250));
        w.on_command(ms(0), 0);
        w.on_stop();
        assert_eq!(w.poll(ms(1)), WatchdogAction::Idle);
        assert_eq!(w.poll(ms(300)), WatchdogAction::Idle);
        assert_eq!(w.deadline(), None);
    }

    #[test]
    fn far_future_clock_does_not_overflow() {
        let mut w = CommandWatchdog::new(ms(250));
        w.on_command(Duration::MAX, 0);
        assert_eq!(w.poll(Duration::MAX), WatchdogAction::StopNow);
    }
}
