//! Per-peer RSSI from `iw dev <if> station dump` (Linux, ad-hoc or mesh mode).
//!
//! The parser is plain Rust and always compiled; [`IwRssiReader`] runs `iw` on a background
//! thread so a slow or hung `iw` can never delay the robot loop (and its watchdog).

use std::collections::BTreeMap;
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};

use dcm_wire::PeerRssi;

/// A MAC address.
pub type Mac = [u8; 6];

/// One station of a station dump.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Station {
    /// The station's MAC address.
    pub mac: Mac,
    /// `signal:` (last received frame), dBm.
    pub signal_dbm: Option<f32>,
    /// `signal avg:`, dBm.
    pub signal_avg_dbm: Option<f32>,
    /// `inactive time:`, ms since the last frame from the station: the age of `signal`.
    pub inactive_ms: Option<u32>,
}

/// Parses `aa:bb:cc:dd:ee:ff` (case-insensitive).
pub fn parse_mac(s: &str) -> Option<Mac> {
    let mut mac = [0u8; 6];
    let mut parts = s.trim().split(':');
    for byte in &mut mac {
        let p = parts.next()?;
        if p.len() != 2 {
            return None;
        }
        *byte = u8::from_str_radix(p, 16).ok()?;
    }
    parts.next().is_none().then_some(mac)
}

/// First number of a value such as `-52 [-54, -55] dBm` or `120 ms`.
fn leading_number<T: std::str::FromStr>(value: &str) -> Option<T> {
    value.split_whitespace().next()?.parse().ok()
}

/// Parses the text output of `iw dev <if> station dump`. Unknown lines are ignored; a station
/// block starts at a line `Station <mac> (on <if>)`.
pub fn parse_station_dump(text: &str) -> Vec<Station> {
    let mut out: Vec<Station> = Vec::new();
    for line in text.lines() {
        let trimmed = line.trim();
        if let Some(rest) = trimmed.strip_prefix("Station ") {
            if let Some(mac) = rest.split_whitespace().next().and_then(parse_mac) {
                out.push(Station {
                    mac,
                    signal_dbm: None,
                    signal_avg_dbm: None,
                    inactive_ms: None,
                });
            }
            continue;
        }
        let (Some(station), Some((key, value))) = (out.last_mut(), trimmed.split_once(':')) else {
            continue;
        };
        let value = value.trim();
        match key.trim() {
            "signal" => station.signal_dbm = leading_number(value),
            "signal avg" => station.signal_avg_dbm = leading_number(value),
            "inactive time" => station.inactive_ms = leading_number(value),
            _ => {}
        }
    }
    out
}

/// Which robot id each peer MAC belongs to.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct PeerMap {
    ids: BTreeMap<Mac, u16>,
}

/// A malformed `MAC=ID` entry.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("invalid peer entry {0:?}: expected aa:bb:cc:dd:ee:ff=<robot id>")]
pub struct PeerMapError(pub String);

impl PeerMap {
    /// An empty map.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds `mac -> id`.
    pub fn insert(&mut self, mac: Mac, id: u16) {
        self.ids.insert(mac, id);
    }

    /// Parses and adds one `aa:bb:cc:dd:ee:ff=3` entry.
    pub fn insert_entry(&mut self, entry: &str) -> Result<(), PeerMapError> {
        let bad = || PeerMapError(entry.to_owned());
        let (mac, id) = entry.split_once('=').ok_or_else(bad)?;
        let mac = parse_mac(mac).ok_or_else(bad)?;
        let id = id.trim().parse().map_err(|_| bad())?;
        self.insert(mac, id);
        Ok(())
    }

    /// The robot id of `mac`.
    pub fn get(&self, mac: &Mac) -> Option<u16> {
        self.ids.get(mac).copied()
    }
}

/// Converts stations to RSSI entries: only mapped stations with a signal reading; RSSI from
/// `signal` (falling back to `signal avg`), age = inactive time + `extra_age_ms` (time since
/// the dump was taken). Replaces the contents of `out`.
pub fn to_peer_rssi(
    stations: &[Station],
    map: &PeerMap,
    extra_age_ms: u32,
    out: &mut Vec<PeerRssi>,
) {
    out.clear();
    for s in stations {
        let (Some(id), Some(dbm)) = (map.get(&s.mac), s.signal_dbm.or(s.signal_avg_dbm)) else {
            continue;
        };
        let age = s.inactive_ms.unwrap_or(0).saturating_add(extra_age_ms);
        out.push(PeerRssi::from_dbm(id, dbm, age));
    }
}

#[derive(Debug, Default)]
struct Snapshot {
    stations: Vec<Station>,
    taken: Option<Instant>,
}

/// Refreshes a station dump every `refresh` on a background thread; [`IwRssiReader::read`]
/// returns the newest one with ages advanced to the time of the call. The thread stops when the
/// reader is dropped.
#[derive(Debug)]
pub struct IwRssiReader {
    peers: PeerMap,
    snapshot: Arc<Mutex<Snapshot>>,
    quit: Arc<AtomicBool>,
}

impl IwRssiReader {
    /// Starts polling `iw dev <iface> station dump`.
    pub fn spawn(iface: &str, peers: PeerMap, refresh: Duration) -> std::io::Result<Self> {
        let snapshot = Arc::new(Mutex::new(Snapshot::default()));
        let quit = Arc::new(AtomicBool::new(false));
        let (snap, stop, iface) = (Arc::clone(&snapshot), Arc::clone(&quit), iface.to_owned());
        thread::Builder::new()
            .name("iw-rssi".into())
            .spawn(move || {
                while !stop.load(Ordering::Relaxed) {
                    match Command::new("iw")
                        .args(["dev", &iface, "station", "dump"])
                        .output()
                    {
                        Ok(out) if out.status.success() => {
                            let stations =
                                parse_station_dump(&String::from_utf8_lossy(&out.stdout));
                            if let Ok(mut s) = snap.lock() {
                                *s = Snapshot {
                                    stations,
                                    taken: Some(Instant::now()),
                                };
                            }
                        }
                        Ok(out) => tracing::warn!(status = %out.status, "iw station dump failed"),
                        Err(e) => tracing::warn!(error = %e, "cannot run iw"),
                    }
                    thread::sleep(refresh);
                }
            })?;
        Ok(Self {
            peers,
            snapshot,
            quit,
        })
    }

    /// Writes the newest readings into `out` (empty before the first dump).
    pub fn read(&self, out: &mut Vec<PeerRssi>) {
        out.clear();
        let Ok(s) = self.snapshot.lock() else {
            return;
        };
        let Some(taken) = s.taken else {
            return;
        };
        let extra = u32::try_from(taken.elapsed().as_millis()).unwrap_or(u32::MAX);
        to_peer_rssi(&s.stations, &self.peers, extra, out);
    }
}

impl Drop for IwRssiReader {
    fn drop(&mut self) {
        self.quit.store(true, Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SAMPLE: &str = "Station 02:11:22:33:44:55 (on wlan0)
\tinactive time:\t120 ms
\trx bytes:\t123456
\trx packets:\t1000
\ttx bytes:\t23456
\ttx packets:\t200
\ttx retries:\t0
\ttx failed:\t0
\tsignal:  \t-52 [-54, -55] dBm
\tsignal avg:\t-51 [-53, -54] dBm
\ttx bitrate:\t65.0 MBit/s MCS 7
\tmesh plink:\tESTAB
\tbeacon interval:100
\tconnected time:\t3600 seconds
Station 02:11:22:33:44:66 (on wlan0)
\tinactive time:\t4000 ms
\tlast ack signal:-70 dBm
\tsignal avg:\t-67 dBm
Station 02:11:22:33:44:77 (on wlan0)
\tinactive time:\t10 ms
\tsignal:  \t-30 dBm
Station AA:BB:CC:DD:EE:FF (on wlan0)
\tinactive time:\t5 ms
";

    #[test]
    fn parses_the_sample_dump() {
        let st = parse_station_dump(SAMPLE);
        assert_eq!(st.len(), 4);
        assert_eq!(st[0].mac, [0x02, 0x11, 0x22, 0x33, 0x44, 0x55]);
        assert_eq!(st[0].signal_dbm, Some(-52.0));
        assert_eq!(st[0].signal_avg_dbm, Some(-51.0));
        assert_eq!(st[0].inactive_ms, Some(120));
        assert_eq!(st[1].signal_dbm, None, "last ack signal is not signal");
        assert_eq!(st[1].signal_avg_dbm, Some(-67.0));
        assert_eq!(st[1].inactive_ms, Some(4000));
        assert_eq!(st[3].mac, [0xAA, 0xBB, 0xCC, 0xDD, 0xEE, 0xFF]);
        assert_eq!(st[3].signal_dbm, None);
    }

    #[test]
    fn maps_stations_to_peers_with_ages() {
        let st = parse_station_dump(SAMPLE);
        let mut map = PeerMap::new();
        map.insert_entry("02:11:22:33:44:55=1").ok();
        map.insert_entry("02:11:22:33:44:66=2").ok();
        map.insert_entry("aa:bb:cc:dd:ee:ff=4").ok(); // no signal: skipped
        // 02:..:77 is not mapped: skipped.
        let mut out = Vec::new();
        to_peer_rssi(&st, &map, 30, &mut out);
        assert_eq!(
            out,
            vec![
                PeerRssi {
                    peer_id: 1,
                    rssi_ddbm: -520,
                    age_ms: 150
                },
                PeerRssi {
                    peer_id: 2,
                    rssi_ddbm: -670,
                    age_ms: 4030
                },
            ]
        );
    }

    proptest::proptest! {
        #[test]
        fn arbitrary_text_never_panics(text in "(Station |signal|inactive time|:| |-|[0-9a-f]{1,3}|\\n|\\t|dBm|ms){0,80}") {
            let st = parse_station_dump(&text);
            let mut out = Vec::new();
            to_peer_rssi(&st, &PeerMap::new(), u32::MAX, &mut out);
            proptest::prop_assert!(out.is_empty());
        }

        #[test]
        fn arbitrary_unicode_never_panics(text in "\\PC{0,300}") {
            let _ = parse_station_dump(&text);
            let _ = parse_mac(&text);
        }
    }

    #[test]
    fn garbage_and_edge_inputs() {
        assert!(parse_station_dump("").is_empty());
        assert!(parse_station_dump("signal: -40 dBm\nStation nonsense\n\tsignal: x").is_empty());
        assert_eq!(parse_mac("02:11:22:33:44"), None);
        assert_eq!(parse_mac("02:11:22:33:44:55:66"), None);
        assert_eq!(parse_mac("02:11:22:33:44:5"), None);
        assert_eq!(parse_mac("02:11:22:33:44:zz"), None);
        let mut map = PeerMap::new();
        assert!(map.insert_entry("02:11:22:33:44:55").is_err());
        assert!(map.insert_entry("02:11:22:33:44:55=70000").is_err());
        assert!(map.insert_entry(" 02:11:22:33:44:55 = 7").is_ok());
        assert_eq!(map.get(&[2, 0x11, 0x22, 0x33, 0x44, 0x55]), Some(7));
    }
}
