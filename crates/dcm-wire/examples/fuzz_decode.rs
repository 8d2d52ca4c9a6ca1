//! A fuzz loop over every decoder of the wire protocol: the v2 frame (raw mutations, which the
//! tag stops, and mutations re-tagged with the key, which reach the direction, kind and payload
//! decoders), the v1 frame (raw, and with the CRC recomputed), and through those each payload
//! kind (Command, Telemetry with 0..=64 peers, Heartbeat, Stop). Inputs are random bytes and
//! mutated valid packets: bit flips, byte overwrites, truncation, extension, and lies in the
//! payload-length and peer-count fields. A panic aborts the run, and so does a changed v2 frame
//! that verifies without re-tagging (a forgery; `ok` under `v2-raw` counts mutations that left
//! the frame byte-identical). At the end it prints the count of every outcome per target.
//!
//! `cargo run --release -p dcm-wire --example fuzz_decode -- 10000000 [seed]`

use std::collections::BTreeMap;
use std::time::Instant;

use dcm_wire::{
    Command, DecodeError, Direction, Header, Heartbeat, KEY_LEN, LinkKey, MAX_PACKET, MAX_PEERS,
    Message, NodeState, Packet, PeerRssi, Stop, StopReason, TAG_LEN, Telemetry, decode, decode_v2,
    encode, encode_v2, peek_v2,
};
use hmac::{Hmac, Mac};
use sha2::Sha256;

/// xorshift64*: fast, deterministic, good enough to pick mutations.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % (n.max(1) as u64)) as usize
    }
    fn byte(&mut self) -> u8 {
        self.next() as u8
    }
}

fn seeds(rng: &mut Rng) -> Vec<Packet> {
    let header = |rng: &mut Rng| Header {
        robot_id: rng.next() as u16,
        flags: 0,
        seq: rng.next() as u32,
        timestamp_us: rng.next(),
    };
    let mut out = vec![];
    for n in [0usize, 1, 2, 17, MAX_PEERS] {
        out.push(Packet::new(
            header(rng),
            Message::Telemetry(Telemetry {
                x_m: 1.0,
                y_m: -2.0,
                theta_rad: 0.5,
                left_speed: 10,
                right_speed: -10,
                battery_mv: Some(7400),
                peers: (0..n)
                    .map(|i| PeerRssi {
                        peer_id: i as u16,
                        rssi_ddbm: -500,
                        age_ms: 7,
                    })
                    .collect(),
            }),
        ));
    }
    out.push(Packet::new(
        header(rng),
        Message::Command(Command {
            left: 300,
            right: -300,
            validity_ms: 250,
            stop: false,
            state_echo: None,
        }),
    ));
    out.push(Packet::new(
        header(rng),
        Message::Heartbeat(Heartbeat {
            state: NodeState::Active,
            echo_timestamp_us: 5,
        }),
    ));
    out.push(Packet::new(
        header(rng),
        Message::Stop(Stop {
            reason: StopReason::Safety,
        }),
    ));
    out
}

/// Mutates `v` in place (length may change); `len_at` is where the payload length field is.
fn mutate(rng: &mut Rng, v: &mut Vec<u8>, len_at: usize) {
    for _ in 0..1 + rng.below(3) {
        match rng.below(8) {
            0 | 1 => {
                // Bit flip.
                if !v.is_empty() {
                    let i = rng.below(v.len());
                    v[i] ^= 1 << rng.below(8);
                }
            }
            2 => {
                // Byte overwrite.
                if !v.is_empty() {
                    let i = rng.below(v.len());
                    v[i] = rng.byte();
                }
            }
            3 => {
                // Truncation.
                let n = rng.below(v.len() + 1);
                v.truncate(n);
            }
            4 => {
                // Extension.
                for _ in 0..1 + rng.below(40) {
                    v.push(rng.byte());
                }
            }
            5 => {
                // Payload length lie.
                let lie = match rng.below(4) {
                    0 => 0u16,
                    1 => u16::MAX,
                    2 => rng.next() as u16 % 600,
                    _ => {
                        let cur = v
                            .get(len_at..len_at + 2)
                            .map(|b| u16::from_le_bytes([b[0], b[1]]))
                            .unwrap_or(0);
                        cur.wrapping_add(rng.below(9) as u16).wrapping_sub(4)
                    }
                };
                if let Some(b) = v.get_mut(len_at..len_at + 2) {
                    b.copy_from_slice(&lie.to_le_bytes());
                }
            }
            6 => {
                // Peer-count lie (Telemetry payload byte 18) or kind change.
                let at = len_at + 2 + 18;
                if rng.below(2) == 0 {
                    if let Some(b) = v.get_mut(at) {
                        *b = rng.byte();
                    }
                } else if let Some(b) = v.get_mut(3) {
                    *b = rng.below(7) as u8;
                }
            }
            _ => {
                // Non-finite float into x/y/theta.
                let at = len_at + 2 + 4 * rng.below(3);
                let bits: u32 = [0x7FC0_0000u32, 0x7F80_0000, 0xFF80_0000][rng.below(3)];
                if let Some(b) = v.get_mut(at..at + 4) {
                    b.copy_from_slice(&bits.to_le_bytes());
                }
            }
        }
    }
}

fn outcome<T>(r: &Result<T, DecodeError>) -> &'static str {
    match r {
        Ok(_) => "ok",
        Err(e) => match e {
            DecodeError::Oversized { .. } => "oversized",
            DecodeError::Truncated { .. } => "truncated",
            DecodeError::BadMagic { .. } => "bad_magic",
            DecodeError::WrongVersion { .. } => "wrong_version",
            DecodeError::LengthMismatch { .. } => "length_mismatch",
            DecodeError::BadCrc { .. } => "bad_crc",
            DecodeError::BadTag => "bad_tag",
            DecodeError::BadDirection { .. } => "bad_direction",
            DecodeError::UnknownKind { .. } => "unknown_kind",
            DecodeError::BadPayloadLength { .. } => "bad_payload_length",
            DecodeError::TooManyPeers { .. } => "too_many_peers",
            DecodeError::NonFinite { .. } => "non_finite",
        },
    }
}

fn main() {
    let mut args = std::env::args().skip(1);
    let total: u64 = args
        .next()
        .and_then(|a| a.parse().ok())
        .unwrap_or(1_000_000);
    let seed: u64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(1) | 1;
    let mut rng = Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1);
    let key_bytes = [0x5Au8; KEY_LEN];
    let key = LinkKey::from_bytes(&key_bytes);
    let Ok(raw_mac) = Hmac::<Sha256>::new_from_slice(&key_bytes) else {
        eprintln!("HMAC key");
        return;
    };
    let packets = seeds(&mut rng);
    let mut v1 = vec![];
    let mut v2 = vec![];
    let mut buf = [0u8; MAX_PACKET];
    for p in &packets {
        if let Ok(n) = encode(p, &mut buf) {
            v1.push(buf[..n].to_vec());
        }
        let dir = if rng.below(2) == 0 {
            Direction::ToRobot
        } else {
            Direction::ToBase
        };
        if let Ok(n) = encode_v2(p, dir, rng.next() as u32, &key, &mut buf) {
            v2.push(buf[..n].to_vec());
        }
    }
    let targets = ["v2-raw", "v2-retagged", "v1-raw", "v1-recrc", "random"];
    let mut counts: BTreeMap<(&str, &str), u64> = BTreeMap::new();
    let mut input = Vec::with_capacity(MAX_PACKET + 64);
    let t0 = Instant::now();
    for i in 0..total {
        let target = targets[(i % targets.len() as u64) as usize];
        input.clear();
        let result = match target {
            "v2-raw" | "v2-retagged" => {
                let original = &v2[rng.below(v2.len())];
                input.extend_from_slice(original);
                mutate(&mut rng, &mut input, 24);
                if target == "v2-retagged" && input.len() >= TAG_LEN {
                    // Re-tag the mutated body so the checks after the tag are exercised.
                    let body = input.len() - TAG_LEN;
                    let mut mac = raw_mac.clone();
                    mac.update(&input[..body]);
                    let full = mac.finalize().into_bytes();
                    input[body..].copy_from_slice(&full[..TAG_LEN]);
                }
                let _ = peek_v2(&input);
                let r = decode_v2(&input, &key);
                if target == "v2-raw" && r.is_ok() && input != *original {
                    // A changed frame that verifies without the key: a forgery.
                    panic!("forged frame accepted: {input:02x?}");
                }
                outcome(&r)
            }
            "v1-raw" | "v1-recrc" => {
                input.extend_from_slice(&v1[rng.below(v1.len())]);
                mutate(&mut rng, &mut input, 20);
                if target == "v1-recrc" && input.len() >= 4 {
                    let body = input.len() - 4;
                    let crc = crc32fast::hash(&input[..body]);
                    input[body..].copy_from_slice(&crc.to_le_bytes());
                }
                outcome(&decode(&input))
            }
            _ => {
                let n = rng.below(MAX_PACKET + 20);
                for _ in 0..n {
                    input.push(rng.byte());
                }
                if rng.below(2) == 0 && input.len() >= 3 {
                    input[0] = b'D';
                    input[1] = b'K';
                    input[2] = 1 + rng.below(2) as u8;
                }
                let a = outcome(&decode(&input));
                let b = outcome(&decode_v2(&input, &key));
                *counts.entry(("random-v1", a)).or_default() += 1;
                b
            }
        };
        *counts.entry((target, result)).or_default() += 1;
    }
    let secs = t0.elapsed().as_secs_f64();
    println!(
        "fuzz_decode: {total} inputs in {secs:.1} s ({:.2} M/s), seed {seed}, no panic",
        total as f64 / secs / 1e6
    );
    let mut last = "";
    for ((t, o), n) in &counts {
        if *t != last {
            println!("{t}:");
            last = t;
        }
        println!("  {o:<20} {n}");
    }
}
