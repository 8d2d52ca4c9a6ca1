//! `dcm-controller`: the hard real-time loop of the dcm base station.
//!
//! At a fixed rate (`[controller] rate_hz`, absolute deadlines) the controller reads, without
//! ever blocking, the newest robot poses, the newest GP model snapshot (evaluated **in place**
//! in shared memory), the RSSI readings and the task places; runs one step of Algorithm 1 of
//! Yang et al., IROS 2024 ("DCM") after its data update — link evaluation (eq. gaussian,
//! eq. gp_derivate), edge weights (eq. weight_gaussian), minimum spanning tree
//! (eq. graph_optimal) and the CBF-QP (eq. obj_final) — and publishes wheel commands, or a stop
//! whenever it cannot vouch for them (stale poses, QP failure, missed deadline).
//!
//! The crate is split so that the method's part is testable without IPC:
//!
//! - [`setup`]: everything derived once at start-up from the site file and the map;
//! - [`states`]: robot poses -> control points, with the staleness rules;
//! - [`readings`]: the n x n table of the newest RSSI readings and the measured graph;
//! - [`model`]: checking a [`dcm_msgs::ModelSnapshot`] once per sequence number and keeping the
//!   last good one;
//! - [`tasks`]: run-time task places;
//! - [`tick`]: the pure per-tick core ([`tick::Tick`]): inputs in, commands and status out;
//! - [`publish`]: filling the outgoing messages;
//! - [`stats`]: tick-time ring buffer and the per-second summary;
//! - [`pacer`]: the absolute-deadline timer;
//! - [`logger`]: log events handed to a logging thread (the loop never writes to stderr);
//! - [`reload`]: SIGHUP: re-reading the site on a helper thread;
//! - [`ipc`]: the iceoryx2 ports;
//! - [`daemon`]: the thin loop that ties the ports to the core.
//!
//! # Bounded work
//!
//! After start-up the loop does no blocking I/O and allocates only where it cannot avoid it:
//! 1. the QP solver — `dcm_core::qp::solve` builds its sparse matrices and a fresh clarabel
//!    `DefaultSolver` every step (clarabel 0.11 has no warm start). The allocation is bounded
//!    by the problem size (2n variables, at most n(n-1)/2 + n * spheres + 2(n-1) linear rows,
//!    n cones) and the solve by `qp.max_iter` and `qp.time_limit`. Measured at n = 3 and 5:
//!    146 allocations, ~25 kB per step (one hard solve);
//! 2. iceoryx2 0.10's `Publisher::loan_uninit` allocates one small `Rc` per loan: one for the
//!    commands, one for the status per tick;
//! 3. rare paths: an iceoryx2 error message, a SIGHUP reload being applied, a new publisher
//!    connecting (iceoryx2 maps its segment during the next receive, a one-time cost).
//!
//! Everything else — the states, the model check and view, the readings, the step's link
//! evaluation, tree and rows, the commands, the stop path — allocates nothing after the first
//! ticks (`tests/alloc.rs` attributes every allocation by backtrace). Log lines are formatted
//! on the logging thread; the loop only `try_send`s fixed-size events. `WATCHDOG=1` is one
//! datagram every half watchdog period.

#![warn(missing_docs)]

pub mod daemon;
pub mod error;
pub mod hold;
pub mod ipc;
pub mod logger;
pub mod model;
pub mod pacer;
pub mod publish;
pub mod readings;
pub mod realtime;
pub mod reload;
pub mod setup;
pub mod states;
pub mod stats;
pub mod tasks;
pub mod tick;

pub use daemon::Controller;
pub use dcm_core::policy::Method;
pub use error::ControllerError;
pub use setup::{ControllerSetup, Timing};
pub use tick::{StopReason, Tick, TickCounters, TickInput, TickOutput};
