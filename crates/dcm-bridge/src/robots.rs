//! The robot table: which datagrams come from which robot, and what the bridge knows about each
//! robot (last Telemetry, wheel speeds, heartbeat state, round trip). Pure: time is injected.
//!
//! **Protocol v2** ([`RobotTable::authenticated`]): the robot's identity is the key that
//! authenticates the datagram. In this order: the structural checks (length, magic, version),
//! the header's robot id must be a site robot (else *wrong robot*), the tag must verify under
//! that robot's key (else *bad tag*; nothing else about the datagram is believed), the direction
//! must be robot -> base, the payload must decode, the kind must be Telemetry or Heartbeat, the
//! source address must be that robot's `robots[i].addr` (a secondary filter, else *foreign
//! source*), and `(session, sequence)` must be newer than the robot's newest accepted packet
//! ([`ReplayWindow`]; else *duplicate* / *old* / *old session*). Only an authenticated packet
//! moves the window, and there is no time-out resynchronisation: a rebooted robot comes back
//! with a higher session.
//!
//! **Protocol v1** ([`RobotTable::new`], insecure): a datagram is accepted only if, in this
//! order: its source address is one of the site's
//! `robots[i].addr` (else *foreign source*), it decodes (else the decoder's reason), its header
//! robot id is the id configured for that address (else *wrong robot*), it is a Telemetry or a
//! Heartbeat (else *unexpected kind*), and its sequence number is newer than the robot's last
//! accepted one (else *duplicate* / *old*). Every drop is counted in [`RxCounters`]. A robot's
//! sequence stream is forgotten after 1 s without an accepted packet (PROTOCOL.md section 4),
//! so a restarted robot is accepted again.

use std::collections::HashMap;
use std::net::SocketAddr;

use dcm_config::RobotEntry;
use dcm_wire::{
    DecodeError, Direction, Header, Heartbeat, Kind, LinkKey, Message, NodeState, ReplayVerdict,
    ReplayWindow, RxCounters, Security, SeqTable, SeqVerdict, Telemetry, decode, peek_v2,
};

/// A robot's sequence stream is forgotten after this long without an accepted packet (ns).
pub const RESYNC_AFTER_NS: u64 = 1_000_000_000;
/// A robot is counted as lost after this long without an accepted packet (ns).
pub const LOST_AFTER_NS: u64 = 1_000_000_000;

/// What the bridge knows about one robot.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotSlot {
    /// Robot id.
    pub id: u16,
    /// The address it must send from, and the bridge sends to.
    pub addr: SocketAddr,
    /// When the newest packet of any kind was accepted (ns).
    pub last_accept_ns: Option<u64>,
    /// When the newest Telemetry was accepted (ns).
    pub last_telemetry_ns: Option<u64>,
    /// Measured left wheel speed from the newest Telemetry (Khepera units).
    pub left_speed: i16,
    /// Measured right wheel speed from the newest Telemetry (Khepera units).
    pub right_speed: i16,
    /// Battery voltage from the newest Telemetry (mV).
    pub battery_mv: Option<u16>,
    /// State from the newest Heartbeat.
    pub robot_state: Option<NodeState>,
    /// Header timestamp of the newest accepted packet (robot clock, us), echoed in our
    /// Heartbeats.
    pub echo_us: u64,
    /// Round trip measured from the newest Heartbeat's echo (us).
    pub rtt_us: Option<u64>,
    /// Accepted Telemetry packets.
    pub telemetry: u64,
    /// Accepted Heartbeat packets.
    pub heartbeats: u64,
    /// Receive counters of this robot (v1: foreign-source drops are only in the table's total;
    /// v2: every drop of a datagram claiming this robot's id).
    pub rx: RxCounters,
    /// v2: the newest accepted `(session, sequence)` of this robot.
    pub window: ReplayWindow,
}

impl RobotSlot {
    fn new(entry: &RobotEntry) -> Self {
        Self {
            id: entry.id,
            addr: entry.addr,
            last_accept_ns: None,
            last_telemetry_ns: None,
            left_speed: 0,
            right_speed: 0,
            battery_mv: None,
            robot_state: None,
            echo_us: 0,
            rtt_us: None,
            telemetry: 0,
            heartbeats: 0,
            rx: RxCounters::default(),
            window: ReplayWindow::new(),
        }
    }

    /// True when a packet was accepted within [`LOST_AFTER_NS`] of `now_ns`.
    pub fn alive(&self, now_ns: u64) -> bool {
        self.last_accept_ns
            .is_some_and(|t| now_ns.saturating_sub(t) < LOST_AFTER_NS)
    }
}

/// Why a datagram was dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DropReason {
    /// The source address is not a configured robot's.
    ForeignSource,
    /// The datagram failed to decode.
    Decode(DecodeError),
    /// The header's robot id is not the one configured for the source address.
    WrongRobot {
        /// The id in the header.
        id: u16,
    },
    /// A kind robots do not send (Command, Stop).
    UnexpectedKind(Kind),
    /// Same sequence number as the newest accepted packet.
    Duplicate,
    /// Older sequence number (reordered or replayed).
    Old,
    /// v2: a session older than the robot's current one (a replay from before its reboot).
    OldSession,
}

/// The outcome of one datagram.
#[derive(Debug, Clone, PartialEq)]
pub enum Ingress {
    /// An accepted Telemetry of robot `robots()[index]`.
    Telemetry {
        /// Index in [`RobotTable::robots`].
        index: usize,
        /// Its header sequence number (echoed back in the robot's Commands).
        seq: u32,
        /// The report.
        telemetry: Telemetry,
    },
    /// An accepted Heartbeat of robot `robots()[index]`.
    Heartbeat {
        /// Index in [`RobotTable::robots`].
        index: usize,
        /// The heartbeat.
        heartbeat: Heartbeat,
    },
    /// Dropped and counted.
    Dropped(DropReason),
}

/// The site's robots and their receive state.
#[derive(Debug, Clone)]
pub struct RobotTable {
    robots: Vec<RobotSlot>,
    by_addr: HashMap<SocketAddr, usize>,
    by_id: HashMap<u16, usize>,
    seq: SeqTable,
    rx: RxCounters,
    /// Per robot (by index): v2 under its key, or all insecure v1.
    security: Vec<Security>,
}

impl RobotTable {
    /// Protocol v2: a table of the site's robots, robot `i` authenticated by `keys[i]`.
    /// Robots without a key (fewer keys than robots) can send nothing that is accepted.
    pub fn authenticated(robots: &[RobotEntry], keys: Vec<LinkKey>) -> Self {
        let mut t = Self::new(robots);
        let mut keys = keys.into_iter();
        // A robot without a key gets a random one nobody knows.
        t.security = robots
            .iter()
            .map(|_| {
                Security::Authenticated(
                    keys.next()
                        .unwrap_or_else(|| LinkKey::from_bytes(&rand::random::<[u8; 32]>())),
                )
            })
            .collect();
        t
    }

    /// `true` when the table speaks protocol v2.
    pub fn is_authenticated(&self) -> bool {
        self.security
            .first()
            .is_some_and(Security::is_authenticated)
    }

    /// An **insecure** (protocol v1) table of the site's robots (ids and addresses are unique:
    /// the site loader checks). For a bench and tests; the bridge uses
    /// [`RobotTable::authenticated`] unless started `--insecure`.
    pub fn new(robots: &[RobotEntry]) -> Self {
        let slots: Vec<RobotSlot> = robots.iter().map(RobotSlot::new).collect();
        let by_addr = slots
            .iter()
            .enumerate()
            .map(|(i, r)| (canonical(r.addr), i))
            .collect();
        let by_id = slots.iter().enumerate().map(|(i, r)| (r.id, i)).collect();
        Self {
            robots: slots,
            by_addr,
            by_id,
            seq: SeqTable::new(),
            rx: RxCounters::default(),
            security: robots.iter().map(|_| Security::Insecure).collect(),
        }
    }

    /// The robots, in site order.
    pub fn robots(&self) -> &[RobotSlot] {
        &self.robots
    }

    /// The slot of robot `id`.
    pub fn get(&self, id: u16) -> Option<&RobotSlot> {
        self.by_id.get(&id).and_then(|&i| self.robots.get(i))
    }

    /// True when `id` is one of the site's robots.
    pub fn knows(&self, id: u16) -> bool {
        self.by_id.contains_key(&id)
    }

    /// Receive counters over all robots (plus foreign-source drops).
    pub fn rx(&self) -> &RxCounters {
        &self.rx
    }

    /// Robots that had a packet accepted within [`LOST_AFTER_NS`].
    pub fn alive_count(&self, now_ns: u64) -> usize {
        self.robots.iter().filter(|r| r.alive(now_ns)).count()
    }

    /// Checks one datagram from `src` received at `rx_ns` and updates the robot's state.
    pub fn on_datagram(&mut self, bytes: &[u8], src: SocketAddr, rx_ns: u64) -> Ingress {
        if self.is_authenticated() {
            self.on_datagram_v2(bytes, src, rx_ns)
        } else {
            self.on_datagram_v1(bytes, src, rx_ns)
        }
    }

    /// v1 (insecure): address first, then decode, id, kind, sequence with a 1 s resync.
    fn on_datagram_v1(&mut self, bytes: &[u8], src: SocketAddr, rx_ns: u64) -> Ingress {
        let Some(&index) = self.by_addr.get(&canonical(src)) else {
            bump(&mut self.rx.foreign_source);
            return Ingress::Dropped(DropReason::ForeignSource);
        };
        let Some(slot) = self.robots.get_mut(index) else {
            // by_addr only holds valid indices; treat the impossible as foreign.
            bump(&mut self.rx.foreign_source);
            return Ingress::Dropped(DropReason::ForeignSource);
        };
        let packet = match decode(bytes) {
            Ok(p) => p,
            Err(e) => {
                self.rx.record_decode_error(&e);
                slot.rx.record_decode_error(&e);
                return Ingress::Dropped(DropReason::Decode(e));
            }
        };
        let header = packet.header;
        if header.robot_id != slot.id {
            bump(&mut self.rx.wrong_robot);
            bump(&mut slot.rx.wrong_robot);
            return Ingress::Dropped(DropReason::WrongRobot {
                id: header.robot_id,
            });
        }
        if let Message::Command(_) | Message::Stop(_) = packet.message {
            bump(&mut self.rx.unexpected_kind);
            bump(&mut slot.rx.unexpected_kind);
            return Ingress::Dropped(DropReason::UnexpectedKind(packet.message.kind()));
        }
        if slot
            .last_accept_ns
            .is_some_and(|t| rx_ns.saturating_sub(t) >= RESYNC_AFTER_NS)
        {
            self.seq.reset(slot.id);
        }
        let verdict = self.seq.check(slot.id, header.seq);
        self.rx.record_seq(verdict);
        slot.rx.record_seq(verdict);
        match verdict {
            SeqVerdict::Accepted { .. } => {}
            SeqVerdict::Duplicate => return Ingress::Dropped(DropReason::Duplicate),
            SeqVerdict::Old => return Ingress::Dropped(DropReason::Old),
        }
        accept(index, slot, &header, packet.message, rx_ns)
    }

    /// v2: id, tag, direction, decode, kind, source address, replay window.
    fn on_datagram_v2(&mut self, bytes: &[u8], src: SocketAddr, rx_ns: u64) -> Ingress {
        let by_addr = self.by_addr.get(&canonical(src)).copied();
        let claimed = match peek_v2(bytes) {
            Ok(c) => c,
            Err(e) => {
                // Not even a v2 frame: counted for the table and, if the address is a robot's,
                // for that robot (nothing in it can be believed).
                self.rx.record_decode_error(&e);
                if let Some(slot) = by_addr.and_then(|i| self.robots.get_mut(i)) {
                    slot.rx.record_decode_error(&e);
                }
                return Ingress::Dropped(DropReason::Decode(e));
            }
        };
        let Some(&index) = self.by_id.get(&claimed.robot_id) else {
            bump(&mut self.rx.wrong_robot);
            return Ingress::Dropped(DropReason::WrongRobot {
                id: claimed.robot_id,
            });
        };
        let (Some(slot), Some(security)) = (self.robots.get_mut(index), self.security.get(index))
        else {
            bump(&mut self.rx.wrong_robot);
            return Ingress::Dropped(DropReason::WrongRobot {
                id: claimed.robot_id,
            });
        };
        let frame = match security.open(bytes, Direction::ToBase) {
            Ok(f) => f,
            Err(e) => {
                self.rx.record_decode_error(&e);
                slot.rx.record_decode_error(&e);
                return Ingress::Dropped(DropReason::Decode(e));
            }
        };
        // Authenticated from here on: the datagram is robot `index`'s.
        let packet = frame.packet;
        let header = packet.header;
        if let Message::Command(_) | Message::Stop(_) = packet.message {
            bump(&mut self.rx.unexpected_kind);
            bump(&mut slot.rx.unexpected_kind);
            return Ingress::Dropped(DropReason::UnexpectedKind(packet.message.kind()));
        }
        if canonical(src) != canonical(slot.addr) {
            bump(&mut self.rx.foreign_source);
            bump(&mut slot.rx.foreign_source);
            return Ingress::Dropped(DropReason::ForeignSource);
        }
        let session = frame.session.unwrap_or(0);
        let verdict = slot.window.accept(session, header.seq);
        self.rx.record_replay(verdict);
        slot.rx.record_replay(verdict);
        match verdict {
            ReplayVerdict::Accepted { .. } => {}
            ReplayVerdict::Duplicate => return Ingress::Dropped(DropReason::Duplicate),
            ReplayVerdict::Old => return Ingress::Dropped(DropReason::Old),
            ReplayVerdict::OldSession => return Ingress::Dropped(DropReason::OldSession),
        }
        accept(index, slot, &header, packet.message, rx_ns)
    }
}

/// Updates `slot` with an accepted packet (any protocol) and says what it was.
fn accept(
    index: usize,
    slot: &mut RobotSlot,
    header: &Header,
    message: Message,
    rx_ns: u64,
) -> Ingress {
    slot.last_accept_ns = Some(rx_ns);
    slot.echo_us = header.timestamp_us;
    match message {
        Message::Telemetry(telemetry) => {
            slot.last_telemetry_ns = Some(rx_ns);
            slot.left_speed = telemetry.left_speed;
            slot.right_speed = telemetry.right_speed;
            slot.battery_mv = telemetry.battery_mv;
            slot.telemetry += 1;
            Ingress::Telemetry {
                index,
                seq: header.seq,
                telemetry,
            }
        }
        Message::Heartbeat(heartbeat) => {
            slot.robot_state = Some(heartbeat.state);
            slot.heartbeats += 1;
            if heartbeat.echo_timestamp_us != 0 {
                let now_us = rx_ns / 1_000;
                slot.rtt_us = now_us.checked_sub(heartbeat.echo_timestamp_us);
            }
            Ingress::Heartbeat { index, heartbeat }
        }
        // Rejected above.
        Message::Command(_) | Message::Stop(_) => {
            Ingress::Dropped(DropReason::UnexpectedKind(Kind::Command))
        }
    }
}

/// `addr` with an IPv4-mapped IPv6 address (`::ffff:a.b.c.d`, what a dual-stack socket reports
/// for IPv4 peers) written as plain IPv4, so it matches the site's `robots[i].addr`.
pub fn canonical(addr: SocketAddr) -> SocketAddr {
    match addr {
        SocketAddr::V6(a) => match a.ip().to_ipv4_mapped() {
            Some(v4) => SocketAddr::from((v4, a.port())),
            None => addr,
        },
        SocketAddr::V4(_) => addr,
    }
}

fn bump(c: &mut u64) {
    *c = c.saturating_add(1);
}

#[cfg(test)]
mod tests {
    use super::*;
    use dcm_wire::{Command, MAX_PACKET, Packet, Stop, StopReason, encode};

    fn entries() -> Vec<RobotEntry> {
        (0..3)
            .map(|i| RobotEntry {
                id: i,
                addr: SocketAddr::from(([127, 0, 0, 1], 47801 + i)),
            })
            .collect()
    }

    fn addr(i: u16) -> SocketAddr {
        SocketAddr::from(([127, 0, 0, 1], 47801 + i))
    }

    fn bytes(id: u16, seq: u32, message: Message) -> Vec<u8> {
        let p = Packet::new(
            Header {
                robot_id: id,
                flags: 0,
                seq,
                timestamp_us: 777,
            },
            message,
        );
        let mut buf = [0u8; MAX_PACKET];
        let n = encode(&p, &mut buf).unwrap();
        buf[..n].to_vec()
    }

    fn telemetry(x: f32) -> Message {
        Message::Telemetry(Telemetry {
            x_m: x,
            left_speed: 10,
            right_speed: 20,
            battery_mv: Some(7400),
            ..Telemetry::default()
        })
    }

    #[test]
    fn accepts_telemetry_from_the_right_address_and_id() {
        let mut t = RobotTable::new(&entries());
        let got = t.on_datagram(&bytes(1, 5, telemetry(0.5)), addr(1), 100);
        assert!(
            matches!(&got, Ingress::Telemetry { index: 1, telemetry, .. } if telemetry.x_m == 0.5),
            "{got:?}"
        );
        let r = t.get(1).unwrap();
        assert_eq!(r.last_telemetry_ns, Some(100));
        assert_eq!(
            (r.left_speed, r.right_speed, r.battery_mv),
            (10, 20, Some(7400))
        );
        assert_eq!(r.echo_us, 777);
        assert_eq!(t.rx().accepted, 1);
        assert_eq!(t.rx().rejected(), 0);
        assert_eq!(t.alive_count(100), 1);
        assert_eq!(t.alive_count(100 + LOST_AFTER_NS), 0);
    }

    #[test]
    fn unknown_address_dropped_and_counted() {
        let mut t = RobotTable::new(&entries());
        let foreign = SocketAddr::from(([127, 0, 0, 1], 9));
        assert_eq!(
            t.on_datagram(&bytes(0, 1, telemetry(0.0)), foreign, 1),
            Ingress::Dropped(DropReason::ForeignSource)
        );
        // Right IP, wrong port is foreign too.
        let other_port = SocketAddr::from(([127, 0, 0, 1], 47899));
        t.on_datagram(&bytes(0, 2, telemetry(0.0)), other_port, 2);
        assert_eq!(t.rx().foreign_source, 2);
        assert_eq!(t.rx().accepted, 0);
        assert!(t.get(0).unwrap().last_accept_ns.is_none());
    }

    #[test]
    fn ipv4_mapped_sources_match_ipv4_entries() {
        let mut t = RobotTable::new(&entries());
        let mapped: SocketAddr = "[::ffff:127.0.0.1]:47802".parse().unwrap();
        assert_eq!(canonical(mapped), addr(1));
        assert!(matches!(
            t.on_datagram(&bytes(1, 1, telemetry(0.0)), mapped, 1),
            Ingress::Telemetry { index: 1, .. }
        ));
        let v6: SocketAddr = "[::1]:47802".parse().unwrap();
        assert_eq!(canonical(v6), v6);
        assert_eq!(
            t.on_datagram(&bytes(1, 2, telemetry(0.0)), v6, 2),
            Ingress::Dropped(DropReason::ForeignSource)
        );
    }

    #[test]
    fn wrong_robot_id_dropped_and_counted() {
        let mut t = RobotTable::new(&entries());
        // Robot 2's id from robot 0's address (and an id that is not in the site at all).
        assert_eq!(
            t.on_datagram(&bytes(2, 1, telemetry(0.0)), addr(0), 1),
            Ingress::Dropped(DropReason::WrongRobot { id: 2 })
        );
        t.on_datagram(&bytes(40, 1, telemetry(0.0)), addr(0), 1);
        assert_eq!(t.rx().wrong_robot, 2);
        assert_eq!(t.get(0).unwrap().rx.wrong_robot, 2);
        assert!(t.get(2).unwrap().last_accept_ns.is_none());
    }

    #[test]
    fn bad_bytes_duplicates_and_kinds_dropped() {
        let mut t = RobotTable::new(&entries());
        let mut b = bytes(0, 1, telemetry(1.0));
        let last = b.len() - 1;
        b[last] ^= 0xFF;
        assert!(matches!(
            t.on_datagram(&b, addr(0), 1),
            Ingress::Dropped(DropReason::Decode(DecodeError::BadCrc { .. }))
        ));
        assert!(matches!(
            t.on_datagram(b"hi", addr(0), 1),
            Ingress::Dropped(DropReason::Decode(DecodeError::Truncated { .. }))
        ));
        let cmd = Message::Command(Command::default());
        assert_eq!(
            t.on_datagram(&bytes(0, 1, cmd), addr(0), 1),
            Ingress::Dropped(DropReason::UnexpectedKind(Kind::Command))
        );
        let stop = Message::Stop(Stop {
            reason: StopReason::Operator,
        });
        assert_eq!(
            t.on_datagram(&bytes(0, 1, stop), addr(0), 1),
            Ingress::Dropped(DropReason::UnexpectedKind(Kind::Stop))
        );
        assert!(matches!(
            t.on_datagram(&bytes(0, 10, telemetry(1.0)), addr(0), 2),
            Ingress::Telemetry { .. }
        ));
        assert_eq!(
            t.on_datagram(&bytes(0, 10, telemetry(1.0)), addr(0), 3),
            Ingress::Dropped(DropReason::Duplicate)
        );
        assert_eq!(
            t.on_datagram(&bytes(0, 9, telemetry(1.0)), addr(0), 4),
            Ingress::Dropped(DropReason::Old)
        );
        assert!(matches!(
            t.on_datagram(&bytes(0, 13, telemetry(1.0)), addr(0), 5),
            Ingress::Telemetry { .. }
        ));
        let rx = t.rx();
        assert_eq!((rx.bad_crc, rx.truncated, rx.unexpected_kind), (1, 1, 2));
        assert_eq!((rx.accepted, rx.duplicate, rx.old, rx.lost), (2, 1, 1, 2));
        assert_eq!(rx.rejected(), 6);
    }

    #[test]
    fn stream_resyncs_after_a_second_of_silence() {
        let mut t = RobotTable::new(&entries());
        t.on_datagram(&bytes(1, 1000, telemetry(0.0)), addr(1), 0);
        // A restarted robot starts again at a low number: old until a second has passed.
        assert_eq!(
            t.on_datagram(&bytes(1, 3, telemetry(0.0)), addr(1), RESYNC_AFTER_NS - 1),
            Ingress::Dropped(DropReason::Old)
        );
        assert!(matches!(
            t.on_datagram(&bytes(1, 4, telemetry(0.0)), addr(1), 1 + RESYNC_AFTER_NS),
            Ingress::Telemetry { .. }
        ));
    }

    #[test]
    fn heartbeat_state_and_round_trip() {
        let mut t = RobotTable::new(&entries());
        let hb = Message::Heartbeat(Heartbeat {
            state: NodeState::Active,
            echo_timestamp_us: 1_000,
        });
        // Received at 1.5 ms on the base clock: round trip 500 us.
        let got = t.on_datagram(&bytes(2, 1, hb), addr(2), 1_500_000);
        assert!(matches!(got, Ingress::Heartbeat { index: 2, .. }));
        let r = t.get(2).unwrap();
        assert_eq!(r.robot_state, Some(NodeState::Active));
        assert_eq!(r.rtt_us, Some(500));
        assert_eq!(r.heartbeats, 1);
        assert!(r.last_telemetry_ns.is_none());
    }

    fn v2(key: u8, id: u16, session: u32, seq: u32, message: Message) -> Vec<u8> {
        let p = Packet::new(
            Header {
                robot_id: id,
                flags: 0,
                seq,
                timestamp_us: 777,
            },
            message,
        );
        let mut buf = [0u8; MAX_PACKET];
        let k = LinkKey::from_bytes(&[key; 32]);
        let n = dcm_wire::encode_v2(&p, Direction::ToBase, session, &k, &mut buf).unwrap();
        buf[..n].to_vec()
    }

    fn keyed() -> RobotTable {
        let keys = (0..3).map(|i| LinkKey::from_bytes(&[10 + i; 32])).collect();
        RobotTable::authenticated(&entries(), keys)
    }

    #[test]
    fn v2_identity_is_the_key_and_the_address_only_filters() {
        let mut t = keyed();
        assert!(t.is_authenticated());
        // Robot 1 under its key from its address: accepted.
        assert!(matches!(
            t.on_datagram(&v2(11, 1, 5, 0, telemetry(0.5)), addr(1), 1),
            Ingress::Telemetry { index: 1, .. }
        ));
        // Robot 1's id under robot 0's key, from robot 1's address: forged.
        assert!(matches!(
            t.on_datagram(&v2(10, 1, 5, 1, telemetry(9.0)), addr(1), 2),
            Ingress::Dropped(DropReason::Decode(DecodeError::BadTag))
        ));
        // Genuine, but from another address: the secondary filter drops it.
        assert_eq!(
            t.on_datagram(&v2(11, 1, 5, 2, telemetry(9.0)), addr(2), 3),
            Ingress::Dropped(DropReason::ForeignSource)
        );
        // An id that is not a site robot.
        assert_eq!(
            t.on_datagram(&v2(11, 40, 5, 3, telemetry(9.0)), addr(1), 4),
            Ingress::Dropped(DropReason::WrongRobot { id: 40 })
        );
        // v1 packets are not spoken.
        assert!(matches!(
            t.on_datagram(&bytes(1, 9, telemetry(9.0)), addr(1), 5),
            Ingress::Dropped(DropReason::Decode(_))
        ));
        let r = t.get(1).unwrap();
        assert_eq!(
            (r.rx.accepted, r.rx.bad_tag, r.rx.foreign_source),
            (1, 1, 1)
        );
        assert_eq!(r.window.newest(), Some((5, 0)));
        assert_eq!(r.telemetry, 1);
    }

    #[test]
    fn v2_replays_and_forged_resyncs_move_nothing() {
        let mut t = keyed();
        let captured = v2(10, 0, 5, 100, telemetry(1.0));
        assert!(matches!(
            t.on_datagram(&captured, addr(0), 1),
            Ingress::Telemetry { .. }
        ));
        assert_eq!(
            t.on_datagram(&captured, addr(0), 2),
            Ingress::Dropped(DropReason::Duplicate)
        );
        // Silence does not reopen the window (v1 resynced after 1 s).
        assert_eq!(
            t.on_datagram(&captured, addr(0), 10 * RESYNC_AFTER_NS),
            Ingress::Dropped(DropReason::Duplicate)
        );
        // A forged "reboot" and a forged jump of 2^30 are refused and change nothing.
        t.on_datagram(&v2(99, 0, 6, 0, telemetry(7.0)), addr(0), 3);
        t.on_datagram(&v2(99, 0, 5, 100 + (1 << 30), telemetry(7.0)), addr(0), 4);
        assert_eq!(t.get(0).unwrap().window.newest(), Some((5, 100)));
        assert_eq!(t.get(0).unwrap().rx.bad_tag, 2);
        // The genuine next packet and a genuine reboot are accepted.
        assert!(matches!(
            t.on_datagram(&v2(10, 0, 5, 101, telemetry(1.1)), addr(0), 5),
            Ingress::Telemetry { .. }
        ));
        assert!(matches!(
            t.on_datagram(&v2(10, 0, 6, 0, telemetry(1.2)), addr(0), 6),
            Ingress::Telemetry { .. }
        ));
        assert_eq!(
            t.on_datagram(&captured, addr(0), 7),
            Ingress::Dropped(DropReason::OldSession)
        );
        let r = t.get(0).unwrap();
        assert_eq!((r.rx.new_sessions, r.rx.old_session), (1, 1));
    }
}
