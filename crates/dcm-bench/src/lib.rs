//! Latency benchmarks of the dcm stack (issue 4): the controller step versus team size and GP
//! size, GP ingest, the QP alone, IPC between processes, end to end through the daemons, and
//! a soak of the full stack; `report` writes a Markdown table and PNG plots.
//!
//! Timing numbers live in benchmark output only: no test asserts on a duration.

#![warn(missing_docs)]

pub mod ctrl;
pub mod e2e;
pub mod ingest;
pub mod ipc;
pub mod machine;
pub mod plot;
pub mod qpbench;
pub mod report;
pub mod scene;
pub mod soak;
pub mod stack;
pub mod stats;
pub mod suite;
pub mod table;
