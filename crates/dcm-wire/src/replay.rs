//! The v2 replay window (`docs/PROTOCOL.md` section 4): one per sender stream, fed **only**
//! with authenticated packets, so a forged packet can never move it.
//!
//! A sender's packets are ordered by `(session, sequence)`, compared lexicographically as
//! plain unsigned integers (no wrap-around): the session is the sender's boot counter and only
//! grows; the sequence counts packets within a session. A packet is accepted iff it is newer
//! than the newest accepted one; a sender that reboots comes back with a higher session and is
//! accepted at once (its sequence restarts). Nothing else resets the window: there is no
//! time-out resynchronisation in v2, so a replay after a silence is still refused.

/// Outcome of offering one authenticated `(session, sequence)` to a [`ReplayWindow`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReplayVerdict {
    /// Newer than everything accepted so far: accept.
    Accepted {
        /// Sequence numbers skipped since the previous accepted packet of the same session
        /// (0 for the first packet of a stream or of a new session).
        lost: u32,
        /// `true` when the packet opened a new (higher) session: the sender restarted.
        new_session: bool,
    },
    /// Same session and sequence as the newest accepted packet.
    Duplicate,
    /// Same session, lower sequence (reordered or replayed).
    Old,
    /// A lower session than the current one (a replay from before the sender's reboot).
    OldSession,
}

impl ReplayVerdict {
    /// `true` for [`ReplayVerdict::Accepted`].
    pub const fn is_accepted(self) -> bool {
        matches!(self, ReplayVerdict::Accepted { .. })
    }
}

/// The newest accepted `(session, sequence)` of one sender stream.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReplayWindow {
    newest: Option<(u32, u32)>,
}

impl ReplayWindow {
    /// A window that has accepted nothing (the first authenticated packet is accepted).
    pub const fn new() -> Self {
        Self { newest: None }
    }

    /// What [`ReplayWindow::accept`] would answer, without changing the window.
    pub fn classify(&self, session: u32, seq: u32) -> ReplayVerdict {
        let Some((s, q)) = self.newest else {
            return ReplayVerdict::Accepted {
                lost: 0,
                new_session: false,
            };
        };
        if session > s {
            ReplayVerdict::Accepted {
                lost: 0,
                new_session: true,
            }
        } else if session < s {
            ReplayVerdict::OldSession
        } else if seq > q {
            ReplayVerdict::Accepted {
                lost: seq - q - 1,
                new_session: false,
            }
        } else if seq == q {
            ReplayVerdict::Duplicate
        } else {
            ReplayVerdict::Old
        }
    }

    /// Classifies an **authenticated** packet's `(session, seq)` and, if accepted, makes it the
    /// newest. Never call it for a packet whose tag was not verified.
    pub fn accept(&mut self, session: u32, seq: u32) -> ReplayVerdict {
        let v = self.classify(session, seq);
        if v.is_accepted() {
            self.newest = Some((session, seq));
        }
        v
    }

    /// The newest accepted `(session, sequence)`, if any.
    pub const fn newest(&self) -> Option<(u32, u32)> {
        self.newest
    }
}

/// The sending side of one v2 stream: the session (boot counter) and the next sequence number.
/// When the sequence would wrap, the session is incremented and the sequence restarts at 0, so
/// the receiver's order never wraps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TxCounter {
    session: u32,
    seq: u32,
}

impl TxCounter {
    /// A stream starting at `(session, seq)`.
    pub const fn new(session: u32, seq: u32) -> Self {
        Self { session, seq }
    }

    /// The `(session, seq)` the next packet carries.
    pub const fn peek(&self) -> (u32, u32) {
        (self.session, self.seq)
    }

    /// Moves past the packet just sent.
    pub fn advance(&mut self) {
        match self.seq.checked_add(1) {
            Some(s) => self.seq = s,
            None => {
                self.session = self.session.wrapping_add(1);
                self.seq = 0;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn orders_by_session_then_sequence() {
        let mut w = ReplayWindow::new();
        assert!(w.accept(5, 100).is_accepted());
        assert_eq!(w.accept(5, 100), ReplayVerdict::Duplicate);
        assert_eq!(w.accept(5, 99), ReplayVerdict::Old);
        assert_eq!(
            w.accept(5, 103),
            ReplayVerdict::Accepted {
                lost: 2,
                new_session: false
            }
        );
        // Reboot: a higher session with a restarted sequence.
        assert_eq!(
            w.accept(6, 0),
            ReplayVerdict::Accepted {
                lost: 0,
                new_session: true
            }
        );
        // Replays from before the reboot, however high their sequence.
        assert_eq!(w.accept(5, u32::MAX), ReplayVerdict::OldSession);
        assert_eq!(w.newest(), Some((6, 0)));
    }

    #[test]
    fn sender_bumps_the_session_instead_of_wrapping() {
        let mut t = TxCounter::new(9, u32::MAX);
        assert_eq!(t.peek(), (9, u32::MAX));
        t.advance();
        assert_eq!(t.peek(), (10, 0));
    }
}
