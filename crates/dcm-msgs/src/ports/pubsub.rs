//! Opening publish-subscribe services and creating their ports, with retry.

use iceoryx2::node::{NodeDetails, NodeView};
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeCreateError, PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};

use super::{IpcNode, Pub, PubSubService, Qos, Retry, Sub};
use crate::{Message, MsgError};

/// Opens the publish-subscribe service `name` for payload `T`, creating it with `qos` if it does
/// not exist yet. Transient failures (dead nodes occupying slots, concurrent creation or
/// removal) are retried with dead-node cleanup in between.
///
/// Fails with `IncompatibleTypes` inside [`MsgError::Ipc`] when the service exists with another
/// payload type — including the same type from a build with a different [`crate::MSG_VERSION`].
pub fn open_pubsub<T: Message>(
    node: &IpcNode,
    name: &ServiceName,
    qos: &Qos,
    retry: &Retry,
) -> Result<PubSubService<T>, MsgError> {
    retry.run(
        &format!("open/create {} service {:?}", T::KIND, name.as_str()),
        || {
            node.service_builder(name)
                .publish_subscribe::<T>()
                .enable_safe_overflow(qos.enable_safe_overflow)
                .subscriber_max_buffer_size(qos.max_buffer_size())
                .history_size(qos.history_size)
                .subscriber_max_borrowed_samples(qos.subscriber_max_borrowed_samples)
                .max_publishers(qos.max_publishers)
                .max_subscribers(qos.max_subscribers)
                .max_nodes(qos.max_nodes)
                .open_or_create()
        },
        open_is_transient,
        || {
            node.try_cleanup_dead_nodes();
        },
    )
}

/// How long [`create_publisher`] waits, per dead node, for another process that is already
/// removing that node's resources (single-writer services only; off the hard loop, at start).
pub const DEAD_NODE_CLEANUP_WAIT: std::time::Duration = std::time::Duration::from_millis(500);

/// Creates a publisher that never blocks: at most `qos.publisher_max_loaned_samples` loans, and
/// `DiscardData` backpressure (with safe overflow on, a full subscriber queue loses its oldest
/// sample instead). `ExceedsMaxSupportedPublishers` is retried after dead-node cleanup.
///
/// **Single-writer services** (`qos.max_publishers == 1`: commands, task places): dead nodes are
/// cleaned up *before* the first attempt (waiting up to [`DEAD_NODE_CLEANUP_WAIT`] per node for
/// a cleanup already under way elsewhere), so the slot of a crashed (kill -9) predecessor is
/// freed and a restarted process gets it. When the slot stays taken (a live process holds it),
/// the result is [`MsgError::WriterTaken`] naming the holder's node, pid and executable. A
/// service that exists with room for more than one publisher (created by an older build that
/// is still running) is refused too: it would not keep a second writer out.
pub fn create_publisher<T: Message>(
    node: &IpcNode,
    service: &PubSubService<T>,
    qos: &Qos,
    retry: &Retry,
) -> Result<Pub<T>, MsgError> {
    let single = qos.max_publishers == 1;
    if single {
        let offered = service.static_config().max_publishers();
        if offered != 1 {
            return Err(MsgError::Ipc(format!(
                "service {:?} exists with room for {offered} publishers, not one (created by a \
                 process of an older build that is still running); stop every process on this \
                 prefix and start them again",
                service.name().as_str()
            )));
        }
        // Waits for a cleanup another process may have under way, so a crashed writer's slot
        // is free before the first attempt.
        node.blocking_cleanup_dead_nodes(DEAD_NODE_CLEANUP_WAIT);
    }
    let created = retry.attempt(
        || {
            service
                .publisher_builder()
                .max_loaned_samples(qos.publisher_max_loaned_samples)
                .backpressure_strategy(BackpressureStrategy::DiscardData)
                .create()
        },
        |e| matches!(e, PublisherCreateError::ExceedsMaxSupportedPublishers),
        || {
            node.try_cleanup_dead_nodes();
        },
    );
    match created {
        Ok(p) => Ok(p),
        Err((PublisherCreateError::ExceedsMaxSupportedPublishers, _)) if single => {
            Err(MsgError::WriterTaken {
                service: service.name().as_str().to_owned(),
                holder: publisher_holders(service),
            })
        }
        Err((e, attempt)) => Err(MsgError::Ipc(format!(
            "create {} publisher failed after {attempt} attempt(s): {e:?}",
            T::KIND
        ))),
    }
}

/// Who holds the publishers of `service`: for each publisher's node its name, pid, executable
/// and whether it is alive, as far as this process may inspect it.
fn publisher_holders<T: Message>(service: &PubSubService<T>) -> String {
    let mut ids = Vec::new();
    service.dynamic_config().list_publishers(|p| {
        ids.push(p.node_id);
        CallbackProgression::Continue
    });
    let mut holders = Vec::new();
    // A failed listing leaves the holders unknown; the error still names the service.
    let _ = service.nodes(|state| {
        if ids.contains(state.node_id()) {
            holders.push(describe_node(&state));
        }
        CallbackProgression::Continue
    });
    if holders.is_empty() {
        "an unknown process".to_owned()
    } else {
        holders.join(", ")
    }
}

/// One node's description for [`MsgError::WriterTaken`].
fn describe_node(state: &NodeState<ipc::Service>) -> String {
    let who = |details: &Option<NodeDetails>| match details {
        Some(d) => format!(
            "node {:?} (pid {}, executable {})",
            d.name().as_str(),
            d.process_id(),
            d.executable()
        ),
        None => format!("node {:?}", state.node_id()),
    };
    match state {
        NodeState::Alive(v) => format!("{}, alive", who(v.details())),
        NodeState::Dead(v) => format!(
            "{}, dead but not yet cleaned up (another process is removing it, or this user may \
             not)",
            who(v.details())
        ),
        NodeState::Inaccessible(id) => {
            format!("node {id:?} of another user (this user may not inspect it)")
        }
        NodeState::Undefined(id) => format!("node {id:?} in an undefined state"),
    }
}

/// Creates a subscriber with a queue of `buffer` samples (`qos.buffer_size` for a
/// [`crate::ports::Latest`], `qos.inbox_buffer_size` for an [`crate::ports::Inbox`]; at most
/// the service's maximum) that requests the service's history.
/// `ExceedsMaxSupportedSubscribers` is retried after dead-node cleanup.
pub fn create_subscriber<T: Message>(
    node: &IpcNode,
    service: &PubSubService<T>,
    buffer: usize,
    retry: &Retry,
) -> Result<Sub<T>, MsgError> {
    retry.run(
        &format!("create {} subscriber", T::KIND),
        || service.subscriber_builder().buffer_size(buffer).create(),
        |e| matches!(e, SubscriberCreateError::ExceedsMaxSupportedSubscribers),
        || {
            node.try_cleanup_dead_nodes();
        },
    )
}

/// Errors of `open_or_create` that cleanup or a short wait can clear.
fn open_is_transient(e: &PublishSubscribeOpenOrCreateError) -> bool {
    match e {
        PublishSubscribeOpenOrCreateError::SystemInFlux => true,
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(o) => matches!(
            o,
            PublishSubscribeOpenError::ExceedsMaxNumberOfNodes
                | PublishSubscribeOpenError::IsMarkedForDestruction
                | PublishSubscribeOpenError::HangsInCreation
        ),
        PublishSubscribeOpenOrCreateError::PublishSubscribeCreateError(c) => matches!(
            c,
            PublishSubscribeCreateError::IsBeingCreatedByAnotherInstance
                | PublishSubscribeCreateError::AlreadyExists
                | PublishSubscribeCreateError::HangsInCreation
        ),
    }
}
