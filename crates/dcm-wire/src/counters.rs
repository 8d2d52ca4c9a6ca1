//! Receive statistics: every accepted packet and every reject reason, counted.

use crate::error::DecodeError;
use crate::replay::ReplayVerdict;
use crate::seq::SeqVerdict;

/// Counters of one receiver. Plain fields so callers can add their own checks.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RxCounters {
    /// Packets accepted and acted upon.
    pub accepted: u64,
    /// [`DecodeError::Truncated`].
    pub truncated: u64,
    /// [`DecodeError::Oversized`].
    pub oversized: u64,
    /// [`DecodeError::BadMagic`].
    pub bad_magic: u64,
    /// [`DecodeError::WrongVersion`].
    pub wrong_version: u64,
    /// [`DecodeError::LengthMismatch`].
    pub length_mismatch: u64,
    /// [`DecodeError::BadCrc`].
    pub bad_crc: u64,
    /// [`DecodeError::BadTag`] (v2: forged, corrupted, or another robot's key).
    pub bad_tag: u64,
    /// [`DecodeError::BadDirection`] (v2: e.g. a reflected packet).
    pub bad_direction: u64,
    /// [`DecodeError::UnknownKind`].
    pub unknown_kind: u64,
    /// [`DecodeError::BadPayloadLength`].
    pub bad_payload_length: u64,
    /// [`DecodeError::TooManyPeers`].
    pub too_many_peers: u64,
    /// [`DecodeError::NonFinite`].
    pub non_finite: u64,
    /// [`SeqVerdict::Duplicate`].
    pub duplicate: u64,
    /// [`SeqVerdict::Old`] / [`ReplayVerdict::Old`].
    pub old: u64,
    /// [`ReplayVerdict::OldSession`] (v2: a replay from before the sender's reboot).
    pub old_session: u64,
    /// v2: accepted packets that opened a new sender session (the sender restarted).
    pub new_sessions: u64,
    /// Valid packets addressed to another robot id.
    pub wrong_robot: u64,
    /// Valid packets of a kind this receiver does not take (e.g. Telemetry sent to a robot).
    pub unexpected_kind: u64,
    /// Datagrams from a source address this receiver does not listen to.
    pub foreign_source: u64,
    /// Sequence numbers skipped over by accepted packets (lost or late).
    pub lost: u64,
}

impl RxCounters {
    /// Counts one decode failure under its reason.
    pub fn record_decode_error(&mut self, err: &DecodeError) {
        let slot = match err {
            DecodeError::Truncated { .. } => &mut self.truncated,
            DecodeError::Oversized { .. } => &mut self.oversized,
            DecodeError::BadMagic { .. } => &mut self.bad_magic,
            DecodeError::WrongVersion { .. } => &mut self.wrong_version,
            DecodeError::LengthMismatch { .. } => &mut self.length_mismatch,
            DecodeError::BadCrc { .. } => &mut self.bad_crc,
            DecodeError::BadTag => &mut self.bad_tag,
            DecodeError::BadDirection { .. } => &mut self.bad_direction,
            DecodeError::UnknownKind { .. } => &mut self.unknown_kind,
            DecodeError::BadPayloadLength { .. } => &mut self.bad_payload_length,
            DecodeError::TooManyPeers { .. } => &mut self.too_many_peers,
            DecodeError::NonFinite { .. } => &mut self.non_finite,
        };
        *slot = slot.saturating_add(1);
    }

    /// Counts a sequence verdict: accepted (plus its lost gap), duplicate or old.
    pub fn record_seq(&mut self, verdict: SeqVerdict) {
        match verdict {
            SeqVerdict::Accepted { lost } => {
                self.accepted = self.accepted.saturating_add(1);
                self.lost = self.lost.saturating_add(u64::from(lost));
            }
            SeqVerdict::Duplicate => self.duplicate = self.duplicate.saturating_add(1),
            SeqVerdict::Old => self.old = self.old.saturating_add(1),
        }
    }

    /// Counts a v2 replay-window verdict: accepted (plus its lost gap and a new session),
    /// duplicate, old or old session.
    pub fn record_replay(&mut self, verdict: ReplayVerdict) {
        match verdict {
            ReplayVerdict::Accepted { lost, new_session } => {
                self.accepted = self.accepted.saturating_add(1);
                self.lost = self.lost.saturating_add(u64::from(lost));
                if new_session {
                    self.new_sessions = self.new_sessions.saturating_add(1);
                }
            }
            ReplayVerdict::Duplicate => self.duplicate = self.duplicate.saturating_add(1),
            ReplayVerdict::Old => self.old = self.old.saturating_add(1),
            ReplayVerdict::OldSession => self.old_session = self.old_session.saturating_add(1),
        }
    }

    /// Datagrams that failed to decode.
    pub fn decode_errors(&self) -> u64 {
        [
            self.truncated,
            self.oversized,
            self.bad_magic,
            self.wrong_version,
            self.length_mismatch,
            self.bad_crc,
            self.bad_tag,
            self.bad_direction,
            self.unknown_kind,
            self.bad_payload_length,
            self.too_many_peers,
            self.non_finite,
        ]
        .iter()
        .fold(0u64, |a, b| a.saturating_add(*b))
    }

    /// All dropped datagrams: decode errors, duplicates, old, old session, wrong robot,
    /// unexpected kind,
    /// foreign source.
    pub fn rejected(&self) -> u64 {
        [
            self.decode_errors(),
            self.duplicate,
            self.old,
            self.old_session,
            self.wrong_robot,
            self.unexpected_kind,
            self.foreign_source,
        ]
        .iter()
        .fold(0u64, |a, b| a.saturating_add(*b))
    }

    /// Field-wise `self - earlier` (saturating), for per-interval summaries.
    pub fn since(&self, earlier: &RxCounters) -> RxCounters {
        let d = |a: u64, b: u64| a.saturating_sub(b);
        RxCounters {
            accepted: d(self.accepted, earlier.accepted),
            truncated: d(self.truncated, earlier.truncated),
            oversized: d(self.oversized, earlier.oversized),
            bad_magic: d(self.bad_magic, earlier.bad_magic),
            wrong_version: d(self.wrong_version, earlier.wrong_version),
            length_mismatch: d(self.length_mismatch, earlier.length_mismatch),
            bad_crc: d(self.bad_crc, earlier.bad_crc),
            bad_tag: d(self.bad_tag, earlier.bad_tag),
            bad_direction: d(self.bad_direction, earlier.bad_direction),
            unknown_kind: d(self.unknown_kind, earlier.unknown_kind),
            bad_payload_length: d(self.bad_payload_length, earlier.bad_payload_length),
            too_many_peers: d(self.too_many_peers, earlier.too_many_peers),
            non_finite: d(self.non_finite, earlier.non_finite),
            duplicate: d(self.duplicate, earlier.duplicate),
            old: d(self.old, earlier.old),
            old_session: d(self.old_session, earlier.old_session),
            new_sessions: d(self.new_sessions, earlier.new_sessions),
            wrong_robot: d(self.wrong_robot, earlier.wrong_robot),
            unexpected_kind: d(self.unexpected_kind, earlier.unexpected_kind),
            foreign_source: d(self.foreign_source, earlier.foreign_source),
            lost: d(self.lost, earlier.lost),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_reason_lands_in_its_own_counter() {
        let mut c = RxCounters::default();
        c.record_decode_error(&DecodeError::BadCrc {
            computed: 1,
            received: 2,
        });
        c.record_decode_error(&DecodeError::WrongVersion { got: 9 });
        c.record_seq(SeqVerdict::Accepted { lost: 3 });
        c.record_seq(SeqVerdict::Duplicate);
        c.record_seq(SeqVerdict::Old);
        assert_eq!((c.bad_crc, c.wrong_version), (1, 1));
        assert_eq!((c.accepted, c.lost, c.duplicate, c.old), (1, 3, 1, 1));
        assert_eq!(c.decode_errors(), 2);
        assert_eq!(c.rejected(), 4);
        let later = RxCounters { accepted: 5, ..c };
        assert_eq!(later.since(&c).accepted, 4);
        assert_eq!(later.since(&c).rejected(), 0);
    }
}
