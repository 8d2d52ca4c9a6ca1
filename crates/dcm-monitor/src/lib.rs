//! `dcm-monitor`: the stack seen from outside its loops. It subscribes to the iceoryx2
//! services (robot states, RSSI readings, wheel commands, model snapshots, task places, the
//! controller's status) like any other subscriber — it never runs on, or waits for, the
//! controller's loop: every service keeps safe overflow on, so a slow monitor loses its own
//! oldest samples, never delays a publisher — and turns them into the recording's topics
//! ([`dcm_record::topics`]): one MCAP file per run, size-bounded with rotation, and the same
//! topics served live on a Foxglove WebSocket server.
//!
//! On another host the same monitor takes the stack through Zenoh instead
//! (`dcm-monitor --zenoh tcp/HOST:7447`, from a `dcm-gateway serve`): the sources are behind
//! one trait ([`Source`]: [`IpcSource`], [`ZenohSource`]) and write through the same
//! [`Monitor`] methods. Through Zenoh there are no wheel commands (never off the base station)
//! and no model snapshots.
//!
//! Log times are the monitor's receive times on a wall clock anchored once at start and
//! advanced by `CLOCK_MONOTONIC` (so they never go back); the messages keep the stack's own
//! stamps (`t_ns`, monotonic ns of the base station).

#![warn(missing_docs)]

pub mod map;
mod monitor;
pub mod source;

pub use monitor::{Counters, Monitor, MonitorOptions, run};
pub use source::{IpcSource, Source, ZenohSource};
