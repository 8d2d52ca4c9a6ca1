//! `dcm-ingest`: the learner of the dcm base station (Yang et al., "Integrating Online
//! Learning and Connectivity Maintenance for Communication-Aware Multi-Robot Coordination",
//! IROS 2024; equation names are the paper's LaTeX labels).
//!
//! It subscribes to the robots' poses (`RobotStates`) and the RSSI readings (`RssiBatch`),
//! pairs every reading R_ij with the transmitter's and receiver's positions at the reading's
//! time, applies the data rule of Algorithm 1 (R_ij >= psi gives the sample
//! ((x_i, x_j), R_ij - eps)), learns the online GP of Sec. III-B, persists every accepted sample
//! and publishes the GP as a `ModelSnapshot` for the controller.
//!
//! # Modules
//! - [`history`]: per-robot pose ring buffers, interpolation (heading on the circle);
//! - [`pairing`]: reading -> (x_i, x_j) at its stamp, pending queue, drop reasons (pure);
//! - [`gate`]: plausibility gates of poses, readings and records (live and on replay);
//! - [`learner`]: data rule + [`dcm_core::gp::OnlineGp`], replay through the same path;
//! - [`samplelog`]: the crash-safe sample log (format below);
//! - [`snapshot`]: filling the shared-memory model snapshot;
//! - [`stats`]: counters and the once-per-second summary;
//! - [`daemon`]: ports, the bounded loop, start-up and shutdown;
//! - [`cli`]: the command line of the `dcm-ingest` binary.
//!
//! # Positions
//! The method's robot position is the *control point* `p = axle + d (cos th, sin th)`,
//! `d = DriveParams::default().projection` (0.05 m), which the controller steers as a single
//! integrator. Poses are published for the axle; ingest interpolates the axle pose (position
//! linearly, heading along the shorter arc) and takes its control point.
//!
//! # The sample log `<state_dir>/samples.log`
//! Binary, little-endian, append-only. CRC-32 is the IEEE 802.3 polynomial (zlib, `crc32fast`;
//! check value of `"123456789"` is `0xCBF43926`).
//!
//! Header, 40 bytes:
//!
//! | bytes  | field                                    |
//! |--------|------------------------------------------|
//! | 0..8   | magic `"DCMSMPL\n"`                      |
//! | 8..12  | format version, u32 = 1                  |
//! | 12..16 | record length, u32 = 56                  |
//! | 16..24 | eps (dB), f64                            |
//! | 24..32 | psi (dB), f64                            |
//! | 32..36 | reserved, zero                           |
//! | 36..40 | CRC-32 of bytes 0..36                    |
//!
//! Record, 56 bytes, one per accepted sample (R >= psi, reading and positions finite), in the
//! order they were offered to the GP:
//!
//! | bytes  | field                                              |
//! |--------|----------------------------------------------------|
//! | 0..4   | tag `"SMP1"`                                        |
//! | 4..12  | reading stamp, u64 ns (`CLOCK_MONOTONIC` of the writer) |
//! | 12..14 | tx robot id, u16                                    |
//! | 14..16 | rx robot id, u16                                    |
//! | 16..20 | RSSI (dB), f32 exactly as received                  |
//! | 20..36 | transmitter control point x, y, f64                 |
//! | 36..52 | receiver control point x, y, f64                    |
//! | 52..56 | CRC-32 of bytes 0..52                               |
//!
//! Rules:
//! - records are written (one write(2)) after every loop that accepted samples and always before a model is published, so a kill -9 never loses a sample a published model holds; on shutdown, which also
//!   fsyncs; a failed write is cut back and retried, so the file always ends in whole records
//!   unless the process dies mid-write;
//! - on start the records are replayed, in order, through the same `DataRule::offer` ->
//!   `OnlineGp::add` path as live samples, so the restarted GP equals the one before (same
//!   inputs, labels, counts). Raw readings and positions are stored, not labels, so GP
//!   hyperparameters may change between runs; eps and psi may not: a header with other values
//!   (or another version, or a bad header CRC) is refused unless `--discard-state` is given,
//!   which renames the old file to `samples.log.discarded-<unix seconds>`;
//! - a record with a bad tag or CRC is skipped and counted; the reader resynchronises on the
//!   next valid record (byte by byte), so damage of any length costs only what it overlaps;
//! - bytes after the last valid record (a truncated record after a crash, or a damaged end)
//!   are reported and cut off, so new records follow the last good one.
//!
//! - every record replayed passes the plausibility gates first ([`gate::RecordGate`]: RSSI in
//!   `[plausibility] rssi_min_dbm..=rssi_max_dbm`, both positions on the map); a record that
//!   fails (a forged or corrupted-but-CRC-valid record of an old log) is counted per robot and
//!   reason and not learned;
//! - the file is bounded by `ingest.max_log_mb`: a flush that would pass it compacts the log
//!   instead (atomic rewrite, temp file + rename, keeping the newest records that fit in half
//!   the bound); every removed record is counted ([`samplelog::LogCounters::compacted`]);
//! - `dcm-ingest prune` removes a robot's or a time range's records the same atomic way.
//!
//! `samples_total` in the snapshot is the number of samples the GP learned from, replay
//! included (= records in the log, all runs, less the records compacted, pruned or dropped by
//! the gates on replay).
//!
//! # Counters
//! See [`stats::IngestStats`]: samples received, paired (immediately / after a hold / with
//! the newest pose at the hold timeout), dropped by [`pairing::DropReason`], accepted, below
//! psi, rejected (non-finite), GP merges / appends / evictions / errors, pending readings, log
//! records written / write errors / dropped, snapshots published and publish times.

#![warn(missing_docs)]

pub mod cli;
pub mod daemon;
pub mod error;
pub mod gate;
pub mod history;
pub mod learner;
pub mod merge;
pub mod pairing;
pub mod samplelog;
pub mod snapshot;
pub mod stats;

pub use daemon::{Ingest, RunOptions, RunReport, run};
pub use error::IngestError;
