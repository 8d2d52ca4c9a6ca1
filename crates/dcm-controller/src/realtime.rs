//! Real-time set-up of the loop thread: a SCHED_FIFO priority, so the learner, the fleet
//! simulator or a build on the same cores cannot preempt a tick, and locked memory, so a tick
//! never waits on a page fault. Both are best effort: without the privilege (CAP_SYS_NICE,
//! CAP_IPC_LOCK or the matching rlimits; see deploy/systemd) the loop runs as a normal thread
//! and the refusal is reported, never fatal.

/// What [`apply`] achieved.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RealtimeStatus {
    /// The priority set (0: none requested); `Err(errno)` when refused.
    pub fifo: Option<Result<u8, i32>>,
    /// Memory locked; `Err(errno)` when refused.
    pub locked: Option<Result<(), i32>>,
}

fn errno() -> i32 {
    std::io::Error::last_os_error().raw_os_error().unwrap_or(0)
}

/// Puts the calling thread under SCHED_FIFO at `priority` (1..=99; 0 leaves it alone) and,
/// with `lock_memory`, locks the process's current and future pages. Call it on the loop
/// thread after the helper threads (logging, reload) are spawned, so only the loop runs at
/// real-time priority.
pub fn apply(priority: u8, lock_memory: bool) -> RealtimeStatus {
    let mut st = RealtimeStatus::default();
    if priority > 0 {
        let param = libc::sched_param {
            sched_priority: i32::from(priority.min(99)),
        };
        // SAFETY: plain syscall on the calling thread (pid 0) with a valid parameter.
        let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
        st.fifo = Some(if rc == 0 {
            Ok(priority.min(99))
        } else {
            Err(errno())
        });
    }
    if lock_memory {
        st.locked = Some(if may_lock_future(euid(), memlock_limit()) {
            // SAFETY: plain syscall, flags are valid.
            let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
            if rc == 0 { Ok(()) } else { Err(errno()) }
        } else {
            Err(libc::ENOMEM)
        });
    }
    st
}

/// Whether locking the future pages is safe: with MCL_FUTURE every later mapping must fit
/// under RLIMIT_MEMLOCK, so a finite limit could make an allocation fail mid-run (root and
/// CAP_IPC_LOCK are not limited; the systemd unit sets `LimitMEMLOCK=infinity`). Only an
/// unlimited lock limit or root qualifies.
pub fn may_lock_future(euid: u32, memlock_limit: Option<u64>) -> bool {
    euid == 0 || memlock_limit.is_none()
}

fn euid() -> u32 {
    // SAFETY: geteuid cannot fail.
    unsafe { libc::geteuid() }
}

/// The soft RLIMIT_MEMLOCK in bytes; `None` when unlimited.
fn memlock_limit() -> Option<u64> {
    let mut r = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: valid out-parameter.
    let rc = unsafe { libc::getrlimit(libc::RLIMIT_MEMLOCK, &mut r) };
    if rc != 0 {
        return Some(0);
    }
    (r.rlim_cur != libc::RLIM_INFINITY).then_some(r.rlim_cur)
}

/// The calling thread's scheduling policy and priority (tests, diagnostics).
pub fn current() -> (i32, i32) {
    let mut param = libc::sched_param { sched_priority: 0 };
    // SAFETY: plain syscalls on the calling thread with a valid out-parameter.
    let policy = unsafe { libc::sched_getscheduler(0) };
    let _ = unsafe { libc::sched_getparam(0, &mut param) };
    (policy, param.sched_priority)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn future_pages_are_locked_only_without_a_finite_lock_limit() {
        assert!(may_lock_future(0, Some(8 << 20)), "root is not limited");
        assert!(may_lock_future(1000, None), "an unlimited RLIMIT_MEMLOCK");
        assert!(
            !may_lock_future(1000, Some(64 << 20)),
            "a finite limit could fail later maps"
        );
        assert!(!may_lock_future(1000, Some(0)));
    }

    #[test]
    fn fifo_is_set_on_the_calling_thread_or_refused_with_an_errno() {
        // On a thread of its own, so the test harness's threads are left alone.
        std::thread::spawn(|| {
            let before = current();
            let st = apply(10, false);
            match st.fifo {
                Some(Ok(p)) => {
                    assert_eq!(p, 10);
                    assert_eq!(current(), (libc::SCHED_FIFO, 10));
                }
                Some(Err(e)) => {
                    // Unprivileged: refused with EPERM, the thread unchanged.
                    assert_eq!(e, libc::EPERM);
                    assert_eq!(current(), before);
                }
                None => panic!("a priority was requested"),
            }
            assert_eq!(st.locked, None);
            assert_eq!(apply(0, false), RealtimeStatus::default());
        })
        .join()
        .unwrap();
    }
}
