//! The robots' UDP sockets and the ports file.
//!
//! Port scheme: robot i binds `bind_ip:(base_port + i)`, or an ephemeral port for every robot
//! when `base_port` is 0. The chosen addresses are written one per line, `"<id> <ip:port>"`,
//! to the ports file.

use std::io::ErrorKind;
use std::net::{IpAddr, SocketAddr, UdpSocket};
use std::path::Path;

use dcm_wire::MAX_PACKET;

use crate::error::FleetError;

/// Most datagrams taken from one socket per physics tick (the rest wait for the next tick).
pub const MAX_DATAGRAMS_PER_TICK: usize = 256;

/// Binds `n` non-blocking sockets according to the port scheme.
pub fn bind_robots(ip: IpAddr, base_port: u16, n: usize) -> Result<Vec<UdpSocket>, FleetError> {
    (0..n)
        .map(|i| {
            let port = if base_port == 0 {
                0
            } else {
                u16::try_from(usize::from(base_port) + i).map_err(|_| {
                    FleetError::config("base-port", format!("port for robot {i} exceeds 65535"))
                })?
            };
            let addr = SocketAddr::new(ip, port);
            let socket = UdpSocket::bind(addr).map_err(|source| FleetError::Socket {
                addr: addr.to_string(),
                source,
            })?;
            socket
                .set_nonblocking(true)
                .map_err(|source| FleetError::Socket {
                    addr: addr.to_string(),
                    source,
                })?;
            Ok(socket)
        })
        .collect()
}

/// The text of a ports file.
pub fn ports_text(addrs: &[SocketAddr]) -> String {
    addrs
        .iter()
        .enumerate()
        .map(|(i, a)| format!("{i} {a}\n"))
        .collect()
}

/// Writes the ports file (creating its folder).
pub fn write_ports_file(path: &Path, addrs: &[SocketAddr]) -> Result<(), FleetError> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| FleetError::file(dir, e))?;
    }
    std::fs::write(path, ports_text(addrs)).map_err(|e| FleetError::file(path, e))
}

/// Parses a ports file's text back into addresses by id (lines that do not parse are skipped).
pub fn parse_ports(text: &str) -> Vec<(u16, SocketAddr)> {
    text.lines()
        .filter_map(|l| {
            let mut it = l.split_whitespace();
            Some((it.next()?.parse().ok()?, it.next()?.parse().ok()?))
        })
        .collect()
}

/// Outcome of draining one socket.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct DrainStats {
    /// Datagrams handed on.
    pub datagrams: usize,
    /// Receive errors (other than "would block").
    pub errors: u64,
}

/// Takes every waiting datagram (at most [`MAX_DATAGRAMS_PER_TICK`]) from `socket` and hands
/// each, with its source, to `f`. Reads into a buffer one byte longer than the largest valid
/// packet, so an oversized datagram is seen as such by the decoder.
pub fn drain(socket: &UdpSocket, f: &mut dyn FnMut(&[u8], SocketAddr)) -> DrainStats {
    let mut buf = [0u8; MAX_PACKET + 1];
    let mut stats = DrainStats::default();
    while stats.datagrams < MAX_DATAGRAMS_PER_TICK {
        match socket.recv_from(&mut buf) {
            Ok((n, src)) => {
                stats.datagrams += 1;
                f(buf.get(..n).unwrap_or(&[]), src);
            }
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => break,
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => {
                // E.g. ECONNREFUSED from an ICMP error of an earlier send: not fatal.
                tracing::debug!(error = %e, "recv failed");
                stats.errors += 1;
                break;
            }
        }
    }
    stats
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::net::Ipv4Addr;

    #[test]
    fn ephemeral_ports_and_ports_file_round_trip() {
        let socks = bind_robots(IpAddr::V4(Ipv4Addr::LOCALHOST), 0, 3).unwrap();
        let addrs: Vec<SocketAddr> = socks.iter().map(|s| s.local_addr().unwrap()).collect();
        assert!(addrs.iter().all(|a| a.port() != 0));
        let text = ports_text(&addrs);
        let back = parse_ports(&text);
        assert_eq!(
            back,
            addrs
                .iter()
                .enumerate()
                .map(|(i, a)| (i as u16, *a))
                .collect::<Vec<_>>()
        );
        // Nothing waiting: a non-blocking drain returns at once.
        assert_eq!(
            drain(&socks[0], &mut |_, _| panic!("no datagram")),
            DrainStats::default()
        );
    }

    #[test]
    fn drain_reads_oversized_datagrams_whole() {
        let socks = bind_robots(IpAddr::V4(Ipv4Addr::LOCALHOST), 0, 1).unwrap();
        let to = socks[0].local_addr().unwrap();
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        tx.send_to(&[0u8; MAX_PACKET + 88], to).unwrap();
        tx.send_to(b"hi", to).unwrap();
        let mut lens = vec![];
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(2);
        while lens.len() < 2 && std::time::Instant::now() < deadline {
            drain(&socks[0], &mut |d, _| lens.push(d.len()));
        }
        // Truncated by the socket to the buffer (MAX_PACKET + 1 bytes): still longer than
        // MAX_PACKET.
        assert_eq!(lens, vec![MAX_PACKET + 1, 2]);
    }
}
