//! The launcher's side of the daemons' signal contract, for whatever starts dcm processes
//! (`dcm-stack`, `dcm-bench`, the end-to-end tests): where the binaries are, starting one
//! with its output in a log file, and stopping it the way the daemons expect — SIGTERM (they
//! stop their robots and flush their state), a wait, SIGKILL only after a timeout.

use std::ffi::OsStr;
use std::fs::File;
use std::io;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// How often [`Proc::terminate`] looks whether the process has exited.
pub const EXIT_POLL: Duration = Duration::from_millis(20);

/// The order in which a whole stack is stopped: the controller first (the bridge then stops
/// every robot when the commands expire), then the bridge (it sends Stop to every robot on
/// SIGTERM), ingest, the fleet, and the monitor (`dcm-monitor`, when it runs) after them all,
/// so its recording holds the shutdown.
pub const STOP_ORDER: [&str; 5] = [
    "dcm-controller",
    "dcm-bridge",
    "dcm-ingest",
    "dcm-fleet",
    "dcm-monitor",
];

/// Errors of starting and stopping processes.
#[derive(Debug, thiserror::Error)]
pub enum ProcessError {
    /// The running executable's path is unknown.
    #[error("locating the running executable: {0}")]
    CurrentExe(#[source] io::Error),
    /// A binary is in none of the folders looked in.
    #[error(
        "{name} not found in {searched} (build the daemons first: \
         `cargo build --release -p dcm-ingest -p dcm-controller -p dcm-bridge -p dcm-fleet`)"
    )]
    NotFound {
        /// The binary's name.
        name: String,
        /// The folders looked in, comma-separated.
        searched: String,
    },
    /// The log file could not be created.
    #[error("creating the log {}: {source}", path.display())]
    Log {
        /// The log file.
        path: PathBuf,
        /// What the file system said.
        #[source]
        source: io::Error,
    },
    /// The process could not be started.
    #[error("starting {}: {source}", path.display())]
    Start {
        /// The binary.
        path: PathBuf,
        /// What the OS said.
        #[source]
        source: io::Error,
    },
    /// Waiting for the process failed.
    #[error("waiting for {name}: {source}")]
    Wait {
        /// The binary's name.
        name: &'static str,
        /// What the OS said.
        #[source]
        source: io::Error,
    },
    /// The process did not exit within the timeout after SIGTERM and was killed.
    #[error("{name} did not exit within {timeout:?} of SIGTERM; killed")]
    Killed {
        /// The binary's name.
        name: &'static str,
        /// How long it was given.
        timeout: Duration,
    },
}

/// The folder of the running executable.
pub fn exe_dir() -> Result<PathBuf, ProcessError> {
    let exe = std::env::current_exe().map_err(ProcessError::CurrentExe)?;
    Ok(exe.parent().map(Path::to_path_buf).unwrap_or_default())
}

/// Where the dcm binaries are: the running executable's folder (`target/release`), or the
/// one above it when this is a `cargo bench` / `cargo test` harness in `target/<profile>/deps`
/// — the first of the two that holds `probe` (e.g. `"dcm-controller"`).
pub fn bin_dir(probe: &str) -> Result<PathBuf, ProcessError> {
    let dir = exe_dir()?;
    let up = dir.parent().map(Path::to_path_buf).unwrap_or_default();
    let candidates = [dir, up];
    if let Some(d) = candidates.iter().find(|d| d.join(probe).exists()) {
        return Ok(d.clone());
    }
    Err(ProcessError::NotFound {
        name: probe.to_string(),
        searched: candidates
            .iter()
            .map(|d| d.display().to_string())
            .collect::<Vec<_>>()
            .join(", "),
    })
}

/// Starts `dir/name` with `args`; its stdout and stderr go to a new `logs/<name>.log`.
pub fn spawn<S: AsRef<OsStr>>(
    dir: &Path,
    name: &'static str,
    args: &[S],
    logs: &Path,
) -> Result<Proc, ProcessError> {
    let path = logs.join(format!("{name}.log"));
    let log = File::create(&path).map_err(|source| ProcessError::Log { path, source })?;
    Proc::start(dir, name, args, log)
}

/// A started process and its binary's name.
#[derive(Debug)]
pub struct Proc {
    /// Binary name.
    pub name: &'static str,
    /// The child.
    pub child: Child,
}

impl Proc {
    /// Starts `dir/name` with `args`; its stdout and stderr go to `log` (opened by the caller,
    /// e.g. for appending).
    pub fn start<S: AsRef<OsStr>>(
        dir: &Path,
        name: &'static str,
        args: &[S],
        log: File,
    ) -> Result<Proc, ProcessError> {
        let path = dir.join(name);
        if !path.exists() {
            return Err(ProcessError::NotFound {
                name: name.to_string(),
                searched: dir.display().to_string(),
            });
        }
        let start = |source| ProcessError::Start {
            path: path.clone(),
            source,
        };
        let out = log.try_clone().map_err(start)?;
        let child = Command::new(&path)
            .args(args)
            .stdout(Stdio::from(out))
            .stderr(Stdio::from(log))
            .spawn()
            .map_err(start)?;
        Ok(Proc { name, child })
    }

    /// Its pid.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Sends signal `sig` (kill(2)).
    pub fn signal(&self, sig: libc::c_int) -> io::Result<()> {
        let pid = libc::pid_t::try_from(self.child.id())
            .map_err(|_| io::Error::from(io::ErrorKind::InvalidInput))?;
        // SAFETY: kill(2) on our own child; no memory is touched.
        if unsafe { libc::kill(pid, sig) } == 0 {
            Ok(())
        } else {
            Err(io::Error::last_os_error())
        }
    }

    /// Stops the process: its exit code if it has already exited; otherwise SIGTERM, then
    /// waits up to `timeout` for it to exit (its code, -1 when a signal ended it). After the
    /// timeout it is killed and reaped, and the error says so ([`ProcessError::Killed`]).
    pub fn terminate(&mut self, timeout: Duration) -> Result<i32, ProcessError> {
        let name = self.name;
        let wait_err = |source| ProcessError::Wait { name, source };
        if let Some(st) = self.child.try_wait().map_err(wait_err)? {
            return Ok(st.code().unwrap_or(-1));
        }
        // It may exit by itself in between: a failed kill is answered by the wait below.
        let _ = self.signal(libc::SIGTERM);
        let t0 = Instant::now();
        loop {
            if let Some(st) = self.child.try_wait().map_err(wait_err)? {
                return Ok(st.code().unwrap_or(-1));
            }
            if t0.elapsed() > timeout {
                let _ = self.child.kill();
                let _ = self.child.wait();
                return Err(ProcessError::Killed { name, timeout });
            }
            std::thread::sleep(EXIT_POLL);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn logs(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("dcm-process-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn sigterm_ends_a_process_and_its_code_is_returned() {
        let logs = logs("term");
        let mut p = spawn(Path::new("/bin"), "sleep", &["30"], &logs).unwrap();
        assert!(p.pid() > 0);
        // sleep does not handle SIGTERM: the signal ends it, which is code -1.
        assert_eq!(p.terminate(Duration::from_secs(10)).unwrap(), -1);
        // Already exited: the code again, no signal.
        assert_eq!(p.terminate(Duration::from_secs(10)).unwrap(), -1);
        let mut ok = spawn(Path::new("/bin"), "true", &[] as &[&str], &logs).unwrap();
        std::thread::sleep(Duration::from_millis(100));
        assert_eq!(ok.terminate(Duration::from_secs(10)).unwrap(), 0);
        assert!(logs.join("sleep.log").exists());
        let _ = std::fs::remove_dir_all(&logs);
    }

    #[test]
    fn a_process_that_ignores_sigterm_is_killed_after_the_timeout() {
        let logs = logs("ignore");
        let log = File::create(logs.join("sh.log")).unwrap();
        // An ignored signal stays ignored across exec: this sleep ignores SIGTERM.
        let mut p = Proc::start(
            Path::new("/bin"),
            "sh",
            &["-c", "trap '' TERM; exec sleep 30"],
            log,
        )
        .unwrap();
        std::thread::sleep(Duration::from_millis(200));
        let e = p.terminate(Duration::from_millis(300)).unwrap_err();
        assert!(matches!(e, ProcessError::Killed { name: "sh", .. }), "{e}");
        assert!(p.child.try_wait().unwrap().is_some(), "reaped");
        let _ = std::fs::remove_dir_all(&logs);
    }

    #[test]
    fn missing_binaries_are_named() {
        let e = bin_dir("no-such-dcm-binary").unwrap_err();
        assert!(
            e.to_string().contains("no-such-dcm-binary not found"),
            "{e}"
        );
        let logs = logs("missing");
        let e = spawn(Path::new("/nonexistent"), "x", &[] as &[&str], &logs).unwrap_err();
        assert!(matches!(e, ProcessError::NotFound { .. }), "{e}");
        let _ = std::fs::remove_dir_all(&logs);
    }
}
