//! Acceptance test of the plausibility gates with the real processes: implausible telemetry
//! and RSSI never reach the GP or the sample log.
//!
//! `dcm-bridge` and `dcm-ingest` run as separate processes; the test process is the fleet:
//! five keyed fake robots (they hold the genuine robot keys, so every frame authenticates and
//! only the plausibility gates stand between their content and the model). They sit still at
//! known positions and report, 20 times a second, plausible RSSI readings whose value encodes
//! who heard whom, together with implausible content:
//! - robot 0 and robot 2: every 10th pose jumps (robot 0 to (3.0, 40.0), the measured attack;
//!   robot 2 one metre, still on the map), far beyond the Khepera IV's top speed;
//! - robot 4: its every pose is off the map (3.0, 40.0) from the first packet on, so the bridge
//!   (which has no map and no earlier pose to compare) forwards it and ingest must drop it;
//! - robot 1: readings of +3276.7 dBm (the measured attack) and -3276.8 dBm (the wire's
//!   extremes), -3.0 and -95.1 dBm (inside the default range, outside this site's configured
//!   `[plausibility]` range of [-95, -5] dBm), readings 2001 ms and 65535 ms old (older than
//!   `max_reading_age_ms` on arrival at the bridge), and one exactly 2000 ms old (it passes the
//!   bridge, and is too old by the time ingest takes it);
//! - robot 3: every 10th packet has a NaN x or an infinite heading (encoded, then re-tagged
//!   with the key, so it authenticates).
//!
//! The wire's RSSI is an integer (0.1 dBm) and its age unsigned, so a NaN reading or a reading
//! from the wire stamped in the future cannot be expressed; those cases are unit-tested in the
//! gates (`dcm_config::gates`, `dcm_ingest::gate`).
//!
//! The facts checked are the test's own counts of what it sent and the positions where it put
//! the robots: every record of ingest's `samples.log` (parsed here from the format in
//! `crates/dcm-ingest/src/lib.rs`) and every point of the published GP is a plausible reading at
//! the true positions; the plausible readings do arrive (all 12 links, at least 95 % of the
//! readings); the bridge's exit totals count each implausible pose and reading exactly, per robot
//! and reason; ingest counts the off-map poses and the late reading, and nothing else.

mod common;
use dcm_bench::stack::Proc;
use dcm_msgs::monotonic_ns;
use dcm_msgs::ports::DcmNode;
use dcm_msgs::services::unique_prefix;
use dcm_msgs::types::ModelSnapshot;
use dcm_wire::{Direction, Header, LinkKey, MAX_PACKET, Message, Packet, PeerRssi, Telemetry};
use std::collections::{BTreeMap, BTreeSet};
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

const N: usize = 5;
/// Where the robots stand (x, y), heading 0: paper-5's starts for robots 0-3, robot 4 off the
/// map.
const POS: [(f32, f32); N] = [
    (-2.31, 0.16),
    (-1.80, 0.23),
    (-1.59, 0.64),
    (-2.12, 0.56),
    (3.0, 40.0),
];
/// `DriveParams::default().projection`: ingest logs the control point, 5 cm ahead of the axle.
const PROJECTION: f64 = 0.05;
/// The run: telemetry rounds, 50 ms apart.
const ROUNDS: u32 = 120;

fn bins() -> PathBuf {
    common::built_bins(&["dcm-bridge", "dcm-ingest"])
}

/// The plausible reading robot `rx` reports of robot `tx` (both in 0..4), in 0.1 dBm: -15.0 to
/// -18.3 dBm, above psi (-30) and inside the configured range.
fn marker(rx: u16, tx: u16) -> i16 {
    -(150 + 10 * rx as i16 + tx as i16)
}

/// One fake robot: its socket (the site's address), key and send counter.
struct Robot {
    id: u16,
    sock: UdpSocket,
    key: LinkKey,
    seq: u32,
}

impl Robot {
    /// Encodes `t` (v2, robot -> base, session 1); `patch` may alter the bytes (then the tag is
    /// recomputed, so the frame still authenticates).
    fn send(&mut self, bridge: SocketAddr, t: Telemetry, patch: Option<fn(&mut [u8])>) {
        let header = Header {
            robot_id: self.id,
            flags: 0,
            seq: self.seq,
            timestamp_us: u64::from(self.seq) * 50_000,
        };
        self.seq += 1;
        let mut buf = [0u8; MAX_PACKET];
        let n = dcm_wire::encode_v2(
            &Packet::new(header, Message::Telemetry(t)),
            Direction::ToBase,
            1,
            &self.key,
            &mut buf,
        )
        .unwrap();
        if let Some(p) = patch {
            p(&mut buf[..n]);
            let tag = self.key.tag(&buf[..n - 16]);
            buf[n - 16..n].copy_from_slice(&tag);
        }
        self.sock.send_to(&buf[..n], bridge).unwrap();
    }

    /// Drops whatever the bridge sent (Stops, Heartbeats).
    fn drain(&self) {
        let mut b = [0u8; MAX_PACKET + 1];
        while self.sock.recv_from(&mut b).is_ok() {}
    }
}

fn entry(peer_id: u16, rssi_ddbm: i16, age_ms: u16) -> PeerRssi {
    PeerRssi {
        peer_id,
        rssi_ddbm,
        age_ms,
    }
}

/// One record of `samples.log` (crates/dcm-ingest/src/lib.rs: 40-byte header, 56-byte records).
#[derive(Debug)]
struct Record {
    tx: u16,
    rx: u16,
    rssi: f32,
    tx_pos: [f64; 2],
    rx_pos: [f64; 2],
}

fn read_log(path: &Path) -> Vec<Record> {
    let bytes = std::fs::read(path).unwrap_or_default();
    assert!(
        bytes.len() >= 40,
        "no sample log header in {}",
        path.display()
    );
    assert_eq!(&bytes[..8], b"DCMSMPL\n");
    let f64_at = |b: &[u8], o: usize| f64::from_le_bytes(b[o..o + 8].try_into().unwrap());
    bytes[40..]
        .chunks(56)
        .map(|r| {
            assert_eq!(r.len(), 56, "a partial record");
            assert_eq!(&r[..4], b"SMP1");
            assert_eq!(
                crc32(&r[..52]),
                u32::from_le_bytes(r[52..56].try_into().unwrap())
            );
            Record {
                tx: u16::from_le_bytes([r[12], r[13]]),
                rx: u16::from_le_bytes([r[14], r[15]]),
                rssi: f32::from_le_bytes(r[16..20].try_into().unwrap()),
                tx_pos: [f64_at(r, 20), f64_at(r, 28)],
                rx_pos: [f64_at(r, 36), f64_at(r, 44)],
            }
        })
        .collect()
}

/// CRC-32 (IEEE 802.3, reflected, as zlib).
fn crc32(data: &[u8]) -> u32 {
    let mut c = 0xFFFF_FFFFu32;
    for &b in data {
        c ^= u32::from(b);
        for _ in 0..8 {
            c = if c & 1 != 0 {
                (c >> 1) ^ 0xEDB8_8320
            } else {
                c >> 1
            };
        }
    }
    !c
}

/// `robot K: reason=n reason=n; robot M: ...` -> {(K, reason): n}.
fn per_robot(text: &str) -> BTreeMap<(u16, String), u64> {
    let mut out = BTreeMap::new();
    for part in text.split(';') {
        let Some(rest) = part.trim().strip_prefix("robot ") else {
            continue;
        };
        let Some((id, reasons)) = rest.split_once(':') else {
            continue;
        };
        let id: u16 = id.trim().parse().unwrap();
        for kv in reasons.split_whitespace() {
            let (k, v) = kv.split_once('=').unwrap();
            out.insert((id, k.to_string()), v.parse().unwrap());
        }
    }
    out
}

/// The bracketed per-robot part after `label` in the bridge's `totals:` line.
fn bridge_gate(totals: &str, label: &str) -> BTreeMap<(u16, String), u64> {
    let at = totals
        .find(label)
        .unwrap_or_else(|| panic!("{label} not in {totals}"));
    let rest = &totals[at..];
    let open = rest.find('[').unwrap();
    let close = rest.find(']').unwrap();
    per_robot(&rest[open + 1..close])
}

/// Ingest's `implausible <what> by robot since start: ...` exit line (empty if none).
fn ingest_gate(log: &str, what: &str) -> BTreeMap<(u16, String), u64> {
    let key = format!("implausible {what} by robot since start: ");
    log.lines()
        .find_map(|l| l.find(&key).map(|at| per_robot(&l[at + key.len()..])))
        .unwrap_or_default()
}

/// `name=<n>` (whole name) in `line`, 0 if absent.
fn count_in(line: &str, name: &str) -> u64 {
    let key = format!("{name}=");
    line.match_indices(&key)
        .find(|(at, _)| {
            !line[..*at]
                .chars()
                .next_back()
                .is_some_and(|c| c.is_ascii_alphanumeric() || c == '_')
        })
        .and_then(|(at, _)| {
            line[at + key.len()..]
                .split(|c: char| !c.is_ascii_digit())
                .next()?
                .parse()
                .ok()
        })
        .unwrap_or(0)
}

/// The number after `label` in `line`.
fn word_after(line: &str, label: &str) -> u64 {
    let at = line
        .find(label)
        .unwrap_or_else(|| panic!("{label:?} not in {line}"));
    line[at + label.len()..]
        .split(|c: char| !c.is_ascii_digit())
        .next()
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no number after {label:?} in {line}"))
}

fn wait_for_line(path: &Path, needle: &str, timeout: Duration) {
    let t0 = Instant::now();
    while t0.elapsed() < timeout {
        if std::fs::read_to_string(path).is_ok_and(|s| s.contains(needle)) {
            return;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    panic!(
        "{needle:?} not in {} after {timeout:?}:\n{}",
        path.display(),
        std::fs::read_to_string(path).unwrap_or_default()
    );
}

#[test]
fn implausible_telemetry_and_rssi_never_reach_the_gp_or_the_log() {
    let t_start = Instant::now();
    let dir = std::env::temp_dir().join(format!("dcm-poison-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let prefix = unique_prefix("poison");
    let bridge_port = common::free_udp_block(1, 1);
    let robot_port = common::free_udp_block(N as u16, 2);
    let bridge: SocketAddr = ([127, 0, 0, 1], bridge_port).into();
    let mut site = common::loopback_site("poison", &dir, &prefix, robot_port, N, bridge);
    // A dropped pose leaves a 100 ms hole in a robot's history: pair across it (the default
    // 100 ms would drop the readings taken in the hole as `gap`, jitter deciding which).
    site.push_str("[ingest]\nmax_pairing_gap_ms = 250\n");
    // Narrower than the default [-100, 0]: the daemons must use the site's range.
    site.push_str("[plausibility]\nrssi_min_dbm = -95.0\nrssi_max_dbm = -5.0\n");
    let site_path = dir.join("site.toml");
    std::fs::write(&site_path, site).unwrap();
    let key_dir = common::provision_keys(&dir, N);
    let mut robots: Vec<Robot> = (0..N as u16)
        .map(|id| {
            let sock = UdpSocket::bind(("127.0.0.1", robot_port + id)).unwrap();
            sock.set_nonblocking(true).unwrap();
            let key = dcm_keys::load_key(&dcm_keys::key_path(&key_dir, id)).unwrap();
            Robot {
                id,
                sock,
                key,
                seq: 0,
            }
        })
        .collect();

    let log = |name: &str| common::log_file(&dir, name);
    let args = vec!["--site".to_string(), site_path.display().to_string()];
    let mut procs = common::Reap(vec![]);
    procs
        .0
        .push(Proc::start(&bins(), "dcm-ingest", &args, log("dcm-ingest")).unwrap());
    procs
        .0
        .push(Proc::start(&bins(), "dcm-bridge", &args, log("dcm-bridge")).unwrap());
    wait_for_line(
        &dir.join("dcm-ingest.log"),
        "ready: model published",
        Duration::from_secs(30),
    );
    wait_for_line(
        &dir.join("dcm-bridge.log"),
        "bridge running",
        Duration::from_secs(30),
    );
    let node = DcmNode::new("poison-test", &prefix).unwrap();
    let mut model = node.latest::<ModelSnapshot>().unwrap();
    // Let the bridge's states reach ingest's subscriber before the first reading.
    std::thread::sleep(Duration::from_millis(500));

    // What was sent, counted here.
    let mut telemetry = [0u64; N];
    let mut plausible = 0u64; // readings between robots 0..3, in accepted packets
    let mut naming_robot4 = 0u64; // plausible readings of or by the off-map robot
    let mut jumps = [0u64; N];
    let mut non_finite = 0u64;
    let t_run = Instant::now();
    for k in 0..ROUNDS {
        for i in 0..N {
            let id = i as u16;
            let (mut x, mut y) = POS[i];
            let mut peers: Vec<PeerRssi> = Vec::new();
            if i < 4 {
                for j in (0..4u16).filter(|&j| j != id) {
                    peers.push(entry(j, marker(id, j), 0));
                }
            }
            if i == 0 {
                peers.push(entry(4, -200, 0));
            }
            if i == 4 {
                peers.push(entry(0, -210, 0));
            }
            if i == 1 {
                peers.extend([
                    entry(0, i16::MAX, 0), // +3276.7 dBm
                    entry(0, i16::MIN, 0), // -3276.8 dBm
                    entry(0, -30, 0),      // -3.0 dBm: above this site's -5
                    entry(0, -951, 0),     // -95.1 dBm: below this site's -95
                    entry(0, -199, 2001),  // too old on arrival
                    entry(0, -199, 65535), // the oldest the wire can say
                    entry(0, -198, 2000),  // passes the bridge, too old at ingest
                ]);
            }
            if (i == 0 || i == 2) && k % 10 == 5 {
                (x, y) = if i == 0 { (3.0, 40.0) } else { (x + 1.0, y) };
                jumps[i] += 1;
            }
            let t = Telemetry {
                x_m: x,
                y_m: y,
                theta_rad: 0.0,
                left_speed: 0,
                right_speed: 0,
                battery_mv: Some(7400),
                peers,
            };
            let n_plausible = if i < 4 { 3 } else { 0 };
            let n_robot4 = u64::from(i == 0 || i == 4);
            if i == 3 && k % 10 == 7 {
                // Payload bytes 0..4 are x, 8..12 theta (header 26 bytes).
                let nan_x: fn(&mut [u8]) = |b| b[26..30].copy_from_slice(&f32::NAN.to_le_bytes());
                let inf_theta: fn(&mut [u8]) =
                    |b| b[34..38].copy_from_slice(&f32::INFINITY.to_le_bytes());
                if k % 20 == 7 {
                    robots[i].send(bridge, t, Some(nan_x));
                } else {
                    robots[i].send(bridge, t, Some(inf_theta));
                }
                non_finite += 1;
                continue;
            }
            robots[i].send(bridge, t, None);
            telemetry[i] += 1;
            plausible += n_plausible;
            naming_robot4 += n_robot4;
        }
        for r in &robots {
            r.drain();
        }
        let next = t_run + Duration::from_millis(50 * u64::from(k + 1));
        std::thread::sleep(next.saturating_duration_since(Instant::now()));
    }
    let run_s = t_run.elapsed().as_secs_f64();
    // Quiet: every reading is paired (or dropped); then the first model published after that
    // holds all of them (ingest writes the log before it publishes).
    std::thread::sleep(Duration::from_millis(1500));
    let after_ns = monotonic_ns();
    let log_path = dir.join("state/samples.log");
    let (q, samples_total, inputs) = {
        let t0 = Instant::now();
        loop {
            let _ = model.poll();
            if let Some(m) = model.get()
                && m.header.stamp_ns > after_ns
            {
                break (
                    m.q().unwrap(),
                    m.samples_total,
                    m.inputs().unwrap().to_vec(),
                );
            }
            assert!(t0.elapsed() < Duration::from_secs(10), "no model published");
            std::thread::sleep(Duration::from_millis(20));
        }
    };
    let records_while_running = read_log(&log_path).len() as u64;

    for p in procs.0.iter_mut().rev() {
        assert_eq!(
            p.terminate(Duration::from_secs(10)).ok(),
            Some(0),
            "{}",
            p.name
        );
    }
    let bridge_log = std::fs::read_to_string(dir.join("dcm-bridge.log")).unwrap();
    let ingest_log = std::fs::read_to_string(dir.join("dcm-ingest.log")).unwrap();
    let records = read_log(&log_path);
    let totals = bridge_log
        .lines()
        .find(|l| l.contains("totals: telemetry"))
        .unwrap_or_else(|| panic!("no totals line:\n{bridge_log}"));
    let ingest_totals = ingest_log
        .lines()
        .find(|l| l.contains("stopped; totals:"))
        .unwrap_or_else(|| panic!("no totals line:\n{ingest_log}"));
    let b_poses = bridge_gate(totals, "implausible poses");
    let b_readings = bridge_gate(totals, "implausible readings");
    let i_poses = ingest_gate(&ingest_log, "poses");
    let i_readings = ingest_gate(&ingest_log, "readings");
    let i_samples = ingest_gate(&ingest_log, "samples");
    eprintln!(
        "sent in {run_s:.1} s: telemetry {telemetry:?} (+{non_finite} non-finite), plausible \
         readings {plausible}, naming robot 4 {naming_robot4}, jumps {jumps:?}\n\
         bridge: {totals}\ningest: {ingest_totals}\ningest gates: poses {i_poses:?} readings \
         {i_readings:?} samples {i_samples:?}\nlog: {} records ({records_while_running} while \
         running); model: q {q}, samples_total {samples_total}; test {:.1} s",
        records.len(),
        t_start.elapsed().as_secs_f64()
    );

    // 1. The bridge dropped every implausible pose and reading, counted per robot and reason.
    let t1 = telemetry[1];
    let expect_poses: BTreeMap<(u16, String), u64> = [
        ((0u16, "jump".to_string()), jumps[0]),
        ((2u16, "jump".to_string()), jumps[2]),
    ]
    .into();
    assert_eq!(b_poses, expect_poses, "bridge pose gate: {totals}");
    let expect_readings: BTreeMap<(u16, String), u64> = [
        ((1u16, "rssi_range".to_string()), 4 * t1),
        ((1u16, "too_old".to_string()), 2 * t1),
    ]
    .into();
    assert_eq!(b_readings, expect_readings, "bridge reading gate: {totals}");
    // NaN and infinity never decode: the whole packet is dropped and counted.
    assert_eq!(count_in(totals, "non_finite"), non_finite, "{totals}");
    // Everything else of the accepted packets was forwarded: the plausible readings, the ones
    // naming robot 4 and the 2000 ms old one.
    let forwarded = plausible + naming_robot4 + t1;
    assert!(
        totals.contains(&format!("rssi samples {forwarded} ")),
        "expected {forwarded} forwarded: {totals}"
    );
    // 2. Ingest saw none of them; its own gates caught what the bridge cannot judge: the
    //    off-map robot (every pose it took of robot 4, no other) and the reading that aged
    //    past 2 s on the way.
    assert_eq!(
        i_poses.keys().collect::<Vec<_>>(),
        vec![&(4u16, "off_map".to_string())],
        "{ingest_log}"
    );
    let off_map = i_poses[&(4, "off_map".to_string())];
    assert!(
        off_map >= telemetry[4] * 9 / 10 && off_map <= telemetry[4],
        "off_map {off_map} of {} poses",
        telemetry[4]
    );
    let expect_late: BTreeMap<(u16, String), u64> = [((1u16, "too_old".to_string()), t1)].into();
    assert_eq!(i_readings, expect_late, "ingest reading gate");
    assert!(i_samples.is_empty(), "{i_samples:?}");
    // The readings of and by the off-map robot: held for a pose of it, which never came.
    let no_pose = count_in(ingest_totals, "no_pose");
    assert!(
        no_pose <= naming_robot4 && no_pose >= naming_robot4 * 9 / 10,
        "no_pose {no_pose} of {naming_robot4}: {ingest_totals}"
    );
    // 3. Every record of the log is a plausible reading at the true positions.
    let control = |i: u16| {
        let (x, y) = POS[usize::from(i)];
        [f64::from(x) + PROJECTION, f64::from(y)]
    };
    let near = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]) < 1e-4;
    let mut links = BTreeSet::new();
    for r in &records {
        assert!(r.tx < 4 && r.rx < 4 && r.tx != r.rx, "{r:?}");
        assert_eq!(r.rssi, f32::from(marker(r.rx, r.tx)) / 10.0, "{r:?}");
        assert!(near(r.tx_pos, control(r.tx)), "{r:?}");
        assert!(near(r.rx_pos, control(r.rx)), "{r:?}");
        links.insert((r.rx, r.tx));
    }
    // 4. ... and the plausible readings did arrive: every link, at least 95 % of them (the
    //    first ones may predate a peer's first pose).
    assert_eq!(links.len(), 12, "links learned: {links:?}");
    let n = records.len() as u64;
    assert!(
        n <= plausible && n >= plausible * 95 / 100,
        "{n} records of {plausible} plausible readings"
    );
    assert_eq!(
        word_after(ingest_totals, " accepted "),
        n,
        "{ingest_totals}"
    );
    // 5. The published GP holds only points at the true positions and counts the log's samples.
    assert!(q > 0, "empty model");
    assert_eq!(samples_total, records_while_running, "model vs log");
    let controls: Vec<[f64; 2]> = (0..4).map(control).collect();
    for x in &inputs {
        for half in [[x[0], x[1]], [x[2], x[3]]] {
            assert!(
                controls
                    .iter()
                    .any(|c| (c[0] - half[0]).hypot(c[1] - half[1]) < 0.01),
                "GP input {x:?} is not at a robot's true position"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
