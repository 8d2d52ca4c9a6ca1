//! `truth.csv`: one row per recorded physics tick with every robot's true state and the
//! ground-truth metrics. Floats are written in Rust's shortest round-trip form, so a reader
//! recomputes from exactly the recorded values.
//!
//! Columns: `t_s, min_dist_m, min_clearance_m, lambda2_smooth, lambda2_nearest`, then for
//! each robot i: `x{i}, y{i}, theta{i}` (axle pose), `px{i}, py{i}` (control point),
//! `left{i}, right{i}` (wheel speeds in force, Khepera units), `stopped{i}` (1 if both wheels
//! are at 0), `cmd_age_ms{i}` (ms since the last accepted Command, -1 if none yet).

use std::fmt::Write as _;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::error::FleetError;
use crate::metrics::TruthMetrics;
use crate::team::RobotStatus;

/// How often the writer flushes at the latest (tests read the file while the fleet runs).
pub const FLUSH_EVERY: Duration = Duration::from_millis(500);

/// Number of columns per robot.
pub const ROBOT_COLUMNS: usize = 9;

/// The header line (without newline) for `n` robots.
pub fn header(n: usize) -> String {
    let mut s = String::from("t_s,min_dist_m,min_clearance_m,lambda2_smooth,lambda2_nearest");
    for i in 0..n {
        for c in [
            "x",
            "y",
            "theta",
            "px",
            "py",
            "left",
            "right",
            "stopped",
            "cmd_age_ms",
        ] {
            let _ = write!(s, ",{c}{i}");
        }
    }
    s
}

/// One row (without newline).
pub fn row(t: Duration, m: &TruthMetrics, robots: &[RobotStatus]) -> String {
    let mut s = String::with_capacity(64 + robots.len() * 120);
    let _ = write!(
        s,
        "{},{},{},{},{}",
        t.as_secs_f64(),
        m.min_distance,
        m.min_clearance,
        m.lambda2_smooth,
        m.lambda2_nearest
    );
    for r in robots {
        let age = r
            .since_command
            .map_or(-1, |d| i64::try_from(d.as_millis()).unwrap_or(i64::MAX));
        let _ = write!(
            s,
            ",{},{},{},{},{},{},{},{},{}",
            r.pose.x,
            r.pose.y,
            r.pose.theta,
            r.control_point.x,
            r.control_point.y,
            r.wheels.0,
            r.wheels.1,
            u8::from(r.stopped),
            age
        );
    }
    s
}

/// Writes `truth.csv`, flushing at least every [`FLUSH_EVERY`] and on [`TruthWriter::finish`].
#[derive(Debug)]
pub struct TruthWriter {
    path: PathBuf,
    out: BufWriter<File>,
    last_flush: Instant,
}

impl TruthWriter {
    /// Creates `<dir>/truth.csv` (and `dir`) and writes the header for `n` robots.
    pub fn create(dir: &Path, n: usize) -> Result<TruthWriter, FleetError> {
        std::fs::create_dir_all(dir).map_err(|e| FleetError::file(dir, e))?;
        let path = dir.join("truth.csv");
        let file = File::create(&path).map_err(|e| FleetError::file(&path, e))?;
        let mut w = TruthWriter {
            out: BufWriter::with_capacity(1 << 16, file),
            path,
            last_flush: Instant::now(),
        };
        w.line(&header(n))?;
        w.flush()?;
        Ok(w)
    }

    /// Appends one row; flushes if the last flush is [`FLUSH_EVERY`] ago.
    pub fn write_row(
        &mut self,
        t: Duration,
        m: &TruthMetrics,
        robots: &[RobotStatus],
    ) -> Result<(), FleetError> {
        self.line(&row(t, m, robots))?;
        if self.last_flush.elapsed() >= FLUSH_EVERY {
            self.flush()?;
        }
        Ok(())
    }

    fn line(&mut self, text: &str) -> Result<(), FleetError> {
        // One write per line: the buffer only ever holds whole lines.
        let mut buf = String::with_capacity(text.len() + 1);
        buf.push_str(text);
        buf.push('\n');
        self.out
            .write_all(buf.as_bytes())
            .map_err(|e| FleetError::file(&self.path, e))
    }

    /// Flushes to the file.
    pub fn flush(&mut self) -> Result<(), FleetError> {
        self.last_flush = Instant::now();
        self.out
            .flush()
            .map_err(|e| FleetError::file(&self.path, e))
    }

    /// Flushes and closes.
    pub fn finish(mut self) -> Result<(), FleetError> {
        self.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dcm_core::Vec2;
    use dcm_robot::{NodeStats, Pose};
    use dcm_wire::NodeState;

    fn status(id: u16, age: Option<u64>) -> RobotStatus {
        RobotStatus {
            id,
            pose: Pose {
                x: 0.1,
                y: -2.0 / 3.0,
                theta: 1.0,
            },
            control_point: Vec2::new(1.5, 2.5),
            wheels: (12, -34),
            stopped: false,
            since_command: age.map(Duration::from_millis),
            state: NodeState::Active,
            stats: NodeStats::default(),
        }
    }

    #[test]
    fn header_and_rows_agree_and_round_trip() {
        let m = TruthMetrics {
            min_distance: 0.5,
            min_clearance: f64::INFINITY,
            lambda2_smooth: 1.0 / 3.0,
            lambda2_nearest: 0.0,
        };
        let robots = [status(0, Some(40)), status(1, None)];
        let h = header(2);
        let r = row(Duration::from_millis(1230), &m, &robots);
        let cols: Vec<&str> = h.split(',').collect();
        let vals: Vec<&str> = r.split(',').collect();
        assert_eq!(cols.len(), 5 + 2 * ROBOT_COLUMNS);
        assert_eq!(cols.len(), vals.len());
        let get = |name: &str| vals[cols.iter().position(|c| *c == name).unwrap()];
        assert_eq!(get("t_s"), "1.23");
        assert_eq!(
            get("min_clearance_m").parse::<f64>().unwrap(),
            f64::INFINITY
        );
        assert_eq!(get("lambda2_smooth").parse::<f64>().unwrap(), 1.0 / 3.0);
        assert_eq!(get("y1").parse::<f64>().unwrap(), -2.0 / 3.0);
        assert_eq!(
            (get("left0"), get("right0"), get("stopped0")),
            ("12", "-34", "0")
        );
        assert_eq!((get("cmd_age_ms0"), get("cmd_age_ms1")), ("40", "-1"));
    }

    #[test]
    fn writer_creates_the_folder_and_flushes() {
        let dir = std::env::temp_dir().join(format!("dcm-fleet-record-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut w = TruthWriter::create(&dir.join("sub"), 1).unwrap();
        let m = TruthMetrics {
            min_distance: f64::INFINITY,
            min_clearance: 1.0,
            lambda2_smooth: 0.0,
            lambda2_nearest: 0.0,
        };
        w.write_row(Duration::ZERO, &m, &[status(0, None)]).unwrap();
        w.finish().unwrap();
        let text = std::fs::read_to_string(dir.join("sub/truth.csv")).unwrap();
        assert_eq!(text.lines().count(), 2);
        assert!(text.ends_with('\n'));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
