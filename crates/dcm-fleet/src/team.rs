//! The deterministic core of the fleet: N real robot clients ([`dcm_robot::RobotNode`]) on
//! [`dcm_robot::SimBackend`]s, stepped together at a fixed physics rate. No sockets, no clock:
//! the caller feeds datagrams and collects the datagrams the robots send.
//!
//! One physics tick k at simulated time `t_k = k * period`:
//! 1. [`Team::begin_tick`]: every robot's unicycle is integrated exactly from `t_{k-1}` to
//!    `t_k` at the wheel speeds in force, and the control points are published for the RSSI
//!    sources;
//! 2. [`Team::deliver`]: the datagrams that arrived since the previous tick are handed to the
//!    robots' nodes at time `t_k` (a command takes effect at `t_k`);
//! 3. [`Team::end_tick`]: every node runs its periodic work at `t_k` (the watchdog, then
//!    Telemetry and Heartbeat when due).
//!
//! Given the same datagrams at the same ticks, two teams produce identical trajectories.

use std::time::Duration;

use dcm_core::Vec2;
use dcm_robot::{NodeConfig, NodeStats, Pose, RobotBackend, RobotNode, SimBackend, SimConfig};
use dcm_wire::LinkKey;
use dcm_wire::{Kind, NodeState};

use crate::rssi::{PeerBoard, RssiModel, rssi_source};
use crate::seed::{Stream, rng_for};
use crate::start::control_point;

/// Settings shared by every robot of a [`Team`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TeamParams {
    /// Physics period (default 10 ms).
    pub period: Duration,
    /// Command watchdog timeout.
    pub timeout: Duration,
    /// Wheel-speed limit, Khepera units.
    pub max_wheel: i16,
    /// Telemetry period.
    pub telemetry_period: Duration,
    /// Heartbeat period.
    pub heartbeat_period: Duration,
    /// Projection distance d between axle and control point (m).
    pub projection_m: f64,
    /// Robot i starts its sequence numbers at `initial_seq + i * 0x1000_0000` (mod 2^32).
    pub initial_seq: u32,
}

impl Default for TeamParams {
    fn default() -> Self {
        Self {
            period: Duration::from_millis(10),
            timeout: dcm_robot::CommandWatchdog::DEFAULT_TIMEOUT,
            max_wheel: dcm_robot::KheperaIv::MAX_WHEEL_UNITS,
            telemetry_period: Duration::from_millis(50),
            heartbeat_period: Duration::from_millis(200),
            projection_m: crate::config::DEFAULT_PROJECTION_M,
            initial_seq: 0,
        }
    }
}

/// One robot's state after a tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotStatus {
    /// Robot id (= index in the scenario).
    pub id: u16,
    /// True axle pose (also what the robot reports as odometry).
    pub pose: Pose,
    /// Control point, d ahead of the axle (the position used for RSSI and the metrics).
    pub control_point: Vec2,
    /// Wheel speeds in force, Khepera units.
    pub wheels: (i16, i16),
    /// Both wheels at 0.
    pub stopped: bool,
    /// Time since the robot last accepted a Command (brake commands included); `None` if it
    /// never did.
    pub since_command: Option<Duration>,
    /// The state the robot reports in its Heartbeats.
    pub state: NodeState,
    /// The robot's counters.
    pub stats: NodeStats,
}

/// The simulated team.
#[derive(Debug)]
pub struct Team {
    nodes: Vec<RobotNode<SimBackend>>,
    last_command: Vec<Option<Duration>>,
    board: PeerBoard,
    points: Vec<Vec2>,
    params: TeamParams,
    /// Ticks begun so far; the current tick is `ticks - 1`.
    ticks: u64,
    now: Duration,
}

fn seq_for(initial: u32, robot: usize) -> u32 {
    let r = u32::try_from(robot).unwrap_or(u32::MAX);
    initial.wrapping_add(r.wrapping_mul(0x1000_0000))
}

impl Team {
    /// A team with robot i at axle pose `starts[i]`, wheels stopped. With `rssi`, every robot
    /// reports per-peer readings from the model, its noise seeded by `(seed, i)`; without, the
    /// Telemetry carries no peers.
    pub fn new(starts: &[Pose], params: TeamParams, rssi: Option<(RssiModel, u64)>) -> Team {
        let board = PeerBoard::new();
        let nodes = starts
            .iter()
            .enumerate()
            .map(|(i, &initial)| {
                let id = u16::try_from(i).unwrap_or(u16::MAX - 1);
                let mut backend = SimBackend::new(SimConfig {
                    max_wheel: params.max_wheel,
                    initial,
                    ..SimConfig::default()
                });
                if let Some((model, seed)) = &rssi {
                    backend.set_rssi_source(rssi_source(
                        i,
                        board.clone(),
                        model.clone(),
                        params.projection_m,
                        rng_for(*seed, i, Stream::Rssi),
                    ));
                }
                let mut cfg = NodeConfig::new(id);
                cfg.timeout = params.timeout;
                cfg.max_wheel = params.max_wheel;
                cfg.telemetry_period = params.telemetry_period;
                cfg.heartbeat_period = params.heartbeat_period;
                cfg.initial_seq = seq_for(params.initial_seq, i);
                RobotNode::new(cfg, backend)
            })
            .collect::<Vec<_>>();
        let points = starts
            .iter()
            .map(|p| control_point(p, params.projection_m))
            .collect();
        Team {
            last_command: vec![None; nodes.len()],
            nodes,
            board,
            points,
            params,
            ticks: 0,
            now: Duration::ZERO,
        }
    }

    /// Switches every robot to protocol v2: robot i under `keys[i]`, sending in `session`.
    /// Robots without a key (fewer keys than robots) keep v1; the caller checks the count.
    pub fn authenticate(&mut self, keys: Vec<LinkKey>, session: u32) {
        let nodes = std::mem::take(&mut self.nodes);
        let mut keys = keys.into_iter();
        self.nodes = nodes
            .into_iter()
            .map(|node| match keys.next() {
                Some(key) => {
                    let cfg = *node.config();
                    RobotNode::authenticated(cfg, node.into_backend(), key, session)
                }
                None => node,
            })
            .collect();
    }

    /// Number of robots.
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// `true` for a team without robots.
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    /// The settings.
    pub fn params(&self) -> &TeamParams {
        &self.params
    }

    /// Simulated time of the current tick (0 before the first).
    pub fn now(&self) -> Duration {
        self.now
    }

    /// Simulated time of the next [`Team::begin_tick`].
    pub fn next_tick_time(&self) -> Duration {
        tick_time(self.params.period, self.ticks)
    }

    /// Ticks begun so far.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// Starts the next tick: integrates every robot to its time and publishes the control
    /// points. Returns the tick's time.
    pub fn begin_tick(&mut self) -> Duration {
        self.now = tick_time(self.params.period, self.ticks);
        self.ticks = self.ticks.saturating_add(1);
        let d = self.params.projection_m;
        for (node, point) in self.nodes.iter_mut().zip(self.points.iter_mut()) {
            // SimBackend::advance never fails; a failure would only leave the pose unchanged.
            let _ = node.backend_mut().advance(self.now);
            *point = control_point(&node.backend().pose(), d);
        }
        self.board.publish(&self.points);
        self.now
    }

    /// Hands one received datagram to robot `robot` at the current tick's time. Returns the
    /// kind acted upon, `None` if the robot dropped (and counted) it or there is no such robot.
    pub fn deliver(&mut self, robot: usize, datagram: &[u8]) -> Option<Kind> {
        let node = self.nodes.get_mut(robot)?;
        let kind = node.on_datagram(self.now, datagram);
        if kind == Some(Kind::Command)
            && let Some(slot) = self.last_command.get_mut(robot)
        {
            *slot = Some(self.now);
        }
        kind
    }

    /// Counts a datagram robot `robot` dropped because of its source address.
    pub fn count_foreign_source(&mut self, robot: usize) {
        if let Some(node) = self.nodes.get_mut(robot) {
            node.count_foreign_source();
        }
    }

    /// Ends the tick: every robot runs its watchdog and sends what is due; `send(i, bytes)`
    /// receives every datagram robot i sends to the base.
    pub fn end_tick(&mut self, send: &mut dyn FnMut(usize, &[u8])) {
        let now = self.now;
        for (i, node) in self.nodes.iter_mut().enumerate() {
            let mut f = |bytes: &[u8]| {
                send(i, bytes);
                Ok(())
            };
            node.on_tick(now, &mut f);
        }
    }

    /// Stops every robot's motors and lets it send its final Heartbeat (ShuttingDown).
    pub fn shutdown(&mut self, send: &mut dyn FnMut(usize, &[u8])) {
        let now = self.now;
        for (i, node) in self.nodes.iter_mut().enumerate() {
            let mut f = |bytes: &[u8]| {
                send(i, bytes);
                Ok(())
            };
            // SimBackend::stop never fails.
            let _ = node.shutdown(now, &mut f);
        }
    }

    /// Robot `robot`'s state, if it exists.
    pub fn status(&self, robot: usize) -> Option<RobotStatus> {
        let node = self.nodes.get(robot)?;
        let sim = node.backend();
        let pose = sim.pose();
        let wheels = sim.wheel_speeds();
        Some(RobotStatus {
            id: node.config().robot_id,
            pose,
            control_point: control_point(&pose, self.params.projection_m),
            wheels,
            stopped: !sim.is_moving(),
            since_command: self
                .last_command
                .get(robot)
                .copied()
                .flatten()
                .map(|t| self.now.saturating_sub(t)),
            state: node.state(),
            stats: *node.stats(),
        })
    }

    /// Every robot's state, replacing the contents of `out`.
    pub fn statuses(&self, out: &mut Vec<RobotStatus>) {
        out.clear();
        out.extend((0..self.nodes.len()).filter_map(|i| self.status(i)));
    }

    /// Every robot's control point at the current tick.
    pub fn control_points(&self) -> &[Vec2] {
        &self.points
    }
}

fn tick_time(period: Duration, tick: u64) -> Duration {
    let nanos = period.as_nanos().saturating_mul(u128::from(tick));
    Duration::from_nanos(u64::try_from(nanos).unwrap_or(u64::MAX))
}

#[cfg(test)]
mod tests {
    use super::*;
    use dcm_wire::{Command, Header, MAX_PACKET, Message, Packet, encode};

    fn command(robot: u16, seq: u32, left: i16, right: i16) -> Vec<u8> {
        let p = Packet::new(
            Header {
                robot_id: robot,
                flags: 0,
                seq,
                timestamp_us: 0,
            },
            Message::Command(Command {
                left,
                right,
                validity_ms: 0,
                stop: false,
                state_echo: None,
            }),
        );
        let mut buf = [0u8; MAX_PACKET];
        let n = encode(&p, &mut buf).unwrap();
        buf[..n].to_vec()
    }

    fn run_ticks(team: &mut Team, n: usize, inbox: &mut dyn FnMut(u64) -> Vec<(usize, Vec<u8>)>) {
        for _ in 0..n {
            let k = team.ticks();
            team.begin_tick();
            for (i, d) in inbox(k) {
                team.deliver(i, &d);
            }
            team.end_tick(&mut |_, _| {});
        }
    }

    /// Unicycle closed form, written from the ODE x' = v cos th, y' = v sin th, th' = w.
    fn arc(x0: f64, y0: f64, th0: f64, v: f64, w: f64, t: f64) -> (f64, f64, f64) {
        if w == 0.0 {
            return (x0 + v * t * th0.cos(), y0 + v * t * th0.sin(), th0);
        }
        let th = th0 + w * t;
        (
            x0 + v / w * (th.sin() - th0.sin()),
            y0 - v / w * (th.cos() - th0.cos()),
            th,
        )
    }

    #[test]
    fn constant_wheel_speeds_for_one_second_follow_the_exact_arc() {
        let unit = 0.6781e-3; // m/s per Khepera unit
        let axle = 0.1054;
        for &(l, r, th0) in &[
            (300i16, 500i16, 0.3f64),
            (400, 400, -2.0),
            (-250, 250, 1.0),
            (700, -100, 3.0),
        ] {
            let start = Pose {
                x: 1.5,
                y: -0.5,
                theta: th0,
            };
            let mut team = Team::new(&[start], TeamParams::default(), None);
            // A command every 50 ms keeps the watchdog fed for exactly 1 s of motion: the
            // first takes effect at tick 0 (t = 0), the motion is observed at tick 100.
            let mut seq = 0;
            run_ticks(&mut team, 101, &mut |k| {
                if k % 5 == 0 && k < 100 {
                    seq += 1;
                    vec![(0, command(0, seq, l, r))]
                } else {
                    vec![]
                }
            });
            let s = team.status(0).unwrap();
            assert_eq!(team.now(), Duration::from_secs(1));
            let (vl, vr) = (f64::from(l) * unit, f64::from(r) * unit);
            let (v, w) = ((vl + vr) / 2.0, (vr - vl) / axle);
            let (x, y, th) = arc(1.5, -0.5, th0, v, w, 1.0);
            assert!(
                (s.pose.x - x).abs() < 1e-9 && (s.pose.y - y).abs() < 1e-9,
                "{l} {r}: {:?} vs {x} {y}",
                s.pose
            );
            // Heading difference wrapped to (-pi, pi].
            let dth = (s.pose.theta - th + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            assert!(dth.abs() < 1e-9, "{} vs {th}", s.pose.theta);
            assert_eq!(s.wheels, (l, r));
            assert_eq!(s.stats.commands_applied, 20);
        }
    }

    #[test]
    fn watchdog_stops_after_the_timeout_to_the_tick() {
        let mut team = Team::new(
            &[Pose::default(), Pose::default()],
            TeamParams::default(),
            None,
        );
        run_ticks(&mut team, 40, &mut |k| {
            if k == 3 {
                vec![(0, command(0, 1, 200, 200)), (1, command(1, 7, 100, 100))]
            } else {
                vec![]
            }
        });
        // Tick 3 = 30 ms: commands accepted; the watchdog stops both at 30 + 250 = 280 ms,
        // i.e. at tick 28. After 40 ticks (t = 390 ms) both are stopped.
        let s0 = team.status(0).unwrap();
        assert!(s0.stopped);
        assert_eq!(s0.stats.watchdog_stops, 1);
        assert_eq!(s0.since_command, Some(Duration::from_millis(360)));
        // Distance covered: exactly 250 ms at 200 units.
        assert!(
            (s0.pose.x - 0.25 * 200.0 * 0.6781e-3).abs() < 1e-12,
            "{:?}",
            s0.pose
        );
        let s1 = team.status(1).unwrap();
        assert!((s1.pose.x - 0.25 * 100.0 * 0.6781e-3).abs() < 1e-12);
        // Wrong robot id is dropped and counted.
        team.begin_tick();
        assert_eq!(team.deliver(0, &command(1, 2, 100, 100)), None);
        assert_eq!(team.status(0).unwrap().stats.rx.wrong_robot, 1);
        assert_eq!(team.deliver(5, &command(5, 2, 100, 100)), None);
    }

    #[test]
    fn identical_inputs_give_identical_trajectories() {
        let run = || {
            let mut team = Team::new(
                &[
                    Pose {
                        x: 0.0,
                        y: 0.0,
                        theta: 0.5,
                    },
                    Pose {
                        x: 1.0,
                        y: 0.0,
                        theta: -1.0,
                    },
                ],
                TeamParams::default(),
                None,
            );
            let mut seq = 10;
            run_ticks(&mut team, 300, &mut |k| {
                seq += 1;
                let v = i16::try_from(k % 400).unwrap();
                if k % 3 == 0 {
                    vec![
                        (0, command(0, seq, v, 300 - v)),
                        (1, command(1, seq, -v, 2 * v)),
                    ]
                } else {
                    vec![]
                }
            });
            let mut out = vec![];
            team.statuses(&mut out);
            out.iter().map(|s| s.pose).collect::<Vec<_>>()
        };
        assert_eq!(run(), run());
    }

    #[test]
    fn telemetry_follows_its_period_and_reports_the_true_pose() {
        let start = Pose {
            x: 0.25,
            y: -1.0,
            theta: 0.75,
        };
        let mut team = Team::new(&[start], TeamParams::default(), None);
        let mut sent = vec![];
        for _ in 0..100 {
            team.begin_tick();
            let now = team.now();
            team.end_tick(&mut |i, b| sent.push((now, i, b.to_vec())));
        }
        let telemetry: Vec<_> = sent
            .iter()
            .filter_map(|(t, _, b)| match dcm_wire::decode(b).ok()?.message {
                Message::Telemetry(tm) => Some((*t, tm)),
                _ => None,
            })
            .collect();
        // 1 s at 20 Hz: ticks 0, 50, ..., 950 ms.
        assert_eq!(telemetry.len(), 20);
        assert_eq!(telemetry[1].0, Duration::from_millis(50));
        let tm = &telemetry[0].1;
        assert_eq!((tm.x_m, tm.y_m, tm.theta_rad), (0.25, -1.0, 0.75));
        assert!(tm.peers.is_empty());
    }
}
