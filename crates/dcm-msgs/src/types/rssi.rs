//! RSSI measurements: [`RssiBatch`] (published by the bridge, consumed by ingest).

use iceoryx2::prelude::*;

use super::{Header, MAX_LINKS, bounded, bounded_mut, push_bounded, zeroable_message};
use crate::MsgError;

/// One measurement: robot `rx` heard robot `tx` at `rssi_db` (16 bytes, no padding).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("dcm::v1::RssiSample")]
pub struct RssiSample {
    /// Transmitting robot id.
    pub tx: u16,
    /// Receiving (measuring) robot id.
    pub rx: u16,
    /// Received signal strength (dB).
    pub rssi_db: f32,
    /// When `rx` measured it (`CLOCK_MONOTONIC` ns, on the base station's clock).
    pub stamp_ns: u64,
}

/// A batch of RSSI samples (64544 bytes); one batch can hold every directed link once.
/// Service [`crate::services::RSSI`].
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("dcm::v1::RssiBatch")]
pub struct RssiBatch {
    /// Magic, version, sequence, publish time.
    pub header: Header,
    /// Number of valid entries at the start of `samples`.
    pub count: u32,
    /// Padding, always zero.
    pub _reserved: u32,
    /// The samples; only the first `count` are valid.
    pub samples: [RssiSample; MAX_LINKS],
}

zeroable_message!(RssiBatch, "RssiBatch");

impl RssiBatch {
    /// The valid samples, or [`MsgError::CountOverflow`] if `count` exceeds [`MAX_LINKS`].
    pub fn as_slice(&self) -> Result<&[RssiSample], MsgError> {
        bounded("RssiBatch.count", self.count, &self.samples)
    }

    /// The valid samples, mutable.
    pub fn as_mut_slice(&mut self) -> Result<&mut [RssiSample], MsgError> {
        bounded_mut("RssiBatch.count", self.count, &mut self.samples)
    }

    /// Appends a sample; [`MsgError::Full`] when [`MAX_LINKS`] are present.
    pub fn push(&mut self, sample: RssiSample) -> Result<(), MsgError> {
        push_bounded(
            "RssiBatch.samples",
            &mut self.count,
            &mut self.samples,
            sample,
        )
    }

    /// Removes all samples.
    pub fn clear(&mut self) {
        self.count = 0;
    }

    fn check_counts(&self) -> Result<(), MsgError> {
        self.as_slice().map(|_| ())
    }
}
