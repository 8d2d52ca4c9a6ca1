//! The `dcm-robot` binary as a process: commands over UDP move it (seen in its Telemetry),
//! silence stops it, SIGTERM makes it stop the motors, say goodbye and exit 0.

use std::net::{SocketAddr, UdpSocket};
use std::process::{Child, Command, Stdio};
use std::thread;
use std::time::{Duration, Instant};

use dcm_wire::{Header, Heartbeat, MAX_PACKET, Message, NodeState, Packet, decode, encode};

const ID: u16 = 9;

fn recv_packet(base: &UdpSocket) -> Option<(Packet, SocketAddr)> {
    let mut buf = [0u8; MAX_PACKET + 1];
    let (n, from) = base.recv_from(&mut buf).ok()?;
    decode(&buf[..n]).ok().map(|p| (p, from))
}

fn command(seq: u32, left: i16, right: i16) -> Vec<u8> {
    let mut buf = [0u8; MAX_PACKET];
    let header = Header {
        robot_id: ID,
        flags: 0,
        seq,
        timestamp_us: 0,
    };
    let msg = Message::Command(dcm_wire::Command {
        left,
        right,
        validity_ms: 0,
        stop: false,
        state_echo: None,
    });
    let n = encode(&Packet::new(header, msg), &mut buf).expect("encode");
    buf[..n].to_vec()
}

struct Guard(Child);

impl Drop for Guard {
    fn drop(&mut self) {
        // Only if the test failed before the process exited.
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn binary_drives_stops_and_exits_cleanly_on_sigterm() {
    let base = UdpSocket::bind("127.0.0.1:0").expect("bind base");
    base.set_read_timeout(Some(Duration::from_millis(20)))
        .expect("timeout");
    let base_addr = base.local_addr().expect("addr");
    let child = Command::new(env!("CARGO_BIN_EXE_dcm-robot"))
        .args(["--id", &ID.to_string(), "--base", &base_addr.to_string()])
        .args([
            "--bind",
            "127.0.0.1:0",
            "--backend",
            "sim",
            "--insecure",
            "--timeout-ms",
            "250",
        ])
        .args(["--telemetry-hz", "50"])
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn dcm-robot");
    let mut child = Guard(child);

    // The robot's address is the source of its first packet.
    let deadline = Instant::now() + Duration::from_secs(10);
    let robot = loop {
        if let Some((p, from)) = recv_packet(&base) {
            assert_eq!(p.header.robot_id, ID);
            break from;
        }
        assert!(Instant::now() < deadline, "no packet from the robot");
    };

    // Drive for 400 ms at 30 Hz.
    let mut seq = 0;
    let drive_end = Instant::now() + Duration::from_millis(400);
    let mut saw_motion = false;
    while Instant::now() < drive_end {
        seq += 1;
        base.send_to(&command(seq, 400, 400), robot).expect("send");
        let t = Instant::now() + Duration::from_millis(33);
        while Instant::now() < t {
            if let Some((
                Packet {
                    message: Message::Telemetry(tm),
                    ..
                },
                _,
            )) = recv_packet(&base)
            {
                saw_motion |= tm.left_speed == 400 && tm.x_m > 0.0;
            }
        }
    }
    let last_send = Instant::now();
    assert!(saw_motion, "telemetry never showed the commanded motion");

    // Silence: telemetry must show stopped wheels soon after the timeout.
    let stopped = loop {
        if let Some((
            Packet {
                message: Message::Telemetry(tm),
                ..
            },
            _,
        )) = recv_packet(&base)
            && tm.left_speed == 0
            && tm.right_speed == 0
        {
            break Instant::now();
        }
        assert!(
            last_send.elapsed() < Duration::from_secs(3),
            "never reported stopped wheels"
        );
    };
    // timeout + loop period + one telemetry period + scheduling allowance.
    assert!(stopped - last_send <= Duration::from_millis(250 + 10 + 20 + 150));

    // SIGTERM: exit 0 after a ShuttingDown heartbeat.
    let pid = libc::pid_t::try_from(child.0.id()).expect("pid fits");
    // SAFETY: plain kill(2) on our own child process.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGTERM) }, 0);
    let mut goodbye = false;
    let deadline = Instant::now() + Duration::from_secs(5);
    let status = loop {
        if let Some((
            Packet {
                message:
                    Message::Heartbeat(Heartbeat {
                        state: NodeState::ShuttingDown,
                        ..
                    }),
                ..
            },
            _,
        )) = recv_packet(&base)
        {
            goodbye = true;
        }
        if let Some(status) = child.0.try_wait().expect("wait") {
            break status;
        }
        assert!(
            Instant::now() < deadline,
            "dcm-robot did not exit after SIGTERM"
        );
        thread::sleep(Duration::from_millis(5));
    };
    while !goodbye {
        match recv_packet(&base) {
            Some((
                Packet {
                    message: Message::Heartbeat(hb),
                    ..
                },
                _,
            )) => {
                goodbye = hb.state == NodeState::ShuttingDown;
            }
            Some(_) => {}
            None => break,
        }
    }
    assert!(status.success(), "exit status {status:?}");
    assert!(goodbye, "no ShuttingDown heartbeat");
}
