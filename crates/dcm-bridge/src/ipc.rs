//! The bridge's iceoryx2 ports: it publishes `RobotStates` and `RssiBatch` (with the same-named
//! event services notified after each send, so consumers may sleep on them) and keeps the newest
//! `WheelCommands`. All calls are non-blocking. iceoryx2 reconnects on every send and receive,
//! so a restarted controller or ingest is picked up without any action here; the outboxes'
//! connections are also refreshed once per second so late subscribers get the history at once.

use dcm_msgs::ports::{DcmNode, Latest, Outbox};
use dcm_msgs::{MsgError, RobotStates, RssiBatch, WheelCommands};

/// The iceoryx2 node name of the bridge.
pub const NODE_NAME: &str = "dcm-bridge";

/// The bridge's ports.
pub struct IpcPorts {
    /// `RobotStates` publisher.
    pub states: Outbox<RobotStates>,
    /// `RssiBatch` publisher.
    pub rssi: Outbox<RssiBatch>,
    /// Newest `WheelCommands`.
    pub commands: Latest<WheelCommands>,
    // Declared last: dropped after the ports.
    node: DcmNode,
}

impl IpcPorts {
    /// Creates the node and opens the three services of stack `prefix`.
    pub fn open(prefix: &str) -> Result<Self, MsgError> {
        let node = DcmNode::new(NODE_NAME, prefix)?;
        let states = node.notifying_outbox::<RobotStates>()?;
        let rssi = node.notifying_outbox::<RssiBatch>()?;
        let commands = node.latest::<WheelCommands>()?;
        Ok(Self {
            states,
            rssi,
            commands,
            node,
        })
    }

    /// The node.
    pub fn node(&self) -> &DcmNode {
        &self.node
    }

    /// Refreshes the publishers' connections (late subscribers get the history now).
    pub fn update_connections(&self) -> Result<(), MsgError> {
        self.states.update_connections()?;
        self.rssi.update_connections()
    }
}

impl core::fmt::Debug for IpcPorts {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("IpcPorts")
            .field("node", &self.node)
            .field("states", &self.states)
            .field("rssi", &self.rssi)
            .field("commands", &self.commands)
            .finish()
    }
}
