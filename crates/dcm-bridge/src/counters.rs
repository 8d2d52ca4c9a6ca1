//! The bridge's counters and the once-per-second summary line.

use dcm_config::{GateCounts, Implausible};
use dcm_wire::RxCounters;

use crate::gate::StopCause;

/// Everything the bridge counts since start. Plain fields; [`BridgeCounters::since`] gives
/// per-interval deltas.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct BridgeCounters {
    /// Datagrams from the robots: accepted, and each reject reason (foreign source, wrong
    /// robot, unexpected kind, every decode error, duplicate, old; lost sequence numbers).
    pub rx: RxCounters,
    /// Accepted Telemetry packets.
    pub telemetry: u64,
    /// Accepted Heartbeat packets.
    pub heartbeats_rx: u64,
    /// UDP receive errors (other than timeouts).
    pub recv_errors: u64,
    /// Command packets sent.
    pub commands_sent: u64,
    /// Stop packets sent, by [`StopCause::index`].
    pub stops_sent: [u64; StopCause::COUNT],
    /// Loop iterations in which the gate stopped every robot.
    pub stop_all_ticks: u64,
    /// Heartbeat packets sent.
    pub heartbeats_sent: u64,
    /// UDP send errors.
    pub send_errors: u64,
    /// Packets that could not be encoded.
    pub encode_errors: u64,
    /// `RobotStates` messages published.
    pub states_published: u64,
    /// `RssiBatch` messages published.
    pub rssi_batches: u64,
    /// RSSI samples published.
    pub rssi_samples: u64,
    /// RSSI entries dropped: unknown peer or the robot itself.
    pub rssi_rejected: u64,
    /// RSSI samples lost: a failed publish or too many waiting.
    pub rssi_lost: u64,
    /// Poses the plausibility gate dropped, per robot and reason.
    pub gated_poses: GateCounts,
    /// RSSI readings the plausibility gate dropped (never forwarded), per reporting robot and
    /// reason.
    pub gated_readings: GateCounts,
    /// Failed IPC publishes (states or RSSI).
    pub publish_errors: u64,
    /// Failed IPC polls of the command subscriber.
    pub poll_errors: u64,
    /// Command messages received (valid, as counted by the subscriber).
    pub commands_received: u64,
    /// Command messages the subscriber rejected (bad magic, version, counts, mode).
    pub commands_rejected: u64,
    /// Loop iterations.
    pub ticks: u64,
    /// Iterations that started more than one period late (the schedule was reset).
    pub overruns: u64,
    /// SIGHUP reloads applied.
    pub reloads: u64,
    /// SIGHUP reloads refused (the file did not load).
    pub reload_errors: u64,
}

impl BridgeCounters {
    /// Stop packets sent for any cause.
    pub fn stops_total(&self) -> u64 {
        self.stops_sent
            .iter()
            .fold(0u64, |a, b| a.saturating_add(*b))
    }

    /// Stop packets sent for `cause`.
    pub fn stops(&self, cause: StopCause) -> u64 {
        self.stops_sent.get(cause.index()).copied().unwrap_or(0)
    }

    /// Counts one Stop packet for `cause`.
    pub fn count_stop(&mut self, cause: StopCause) {
        if let Some(c) = self.stops_sent.get_mut(cause.index()) {
            *c = c.saturating_add(1);
        }
    }

    /// Field-wise `self - earlier` (saturating).
    pub fn since(&self, earlier: &BridgeCounters) -> BridgeCounters {
        let d = |a: u64, b: u64| a.saturating_sub(b);
        let mut stops = [0u64; StopCause::COUNT];
        for (i, s) in stops.iter_mut().enumerate() {
            *s = d(
                self.stops_sent.get(i).copied().unwrap_or(0),
                earlier.stops_sent.get(i).copied().unwrap_or(0),
            );
        }
        BridgeCounters {
            rx: self.rx.since(&earlier.rx),
            telemetry: d(self.telemetry, earlier.telemetry),
            heartbeats_rx: d(self.heartbeats_rx, earlier.heartbeats_rx),
            recv_errors: d(self.recv_errors, earlier.recv_errors),
            commands_sent: d(self.commands_sent, earlier.commands_sent),
            stops_sent: stops,
            stop_all_ticks: d(self.stop_all_ticks, earlier.stop_all_ticks),
            heartbeats_sent: d(self.heartbeats_sent, earlier.heartbeats_sent),
            send_errors: d(self.send_errors, earlier.send_errors),
            encode_errors: d(self.encode_errors, earlier.encode_errors),
            states_published: d(self.states_published, earlier.states_published),
            rssi_batches: d(self.rssi_batches, earlier.rssi_batches),
            rssi_samples: d(self.rssi_samples, earlier.rssi_samples),
            rssi_rejected: d(self.rssi_rejected, earlier.rssi_rejected),
            rssi_lost: d(self.rssi_lost, earlier.rssi_lost),
            gated_poses: self.gated_poses.since(&earlier.gated_poses),
            gated_readings: self.gated_readings.since(&earlier.gated_readings),
            publish_errors: d(self.publish_errors, earlier.publish_errors),
            poll_errors: d(self.poll_errors, earlier.poll_errors),
            commands_received: d(self.commands_received, earlier.commands_received),
            commands_rejected: d(self.commands_rejected, earlier.commands_rejected),
            ticks: d(self.ticks, earlier.ticks),
            overruns: d(self.overruns, earlier.overruns),
            reloads: d(self.reloads, earlier.reloads),
            reload_errors: d(self.reload_errors, earlier.reload_errors),
        }
    }

    /// The non-zero receive reject reasons as `reason=n` pairs (`none` if there are none).
    pub fn rejects_text(&self) -> String {
        let r = &self.rx;
        let pairs = [
            ("foreign_source", r.foreign_source),
            ("wrong_robot", r.wrong_robot),
            ("unexpected_kind", r.unexpected_kind),
            ("duplicate", r.duplicate),
            ("old", r.old),
            ("old_session", r.old_session),
            ("truncated", r.truncated),
            ("oversized", r.oversized),
            ("bad_magic", r.bad_magic),
            ("wrong_version", r.wrong_version),
            ("length_mismatch", r.length_mismatch),
            ("bad_crc", r.bad_crc),
            ("bad_tag", r.bad_tag),
            ("bad_direction", r.bad_direction),
            ("unknown_kind", r.unknown_kind),
            ("bad_payload_length", r.bad_payload_length),
            ("too_many_peers", r.too_many_peers),
            ("non_finite", r.non_finite),
            ("commands_ipc", self.commands_rejected),
        ];
        join_nonzero(&pairs)
    }

    /// The totals since start, for the exit log: every counter of the summary line as a count,
    /// and the plausibility drops robot by robot.
    pub fn totals_line(&self) -> String {
        let by_robot = |g: &GateCounts| {
            if g.total() == 0 {
                "none".to_string()
            } else {
                g.describe_robots()
            }
        };
        format!(
            "telemetry {}; commands {}; stops {} ({}); states {}; rssi samples {} (rejected {}, \
             lost {}); rejects {} ({}); lost seq {}; implausible poses {} ({}) [{}]; \
             implausible readings {} ({}) [{}]",
            self.telemetry,
            self.commands_sent,
            self.stops_total(),
            self.stops_text(),
            self.states_published,
            self.rssi_samples,
            self.rssi_rejected,
            self.rssi_lost,
            self.rx.rejected().saturating_add(self.commands_rejected),
            self.rejects_text(),
            self.rx.lost,
            self.gated_poses.total(),
            gate_text(&self.gated_poses),
            by_robot(&self.gated_poses),
            self.gated_readings.total(),
            gate_text(&self.gated_readings),
            by_robot(&self.gated_readings),
        )
    }

    /// The non-zero stop causes as `cause=n` pairs (`none` if there are none).
    pub fn stops_text(&self) -> String {
        let pairs: Vec<(&str, u64)> = StopCause::ALL
            .iter()
            .map(|c| (c.as_str(), self.stops(*c)))
            .collect();
        join_nonzero(&pairs)
    }
}

/// The reasons with drops as `reason=n` pairs, all robots (`none` if there are none).
fn gate_text(g: &GateCounts) -> String {
    let pairs: Vec<(&str, u64)> = Implausible::ALL
        .iter()
        .map(|w| (w.as_str(), g.reason_total(*w)))
        .collect();
    join_nonzero(&pairs)
}

fn join_nonzero(pairs: &[(&str, u64)]) -> String {
    let items: Vec<String> = pairs
        .iter()
        .filter(|(_, n)| *n > 0)
        .map(|(k, n)| format!("{k}={n}"))
        .collect();
    if items.is_empty() {
        "none".into()
    } else {
        items.join(",")
    }
}

/// The summary of one interval: `delta` over `secs` seconds, `alive` of `robots` robots.
pub fn summary_line(delta: &BridgeCounters, secs: f64, alive: usize, robots: usize) -> String {
    let per_s = |n: u64| {
        if secs > 0.0 { n as f64 / secs } else { 0.0 }
    };
    format!(
        "robots alive {alive}/{robots}; telemetry {:.1}/s; commands {:.1}/s; stops {} ({}); \
         states {:.1}/s; rssi {:.1}/s (rejected {}, lost {}); implausible poses {} ({}), \
         readings {} ({}); rejects {} ({}); lost seq {}; send errors {}; overruns {}",
        per_s(delta.telemetry),
        per_s(delta.commands_sent),
        delta.stops_total(),
        delta.stops_text(),
        per_s(delta.states_published),
        per_s(delta.rssi_samples),
        delta.rssi_rejected,
        delta.rssi_lost,
        delta.gated_poses.total(),
        gate_text(&delta.gated_poses),
        delta.gated_readings.total(),
        gate_text(&delta.gated_readings),
        delta.rx.rejected().saturating_add(delta.commands_rejected),
        delta.rejects_text(),
        delta.rx.lost,
        delta.send_errors,
        delta.overruns,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deltas_and_text() {
        let mut a = BridgeCounters::default();
        a.count_stop(StopCause::Stale);
        a.telemetry = 10;
        let mut b = a.clone();
        b.count_stop(StopCause::Stale);
        b.count_stop(StopCause::NoCommands);
        b.telemetry = 30;
        b.rx.foreign_source = 2;
        b.rx.bad_crc = 1;
        let d = b.since(&a);
        assert_eq!(d.telemetry, 20);
        assert_eq!(d.stops_total(), 2);
        assert_eq!(d.stops_text(), "no_commands=1,stale=1");
        assert_eq!(d.rejects_text(), "foreign_source=2,bad_crc=1");
        assert_eq!(BridgeCounters::default().rejects_text(), "none");
        let line = summary_line(&d, 2.0, 3, 5);
        assert!(
            line.starts_with("robots alive 3/5; telemetry 10.0/s;"),
            "{line}"
        );
        assert!(
            line.contains("rejects 3 (foreign_source=2,bad_crc=1)"),
            "{line}"
        );
        assert!(
            line.contains("implausible poses 0 (none), readings 0 (none);"),
            "{line}"
        );
    }

    #[test]
    fn gate_drops_are_in_the_summary_and_the_totals() {
        let a = BridgeCounters::default();
        let mut b = a.clone();
        b.gated_poses.count(0, Implausible::Jump);
        b.gated_poses.count(0, Implausible::Jump);
        b.gated_readings.count(2, Implausible::RssiRange);
        b.gated_readings.count(3, Implausible::TooOld);
        let line = summary_line(&b.since(&a), 1.0, 5, 5);
        assert!(
            line.contains("implausible poses 2 (jump=2), readings 2 (rssi_range=1,too_old=1);"),
            "{line}"
        );
        // The next interval has none of them.
        let line = summary_line(&b.since(&b), 1.0, 5, 5);
        assert!(
            line.contains("implausible poses 0 (none), readings 0 (none);"),
            "{line}"
        );
        let t = b.totals_line();
        assert!(
            t.contains("implausible poses 2 (jump=2) [robot 0: jump=2]"),
            "{t}"
        );
        assert!(
            t.contains(
                "implausible readings 2 (rssi_range=1,too_old=1) [robot 2: rssi_range=1; robot 3: too_old=1]"
            ),
            "{t}"
        );
    }
}
