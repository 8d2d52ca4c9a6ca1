//! Filling the outgoing messages in place (into the loaned shared memory) from a
//! [`TickOutput`].

use dcm_msgs::{CommandMode, ControllerStatus, MsgError, StepOutcome, WheelCommands, status_flags};

use crate::tick::{StopReason, TickCounters, TickOutput};
use dcm_core::qp::QpOutcome;

/// Writes the commands of `out` (mode, validity, one entry per robot).
pub fn fill_commands(
    m: &mut WheelCommands,
    out: &TickOutput,
    valid_for_ms: u32,
) -> Result<(), MsgError> {
    m.clear();
    m.set_mode(out.mode);
    m.valid_for_ms = valid_for_ms;
    for c in &out.commands {
        m.push(*c)?;
    }
    Ok(())
}

/// Writes a stop of every robot `ids` with `mode` (used at shutdown).
pub fn fill_stop(
    m: &mut WheelCommands,
    ids: &[u16],
    mode: CommandMode,
    valid_for_ms: u32,
) -> Result<(), MsgError> {
    m.clear();
    m.set_mode(mode);
    m.valid_for_ms = valid_for_ms;
    for &id in ids {
        m.push(crate::tick::stop_command(id))?;
    }
    Ok(())
}

/// Writes the controller status.
pub fn fill_status(
    m: &mut ControllerStatus,
    counters: &TickCounters,
    out: &TickOutput,
    outcome: StepOutcome,
) -> Result<(), MsgError> {
    m.tick = counters.ticks;
    m.deadline_misses = counters.deadline_misses;
    m.qp_failures = counters.qp_failures;
    m.recoveries = counters.recoveries;
    m.model_seq = out.model_seq;
    m.model_age_ms = out.model_age_ms;
    m.tree_count = 0;
    for e in &out.tree {
        m.push_edge(*e)?;
    }
    m.last_step_us = out.work_us;
    m.set_outcome(outcome);
    m.now_ns = out.now_ns;
    m.states_seq = out.states_seq;
    m.perturbation = out.perturbation;
    m.min_tree_h = out.min_tree_h;
    m.slack = out.slack;
    m.tree_h = [[f32::NAN; 2]; dcm_msgs::MAX_ROBOTS];
    for (dst, h) in m.tree_h.iter_mut().zip(&out.tree_h) {
        *dst = [h[0] as f32, h[1] as f32];
    }
    m.flags = (if out.warming_up {
        status_flags::WARMING_UP
    } else {
        0
    }) | (if out.task_held {
        status_flags::TASK_HELD
    } else {
        0
    }) | match out.stop {
        Some(StopReason::Deadline { .. }) => status_flags::DEADLINE_OVERRUN,
        Some(StopReason::Qp(QpOutcome::Timeout)) => status_flags::QP_TIME_LIMIT,
        _ => 0,
    };
    m.gp_size = u32::try_from(out.gp_size).unwrap_or(u32::MAX);
    m.rssi_seq = out.rssi_seq;
    m.rssi_batches = out.rssi_batches;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use dcm_msgs::{Message, command_flags};
    use std::mem::MaybeUninit;

    #[test]
    fn messages_carry_the_output() {
        let mut out = TickOutput::new(&[0, 1, 2]);
        out.mode = CommandMode::Normal;
        out.commands[1].left = 12;
        out.commands[1].flags = 0;
        out.tree.push([0, 1]);
        out.tree.push([1, 2]);
        out.model_seq = 7;
        out.model_age_ms = 40;
        out.work_us = 1234;
        out.now_ns = 99;
        out.states_seq = 5;
        out.rssi_seq = 11;
        out.rssi_batches = 4;
        out.tree_h = vec![[1.5, -0.25], [3.0, 2.0]];
        out.min_tree_h = -0.25;
        out.perturbation = 0.125;
        out.task_held = true;

        let mut slot = MaybeUninit::<WheelCommands>::uninit();
        let m = WheelCommands::init_in_place(&mut slot);
        fill_commands(m, &out, 250).unwrap();
        assert_eq!(m.validate(), Ok(()));
        assert_eq!(m.mode(), Ok(CommandMode::Normal));
        assert_eq!(m.valid_for_ms, 250);
        let cmds = m.as_slice().unwrap();
        assert_eq!(cmds.len(), 3);
        assert_eq!((cmds[1].id, cmds[1].left, cmds[1].flags), (1, 12, 0));
        assert_eq!(cmds[2].flags, command_flags::STOP);

        fill_stop(m, &[0, 1, 2], CommandMode::ShutdownStop, 250).unwrap();
        assert_eq!(m.mode(), Ok(CommandMode::ShutdownStop));
        assert!(
            m.as_slice()
                .unwrap()
                .iter()
                .all(|c| c.left == 0 && c.right == 0 && c.flags == command_flags::STOP)
        );

        let counters = TickCounters {
            ticks: 9,
            deadline_misses: 1,
            qp_failures: 2,
            recoveries: 3,
            ..TickCounters::default()
        };
        let mut slot = MaybeUninit::<ControllerStatus>::uninit();
        let s = ControllerStatus::init_in_place(&mut slot);
        fill_status(s, &counters, &out, StepOutcome::Recovered).unwrap();
        assert_eq!(s.validate(), Ok(()));
        assert_eq!(
            (s.tick, s.deadline_misses, s.qp_failures, s.recoveries),
            (9, 1, 2, 3)
        );
        assert_eq!((s.model_seq, s.model_age_ms, s.last_step_us), (7, 40, 1234));
        assert_eq!(s.tree().unwrap(), &[[0, 1], [1, 2]]);
        assert_eq!(s.outcome(), Ok(StepOutcome::Recovered));
        assert_eq!((s.now_ns, s.states_seq), (99, 5));
        assert_eq!((s.rssi_seq, s.rssi_batches), (11, 4));
        assert_eq!(s.tree_h[..2], [[1.5, -0.25], [3.0, 2.0]]);
        assert!(s.tree_h[2][0].is_nan());
        assert_eq!((s.min_tree_h, s.perturbation), (-0.25, 0.125));
        assert_eq!(s.flags, status_flags::TASK_HELD);

        // A stop by a clock is named in the flags (a replay stops the same tick).
        out.task_held = false;
        out.set_stop(
            StepOutcome::FallbackStop,
            StopReason::Deadline { elapsed_us: 9 },
        );
        fill_status(s, &counters, &out, out.outcome).unwrap();
        assert_eq!(s.flags, status_flags::DEADLINE_OVERRUN);
        out.set_stop(
            StepOutcome::FallbackStop,
            StopReason::Qp(QpOutcome::Timeout),
        );
        fill_status(s, &counters, &out, out.outcome).unwrap();
        assert_eq!(s.flags, status_flags::QP_TIME_LIMIT);
        out.set_stop(
            StepOutcome::FallbackStop,
            StopReason::Qp(QpOutcome::Infeasible),
        );
        fill_status(s, &counters, &out, out.outcome).unwrap();
        assert_eq!(s.flags, 0);
    }
}
