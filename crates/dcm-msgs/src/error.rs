//! The one error type of this crate, [`MsgError`].

/// Everything that can go wrong when building, checking, publishing or receiving a dcm message.
///
/// Checks on received data never panic: every malformed field is reported with one of these
/// variants, so a process built from a different revision refuses to talk instead of misreading
/// shared memory.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MsgError {
    /// The header's magic number is not [`crate::MAGIC`]: the memory does not hold a dcm message
    /// (or it was never initialised).
    #[error("bad magic {found:#010x}, expected {expected:#010x}")]
    BadMagic {
        /// The magic number found.
        found: u32,
        /// The magic number this build expects ([`crate::MAGIC`]).
        expected: u32,
    },
    /// The header's version is not [`crate::MSG_VERSION`]: the sender was built from a different
    /// revision of the message definitions.
    #[error("message version mismatch: ours {ours}, theirs {theirs}")]
    VersionMismatch {
        /// The version this build speaks ([`crate::MSG_VERSION`]).
        ours: u32,
        /// The version found in the message.
        theirs: u32,
    },
    /// A count field claims more entries than its fixed-capacity array holds.
    #[error("{field}: count {count} exceeds capacity {capacity}")]
    CountOverflow {
        /// The count field's name.
        field: &'static str,
        /// The count found.
        count: usize,
        /// The array's capacity.
        capacity: usize,
    },
    /// A push into a fixed-capacity array that is already full.
    #[error("{field}: full (capacity {capacity})")]
    Full {
        /// The array's name.
        field: &'static str,
        /// The array's capacity.
        capacity: usize,
    },
    /// An index at or beyond the number of valid entries.
    #[error("{field}: index {index} out of range (len {len})")]
    IndexOutOfRange {
        /// The array's name.
        field: &'static str,
        /// The index asked for.
        index: usize,
        /// The number of valid entries.
        len: usize,
    },
    /// A slice argument has the wrong length (e.g. Cholesky row `i` must have `i + 1` entries).
    #[error("{field}: expected length {expected}, got {got}")]
    BadLength {
        /// The argument's name.
        field: &'static str,
        /// The required length.
        expected: usize,
        /// The length given.
        got: usize,
    },
    /// An enumeration field holds a value this build does not define.
    #[error("{field}: unknown value {value}")]
    UnknownValue {
        /// The field's name.
        field: &'static str,
        /// The value found.
        value: u32,
    },
    /// A field holds a value of a defined kind but out of its range (a barrier parameter
    /// that is not finite).
    #[error("{field}: {reason}")]
    InvalidValue {
        /// The field's name.
        field: &'static str,
        /// What the value must be.
        reason: &'static str,
    },
    /// A service or node name is not acceptable to iceoryx2 (too long, bad characters, empty).
    #[error("invalid name {name:?}: {reason}")]
    InvalidName {
        /// The rejected name.
        name: String,
        /// Why it was rejected.
        reason: String,
    },
    /// A single-writer service (one publisher at most, see [`crate::ports::Qos::max_publishers`])
    /// already has its publisher, held by a live process — or by a dead one whose resources
    /// this process may not remove. `holder` describes who holds it as far as iceoryx2 tells.
    #[error("service {service:?} accepts one publisher and it is taken by {holder}")]
    WriterTaken {
        /// The full service name (prefix included).
        service: String,
        /// The holding node(s): name, pid, executable and state, or "an unknown process".
        holder: String,
    },
    /// An iceoryx2 operation failed; the string names the operation and iceoryx2's error.
    #[error("iceoryx2: {0}")]
    Ipc(String),
}

impl MsgError {
    /// Builds an [`MsgError::Ipc`] from the operation's name and iceoryx2's error value.
    pub(crate) fn ipc(what: &str, err: impl core::fmt::Debug) -> Self {
        MsgError::Ipc(format!("{what}: {err:?}"))
    }
}
