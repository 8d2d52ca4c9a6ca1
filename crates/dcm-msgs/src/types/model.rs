//! The GP model: [`ModelSnapshot`] (published by ingest, read in place by the controller).

use core::mem::MaybeUninit;

use dcm_params::BarrierForm;
use iceoryx2::prelude::*;

use super::{Header, MAX_GP_POINTS, checked_count, sealed, zero_prefix};
use crate::{Message, MsgError};

/// Dimension of a GP input: `(x_tx, y_tx, x_rx, y_rx)` in metres.
pub const GP_INPUT_DIM: usize = 4;

/// Length of the packed lower-triangular Cholesky array: `MAX_GP_POINTS (MAX_GP_POINTS + 1) / 2`.
pub const CHOL_LEN: usize = MAX_GP_POINTS * (MAX_GP_POINTS + 1) / 2;

/// Offset of row `i` in the packed lower triangle, `i (i + 1) / 2`; `None` on overflow.
pub const fn packed_row_start(i: usize) -> Option<usize> {
    let Some(next) = i.checked_add(1) else {
        return None;
    };
    match i.checked_mul(next) {
        Some(v) => Some(v / 2),
        None => None,
    }
}

/// Number of packed entries of a `q x q` lower triangle, `q (q + 1) / 2`; `None` on overflow.
pub const fn packed_len(q: usize) -> Option<usize> {
    packed_row_start(q)
}

/// Index of `L[i][j]` in the packed row-major lower triangle, `i (i + 1) / 2 + j`.
/// `None` when `j > i` (upper triangle, not stored) or on overflow.
pub const fn packed_index(i: usize, j: usize) -> Option<usize> {
    if j > i {
        return None;
    }
    match packed_row_start(i) {
        Some(start) => start.checked_add(j),
        None => None,
    }
}

/// How the controller turns the GP posterior into the connectivity barrier h.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum BarrierKind {
    /// The paper's `h = mu - sigma^2`.
    Paper = 0,
    /// Lower confidence bound `h = mu - beta sigma - margin`
    /// ([`ModelSnapshot::barrier_beta`], [`ModelSnapshot::barrier_margin`]).
    Lcb = 1,
}

impl TryFrom<u32> for BarrierKind {
    type Error = MsgError;

    fn try_from(value: u32) -> Result<Self, MsgError> {
        match value {
            0 => Ok(Self::Paper),
            1 => Ok(Self::Lcb),
            _ => Err(MsgError::UnknownValue {
                field: "ModelSnapshot.barrier_kind",
                value,
            }),
        }
    }
}

/// The GP model the controller evaluates (16 088 080 bytes): `q` active inputs, `alpha = K^-1 y`
/// and the lower Cholesky factor `L` of `K` (noise included), packed row-major: row `i` holds
/// `L[i][0..=i]` at offset `i (i + 1) / 2`. Service [`crate::services::MODEL`].
///
/// Read it in place from the received sample; never copy it (it is deliberately not `Clone`).
///
/// # Writing a snapshot (never on the stack)
///
/// A snapshot is about 16 MB, far larger than a thread's stack. Never build one as a value
/// (`ModelSnapshot { .. }`, `Default`, iceoryx2's `loan()` / `send_copy()` /
/// `write_payload()` all go through the stack). Instead loan the shared memory uninitialised and
/// write the fields in place:
///
/// ```no_run
/// # use dcm_msgs::{Message, ModelSnapshot, MsgError};
/// # fn publish(publisher: &iceoryx2::port::publisher::Publisher<iceoryx2::prelude::ipc::Service, ModelSnapshot, ()>) -> Result<(), MsgError> {
/// let mut sample = publisher.loan_uninit().map_err(|e| MsgError::Ipc(format!("{e:?}")))?;
/// let model = ModelSnapshot::init_in_place(sample.payload_mut()); // zeroes ~80 kB, not 16 MB
/// model.sigma_f = 1.0;
/// model.push_point([0.0, 0.0, 1.0, 0.0], 0.5, &[1.0])?; // x, alpha, row 0 of L
/// // SAFETY: init_in_place initialised every field that is not MaybeUninit.
/// let sample = unsafe { sample.assume_init() };
/// sample.send().map_err(|e| MsgError::Ipc(format!("{e:?}")))?;
/// # Ok(()) }
/// ```
///
/// [`crate::ports::Outbox::publish_in_place`] wraps exactly this (and stamps the header), so
/// daemons need no `unsafe`.
///
/// # Why the Cholesky array is `MaybeUninit`
///
/// Zeroing the whole 16 MB on every publish would cost ~1 ms of memory bandwidth (measured on
/// the 2-vCPU dev VM) even for a small model, on a machine whose other core runs the
/// controller; publishing q = 100 in place costs ~3 us, q = 2000 ~1.4 ms (release build). The packed factor is therefore stored as `MaybeUninit<f64>` (same layout as
/// `f64`) and only rows below [`ModelSnapshot::q`] are ever read; `q` is private and every
/// writer keeps the invariant "rows `0..q` are written". Everything else (header, scalars,
/// inputs, alpha: 80 kB) is zeroed by [`Message::init_in_place`](crate::Message::init_in_place).
#[repr(C)]
#[derive(ZeroCopySend)]
#[type_name("dcm::v1::ModelSnapshot")]
pub struct ModelSnapshot {
    /// Magic, version, sequence, publish time.
    pub header: Header,
    /// Number of active points; rows `0..q` of `chol` are initialised. Private: see
    /// [`ModelSnapshot::q`].
    pub(in crate::types) q: u32,
    /// A [`BarrierKind`] as `u32`; read it with [`ModelSnapshot::barrier_kind`].
    pub barrier_kind: u32,
    /// Kernel signal standard deviation sigma_f (dB).
    pub sigma_f: f64,
    /// Kernel length scale l (m).
    pub length: f64,
    /// RSSI threshold eps (dB): the GP models `y = RSSI - eps`.
    pub eps: f64,
    /// Confidence multiplier beta of [`BarrierKind::Lcb`].
    pub barrier_beta: f64,
    /// Fixed margin (dB) of [`BarrierKind::Lcb`].
    pub barrier_margin: f64,
    /// RSSI samples ingest has seen since start (diagnostic).
    pub samples_total: u64,
    /// Active inputs; the first `q` are valid.
    pub x: [[f64; GP_INPUT_DIM]; MAX_GP_POINTS],
    /// `alpha = K^-1 y`; the first `q` are valid.
    pub alpha: [f64; MAX_GP_POINTS],
    /// Packed lower Cholesky factor; entries beyond row `q - 1` are not initialised.
    pub(in crate::types) chol: [MaybeUninit<f64>; CHOL_LEN],
}

impl core::fmt::Debug for ModelSnapshot {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("ModelSnapshot")
            .field("header", &self.header)
            .field("q", &self.q)
            .field("barrier_kind", &self.barrier_kind)
            .field("sigma_f", &self.sigma_f)
            .field("length", &self.length)
            .field("eps", &self.eps)
            .field("barrier_beta", &self.barrier_beta)
            .field("barrier_margin", &self.barrier_margin)
            .field("samples_total", &self.samples_total)
            .finish_non_exhaustive()
    }
}

impl sealed::Sealed for ModelSnapshot {}

impl Message for ModelSnapshot {
    const KIND: &'static str = "ModelSnapshot";

    fn header(&self) -> &Header {
        &self.header
    }

    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }

    fn validate(&self) -> Result<(), MsgError> {
        self.header.check()?;
        self.q()?;
        self.barrier_kind()?;
        Ok(())
    }

    fn init_in_place(slot: &mut MaybeUninit<Self>) -> &mut Self {
        // Zero everything before `chol` (header, scalars, x, alpha: ~80 kB). `chol` is the last
        // field and the struct has no padding (pinned by the layout tests), so this covers every
        // field that is not MaybeUninit.
        zero_prefix(slot, core::mem::offset_of!(ModelSnapshot, chol));
        // SAFETY: all fields before `chol` are integers/floats now holding zero bits (valid);
        // `chol` is an array of MaybeUninit, valid in any state. q = 0 so no row is claimed.
        let model = unsafe { slot.assume_init_mut() };
        model.header = Header::new(0, 0);
        model
    }
}

impl ModelSnapshot {
    /// A fresh snapshot on the heap (for tests and process-local use; publishers write into the
    /// loaned sample instead). Allocates ~16 MB without touching the stack.
    pub fn boxed() -> Box<ModelSnapshot> {
        let mut b = Box::<ModelSnapshot>::new_uninit();
        ModelSnapshot::init_in_place(&mut b);
        // SAFETY: init_in_place initialised every field that is not MaybeUninit.
        unsafe { b.assume_init() }
    }

    /// Number of active points, or [`MsgError::CountOverflow`] if the stored count exceeds
    /// [`MAX_GP_POINTS`] (possible only for data written by a foreign process).
    pub fn q(&self) -> Result<usize, MsgError> {
        checked_count("ModelSnapshot.q", self.q, MAX_GP_POINTS)
    }

    /// The decoded barrier kind, or [`MsgError::UnknownValue`].
    pub fn barrier_kind(&self) -> Result<BarrierKind, MsgError> {
        BarrierKind::try_from(self.barrier_kind)
    }

    /// Sets the barrier kind.
    pub fn set_barrier_kind(&mut self, kind: BarrierKind) {
        self.barrier_kind = kind as u32;
    }

    /// Writes a barrier form: its kind and, for the lower confidence bound, beta and the
    /// margin (both 0 for the paper's form). [`ModelSnapshot::barrier`] reads it back.
    pub fn set_barrier(&mut self, form: BarrierForm) {
        let (kind, beta, margin) = match form {
            BarrierForm::Paper => (BarrierKind::Paper, 0.0, 0.0),
            BarrierForm::Lcb { beta, margin } => (BarrierKind::Lcb, beta, margin),
        };
        self.set_barrier_kind(kind);
        self.barrier_beta = beta;
        self.barrier_margin = margin;
    }

    /// The barrier form the snapshot asks for: the paper's h = mu - sigma^2, or the lower
    /// confidence bound h = mu - beta sigma - margin, its parameters checked by
    /// [`BarrierForm::validate`] ([`MsgError::InvalidValue`] if they fail,
    /// [`MsgError::UnknownValue`] for an unknown kind).
    pub fn barrier(&self) -> Result<BarrierForm, MsgError> {
        let form = match self.barrier_kind()? {
            BarrierKind::Paper => BarrierForm::Paper,
            BarrierKind::Lcb => BarrierForm::Lcb {
                beta: self.barrier_beta,
                margin: self.barrier_margin,
            },
        };
        form.validate().map_err(|reason| MsgError::InvalidValue {
            field: "ModelSnapshot.barrier_beta/barrier_margin",
            reason,
        })?;
        Ok(form)
    }

    /// The `q` active inputs.
    pub fn inputs(&self) -> Result<&[[f64; GP_INPUT_DIM]], MsgError> {
        let q = self.q()?;
        Ok(&self.x[..q])
    }

    /// The `q` entries of `alpha = K^-1 y`.
    pub fn alphas(&self) -> Result<&[f64], MsgError> {
        let q = self.q()?;
        Ok(&self.alpha[..q])
    }

    /// Row `i` of `L`: `L[i][0..=i]`, for `i < q`.
    pub fn chol_row(&self, i: usize) -> Result<&[f64], MsgError> {
        let q = self.q()?;
        let range = row_range(i, q)?;
        let row = self.chol.get(range).ok_or(MsgError::IndexOutOfRange {
            field: "ModelSnapshot.chol",
            index: i,
            len: q,
        })?;
        // SAFETY: rows below q are initialised (every writer of this crate keeps that invariant;
        // bytes written by another process are plain shared memory, and every bit pattern is a
        // valid f64). MaybeUninit<f64> has the layout of f64.
        Ok(unsafe { &*(row as *const [MaybeUninit<f64>] as *const [f64]) })
    }

    /// Row `i` of `L`, mutable, for `i < q`.
    pub fn chol_row_mut(&mut self, i: usize) -> Result<&mut [f64], MsgError> {
        let q = self.q()?;
        let range = row_range(i, q)?;
        let row = self.chol.get_mut(range).ok_or(MsgError::IndexOutOfRange {
            field: "ModelSnapshot.chol",
            index: i,
            len: q,
        })?;
        // SAFETY: as in chol_row; writing f64 values keeps the row initialised.
        Ok(unsafe { &mut *(row as *mut [MaybeUninit<f64>] as *mut [f64]) })
    }

    /// `L[i][j]` for `i < q`; 0 for `j > i` (the upper triangle of a lower factor).
    pub fn chol_at(&self, i: usize, j: usize) -> Result<f64, MsgError> {
        let row = self.chol_row(i)?;
        Ok(row.get(j).copied().unwrap_or(0.0))
    }

    /// All `q (q + 1) / 2` packed entries of `L`.
    pub fn chol_packed(&self) -> Result<&[f64], MsgError> {
        let q = self.q()?;
        let len = packed_len(q).unwrap_or(usize::MAX);
        let packed = self.chol.get(..len).ok_or(MsgError::CountOverflow {
            field: "ModelSnapshot.q",
            count: q,
            capacity: MAX_GP_POINTS,
        })?;
        // SAFETY: the first packed_len(q) entries are rows 0..q, initialised (see chol_row).
        Ok(unsafe { &*(packed as *const [MaybeUninit<f64>] as *const [f64]) })
    }

    /// Writes row `i` of `L` (`row.len() == i + 1`). `i < q` overwrites a row; `i == q` appends a
    /// point (q grows by one; its input and alpha are whatever [`ModelSnapshot::set_input`] /
    /// [`ModelSnapshot::set_alpha`] wrote, zero by default). `i > q` is refused so that no
    /// unwritten row ever lies below `q`.
    pub fn set_cholesky_row(&mut self, i: usize, row: &[f64]) -> Result<(), MsgError> {
        let q = self.q()?;
        if i > q || i >= MAX_GP_POINTS {
            return Err(MsgError::IndexOutOfRange {
                field: "ModelSnapshot.chol",
                index: i,
                len: (q + 1).min(MAX_GP_POINTS),
            });
        }
        if row.len() != i + 1 {
            return Err(MsgError::BadLength {
                field: "cholesky row",
                expected: i + 1,
                got: row.len(),
            });
        }
        let start = packed_row_start(i).unwrap_or(usize::MAX);
        let dst = self
            .chol
            .get_mut(start..start.saturating_add(i + 1))
            .ok_or(MsgError::IndexOutOfRange {
                field: "ModelSnapshot.chol",
                index: i,
                len: MAX_GP_POINTS,
            })?;
        for (d, s) in dst.iter_mut().zip(row) {
            d.write(*s);
        }
        if i == q {
            // i < MAX_GP_POINTS <= u32::MAX, so q + 1 fits.
            self.q += 1;
        }
        Ok(())
    }

    /// Appends a point: its input, its alpha and row `q` of `L` (`l_row.len() == q + 1`).
    /// Returns the new point's index.
    pub fn push_point(
        &mut self,
        x: [f64; GP_INPUT_DIM],
        alpha: f64,
        l_row: &[f64],
    ) -> Result<usize, MsgError> {
        let i = self.q()?;
        if i >= MAX_GP_POINTS {
            return Err(MsgError::Full {
                field: "ModelSnapshot.x",
                capacity: MAX_GP_POINTS,
            });
        }
        self.set_cholesky_row(i, l_row)?;
        self.x[i] = x;
        self.alpha[i] = alpha;
        Ok(i)
    }

    /// Sets input `i` (any `i < MAX_GP_POINTS`, also ahead of `q`).
    pub fn set_input(&mut self, i: usize, x: [f64; GP_INPUT_DIM]) -> Result<(), MsgError> {
        let slot = self.x.get_mut(i).ok_or(MsgError::IndexOutOfRange {
            field: "ModelSnapshot.x",
            index: i,
            len: MAX_GP_POINTS,
        })?;
        *slot = x;
        Ok(())
    }

    /// Sets alpha `i` (any `i < MAX_GP_POINTS`, also ahead of `q`).
    pub fn set_alpha(&mut self, i: usize, alpha: f64) -> Result<(), MsgError> {
        let slot = self.alpha.get_mut(i).ok_or(MsgError::IndexOutOfRange {
            field: "ModelSnapshot.alpha",
            index: i,
            len: MAX_GP_POINTS,
        })?;
        *slot = alpha;
        Ok(())
    }

    /// Shrinks the model to its first `q` points; growing is refused (rows must be written).
    pub fn truncate(&mut self, q: usize) -> Result<(), MsgError> {
        let current = self.q()?;
        if q > current {
            return Err(MsgError::IndexOutOfRange {
                field: "ModelSnapshot.q",
                index: q,
                len: current + 1,
            });
        }
        // q <= current <= MAX_GP_POINTS, fits in u32.
        self.q = q as u32;
        Ok(())
    }
}

/// Packed range of row `i`, which must be below `q`.
fn row_range(i: usize, q: usize) -> Result<core::ops::Range<usize>, MsgError> {
    if i >= q {
        return Err(MsgError::IndexOutOfRange {
            field: "ModelSnapshot.chol",
            index: i,
            len: q,
        });
    }
    let start = packed_row_start(i).unwrap_or(usize::MAX);
    Ok(start..start.saturating_add(i + 1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packed_index_matches_enumeration() {
        // Oracle: walk the lower triangle row by row with a counter.
        let n = 300;
        let mut k = 0usize;
        for i in 0..n {
            assert_eq!(packed_row_start(i), Some(k));
            for j in 0..=i {
                assert_eq!(packed_index(i, j), Some(k), "({i}, {j})");
                k += 1;
            }
            for j in i + 1..n {
                assert_eq!(packed_index(i, j), None);
            }
            assert_eq!(packed_len(i + 1), Some(k));
        }
        // Every index is hit exactly once and the last row ends at CHOL_LEN.
        let mut total = 0usize;
        for i in 0..MAX_GP_POINTS {
            total += i + 1;
        }
        assert_eq!(total, CHOL_LEN);
        assert_eq!(packed_len(MAX_GP_POINTS), Some(CHOL_LEN));
        assert_eq!(
            packed_index(MAX_GP_POINTS - 1, MAX_GP_POINTS - 1),
            Some(CHOL_LEN - 1)
        );
        assert_eq!(packed_row_start(usize::MAX), None);
        assert_eq!(packed_row_start(1 << (usize::BITS / 2)), None);
        assert_eq!(packed_index(usize::MAX, 0), None);
    }

    /// Fills an arbitrary but recognisable lower triangle.
    fn entry(i: usize, j: usize) -> f64 {
        (i * 10_000 + j) as f64 + 0.25
    }

    #[test]
    fn boxed_snapshot_starts_empty_and_valid() {
        let m = ModelSnapshot::boxed();
        assert_eq!(m.validate(), Ok(()));
        assert_eq!(m.q(), Ok(0));
        assert_eq!(m.inputs().map(<[_]>::len), Ok(0));
        assert!(m.chol_row(0).is_err());
        assert_eq!(m.chol_packed().map(<[_]>::len), Ok(0));
    }

    #[test]
    fn zeroed_box_is_a_valid_empty_snapshot_once_stamped() {
        // alloc_zeroed (what Box::new_zeroed does; that API is newer than the MSRV):
        // all-zero is a valid ModelSnapshot.
        let layout = std::alloc::Layout::new::<ModelSnapshot>();
        // SAFETY: the layout is not zero-sized; the pointer is checked for null; every field is
        // an integer, a float or MaybeUninit, so zero bytes are a valid value; Box frees it with
        // the same layout.
        let mut m: Box<ModelSnapshot> = unsafe {
            let p = std::alloc::alloc_zeroed(layout).cast::<ModelSnapshot>();
            assert!(!p.is_null(), "allocation failed");
            Box::from_raw(p)
        };
        assert!(matches!(
            m.validate(),
            Err(MsgError::BadMagic { found: 0, .. })
        ));
        m.header = Header::new(1, 2);
        assert_eq!(m.validate(), Ok(()));
        m.push_point([1.0; 4], 2.0, &[3.0]).unwrap();
        assert_eq!(m.chol_row(0).unwrap(), &[3.0]);
    }

    #[test]
    fn rows_round_trip_through_packed_storage() {
        let mut m = ModelSnapshot::boxed();
        let q = 50;
        for i in 0..q {
            let row: Vec<f64> = (0..=i).map(|j| entry(i, j)).collect();
            let x = [i as f64, 1.0, 2.0, 3.0];
            assert_eq!(m.push_point(x, -(i as f64), &row), Ok(i));
        }
        assert_eq!(m.q(), Ok(q));
        let packed = m.chol_packed().unwrap();
        assert_eq!(packed.len(), q * (q + 1) / 2);
        for i in 0..q {
            let row = m.chol_row(i).unwrap();
            assert_eq!(row.len(), i + 1);
            for j in 0..q {
                let expect = if j <= i { entry(i, j) } else { 0.0 };
                assert_eq!(m.chol_at(i, j).unwrap(), expect);
                if let Some(k) = packed_index(i, j) {
                    assert_eq!(packed[k], expect);
                }
            }
            assert_eq!(m.inputs().unwrap()[i][0], i as f64);
            assert_eq!(m.alphas().unwrap()[i], -(i as f64));
        }
        // Overwrite a row in place and through the mutable accessor.
        m.set_cholesky_row(3, &[9.0, 9.0, 9.0, 9.0]).unwrap();
        m.chol_row_mut(4).unwrap()[4] = -1.0;
        assert_eq!(m.chol_row(3).unwrap(), &[9.0; 4]);
        assert_eq!(m.chol_at(4, 4).unwrap(), -1.0);
        assert_eq!(m.chol_at(5, 0).unwrap(), entry(5, 0));
        m.truncate(10).unwrap();
        assert_eq!(m.q(), Ok(10));
        assert!(m.chol_row(10).is_err());
        assert!(m.truncate(11).is_err());
    }

    #[test]
    fn bad_rows_are_refused() {
        let mut m = ModelSnapshot::boxed();
        // Gap: row 1 before row 0.
        assert!(matches!(
            m.set_cholesky_row(1, &[1.0, 2.0]),
            Err(MsgError::IndexOutOfRange { index: 1, .. })
        ));
        // Wrong length.
        assert_eq!(
            m.set_cholesky_row(0, &[1.0, 2.0]),
            Err(MsgError::BadLength {
                field: "cholesky row",
                expected: 1,
                got: 2
            })
        );
        assert_eq!(m.q(), Ok(0));
        assert!(m.set_input(MAX_GP_POINTS, [0.0; 4]).is_err());
        assert!(m.set_alpha(MAX_GP_POINTS, 0.0).is_err());
    }

    #[test]
    fn full_model_fills_every_row() {
        let mut m = ModelSnapshot::boxed();
        let mut row = Vec::with_capacity(MAX_GP_POINTS);
        for i in 0..MAX_GP_POINTS {
            row.push(i as f64);
            m.push_point([0.0; 4], 0.0, &row).unwrap();
        }
        assert_eq!(m.q(), Ok(MAX_GP_POINTS));
        assert_eq!(m.chol_packed().unwrap().len(), CHOL_LEN);
        assert_eq!(
            m.push_point([0.0; 4], 0.0, &[0.0]),
            Err(MsgError::Full {
                field: "ModelSnapshot.x",
                capacity: MAX_GP_POINTS
            })
        );
        assert_eq!(m.chol_at(MAX_GP_POINTS - 1, 7).unwrap(), 7.0);
    }

    #[test]
    fn corrupt_q_and_kind_are_errors_not_panics() {
        let mut m = ModelSnapshot::boxed();
        m.q = MAX_GP_POINTS as u32 + 1;
        let overflow = MsgError::CountOverflow {
            field: "ModelSnapshot.q",
            count: MAX_GP_POINTS + 1,
            capacity: MAX_GP_POINTS,
        };
        assert_eq!(m.validate(), Err(overflow.clone()));
        assert_eq!(m.q(), Err(overflow.clone()));
        assert!(m.chol_row(0).is_err());
        assert!(m.inputs().is_err());
        assert!(m.chol_packed().is_err());
        assert!(m.push_point([0.0; 4], 0.0, &[0.0]).is_err());
        m.q = 0;
        m.barrier_kind = 7;
        assert_eq!(
            m.validate(),
            Err(MsgError::UnknownValue {
                field: "ModelSnapshot.barrier_kind",
                value: 7
            })
        );
        m.set_barrier_kind(BarrierKind::Lcb);
        assert_eq!(m.validate(), Ok(()));
    }

    #[test]
    fn barrier_form_round_trips_and_bad_parameters_are_refused() {
        let mut m = ModelSnapshot::boxed();
        for form in [
            BarrierForm::Paper,
            BarrierForm::Lcb {
                beta: 1.5,
                margin: -0.5,
            },
        ] {
            m.set_barrier(form);
            assert_eq!(m.barrier(), Ok(form));
        }
        m.set_barrier(BarrierForm::Paper);
        assert_eq!((m.barrier_beta, m.barrier_margin), (0.0, 0.0));
        for (beta, margin) in [(f64::INFINITY, 1.0), (-1.0, 1.0), (1.0, f64::NAN)] {
            m.set_barrier(BarrierForm::Lcb { beta, margin });
            assert!(
                matches!(m.barrier(), Err(MsgError::InvalidValue { .. })),
                "{beta} {margin}"
            );
        }
        m.barrier_kind = 9;
        assert!(matches!(m.barrier(), Err(MsgError::UnknownValue { .. })));
    }
}
