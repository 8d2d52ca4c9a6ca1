//! `encode` and `decode`: the byte layout of `docs/PROTOCOL.md`.

use crate::bytes::{Reader, Writer};
use crate::error::{DecodeError, EncodeError};
use crate::layout::{
    BATTERY_UNKNOWN, COMMAND_FLAG_ECHO, COMMAND_FLAG_STOP, COMMAND_LEN, CRC_LEN, HEADER_LEN,
    HEARTBEAT_LEN, MAGIC, MAX_PACKET, MAX_PAYLOAD, MAX_PEERS, OVERHEAD, PEER_ENTRY_LEN, STOP_LEN,
    TELEMETRY_FIXED_LEN, VERSION,
};
use crate::message::{
    Command, Header, Heartbeat, Kind, Message, NodeState, Packet, PeerRssi, Stop, StopReason,
    Telemetry,
};

/// Encodes `packet` into the start of `buf` and returns the number of bytes written.
///
/// Does not allocate. Validates first (peer count, finite floats, reserved values, buffer size),
/// so on error nothing meaningful has been written and the decoder would never see a packet it
/// rejects.
pub fn encode(packet: &Packet, buf: &mut [u8]) -> Result<usize, EncodeError> {
    validate(&packet.message)?;
    let payload_len = packet.message.payload_len();
    let total = OVERHEAD + payload_len;
    if buf.len() < total {
        return Err(EncodeError::BufferTooSmall {
            needed: total,
            got: buf.len(),
        });
    }
    let too_small = EncodeError::BufferTooSmall {
        needed: total,
        got: buf.len(),
    };
    // `payload_len <= MAX_PAYLOAD < u16::MAX` after validation.
    let len_field = u16::try_from(payload_len).map_err(|_| too_small)?;
    let mut w = Writer::new(buf);
    write_header(&mut w, &packet.header, packet.message.kind(), len_field).ok_or(too_small)?;
    write_payload(&mut w, &packet.message).ok_or(too_small)?;
    let body_end = w.pos();
    let crc = crc32fast::hash(buf.get(..body_end).ok_or(too_small)?);
    buf.get_mut(body_end..total)
        .ok_or(too_small)?
        .copy_from_slice(&crc.to_le_bytes());
    Ok(total)
}

pub(crate) fn validate(message: &Message) -> Result<(), EncodeError> {
    if let Message::Telemetry(t) = message {
        if t.peers.len() > MAX_PEERS {
            return Err(EncodeError::TooManyPeers {
                count: t.peers.len(),
            });
        }
        for (field, v) in [("x", t.x_m), ("y", t.y_m), ("theta", t.theta_rad)] {
            if !v.is_finite() {
                return Err(EncodeError::NonFinite { field });
            }
        }
        if t.battery_mv == Some(BATTERY_UNKNOWN) {
            return Err(EncodeError::ReservedValue {
                field: "battery_mv",
            });
        }
    }
    Ok(())
}

fn write_header(w: &mut Writer<'_>, h: &Header, kind: Kind, payload_len: u16) -> Option<()> {
    w.put(&MAGIC)?;
    w.u8(VERSION)?;
    w.u8(kind.as_u8())?;
    w.u16(h.robot_id)?;
    w.u16(h.flags)?;
    w.u32(h.seq)?;
    w.u64(h.timestamp_us)?;
    w.u16(payload_len)
}

pub(crate) fn write_payload(w: &mut Writer<'_>, message: &Message) -> Option<()> {
    match message {
        Message::Command(c) => {
            w.i16(c.left)?;
            w.i16(c.right)?;
            w.u16(c.validity_ms)?;
            let (echo_flag, echo) = match c.state_echo {
                Some(e) => (COMMAND_FLAG_ECHO, e),
                None => (0, 0),
            };
            w.u8(if c.stop { COMMAND_FLAG_STOP } else { 0 } | echo_flag)?;
            w.u8(echo)
        }
        Message::Telemetry(t) => {
            w.f32(t.x_m)?;
            w.f32(t.y_m)?;
            w.f32(t.theta_rad)?;
            w.i16(t.left_speed)?;
            w.i16(t.right_speed)?;
            w.u16(t.battery_mv.unwrap_or(BATTERY_UNKNOWN))?;
            w.u8(u8::try_from(t.peers.len()).ok()?)?;
            w.u8(0)?;
            for p in &t.peers {
                w.u16(p.peer_id)?;
                w.i16(p.rssi_ddbm)?;
                w.u16(p.age_ms)?;
            }
            Some(())
        }
        Message::Heartbeat(h) => {
            w.u8(h.state.as_u8())?;
            w.u8(0)?;
            w.u64(h.echo_timestamp_us)
        }
        Message::Stop(s) => {
            w.u8(s.reason.as_u8())?;
            w.u8(0)
        }
    }
}

/// Decodes and validates one datagram.
///
/// Never panics; every malformed input yields a specific [`DecodeError`]. The checks, in order:
/// datagram length against [`MAX_PACKET`] and the minimum size, magic, version, declared
/// payload length (oversized / truncated / trailing bytes), CRC, kind, then the payload
/// (length for the kind, peer count, finite floats).
pub fn decode(buf: &[u8]) -> Result<Packet, DecodeError> {
    if buf.len() > MAX_PACKET {
        return Err(DecodeError::Oversized { len: buf.len() });
    }
    if buf.len() < OVERHEAD {
        return Err(DecodeError::Truncated {
            needed: OVERHEAD,
            got: buf.len(),
        });
    }
    let mut r = Reader::new(buf);
    let truncated = DecodeError::Truncated {
        needed: OVERHEAD,
        got: buf.len(),
    };
    let magic = [r.u8().ok_or(truncated)?, r.u8().ok_or(truncated)?];
    if magic != MAGIC {
        return Err(DecodeError::BadMagic { got: magic });
    }
    let version = r.u8().ok_or(truncated)?;
    if version != VERSION {
        return Err(DecodeError::WrongVersion { got: version });
    }
    let kind_byte = r.u8().ok_or(truncated)?;
    let header = Header {
        robot_id: r.u16().ok_or(truncated)?,
        flags: r.u16().ok_or(truncated)?,
        seq: r.u32().ok_or(truncated)?,
        timestamp_us: r.u64().ok_or(truncated)?,
    };
    let payload_len = usize::from(r.u16().ok_or(truncated)?);
    if payload_len > MAX_PAYLOAD {
        return Err(DecodeError::Oversized {
            len: OVERHEAD + payload_len,
        });
    }
    let total = OVERHEAD + payload_len;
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
    let body_end = HEADER_LEN + payload_len;
    let body = buf.get(..body_end).ok_or(truncated)?;
    let payload = buf.get(HEADER_LEN..body_end).ok_or(truncated)?;
    let mut crc_bytes = [0u8; CRC_LEN];
    crc_bytes.copy_from_slice(buf.get(body_end..total).ok_or(truncated)?);
    let received = u32::from_le_bytes(crc_bytes);
    let computed = crc32fast::hash(body);
    if computed != received {
        return Err(DecodeError::BadCrc { computed, received });
    }
    let kind = Kind::from_u8(kind_byte).ok_or(DecodeError::UnknownKind { got: kind_byte })?;
    let message = decode_payload(kind, payload)?;
    Ok(Packet { header, message })
}

pub(crate) fn decode_payload(kind: Kind, payload: &[u8]) -> Result<Message, DecodeError> {
    let bad_len = DecodeError::BadPayloadLength {
        kind,
        len: payload.len(),
    };
    let mut r = Reader::new(payload);
    match kind {
        Kind::Command => {
            if payload.len() != COMMAND_LEN {
                return Err(bad_len);
            }
            let left = r.i16().ok_or(bad_len)?;
            let right = r.i16().ok_or(bad_len)?;
            let validity_ms = r.u16().ok_or(bad_len)?;
            let flags = r.u8().ok_or(bad_len)?;
            let echo = r.u8().ok_or(bad_len)?;
            Ok(Message::Command(Command {
                left,
                right,
                validity_ms,
                stop: flags & COMMAND_FLAG_STOP != 0,
                // Without the echo-valid bit the byte is reserved (v2 before session 16):
                // ignored whatever its value.
                state_echo: (flags & COMMAND_FLAG_ECHO != 0).then_some(echo),
            }))
        }
        Kind::Telemetry => decode_telemetry(payload, bad_len).map(Message::Telemetry),
        Kind::Heartbeat => {
            if payload.len() != HEARTBEAT_LEN {
                return Err(bad_len);
            }
            let state = NodeState::from_u8(r.u8().ok_or(bad_len)?);
            let _reserved = r.u8().ok_or(bad_len)?;
            let echo_timestamp_us = r.u64().ok_or(bad_len)?;
            Ok(Message::Heartbeat(Heartbeat {
                state,
                echo_timestamp_us,
            }))
        }
        Kind::Stop => {
            if payload.len() != STOP_LEN {
                return Err(bad_len);
            }
            let reason = StopReason::from_u8(r.u8().ok_or(bad_len)?);
            Ok(Message::Stop(Stop { reason }))
        }
    }
}

fn decode_telemetry(payload: &[u8], bad_len: DecodeError) -> Result<Telemetry, DecodeError> {
    if payload.len() < TELEMETRY_FIXED_LEN {
        return Err(bad_len);
    }
    let mut r = Reader::new(payload);
    let x_m = r.f32().ok_or(bad_len)?;
    let y_m = r.f32().ok_or(bad_len)?;
    let theta_rad = r.f32().ok_or(bad_len)?;
    let left_speed = r.i16().ok_or(bad_len)?;
    let right_speed = r.i16().ok_or(bad_len)?;
    let battery = r.u16().ok_or(bad_len)?;
    let count = usize::from(r.u8().ok_or(bad_len)?);
    let _reserved = r.u8().ok_or(bad_len)?;
    if count > MAX_PEERS {
        return Err(DecodeError::TooManyPeers { count });
    }
    if payload.len() != TELEMETRY_FIXED_LEN + PEER_ENTRY_LEN * count {
        return Err(bad_len);
    }
    for (field, v) in [("x", x_m), ("y", y_m), ("theta", theta_rad)] {
        if !v.is_finite() {
            return Err(DecodeError::NonFinite { field });
        }
    }
    let mut peers = Vec::with_capacity(count);
    for _ in 0..count {
        peers.push(PeerRssi {
            peer_id: r.u16().ok_or(bad_len)?,
            rssi_ddbm: r.i16().ok_or(bad_len)?,
            age_ms: r.u16().ok_or(bad_len)?,
        });
    }
    Ok(Telemetry {
        x_m,
        y_m,
        theta_rad,
        left_speed,
        right_speed,
        battery_mv: (battery != BATTERY_UNKNOWN).then_some(battery),
        peers,
    })
}
