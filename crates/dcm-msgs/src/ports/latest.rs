//! Receiving: [`Latest`] keeps only the newest valid message; [`Inbox`] hands over every valid
//! message. Both check every header and count on arrival and count what they reject.

use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;

use super::{EventService, IpcSample, PubSubService, Sub};
use crate::{Message, MsgError};

/// Most samples one [`Latest::poll`] / [`Inbox::drain`] takes by default, so a publisher that
/// floods the queue cannot keep a real-time loop spinning.
pub const DEFAULT_MAX_DRAIN: usize = 256;

/// What one drain saw.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct DrainStats {
    /// Valid messages taken.
    pub accepted: u64,
    /// Messages rejected by [`Message::validate`].
    pub rejected: u64,
    /// Why the last rejected message was rejected.
    pub last_rejection: Option<MsgError>,
}

/// Receives from one subscriber, waking on an optional event listener.
struct Receiver<T: Message> {
    subscriber: Sub<T>,
    listener: Option<Listener<ipc::Service>>,
    // Declared last: dropped after the ports.
    _service: PubSubService<T>,
    _event: Option<EventService>,
}

impl<T: Message> Receiver<T> {
    fn new(
        service: PubSubService<T>,
        subscriber: Sub<T>,
        listener: Option<(EventService, Listener<ipc::Service>)>,
    ) -> Self {
        let (event, listener) = match listener {
            Some((e, l)) => (Some(e), Some(l)),
            None => (None, None),
        };
        Self {
            subscriber,
            listener,
            _service: service,
            _event: event,
        }
    }

    /// Takes up to `max` samples; valid ones go to `keep`, invalid ones are counted and dropped.
    fn drain(
        &self,
        max: usize,
        stats: &mut DrainStats,
        mut keep: impl FnMut(IpcSample<T>),
    ) -> Result<(), MsgError> {
        for _ in 0..max {
            let sample = self
                .subscriber
                .receive()
                .map_err(|e| MsgError::ipc(&format!("receive {}", T::KIND), e))?;
            let Some(sample) = sample else {
                break;
            };
            match sample.payload().validate() {
                Ok(()) => {
                    stats.accepted += 1;
                    keep(sample);
                }
                Err(e) => {
                    stats.rejected += 1;
                    stats.last_rejection = Some(e);
                }
            }
        }
        Ok(())
    }

    /// Blocks until notified or `timeout` passes; false without a listener or on timeout.
    fn wait(&self, timeout: Duration) -> Result<bool, MsgError> {
        let Some(listener) = &self.listener else {
            return Ok(false);
        };
        let n = listener
            .timed_wait(|_| {}, timeout)
            .map_err(|e| MsgError::ipc(&format!("wait for {}", T::KIND), e))?;
        Ok(n > 0)
    }
}

/// Keeps the newest valid message of a service, read in place from shared memory (no copy —
/// this is how the controller reads the 16 MB [`crate::ModelSnapshot`]).
///
/// [`Latest::poll`] drains the subscriber: every received sample is validated (magic, version,
/// counts); valid ones replace the kept one, invalid ones are counted and dropped. The kept
/// sample stays borrowed from iceoryx2 until replaced or [`Latest::clear`]ed, which is why the
/// services allow two borrowed samples per subscriber.
pub struct Latest<T: Message> {
    // Declared first: the kept sample is returned before the subscriber goes away.
    current: Option<IpcSample<T>>,
    receiver: Receiver<T>,
    stats: DrainStats,
    max_drain: usize,
}

impl<T: Message> Latest<T> {
    /// Wraps a subscriber; `listener` (with its event service) enables [`Latest::wait_and_poll`].
    pub fn new(
        service: PubSubService<T>,
        subscriber: Sub<T>,
        listener: Option<(EventService, Listener<ipc::Service>)>,
    ) -> Self {
        Self {
            current: None,
            receiver: Receiver::new(service, subscriber, listener),
            stats: DrainStats::default(),
            max_drain: DEFAULT_MAX_DRAIN,
        }
    }

    /// Sets how many samples one poll takes at most (at least 1).
    pub fn set_max_drain(&mut self, max: usize) {
        self.max_drain = max.max(1);
    }

    /// Drains the subscriber without blocking. Returns true when a newer valid message replaced
    /// the kept one.
    pub fn poll(&mut self) -> Result<bool, MsgError> {
        let mut updated = false;
        let current = &mut self.current;
        self.receiver
            .drain(self.max_drain, &mut self.stats, |sample| {
                // Dropping the previous sample returns it to the publisher's pool.
                *current = Some(sample);
                updated = true;
            })?;
        Ok(updated)
    }

    /// Polls; if nothing new arrived, blocks on the event listener for up to `timeout` and polls
    /// again. Without a listener this is [`Latest::poll`].
    pub fn wait_and_poll(&mut self, timeout: Duration) -> Result<bool, MsgError> {
        if self.poll()? {
            return Ok(true);
        }
        if self.receiver.wait(timeout)? {
            return self.poll();
        }
        Ok(false)
    }

    /// The newest valid message, if any arrived.
    pub fn get(&self) -> Option<&T> {
        self.current.as_ref().map(|s| s.payload())
    }

    /// Forgets the kept message (e.g. when it became too old to use) and returns its sample to
    /// the publisher.
    pub fn clear(&mut self) {
        self.current = None;
    }

    /// Valid messages accepted since creation (including those replaced before being read).
    pub fn accepted(&self) -> u64 {
        self.stats.accepted
    }

    /// Messages rejected since creation.
    pub fn rejected(&self) -> u64 {
        self.stats.rejected
    }

    /// Why the last rejected message was rejected.
    pub fn last_rejection(&self) -> Option<&MsgError> {
        self.stats.last_rejection.as_ref()
    }

    /// The underlying iceoryx2 subscriber.
    pub fn subscriber(&self) -> &Sub<T> {
        &self.receiver.subscriber
    }
}

impl<T: Message> core::fmt::Debug for Latest<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Latest")
            .field("kind", &T::KIND)
            .field("seq", &self.get().map(|m| m.header().seq))
            .field("stats", &self.stats)
            .finish()
    }
}

/// Hands over every valid message of a service, in arrival order (for RSSI batches, where each
/// batch is training data).
pub struct Inbox<T: Message> {
    receiver: Receiver<T>,
    stats: DrainStats,
}

impl<T: Message> Inbox<T> {
    /// Wraps a subscriber; `listener` (with its event service) enables [`Inbox::wait`].
    pub fn new(
        service: PubSubService<T>,
        subscriber: Sub<T>,
        listener: Option<(EventService, Listener<ipc::Service>)>,
    ) -> Self {
        Self {
            receiver: Receiver::new(service, subscriber, listener),
            stats: DrainStats::default(),
        }
    }

    /// Calls `f` on up to `max` valid messages waiting in the queue (read in place), without
    /// blocking. Returns how many were handed over and rejected in this call.
    pub fn drain(&mut self, max: usize, mut f: impl FnMut(&T)) -> Result<DrainStats, MsgError> {
        let mut now = DrainStats::default();
        self.receiver
            .drain(max, &mut now, |sample| f(sample.payload()))?;
        self.stats.accepted += now.accepted;
        self.stats.rejected += now.rejected;
        if now.last_rejection.is_some() {
            self.stats.last_rejection.clone_from(&now.last_rejection);
        }
        Ok(now)
    }

    /// Blocks on the event listener until notified or `timeout` passes. Returns false on
    /// timeout or without a listener.
    pub fn wait(&self, timeout: Duration) -> Result<bool, MsgError> {
        self.receiver.wait(timeout)
    }

    /// Totals since creation.
    pub fn stats(&self) -> &DrainStats {
        &self.stats
    }

    /// The underlying iceoryx2 subscriber.
    pub fn subscriber(&self) -> &Sub<T> {
        &self.receiver.subscriber
    }
}

impl<T: Message> core::fmt::Debug for Inbox<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Inbox")
            .field("kind", &T::KIND)
            .field("stats", &self.stats)
            .finish()
    }
}
