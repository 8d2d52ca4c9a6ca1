//! Wheel commands: [`WheelCommands`] (published by the controller, forwarded by the bridge).

use iceoryx2::prelude::*;

use dcm_robot_model::{KheperaIv, RobotModel};

use super::{Header, MAX_ROBOTS, bounded, bounded_mut, push_bounded, zeroable_message};
use crate::MsgError;

/// Bits of [`WheelCommand::flags`].
pub mod command_flags {
    /// This robot must stop (its `left` / `right` are zero).
    pub const STOP: u16 = 1 << 0;
    /// The controller clipped this command to the actuator limits.
    pub const SATURATED: u16 = 1 << 1;
    /// [`super::WheelCommand::state_seq`] is valid: the command was computed from the robot's
    /// state whose [`crate::RobotState::telemetry_seq`] it holds (the bridge echoes its low 8
    /// bits in the Command packet, `docs/PROTOCOL.md` section 2.3).
    pub const STATE_ECHO: u16 = 1 << 2;
}

/// What a [`WheelCommands`] message means as a whole.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum CommandMode {
    /// Regular output of the controller.
    Normal = 0,
    /// The controller could not produce a safe command (QP failure, stale data): stop all.
    FallbackStop = 1,
    /// The controller is shutting down: stop all.
    ShutdownStop = 2,
}

impl TryFrom<u32> for CommandMode {
    type Error = MsgError;

    fn try_from(value: u32) -> Result<Self, MsgError> {
        match value {
            0 => Ok(Self::Normal),
            1 => Ok(Self::FallbackStop),
            2 => Ok(Self::ShutdownStop),
            _ => Err(MsgError::UnknownValue {
                field: "WheelCommands.mode",
                value,
            }),
        }
    }
}

/// One robot's wheel speeds in Khepera units (1 unit = [`super::WHEEL_UNIT_MM_S`] mm/s; 12
/// bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("dcm::v1::WheelCommand")]
pub struct WheelCommand {
    /// Robot id.
    pub id: u16,
    /// Left wheel speed (units).
    pub left: i16,
    /// Right wheel speed (units).
    pub right: i16,
    /// [`command_flags`] bits.
    pub flags: u16,
    /// The [`crate::RobotState::telemetry_seq`] of the state this command was computed from,
    /// valid when [`command_flags::STATE_ECHO`] is set (zero otherwise: a stop, or a robot
    /// held at its last pose).
    pub state_seq: u32,
}

impl WheelCommand {
    /// [`WheelCommand::state_seq`] if [`command_flags::STATE_ECHO`] is set.
    pub fn state_seq(&self) -> Option<u32> {
        (self.flags & command_flags::STATE_ECHO != 0).then_some(self.state_seq)
    }

    /// Converts a wheel speed in m/s to Khepera units ([`RobotModel::units_from_m_s`] of
    /// [`KheperaIv`]): rounded to the nearest unit, saturated to the `i16` range; NaN becomes 0.
    pub fn units_from_m_s(speed_m_s: f64) -> i16 {
        let units = KheperaIv.units_from_m_s(speed_m_s).round();
        if units.is_nan() {
            0
        } else {
            // `as` saturates float-to-int conversions.
            units as i16
        }
    }

    /// Converts Khepera units to m/s ([`RobotModel::m_s_from_units`] of [`KheperaIv`]).
    pub fn m_s_from_units(units: i16) -> f64 {
        KheperaIv.m_s_from_units(units)
    }
}

/// Wheel commands for all robots (1576 bytes). Service [`crate::services::COMMANDS`].
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("dcm::v1::WheelCommands")]
pub struct WheelCommands {
    /// Magic, version, sequence, publish time.
    pub header: Header,
    /// Number of valid entries at the start of `cmds`.
    pub count: u32,
    /// The commands expire this many milliseconds after `header.stamp_ns`; a consumer must stop
    /// the robots when no newer message arrived by then.
    pub valid_for_ms: u32,
    /// A [`CommandMode`] as `u32`; read it with [`WheelCommands::mode`].
    pub mode: u32,
    /// Padding, always zero.
    pub _reserved: u32,
    /// The commands; only the first `count` are valid.
    pub cmds: [WheelCommand; MAX_ROBOTS],
}

zeroable_message!(WheelCommands, "WheelCommands");

impl WheelCommands {
    /// The valid commands, or [`MsgError::CountOverflow`] if `count` exceeds [`MAX_ROBOTS`].
    pub fn as_slice(&self) -> Result<&[WheelCommand], MsgError> {
        bounded("WheelCommands.count", self.count, &self.cmds)
    }

    /// The valid commands, mutable.
    pub fn as_mut_slice(&mut self) -> Result<&mut [WheelCommand], MsgError> {
        bounded_mut("WheelCommands.count", self.count, &mut self.cmds)
    }

    /// Appends a command; [`MsgError::Full`] when [`MAX_ROBOTS`] are present.
    pub fn push(&mut self, cmd: WheelCommand) -> Result<(), MsgError> {
        push_bounded("WheelCommands.cmds", &mut self.count, &mut self.cmds, cmd)
    }

    /// Removes all commands.
    pub fn clear(&mut self) {
        self.count = 0;
    }

    /// The decoded mode, or [`MsgError::UnknownValue`].
    pub fn mode(&self) -> Result<CommandMode, MsgError> {
        CommandMode::try_from(self.mode)
    }

    /// Sets the mode.
    pub fn set_mode(&mut self, mode: CommandMode) {
        self.mode = mode as u32;
    }

    /// True when the commands have expired at `now_ns`: older than `valid_for_ms` after the
    /// header stamp. A stamp from the future is not expired.
    pub fn expired(&self, now_ns: u64) -> bool {
        let valid_ns = u64::from(self.valid_for_ms).saturating_mul(1_000_000);
        crate::age_ns(self.header.stamp_ns, now_ns) > valid_ns
    }

    fn check_counts(&self) -> Result<(), MsgError> {
        self.mode()?;
        self.as_slice().map(|_| ())
    }
}
