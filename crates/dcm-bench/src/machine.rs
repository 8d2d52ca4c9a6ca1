//! The machine the numbers come from, and what else ran on it meanwhile.

use std::time::Duration;

/// CPU model, logical CPUs, kernel.
#[derive(Debug, Clone, Default)]
pub struct MachineInfo {
    /// `model name` of /proc/cpuinfo.
    pub cpu: String,
    /// Logical CPUs online.
    pub cores: usize,
    /// CPU flags that matter for the numbers (SIMD).
    pub simd: String,
    /// Memory (GiB).
    pub mem_gib: f64,
    /// `uname -r`.
    pub kernel: String,
}

impl MachineInfo {
    /// Reads /proc.
    pub fn read() -> MachineInfo {
        let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
        let field = |name: &str| {
            cpuinfo
                .lines()
                .find(|l| l.starts_with(name))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
                .unwrap_or_default()
        };
        let flags = field("flags");
        let simd: Vec<&str> = ["avx2", "fma", "avx512f"]
            .into_iter()
            .filter(|f| flags.split_whitespace().any(|x| x == *f))
            .collect();
        let mem_kb = std::fs::read_to_string("/proc/meminfo")
            .unwrap_or_default()
            .lines()
            .find(|l| l.starts_with("MemTotal:"))
            .and_then(|l| {
                l.split_whitespace()
                    .nth(1)
                    .and_then(|v| v.parse::<f64>().ok())
            })
            .unwrap_or(0.0);
        MachineInfo {
            cpu: field("model name"),
            cores: std::thread::available_parallelism().map_or(1, |n| n.get()),
            simd: simd.join(", "),
            mem_gib: mem_kb / (1024.0 * 1024.0),
            kernel: std::fs::read_to_string("/proc/sys/kernel/osrelease")
                .unwrap_or_default()
                .trim()
                .to_string(),
        }
    }

    /// One line for reports.
    pub fn line(&self) -> String {
        format!(
            "{} ({} logical CPUs; {}), {:.0} GiB, Linux {}",
            self.cpu, self.cores, self.simd, self.mem_gib, self.kernel
        )
    }
}

/// The 1-minute load average.
pub fn loadavg() -> f64 {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|v| v.parse().ok()))
        .unwrap_or(f64::NAN)
}

/// CPU time of the calling thread (s).
pub fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec we own.
    unsafe {
        libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts);
    }
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// Stalls of the machine itself: the gaps a busy loop sees between consecutive clock reads
/// on the calling thread (pinned by the caller). On a virtual machine the host can take the
/// vCPU away without the guest accounting steal time; such a gap then lands inside whatever
/// the thread measures, CPU time included.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Stalls {
    /// Probe length (s).
    pub secs: f64,
    /// Gaps longer than 1 ms, 5 ms and 10 ms per second.
    pub over_1ms: f64,
    /// See `over_1ms`.
    pub over_5ms: f64,
    /// See `over_1ms`.
    pub over_10ms: f64,
    /// Longest gap (ms).
    pub max_ms: f64,
}

impl Stalls {
    /// Spins for `secs` reading the monotonic clock.
    pub fn probe(secs: f64) -> Stalls {
        let t0 = std::time::Instant::now();
        let mut last = t0;
        let (mut n1, mut n5, mut n10, mut max) = (0usize, 0usize, 0usize, 0.0f64);
        loop {
            let t = std::time::Instant::now();
            let g = t.duration_since(last).as_secs_f64();
            n1 += usize::from(g > 1e-3);
            n5 += usize::from(g > 5e-3);
            n10 += usize::from(g > 10e-3);
            max = max.max(g);
            last = t;
            if t.duration_since(t0).as_secs_f64() >= secs {
                break;
            }
        }
        let d = t0.elapsed().as_secs_f64().max(1e-9);
        Stalls {
            secs: d,
            over_1ms: n1 as f64 / d,
            over_5ms: n5 as f64 / d,
            over_10ms: n10 as f64 / d,
            max_ms: max * 1e3,
        }
    }

    /// One line for reports.
    pub fn line(&self) -> String {
        format!(
            "machine stalls (busy loop on the benchmark core, {:.0} s): gaps > 1 ms {:.1}/s, > 5 ms {:.1}/s, > 10 ms {:.1}/s, longest {:.1} ms",
            self.secs, self.over_1ms, self.over_5ms, self.over_10ms, self.max_ms
        )
    }
}

/// Pins the calling thread to `cpu` ("one core"); false if the kernel refused.
pub fn pin_to_cpu(cpu: usize) -> bool {
    // SAFETY: a zeroed cpu_set_t is valid; CPU_SET and sched_setaffinity only touch it.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
    }
}

/// CPU time (utime + stime, jiffies) of process `pid`.
pub fn proc_jiffies(pid: u32) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let rest = s.rsplit_once(')')?.1.to_string();
    let f: Vec<&str> = rest.split_whitespace().collect();
    let utime: u64 = f.get(11)?.parse().ok()?;
    let stime: u64 = f.get(12)?.parse().ok()?;
    Some(utime + stime)
}

/// Puts the calling thread (and the processes it starts, which inherit the policy) under
/// SCHED_FIFO at `priority`, as a real-time deployment of the hard loop would run; false if
/// the kernel refused (no privilege).
pub fn set_realtime(priority: i32) -> bool {
    let p = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: sched_setscheduler reads one sched_param we own.
    unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &p) == 0 }
}

/// Busy and total jiffies of the whole machine (/proc/stat) and of this process.
#[derive(Debug, Clone, Copy, Default)]
pub struct CpuSnapshot {
    busy: u64,
    total: u64,
    own: u64,
}

impl CpuSnapshot {
    /// Reads /proc/stat and /proc/self/stat.
    pub fn now() -> CpuSnapshot {
        let stat = std::fs::read_to_string("/proc/stat").unwrap_or_default();
        let v: Vec<u64> = stat
            .lines()
            .next()
            .unwrap_or("")
            .split_whitespace()
            .skip(1)
            .filter_map(|x| x.parse().ok())
            .collect();
        let total: u64 = v.iter().take(8).sum();
        let idle = v.get(3).copied().unwrap_or(0) + v.get(4).copied().unwrap_or(0);
        let own = std::fs::read_to_string("/proc/self/stat")
            .ok()
            .and_then(|s| {
                // After "(comm)": state ppid pgrp session tty tpgid flags minflt cminflt
                // majflt cmajflt utime stime ...
                let rest = s.rsplit_once(')')?.1.to_string();
                let f: Vec<&str> = rest.split_whitespace().collect();
                let utime: u64 = f.get(11)?.parse().ok()?;
                let stime: u64 = f.get(12)?.parse().ok()?;
                Some(utime + stime)
            })
            .unwrap_or(0);
        CpuSnapshot {
            busy: total.saturating_sub(idle),
            total,
            own,
        }
    }

    /// CPUs' worth of work done by processes other than this one and `extra_jiffies` (the
    /// jiffies some processes of ours used in between) between `self` and `later`.
    pub fn others_excluding(&self, later: &CpuSnapshot, extra_jiffies: u64, cores: usize) -> f64 {
        let total = later.total.saturating_sub(self.total) as f64;
        if total <= 0.0 {
            return 0.0;
        }
        let busy = later.busy.saturating_sub(self.busy) as f64;
        let own = later.own.saturating_sub(self.own) as f64 + extra_jiffies as f64;
        ((busy - own).max(0.0) / total) * cores as f64
    }

    /// CPUs' worth of work done by other processes between `self` and `later`
    /// (0 = the machine was ours; 2 = both cores busy with something else).
    pub fn others_since(&self, later: &CpuSnapshot, cores: usize) -> f64 {
        let total = later.total.saturating_sub(self.total) as f64;
        if total <= 0.0 {
            return 0.0;
        }
        let busy = later.busy.saturating_sub(self.busy) as f64;
        let own = later.own.saturating_sub(self.own) as f64;
        ((busy - own).max(0.0) / total) * cores as f64
    }
}

/// Waits up to `max_wait` for the machine to be quiet (others use less than `max_others`
/// CPUs over a 1 s window); returns the last measured load of others.
pub fn wait_for_quiet(max_others: f64, max_wait: Duration) -> f64 {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let t0 = std::time::Instant::now();
    loop {
        let a = CpuSnapshot::now();
        std::thread::sleep(Duration::from_millis(1000));
        let b = CpuSnapshot::now();
        let o = a.others_since(&b, cores);
        if o <= max_others || t0.elapsed() >= max_wait {
            return o;
        }
    }
}
