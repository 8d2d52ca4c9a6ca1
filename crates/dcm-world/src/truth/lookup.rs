//! Precomputed nearest-transmitter and nearest-receiver lookups over a dataset.

use dcm_core::Vec2;

use crate::candidates::CandidateGrid;
use crate::dataset::{RssiDataset, Transmitter};
use crate::error::WorldError;
use crate::map::Bounds;

/// Cell side of the candidate lists (m).
const CELL: f64 = 0.1;
/// Margin of the candidate-list region around the data (m); beyond it queries stay exact but
/// search buckets instead.
const MARGIN: f64 = 0.5;

/// Exact nearest-neighbour lookups over the transmitters that have samples and over each
/// transmitter's receiver positions, answered from per-cell candidate lists precomputed over
/// the data's bounding box. Ties go to the earlier transmitter (dataset order) or the earlier
/// sample (file order).
#[derive(Clone)]
pub struct NearestLookup {
    transmitters: Vec<Transmitter>,
    tx_grid: CandidateGrid,
    rx_grids: Vec<CandidateGrid>,
    k: usize,
}

impl NearestLookup {
    /// Indexes the transmitters of `dataset` that have at least one sample, for nearest
    /// queries.
    pub fn new(dataset: &RssiDataset) -> Result<NearestLookup, WorldError> {
        NearestLookup::with_k(dataset, 1)
    }

    /// As [`Self::new`], with receiver lists precomputed for `k`-nearest queries (larger `k`
    /// are still answered exactly, only slower).
    pub fn with_k(dataset: &RssiDataset, k: usize) -> Result<NearestLookup, WorldError> {
        let transmitters = with_samples(dataset)?;
        let region = data_bounds(&transmitters);
        let positions: Vec<Vec2> = transmitters.iter().map(|t| t.pos).collect();
        let rx_grids = transmitters
            .iter()
            .map(|t| {
                let rx: Vec<Vec2> = t.samples.iter().map(|s| s.pos).collect();
                CandidateGrid::new(&rx, region, CELL, k, 0.0)
            })
            .collect();
        Ok(NearestLookup {
            tx_grid: CandidateGrid::new(&positions, region, CELL, 1, 0.0),
            transmitters,
            rx_grids,
            k: k.max(1),
        })
    }

    /// The indexed transmitters (those with samples), in dataset order.
    pub fn transmitters(&self) -> &[Transmitter] {
        &self.transmitters
    }

    /// Index (into [`Self::transmitters`]) of the transmitter nearest to `p`; `None` only if
    /// `p` is not finite.
    pub fn nearest_transmitter(&self, p: Vec2) -> Option<usize> {
        self.tx_grid.nearest(p).map(|(i, _)| i)
    }

    /// Index of the sample of transmitter `tx` whose receiver position is nearest to `p`;
    /// `None` if `tx` is out of range or `p` is not finite.
    pub fn nearest_sample(&self, tx: usize, p: Vec2) -> Option<usize> {
        self.rx_grids.get(tx)?.nearest(p).map(|(i, _)| i)
    }

    /// Indices of the `k` samples of transmitter `tx` nearest to `p`, nearest first (fewer if
    /// the file holds fewer; none if `tx` is out of range or `p` is not finite).
    pub fn k_nearest_samples(&self, tx: usize, p: Vec2, k: usize, out: &mut Vec<usize>) {
        out.clear();
        let mut found = Vec::with_capacity(k.min(self.k) + 1);
        self.k_nearest_raw(tx, p, k, &mut found);
        out.extend(found.into_iter().map(|(_, i)| i));
    }

    /// As [`Self::k_nearest_samples`], as `(squared distance, index)` pairs.
    fn k_nearest_raw(&self, tx: usize, p: Vec2, k: usize, out: &mut Vec<(f64, usize)>) {
        out.clear();
        if let Some(grid) = self.rx_grids.get(tx) {
            grid.k_nearest(p, k, out);
        }
    }
}

impl std::fmt::Debug for NearestLookup {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NearestLookup")
            .field("transmitters", &self.transmitters.len())
            .field("k", &self.k)
            .field("tx_grid", &self.tx_grid)
            .finish_non_exhaustive()
    }
}

/// The transmitters of `dataset` that have samples (error if none).
pub(crate) fn with_samples(dataset: &RssiDataset) -> Result<Vec<Transmitter>, WorldError> {
    let transmitters: Vec<Transmitter> = dataset.transmitters_with_samples().cloned().collect();
    if transmitters.is_empty() {
        return Err(WorldError::EmptyDataset {
            dir: dataset.dir.clone(),
            reason: "no transmitter has samples".into(),
        });
    }
    Ok(transmitters)
}

/// Bounding box of all transmitter and receiver positions, plus [`MARGIN`].
fn data_bounds(transmitters: &[Transmitter]) -> Bounds {
    let mut b = Bounds {
        min: Vec2::repeat(f64::INFINITY),
        max: Vec2::repeat(f64::NEG_INFINITY),
    };
    let points = transmitters
        .iter()
        .flat_map(|t| std::iter::once(t.pos).chain(t.samples.iter().map(|s| s.pos)));
    for p in points {
        b = b.union(&Bounds { min: p, max: p });
    }
    Bounds {
        min: b.min - Vec2::repeat(MARGIN),
        max: b.max + Vec2::repeat(MARGIN),
    }
}
