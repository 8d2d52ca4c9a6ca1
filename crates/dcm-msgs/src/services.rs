//! Service names of the dcm stack.
//!
//! Every name is `<prefix>/<base>` (or just `<base>` with an empty prefix). The prefix lets two
//! stacks — a real run and a simulation, or tests running in parallel — share one machine
//! without their services colliding. All processes of one stack must use the same prefix.

use std::sync::atomic::{AtomicU64, Ordering};

use iceoryx2::prelude::ServiceName;

use crate::MsgError;

/// [`crate::RobotStates`]: bridge -> controller, ingest.
pub const STATES: &str = "dcm/states";
/// [`crate::RssiBatch`]: bridge -> ingest.
pub const RSSI: &str = "dcm/rssi";
/// [`crate::WheelCommands`]: controller -> bridge.
pub const COMMANDS: &str = "dcm/commands";
/// [`crate::ModelSnapshot`]: ingest -> controller.
pub const MODEL: &str = "dcm/model";
/// [`crate::TaskPlaces`]: operator / config -> controller.
pub const TASKS: &str = "dcm/tasks";
/// [`crate::ControllerStatus`]: controller -> monitors.
pub const STATUS: &str = "dcm/controller/status";

/// Every base name above.
pub const ALL: [&str; 6] = [STATES, RSSI, COMMANDS, MODEL, TASKS, STATUS];

/// The prefix of the production stack: none.
pub const DEFAULT_PREFIX: &str = "";

/// `<prefix>/<base>` as a string. Leading and trailing `/` of the prefix are ignored; an empty
/// prefix gives `base` unchanged.
pub fn service_path(prefix: &str, base: &str) -> String {
    let prefix = prefix.trim_matches('/');
    if prefix.is_empty() {
        base.to_owned()
    } else {
        format!("{prefix}/{base}")
    }
}

/// `<prefix>/<base>` as an iceoryx2 [`ServiceName`], or [`MsgError::InvalidName`] when iceoryx2
/// refuses it (e.g. longer than 255 bytes).
pub fn service_name(prefix: &str, base: &str) -> Result<ServiceName, MsgError> {
    let path = service_path(prefix, base);
    ServiceName::new(&path).map_err(|e| MsgError::InvalidName {
        name: path,
        reason: format!("{e:?}"),
    })
}

/// A prefix no other live stack on this machine uses: `<tag>-<pid>-<counter>-<monotonic ns>`.
/// Meant for tests that run stacks in parallel (threads or processes).
pub fn unique_prefix(tag: &str) -> String {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    format!("{tag}-{}-{n}-{}", std::process::id(), crate::monotonic_ns())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prefix_joins_with_one_slash() {
        assert_eq!(service_path("", STATES), "dcm/states");
        assert_eq!(service_path("run7", STATES), "run7/dcm/states");
        assert_eq!(service_path("/run7/", STATUS), "run7/dcm/controller/status");
        assert_eq!(service_path("a/b", MODEL), "a/b/dcm/model");
    }

    #[test]
    fn names_are_accepted_by_iceoryx2() {
        for base in ALL {
            let name = service_name("p", base).unwrap();
            assert_eq!(name.as_str(), format!("p/{base}"));
        }
    }

    #[test]
    fn too_long_name_is_an_error() {
        let long = "x".repeat(300);
        assert!(matches!(
            service_name(&long, STATES),
            Err(MsgError::InvalidName { .. })
        ));
    }

    #[test]
    fn unique_prefixes_differ() {
        let a = unique_prefix("t");
        let b = unique_prefix("t");
        assert_ne!(a, b);
        assert!(a.starts_with(&format!("t-{}-", std::process::id())));
    }
}
