//! Layout pins: every size, alignment and offset is computed by hand from the field list (the
//! arithmetic is written out), so an accidental layout change — a reordered field, a changed
//! type, new padding — fails here before two processes misread each other.

use core::mem::{align_of, offset_of, size_of};

use iceoryx2::prelude::ZeroCopySend;

use super::*;

#[test]
fn header_layout() {
    // magic u32 @0, version u32 @4, seq u64 @8, stamp_ns u64 @16: 4 + 4 + 8 + 8 = 24, no padding.
    assert_eq!(offset_of!(Header, magic), 0);
    assert_eq!(offset_of!(Header, version), 4);
    assert_eq!(offset_of!(Header, seq), 8);
    assert_eq!(offset_of!(Header, stamp_ns), 16);
    assert_eq!(size_of::<Header>(), 4 + 4 + 8 + 8);
    assert_eq!(align_of::<Header>(), 8);
}

#[test]
fn robot_states_layout() {
    // RobotState: id u16 @0, flags u16 @2, telemetry_seq u32 @4, then six 8-byte fields
    // @8..56.
    assert_eq!(offset_of!(RobotState, id), 0);
    assert_eq!(offset_of!(RobotState, flags), 2);
    assert_eq!(offset_of!(RobotState, telemetry_seq), 4);
    assert_eq!(offset_of!(RobotState, x), 8);
    assert_eq!(offset_of!(RobotState, y), 16);
    assert_eq!(offset_of!(RobotState, theta), 24);
    assert_eq!(offset_of!(RobotState, v), 32);
    assert_eq!(offset_of!(RobotState, w), 40);
    assert_eq!(offset_of!(RobotState, stamp_ns), 48);
    assert_eq!(size_of::<RobotState>(), 2 + 2 + 4 + 6 * 8);
    assert_eq!(align_of::<RobotState>(), 8);

    // RobotStates: header 24, count u32 @24, _reserved u32 @28, robots @32: 128 x 56 = 7168.
    assert_eq!(offset_of!(RobotStates, header), 0);
    assert_eq!(offset_of!(RobotStates, count), 24);
    assert_eq!(offset_of!(RobotStates, _reserved), 28);
    assert_eq!(offset_of!(RobotStates, robots), 32);
    assert_eq!(size_of::<RobotStates>(), 32 + 128 * 56);
    assert_eq!(size_of::<RobotStates>(), 7200);
    assert_eq!(align_of::<RobotStates>(), 8);
}

#[test]
fn rssi_layout() {
    // RssiSample: tx u16 @0, rx u16 @2, rssi_db f32 @4, stamp_ns u64 @8 = 16, no padding.
    assert_eq!(offset_of!(RssiSample, tx), 0);
    assert_eq!(offset_of!(RssiSample, rx), 2);
    assert_eq!(offset_of!(RssiSample, rssi_db), 4);
    assert_eq!(offset_of!(RssiSample, stamp_ns), 8);
    assert_eq!(size_of::<RssiSample>(), 2 + 2 + 4 + 8);
    assert_eq!(align_of::<RssiSample>(), 8);

    // RssiBatch: header 24, count @24, _reserved @28, samples @32: 128 * 127 = 16256 links x 16.
    assert_eq!(MAX_LINKS, 16_256);
    assert_eq!(offset_of!(RssiBatch, header), 0);
    assert_eq!(offset_of!(RssiBatch, count), 24);
    assert_eq!(offset_of!(RssiBatch, _reserved), 28);
    assert_eq!(offset_of!(RssiBatch, samples), 32);
    assert_eq!(size_of::<RssiBatch>(), 32 + 16_256 * 16);
    assert_eq!(size_of::<RssiBatch>(), 260_128);
}

#[test]
fn wheel_commands_layout() {
    // WheelCommand: four 2-byte fields, then state_seq u32 @8 = 12, align 4.
    assert_eq!(offset_of!(WheelCommand, id), 0);
    assert_eq!(offset_of!(WheelCommand, left), 2);
    assert_eq!(offset_of!(WheelCommand, right), 4);
    assert_eq!(offset_of!(WheelCommand, flags), 6);
    assert_eq!(offset_of!(WheelCommand, state_seq), 8);
    assert_eq!(size_of::<WheelCommand>(), 12);
    assert_eq!(align_of::<WheelCommand>(), 4);

    // WheelCommands: header 24, count @24, valid_for_ms @28, mode @32, _reserved @36,
    // cmds @40: 128 x 12 = 1536 -> 1576 (a multiple of 8: no tail padding).
    assert_eq!(offset_of!(WheelCommands, header), 0);
    assert_eq!(offset_of!(WheelCommands, count), 24);
    assert_eq!(offset_of!(WheelCommands, valid_for_ms), 28);
    assert_eq!(offset_of!(WheelCommands, mode), 32);
    assert_eq!(offset_of!(WheelCommands, _reserved), 36);
    assert_eq!(offset_of!(WheelCommands, cmds), 40);
    assert_eq!(size_of::<WheelCommands>(), 40 + 128 * 12);
    assert_eq!(size_of::<WheelCommands>(), 1576);
    assert_eq!(align_of::<WheelCommands>(), 8);
}

#[test]
fn model_snapshot_layout() {
    // header 24, q u32 @24, barrier_kind u32 @28, six 8-byte scalars @32..80,
    // x @80: 2000 x 4 x 8 = 64000 -> alpha @64080: 2000 x 8 = 16000 -> chol @80080:
    // 2000 x 2001 / 2 = 2_001_000 entries x 8 = 16_008_000 -> end 16_088_080.
    assert_eq!(offset_of!(ModelSnapshot, header), 0);
    assert_eq!(offset_of!(ModelSnapshot, q), 24);
    assert_eq!(offset_of!(ModelSnapshot, barrier_kind), 28);
    assert_eq!(offset_of!(ModelSnapshot, sigma_f), 32);
    assert_eq!(offset_of!(ModelSnapshot, length), 40);
    assert_eq!(offset_of!(ModelSnapshot, eps), 48);
    assert_eq!(offset_of!(ModelSnapshot, barrier_beta), 56);
    assert_eq!(offset_of!(ModelSnapshot, barrier_margin), 64);
    assert_eq!(offset_of!(ModelSnapshot, samples_total), 72);
    assert_eq!(offset_of!(ModelSnapshot, x), 80);
    assert_eq!(offset_of!(ModelSnapshot, alpha), 80 + 2000 * 4 * 8);
    assert_eq!(
        offset_of!(ModelSnapshot, chol),
        80 + 2000 * 4 * 8 + 2000 * 8
    );
    assert_eq!(CHOL_LEN, 2_001_000);
    assert_eq!(
        size_of::<ModelSnapshot>(),
        80 + 2000 * 4 * 8 + 2000 * 8 + 2_001_000 * 8
    );
    assert_eq!(size_of::<ModelSnapshot>(), 16_088_080);
    assert_eq!(align_of::<ModelSnapshot>(), 8);
    // `chol` is the last field: init_in_place zeroes everything before it.
    assert_eq!(
        offset_of!(ModelSnapshot, chol) + CHOL_LEN * 8,
        size_of::<ModelSnapshot>()
    );
}

#[test]
fn task_places_layout() {
    // header 24, count @24, _reserved @28, goals @32: 128 x 2 x 8 = 2048 -> 2080.
    assert_eq!(offset_of!(TaskPlaces, header), 0);
    assert_eq!(offset_of!(TaskPlaces, count), 24);
    assert_eq!(offset_of!(TaskPlaces, _reserved), 28);
    assert_eq!(offset_of!(TaskPlaces, goals), 32);
    assert_eq!(size_of::<TaskPlaces>(), 32 + 128 * 2 * 8);
    assert_eq!(size_of::<TaskPlaces>(), 2080);
}

#[test]
fn controller_status_layout() {
    // header 24, five u64 @24..64, model_age_ms u32 @64, tree_count u32 @68,
    // tree @72: 128 x 2 x 2 = 512 -> 584, last_step_us @584, outcome @588 -> 592.
    assert_eq!(offset_of!(ControllerStatus, header), 0);
    assert_eq!(offset_of!(ControllerStatus, tick), 24);
    assert_eq!(offset_of!(ControllerStatus, deadline_misses), 32);
    assert_eq!(offset_of!(ControllerStatus, qp_failures), 40);
    assert_eq!(offset_of!(ControllerStatus, recoveries), 48);
    assert_eq!(offset_of!(ControllerStatus, model_seq), 56);
    assert_eq!(offset_of!(ControllerStatus, model_age_ms), 64);
    assert_eq!(offset_of!(ControllerStatus, tree_count), 68);
    assert_eq!(offset_of!(ControllerStatus, tree), 72);
    assert_eq!(offset_of!(ControllerStatus, last_step_us), 72 + 128 * 2 * 2);
    assert_eq!(offset_of!(ControllerStatus, outcome), 72 + 128 * 2 * 2 + 4);
    // now_ns @592, states_seq @600, perturbation @608, min_tree_h @616, slack @624,
    // tree_h @632: 128 x 2 x 4 = 1024 -> 1656, flags @1656, gp_size @1660, rssi_seq @1664,
    // rssi_batches @1672 -> 1680.
    assert_eq!(offset_of!(ControllerStatus, now_ns), 592);
    assert_eq!(offset_of!(ControllerStatus, states_seq), 600);
    assert_eq!(offset_of!(ControllerStatus, perturbation), 608);
    assert_eq!(offset_of!(ControllerStatus, min_tree_h), 616);
    assert_eq!(offset_of!(ControllerStatus, slack), 624);
    assert_eq!(offset_of!(ControllerStatus, tree_h), 632);
    assert_eq!(offset_of!(ControllerStatus, flags), 1656);
    assert_eq!(offset_of!(ControllerStatus, gp_size), 1660);
    assert_eq!(offset_of!(ControllerStatus, rssi_seq), 1664);
    assert_eq!(offset_of!(ControllerStatus, rssi_batches), 1672);
    assert_eq!(
        size_of::<ControllerStatus>(),
        72 + 512 + 4 + 4 + 5 * 8 + 1024 + 4 + 4 + 2 * 8
    );
    assert_eq!(size_of::<ControllerStatus>(), 1680);
}

#[test]
fn no_hidden_padding() {
    // Sum of the field sizes equals the struct size for every payload: no compiler padding.
    assert_eq!(size_of::<Header>(), 4 + 4 + 8 + 8);
    assert_eq!(size_of::<RobotState>(), 2 + 2 + 4 + 8 * 6);
    assert_eq!(size_of::<WheelCommand>(), 2 * 4 + 4);
    assert_eq!(
        size_of::<RobotStates>(),
        24 + 4 + 4 + size_of::<[RobotState; 128]>()
    );
    assert_eq!(
        size_of::<RssiBatch>(),
        24 + 4 + 4 + size_of::<[RssiSample; 16_256]>()
    );
    assert_eq!(
        size_of::<WheelCommands>(),
        24 + 4 * 4 + size_of::<[WheelCommand; 128]>()
    );
    assert_eq!(size_of::<TaskPlaces>(), 24 + 4 + 4 + 128 * 16);
    assert_eq!(
        size_of::<ControllerStatus>(),
        24 + 5 * 8 + 4 + 4 + 512 + 4 + 4 + 5 * 8 + 1024 + 4 + 4 + 2 * 8
    );
    assert_eq!(
        size_of::<ModelSnapshot>(),
        24 + 4 + 4 + 6 * 8 + 2000 * 32 + 2000 * 8 + CHOL_LEN * 8
    );
}

/// The iceoryx2 type name of `T`.
fn type_name<T: ZeroCopySend>() -> &'static str {
    // SAFETY: type_name only returns the string given to #[type_name].
    unsafe { <T as ZeroCopySend>::type_name() }
}

#[test]
fn type_names_carry_the_version() {
    let prefix = format!("dcm::v{MSG_VERSION}::");
    let names = [
        (type_name::<Header>(), "Header"),
        (type_name::<RobotState>(), "RobotState"),
        (type_name::<RobotStates>(), "RobotStates"),
        (type_name::<RssiSample>(), "RssiSample"),
        (type_name::<RssiBatch>(), "RssiBatch"),
        (type_name::<WheelCommand>(), "WheelCommand"),
        (type_name::<WheelCommands>(), "WheelCommands"),
        (type_name::<ModelSnapshot>(), "ModelSnapshot"),
        (type_name::<TaskPlaces>(), "TaskPlaces"),
        (type_name::<ControllerStatus>(), "ControllerStatus"),
    ];
    for (name, ty) in names {
        assert_eq!(name, format!("{prefix}{ty}"));
    }
}
