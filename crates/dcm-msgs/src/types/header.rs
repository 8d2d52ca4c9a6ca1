//! The [`Header`] that starts every message.

use iceoryx2::prelude::*;

use crate::MsgError;

/// Magic number of every dcm message: ASCII `"DCM1"` read as a big-endian `u32`.
pub const MAGIC: u32 = 0x4443_4D31;

/// Version of the message definitions in this crate. Bump it (and the `dcm::vN::` prefix of
/// every `#[type_name]`) whenever any payload's layout or meaning changes.
pub const MSG_VERSION: u32 = 1;

/// First field of every message (24 bytes, no padding).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("dcm::v1::Header")]
pub struct Header {
    /// Always [`MAGIC`].
    pub magic: u32,
    /// Always [`MSG_VERSION`].
    pub version: u32,
    /// Per-publisher sequence number, starting at 1 and increasing by 1 per message sent. It
    /// restarts when the publishing process restarts.
    pub seq: u64,
    /// When the message was published, in `CLOCK_MONOTONIC` nanoseconds
    /// ([`crate::monotonic_ns`]). Measurement times live in the payload's own stamps.
    pub stamp_ns: u64,
}

impl Header {
    /// A header with this build's magic and version.
    pub const fn new(seq: u64, stamp_ns: u64) -> Self {
        Self {
            magic: MAGIC,
            version: MSG_VERSION,
            seq,
            stamp_ns,
        }
    }

    /// Rejects a header whose magic or version differs from this build's.
    pub fn check(&self) -> Result<(), MsgError> {
        if self.magic != MAGIC {
            return Err(MsgError::BadMagic {
                found: self.magic,
                expected: MAGIC,
            });
        }
        if self.version != MSG_VERSION {
            return Err(MsgError::VersionMismatch {
                ours: MSG_VERSION,
                theirs: self.version,
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn magic_spells_dcm1() {
        assert_eq!(&MAGIC.to_be_bytes(), b"DCM1");
    }

    #[test]
    fn fresh_header_passes() {
        assert_eq!(Header::new(7, 9).check(), Ok(()));
    }

    #[test]
    fn wrong_magic_rejected() {
        let mut h = Header::new(1, 2);
        h.magic = 0xDEAD_BEEF;
        assert_eq!(
            h.check(),
            Err(MsgError::BadMagic {
                found: 0xDEAD_BEEF,
                expected: MAGIC
            })
        );
        // An all-zero (never initialised) header is rejected too.
        h.magic = 0;
        h.version = 0;
        assert!(matches!(
            h.check(),
            Err(MsgError::BadMagic { found: 0, .. })
        ));
    }

    #[test]
    fn wrong_version_rejected() {
        let mut h = Header::new(1, 2);
        h.version = MSG_VERSION + 1;
        assert_eq!(
            h.check(),
            Err(MsgError::VersionMismatch {
                ours: MSG_VERSION,
                theirs: MSG_VERSION + 1
            })
        );
    }
}
