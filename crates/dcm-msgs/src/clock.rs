//! The clock every message stamp uses: `CLOCK_MONOTONIC` in nanoseconds.
//!
//! `CLOCK_MONOTONIC` is shared by all processes on one host, so a stamp written by the ingest
//! process can be compared with `monotonic_ns()` in the controller. It is not comparable across
//! hosts and does not advance while the machine is suspended.

/// Nanoseconds of `CLOCK_MONOTONIC` now.
///
/// `clock_gettime(CLOCK_MONOTONIC)` cannot fail on Linux; should it ever fail, this returns 0,
/// which every age check treats as "infinitely old" (the safe direction).
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; clock_gettime only writes into it.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    if rc != 0 {
        return 0;
    }
    let secs = u64::try_from(ts.tv_sec).unwrap_or(0);
    let nanos = u64::try_from(ts.tv_nsec).unwrap_or(0);
    secs.saturating_mul(1_000_000_000).saturating_add(nanos)
}

/// Age in nanoseconds of a stamp taken with [`monotonic_ns`], as seen at `now_ns`.
/// A stamp from the future (clock skew cannot happen on one host, but bad data can) has age 0.
pub fn age_ns(stamp_ns: u64, now_ns: u64) -> u64 {
    now_ns.saturating_sub(stamp_ns)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, Instant};

    #[test]
    fn monotonic_ns_tracks_std_instant() {
        // Oracle: std::time::Instant, which is also CLOCK_MONOTONIC-based on Linux but is read
        // through a different code path.
        let t0 = monotonic_ns();
        let i0 = Instant::now();
        std::thread::sleep(Duration::from_millis(30));
        let d_std = i0.elapsed().as_nanos() as i128;
        let d_ours = (monotonic_ns() - t0) as i128;
        assert!(t0 > 0);
        assert!(d_ours >= 30_000_000, "ours {d_ours}");
        assert!(
            (d_ours - d_std).abs() < 5_000_000,
            "ours {d_ours} std {d_std}"
        );
    }

    #[test]
    fn monotonic_ns_never_goes_back() {
        let mut last = monotonic_ns();
        for _ in 0..10_000 {
            let now = monotonic_ns();
            assert!(now >= last);
            last = now;
        }
    }

    #[test]
    fn age_saturates() {
        assert_eq!(age_ns(10, 25), 15);
        assert_eq!(age_ns(30, 25), 0);
    }
}
