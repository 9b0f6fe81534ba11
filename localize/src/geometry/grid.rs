//! A uniform 2-D grid for fixed-radius queries over planar points.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

/// Points bucketed into square cells of side `cell_m`, for radius queries with radius ≤ `cell_m`.
///
/// Buckets are stored as one index array sorted by cell (then by point index), so a query visits
/// the 3×3 cells around the query point and yields candidate indices in a fixed order.
#[derive(Clone, Debug)]
pub struct Grid2 {
    cell_m: f64,
    /// Point indices sorted by (cell, index).
    order: Vec<u32>,
    /// Cell → range in `order`.
    cells: HashMap<(i64, i64), (u32, u32), BuildHasherDefault<CellHasher>>,
}

impl Grid2 {
    /// Buckets `points` (metres) into cells of side `cell_m` (> 0). Non-finite points are left out.
    pub fn new(points: &[[f64; 2]], cell_m: f64) -> Self {
        let cell_m = if cell_m.is_finite() && cell_m > 0.0 { cell_m } else { 1.0 };
        let mut keyed: Vec<((i64, i64), u32)> = points
            .iter()
            .enumerate()
            .filter(|(_, p)| p[0].is_finite() && p[1].is_finite())
            .map(|(i, p)| (cell_of(*p, cell_m), i as u32))
            .collect();
        keyed.sort_unstable();
        let mut cells = HashMap::with_capacity_and_hasher(keyed.len() / 2 + 1, Default::default());
        let mut start = 0usize;
        while start < keyed.len() {
            let key = keyed[start].0;
            let mut end = start + 1;
            while end < keyed.len() && keyed[end].0 == key {
                end += 1;
            }
            cells.insert(key, (start as u32, end as u32));
            start = end;
        }
        let order = keyed.into_iter().map(|(_, i)| i).collect();
        Self { cell_m, order, cells }
    }

    /// Calls `f(index)` for every point in the 3×3 cells around `p`: a superset of the points
    /// within `cell_m` of `p`. The caller filters by exact distance.
    pub fn for_each_candidate(&self, p: [f64; 2], mut f: impl FnMut(u32)) {
        if !(p[0].is_finite() && p[1].is_finite()) {
            return;
        }
        let (cx, cy) = cell_of(p, self.cell_m);
        for dy in -1..=1 {
            for dx in -1..=1 {
                // A neighbour beyond i64 holds nothing (far points saturate onto the last cell).
                let (Some(x), Some(y)) = (cx.checked_add(dx), cy.checked_add(dy)) else { continue };
                if let Some(&(s, e)) = self.cells.get(&(x, y)) {
                    for &i in &self.order[s as usize..e as usize] {
                        f(i);
                    }
                }
            }
        }
    }
}

/// A fast hasher for cell keys (SipHash dominates small queries): multiply-rotate per word,
/// a final avalanche. Not DoS-resistant, which cell keys of a map do not need.
#[derive(Default)]
struct CellHasher(u64);

impl Hasher for CellHasher {
    fn finish(&self) -> u64 {
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    fn write(&mut self, bytes: &[u8]) {
        for b in bytes {
            self.write_u64(*b as u64);
        }
    }

    fn write_u64(&mut self, v: u64) {
        self.0 = (self.0.rotate_left(23) ^ v).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    }

    fn write_i64(&mut self, v: i64) {
        self.write_u64(v as u64);
    }
}

fn cell_of(p: [f64; 2], cell_m: f64) -> (i64, i64) {
    ((p[0] / cell_m).floor() as i64, (p[1] / cell_m).floor() as i64)
}

/// Squared Euclidean distance of two planar points.
pub(crate) fn dist2(a: [f64; 2], b: [f64; 2]) -> f64 {
    let dx = a[0] - b[0];
    let dy = a[1] - b[1];
    dx * dx + dy * dy
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extreme_coordinates_do_not_overflow() {
        // Poses of 1e300 m are finite, so they reach the grid (issue 14, item 6).
        let grid = Grid2::new(&[[1e300, -1e300], [0.0, 0.0]], 0.005);
        let mut found = Vec::new();
        grid.for_each_candidate([1e300, -1e300], |i| found.push(i));
        assert_eq!(found, [0]);
    }

    #[test]
    fn candidates_cover_every_point_within_the_cell_size() {
        // A pseudo-random cloud; compare against brute force.
        let mut pts = Vec::new();
        let mut s = 12345u64;
        for _ in 0..2000 {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            let x = (s >> 11) as f64 / (1u64 << 53) as f64 * 0.2 - 0.1;
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            let y = (s >> 11) as f64 / (1u64 << 53) as f64 * 0.2 - 0.1;
            pts.push([x, y]);
        }
        let r = 0.005;
        let grid = Grid2::new(&pts, r);
        for q in pts.iter().step_by(7) {
            let mut got = Vec::new();
            grid.for_each_candidate(*q, |i| {
                if dist2(pts[i as usize], *q) <= r * r {
                    got.push(i)
                }
            });
            got.sort_unstable();
            let want: Vec<u32> =
                (0..pts.len() as u32).filter(|&i| dist2(pts[i as usize], *q) <= r * r).collect();
            assert_eq!(got, want);
        }
    }
}
