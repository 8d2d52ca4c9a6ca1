//! The command gate: decides, once per loop iteration, whether the controller's newest
//! [`WheelCommands`] may drive the robots, and what each robot is sent. Pure: time is injected.
//!
//! A message drives the robots only if it is valid (magic, version, counts, mode), not from the
//! future, younger than the timeout, and in mode [`CommandMode::Normal`]; a robot is driven only
//! if the message names it exactly once without the STOP flag. In every other case the robot is
//! sent a Stop. This is the bridge's half of the guarantee "if the controller dies or stalls,
//! the robots stop within `command_timeout_ms` of the last fresh command" (plus one loop
//! period). The other half is the validity written into each Command packet: it never exceeds
//! the time left until the message expires, so a robot whose Stop packet is lost still stops
//! by its own watchdog at the same instant.
//!
//! The telemetry gate ([`TelemetryGate`]): the `[plausibility]` rules of the site
//! (`dcm_config::PoseGate`, `dcm_config::PlausibilityConfig::judge_reading`, shared with
//! ingest) applied by the bridge to every authenticated Telemetry before anything of it is
//! published to shared memory:
//! - the pose ([`TelemetryGate::update_pose`]): a pose further from the robot's last accepted
//!   pose than the Khepera IV's top speed allows (plus the stated margin and slack) is dropped,
//!   so it never replaces the last plausible one (which then ages into STALE as usual). A
//!   non-finite pose never gets here: the decoder drops it (`non_finite`). The bridge has no
//!   map (it links no world code), so "off the map" is ingest's gate;
//! - every RSSI reading ([`TelemetryGate::reading`]): outside
//!   `[rssi_min_dbm, rssi_max_dbm]`, stamped more than `max_future_ms` ahead or older than
//!   `max_reading_age_ms` (the wire's `age`) is dropped and never forwarded to ingest.
//!
//! Every drop is counted per robot and reason ([`GateCounts`], a fixed array: nothing is
//! allocated per packet); the counts are part of the bridge's counters and summary lines.
//! Ingest applies the same rules again (defence in depth, `dcm_ingest::gate`) before anything
//! is paired, logged or learned.

use dcm_config::{GateCounts, Implausible, PlausibilityConfig, PoseGate};
use dcm_msgs::{CommandMode, Message, RssiSample, WheelCommand, WheelCommands, command_flags};
use dcm_robot_model::{KheperaIv, RobotModel};
use dcm_wire::{StopReason, Telemetry};

use crate::pose::{Pose, PoseSource};

/// Stamps further than this in the future make a message invalid. Publisher and bridge share
/// `CLOCK_MONOTONIC`, and the bridge reads the clock after polling, so a correct stamp is never
/// ahead; the slack only covers clock-read ordering between cores.
pub const FUTURE_TOLERANCE_NS: u64 = 5_000_000;

const NS_PER_MS: u64 = 1_000_000;

/// Why a robot is sent a Stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum StopCause {
    /// No command message has arrived yet.
    NoCommands,
    /// The newest message is at least `command_timeout_ms` (or its own `valid_for_ms`) old:
    /// the controller died or stalled.
    Stale,
    /// The newest message fails validation (magic, version, counts, unknown mode).
    Invalid,
    /// The newest message's stamp lies in the future.
    FutureStamp,
    /// The controller asked for a stop of all robots ([`CommandMode::FallbackStop`]).
    FallbackStop,
    /// The controller is shutting down ([`CommandMode::ShutdownStop`]).
    ShutdownStop,
    /// A fresh message does not name this robot.
    NotNamed,
    /// A fresh message names this robot more than once.
    Duplicate,
    /// A fresh message sets the STOP flag for this robot.
    Flagged,
    /// The bridge is exiting.
    BridgeShutdown,
}

impl StopCause {
    /// Every cause, in counter order.
    pub const ALL: [StopCause; 10] = [
        StopCause::NoCommands,
        StopCause::Stale,
        StopCause::Invalid,
        StopCause::FutureStamp,
        StopCause::FallbackStop,
        StopCause::ShutdownStop,
        StopCause::NotNamed,
        StopCause::Duplicate,
        StopCause::Flagged,
        StopCause::BridgeShutdown,
    ];

    /// Number of causes.
    pub const COUNT: usize = Self::ALL.len();

    /// Position in [`StopCause::ALL`] (index of its counter).
    pub const fn index(self) -> usize {
        match self {
            StopCause::NoCommands => 0,
            StopCause::Stale => 1,
            StopCause::Invalid => 2,
            StopCause::FutureStamp => 3,
            StopCause::FallbackStop => 4,
            StopCause::ShutdownStop => 5,
            StopCause::NotNamed => 6,
            StopCause::Duplicate => 7,
            StopCause::Flagged => 8,
            StopCause::BridgeShutdown => 9,
        }
    }

    /// Short name for logs.
    pub const fn as_str(self) -> &'static str {
        match self {
            StopCause::NoCommands => "no_commands",
            StopCause::Stale => "stale",
            StopCause::Invalid => "invalid",
            StopCause::FutureStamp => "future_stamp",
            StopCause::FallbackStop => "fallback_stop",
            StopCause::ShutdownStop => "shutdown_stop",
            StopCause::NotNamed => "not_named",
            StopCause::Duplicate => "duplicate",
            StopCause::Flagged => "flagged",
            StopCause::BridgeShutdown => "bridge_shutdown",
        }
    }

    /// The reason byte of the Stop packet.
    pub const fn wire_reason(self) -> StopReason {
        match self {
            StopCause::ShutdownStop | StopCause::BridgeShutdown => StopReason::Shutdown,
            _ => StopReason::Safety,
        }
    }
}

/// What one robot is sent this iteration.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RobotAction {
    /// A Command packet.
    Drive {
        /// Left wheel speed (Khepera units).
        left: i16,
        /// Right wheel speed (Khepera units).
        right: i16,
        /// Validity written into the packet (ms, at least 1).
        validity_ms: u16,
        /// The Command's state echo: the low 8 bits of the command's
        /// [`WheelCommand::state_seq`] when it has one ([`command_flags::STATE_ECHO`]).
        state_echo: Option<u8>,
    },
    /// A Stop packet.
    Stop(StopCause),
}

/// The gate's verdict on the newest command message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GateDecision<'a> {
    /// The message may drive the robots until `deadline_ns`.
    Forward {
        /// The message's commands.
        cmds: &'a [WheelCommand],
        /// When the message expires (`CLOCK_MONOTONIC` ns).
        deadline_ns: u64,
        /// Most validity per packet (`bridge.command_validity_ms`; 0 = until the deadline).
        max_validity_ms: u16,
    },
    /// Every robot is stopped.
    StopAll(StopCause),
}

impl GateDecision<'_> {
    /// What robot `id` is sent at `now_ns`.
    pub fn action_for(&self, id: u16, now_ns: u64) -> RobotAction {
        let (cmds, deadline_ns, max_validity_ms) = match *self {
            GateDecision::StopAll(cause) => return RobotAction::Stop(cause),
            GateDecision::Forward {
                cmds,
                deadline_ns,
                max_validity_ms,
            } => (cmds, deadline_ns, max_validity_ms),
        };
        let mut named = cmds.iter().filter(|c| c.id == id);
        let Some(cmd) = named.next() else {
            return RobotAction::Stop(StopCause::NotNamed);
        };
        if named.next().is_some() {
            return RobotAction::Stop(StopCause::Duplicate);
        }
        if cmd.flags & command_flags::STOP != 0 {
            return RobotAction::Stop(StopCause::Flagged);
        }
        let left_ns = deadline_ns.saturating_sub(now_ns);
        if left_ns == 0 {
            return RobotAction::Stop(StopCause::Stale);
        }
        // Round up so the robot's deadline is not earlier than the message's by rounding; the
        // gate's own Stop covers the sub-millisecond remainder.
        let left_ms = u16::try_from(left_ns.div_ceil(NS_PER_MS)).unwrap_or(u16::MAX);
        let validity_ms = if max_validity_ms == 0 {
            left_ms
        } else {
            left_ms.min(max_validity_ms)
        }
        .max(1);
        RobotAction::Drive {
            left: cmd.left,
            right: cmd.right,
            validity_ms,
            // The wire carries the low 8 bits (PROTOCOL.md section 2.3).
            state_echo: cmd.state_seq().map(|s| (s & 0xFF) as u8),
        }
    }

    /// True when the message drives (some) robots.
    pub fn is_forward(&self) -> bool {
        matches!(self, GateDecision::Forward { .. })
    }
}

/// The gate's settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CommandGate {
    /// A message stops driving this long after its header stamp (ns).
    pub timeout_ns: u64,
    /// Most validity per Command packet (ms; 0 = until the message expires).
    pub max_validity_ms: u16,
}

impl CommandGate {
    /// A gate with `bridge.command_timeout_ms` and `bridge.command_validity_ms`.
    pub fn new(command_timeout_ms: u64, command_validity_ms: u16) -> Self {
        Self {
            timeout_ns: command_timeout_ms.saturating_mul(NS_PER_MS),
            max_validity_ms: command_validity_ms,
        }
    }

    /// Judges the newest command message at `now_ns`.
    ///
    /// The message expires at `stamp + min(timeout, valid_for_ms)`; at that instant and after,
    /// it is stale (so a message exactly `timeout` old already stops the robots).
    pub fn decide<'a>(&self, now_ns: u64, msg: Option<&'a WheelCommands>) -> GateDecision<'a> {
        let Some(msg) = msg else {
            return GateDecision::StopAll(StopCause::NoCommands);
        };
        if msg.validate().is_err() {
            return GateDecision::StopAll(StopCause::Invalid);
        }
        let stamp = msg.header.stamp_ns;
        if stamp > now_ns.saturating_add(FUTURE_TOLERANCE_NS) {
            return GateDecision::StopAll(StopCause::FutureStamp);
        }
        let own_ns = u64::from(msg.valid_for_ms).saturating_mul(NS_PER_MS);
        let deadline_ns = stamp.saturating_add(self.timeout_ns.min(own_ns));
        if now_ns >= deadline_ns {
            return GateDecision::StopAll(StopCause::Stale);
        }
        match msg.mode() {
            Ok(CommandMode::Normal) => {}
            Ok(CommandMode::FallbackStop) => {
                return GateDecision::StopAll(StopCause::FallbackStop);
            }
            Ok(CommandMode::ShutdownStop) => {
                return GateDecision::StopAll(StopCause::ShutdownStop);
            }
            Err(_) => return GateDecision::StopAll(StopCause::Invalid),
        }
        match msg.as_slice() {
            Ok(cmds) => GateDecision::Forward {
                cmds,
                deadline_ns,
                max_validity_ms: self.max_validity_ms,
            },
            Err(_) => GateDecision::StopAll(StopCause::Invalid),
        }
    }
}

/// The bridge's plausibility gate of poses and RSSI readings (see the module docs).
#[derive(Debug, Clone)]
pub struct TelemetryGate {
    poses: PoseGate,
    cfg: PlausibilityConfig,
    readings: GateCounts,
}

impl TelemetryGate {
    /// A gate for robot ids `0..n` with the site's `[plausibility]` settings and the Khepera
    /// IV's top speed.
    pub fn new(cfg: &PlausibilityConfig, n: usize) -> Self {
        Self {
            poses: PoseGate::new(cfg, n, KheperaIv.max_wheel_speed_m_s(), None),
            cfg: cfg.clone(),
            readings: GateCounts::default(),
        }
    }

    /// Judges robot `id`'s pose received at `rx_time_ns`; rejected poses are counted.
    pub fn pose(&mut self, id: u16, pose: &Pose, rx_time_ns: u64) -> Result<(), Implausible> {
        // A non-finite heading is judged (and counted) as a non-finite position.
        let (x, y) = if pose.theta.is_finite() {
            (pose.x, pose.y)
        } else {
            (f64::NAN, f64::NAN)
        };
        self.poses.check(id, pose.stamp_ns, x, y, rx_time_ns)
    }

    /// Hands robot `id`'s Telemetry (header sequence number `seq`), received at
    /// `rx_time_ns`, to `poses` if its pose passes [`TelemetryGate::pose`]; an implausible
    /// pose is counted and `poses` is left as it was.
    pub fn update_pose<P: PoseSource + ?Sized>(
        &mut self,
        poses: &mut P,
        id: u16,
        telemetry: &Telemetry,
        seq: u32,
        rx_time_ns: u64,
    ) -> Result<(), Implausible> {
        let pose = Pose {
            x: f64::from(telemetry.x_m),
            y: f64::from(telemetry.y_m),
            theta: f64::from(telemetry.theta_rad),
            stamp_ns: rx_time_ns,
            telemetry_seq: Some(seq),
        };
        self.pose(id, &pose, rx_time_ns)?;
        poses.update(id, telemetry, seq, rx_time_ns);
        Ok(())
    }

    /// Judges one RSSI sample at `now_ns`; rejected readings are counted under the reporting
    /// robot (`rx`).
    pub fn reading(&mut self, s: &RssiSample, now_ns: u64) -> Result<(), Implausible> {
        self.cfg.judge_reading(
            &mut self.readings,
            s.rx,
            f64::from(s.rssi_db),
            s.stamp_ns,
            now_ns,
        )
    }

    /// Poses dropped, per robot and reason.
    pub fn pose_counts(&self) -> &GateCounts {
        self.poses.counts()
    }

    /// Readings dropped, per reporting robot and reason.
    pub fn reading_counts(&self) -> &GateCounts {
        &self.readings
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dcm_msgs::{Header, MSG_VERSION};

    const MS: u64 = 1_000_000;
    const T0: u64 = 1_000 * MS;

    fn msg(stamp_ns: u64, mode: CommandMode, cmds: &[(u16, i16, i16, u16)]) -> Box<WheelCommands> {
        let mut b = Box::<WheelCommands>::new_uninit();
        WheelCommands::init_in_place(&mut b);
        // SAFETY: init_in_place initialised every field.
        let mut m = unsafe { b.assume_init() };
        m.header = Header::new(1, stamp_ns);
        m.valid_for_ms = 250;
        m.set_mode(mode);
        for &(id, left, right, flags) in cmds {
            m.push(WheelCommand {
                id,
                left,
                right,
                flags,
                state_seq: 0,
            })
            .unwrap();
        }
        m
    }

    fn gate() -> CommandGate {
        CommandGate::new(250, 250)
    }

    fn normal(stamp: u64) -> Box<WheelCommands> {
        msg(
            stamp,
            CommandMode::Normal,
            &[(0, 100, -100, 0), (1, 5, 6, 0)],
        )
    }

    #[test]
    fn no_message_stops() {
        assert_eq!(
            gate().decide(T0, None),
            GateDecision::StopAll(StopCause::NoCommands)
        );
    }

    #[test]
    fn fresh_message_drives_with_remaining_validity() {
        let m = normal(T0);
        let d = gate().decide(T0 + 10 * MS, Some(&m));
        // Oracle: 250 ms timeout - 10 ms age = 240 ms left.
        assert_eq!(
            d.action_for(0, T0 + 10 * MS),
            RobotAction::Drive {
                left: 100,
                right: -100,
                validity_ms: 240,
                state_echo: None
            }
        );
        assert_eq!(
            d.action_for(1, T0 + 10 * MS),
            RobotAction::Drive {
                left: 5,
                right: 6,
                validity_ms: 240,
                state_echo: None
            }
        );
        // Robot 2 is not in the message.
        assert_eq!(
            d.action_for(2, T0 + 10 * MS),
            RobotAction::Stop(StopCause::NotNamed)
        );
        // Brand new: validity capped by bridge.command_validity_ms.
        let g = CommandGate::new(250, 100);
        assert_eq!(
            g.decide(T0, Some(&m)).action_for(0, T0),
            RobotAction::Drive {
                left: 100,
                right: -100,
                validity_ms: 100,
                state_echo: None
            }
        );
    }

    #[test]
    fn boundary_at_the_timeout() {
        let m = normal(T0);
        // 1 ns before the timeout: still fresh, validity rounds up to 1 ms.
        let just_before = T0 + 250 * MS - 1;
        let d = gate().decide(just_before, Some(&m));
        assert!(d.is_forward());
        assert_eq!(
            d.action_for(0, just_before),
            RobotAction::Drive {
                left: 100,
                right: -100,
                validity_ms: 1,
                state_echo: None
            }
        );
        // Exactly at the timeout: stale.
        assert_eq!(
            gate().decide(T0 + 250 * MS, Some(&m)),
            GateDecision::StopAll(StopCause::Stale)
        );
        // Well past it: stale.
        assert_eq!(
            gate().decide(T0 + 10_000 * MS, Some(&m)),
            GateDecision::StopAll(StopCause::Stale)
        );
        // 249 ms old: fresh with 1 ms left.
        assert_eq!(
            gate()
                .decide(T0 + 249 * MS, Some(&m))
                .action_for(1, T0 + 249 * MS),
            RobotAction::Drive {
                left: 5,
                right: 6,
                validity_ms: 1,
                state_echo: None
            }
        );
    }

    #[test]
    fn message_validity_shorter_than_timeout_wins() {
        let mut m = normal(T0);
        m.valid_for_ms = 100;
        assert!(gate().decide(T0 + 99 * MS, Some(&m)).is_forward());
        assert_eq!(
            gate().decide(T0 + 100 * MS, Some(&m)),
            GateDecision::StopAll(StopCause::Stale)
        );
        // valid_for_ms = 0: expired at once.
        m.valid_for_ms = 0;
        assert_eq!(
            gate().decide(T0, Some(&m)),
            GateDecision::StopAll(StopCause::Stale)
        );
        // A longer own validity does not extend the bridge's timeout.
        m.valid_for_ms = 10_000;
        assert_eq!(
            gate().decide(T0 + 250 * MS, Some(&m)),
            GateDecision::StopAll(StopCause::Stale)
        );
    }

    #[test]
    fn stop_modes_stop_everyone() {
        for (mode, cause) in [
            (CommandMode::FallbackStop, StopCause::FallbackStop),
            (CommandMode::ShutdownStop, StopCause::ShutdownStop),
        ] {
            let m = msg(T0, mode, &[(0, 100, 100, 0)]);
            let d = gate().decide(T0, Some(&m));
            assert_eq!(d, GateDecision::StopAll(cause));
            assert_eq!(d.action_for(0, T0), RobotAction::Stop(cause));
        }
        assert_eq!(StopCause::ShutdownStop.wire_reason(), StopReason::Shutdown);
        assert_eq!(StopCause::Stale.wire_reason(), StopReason::Safety);
    }

    #[test]
    fn wrong_version_magic_mode_or_count_rejected() {
        let mut m = normal(T0);
        m.header.version = MSG_VERSION + 1;
        assert_eq!(
            gate().decide(T0, Some(&m)),
            GateDecision::StopAll(StopCause::Invalid)
        );
        let mut m = normal(T0);
        m.header.magic = 0;
        assert_eq!(
            gate().decide(T0, Some(&m)),
            GateDecision::StopAll(StopCause::Invalid)
        );
        let mut m = normal(T0);
        m.mode = 77;
        assert_eq!(
            gate().decide(T0, Some(&m)),
            GateDecision::StopAll(StopCause::Invalid)
        );
        let mut m = normal(T0);
        m.count = (dcm_msgs::MAX_ROBOTS + 1) as _;
        assert_eq!(
            gate().decide(T0, Some(&m)),
            GateDecision::StopAll(StopCause::Invalid)
        );
    }

    #[test]
    fn future_stamp_rejected_beyond_tolerance() {
        let m = normal(T0 + FUTURE_TOLERANCE_NS);
        assert!(gate().decide(T0, Some(&m)).is_forward());
        let m = normal(T0 + FUTURE_TOLERANCE_NS + 1);
        assert_eq!(
            gate().decide(T0, Some(&m)),
            GateDecision::StopAll(StopCause::FutureStamp)
        );
        // A stamp near u64::MAX does not overflow anything.
        let m = normal(u64::MAX);
        assert_eq!(
            gate().decide(T0, Some(&m)),
            GateDecision::StopAll(StopCause::FutureStamp)
        );
    }

    #[test]
    fn per_robot_flags_and_duplicates() {
        let m = msg(
            T0,
            CommandMode::Normal,
            &[
                (0, 100, 100, command_flags::STOP),
                (1, 1, 1, command_flags::SATURATED),
                (2, 1, 1, 0),
                (2, 2, 2, 0),
            ],
        );
        let d = gate().decide(T0, Some(&m));
        assert_eq!(d.action_for(0, T0), RobotAction::Stop(StopCause::Flagged));
        assert!(matches!(d.action_for(1, T0), RobotAction::Drive { .. }));
        assert_eq!(d.action_for(2, T0), RobotAction::Stop(StopCause::Duplicate));
        // Asked after the deadline (a slow iteration): stop, never a zero-validity command.
        assert_eq!(
            d.action_for(1, T0 + 300 * MS),
            RobotAction::Stop(StopCause::Stale)
        );
    }

    /// The Command's echo is the low byte of the state's sequence number, only with the
    /// STATE_ECHO flag; a stopped robot's echo goes nowhere (it gets a Stop packet).
    #[test]
    fn state_echo_is_the_low_byte_of_the_state_seq() {
        let mut m = msg(
            T0,
            CommandMode::Normal,
            &[
                (0, 10, 20, command_flags::STATE_ECHO),
                (
                    1,
                    10,
                    20,
                    command_flags::STATE_ECHO | command_flags::SATURATED,
                ),
                (2, 10, 20, 0),
                (3, 0, 0, command_flags::STOP | command_flags::STATE_ECHO),
            ],
        );
        for (c, seq) in m
            .as_mut_slice()
            .unwrap()
            .iter_mut()
            .zip([0x1234_56AB_u32, 0x100, 0xFF, 7])
        {
            c.state_seq = seq;
        }
        let d = gate().decide(T0, Some(&m));
        let echo = |id| match d.action_for(id, T0) {
            RobotAction::Drive { state_echo, .. } => Some(state_echo),
            RobotAction::Stop(_) => None,
        };
        assert_eq!(echo(0), Some(Some(0xAB)));
        assert_eq!(echo(1), Some(Some(0x00)));
        // Without the flag the field is not an echo, whatever it holds.
        assert_eq!(echo(2), Some(None));
        assert_eq!(d.action_for(3, T0), RobotAction::Stop(StopCause::Flagged));
    }

    #[test]
    fn zero_max_validity_means_until_the_deadline() {
        let m = normal(T0);
        let g = CommandGate::new(250, 0);
        assert_eq!(
            g.decide(T0 + 50 * MS, Some(&m)).action_for(0, T0 + 50 * MS),
            RobotAction::Drive {
                left: 100,
                right: -100,
                validity_ms: 200,
                state_echo: None
            }
        );
    }

    #[test]
    fn cause_indices_match_all() {
        for (i, c) in StopCause::ALL.iter().enumerate() {
            assert_eq!(c.index(), i, "{c:?}");
        }
    }

    mod telemetry {
        use super::super::*;
        use crate::pose::TelemetryPose;
        use proptest::prelude::*;

        const MS: u64 = 1_000_000;

        fn tele(x: f32, y: f32) -> Telemetry {
            Telemetry {
                x_m: x,
                y_m: y,
                theta_rad: 0.1,
                ..Telemetry::default()
            }
        }

        #[test]
        fn implausible_poses_never_replace_the_last_plausible_one() {
            let mut gate = TelemetryGate::new(&PlausibilityConfig::default(), 3);
            let mut p = TelemetryPose::new();
            let t0 = 10_000 * MS;
            assert_eq!(gate.update_pose(&mut p, 1, &tele(-2.0, 1.0), 1, t0), Ok(()));
            // 50 ms later, 5 m away: 100 m/s.
            assert_eq!(
                gate.update_pose(&mut p, 1, &tele(3.0, 1.0), 2, t0 + 50 * MS),
                Err(Implausible::Jump)
            );
            assert_eq!(p.pose(1).map(|q| q.x), Some(-2.0));
            // 50 ms later, 6 cm: fine.
            assert_eq!(
                gate.update_pose(&mut p, 1, &tele(-2.0, 1.06), 3, t0 + 100 * MS),
                Ok(())
            );
            assert_eq!(p.pose(1).map(|q| q.stamp_ns), Some(t0 + 100 * MS));
            // A non-finite heading is a non-finite pose.
            let mut nan = tele(-2.0, 1.06);
            nan.theta_rad = f32::NAN;
            assert_eq!(
                gate.update_pose(&mut p, 1, &nan, 4, t0 + 150 * MS),
                Err(Implausible::NonFinite)
            );
            assert_eq!(p.pose(1).map(|q| q.stamp_ns), Some(t0 + 100 * MS));
            assert_eq!(gate.pose_counts().get(1, Implausible::Jump), 1);
            assert_eq!(gate.pose_counts().get(1, Implausible::NonFinite), 1);
            assert_eq!(gate.pose_counts().total(), 2);
        }

        #[test]
        fn the_measured_rssi_attack_is_dropped() {
            let mut g = TelemetryGate::new(&PlausibilityConfig::default(), 3);
            let now = 10_000 * MS;
            let s = |rssi_db: f32, stamp_ns: u64| RssiSample {
                tx: 0,
                rx: 2,
                rssi_db,
                stamp_ns,
            };
            assert_eq!(g.reading(&s(3276.7, now), now), Err(Implausible::RssiRange));
            assert_eq!(
                g.reading(&s(-3276.8, now), now),
                Err(Implausible::RssiRange)
            );
            assert_eq!(g.reading(&s(-45.0, now), now), Ok(()));
            assert_eq!(
                g.reading(&s(-45.0, now + 200 * MS), now),
                Err(Implausible::Future)
            );
            assert_eq!(
                g.reading(&s(-45.0, now - 3000 * MS), now),
                Err(Implausible::TooOld)
            );
            assert_eq!(g.reading_counts().get(2, Implausible::RssiRange), 2);
            assert_eq!(g.reading_counts().total(), 4);
        }

        proptest! {
            #[test]
            fn every_wire_rssi_is_judged_by_the_range(ddbm in i16::MIN..=i16::MAX) {
                let mut g = TelemetryGate::new(&PlausibilityConfig::default(), 2);
                let rssi_db = f32::from(ddbm) / 10.0;
                let s = RssiSample { tx: 0, rx: 1, rssi_db, stamp_ns: 5 * MS };
                let ok = g.reading(&s, 5 * MS).is_ok();
                prop_assert_eq!(ok, (-1000..=0).contains(&ddbm));
                prop_assert_eq!(g.reading_counts().total(), u64::from(!ok));
            }

            #[test]
            fn a_pose_within_the_top_speed_is_accepted(
                dx in -1.0f64..1.0, dy in -1.0f64..1.0, dt_ms in 1u64..2000,
            ) {
                let c = PlausibilityConfig::default();
                let mut g = TelemetryGate::new(&c, 1);
                let t0 = 100_000 * MS;
                let p0 = Pose { x: -2.0, y: 1.0, theta: 0.0, stamp_ns: t0, telemetry_seq: None };
                prop_assert!(g.pose(0, &p0, t0).is_ok());
                let t1 = t0 + dt_ms * MS;
                let p1 = Pose { x: -2.0 + dx, y: 1.0 + dy, theta: 0.0, stamp_ns: t1, telemetry_seq: None };
                let d = dx.hypot(dy);
                let allowed = c.max_jump_m(KheperaIv.max_wheel_speed_m_s(), dt_ms * MS);
                prop_assert_eq!(g.pose(0, &p1, t1).is_ok(), d <= allowed);
            }
        }
    }
}
