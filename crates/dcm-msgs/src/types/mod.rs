//! Every iceoryx2 payload of the dcm stack, defined once.
//!
//! All payloads are `#[repr(C)]`, fixed-capacity and pointer-free, derive iceoryx2's
//! [`iceoryx2::prelude::ZeroCopySend`] with a versioned `#[type_name]`, and start
//! with a [`Header`]. Padding is spelled out as `_reserved` fields (always written as zero) so
//! that no byte of a message is uninitialised and the layout tests can pin every offset.
//!
//! Two guards stop processes built from different revisions from misreading each other:
//! the iceoryx2 type name carries the version (`dcm::v1::...`), so opening a service with a
//! changed type fails with `IncompatibleTypes`; and every message's [`Header`] carries
//! [`MAGIC`] and [`MSG_VERSION`], checked by [`Message::validate`] on every receive.
//!
//! Count fields are never trusted: accessors such as
//! [`RobotStates::as_slice`] return [`crate::MsgError::CountOverflow`]
//! instead of indexing past the array.

mod commands;
mod header;
mod model;
mod robots;
mod rssi;
mod status;
mod tasks;

#[cfg(test)]
mod layout_tests;
#[cfg(test)]
mod message_tests;

use core::mem::MaybeUninit;

use iceoryx2::prelude::ZeroCopySend;

use crate::MsgError;

pub use commands::{CommandMode, WheelCommand, WheelCommands, command_flags};
pub use header::{Header, MAGIC, MSG_VERSION};
pub use model::{
    BarrierKind, CHOL_LEN, GP_INPUT_DIM, ModelSnapshot, packed_index, packed_len, packed_row_start,
};
pub use robots::{RobotState, RobotStates, robot_flags};
pub use rssi::{RssiBatch, RssiSample};
pub use status::{ControllerStatus, StepOutcome, status_flags};
pub use tasks::TaskPlaces;

/// Most robots one stack handles.
pub const MAX_ROBOTS: usize = 128;
/// Most directed links (ordered robot pairs, `i != j`) among [`MAX_ROBOTS`] robots.
pub const MAX_LINKS: usize = MAX_ROBOTS * (MAX_ROBOTS - 1);
/// Most active points of the published GP model.
pub const MAX_GP_POINTS: usize = 2000;
/// Khepera IV motor speed unit in mm/s per unit of [`WheelCommand::left`] / [`WheelCommand::right`]
/// ([`dcm_robot_model::KheperaIv::WHEEL_UNIT_MM_S`]).
pub const WHEEL_UNIT_MM_S: f64 = dcm_robot_model::KheperaIv::WHEEL_UNIT_MM_S;

mod sealed {
    /// Restricts [`super::Message`] to the types of this module: its `init_in_place` is trusted
    /// by `unsafe` code in [`crate::ports`].
    pub trait Sealed {}
}

/// What every dcm payload provides. Implemented only by the payload types of this crate (the
/// trait is sealed).
pub trait Message: sealed::Sealed + ZeroCopySend + core::fmt::Debug + Sized + 'static {
    /// Short human-readable type name for logs and errors.
    const KIND: &'static str;

    /// The message's header.
    fn header(&self) -> &Header;

    /// The message's header, mutable.
    fn header_mut(&mut self) -> &mut Header;

    /// Checks magic, version and every count field against its capacity.
    fn validate(&self) -> Result<(), MsgError>;

    /// Initialises a message in place, without building it on the stack: the header gets
    /// [`MAGIC`] / [`MSG_VERSION`] with `seq = 0`, `stamp_ns = 0`, every count and scalar is zero,
    /// and the arrays are zeroed — except [`ModelSnapshot`]'s Cholesky array, which is left
    /// as it is (it is `MaybeUninit` and only rows below `q` are ever read).
    ///
    /// Use it on the `MaybeUninit` payload of an iceoryx2 `loan_uninit()` sample or on a
    /// `Box::new_uninit()`.
    fn init_in_place(slot: &mut MaybeUninit<Self>) -> &mut Self;
}

/// Writes zero bytes over the first `len` bytes of `slot` (clamped to its size).
fn zero_prefix<T>(slot: &mut MaybeUninit<T>, len: usize) {
    let len = len.min(core::mem::size_of::<T>());
    // SAFETY: `slot` is valid for writes of size_of::<T>() bytes and `len` does not exceed it;
    // writing bytes into a MaybeUninit never creates an invalid value.
    unsafe { core::ptr::write_bytes(slot.as_mut_ptr().cast::<u8>(), 0, len) }
}

/// Zeroes the whole of `slot`, stamps a fresh header and returns the initialised message.
///
/// # Safety
/// The all-zero bit pattern must be a valid `T` (true for every payload here: only integers,
/// floats, arrays of them and `MaybeUninit`), and `header_of` must return `T`'s header field.
unsafe fn init_zeroed<T>(
    slot: &mut MaybeUninit<T>,
    header_of: fn(&mut T) -> &mut Header,
) -> &mut T {
    zero_prefix(slot, core::mem::size_of::<T>());
    // SAFETY: every byte is zero, which the caller guarantees is a valid T.
    let msg = unsafe { slot.assume_init_mut() };
    *header_of(msg) = Header::new(0, 0);
    msg
}

/// Returns `count` as a `usize` if it does not exceed `capacity`.
fn checked_count(field: &'static str, count: u32, capacity: usize) -> Result<usize, MsgError> {
    let count = count as usize;
    if count > capacity {
        return Err(MsgError::CountOverflow {
            field,
            count,
            capacity,
        });
    }
    Ok(count)
}

/// The first `count` entries of `items`, or an error if `count` exceeds the array.
fn bounded<'a, T>(field: &'static str, count: u32, items: &'a [T]) -> Result<&'a [T], MsgError> {
    let n = checked_count(field, count, items.len())?;
    items.get(..n).ok_or(MsgError::CountOverflow {
        field,
        count: n,
        capacity: items.len(),
    })
}

/// The first `count` entries of `items`, mutable, or an error if `count` exceeds the array.
fn bounded_mut<'a, T>(
    field: &'static str,
    count: u32,
    items: &'a mut [T],
) -> Result<&'a mut [T], MsgError> {
    let cap = items.len();
    let n = checked_count(field, count, cap)?;
    items.get_mut(..n).ok_or(MsgError::CountOverflow {
        field,
        count: n,
        capacity: cap,
    })
}

/// Appends `value` after the first `*count` entries of `items` and bumps `*count`; fails when the
/// array is full or `*count` is already out of range.
fn push_bounded<T>(
    field: &'static str,
    count: &mut u32,
    items: &mut [T],
    value: T,
) -> Result<(), MsgError> {
    let cap = items.len();
    let n = checked_count(field, *count, cap)?;
    let slot = items.get_mut(n).ok_or(MsgError::Full {
        field,
        capacity: cap,
    })?;
    *slot = value;
    *count += 1;
    Ok(())
}

/// Implements the boiler plate of [`Message`] for a payload whose all-zero bit pattern is valid.
macro_rules! zeroable_message {
    ($ty:ty, $kind:literal) => {
        impl $crate::types::sealed::Sealed for $ty {}

        impl $crate::types::Message for $ty {
            const KIND: &'static str = $kind;

            fn header(&self) -> &$crate::types::Header {
                &self.header
            }

            fn header_mut(&mut self) -> &mut $crate::types::Header {
                &mut self.header
            }

            fn validate(&self) -> Result<(), $crate::MsgError> {
                self.header.check()?;
                self.check_counts()
            }

            fn init_in_place(slot: &mut core::mem::MaybeUninit<Self>) -> &mut Self {
                // SAFETY: the type holds only integers, floats and arrays of them, so all-zero
                // is a valid value; the closure returns its header field.
                unsafe { $crate::types::init_zeroed(slot, |m: &mut Self| &mut m.header) }
            }
        }
    };
}
use zeroable_message;
