//! Behaviour common to all payloads: init, validation, bounded accessors.

use core::mem::MaybeUninit;

use super::*;
use crate::MsgError;

/// A fresh message on the heap, initialised in place.
fn fresh<T: Message>() -> Box<T> {
    let mut b = Box::<T>::new_uninit();
    T::init_in_place(&mut b);
    // SAFETY: init_in_place initialised it.
    unsafe { b.assume_init() }
}

fn robot(id: u16) -> RobotState {
    RobotState {
        id,
        flags: robot_flags::ALIVE,
        telemetry_seq: 0,
        x: 1.0,
        y: 2.0,
        theta: 0.5,
        v: 0.1,
        w: 0.0,
        stamp_ns: 5,
    }
}

#[test]
fn init_in_place_gives_valid_empty_messages() {
    fn check<T: Message>() {
        let m = fresh::<T>();
        assert_eq!(m.validate(), Ok(()), "{}", T::KIND);
        assert_eq!(*m.header(), Header::new(0, 0));
    }
    check::<RobotStates>();
    check::<RssiBatch>();
    check::<WheelCommands>();
    check::<ModelSnapshot>();
    check::<TaskPlaces>();
    check::<ControllerStatus>();
}

#[test]
fn init_in_place_overwrites_garbage() {
    // A reused shared-memory chunk holds the previous message: init must reset counts.
    let mut slot = MaybeUninit::<RobotStates>::uninit();
    // SAFETY: writing bytes into MaybeUninit is always fine.
    unsafe {
        core::ptr::write_bytes(
            slot.as_mut_ptr().cast::<u8>(),
            0xAB,
            size_of::<RobotStates>(),
        )
    };
    let m = RobotStates::init_in_place(&mut slot);
    assert_eq!(m.count, 0);
    assert_eq!(m.validate(), Ok(()));
    assert_eq!(m.robots[63].x, 0.0);
}

#[test]
fn wrong_version_or_magic_rejected_for_every_message() {
    fn check<T: Message>() {
        let mut m = fresh::<T>();
        m.header_mut().version = MSG_VERSION + 1;
        assert_eq!(
            m.validate(),
            Err(MsgError::VersionMismatch {
                ours: MSG_VERSION,
                theirs: MSG_VERSION + 1
            }),
            "{}",
            T::KIND
        );
        m.header_mut().version = MSG_VERSION;
        m.header_mut().magic = MAGIC.swap_bytes();
        assert!(
            matches!(m.validate(), Err(MsgError::BadMagic { .. })),
            "{}",
            T::KIND
        );
    }
    check::<RobotStates>();
    check::<RssiBatch>();
    check::<WheelCommands>();
    check::<ModelSnapshot>();
    check::<TaskPlaces>();
    check::<ControllerStatus>();
}

#[test]
fn robot_states_bounded() {
    let mut m = fresh::<RobotStates>();
    m.push(robot(3)).unwrap();
    m.push(robot(9)).unwrap();
    assert_eq!(m.as_slice().unwrap().len(), 2);
    assert_eq!(m.find(9).unwrap().map(|r| r.id), Some(9));
    assert_eq!(m.find(4).unwrap(), None);
    assert!(m.as_slice().unwrap()[0].has(robot_flags::ALIVE));
    assert!(!m.as_slice().unwrap()[0].has(robot_flags::STALE));
    for k in 2..MAX_ROBOTS {
        m.push(robot(k as u16)).unwrap();
    }
    assert_eq!(
        m.push(robot(99)),
        Err(MsgError::Full {
            field: "RobotStates.robots",
            capacity: MAX_ROBOTS
        })
    );
    m.count = MAX_ROBOTS as u32 + 1;
    let err = MsgError::CountOverflow {
        field: "RobotStates.count",
        count: MAX_ROBOTS + 1,
        capacity: MAX_ROBOTS,
    };
    assert_eq!(m.as_slice().err(), Some(err.clone()));
    assert_eq!(m.as_mut_slice().err(), Some(err.clone()));
    assert_eq!(m.validate(), Err(err.clone()));
    assert_eq!(m.find(1).err(), Some(err.clone()));
    assert!(m.push(robot(1)).is_err());
    m.count = u32::MAX;
    assert!(m.as_slice().is_err());
    m.clear();
    assert_eq!(m.as_slice().unwrap().len(), 0);
}

#[test]
fn rssi_batch_bounded() {
    let mut m = fresh::<RssiBatch>();
    let s = RssiSample {
        tx: 1,
        rx: 2,
        rssi_db: -40.5,
        stamp_ns: 7,
    };
    for _ in 0..MAX_LINKS {
        m.push(s).unwrap();
    }
    assert!(matches!(m.push(s), Err(MsgError::Full { .. })));
    assert_eq!(m.as_slice().unwrap().len(), MAX_LINKS);
    m.as_mut_slice().unwrap()[0].rssi_db = -10.0;
    assert_eq!(m.samples[0].rssi_db, -10.0);
    m.count = MAX_LINKS as u32 + 1;
    assert!(matches!(m.validate(), Err(MsgError::CountOverflow { .. })));
    m.clear();
    assert_eq!(m.validate(), Ok(()));
}

#[test]
fn wheel_commands_mode_and_bounds() {
    let mut m = fresh::<WheelCommands>();
    assert_eq!(m.mode(), Ok(CommandMode::Normal));
    m.set_mode(CommandMode::ShutdownStop);
    assert_eq!(m.mode, 2);
    assert_eq!(m.mode(), Ok(CommandMode::ShutdownStop));
    m.push(WheelCommand {
        id: 1,
        left: 100,
        right: -100,
        flags: command_flags::SATURATED,
        state_seq: 0,
    })
    .unwrap();
    assert_eq!(m.as_slice().unwrap()[0].right, -100);
    m.mode = 3;
    assert_eq!(
        m.validate(),
        Err(MsgError::UnknownValue {
            field: "WheelCommands.mode",
            value: 3
        })
    );
    m.mode = 0;
    m.count = (MAX_ROBOTS + 1) as _;
    assert!(matches!(
        m.validate(),
        Err(MsgError::CountOverflow { count: 129, .. })
    ));
}

#[test]
fn wheel_commands_expiry() {
    let mut m = fresh::<WheelCommands>();
    m.header.stamp_ns = 1_000_000_000;
    m.valid_for_ms = 200;
    assert!(!m.expired(1_000_000_000));
    assert!(!m.expired(1_200_000_000));
    assert!(m.expired(1_200_000_001));
    assert!(!m.expired(0)); // stamp from the future
}

#[test]
fn wheel_unit_conversion() {
    // 1 unit = 0.6781 mm/s, so 0.1 m/s = 100 / 0.6781 = 147.47 -> 147 units.
    assert_eq!(WheelCommand::units_from_m_s(0.1), 147);
    assert_eq!(WheelCommand::units_from_m_s(-0.1), -147);
    assert_eq!(WheelCommand::units_from_m_s(1e9), i16::MAX);
    assert_eq!(WheelCommand::units_from_m_s(-1e9), i16::MIN);
    assert_eq!(WheelCommand::units_from_m_s(f64::NAN), 0);
    assert!((WheelCommand::m_s_from_units(147) - 0.0996807).abs() < 1e-7);
}

#[test]
fn wheel_units_are_the_robot_models() {
    use dcm_robot_model::{KheperaIv, RobotModel};
    let k = KheperaIv;
    assert_eq!(WHEEL_UNIT_MM_S, k.wheel_unit_mm_s());
    for u in -k.max_wheel_units()..=k.max_wheel_units() {
        assert_eq!(WheelCommand::m_s_from_units(u), k.m_s_from_units(u));
        assert_eq!(WheelCommand::units_from_m_s(k.m_s_from_units(u)), u);
    }
}

#[test]
fn task_places_bounded() {
    let mut m = fresh::<TaskPlaces>();
    m.push([1.0, 2.0]).unwrap();
    assert_eq!(m.as_slice().unwrap(), &[[1.0, 2.0]]);
    m.as_mut_slice().unwrap()[0] = [3.0, 4.0];
    assert_eq!(m.goals[0], [3.0, 4.0]);
    m.count = 1000;
    assert!(m.as_slice().is_err());
    assert!(m.validate().is_err());
}

#[test]
fn controller_status_tree_and_outcome() {
    let mut m = fresh::<ControllerStatus>();
    assert_eq!(m.outcome(), Ok(StepOutcome::Solved));
    m.set_outcome(StepOutcome::FallbackStop);
    assert_eq!(m.outcome, 2);
    m.push_edge([0, 1]).unwrap();
    m.push_edge([1, 2]).unwrap();
    assert_eq!(m.tree().unwrap(), &[[0, 1], [1, 2]]);
    m.tree_count = (MAX_ROBOTS + 1) as _;
    assert!(matches!(m.validate(), Err(MsgError::CountOverflow { .. })));
    m.tree_count = 0;
    m.outcome = 99;
    assert!(matches!(
        m.validate(),
        Err(MsgError::UnknownValue { value: 99, .. })
    ));
}
