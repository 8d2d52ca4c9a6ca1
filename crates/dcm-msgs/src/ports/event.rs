//! Event services paired with publish-subscribe services, for blocking waits.
//!
//! iceoryx2 cannot wake a thread on a subscriber; only event listeners can block (alone or in a
//! `WaitSet`). The upstream pattern is an event service with the same name as the data service:
//! the publisher calls `notify()` after `send()`, the consumer waits on its listener and then
//! drains its subscriber. The controller does not need this (it polls on its own timer); the
//! bridge and ingest may use it to sleep until data arrives.

use iceoryx2::port::listener::{Listener, ListenerCreateError};
use iceoryx2::port::notifier::{Notifier, NotifierCreateError};
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::{EventCreateError, EventOpenError, EventOpenOrCreateError};

use super::{EventService, IpcNode, Retry};
use crate::MsgError;

/// Notifiers per event service.
pub const EVENT_MAX_NOTIFIERS: usize = 4;
/// Listeners per event service.
pub const EVENT_MAX_LISTENERS: usize = 8;
/// Nodes per event service.
pub const EVENT_MAX_NODES: usize = 16;

/// Opens (or creates) the event service `name`. Transient failures are retried with dead-node
/// cleanup in between.
pub fn open_event(
    node: &IpcNode,
    name: &ServiceName,
    retry: &Retry,
) -> Result<EventService, MsgError> {
    retry.run(
        &format!("open/create event service {:?}", name.as_str()),
        || {
            node.service_builder(name)
                .event()
                .max_notifiers(EVENT_MAX_NOTIFIERS)
                .max_listeners(EVENT_MAX_LISTENERS)
                .max_nodes(EVENT_MAX_NODES)
                .open_or_create()
        },
        event_open_is_transient,
        || {
            node.try_cleanup_dead_nodes();
        },
    )
}

/// Creates a notifier on `service`; `ExceedsMaxSupportedNotifiers` is retried after cleanup.
pub fn create_notifier(
    node: &IpcNode,
    service: &EventService,
    retry: &Retry,
) -> Result<Notifier<ipc::Service>, MsgError> {
    retry.run(
        "create notifier",
        || service.notifier_builder().create(),
        |e| matches!(e, NotifierCreateError::ExceedsMaxSupportedNotifiers),
        || {
            node.try_cleanup_dead_nodes();
        },
    )
}

/// Creates a listener on `service`; `ExceedsMaxSupportedListeners` is retried after cleanup.
pub fn create_listener(
    node: &IpcNode,
    service: &EventService,
    retry: &Retry,
) -> Result<Listener<ipc::Service>, MsgError> {
    retry.run(
        "create listener",
        || service.listener_builder().create(),
        |e| matches!(e, ListenerCreateError::ExceedsMaxSupportedListeners),
        || {
            node.try_cleanup_dead_nodes();
        },
    )
}

/// Errors of the event `open_or_create` that cleanup or a short wait can clear.
fn event_open_is_transient(e: &EventOpenOrCreateError) -> bool {
    match e {
        EventOpenOrCreateError::SystemInFlux => true,
        EventOpenOrCreateError::EventOpenError(o) => matches!(
            o,
            EventOpenError::ExceedsMaxNumberOfNodes
                | EventOpenError::IsMarkedForDestruction
                | EventOpenError::HangsInCreation
        ),
        EventOpenOrCreateError::EventCreateError(c) => matches!(
            c,
            EventCreateError::IsBeingCreatedByAnotherInstance | EventCreateError::AlreadyExists
        ),
    }
}
