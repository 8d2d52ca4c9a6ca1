//! A publisher whose process dies without cleaning up keeps its slot in the service until a
//! dead-node cleanup runs. On a single-writer service (`max_publishers == 1`) the port helpers
//! clean up before creating the publisher, so a restarted process takes over a crashed one's
//! slot; a live holder is refused with [`MsgError::WriterTaken`] naming it.
//!
//! The other processes are this test binary re-executed with an environment variable: it
//! creates a publisher and then either exits without running any destructor (a crash) or
//! holds the publisher until it is killed.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::Duration;

use iceoryx2::prelude::{CallbackProgression, PortFactory};

use dcm_msgs::ports::{DcmNode, Qos, Retry, create_publisher, open_pubsub};
use dcm_msgs::services::unique_prefix;
use dcm_msgs::{MsgError, RobotStates};

const CHILD_ENV: &str = "DCM_MSGS_CRASH_CHILD_PREFIX";
const HOLD_ENV: &str = "DCM_MSGS_CRASH_CHILD_HOLD";
const BASE: &str = "crash/states";

/// Only one publisher, so a dead one blocks the next until it is cleaned up.
const ONE_PUBLISHER: Qos = Qos {
    max_publishers: 1,
    ..Qos::STATES
};

/// Entry point of the child process; a no-op in a normal test run.
#[test]
fn crash_child_entry() {
    let Ok(prefix) = std::env::var(CHILD_ENV) else {
        return;
    };
    let node = DcmNode::new("crash-child", &prefix).unwrap();
    let _out = node
        .outbox_on::<RobotStates>(BASE, &ONE_PUBLISHER, false)
        .unwrap();
    if std::env::var(HOLD_ENV).is_ok() {
        println!("\nCHILD-HOLDS-PUBLISHER");
        // Held until the parent kills us (bounded, in case it does not).
        std::thread::sleep(Duration::from_secs(60));
    }
    // Die like a crash: no destructor runs, the node and its publisher stay registered.
    std::process::exit(0);
}

fn child(prefix: &str) -> Command {
    let mut c = Command::new(std::env::current_exe().unwrap());
    c.args([
        "--exact",
        "crash_child_entry",
        "--test-threads=1",
        "--nocapture",
    ])
    .env(CHILD_ENV, prefix);
    c
}

#[test]
fn publisher_slot_of_a_crashed_process_is_reclaimed() {
    let prefix = unique_prefix("crash");
    // Our node and service exist before the crash, so neither node creation nor service opening
    // (which both clean up dead nodes by default) runs after it: only the publisher helper's
    // own cleanup can free the slot.
    let parent = DcmNode::new("crash-parent", &prefix).unwrap();
    let name = parent.service_name(BASE).unwrap();
    let service =
        open_pubsub::<RobotStates>(parent.node(), &name, &ONE_PUBLISHER, &Retry::NONE).unwrap();

    let status = child(&prefix).status().unwrap();
    assert!(status.success(), "child failed: {status:?}");
    let mut dead_holders = 0;
    service.dynamic_config().list_publishers(|_| {
        dead_holders += 1;
        CallbackProgression::Continue
    });
    assert_eq!(
        dead_holders, 1,
        "the crashed child's publisher is still registered"
    );

    // Even a single attempt gets the slot: the single-writer path cleans up dead nodes first.
    let publisher =
        create_publisher(parent.node(), &service, &ONE_PUBLISHER, &Retry::NONE).unwrap();
    drop(publisher);

    // A restarted process reconnects through the same helper.
    let restarted = DcmNode::new("crash-restarted", &prefix).unwrap();
    let mut out = restarted
        .outbox_on::<RobotStates>(BASE, &ONE_PUBLISHER, false)
        .unwrap();
    out.publish_in_place(|_| Ok(())).unwrap();
}

#[test]
fn a_live_writer_is_named_and_a_killed_one_is_replaced() {
    let prefix = unique_prefix("hold");
    let mut holder = child(&prefix)
        .env(HOLD_ENV, "1")
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(holder.stdout.take().unwrap()).lines();
    assert!(
        lines.any(|l| l.is_ok_and(|l| l.contains("CHILD-HOLDS-PUBLISHER"))),
        "the holding child never got its publisher"
    );

    let second = DcmNode::new("crash-second", &prefix).unwrap();
    let err = second
        .outbox_on::<RobotStates>(BASE, &ONE_PUBLISHER, false)
        .unwrap_err();
    let pid = holder.id().to_string();
    match &err {
        MsgError::WriterTaken { service, holder } => {
            assert_eq!(service, &format!("{prefix}/{BASE}"));
            assert!(holder.contains("\"crash-child\""), "{holder}");
            assert!(holder.contains(&format!("pid {pid}")), "{holder}");
            assert!(holder.contains("alive"), "{holder}");
        }
        other => panic!("unexpected {other:?}"),
    }
    let text = err.to_string();
    assert!(text.contains("accepts one publisher"), "{text}");

    // kill -9: the slot is taken over by the next attempt.
    holder.kill().unwrap();
    holder.wait().unwrap();
    let mut out = second
        .outbox_on::<RobotStates>(BASE, &ONE_PUBLISHER, false)
        .unwrap();
    out.publish_in_place(|_| Ok(())).unwrap();
}
