//! Offline lockstep experiments of DCM and MCCST on a DCM-RSSI world: one scenario
//! (`experiment`) or the team-size sweep (`sweep`), with CSV and PNG output.

#![warn(missing_docs)]

pub mod csv;
pub mod diag;
pub mod plot;
pub mod record;
pub mod replay;
pub mod replay_stack;
pub mod run;
pub mod sweep;
