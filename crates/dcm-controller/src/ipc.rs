//! The controller's iceoryx2 ports (all non-blocking; see `dcm_msgs::ports`):
//!
//! | port | service | kind |
//! |---|---|---|
//! | robot states | `dcm/states` | [`Latest`]: newest wins |
//! | model snapshot | `dcm/model` | [`ModelSubscriber`]: raw samples for [`crate::model::ModelSlot`] |
//! | RSSI | `dcm/rssi` | [`Inbox`]: every batch, bounded per tick |
//! | task places | `dcm/tasks` | [`Latest`] |
//! | wheel commands | `dcm/commands` | [`Outbox`], the service's one publisher |
//! | status | `dcm/controller/status` | [`Outbox`] |
//!
//! The model is not read through [`Latest`], which replaces its kept sample by every newer
//! header-valid one: the controller must keep the last snapshot that passed the *full* check
//! (values, Cholesky diagonal), so it holds that sample itself and looks at a new one next to
//! it (two borrowed samples, as `Qos::MODEL` allows).

use crate::ControllerError;
use dcm_msgs::ports::{
    DcmNode, Inbox, IpcSample, Latest, Outbox, PubSubService, Sub, Topic, create_subscriber,
    open_pubsub,
};
use dcm_msgs::{
    ControllerStatus, ModelSnapshot, MsgError, RobotStates, RssiBatch, TaskPlaces, WheelCommands,
};

/// Name of the controller's iceoryx2 node.
pub const NODE_NAME: &str = "dcm-controller";

/// A plain subscriber of the model snapshots.
pub struct ModelSubscriber {
    subscriber: Sub<ModelSnapshot>,
    // Declared last: dropped after the port.
    _service: PubSubService<ModelSnapshot>,
}

impl ModelSubscriber {
    /// Opens the model service of `node`'s stack and subscribes.
    pub fn open(node: &DcmNode) -> Result<Self, MsgError> {
        let name = node.service_name(ModelSnapshot::SERVICE)?;
        let qos = &ModelSnapshot::QOS;
        let service = open_pubsub::<ModelSnapshot>(node.node(), &name, qos, node.retry())?;
        let subscriber = create_subscriber(node.node(), &service, qos.buffer_size, node.retry())?;
        Ok(Self {
            subscriber,
            _service: service,
        })
    }

    /// The next waiting snapshot, without blocking.
    pub fn receive(&self) -> Result<Option<IpcSample<ModelSnapshot>>, MsgError> {
        self.subscriber
            .receive()
            .map_err(|e| MsgError::Ipc(format!("receive ModelSnapshot: {e:?}")))
    }
}

/// Every port of the controller. Field order is drop order: the ports go before the node.
pub struct Ports {
    /// Robot states.
    pub states: Latest<RobotStates>,
    /// Model snapshots.
    pub model: ModelSubscriber,
    /// RSSI batches.
    pub rssi: Inbox<RssiBatch>,
    /// Task places.
    pub tasks: Latest<TaskPlaces>,
    /// Wheel commands.
    pub commands: Outbox<WheelCommands>,
    /// Controller status.
    pub status: Outbox<ControllerStatus>,
    node: DcmNode,
}

impl Ports {
    /// Creates the node `name` for the stack `prefix` and opens every port.
    ///
    /// The commands publisher comes first: the commands service is single-writer
    /// ([`dcm_msgs::ports::Qos::COMMANDS`]), so a second controller on the same prefix fails
    /// here with [`ControllerError::AnotherController`] before it subscribes to anything or
    /// publishes a single sample. A crashed predecessor's slot is cleaned up and taken over.
    pub fn open(name: &str, prefix: &str) -> Result<Self, ControllerError> {
        let node = DcmNode::new(name, prefix)?;
        let commands = node.outbox::<WheelCommands>().map_err(|e| match e {
            e @ MsgError::WriterTaken { .. } => ControllerError::AnotherController {
                prefix: prefix.to_owned(),
                taken: e,
            },
            e => ControllerError::Ipc(e),
        })?;
        Ok(Self {
            commands,
            states: node.latest::<RobotStates>()?,
            model: ModelSubscriber::open(&node)?,
            rssi: node.inbox::<RssiBatch>()?,
            tasks: node.latest::<TaskPlaces>()?,
            status: node.outbox::<ControllerStatus>()?,
            node,
        })
    }

    /// The node.
    pub fn node(&self) -> &DcmNode {
        &self.node
    }
}
