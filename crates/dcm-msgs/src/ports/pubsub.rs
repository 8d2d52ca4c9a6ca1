//! Opening publish-subscribe services and creating their ports, with retry.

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
                .subscriber_max_buffer_size(qos.buffer_size)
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

/// Creates a publisher that never blocks: at most `qos.publisher_max_loaned_samples` loans, and
/// `DiscardData` backpressure (with safe overflow on, a full subscriber queue loses its oldest
/// sample instead). `ExceedsMaxSupportedPublishers` is retried after dead-node cleanup.
pub fn create_publisher<T: Message>(
    node: &IpcNode,
    service: &PubSubService<T>,
    qos: &Qos,
    retry: &Retry,
) -> Result<Pub<T>, MsgError> {
    retry.run(
        &format!("create {} publisher", T::KIND),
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
    )
}

/// Creates a subscriber with a queue of `qos.buffer_size` that requests the service's history.
/// `ExceedsMaxSupportedSubscribers` is retried after dead-node cleanup.
pub fn create_subscriber<T: Message>(
    node: &IpcNode,
    service: &PubSubService<T>,
    qos: &Qos,
    retry: &Retry,
) -> Result<Sub<T>, MsgError> {
    retry.run(
        &format!("create {} subscriber", T::KIND),
        || {
            service
                .subscriber_builder()
                .buffer_size(qos.buffer_size)
                .create()
        },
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
