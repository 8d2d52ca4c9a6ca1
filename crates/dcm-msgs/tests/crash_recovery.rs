//! A publisher whose process dies without cleaning up keeps its slot in the service until a
//! dead-node cleanup runs. The port helpers must retry through that.
//!
//! The "crashing process" is this test binary re-executed with an environment variable: it
//! creates a publisher and exits without running any destructor.

use std::process::Command;

use dcm_msgs::ports::{DcmNode, Qos, Retry, create_publisher, open_pubsub};
use dcm_msgs::services::unique_prefix;
use dcm_msgs::{MsgError, RobotStates};

const CHILD_ENV: &str = "DCM_MSGS_CRASH_CHILD_PREFIX";
const BASE: &str = "crash/states";

/// Only one publisher, so a dead one blocks the next.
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
    // Die like a crash: no destructor runs, the node and its publisher stay registered.
    std::process::exit(0);
}

#[test]
fn publisher_slot_of_a_crashed_process_is_reclaimed() {
    let prefix = unique_prefix("crash");
    // Our node and service exist before the crash, so neither node creation nor service opening
    // (which both clean up dead nodes by default) runs after it.
    let parent = DcmNode::new("crash-parent", &prefix).unwrap();
    let name = parent.service_name(BASE).unwrap();
    let service =
        open_pubsub::<RobotStates>(parent.node(), &name, &ONE_PUBLISHER, &Retry::NONE).unwrap();

    let status = Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "crash_child_entry", "--test-threads=1"])
        .env(CHILD_ENV, &prefix)
        .status()
        .unwrap();
    assert!(status.success(), "child failed: {status:?}");

    // Without retry the dead publisher still occupies the only slot ...
    let err = create_publisher(parent.node(), &service, &ONE_PUBLISHER, &Retry::NONE).unwrap_err();
    match err {
        MsgError::Ipc(s) => assert!(s.contains("ExceedsMaxSupportedPublishers"), "{s}"),
        other => panic!("unexpected {other:?}"),
    }
    // ... and with retry the cleanup between attempts frees it.
    let publisher =
        create_publisher(parent.node(), &service, &ONE_PUBLISHER, &Retry::default()).unwrap();
    drop(publisher);

    // A restarted process reconnects through the same helper.
    let restarted = DcmNode::new("crash-restarted", &prefix).unwrap();
    let mut out = restarted
        .outbox_on::<RobotStates>(BASE, &ONE_PUBLISHER, false)
        .unwrap();
    out.publish_in_place(|_| Ok(())).unwrap();
}
