//! Packets to the robots: one sequence counter per robot, shared by every kind sent to it
//! (PROTOCOL.md section 4). Protocol v2 ([`Outbound::authenticated`]): every packet tagged
//! under the robot's key, in the bridge's session (boot counter), sequences from 0. The insecure
//! v1 ([`Outbound::new`]): CRC only, sequences from a random value so a restarted bridge is
//! unlikely to look "old" to a robot. Encodes into an internal buffer; no allocation.

use dcm_wire::{
    Command, Direction, EncodeError, Header, Heartbeat, LinkKey, MAX_PACKET, Message, NodeState,
    Packet, Security, Stop, StopReason, TxCounter,
};

/// Builds the bridge's packets.
#[derive(Debug, Clone)]
pub struct Outbound {
    tx: Vec<TxCounter>,
    security: Vec<Security>,
    buf: [u8; MAX_PACKET],
}

impl Outbound {
    /// **Insecure** (protocol v1) counters for `robots` robots (by index), each starting at a
    /// random value.
    pub fn new(robots: usize) -> Self {
        Self::with_start((0..robots).map(|_| rand::random::<u32>()).collect())
    }

    /// Protocol v2: robot `i`'s packets tagged under `keys[i]`, in `session`.
    pub fn authenticated(keys: Vec<LinkKey>, session: u32) -> Self {
        Self {
            tx: keys.iter().map(|_| TxCounter::new(session, 0)).collect(),
            security: keys.into_iter().map(Security::Authenticated).collect(),
            buf: [0; MAX_PACKET],
        }
    }

    /// Insecure (v1) counters with given start values (tests).
    pub fn with_start(seqs: Vec<u32>) -> Self {
        Self {
            security: seqs.iter().map(|_| Security::Insecure).collect(),
            tx: seqs.into_iter().map(|s| TxCounter::new(0, s)).collect(),
            buf: [0; MAX_PACKET],
        }
    }

    /// The sequence number the next packet to robot `index` carries.
    pub fn next_seq(&self, index: usize) -> Option<u32> {
        self.tx.get(index).map(|t| t.peek().1)
    }

    /// A Command `cmd` for robot `id` (at `index`).
    pub fn command(
        &mut self,
        index: usize,
        id: u16,
        now_us: u64,
        cmd: Command,
    ) -> Result<&[u8], EncodeError> {
        self.build(index, id, now_us, Message::Command(cmd))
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
        let (Some(tx), Some(security)) = (self.tx.get_mut(index), self.security.get(index)) else {
            return Err(EncodeError::BufferTooSmall { needed, got: 0 });
        };
        let (session, seq) = tx.peek();
        let packet = Packet::new(
            Header {
                robot_id: id,
                flags: 0,
                seq,
                timestamp_us: now_us,
            },
            message,
        );
        let n = security.seal(&packet, Direction::ToRobot, session, &mut self.buf)?;
        tx.advance();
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
        let cmd = |left, right, validity_ms, state_echo| Command {
            left,
            right,
            validity_ms,
            stop: false,
            state_echo,
        };
        let p = decode(o.command(0, 0, 5, cmd(100, -100, 240, Some(0))).unwrap()).unwrap();
        assert_eq!(p.header.robot_id, 0);
        assert_eq!(p.header.seq, u32::MAX);
        assert_eq!(p.header.timestamp_us, 5);
        assert_eq!(
            p.message,
            Message::Command(Command {
                left: 100,
                right: -100,
                validity_ms: 240,
                stop: false,
                state_echo: Some(0)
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

    #[test]
    fn authenticated_packets_carry_the_session_and_each_robots_key() {
        let keys = [LinkKey::from_bytes(&[1; 32]), LinkKey::from_bytes(&[2; 32])];
        let mut o = Outbound::authenticated(keys.to_vec(), 44);
        let echo = Command {
            left: 10,
            right: 10,
            validity_ms: 100,
            stop: false,
            state_echo: Some(0xAB),
        };
        let b = o.command(1, 1, 5, echo).unwrap().to_vec();
        let (p, dir, session) = dcm_wire::decode_v2(&b, &keys[1]).unwrap();
        assert_eq!((p.header.seq, dir, session), (0, Direction::ToRobot, 44));
        assert_eq!(p.message, Message::Command(echo));
        // Command flags (payload byte 6) bit 1 and the echo (byte 7) on the wire.
        assert_eq!((b[26 + 6], b[26 + 7]), (0x02, 0xAB));
        assert_eq!(
            dcm_wire::decode_v2(&b, &keys[0]),
            Err(dcm_wire::DecodeError::BadTag)
        );
        assert_eq!(o.next_seq(1), Some(1));
        assert_eq!(o.next_seq(0), Some(0));
    }
}
