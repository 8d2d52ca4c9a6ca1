//! `/dcm/map`: the learned radio map around one robot as a Foxglove `Grid`. For every cell of
//! a grid over the world's bounds, a robot standing there (its control point at the cell's
//! centre) and the chosen robot (its control point): the model's posterior mean of R for the
//! link from the cell to the robot (`r_mean`, dB: the GP's label is R - eps) and the barrier of
//! the link, the smaller of both directions (`h`, dB: what the controller certifies). The GP
//! is evaluated with its own posterior ([`PackedGp::posterior_batch`]) and barrier form
//! ([`form_barrier`]), as the controller does; nothing is re-implemented here.

use dcm_core::gp::{GpInput, Posterior};
use dcm_core::gp_view::PackedGp;
use dcm_core::link::{BarrierForm, form_barrier};
use dcm_record::foxglove::messages::{
    Grid, PackedElementField, Pose, Quaternion, Vector2, Vector3, packed_element_field::NumericType,
};

/// Queries evaluated per batch (bounds the scratch: Q x this).
const BATCH: usize = 128;

/// A grid over `[x_min, y_min, x_max, y_max]`, square cells, `cells` along the longer side.
#[derive(Debug, Clone, PartialEq)]
pub struct MapGrid {
    origin: [f64; 2],
    cell: f64,
    cols: usize,
    rows: usize,
}

impl MapGrid {
    /// The grid of `bounds` (m) with `cells` (>= 2) along its longer side; `None` for empty
    /// or non-finite bounds.
    pub fn new(bounds: [f64; 4], cells: u32) -> Option<Self> {
        let [x0, y0, x1, y1] = bounds;
        let (w, h) = (x1 - x0, y1 - y0);
        if !(w.is_finite() && h.is_finite() && w > 0.0 && h > 0.0) {
            return None;
        }
        let cell = w.max(h) / f64::from(cells.max(2));
        let n = |len: f64| ((len / cell).ceil() as usize).max(1);
        Some(Self {
            origin: [x0, y0],
            cell,
            cols: n(w),
            rows: n(h),
        })
    }

    /// Columns (x) and rows (y).
    pub fn shape(&self) -> (usize, usize) {
        (self.cols, self.rows)
    }

    /// The centre of cell (`col`, `row`) (m).
    pub fn center(&self, col: usize, row: usize) -> [f64; 2] {
        [
            self.origin[0] + (col as f64 + 0.5) * self.cell,
            self.origin[1] + (row as f64 + 0.5) * self.cell,
        ]
    }

    /// `r_mean` and `h` of every cell (row-major, x fastest) for the link with a robot
    /// whose control point is `robot`; `scratch` and `post` are reused buffers.
    pub fn values(
        &self,
        gp: &PackedGp<'_>,
        form: &BarrierForm,
        eps: f64,
        robot: [f64; 2],
        scratch: &mut Vec<f64>,
    ) -> Vec<[f64; 2]> {
        let cells: Vec<[f64; 2]> = (0..self.rows)
            .flat_map(|r| (0..self.cols).map(move |c| (c, r)))
            .map(|(c, r)| self.center(c, r))
            .collect();
        let mut out = Vec::with_capacity(cells.len());
        let mut queries: Vec<GpInput> = Vec::with_capacity(2 * BATCH);
        let mut post = vec![Posterior::default(); 2 * BATCH];
        for chunk in cells.chunks(BATCH) {
            queries.clear();
            for p in chunk {
                queries.push([p[0], p[1], robot[0], robot[1]]);
                queries.push([robot[0], robot[1], p[0], p[1]]);
            }
            scratch.resize(gp.scratch_len(queries.len()), 0.0);
            let post = &mut post[..queries.len()];
            gp.posterior_batch(&queries, scratch, post);
            for pair in post.chunks(2) {
                let (to, from) = (&pair[0], &pair[1]);
                let h = form_barrier(form, to).0.min(form_barrier(form, from).0);
                out.push([to.mean + eps, h]);
            }
        }
        out
    }

    /// The `Grid` message of `values` ([`MapGrid::values`]) at `t_ns` in the `world` frame:
    /// two little-endian `float32` fields per cell, `r_mean` and `h` (dB).
    pub fn grid(&self, t_ns: u64, values: &[[f64; 2]]) -> Grid {
        let mut data = Vec::with_capacity(values.len() * 8);
        for v in values {
            for x in v {
                data.extend_from_slice(&(*x as f32).to_le_bytes());
            }
        }
        let field = |name: &str, offset: u32| PackedElementField {
            name: name.into(),
            offset,
            r#type: NumericType::Float32 as i32,
        };
        Grid {
            timestamp: Some(dcm_record::scene::timestamp(t_ns)),
            frame_id: "world".into(),
            pose: Some(Pose {
                position: Some(Vector3 {
                    x: self.origin[0],
                    y: self.origin[1],
                    z: 0.0,
                }),
                orientation: Some(Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: 0.0,
                    w: 1.0,
                }),
            }),
            column_count: self.cols as u32,
            cell_size: Some(Vector2 {
                x: self.cell,
                y: self.cell,
            }),
            row_stride: (self.cols * 8) as u32,
            cell_stride: 8,
            fields: vec![field("r_mean", 0), field("h", 4)],
            data: data.into(),
        }
    }
}

/// Decodes the `float32` fields of a `/dcm/map` grid (for tests and tools): `(r_mean, h)` of
/// cell (`col`, `row`).
pub fn cell_values(g: &Grid, col: usize, row: usize) -> Option<(f32, f32)> {
    let at = row * g.row_stride as usize + col * g.cell_stride as usize;
    let f = |o: usize| {
        g.data
            .get(at + o..at + o + 4)
            .and_then(|b| b.try_into().ok())
            .map(f32::from_le_bytes)
    };
    Some((f(0)?, f(4)?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use dcm_core::gp::{GpParams, OnlineGp};
    use dcm_core::gp_view::PackedGpBuf;

    #[test]
    fn the_grid_equals_the_online_gps_own_posterior() {
        // A GP learned from a few links (label: R - eps falling with distance).
        let mut gp = OnlineGp::new(GpParams::default(), 8).unwrap();
        let mut k = 0u32;
        for i in 0..6 {
            for j in 0..5 {
                let a = [f64::from(i) * 0.4 - 1.0, f64::from(j) * 0.5 - 1.0];
                let b = [0.3, 0.2];
                let d = (a[0] - b[0]).hypot(a[1] - b[1]);
                k += 1;
                gp.add(
                    [a[0], a[1], b[0], b[1]],
                    10.0 - 8.0 * d + f64::from(k % 3) * 0.1,
                )
                .unwrap();
                gp.add([b[0], b[1], a[0], a[1]], 9.0 - 8.0 * d).unwrap();
            }
        }
        let mut buf = PackedGpBuf::default();
        buf.fill(&mut gp);
        let grid = MapGrid::new([-1.5, -1.25, 1.5, 1.75], 12).unwrap();
        assert_eq!(grid.shape(), (12, 12));
        let robot = [0.3, 0.2];
        let eps = -70.0;
        for form in [
            BarrierForm::Paper,
            BarrierForm::Lcb {
                beta: 2.0,
                margin: 0.5,
            },
        ] {
            let vals = grid.values(&buf.view(), &form, eps, robot, &mut vec![]);
            let msg = grid.grid(5, &vals);
            assert_eq!(msg.data.len(), 12 * 12 * 8);
            for (c, r) in [(0, 0), (3, 7), (11, 11), (6, 2)] {
                let p = grid.center(c, r);
                // The oracle: the online GP's own posterior at this cell, both directions.
                let to = gp.posterior(&[p[0], p[1], robot[0], robot[1]]);
                let from = gp.posterior(&[robot[0], robot[1], p[0], p[1]]);
                let h = form_barrier(&form, &to).0.min(form_barrier(&form, &from).0);
                let (m, hh) = cell_values(&msg, c, r).unwrap();
                assert!(
                    (f64::from(m) - (to.mean + eps)).abs() < 1e-3,
                    "{c},{r}: {m} vs {}",
                    to.mean + eps
                );
                assert!((f64::from(hh) - h).abs() < 1e-3, "{c},{r}: {hh} vs {h}");
            }
        }
    }

    #[test]
    fn degenerate_bounds_have_no_grid() {
        assert!(MapGrid::new([0.0, 0.0, 0.0, 1.0], 10).is_none());
        assert!(MapGrid::new([0.0, 0.0, f64::NAN, 1.0], 10).is_none());
        let g = MapGrid::new([0.0, 0.0, 4.0, 1.0], 8).unwrap();
        assert_eq!(g.shape(), (8, 2));
    }
}
