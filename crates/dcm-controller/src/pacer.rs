//! The fixed-rate timer: tick k is due at t0 + k * period on `CLOCK_MONOTONIC` (absolute
//! deadlines, so the rate never drifts however long each tick takes). A tick that is still
//! running when the next one is due makes the loop skip to the next grid point after "now";
//! the skipped ticks are counted as overruns. Sleeping uses `clock_nanosleep` with
//! `TIMER_ABSTIME` (no race between reading the clock and sleeping); a signal wakes it early.

use std::sync::atomic::{AtomicBool, Ordering};

/// The tick schedule.
#[derive(Debug, Clone)]
pub struct Pacer {
    period_ns: u64,
    next_ns: u64,
    overruns: u64,
}

impl Pacer {
    /// The first tick is due at `first_ns`.
    pub fn new(period_ns: u64, first_ns: u64) -> Self {
        Self {
            period_ns: period_ns.max(1),
            next_ns: first_ns,
            overruns: 0,
        }
    }

    /// When the current tick is (was) due.
    pub fn due_ns(&self) -> u64 {
        self.next_ns
    }

    /// Ticks skipped since start.
    pub fn overruns(&self) -> u64 {
        self.overruns
    }

    /// Moves to the next tick after the current one, skipping every grid point that is
    /// already in the past at `now_ns`. Returns how many were skipped (0 when on time).
    pub fn advance(&mut self, now_ns: u64) -> u64 {
        let mut target = self.next_ns.saturating_add(self.period_ns);
        let mut missed = 0;
        if now_ns >= target {
            missed = (now_ns - target) / self.period_ns + 1;
            target = target.saturating_add(missed.saturating_mul(self.period_ns));
        }
        self.overruns += missed;
        self.next_ns = target;
        missed
    }

    /// Sleeps until the current tick is due. Returns early (false) when `stop` is set while
    /// sleeping (a signal interrupts the sleep).
    pub fn sleep(&self, stop: &AtomicBool) -> bool {
        sleep_until_ns(self.next_ns, stop)
    }
}

/// Sleeps until `CLOCK_MONOTONIC` reaches `deadline_ns`; false if `stop` became set.
pub fn sleep_until_ns(deadline_ns: u64, stop: &AtomicBool) -> bool {
    let ts = libc::timespec {
        tv_sec: libc::time_t::try_from(deadline_ns / 1_000_000_000).unwrap_or(libc::time_t::MAX),
        // < 1e9, fits every c_long.
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        if stop.load(Ordering::Relaxed) {
            return false;
        }
        // SAFETY: `ts` is a valid timespec; the remaining-time pointer may be null with
        // TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        match rc {
            0 => return !stop.load(Ordering::Relaxed),
            libc::EINTR => continue,
            // EINVAL cannot happen for a normalised timespec; do not spin on it.
            _ => return !stop.load(Ordering::Relaxed),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn on_time_ticks_stay_on_the_grid() {
        let mut p = Pacer::new(50, 1000);
        for k in 1..=10u64 {
            // Each tick finishes 30 after it was due.
            let now = p.due_ns() + 30;
            assert_eq!(p.advance(now), 0);
            assert_eq!(p.due_ns(), 1000 + 50 * k);
        }
        assert_eq!(p.overruns(), 0);
    }

    #[test]
    fn overrun_skips_to_the_next_grid_point_without_drift() {
        let mut p = Pacer::new(50, 0);
        // Tick 0 runs until 120: ticks at 50 and 100 are missed, next is 150.
        assert_eq!(p.advance(120), 2);
        assert_eq!(p.due_ns(), 150);
        // Finishing exactly at the next due time also misses it.
        assert_eq!(p.advance(200), 1);
        assert_eq!(p.due_ns(), 250);
        assert_eq!(p.overruns(), 3);
        // Back on the grid: multiples of 50.
        assert_eq!(p.advance(260), 0);
        assert_eq!(p.due_ns(), 300);
    }

    #[test]
    fn sleeps_until_an_absolute_time_and_honours_stop() {
        let stop = AtomicBool::new(false);
        let t0 = dcm_msgs::monotonic_ns();
        assert!(sleep_until_ns(t0 + 20_000_000, &stop));
        let dt = dcm_msgs::monotonic_ns() - t0;
        assert!(dt >= 20_000_000, "{dt}");
        // A deadline in the past returns at once.
        assert!(sleep_until_ns(t0, &stop));
        stop.store(true, Ordering::Relaxed);
        assert!(!sleep_until_ns(
            dcm_msgs::monotonic_ns() + 1_000_000_000,
            &stop
        ));
    }
}
