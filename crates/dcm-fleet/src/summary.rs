//! The counters a fleet reports when it exits.

use std::fmt;
use std::net::SocketAddr;
use std::path::Path;
use std::time::Duration;

use dcm_robot::NodeStats;

use crate::error::FleetError;
use crate::faults::LinkStats;

/// One robot's counters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotSummary {
    /// Robot id.
    pub id: u16,
    /// Its socket.
    pub addr: SocketAddr,
    /// The robot node's counters (accepted, every reject reason, watchdog stops, ...).
    pub stats: NodeStats,
    /// Fault injection on datagrams the robot receives.
    pub inbound: LinkStats,
    /// Fault injection on datagrams the robot sends.
    pub outbound: LinkStats,
    /// Failed socket sends.
    pub send_errors: u64,
    /// Failed socket receives (other than "no datagram").
    pub recv_errors: u64,
}

/// What [`crate::Fleet::run`] returns.
#[derive(Debug, Clone, PartialEq)]
pub struct FleetSummary {
    /// Simulated time at exit.
    pub sim_time: Duration,
    /// Physics ticks run.
    pub ticks: u64,
    /// Ticks that started more than one period behind the wall clock.
    pub late_ticks: u64,
    /// Per robot, in id order.
    pub robots: Vec<RobotSummary>,
}

impl fmt::Display for FleetSummary {
    /// One line: totals, then `| robot i: accepted=.. rejected=.. watchdog_stops=.. ...`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "dcm-fleet summary: t={:.3}s ticks={} late_ticks={}",
            self.sim_time.as_secs_f64(),
            self.ticks,
            self.late_ticks
        )?;
        for r in &self.robots {
            let s = &r.stats;
            write!(
                f,
                " | robot {}: accepted={} rejected={} watchdog_stops={} lost={} commands={} \
                 stops={} telemetry={} heartbeats={} fault_drop_in={} fault_drop_out={} \
                 send_errors={} echoes={} echoes_unmatched={} state_age_mean_ms={:.1} \
                 state_age_max_ms={:.1}",
                r.id,
                s.rx.accepted,
                s.rx.rejected(),
                s.watchdog_stops,
                s.rx.lost,
                s.commands_applied,
                s.stops_commanded,
                s.telemetry_sent,
                s.heartbeats_sent,
                r.inbound.dropped,
                r.outbound.dropped,
                r.send_errors,
                s.echoes_matched,
                s.echoes_unmatched,
                s.state_age_mean_us()
                    .map_or(f64::NAN, |us| us as f64 * 1e-3),
                s.state_age_max_us as f64 * 1e-3
            )?;
        }
        Ok(())
    }
}

impl FleetSummary {
    /// Writes `<dir>/summary.txt`: the summary line, then one line per robot with every
    /// receive counter.
    pub fn write_to(&self, dir: &Path) -> Result<(), FleetError> {
        let mut text = format!("{self}\n");
        for r in &self.robots {
            text.push_str(&format!(
                "robot {} addr={} rx={:?} backend_errors={} encode_errors={} recv_errors={}\n",
                r.id,
                r.addr,
                r.stats.rx,
                r.stats.backend_errors,
                r.stats.encode_errors,
                r.recv_errors
            ));
        }
        let path = dir.join("summary.txt");
        std::fs::write(&path, text).map_err(|e| FleetError::file(path, e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_line_with_every_robot() {
        let mut stats = NodeStats::default();
        stats.rx.accepted = 7;
        stats.rx.bad_crc = 2;
        stats.rx.old = 1;
        stats.watchdog_stops = 3;
        stats.echoes_matched = 4;
        stats.state_age_sum_us = 200_000;
        stats.state_age_max_us = 75_500;
        let robot = |id| RobotSummary {
            id,
            addr: "127.0.0.1:5000".parse().unwrap(),
            stats,
            inbound: LinkStats::default(),
            outbound: LinkStats {
                offered: 4,
                dropped: 2,
            },
            send_errors: 0,
            recv_errors: 0,
        };
        let s = FleetSummary {
            sim_time: Duration::from_millis(1500),
            ticks: 150,
            late_ticks: 0,
            robots: vec![robot(0), robot(1)],
        };
        let line = s.to_string();
        assert!(!line.contains('\n'));
        assert!(
            line.contains(
                "echoes=4 echoes_unmatched=0 state_age_mean_ms=50.0 state_age_max_ms=75.5"
            ),
            "{line}"
        );
        assert!(line.starts_with("dcm-fleet summary: t=1.500s ticks=150"));
        assert!(
            line.contains("| robot 1: accepted=7 rejected=3 watchdog_stops=3"),
            "{line}"
        );
        assert!(line.contains("fault_drop_out=2"));
    }
}
