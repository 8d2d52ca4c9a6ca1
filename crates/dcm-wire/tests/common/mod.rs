//! Test helpers that do not use the crate's codec: a bitwise CRC-32 and a raw packet builder.
#![allow(dead_code)]

/// Bitwise CRC-32/ISO-HDLC (reflected polynomial 0xEDB88320, init and xorout 0xFFFFFFFF),
/// written from the definition as an oracle independent of crc32fast.
pub fn crc32_bitwise(data: &[u8]) -> u32 {
    let mut crc = 0xFFFF_FFFFu32;
    for &byte in data {
        crc ^= u32::from(byte);
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xEDB8_8320
            } else {
                crc >> 1
            };
        }
    }
    crc ^ 0xFFFF_FFFF
}

/// Builds a packet byte by byte from the PROTOCOL.md header table and appends a correct CRC.
pub fn raw_packet(
    version: u8,
    kind: u8,
    robot_id: u16,
    seq: u32,
    ts: u64,
    payload: &[u8],
) -> Vec<u8> {
    let mut v = Vec::new();
    v.extend_from_slice(b"DK");
    v.push(version);
    v.push(kind);
    v.extend_from_slice(&robot_id.to_le_bytes());
    v.extend_from_slice(&0u16.to_le_bytes());
    v.extend_from_slice(&seq.to_le_bytes());
    v.extend_from_slice(&ts.to_le_bytes());
    v.extend_from_slice(&(payload.len() as u16).to_le_bytes());
    v.extend_from_slice(payload);
    let crc = crc32_bitwise(&v);
    v.extend_from_slice(&crc.to_le_bytes());
    v
}

/// A Telemetry payload with the given floats and `count` peer entries (count byte = `count_byte`).
pub fn telemetry_payload(x: f32, y: f32, theta: f32, count_byte: u8, entries: usize) -> Vec<u8> {
    let mut p = Vec::new();
    p.extend_from_slice(&x.to_le_bytes());
    p.extend_from_slice(&y.to_le_bytes());
    p.extend_from_slice(&theta.to_le_bytes());
    p.extend_from_slice(&10i16.to_le_bytes());
    p.extend_from_slice(&(-10i16).to_le_bytes());
    p.extend_from_slice(&7400u16.to_le_bytes());
    p.push(count_byte);
    p.push(0);
    for i in 0..entries {
        p.extend_from_slice(&(i as u16).to_le_bytes());
        p.extend_from_slice(&(-500i16).to_le_bytes());
        p.extend_from_slice(&100u16.to_le_bytes());
    }
    p
}
