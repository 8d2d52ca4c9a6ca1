//! Nodes: [`create_node`] and the convenience [`DcmNode`] that opens every dcm service.

use iceoryx2::node::CleanupState;
use iceoryx2::prelude::*;

use super::{
    Inbox, IpcNode, Latest, Outbox, Qos, Retry, Topic, create_listener, create_notifier,
    create_publisher, create_subscriber, open_event, open_pubsub,
};
use crate::{Message, MsgError, services};

/// Creates an iceoryx2 node named `name` with iceoryx2's own signal handling **disabled**
/// (`SignalHandlingMode::Disabled`): the dcm daemons install their own SIGINT/SIGTERM handling
/// (signal-hook) and must stay in charge of shutdown — e.g. the controller sends a stop command
/// before exiting. Dead nodes of crashed processes are cleaned up on creation (iceoryx2's
/// default).
pub fn create_node(name: &str) -> Result<IpcNode, MsgError> {
    create_node_with(name, SignalHandlingMode::Disabled)
}

/// Creates a node with an explicit [`SignalHandlingMode`].
pub fn create_node_with(name: &str, mode: SignalHandlingMode) -> Result<IpcNode, MsgError> {
    let node_name = NodeName::new(name).map_err(|e| MsgError::InvalidName {
        name: name.to_owned(),
        reason: format!("{e:?}"),
    })?;
    NodeBuilder::new()
        .name(&node_name)
        .signal_handling_mode(mode)
        .create::<ipc::Service>()
        .map_err(|e| MsgError::ipc(&format!("create node {name:?}"), e))
}

/// A node of one dcm stack (one service-name prefix) that opens services with the settings of
/// the [`Topic`] table and creates ports with retry.
pub struct DcmNode {
    node: IpcNode,
    prefix: String,
    retry: Retry,
}

impl DcmNode {
    /// Creates node `name` (signals left to the caller, see [`create_node`]) for the stack with
    /// service prefix `prefix` (`""` for production, [`services::unique_prefix`] in tests).
    pub fn new(name: &str, prefix: &str) -> Result<Self, MsgError> {
        Ok(Self {
            node: create_node(name)?,
            prefix: prefix.to_owned(),
            retry: Retry::default(),
        })
    }

    /// Replaces the retry policy used for every service and port.
    pub fn with_retry(mut self, retry: Retry) -> Self {
        self.retry = retry;
        self
    }

    /// The iceoryx2 node.
    pub fn node(&self) -> &IpcNode {
        &self.node
    }

    /// The service-name prefix.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// The retry policy.
    pub fn retry(&self) -> &Retry {
        &self.retry
    }

    /// Full service name of `base` in this stack.
    pub fn service_name(&self, base: &str) -> Result<ServiceName, MsgError> {
        services::service_name(&self.prefix, base)
    }

    /// Removes the resources of dead nodes (crashed processes) now.
    pub fn cleanup_dead_nodes(&self) -> CleanupState {
        self.node.try_cleanup_dead_nodes()
    }

    /// An [`Outbox`] for topic `T`.
    pub fn outbox<T: Topic>(&self) -> Result<Outbox<T>, MsgError> {
        self.outbox_on::<T>(T::SERVICE, &T::QOS, false)
    }

    /// An [`Outbox`] for topic `T` that also notifies the same-named event service after each
    /// send.
    pub fn notifying_outbox<T: Topic>(&self) -> Result<Outbox<T>, MsgError> {
        self.outbox_on::<T>(T::SERVICE, &T::QOS, true)
    }

    /// A [`Latest`] for topic `T`.
    pub fn latest<T: Topic>(&self) -> Result<Latest<T>, MsgError> {
        self.latest_on::<T>(T::SERVICE, &T::QOS, false)
    }

    /// A [`Latest`] for topic `T` that can block on the same-named event service.
    pub fn waitable_latest<T: Topic>(&self) -> Result<Latest<T>, MsgError> {
        self.latest_on::<T>(T::SERVICE, &T::QOS, true)
    }

    /// An [`Inbox`] for topic `T`.
    pub fn inbox<T: Topic>(&self) -> Result<Inbox<T>, MsgError> {
        self.inbox_on::<T>(T::SERVICE, &T::QOS, false)
    }

    /// An [`Inbox`] for topic `T` that can block on the same-named event service.
    pub fn waitable_inbox<T: Topic>(&self) -> Result<Inbox<T>, MsgError> {
        self.inbox_on::<T>(T::SERVICE, &T::QOS, true)
    }

    /// An [`Outbox`] on service `base` with explicit settings (for tests and tools).
    pub fn outbox_on<T: Message>(
        &self,
        base: &str,
        qos: &Qos,
        notify: bool,
    ) -> Result<Outbox<T>, MsgError> {
        let name = self.service_name(base)?;
        let service = open_pubsub::<T>(&self.node, &name, qos, &self.retry)?;
        let publisher = create_publisher(&self.node, &service, qos, &self.retry)?;
        let notifier = if notify {
            let event = open_event(&self.node, &name, &self.retry)?;
            let notifier = create_notifier(&self.node, &event, &self.retry)?;
            Some((event, notifier))
        } else {
            None
        };
        Ok(Outbox::new(service, publisher, notifier))
    }

    /// A [`Latest`] on service `base` with explicit settings.
    pub fn latest_on<T: Message>(
        &self,
        base: &str,
        qos: &Qos,
        wait: bool,
    ) -> Result<Latest<T>, MsgError> {
        let (service, subscriber, listener) =
            self.receiver_parts::<T>(base, qos, qos.buffer_size, wait)?;
        Ok(Latest::new(service, subscriber, listener))
    }

    /// An [`Inbox`] on service `base` with explicit settings.
    pub fn inbox_on<T: Message>(
        &self,
        base: &str,
        qos: &Qos,
        wait: bool,
    ) -> Result<Inbox<T>, MsgError> {
        let (service, subscriber, listener) =
            self.receiver_parts::<T>(base, qos, qos.inbox_buffer_size, wait)?;
        Ok(Inbox::new(service, subscriber, listener))
    }

    #[allow(clippy::type_complexity)]
    fn receiver_parts<T: Message>(
        &self,
        base: &str,
        qos: &Qos,
        buffer: usize,
        wait: bool,
    ) -> Result<
        (
            super::PubSubService<T>,
            super::Sub<T>,
            Option<(
                super::EventService,
                iceoryx2::port::listener::Listener<ipc::Service>,
            )>,
        ),
        MsgError,
    > {
        let name = self.service_name(base)?;
        let service = open_pubsub::<T>(&self.node, &name, qos, &self.retry)?;
        let subscriber = create_subscriber(&self.node, &service, buffer, &self.retry)?;
        let listener = if wait {
            let event = open_event(&self.node, &name, &self.retry)?;
            let listener = create_listener(&self.node, &event, &self.retry)?;
            Some((event, listener))
        } else {
            None
        };
        Ok((service, subscriber, listener))
    }
}

impl core::fmt::Debug for DcmNode {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("DcmNode")
            .field("name", &self.node.name().as_str())
            .field("prefix", &self.prefix)
            .field("retry", &self.retry)
            .finish()
    }
}
