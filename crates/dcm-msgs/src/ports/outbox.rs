//! [`Outbox`]: a publisher that writes messages in place and stamps their headers.

use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;

use super::{EventService, Pub, PubSubService};
use crate::{Header, Message, MsgError, monotonic_ns};

/// Publishes one payload type. Every message is written straight into the loaned shared memory
/// (never built on the stack), validated, given a fresh [`Header`] (sequence number, publish
/// time) and sent; if an event notifier is attached, listeners are woken after the send.
///
/// Sending never blocks: the services have safe overflow on and the publisher uses
/// `DiscardData` backpressure.
pub struct Outbox<T: Message> {
    publisher: Pub<T>,
    notifier: Option<Notifier<ipc::Service>>,
    next_seq: u64,
    notify_failures: u64,
    // Kept so the services outlive the ports (the ports also hold references; this makes the
    // ownership explicit). Declared last: dropped after the ports.
    _service: PubSubService<T>,
    _event: Option<EventService>,
}

impl<T: Message> Outbox<T> {
    /// Wraps a publisher; `notifier` (with its event service) is optional.
    pub fn new(
        service: PubSubService<T>,
        publisher: Pub<T>,
        notifier: Option<(EventService, Notifier<ipc::Service>)>,
    ) -> Self {
        let (event, notifier) = match notifier {
            Some((e, n)) => (Some(e), Some(n)),
            None => (None, None),
        };
        Self {
            publisher,
            notifier,
            next_seq: 1,
            notify_failures: 0,
            _service: service,
            _event: event,
        }
    }

    /// Loans a sample, initialises it in place ([`Message::init_in_place`]: header, counts and
    /// arrays zeroed — except the model's Cholesky array), lets `fill` write the payload, then
    /// validates it, stamps the header (`seq`, `stamp_ns = monotonic_ns()`) and sends it.
    ///
    /// Returns the number of subscribers that received it. If `fill` or the validation fails,
    /// nothing is sent and the sample goes back to the pool.
    pub fn publish_in_place<F>(&mut self, fill: F) -> Result<usize, MsgError>
    where
        F: FnOnce(&mut T) -> Result<(), MsgError>,
    {
        let mut sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| MsgError::ipc(&format!("loan {}", T::KIND), e))?;
        {
            let msg = T::init_in_place(sample.payload_mut());
            fill(msg)?;
            *msg.header_mut() = Header::new(self.next_seq, monotonic_ns());
            msg.validate()?;
        }
        // SAFETY: init_in_place (implemented only in this crate; the trait is sealed) initialised
        // every field that is not MaybeUninit, and `fill` could only write valid values.
        let sample = unsafe { sample.assume_init() };
        let receivers = sample
            .send()
            .map_err(|e| MsgError::ipc(&format!("send {}", T::KIND), e))?;
        self.next_seq += 1;
        if let Some(n) = &self.notifier
            && n.notify().is_err()
        {
            self.notify_failures += 1;
        }
        Ok(receivers)
    }

    /// Publishes a copy of `msg` (for the small payloads). Its header is replaced by a fresh one.
    pub fn publish_copy(&mut self, msg: &T) -> Result<usize, MsgError>
    where
        T: Copy,
    {
        self.publish_in_place(|m| {
            *m = *msg;
            Ok(())
        })
    }

    /// Connects new subscribers and hands them the history (iceoryx2 does this on every send;
    /// call it each loop iteration when sends are rare, e.g. for the model and task places, so
    /// that a late subscriber gets the last value without waiting for the next send).
    pub fn update_connections(&self) -> Result<(), MsgError> {
        self.publisher
            .update_connections()
            .map_err(|e| MsgError::ipc(&format!("update {} connections", T::KIND), e))
    }

    /// The sequence number the next message will carry (starts at 1).
    pub fn next_seq(&self) -> u64 {
        self.next_seq
    }

    /// How many `notify()` calls failed after a successful send (the data was delivered; only
    /// the wake-up was lost).
    pub fn notify_failures(&self) -> u64 {
        self.notify_failures
    }

    /// The underlying iceoryx2 publisher.
    pub fn publisher(&self) -> &Pub<T> {
        &self.publisher
    }
}

impl<T: Message> core::fmt::Debug for Outbox<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Outbox")
            .field("kind", &T::KIND)
            .field("next_seq", &self.next_seq)
            .field("notify", &self.notifier.is_some())
            .field("notify_failures", &self.notify_failures)
            .finish()
    }
}
