//! Thin helpers over iceoryx2 0.10 (`ipc::Service`) for the dcm daemons.
//!
//! * [`create_node`]: a node with iceoryx2's signal handling disabled.
//! * [`Qos`] / [`Topic`]: the per-service settings, one table for all processes.
//! * [`open_pubsub`], [`create_publisher`], [`create_subscriber`]: open-or-create and port
//!   creation, retried with dead-node cleanup ([`Retry`]) so a restarted process reconnects.
//!   Services with `max_publishers == 1` (commands, task places) are single-writer: a second
//!   publisher gets [`crate::MsgError::WriterTaken`] naming the holder.
//! * [`Outbox`]: publish in place with a fresh header; [`Latest`]: keep the newest valid
//!   message; [`Inbox`]: take every valid message.
//! * [`open_event`], [`create_notifier`], [`create_listener`]: the same-named event service
//!   for blocking waits.
//! * [`DcmNode`]: all of the above for one stack prefix.
//!
//! All ports are `ipc::Service` ports and therefore not `Send`: create them on the thread that
//! uses them.

mod event;
mod latest;
mod node;
mod outbox;
mod pubsub;
mod qos;
mod retry;

use iceoryx2::node::Node;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ipc;
use iceoryx2::sample::Sample;

pub use event::{
    EVENT_MAX_LISTENERS, EVENT_MAX_NODES, EVENT_MAX_NOTIFIERS, create_listener, create_notifier,
    open_event,
};
pub use latest::{DEFAULT_MAX_DRAIN, DrainStats, Inbox, Latest};
pub use node::{DcmNode, create_node, create_node_with};
pub use outbox::Outbox;
pub use pubsub::{DEAD_NODE_CLEANUP_WAIT, create_publisher, create_subscriber, open_pubsub};
pub use qos::{Qos, Topic};
pub use retry::Retry;

/// An iceoryx2 inter-process node.
pub type IpcNode = Node<ipc::Service>;
/// An opened publish-subscribe service carrying `T`.
pub type PubSubService<T> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>;
/// An opened event service.
pub type EventService = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;
/// A publisher of `T`.
pub type Pub<T> = Publisher<ipc::Service, T, ()>;
/// A subscriber of `T`.
pub type Sub<T> = Subscriber<ipc::Service, T, ()>;
/// A received sample of `T` (a read-only view into shared memory).
pub type IpcSample<T> = Sample<ipc::Service, T, ()>;
