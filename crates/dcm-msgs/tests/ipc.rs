//! Real iceoryx2 round trips inside one test process. Every test uses its own service prefix
//! (process id + counter), so tests can run in parallel and next to a live stack.

use std::time::{Duration, Instant};

use dcm_msgs::ports::{DcmNode, Qos, Topic};
use dcm_msgs::services::unique_prefix;
use dcm_msgs::*;

fn node(tag: &str) -> DcmNode {
    DcmNode::new(tag, &unique_prefix(tag)).expect("node")
}

fn robot(id: u16, x: f64) -> RobotState {
    RobotState {
        id,
        flags: robot_flags::ALIVE | robot_flags::ENABLED,
        telemetry_seq: 0,
        x,
        y: -x,
        theta: 0.25,
        v: 0.05,
        w: -0.5,
        stamp_ns: 1234,
    }
}

/// An arbitrary, recognisable lower-triangular entry.
fn entry(i: usize, j: usize, salt: f64) -> f64 {
    salt + (i * 4096 + j) as f64 * 1e-3
}

#[test]
fn robot_states_round_trip() {
    let n = node("states");
    let mut out = n.outbox::<RobotStates>().unwrap();
    let mut latest = n.latest::<RobotStates>().unwrap();
    assert!(!latest.poll().unwrap());
    assert!(latest.get().is_none());

    let before = monotonic_ns();
    let receivers = out
        .publish_in_place(|m| {
            m.push(robot(1, 0.5))?;
            m.push(robot(7, 1.5))
        })
        .unwrap();
    assert_eq!(receivers, 1);
    assert!(latest.poll().unwrap());
    let got = latest.get().unwrap();
    assert_eq!(got.header.seq, 1);
    assert!(got.header.stamp_ns >= before && got.header.stamp_ns <= monotonic_ns());
    let robots = got.as_slice().unwrap();
    assert_eq!(robots, &[robot(1, 0.5), robot(7, 1.5)]);
    assert_eq!(latest.accepted(), 1);
    assert_eq!(latest.rejected(), 0);
}

#[test]
fn latest_keeps_only_the_newest() {
    let n = node("newest");
    let mut out = n.outbox::<RobotStates>().unwrap();
    let mut latest = n.latest::<RobotStates>().unwrap();
    for k in 0..5 {
        out.publish_in_place(|m| m.push(robot(k, f64::from(k))))
            .unwrap();
    }
    assert_eq!(out.next_seq(), 6);
    assert!(latest.poll().unwrap());
    let got = latest.get().unwrap();
    assert_eq!(got.header.seq, 5);
    assert_eq!(got.as_slice().unwrap()[0].id, 4);
    // The queue holds 2 (safe overflow dropped the older ones): both seen, the newest kept.
    assert_eq!(latest.accepted(), Qos::STATES.buffer_size as u64);
    // Nothing new: the kept message stays.
    assert!(!latest.poll().unwrap());
    assert_eq!(latest.get().unwrap().header.seq, 5);
    latest.clear();
    assert!(latest.get().is_none());
}

#[test]
fn publish_copy_replaces_the_header() {
    let n = node("copy");
    let mut out = n.outbox::<WheelCommands>().unwrap();
    let mut latest = n.latest::<WheelCommands>().unwrap();
    let mut boxed = Box::<WheelCommands>::new_uninit();
    let cmds = WheelCommands::init_in_place(&mut boxed);
    cmds.valid_for_ms = 200;
    cmds.set_mode(CommandMode::FallbackStop);
    cmds.push(WheelCommand {
        id: 3,
        left: 0,
        right: 0,
        flags: command_flags::STOP,
        state_seq: 0,
    })
    .unwrap();
    cmds.header.seq = 999; // overwritten by the outbox
    out.publish_copy(cmds).unwrap();
    latest.poll().unwrap();
    let got = latest.get().unwrap();
    assert_eq!(got.header.seq, 1);
    assert_eq!(got.mode(), Ok(CommandMode::FallbackStop));
    assert_eq!(got.valid_for_ms, 200);
    assert_eq!(got.as_slice().unwrap()[0].flags, command_flags::STOP);
}

#[test]
fn model_snapshot_written_and_read_in_place() {
    let n = node("model");
    let mut out = n.outbox::<ModelSnapshot>().unwrap();
    let mut latest = n.latest::<ModelSnapshot>().unwrap();

    // Written in place: the 16 MB payload never exists on this thread's stack.
    let q = 300;
    out.publish_in_place(|m| {
        m.sigma_f = 1.0;
        m.length = 0.5;
        m.eps = -25.0;
        m.set_barrier_kind(BarrierKind::Lcb);
        m.barrier_beta = 1.0;
        m.barrier_margin = 2.0;
        m.samples_total = 12345;
        let mut row = Vec::with_capacity(q);
        for i in 0..q {
            row.clear();
            row.extend((0..=i).map(|j| entry(i, j, 0.0)));
            m.push_point([i as f64, 1.0, 2.0, 3.0], -(i as f64), &row)?;
        }
        Ok(())
    })
    .unwrap();

    assert!(latest.poll().unwrap());
    let m = latest.get().unwrap();
    assert_eq!(m.header.seq, 1);
    assert_eq!(m.q(), Ok(q));
    assert_eq!(m.barrier_kind(), Ok(BarrierKind::Lcb));
    assert_eq!((m.sigma_f, m.length, m.eps), (1.0, 0.5, -25.0));
    assert_eq!(m.samples_total, 12345);
    for i in 0..q {
        let row = m.chol_row(i).unwrap();
        assert_eq!(row.len(), i + 1);
        for (j, v) in row.iter().enumerate() {
            assert_eq!(*v, entry(i, j, 0.0));
        }
        assert_eq!(m.inputs().unwrap()[i], [i as f64, 1.0, 2.0, 3.0]);
        assert_eq!(m.alphas().unwrap()[i], -(i as f64));
    }
    assert!(m.chol_row(q).is_err());

    // A second, smaller model reuses pool memory that still holds the first one's rows:
    // nothing of the old model may show through.
    out.publish_in_place(|m| {
        for i in 0..10 {
            let row: Vec<f64> = (0..=i).map(|j| entry(i, j, 100.0)).collect();
            m.push_point([0.0; 4], 1.0, &row)?;
        }
        Ok(())
    })
    .unwrap();
    assert!(latest.poll().unwrap());
    let m = latest.get().unwrap();
    assert_eq!(m.header.seq, 2);
    assert_eq!(m.q(), Ok(10));
    assert_eq!(m.barrier_kind(), Ok(BarrierKind::Paper));
    assert_eq!(m.samples_total, 0);
    assert_eq!(m.chol_at(9, 9).unwrap(), entry(9, 9, 100.0));
    assert!(m.chol_row(10).is_err());
    assert_eq!(m.chol_packed().unwrap().len(), 55);
}

#[test]
fn failed_fill_sends_nothing() {
    let n = node("failfill");
    let mut out = n.outbox::<TaskPlaces>().unwrap();
    let mut latest = n.latest::<TaskPlaces>().unwrap();
    let err = out
        .publish_in_place(|m| {
            for _ in 0..=MAX_ROBOTS {
                m.push([0.0, 0.0])?;
            }
            Ok(())
        })
        .unwrap_err();
    assert!(matches!(err, MsgError::Full { .. }));
    // Bad counts written directly are caught by the publisher-side validation.
    let err = out
        .publish_in_place(|m| {
            m.count = 1000;
            Ok(())
        })
        .unwrap_err();
    assert!(matches!(err, MsgError::CountOverflow { count: 1000, .. }));
    assert_eq!(out.next_seq(), 1);
    assert!(!latest.poll().unwrap());
}

#[test]
fn late_subscriber_gets_last_value_via_history() {
    let n = node("history");
    let mut tasks = n.outbox::<TaskPlaces>().unwrap();
    let mut model = n.outbox::<ModelSnapshot>().unwrap();
    tasks.publish_in_place(|m| m.push([1.0, 2.0])).unwrap();
    tasks.publish_in_place(|m| m.push([3.0, 4.0])).unwrap();
    model
        .publish_in_place(|m| m.push_point([9.0; 4], 8.0, &[7.0]).map(|_| ()))
        .unwrap();

    // Subscribers created after the sends (e.g. a restarted controller).
    let mut late_tasks = n.latest::<TaskPlaces>().unwrap();
    let mut late_model = n.latest::<ModelSnapshot>().unwrap();
    // History is delivered when the publisher updates its connections.
    tasks.update_connections().unwrap();
    model.update_connections().unwrap();

    assert!(late_tasks.poll().unwrap());
    let t = late_tasks.get().unwrap();
    assert_eq!(t.header.seq, 2, "history 1: only the last value");
    assert_eq!(t.as_slice().unwrap(), &[[3.0, 4.0]]);
    assert_eq!(late_tasks.accepted(), 1);

    assert!(late_model.poll().unwrap());
    let m = late_model.get().unwrap();
    assert_eq!(m.chol_row(0).unwrap(), &[7.0]);
    assert_eq!(m.alphas().unwrap(), &[8.0]);
}

#[test]
fn rejected_messages_are_counted_and_do_not_replace_the_good_one() {
    let n = node("reject");
    let mut out = n.outbox::<RobotStates>().unwrap();
    let mut latest = n.latest::<RobotStates>().unwrap();
    out.publish_in_place(|m| m.push(robot(1, 1.0))).unwrap();
    assert!(latest.poll().unwrap());

    // A "foreign build": right type and layout, different version, sent around the Outbox.
    let send_raw = |patch: &dyn Fn(&mut RobotStates)| {
        let mut sample = out.publisher().loan_uninit().unwrap();
        let m = RobotStates::init_in_place(sample.payload_mut());
        m.header = Header::new(50, monotonic_ns());
        patch(m);
        // SAFETY: init_in_place initialised the payload.
        unsafe { sample.assume_init() }.send().unwrap();
    };
    send_raw(&|m| m.header.version = MSG_VERSION + 1);
    assert!(!latest.poll().unwrap());
    assert_eq!(latest.rejected(), 1);
    assert_eq!(
        latest.last_rejection(),
        Some(&MsgError::VersionMismatch {
            ours: MSG_VERSION,
            theirs: MSG_VERSION + 1
        })
    );
    send_raw(&|m| m.header.magic = 0);
    send_raw(&|m| m.count = MAX_ROBOTS as u32 + 1);
    assert!(!latest.poll().unwrap());
    assert_eq!(latest.rejected(), 3);
    assert!(matches!(
        latest.last_rejection(),
        Some(MsgError::CountOverflow { .. })
    ));
    // The good message is still the kept one.
    assert_eq!(latest.get().unwrap().header.seq, 1);
}

/// A recorder's `Inbox` on a "newest value" service keeps every sample it was too slow for (up
/// to its queue), in order, while the control path's `Latest` on the same service sees only
/// its queue of 2 (the newest wins).
#[test]
fn inbox_on_states_keeps_a_second_of_samples_latest_keeps_two() {
    let n = node("recorder");
    let mut out = n.outbox::<RobotStates>().unwrap();
    let mut latest = n.latest::<RobotStates>().unwrap();
    let mut inbox = n.inbox::<RobotStates>().unwrap();
    let sent = 50u16;
    assert!(usize::from(sent) <= Qos::STATES.inbox_buffer_size);
    for k in 0..sent {
        out.publish_in_place(|m| m.push(robot(k, f64::from(k))))
            .unwrap();
    }
    let mut seqs = Vec::new();
    let stats = inbox.drain(1000, |m| seqs.push(m.header.seq)).unwrap();
    assert_eq!(stats.accepted, u64::from(sent));
    assert_eq!(seqs, (1..=u64::from(sent)).collect::<Vec<_>>());
    assert!(latest.poll().unwrap());
    assert_eq!(latest.accepted(), Qos::STATES.buffer_size as u64);
    assert_eq!(latest.get().unwrap().header.seq, u64::from(sent));
    // Past its queue the inbox loses the oldest (safe overflow: the publisher never waits).
    let more = Qos::STATES.inbox_buffer_size as u64 + 10;
    for k in 0..more {
        out.publish_in_place(|m| m.push(robot(0, k as f64)))
            .unwrap();
    }
    let mut first = None;
    let stats = inbox
        .drain(1000, |m| {
            first.get_or_insert(m.header.seq);
        })
        .unwrap();
    assert_eq!(stats.accepted, Qos::STATES.inbox_buffer_size as u64);
    assert_eq!(first, Some(u64::from(sent) + 11));
}

#[test]
fn inbox_hands_over_every_batch_in_order() {
    let n = node("rssi");
    let mut out = n.outbox::<RssiBatch>().unwrap();
    let mut inbox = n.inbox::<RssiBatch>().unwrap();
    let batches = 20u16;
    assert!(usize::from(batches) <= RssiBatch::QOS.buffer_size);
    for k in 0..batches {
        out.publish_in_place(|m| {
            for rx in 0..k {
                m.push(RssiSample {
                    tx: k,
                    rx,
                    rssi_db: -40.0 - f32::from(rx),
                    stamp_ns: u64::from(k),
                })?;
            }
            Ok(())
        })
        .unwrap();
    }
    let mut seen = Vec::new();
    let stats = inbox
        .drain(1000, |b| {
            let s = b.as_slice().unwrap();
            seen.push((b.header.seq, s.len(), s.last().map(|x| x.rssi_db)));
        })
        .unwrap();
    assert_eq!(stats.accepted, u64::from(batches));
    assert_eq!(stats.rejected, 0);
    for (k, (seq, len, last)) in seen.iter().enumerate() {
        assert_eq!(*seq, k as u64 + 1);
        assert_eq!(*len, k);
        assert_eq!(*last, k.checked_sub(1).map(|rx| -40.0 - rx as f32));
    }
    // The drain bound is respected.
    for _ in 0..5 {
        out.publish_in_place(|_| Ok(())).unwrap();
    }
    assert_eq!(inbox.drain(2, |_| {}).unwrap().accepted, 2);
    assert_eq!(inbox.drain(100, |_| {}).unwrap().accepted, 3);
    assert_eq!(inbox.stats().accepted, u64::from(batches) + 5);
}

#[test]
fn event_wakes_a_blocked_receiver() {
    let prefix = unique_prefix("event");
    let n = DcmNode::new("event-rx", &prefix).unwrap();
    let mut latest = n.waitable_latest::<ControllerStatus>().unwrap();

    // Nothing sent: the wait times out.
    let t0 = Instant::now();
    assert!(!latest.wait_and_poll(Duration::from_millis(50)).unwrap());
    assert!(t0.elapsed() >= Duration::from_millis(45));

    let publisher_prefix = prefix.clone();
    let sender = std::thread::spawn(move || {
        // Ports are not Send: the publishing side lives entirely on this thread.
        let n = DcmNode::new("event-tx", &publisher_prefix).unwrap();
        let mut out = n.notifying_outbox::<ControllerStatus>().unwrap();
        std::thread::sleep(Duration::from_millis(100));
        out.publish_in_place(|m| {
            m.tick = 42;
            m.set_outcome(StepOutcome::Recovered);
            m.push_edge([0, 1])
        })
        .unwrap();
        assert_eq!(out.notify_failures(), 0);
        // Keep the publisher alive until the receiver has read the sample.
        std::thread::sleep(Duration::from_millis(500));
    });

    let t0 = Instant::now();
    let mut got = false;
    while !got && t0.elapsed() < Duration::from_secs(5) {
        got = latest.wait_and_poll(Duration::from_secs(5)).unwrap();
    }
    assert!(got, "woken with data");
    assert!(t0.elapsed() < Duration::from_secs(2), "{:?}", t0.elapsed());
    let s = latest.get().unwrap();
    assert_eq!(s.tick, 42);
    assert_eq!(s.outcome(), Ok(StepOutcome::Recovered));
    assert_eq!(s.tree().unwrap(), &[[0, 1]]);
    sender.join().unwrap();
}

#[test]
fn different_payload_type_cannot_open_the_service() {
    let n = node("types");
    let _states = n.outbox::<RobotStates>().unwrap();
    // Same service name, different payload: iceoryx2 refuses (this is also what happens when a
    // build with a different MSG_VERSION, hence a different type name, tries to connect).
    let err = n
        .latest_on::<TaskPlaces>(RobotStates::SERVICE, &Qos::TASKS, false)
        .unwrap_err();
    match err {
        MsgError::Ipc(s) => assert!(s.contains("IncompatibleTypes"), "{s}"),
        other => panic!("unexpected {other:?}"),
    }
}

#[test]
fn two_prefixes_do_not_see_each_other() {
    let a = node("stack-a");
    let b = node("stack-b");
    let mut out_a = a.outbox::<RobotStates>().unwrap();
    let mut in_b = b.latest::<RobotStates>().unwrap();
    out_a.publish_in_place(|m| m.push(robot(1, 1.0))).unwrap();
    assert!(!in_b.poll().unwrap());
}

#[test]
fn commands_and_tasks_accept_one_writer_and_free_it_on_drop() {
    let n = node("one-writer");
    let cmds = n.outbox::<WheelCommands>().unwrap();
    let err = n.outbox::<WheelCommands>().unwrap_err();
    match &err {
        MsgError::WriterTaken { service, holder } => {
            assert!(service.ends_with("/dcm/commands"), "{service}");
            // Our own node, alive, with our pid.
            let pid = format!("pid {}", std::process::id());
            assert!(
                holder.contains(&pid) && holder.contains("alive"),
                "{holder}"
            );
        }
        other => panic!("unexpected {other:?}"),
    }
    let _tasks = n.outbox::<TaskPlaces>().unwrap();
    assert!(matches!(
        n.outbox::<TaskPlaces>(),
        Err(MsgError::WriterTaken { .. })
    ));
    // A reader is not a writer: subscribing still works.
    let _reader = n.latest::<WheelCommands>().unwrap();
    // Dropping the writer frees the slot.
    drop(cmds);
    let _cmds = n.outbox::<WheelCommands>().unwrap();
}

#[test]
fn a_service_with_room_for_two_writers_is_not_taken_as_single_writer() {
    let n = node("old-build");
    // As an older build would have created it.
    let two = Qos {
        max_publishers: 2,
        ..Qos::COMMANDS
    };
    let _old = n
        .outbox_on::<WheelCommands>("old/commands", &two, false)
        .unwrap();
    let err = n
        .outbox_on::<WheelCommands>("old/commands", &Qos::COMMANDS, false)
        .unwrap_err();
    match err {
        MsgError::Ipc(s) => assert!(s.contains("room for 2 publishers"), "{s}"),
        other => panic!("unexpected {other:?}"),
    }
}
