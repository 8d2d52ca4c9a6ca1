//! Where the monitor's messages come from, behind one trait: the stack's iceoryx2 services on
//! its own host ([`IpcSource`]), or a `dcm-gateway serve` through Zenoh from another host
//! ([`ZenohSource`]). Both hand the same plain messages to the same [`Monitor`] methods, so
//! the recording's topics are written by one code path.

use anyhow::{Result, anyhow};
use dcm_gateway::wire::{self, RemoteStatus};
use dcm_msgs::ports::{DcmNode, Inbox, Latest};
use dcm_msgs::{
    ControllerStatus, ModelSnapshot, RobotStates, RssiBatch, TaskPlaces, WheelCommands,
};
use dcm_record::topics::{Readings, States, Tasks};
use zenoh::Wait;

use crate::Monitor;

/// A source of the monitor's messages.
pub trait Source {
    /// What it is, for the log (`iceoryx2 prefix "p"`, `zenoh tcp/...`).
    fn describe(&self) -> String;
    /// Hands every message that arrived since the last call to `mon`; returns how many (0:
    /// the caller may sleep a little). Malformed messages are counted on `mon`, never fatal.
    fn pump(&mut self, mon: &mut Monitor) -> Result<usize>;
}

/// The stack's iceoryx2 services on this host (the monitor's own node; never on the
/// controller's loop).
pub struct IpcSource {
    prefix: String,
    states: Inbox<RobotStates>,
    rssi: Inbox<RssiBatch>,
    commands: Inbox<WheelCommands>,
    status: Inbox<ControllerStatus>,
    model: Latest<ModelSnapshot>,
    tasks: Latest<TaskPlaces>,
    // Last: the ports go before their node.
    _node: DcmNode,
}

impl IpcSource {
    /// Subscribes to the services of the stack with `prefix`.
    pub fn new(prefix: &str) -> Result<Self> {
        let node = DcmNode::new("dcm-monitor", prefix)?;
        Ok(Self {
            prefix: prefix.into(),
            states: node.inbox()?,
            rssi: node.inbox()?,
            commands: node.inbox()?,
            status: node.inbox()?,
            model: node.latest()?,
            tasks: node.latest()?,
            _node: node,
        })
    }
}

impl Source for IpcSource {
    fn describe(&self) -> String {
        format!("iceoryx2, prefix {:?}", self.prefix)
    }

    fn pump(&mut self, mon: &mut Monitor) -> Result<usize> {
        let mut got = 0u64;
        let mut bad = 0;
        // Order within one pass: states first, so a status's scene shows the newest poses.
        for d in [
            self.states.drain(64, |m| mon.on_states(m))?,
            self.rssi.drain(64, |m| mon.on_rssi(m))?,
            self.commands.drain(64, |m| mon.on_commands(m))?,
            self.status.drain(64, |m| mon.on_status(m))?,
        ] {
            got += d.accepted + d.rejected;
            bad += d.rejected;
        }
        for _ in 0..bad {
            mon.invalid("iceoryx2", "a message failed its checks");
        }
        if self.model.poll()?
            && let Some(m) = self.model.get()
        {
            mon.on_model(m);
            got += 1;
        }
        if self.tasks.poll()?
            && let Some(t) = self.tasks.get()
        {
            mon.on_tasks(t);
            got += 1;
        }
        Ok(usize::try_from(got).unwrap_or(usize::MAX))
    }
}

type Sub = zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>;

/// A `dcm-gateway serve` through Zenoh: status, telemetry, readings and task places (the
/// gateway carries no commands and no model snapshots).
pub struct ZenohSource {
    what: String,
    telemetry: Sub,
    readings: Sub,
    status: Sub,
    places: Sub,
    _session: zenoh::Session,
}

impl ZenohSource {
    /// Connects to `connect` (e.g. `tcp/10.0.0.2:7447`) and subscribes to the gateway's key
    /// expressions of the stack with `prefix`.
    pub fn new(connect: &[String], prefix: &str) -> Result<Self> {
        let z = dcm_gateway::session(&[], connect)?;
        let sub = |leaf: &str| -> Result<Sub> {
            z.declare_subscriber(dcm_gateway::key(prefix, leaf)?)
                .wait()
                .map_err(|e| anyhow!("zenoh: {e}"))
        };
        Ok(Self {
            what: format!("zenoh {connect:?}, prefix {prefix:?}"),
            telemetry: sub(wire::TELEMETRY)?,
            readings: sub(wire::READINGS)?,
            status: sub(wire::STATUS)?,
            places: sub(wire::TASK_PLACES)?,
            _session: z,
        })
    }
}

/// Decodes every pending sample of `sub` as `T` and hands it to `f`; malformed ones are
/// counted on `mon`.
fn drain<T: serde::de::DeserializeOwned>(
    sub: &Sub,
    leaf: &str,
    mon: &mut Monitor,
    mut f: impl FnMut(&mut Monitor, &T),
) -> usize {
    let mut n = 0;
    while n < 256
        && let Ok(Some(s)) = sub.try_recv()
    {
        n += 1;
        match serde_json::from_slice::<T>(&s.payload().to_bytes()) {
            Ok(m) => f(mon, &m),
            Err(e) => mon.invalid(&format!("zenoh {leaf}"), &e.to_string()),
        }
    }
    n
}

impl Source for ZenohSource {
    fn describe(&self) -> String {
        self.what.clone()
    }

    fn pump(&mut self, mon: &mut Monitor) -> Result<usize> {
        let mut got = drain(&self.telemetry, wire::TELEMETRY, mon, |m, s: &States| {
            m.states(s);
        });
        got += drain(&self.readings, wire::READINGS, mon, |m, r: &Readings| {
            m.readings(r);
        });
        got += drain(&self.status, wire::STATUS, mon, |m, s: &RemoteStatus| {
            m.status(s);
        });
        got += drain(&self.places, wire::TASK_PLACES, mon, |m, t: &Tasks| {
            m.tasks(t);
        });
        Ok(got)
    }
}
