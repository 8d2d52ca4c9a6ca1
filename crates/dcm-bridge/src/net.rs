//! The bridge's one UDP socket: bound to `bridge.listen`, receives every robot's datagrams and
//! sends every robot's packets. Receives wait at most until a deadline, so the loop never
//! blocks past its next iteration.

use std::io::ErrorKind;
use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;

use crate::error::BridgeError;

/// Shortest receive wait (the OS refuses a zero timeout).
pub const MIN_WAIT: Duration = Duration::from_micros(100);

/// What one receive returned.
#[derive(Debug)]
pub enum Recv {
    /// `len` bytes from `src` are at the start of the buffer.
    Datagram {
        /// Bytes received (a datagram longer than the buffer is cut to the buffer).
        len: usize,
        /// Sender.
        src: SocketAddr,
    },
    /// Nothing arrived within the wait (or the call was interrupted).
    Idle,
    /// A receive error (e.g. ECONNREFUSED from an earlier send's ICMP error); not fatal.
    Error(std::io::Error),
}

/// The bound socket.
#[derive(Debug)]
pub struct UdpLink {
    socket: UdpSocket,
    local: SocketAddr,
}

impl UdpLink {
    /// Binds `addr` (port 0 = an ephemeral port).
    pub fn bind(addr: SocketAddr) -> Result<Self, BridgeError> {
        let err = |source| BridgeError::Socket { addr, source };
        let socket = UdpSocket::bind(addr).map_err(err)?;
        let local = socket.local_addr().map_err(err)?;
        socket.set_read_timeout(Some(MIN_WAIT)).map_err(err)?;
        Ok(Self { socket, local })
    }

    /// The bound address.
    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }

    /// Waits up to `wait` (at least [`MIN_WAIT`]) for one datagram into `buf`.
    pub fn recv(&self, buf: &mut [u8], wait: Duration) -> Recv {
        if let Err(e) = self.socket.set_read_timeout(Some(wait.max(MIN_WAIT))) {
            return Recv::Error(e);
        }
        match self.socket.recv_from(buf) {
            Ok((len, src)) => Recv::Datagram { len, src },
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted
                ) =>
            {
                Recv::Idle
            }
            Err(e) => Recv::Error(e),
        }
    }

    /// Sends one datagram to `to` (an IPv4 address is sent IPv4-mapped from an IPv6 socket).
    pub fn send_to(&self, bytes: &[u8], to: SocketAddr) -> std::io::Result<()> {
        let to = match (self.local, to) {
            (SocketAddr::V6(_), SocketAddr::V4(v4)) => {
                SocketAddr::from((v4.ip().to_ipv6_mapped(), v4.port()))
            }
            _ => to,
        };
        self.socket.send_to(bytes, to).map(|_| ())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    #[test]
    fn receive_waits_at_most_the_given_time() {
        let link = UdpLink::bind("127.0.0.1:0".parse().unwrap()).unwrap();
        assert_ne!(link.local_addr().port(), 0);
        let mut buf = [0u8; 16];
        let t = Instant::now();
        assert!(matches!(
            link.recv(&mut buf, Duration::from_millis(20)),
            Recv::Idle
        ));
        let waited = t.elapsed();
        assert!(waited >= Duration::from_millis(15), "{waited:?}");
        assert!(waited < Duration::from_millis(500), "{waited:?}");
        let peer = UdpSocket::bind("127.0.0.1:0").unwrap();
        peer.send_to(b"abc", link.local_addr()).unwrap();
        match link.recv(&mut buf, Duration::from_secs(2)) {
            Recv::Datagram { len, src } => {
                assert_eq!(&buf[..len], b"abc");
                assert_eq!(src, peer.local_addr().unwrap());
            }
            other => panic!("{other:?}"),
        }
        link.send_to(b"x", peer.local_addr().unwrap()).unwrap();
        let mut b = [0u8; 4];
        peer.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
        assert_eq!(peer.recv(&mut b).unwrap(), 1);
    }

    #[test]
    fn dual_stack_socket_reaches_ipv4_peers() {
        // Skipped where the host has no IPv6.
        let Ok(link) = UdpLink::bind("[::]:0".parse().unwrap()) else {
            return;
        };
        let peer = UdpSocket::bind("127.0.0.1:0").unwrap();
        peer.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
        if link.send_to(b"v4", peer.local_addr().unwrap()).is_err() {
            return; // IPV6_V6ONLY host: dual stack unavailable.
        }
        let mut b = [0u8; 4];
        let (n, _) = peer.recv_from(&mut b).unwrap();
        assert_eq!(&b[..n], b"v4");
    }
}
