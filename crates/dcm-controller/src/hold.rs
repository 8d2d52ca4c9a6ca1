//! When to tell the operator about a task hold (the step held the task because a tree link
//! is not certified, `control.hold_task_while_uncertified`): once when a hold starts, once
//! more when it has lasted long, and once when it ends. A tick that stops the team neither
//! starts nor ends a hold (the stop has its own log line).

/// A change worth a log line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HoldChange {
    /// The task is held and has been for this many ticks: 0 when the hold starts, the
    /// warning threshold when it has lasted long.
    Held(u64),
    /// The hold ended after this many ticks.
    Ended(u64),
}

/// Tracks one hold at a time.
#[derive(Debug, Clone)]
pub struct HoldTracker {
    since: Option<u64>,
    warn_after: u64,
}

impl HoldTracker {
    /// A tracker that reports a hold as long once it lasts `warn_after` ticks (at least 1).
    pub fn new(warn_after: u64) -> Self {
        Self {
            since: None,
            warn_after: warn_after.max(1),
        }
    }

    /// Feeds tick `tick`: `held` when its step held the task after the warm-up, `stopped`
    /// when the tick stopped the team instead of sending commands.
    pub fn update(&mut self, tick: u64, held: bool, stopped: bool) -> Option<HoldChange> {
        if stopped {
            return None;
        }
        match (held, self.since) {
            (true, None) => {
                self.since = Some(tick);
                Some(HoldChange::Held(0))
            }
            (true, Some(since)) if tick.saturating_sub(since) == self.warn_after => {
                Some(HoldChange::Held(self.warn_after))
            }
            (false, Some(since)) => {
                self.since = None;
                Some(HoldChange::Ended(tick.saturating_sub(since)))
            }
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against a hand-written timeline: held at ticks 3-9, a stop at 5 that changes
    /// nothing, long after 4 ticks (at 7), ended at 10; a second hold at 12-13.
    #[test]
    fn one_line_per_change_and_one_warning_per_long_hold() {
        let mut t = HoldTracker::new(4);
        let mut got = vec![];
        for tick in 1..=15u64 {
            let held = (3..=9).contains(&tick) || (12..=13).contains(&tick);
            let stopped = tick == 5;
            if let Some(c) = t.update(tick, held && !stopped, stopped) {
                got.push((tick, c));
            }
        }
        assert_eq!(
            got,
            vec![
                (3, HoldChange::Held(0)),
                (7, HoldChange::Held(4)),
                (10, HoldChange::Ended(7)),
                (12, HoldChange::Held(0)),
                (14, HoldChange::Ended(2)),
            ]
        );
    }
}
