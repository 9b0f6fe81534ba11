//! The grid of views a floor map renders: one cell per view, SEG's kept area less an overlap,
//! partitioning the region.

use koala_localize::PixelCalibration;
use koala_localize::seg::PAPER_BORDER_MARGIN_PX;

use super::{MAX_VIEWS, VIEW_OVERLAP};
use crate::error::{Result, ScenarioError};

/// The grid of views over a region.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViewGrid {
    /// The region, `[x_min, y_min, x_max, y_max]`, metres.
    pub region_m: [f64; 4],
    /// Cell size = step between view centres, metres.
    pub step_m: [f64; 2],
    /// Cells along x and y.
    pub cells: [u64; 2],
}

impl ViewGrid {
    /// The grid of `region_m` for frames of `cal` at heading 0. Errors name `--region`.
    pub fn new(region_m: [f64; 4], cal: &PixelCalibration) -> Result<Self> {
        let [x0, y0, x1, y1] = region_m;
        if !region_m.iter().all(|v| v.is_finite()) || x1 <= x0 || y1 <= y0 {
            return Err(ScenarioError::option(
                "--region",
                format!(
                    "{region_m:?} is not a rectangle x_min,y_min,x_max,y_max with finite corners, max > min"
                ),
            ));
        }
        let kept = |px: u32, m_per_px: f64| (f64::from(px) - 1.0 - 2.0 * PAPER_BORDER_MARGIN_PX) * m_per_px;
        let step_m = [
            kept(cal.width_px, cal.m_per_px_x) * (1.0 - VIEW_OVERLAP),
            kept(cal.height_px, cal.m_per_px_y) * (1.0 - VIEW_OVERLAP),
        ];
        if !(step_m[0] > 0.0 && step_m[1] > 0.0) {
            return Err(ScenarioError::option(
                "--from-floor",
                format!(
                    "a {}×{} px frame keeps no blob centres {PAPER_BORDER_MARGIN_PX} px inside its border",
                    cal.width_px, cal.height_px
                ),
            ));
        }
        let cells = [((x1 - x0) / step_m[0]).ceil() as u64, ((y1 - y0) / step_m[1]).ceil() as u64];
        if cells[0].saturating_mul(cells[1]) > MAX_VIEWS {
            return Err(ScenarioError::option(
                "--region",
                format!("{region_m:?} needs {} × {} views, more than {MAX_VIEWS}", cells[0], cells[1]),
            ));
        }
        Ok(Self { region_m, step_m, cells })
    }

    /// Views in all.
    pub fn views(&self) -> u64 {
        self.cells[0] * self.cells[1]
    }

    /// The cell of view `v` (row-major from `[x_min, y_min]`, along x first), clipped to the
    /// region: `[x_min, y_min, x_max, y_max]`, half-open on the max sides.
    pub fn cell(&self, v: u64) -> [f64; 4] {
        let (i, j) = ((v % self.cells[0]) as f64, (v / self.cells[0]) as f64);
        let [x0, y0, x1, y1] = self.region_m;
        let [sx, sy] = self.step_m;
        [x0 + i * sx, y0 + j * sy, (x0 + (i + 1.0) * sx).min(x1), (y0 + (j + 1.0) * sy).min(y1)]
    }

    /// `views` in the order to render them: column by column (x), each column's rows (y)
    /// upwards in even columns and downwards in odd ones. A chunk of views spans a few rows of
    /// the grid; rendered row by row, consecutive views share only the floor of a tenth of a
    /// view, while a column's views share their rows' tiles with the next column's.
    pub fn band_order(&self, views: &[u64]) -> Vec<u64> {
        let mut order = views.to_vec();
        let cols = self.cells[0];
        order.sort_by_key(|&v| {
            let (i, j) = (v % cols, v / cols);
            (i, if i % 2 == 0 { j as i64 } else { -(j as i64) })
        });
        order
    }

    /// [`ViewGrid::band_order`] of `views`, cut into its columns: the views of one grid
    /// column each, in the order to render them.
    pub fn band_columns(&self, views: &[u64]) -> Vec<Vec<u64>> {
        let cols = self.cells[0];
        let mut columns: Vec<Vec<u64>> = Vec::new();
        for v in self.band_order(views) {
            match columns.last_mut() {
                Some(c) if c[0] % cols == v % cols => c.push(v),
                _ => columns.push(vec![v]),
            }
        }
        columns
    }

    /// The most views of one grid column among `views_per_chunk` consecutive views (row-major):
    /// how many rows a column of a chunk spans.
    pub fn rows_per_chunk_column(&self, views_per_chunk: u64) -> u64 {
        views_per_chunk.div_ceil(self.cells[0].max(1)).min(self.cells[1]).max(1)
    }

    /// The centre of view `v`'s full (unclipped) cell.
    pub fn centre(&self, v: u64) -> [f64; 2] {
        let (i, j) = ((v % self.cells[0]) as f64, (v / self.cells[0]) as f64);
        [self.region_m[0] + (i + 0.5) * self.step_m[0], self.region_m[1] + (j + 0.5) * self.step_m[1]]
    }
}

/// Whether `p` is in the half-open `cell`.
pub(super) fn holds(cell: &[f64; 4], p: [f64; 2]) -> bool {
    p[0] >= cell[0] && p[0] < cell[2] && p[1] >= cell[1] && p[1] < cell[3]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cells_partition_the_region() {
        let grid = ViewGrid::new([0.0, 0.0, 0.1, 0.05], &PixelCalibration::paper()).unwrap();
        // SEG keeps 503 × 351 px of a 632 × 480 frame: 39.4 × 20.5 mm, less a tenth.
        assert!((grid.step_m[0] - 503.0 * 0.0495 / 632.0 * 0.9).abs() < 1e-12, "{grid:?}");
        assert_eq!(grid.cells, [3, 3]);
        // Every point of the region is in exactly one cell, points outside in none.
        for (x, y) in [(0.0, 0.0), (0.0354, 0.0184), (0.0999, 0.0499), (0.05, 0.03), (0.0355, 0.01)] {
            let n = (0..grid.views()).filter(|&v| holds(&grid.cell(v), [x, y])).count();
            assert_eq!(n, 1, "({x}, {y})");
        }
        for (x, y) in [(0.1, 0.01), (-1e-9, 0.01), (0.05, 0.05)] {
            assert!((0..grid.views()).all(|v| !holds(&grid.cell(v), [x, y])), "({x}, {y})");
        }
        // A view's centre lies in its cell, and the last cell is clipped to the region.
        for v in 0..grid.views() {
            let c = grid.centre(v);
            assert!(c[0] >= grid.cell(v)[0] && c[1] >= grid.cell(v)[1]);
        }
        assert_eq!(grid.cell(8)[2], 0.1);
    }

    #[test]
    fn views_render_column_by_column_snaking_through_the_rows() {
        let grid = ViewGrid::new([0.0, 0.0, 0.1, 0.06], &PixelCalibration::paper()).unwrap();
        assert_eq!(grid.cells, [3, 4]);
        // Views 2..9: the end of row 0, rows 1 and 2, the start of row 3 would be 9.
        let order = grid.band_order(&(2..9).collect::<Vec<_>>());
        assert_eq!(order, vec![3, 6, 7, 4, 2, 5, 8]);
        let mut sorted = order.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (2..9).collect::<Vec<_>>(), "a permutation");
    }

    #[test]
    fn band_columns_cut_the_band_order_at_each_column() {
        let grid = ViewGrid { region_m: [0.0, 0.0, 4.0, 3.0], step_m: [1.0, 1.0], cells: [4, 3] };
        let views: Vec<u64> = (2..9).collect();
        let columns = grid.band_columns(&views);
        assert_eq!(columns, vec![vec![4, 8], vec![5], vec![2, 6], vec![7, 3]]);
        assert_eq!(columns.concat(), grid.band_order(&views));
        assert_eq!(grid.rows_per_chunk_column(7), 2);
        assert_eq!(grid.rows_per_chunk_column(1), 1);
        assert_eq!(grid.rows_per_chunk_column(100), 3);
    }

    #[test]
    fn bad_regions_are_refused_naming_the_option() {
        let cal = PixelCalibration::paper();
        for r in [[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 1.0, f64::NAN], [1.0, 0.0, 0.0, 1.0]] {
            let e = ViewGrid::new(r, &cal).unwrap_err().to_string();
            assert!(e.contains("--region"), "{e}");
        }
        let e = ViewGrid::new([0.0, 0.0, 1e6, 1e6], &cal).unwrap_err().to_string();
        assert!(e.contains("views, more than"), "{e}");
    }
}
