//! Packets to the robots: one sequence counter per robot, shared by every kind sent to it
//! (PROTOCOL.md section 4), starting at a random value so a restarted bridge is unlikely to look
//! "old" to a robot. Encodes into an internal buffer; no allocation.

use dcm_wire::{
    Command, EncodeError, Header, Heartbeat, MAX_PACKET, Message, NodeState, Packet, Stop,
    StopReason, encode,
};

/// Builds the bridge's packets.
#[derive(Debug, Clone)]
pub struct Outbound {
    seqs: Vec<u32>,
    buf: [u8; MAX_PACKET],
}

impl Outbound {
    /// Counters for `robots` robots (by index), each starting at a random value.
    pub fn new(robots: usize) -> Self {
        Self::with_start((0..robots).map(|_| rand::random::<u32>()).collect())
    }

    /// Counters with given start values (tests).
    pub fn with_start(seqs: Vec<u32>) -> Self {
        Self {
            seqs,
            buf: [0; MAX_PACKET],
        }
    }

    /// The sequence number the next packet to robot `index` carries.
    pub fn next_seq(&self, index: usize) -> Option<u32> {
        self.seqs.get(index).copied()
    }

    /// A Command for robot `id` (at `index`).
    pub fn command(
        &mut self,
        index: usize,
        id: u16,
        now_us: u64,
        left: i16,
        right: i16,
        validity_ms: u16,
    ) -> Result<&[u8], EncodeError> {
        let msg = Message::Command(Command {
            left,
            right,
            validity_ms,
            stop: false,
        });
        self.build(index, id, now_us, msg)
    }

    /// A Stop for robot `id` (at `index`).
    pub fn stop(
        &mut self,
        index: usize,
        id: u16,
        now_us: u64,
        reason: StopReason,
    ) -> Result<&[u8], EncodeError> {
        self.build(index, id, now_us, Message::Stop(Stop { reason }))
    }

    /// A Heartbeat for robot `id` (at `index`).
    pub fn heartbeat(
        &mut self,
        index: usize,
        id: u16,
        now_us: u64,
        state: NodeState,
        echo_timestamp_us: u64,
    ) -> Result<&[u8], EncodeError> {
        let msg = Message::Heartbeat(Heartbeat {
            state,
            echo_timestamp_us,
        });
        self.build(index, id, now_us, msg)
    }

    fn build(
        &mut self,
        index: usize,
        id: u16,
        now_us: u64,
        message: Message,
    ) -> Result<&[u8], EncodeError> {
        let needed = MAX_PACKET;
        let Some(seq) = self.seqs.get_mut(index) else {
            return Err(EncodeError::BufferTooSmall { needed, got: 0 });
        };
        let packet = Packet::new(
            Header {
                robot_id: id,
                flags: 0,
                seq: *seq,
                timestamp_us: now_us,
            },
            message,
        );
        let n = encode(&packet, &mut self.buf)?;
        *seq = seq.wrapping_add(1);
        self.buf
            .get(..n)
            .ok_or(EncodeError::BufferTooSmall { needed: n, got: 0 })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dcm_wire::decode;

    #[test]
    fn packets_decode_with_per_robot_sequences() {
        let mut o = Outbound::with_start(vec![u32::MAX, 10]);
        let p = decode(o.command(0, 0, 5, 100, -100, 240).unwrap()).unwrap();
        assert_eq!(p.header.robot_id, 0);
        assert_eq!(p.header.seq, u32::MAX);
        assert_eq!(p.header.timestamp_us, 5);
        assert_eq!(
            p.message,
            Message::Command(Command {
                left: 100,
                right: -100,
                validity_ms: 240,
                stop: false
            })
        );
        // The counter wraps and is shared by all kinds sent to robot 0.
        let p = decode(o.stop(0, 0, 6, StopReason::Safety).unwrap()).unwrap();
        assert_eq!(p.header.seq, 0);
        assert_eq!(
            p.message,
            Message::Stop(Stop {
                reason: StopReason::Safety
            })
        );
        let p = decode(o.heartbeat(1, 1, 7, NodeState::Stopped, 99).unwrap()).unwrap();
        assert_eq!((p.header.robot_id, p.header.seq), (1, 10));
        assert_eq!(
            p.message,
            Message::Heartbeat(Heartbeat {
                state: NodeState::Stopped,
                echo_timestamp_us: 99
            })
        );
        assert_eq!(o.next_seq(0), Some(1));
        assert_eq!(o.next_seq(1), Some(11));
        assert!(o.stop(2, 2, 0, StopReason::Safety).is_err());
    }
}
