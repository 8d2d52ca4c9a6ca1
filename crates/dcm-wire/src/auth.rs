//! Protocol v2: authenticated frames (`docs/PROTOCOL.md` sections 2 and 3).
//!
//! A v2 packet is `header (26 bytes) | payload | tag (16 bytes)`, where the tag is
//! HMAC-SHA-256 under the robot's 256-bit link key over every byte before it, truncated to its
//! first 16 bytes (as MAVLink 2 message signing truncates its SHA-256 signature). The tag is
//! compared in constant time (`hmac`'s `verify_truncated_left`). The header carries the
//! direction (so a robot's packet reflected back to it is refused) and the sender's session (a
//! boot counter) that, with the sequence number, orders the sender's packets for the replay
//! window ([`crate::ReplayWindow`]).
//!
//! Nothing here allocates except the Telemetry peer list of a decoded packet (as in v1).

use hmac::{Hmac, Mac};
use sha2::Sha256;

use crate::bytes::{Reader, Writer};
use crate::codec::{decode_payload, validate, write_payload};
use crate::error::{DecodeError, EncodeError};
use crate::layout::{
    KEY_LEN, MAGIC, MAX_PACKET, TAG_LEN, V2_HEADER_LEN, V2_MAX_PAYLOAD, V2_OVERHEAD, VERSION,
    VERSION_V2,
};
use crate::message::{Header, Kind, Packet};

type HmacSha256 = Hmac<Sha256>;

/// A robot's 256-bit link key, with the HMAC key schedule computed once (cloned per packet, no
/// allocation). `Debug` never prints the key.
#[derive(Clone)]
pub struct LinkKey {
    mac: HmacSha256,
}

impl LinkKey {
    /// The key of these 32 bytes.
    pub fn from_bytes(bytes: &[u8; KEY_LEN]) -> Self {
        // HMAC zero-pads a key shorter than the hash's 64-byte block (RFC 2104), so keying with
        // the padded block is the same MAC and cannot fail.
        let mut block = [0u8; 64];
        if let Some(head) = block.get_mut(..KEY_LEN) {
            head.copy_from_slice(bytes);
        }
        Self {
            mac: <HmacSha256 as hmac::digest::KeyInit>::new(&block.into()),
        }
    }

    /// The 16-byte tag of `data` (HMAC-SHA-256, first 16 bytes).
    pub fn tag(&self, data: &[u8]) -> [u8; TAG_LEN] {
        let mut mac = self.mac.clone();
        mac.update(data);
        let full = mac.finalize().into_bytes();
        let mut out = [0u8; TAG_LEN];
        out.copy_from_slice(full.get(..TAG_LEN).unwrap_or(&[0u8; TAG_LEN]));
        out
    }

    /// `true` if `tag` is the tag of `data`; constant-time in the tag's contents.
    pub fn verify(&self, data: &[u8], tag: &[u8]) -> bool {
        if tag.len() != TAG_LEN {
            return false;
        }
        let mut mac = self.mac.clone();
        mac.update(data);
        mac.verify_truncated_left(tag).is_ok()
    }
}

impl core::fmt::Debug for LinkKey {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("LinkKey(..)")
    }
}

/// Which way a v2 packet travels: the header byte at offset 6, covered by the tag.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Direction {
    /// 0: base station -> robot (Command, Heartbeat, Stop).
    ToRobot,
    /// 1: robot -> base station (Telemetry, Heartbeat).
    ToBase,
}

impl Direction {
    /// The direction byte on the wire.
    pub const fn as_u8(self) -> u8 {
        match self {
            Direction::ToRobot => 0,
            Direction::ToBase => 1,
        }
    }

    /// Parses a direction byte.
    pub const fn from_u8(v: u8) -> Option<Direction> {
        match v {
            0 => Some(Direction::ToRobot),
            1 => Some(Direction::ToBase),
            _ => None,
        }
    }
}

/// A received, checked packet with what the receiver needs for its replay window.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Header fields and body.
    pub packet: Packet,
    /// The sender's session (v2), `None` for an (insecure) v1 packet.
    pub session: Option<u32>,
}

/// The unauthenticated header fields of a v2 datagram that passed the structural checks
/// (length, magic, version, payload length): enough to pick the key to verify it with. Nothing
/// here may be acted on before [`decode_v2`] verified the tag.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Unverified {
    /// The robot id the datagram claims.
    pub robot_id: u16,
    /// Its kind byte.
    pub kind: u8,
}

/// Encodes `packet` as a v2 frame sent in direction `dir` by a sender in session `session`,
/// tagged with `key`, into the start of `buf`; returns the bytes written. Does not allocate.
pub fn encode_v2(
    packet: &Packet,
    dir: Direction,
    session: u32,
    key: &LinkKey,
    buf: &mut [u8],
) -> Result<usize, EncodeError> {
    validate(&packet.message)?;
    let flags = u8::try_from(packet.header.flags).map_err(|_| EncodeError::ReservedValue {
        field: "header flags",
    })?;
    let payload_len = packet.message.payload_len();
    let total = V2_OVERHEAD + payload_len;
    let too_small = EncodeError::BufferTooSmall {
        needed: total,
        got: buf.len(),
    };
    if buf.len() < total || total > MAX_PACKET {
        return Err(too_small);
    }
    let len_field = u16::try_from(payload_len).map_err(|_| too_small)?;
    let h = &packet.header;
    let mut w = Writer::new(buf);
    (|| {
        w.put(&MAGIC)?;
        w.u8(VERSION_V2)?;
        w.u8(packet.message.kind().as_u8())?;
        w.u16(h.robot_id)?;
        w.u8(dir.as_u8())?;
        w.u8(flags)?;
        w.u32(session)?;
        w.u32(h.seq)?;
        w.u64(h.timestamp_us)?;
        w.u16(len_field)?;
        write_payload(&mut w, &packet.message)
    })()
    .ok_or(too_small)?;
    let body_end = w.pos();
    let tag = key.tag(buf.get(..body_end).ok_or(too_small)?);
    buf.get_mut(body_end..total)
        .ok_or(too_small)?
        .copy_from_slice(&tag);
    Ok(total)
}

/// The structural checks of a v2 datagram, in the order of PROTOCOL.md section 3: length,
/// magic, version, declared payload length. Returns the claimed robot id and kind, and the
/// payload length.
fn structure(buf: &[u8]) -> Result<(Unverified, usize), DecodeError> {
    if buf.len() > MAX_PACKET {
        return Err(DecodeError::Oversized { len: buf.len() });
    }
    let truncated = DecodeError::Truncated {
        needed: V2_OVERHEAD,
        got: buf.len(),
    };
    if buf.len() < V2_OVERHEAD {
        return Err(truncated);
    }
    let mut r = Reader::new(buf);
    let magic = [r.u8().ok_or(truncated)?, r.u8().ok_or(truncated)?];
    if magic != MAGIC {
        return Err(DecodeError::BadMagic { got: magic });
    }
    let version = r.u8().ok_or(truncated)?;
    if version != VERSION_V2 {
        return Err(DecodeError::WrongVersion { got: version });
    }
    let kind = r.u8().ok_or(truncated)?;
    let robot_id = r.u16().ok_or(truncated)?;
    let len_at = crate::layout::offset_v2::PAYLOAD_LEN;
    let mut len_bytes = [0u8; 2];
    len_bytes.copy_from_slice(buf.get(len_at..len_at + 2).ok_or(truncated)?);
    let payload_len = usize::from(u16::from_le_bytes(len_bytes));
    if payload_len > V2_MAX_PAYLOAD {
        return Err(DecodeError::Oversized {
            len: V2_OVERHEAD + payload_len,
        });
    }
    let total = V2_OVERHEAD + payload_len;
    if buf.len() < total {
        return Err(DecodeError::Truncated {
            needed: total,
            got: buf.len(),
        });
    }
    if buf.len() > total {
        return Err(DecodeError::LengthMismatch {
            declared: total,
            actual: buf.len(),
        });
    }
    Ok((Unverified { robot_id, kind }, payload_len))
}

/// Runs the structural checks of a v2 datagram and returns the robot id and kind it claims,
/// unauthenticated: the base station uses the id to pick the key to [`decode_v2`] with.
pub fn peek_v2(buf: &[u8]) -> Result<Unverified, DecodeError> {
    structure(buf).map(|(u, _)| u)
}

/// Decodes and verifies one v2 datagram under `key`.
///
/// Never panics. Checks in order: length, magic, version (2), declared payload length
/// (oversized / truncated / trailing bytes), **tag**, then — only on authenticated bytes — the
/// direction byte, kind and payload. Returns the packet and the sender's session.
/// The caller checks the direction against the one it takes ([`Security::open`] does).
pub fn decode_v2(buf: &[u8], key: &LinkKey) -> Result<(Packet, Direction, u32), DecodeError> {
    let (claimed, payload_len) = structure(buf)?;
    let body_end = V2_HEADER_LEN + payload_len;
    let truncated = DecodeError::Truncated {
        needed: V2_OVERHEAD,
        got: buf.len(),
    };
    let body = buf.get(..body_end).ok_or(truncated)?;
    let tag = buf.get(body_end..).ok_or(truncated)?;
    if !key.verify(body, tag) {
        return Err(DecodeError::BadTag);
    }
    let mut r = Reader::new(
        buf.get(crate::layout::offset_v2::DIRECTION..)
            .ok_or(truncated)?,
    );
    let dir_byte = r.u8().ok_or(truncated)?;
    let dir = Direction::from_u8(dir_byte).ok_or(DecodeError::BadDirection { got: dir_byte })?;
    let flags = r.u8().ok_or(truncated)?;
    let session = r.u32().ok_or(truncated)?;
    let seq = r.u32().ok_or(truncated)?;
    let timestamp_us = r.u64().ok_or(truncated)?;
    let kind = Kind::from_u8(claimed.kind).ok_or(DecodeError::UnknownKind { got: claimed.kind })?;
    let payload = buf.get(V2_HEADER_LEN..body_end).ok_or(truncated)?;
    let message = decode_payload(kind, payload)?;
    let header = Header {
        robot_id: claimed.robot_id,
        flags: u16::from(flags),
        seq,
        timestamp_us,
    };
    Ok((Packet { header, message }, dir, session))
}

/// How one end of a link protects its packets to and from one peer.
#[derive(Debug, Clone)]
pub enum Security {
    /// Protocol v1: CRC only, no authentication. Anyone on the network can drive the robot;
    /// only for a bench with an explicit `insecure` flag.
    Insecure,
    /// Protocol v2 under this robot's link key.
    Authenticated(LinkKey),
}

impl Security {
    /// `true` for [`Security::Authenticated`].
    pub fn is_authenticated(&self) -> bool {
        matches!(self, Security::Authenticated(_))
    }

    /// The protocol version byte this end speaks.
    pub fn version(&self) -> u8 {
        match self {
            Security::Insecure => VERSION,
            Security::Authenticated(_) => VERSION_V2,
        }
    }

    /// Encodes `packet` as v1 (insecure) or as a v2 frame in direction `dir` and session
    /// `session` (ignored by v1).
    pub fn seal(
        &self,
        packet: &Packet,
        dir: Direction,
        session: u32,
        buf: &mut [u8],
    ) -> Result<usize, EncodeError> {
        match self {
            Security::Insecure => crate::codec::encode(packet, buf),
            Security::Authenticated(key) => encode_v2(packet, dir, session, key, buf),
        }
    }

    /// Decodes and checks one datagram a receiver that takes direction `expect` got: v1
    /// (insecure; `session` is `None`) or v2 under the key, with the direction checked.
    pub fn open(&self, buf: &[u8], expect: Direction) -> Result<Frame, DecodeError> {
        match self {
            Security::Insecure => crate::codec::decode(buf).map(|packet| Frame {
                packet,
                session: None,
            }),
            Security::Authenticated(key) => {
                let (packet, dir, session) = decode_v2(buf, key)?;
                if dir != expect {
                    return Err(DecodeError::BadDirection { got: dir.as_u8() });
                }
                Ok(Frame {
                    packet,
                    session: Some(session),
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::message::{Command, Message};

    fn key(b: u8) -> LinkKey {
        LinkKey::from_bytes(&[b; KEY_LEN])
    }

    fn packet() -> Packet {
        Packet::new(
            Header {
                robot_id: 3,
                flags: 0,
                seq: 42,
                timestamp_us: 1_000_000,
            },
            Message::Command(Command {
                left: 300,
                right: -300,
                validity_ms: 250,
                stop: false,
                state_echo: None,
            }),
        )
    }

    #[test]
    fn round_trip_and_wrong_key() {
        let mut buf = [0u8; MAX_PACKET];
        let n = encode_v2(&packet(), Direction::ToRobot, 7, &key(1), &mut buf).unwrap();
        assert_eq!(n, V2_OVERHEAD + 8);
        let (p, d, s) = decode_v2(&buf[..n], &key(1)).unwrap();
        assert_eq!((p, d, s), (packet(), Direction::ToRobot, 7));
        assert_eq!(decode_v2(&buf[..n], &key(2)), Err(DecodeError::BadTag));
        assert_eq!(
            peek_v2(&buf[..n]),
            Ok(Unverified {
                robot_id: 3,
                kind: 1
            })
        );
    }

    #[test]
    fn reflected_packet_is_refused() {
        let s = Security::Authenticated(key(5));
        let mut buf = [0u8; MAX_PACKET];
        let n = s.seal(&packet(), Direction::ToBase, 1, &mut buf).unwrap();
        assert_eq!(
            s.open(&buf[..n], Direction::ToRobot),
            Err(DecodeError::BadDirection { got: 1 })
        );
        assert!(s.open(&buf[..n], Direction::ToBase).is_ok());
    }

    #[test]
    fn flags_above_a_byte_cannot_be_encoded() {
        let mut p = packet();
        p.header.flags = 0x100;
        let mut buf = [0u8; MAX_PACKET];
        assert!(matches!(
            encode_v2(&p, Direction::ToRobot, 0, &key(1), &mut buf),
            Err(EncodeError::ReservedValue { .. })
        ));
    }
}
