//! Operator probe for a running bridge: drives every robot with constant wheel speeds for a
//! while (as a controller would, 20 Hz WheelCommands), then stops publishing, and prints the
//! bridge's RobotStates and the RSSI sample rate once a second.
//!
//! `cargo run -p dcm-bridge --example probe -- --site config/site.toml --left 100 --right 150`

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Parser;
use dcm_bridge::BridgeSettings;
use dcm_msgs::ports::DcmNode;
use dcm_msgs::{
    CommandMode, RobotStates, RssiBatch, WheelCommand, WheelCommands, age_ns, monotonic_ns,
};

#[derive(Debug, Parser)]
struct Args {
    /// The bridge's site file (for the IPC prefix and the robots).
    #[arg(long, default_value = "config/site.toml")]
    site: PathBuf,
    /// Left wheel speed (Khepera units, 0.6781 mm/s).
    #[arg(long, default_value_t = 100, allow_negative_numbers = true)]
    left: i16,
    /// Right wheel speed (Khepera units).
    #[arg(long, default_value_t = 100, allow_negative_numbers = true)]
    right: i16,
    /// Seconds of driving.
    #[arg(long, default_value_t = 3.0)]
    drive_s: f64,
    /// Seconds of watching after the commands stop.
    #[arg(long, default_value_t = 2.0)]
    watch_s: f64,
}

fn main() -> Result<()> {
    let args = Args::parse();
    let s = BridgeSettings::load(&args.site).context("loading the site")?;
    let node = DcmNode::new("dcm-bridge-probe", &s.ipc_prefix)?;
    let mut cmds = node.outbox::<WheelCommands>()?;
    let mut states = node.latest::<RobotStates>()?;
    let mut rssi = node.inbox::<RssiBatch>()?;
    let ids: Vec<u16> = s.robots.iter().map(|r| r.id).collect();
    let t0 = Instant::now();
    let drive = Duration::from_secs_f64(args.drive_s);
    let end = drive + Duration::from_secs_f64(args.watch_s);
    let mut next_print = Duration::ZERO;
    let mut samples = 0usize;
    while t0.elapsed() < end {
        if t0.elapsed() < drive {
            cmds.publish_in_place(|m| {
                m.valid_for_ms = 250;
                m.set_mode(CommandMode::Normal);
                for &id in &ids {
                    m.push(WheelCommand {
                        id,
                        left: args.left,
                        right: args.right,
                        flags: 0,
                        state_seq: 0,
                    })?;
                }
                Ok(())
            })?;
        }
        states.poll()?;
        rssi.drain(256, |b| samples += b.as_slice().map_or(0, <[_]>::len))?;
        if t0.elapsed() >= next_print {
            next_print += Duration::from_secs(1);
            let now = monotonic_ns();
            println!(
                "t={:.1}s {} rssi samples/s {samples}",
                t0.elapsed().as_secs_f64(),
                if t0.elapsed() < drive {
                    "driving"
                } else {
                    "stopped publishing"
                }
            );
            samples = 0;
            if let Some(st) = states.get() {
                for r in st.as_slice()? {
                    println!(
                        "  robot {} flags {:#05b} x {:+.3} y {:+.3} th {:+.3} v {:+.3} w {:+.3} age {} ms",
                        r.id,
                        r.flags,
                        r.x,
                        r.y,
                        r.theta,
                        r.v,
                        r.w,
                        age_ns(r.stamp_ns, now) / 1_000_000
                    );
                }
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    Ok(())
}
