//! Quality-of-service settings per service, and the [`Topic`] table binding each payload type to
//! its service name and settings.
//!
//! iceoryx2 fixes these when the first process creates a service; later openers must ask for no
//! more than the service offers and must agree on safe overflow. Every dcm process uses the same
//! table, so they always agree.
//!
//! Shared memory per publisher is `max_subscribers * (buffer + borrowed) + history + loaned`
//! chunks of the payload size (iceoryx2 preallocates the worst case and zeroes it at creation).

use crate::services;
use crate::types::{
    ControllerStatus, Message, ModelSnapshot, RobotStates, RssiBatch, TaskPlaces, WheelCommands,
};

/// The iceoryx2 settings of one publish-subscribe service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Samples the queue of a [`crate::ports::Latest`] subscriber holds (newest wins).
    pub buffer_size: usize,
    /// Samples the queue of an [`crate::ports::Inbox`] subscriber holds: a consumer that wants
    /// every sample (the recorder, the gateway) gets this much slack for its own stalls before
    /// safe overflow drops the oldest. The service's maximum is the larger of the two.
    pub inbox_buffer_size: usize,
    /// Samples the publisher keeps for subscribers that connect later (0: none).
    pub history_size: usize,
    /// Samples one subscriber may hold at once. [`crate::ports::Latest`] needs 2: the one it
    /// keeps plus the one it is checking.
    pub subscriber_max_borrowed_samples: usize,
    /// Samples one publisher may have loaned at once.
    pub publisher_max_loaned_samples: usize,
    /// When a subscriber's queue is full, overwrite its oldest sample instead of failing or
    /// blocking. On for every dcm service: no publisher ever waits for a slow subscriber.
    pub enable_safe_overflow: bool,
    /// Publishers at once. 1 makes the service **single-writer**: a second publisher is refused
    /// with [`crate::MsgError::WriterTaken`] while the first lives, and a crashed predecessor's
    /// slot is freed by dead-node cleanup before the publisher is created
    /// ([`crate::ports::create_publisher`]). 2 elsewhere: room for a restarted publisher while
    /// its dead predecessor's slot is not yet cleaned up.
    pub max_publishers: usize,
    /// Subscribers at once.
    pub max_subscribers: usize,
    /// Nodes that may open the service at once.
    pub max_nodes: usize,
}

impl Qos {
    /// The queue of an [`crate::ports::Inbox`] on the "newest value" services.
    pub const RECORDER_QUEUE: usize = 64;

    /// Settings for "the newest value is what matters" data: a small queue for the control
    /// path, the last value handed to late subscribers; a recorder's [`crate::ports::Inbox`]
    /// queues [`Self::RECORDER_QUEUE`] samples (1.3 s of states at 50 Hz, 3.2 s of status at
    /// 20 Hz) so a monitor descheduled for a second loses nothing.
    pub const fn latest_value(max_publishers: usize, max_subscribers: usize) -> Self {
        Self {
            buffer_size: 2,
            inbox_buffer_size: Self::RECORDER_QUEUE,
            history_size: 1,
            subscriber_max_borrowed_samples: 2,
            publisher_max_loaned_samples: 2,
            enable_safe_overflow: true,
            max_publishers,
            max_subscribers,
            max_nodes: 16,
        }
    }

    /// Robot states (~50 Hz): newest wins; a restarted controller gets the last poses at once.
    /// Consumers check `stamp_ns` for staleness.
    pub const STATES: Qos = Qos::latest_value(2, 8);

    /// Wheel commands (control rate): newest wins. History 1 lets a restarted bridge see the
    /// last command, which it must still check against `valid_for_ms`. **One publisher**: the
    /// commands, and the stop modes they carry (`CommandMode::{FallbackStop, ShutdownStop}`),
    /// come from one controller; a second one is refused at start.
    pub const COMMANDS: Qos = Qos::latest_value(1, 4);

    /// RSSI batches: every batch matters (each sample is training data), so a deep queue: 32
    /// batches covers ~0.6 s of ingest stall at 50 batches/s before the oldest is overwritten.
    /// No history: a late subscriber would only get one stale batch. Per publisher:
    /// 4 x (32 + 2) + 0 + 2 = 138 chunks of 64 kB, ~8.9 MB.
    pub const RSSI: Qos = Qos {
        buffer_size: 32,
        inbox_buffer_size: 32,
        history_size: 0,
        subscriber_max_borrowed_samples: 2,
        publisher_max_loaned_samples: 2,
        enable_safe_overflow: true,
        max_publishers: 2,
        max_subscribers: 4,
        max_nodes: 16,
    };

    /// GP model snapshots (~16 MB each, a few per second at most): queue 1 (only the newest is
    /// useful), history 1 (a restarted controller gets the current model without waiting for
    /// the next update), one loan at a time. Two subscribers (the controller and one monitor or
    /// restarted controller) keep the shared memory at 2 x (1 + 2) + 1 + 1 = 8 chunks,
    /// ~129 MB per publisher.
    pub const MODEL: Qos = Qos {
        buffer_size: 1,
        inbox_buffer_size: 1,
        history_size: 1,
        subscriber_max_borrowed_samples: 2,
        publisher_max_loaned_samples: 1,
        enable_safe_overflow: true,
        max_publishers: 2,
        max_subscribers: 2,
        max_nodes: 16,
    };

    /// Task places (rare, operator-driven): newest wins, history 1 so a late subscriber gets the
    /// publisher's goals. **One publisher** at a time (`dcm-stack set-tasks`): two operators
    /// cannot interleave half-applied goals; the second waits or is refused.
    pub const TASKS: Qos = Qos::latest_value(1, 8);

    /// Controller status (control rate): newest wins, many monitors.
    pub const STATUS: Qos = Qos::latest_value(2, 8);

    /// The service's maximum subscriber queue (what iceoryx2 sizes its memory for).
    pub const fn max_buffer_size(&self) -> usize {
        if self.inbox_buffer_size > self.buffer_size {
            self.inbox_buffer_size
        } else {
            self.buffer_size
        }
    }

    /// Number of payload chunks iceoryx2 preallocates per publisher with these settings.
    pub const fn chunks_per_publisher(&self) -> usize {
        self.max_subscribers * (self.max_buffer_size() + self.subscriber_max_borrowed_samples)
            + self.history_size
            + self.publisher_max_loaned_samples
    }
}

/// A payload type with its service: the one place that binds type, name and settings.
pub trait Topic: Message {
    /// Base service name (see [`crate::services`]).
    const SERVICE: &'static str;
    /// Service settings.
    const QOS: Qos;
}

impl Topic for RobotStates {
    const SERVICE: &'static str = services::STATES;
    const QOS: Qos = Qos::STATES;
}

impl Topic for RssiBatch {
    const SERVICE: &'static str = services::RSSI;
    const QOS: Qos = Qos::RSSI;
}

impl Topic for WheelCommands {
    const SERVICE: &'static str = services::COMMANDS;
    const QOS: Qos = Qos::COMMANDS;
}

impl Topic for ModelSnapshot {
    const SERVICE: &'static str = services::MODEL;
    const QOS: Qos = Qos::MODEL;
}

impl Topic for TaskPlaces {
    const SERVICE: &'static str = services::TASKS;
    const QOS: Qos = Qos::TASKS;
}

impl Topic for ControllerStatus {
    const SERVICE: &'static str = services::STATUS;
    const QOS: Qos = Qos::STATUS;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_service_is_non_blocking_and_consistent() {
        for q in [
            Qos::STATES,
            Qos::COMMANDS,
            Qos::RSSI,
            Qos::MODEL,
            Qos::TASKS,
            Qos::STATUS,
        ] {
            assert!(q.enable_safe_overflow);
            assert!(
                q.buffer_size >= q.history_size,
                "iceoryx2 requires buffer >= history"
            );
            assert!(
                q.subscriber_max_borrowed_samples >= 2,
                "Latest holds one and checks one"
            );
        }
    }

    #[test]
    fn commands_and_tasks_have_one_writer_the_rest_room_for_a_restart() {
        assert_eq!(Qos::COMMANDS.max_publishers, 1);
        assert_eq!(Qos::TASKS.max_publishers, 1);
        for q in [Qos::STATES, Qos::RSSI, Qos::MODEL, Qos::STATUS] {
            assert!(q.max_publishers >= 2, "room for a restarted publisher");
        }
    }

    #[test]
    fn model_memory_budget() {
        // 2 x (1 + 2) + 1 + 1 = 8 chunks of 16_088_080 bytes.
        assert_eq!(Qos::MODEL.chunks_per_publisher(), 8);
        let bytes = Qos::MODEL.chunks_per_publisher() * core::mem::size_of::<ModelSnapshot>();
        assert!(bytes < 130_000_000, "{bytes}");
        // 4 x (32 + 2) + 0 + 2 = 138 chunks of 260_128 bytes (36 MB).
        assert_eq!(Qos::RSSI.chunks_per_publisher(), 138);
    }

    #[test]
    fn recorder_queues_fit_in_memory_and_latest_stays_small() {
        // The control path's `Latest` queues stay at 2; an `Inbox` (the recorder) gets 64.
        let sizes = [
            (Qos::STATES, core::mem::size_of::<RobotStates>()),
            (Qos::COMMANDS, core::mem::size_of::<WheelCommands>()),
            (Qos::TASKS, core::mem::size_of::<TaskPlaces>()),
            (Qos::STATUS, core::mem::size_of::<ControllerStatus>()),
        ];
        for (q, payload) in sizes {
            assert_eq!(q.buffer_size, 2);
            assert_eq!(q.inbox_buffer_size, Qos::RECORDER_QUEUE);
            assert_eq!(q.max_buffer_size(), Qos::RECORDER_QUEUE);
            let bytes = q.chunks_per_publisher() * payload;
            assert!(bytes < 48_000_000, "{bytes} bytes per publisher");
        }
        for q in [Qos::RSSI, Qos::MODEL] {
            assert_eq!(q.max_buffer_size(), q.buffer_size);
        }
    }

    #[test]
    fn topics_use_distinct_services() {
        let names = [
            RobotStates::SERVICE,
            RssiBatch::SERVICE,
            WheelCommands::SERVICE,
            ModelSnapshot::SERVICE,
            TaskPlaces::SERVICE,
            ControllerStatus::SERVICE,
        ];
        let mut sorted = names.to_vec();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(sorted.len(), names.len());
    }
}
