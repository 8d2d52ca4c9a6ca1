//! Telemetry -> IPC payloads: robot states (pose, v/w from wheel speeds, ALIVE/STALE) and RSSI
//! samples (who heard whom, when). Pure.

use dcm_msgs::{MsgError, RobotState, RobotStates, RssiSample, robot_flags};
use dcm_robot_model::{KheperaIv, RobotModel};
use dcm_wire::Telemetry;

use crate::pose::PoseSource;
use crate::robots::RobotTable;

/// Forward speed (m/s) and turn rate (rad/s, counter-clockwise positive) of a Khepera IV from
/// its wheel speeds in Khepera units ([`KheperaIv`]): `v = (vl + vr) / 2`, `w = (vr - vl) / L`.
pub fn wheel_velocity(left: i16, right: i16) -> (f64, f64) {
    let k = KheperaIv;
    let vl = f64::from(left) * k.wheel_unit_m_s();
    let vr = f64::from(right) * k.wheel_unit_m_s();
    ((vl + vr) / 2.0, (vr - vl) / k.axle_m())
}

/// Writes one [`RobotState`] per site robot, in site order, into `out` (cleared first).
///
/// * pose and `stamp_ns` from `poses`; a robot without a pose gets zeros, stamp 0 and STALE;
/// * `v`, `w` from the newest Telemetry's wheel speeds ([`wheel_velocity`]);
/// * ALIVE when the newest Telemetry is younger than `stale_after_ns`;
/// * STALE when there is no pose or the pose is at least `stale_after_ns` old (with
///   [`crate::TelemetryPose`] exactly when not ALIVE);
/// * ENABLED for every robot of the site (no run-time disabling yet);
/// * TELEMETRY_SEQ and `telemetry_seq` when the pose came from a Telemetry packet (its header
///   sequence number, [`crate::Pose::telemetry_seq`]); a robot without a pose, or with a pose
///   from another source, has neither (`telemetry_seq` 0).
pub fn fill_states(
    table: &RobotTable,
    poses: &dyn PoseSource,
    now_ns: u64,
    stale_after_ns: u64,
    out: &mut RobotStates,
) -> Result<(), MsgError> {
    out.clear();
    let fresh = |t: u64| now_ns.saturating_sub(t) < stale_after_ns;
    for r in table.robots() {
        let mut flags = robot_flags::ENABLED;
        if r.last_telemetry_ns.is_some_and(fresh) {
            flags |= robot_flags::ALIVE;
        }
        let pose = poses.pose(r.id);
        if !pose.is_some_and(|p| fresh(p.stamp_ns)) {
            flags |= robot_flags::STALE;
        }
        let (v, w) = if r.last_telemetry_ns.is_some() {
            wheel_velocity(r.left_speed, r.right_speed)
        } else {
            (0.0, 0.0)
        };
        let (x, y, theta, stamp_ns) =
            pose.map_or((0.0, 0.0, 0.0, 0), |p| (p.x, p.y, p.theta, p.stamp_ns));
        let telemetry_seq = pose.and_then(|p| p.telemetry_seq);
        if telemetry_seq.is_some() {
            flags |= robot_flags::TELEMETRY_SEQ;
        }
        out.push(RobotState {
            id: r.id,
            flags,
            telemetry_seq: telemetry_seq.unwrap_or(0),
            x,
            y,
            theta,
            v,
            w,
            stamp_ns,
        })?;
    }
    Ok(())
}

/// What [`rssi_samples`] did with one Telemetry's entries.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RssiCount {
    /// Entries turned into samples.
    pub samples: u64,
    /// Entries dropped: the peer is not a site robot, or is the reporting robot itself.
    pub rejected: u64,
}

/// Turns every peer entry of robot `rx`'s Telemetry, received at `rx_time_ns`, into an
/// [`RssiSample`]: `tx` = the peer (whose frames were measured), `rx` = the reporting robot,
/// `stamp_ns = rx_time_ns - age_ms` (when the reading was taken, on the base clock; saturating
/// at 0). Entries naming an unknown peer or the robot itself are counted and dropped.
pub fn rssi_samples(
    rx: u16,
    telemetry: &Telemetry,
    rx_time_ns: u64,
    is_robot: impl Fn(u16) -> bool,
    mut sink: impl FnMut(RssiSample),
) -> RssiCount {
    let mut count = RssiCount::default();
    for p in &telemetry.peers {
        if p.peer_id == rx || !is_robot(p.peer_id) {
            count.rejected += 1;
            continue;
        }
        let age_ns = u64::from(p.age_ms) * 1_000_000;
        sink(RssiSample {
            tx: p.peer_id,
            rx,
            rssi_db: p.rssi_dbm(),
            stamp_ns: rx_time_ns.saturating_sub(age_ns),
        });
        count.samples += 1;
    }
    count
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::TelemetryPose;
    use dcm_config::RobotEntry;
    use dcm_msgs::Message;
    use dcm_wire::{Header, MAX_PACKET, Packet, PeerRssi, encode};
    use std::net::SocketAddr;

    const MS: u64 = 1_000_000;

    #[test]
    fn wheel_speeds_to_unicycle_velocity() {
        // Hand-computed: 1475 units = 1000.1975 mm/s.
        let (v, w) = wheel_velocity(1475, 1475);
        assert!((v - 1.0001975).abs() < 1e-12, "{v}");
        assert_eq!(w, 0.0);
        // Turning on the spot, +300 right / -300 left: v = 0, w = 2 * 0.20343 / 0.1054.
        let (v, w) = wheel_velocity(-300, 300);
        assert_eq!(v, 0.0);
        assert!((w - 0.40686 / 0.1054).abs() < 1e-12, "{w}");
        // 100 left, 200 right: v = 150 * 0.6781 mm/s = 0.101715 m/s,
        // w = 100 * 0.6781e-3 / 0.1054 = 0.643358... rad/s.
        let (v, w) = wheel_velocity(100, 200);
        assert!((v - 0.101715).abs() < 1e-12, "{v}");
        assert!((w - 0.067_81 / 0.1054).abs() < 1e-12, "{w}");
    }

    #[test]
    fn wheel_velocity_agrees_with_the_model_and_the_messages() {
        let k = KheperaIv;
        for u in (-k.max_wheel_units()..=k.max_wheel_units()).step_by(7) {
            let (v, w) = wheel_velocity(u, u);
            // The messages' conversion multiplies first: the two agree to rounding.
            assert!(
                (v - dcm_msgs::WheelCommand::m_s_from_units(u)).abs() < 1e-15,
                "{u}"
            );
            assert_eq!(w, 0.0);
            let (v, w) = wheel_velocity(-u, u);
            assert_eq!(v, 0.0);
            assert!(
                (w - 2.0 * k.m_s_from_units(u) / k.axle_m()).abs() < 1e-12,
                "{u}"
            );
        }
    }

    fn table(n: u16) -> RobotTable {
        let e: Vec<RobotEntry> = (0..n)
            .map(|i| RobotEntry {
                id: i,
                addr: SocketAddr::from(([127, 0, 0, 1], 47801 + i)),
            })
            .collect();
        RobotTable::new(&e)
    }

    fn datagram(id: u16, seq: u32, t: Telemetry) -> Vec<u8> {
        let p = Packet::new(
            Header {
                robot_id: id,
                seq,
                ..Header::default()
            },
            dcm_wire::Message::Telemetry(t),
        );
        let mut buf = [0u8; MAX_PACKET];
        let n = encode(&p, &mut buf).unwrap();
        buf[..n].to_vec()
    }

    fn states_box() -> Box<RobotStates> {
        let mut b = Box::<RobotStates>::new_uninit();
        RobotStates::init_in_place(&mut b);
        // SAFETY: init_in_place initialised every field.
        unsafe { b.assume_init() }
    }

    #[test]
    fn telemetry_to_states_with_alive_and_stale() {
        let mut t = table(3);
        let mut poses = TelemetryPose::new();
        let t1 = Telemetry {
            x_m: 1.25,
            y_m: -2.5,
            theta_rad: 0.75,
            left_speed: 100,
            right_speed: 200,
            ..Telemetry::default()
        };
        let at = 5_000 * MS;
        if let crate::robots::Ingress::Telemetry { telemetry, seq, .. } = t.on_datagram(
            &datagram(1, 0x1234_5607, t1),
            SocketAddr::from(([127, 0, 0, 1], 47802)),
            at,
        ) {
            assert_eq!(seq, 0x1234_5607);
            poses.update(1, &telemetry, seq, at);
        } else {
            panic!("not accepted");
        }
        let mut out = states_box();
        fill_states(&t, &poses, at + 299 * MS, 300 * MS, &mut out).unwrap();
        let s = out.as_slice().unwrap();
        assert_eq!(s.len(), 3);
        assert_eq!(s.iter().map(|r| r.id).collect::<Vec<_>>(), vec![0, 1, 2]);
        let r1 = s[1];
        assert_eq!((r1.x, r1.y, r1.theta), (1.25, -2.5, 0.75));
        assert_eq!(r1.stamp_ns, at);
        assert!((r1.v - 0.101715).abs() < 1e-12);
        assert!((r1.w - 0.067_81 / 0.1054).abs() < 1e-12);
        assert_eq!(
            r1.flags,
            robot_flags::ALIVE | robot_flags::ENABLED | robot_flags::TELEMETRY_SEQ
        );
        assert_eq!(r1.telemetry_seq(), Some(0x1234_5607));
        // Never heard from: stale, zero pose, stamp 0, no sequence number.
        assert_eq!(s[0].flags, robot_flags::STALE | robot_flags::ENABLED);
        assert_eq!((s[0].telemetry_seq, s[0].telemetry_seq()), (0, None));
        assert_eq!((s[0].x, s[0].v, s[0].stamp_ns), (0.0, 0.0, 0));
        // Exactly stale_after_ms later: stale.
        fill_states(&t, &poses, at + 300 * MS, 300 * MS, &mut out).unwrap();
        assert_eq!(
            out.as_slice().unwrap()[1].flags,
            robot_flags::STALE | robot_flags::ENABLED | robot_flags::TELEMETRY_SEQ
        );
    }

    #[test]
    fn rssi_orientation_and_stamp() {
        let t = Telemetry {
            peers: vec![
                PeerRssi {
                    peer_id: 0,
                    rssi_ddbm: -452,
                    age_ms: 30,
                },
                PeerRssi {
                    peer_id: 2,
                    rssi_ddbm: -700,
                    age_ms: 0,
                },
                // Itself and an unknown robot: dropped.
                PeerRssi {
                    peer_id: 1,
                    rssi_ddbm: -10,
                    age_ms: 0,
                },
                PeerRssi {
                    peer_id: 9,
                    rssi_ddbm: -10,
                    age_ms: 0,
                },
                // Saturated age older than the clock: stamp 0, not an underflow.
                PeerRssi {
                    peer_id: 2,
                    rssi_ddbm: -800,
                    age_ms: u16::MAX,
                },
            ],
            ..Telemetry::default()
        };
        let mut got = Vec::new();
        let n = rssi_samples(1, &t, 1_000 * MS, |id| id < 3, |s| got.push(s));
        assert_eq!(
            n,
            RssiCount {
                samples: 3,
                rejected: 2
            }
        );
        assert_eq!(
            got[0],
            RssiSample {
                tx: 0,
                rx: 1,
                rssi_db: -45.2,
                stamp_ns: 970 * MS
            }
        );
        assert_eq!(
            got[1],
            RssiSample {
                tx: 2,
                rx: 1,
                rssi_db: -70.0,
                stamp_ns: 1_000 * MS
            }
        );
        assert_eq!(got[2].stamp_ns, 0);
    }
}
