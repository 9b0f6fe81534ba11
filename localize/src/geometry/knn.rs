//! k-nearest-neighbour search over L2-normalised descriptors (paper: k = 20): the
//! [`KnnIndex`] trait, the exact [`BruteForceIndex`] and the tile kernels the approximate
//! [`IvfIndex`](super::IvfIndex) shares with it. The choice between the two is in
//! `geometry::index`.

use rayon::prelude::*;

use crate::error::{LocalizeError, Result};

/// The paper's number of map neighbours retrieved per query keypoint.
pub const PAPER_KNN_K: usize = 20;

/// Queries per parallel task: fixed, so the work split does not depend on the thread count.
const QUERY_CHUNK: usize = 16;

/// One neighbour: database row index and cosine distance `1 − a·b` of the normalised vectors.
pub type Neighbor = (u32, f32);

/// A k-nearest-neighbour index over descriptor rows, by cosine distance.
///
/// Results list neighbours by ascending distance, ties by ascending index, and must not depend
/// on the thread count. An approximate index may return fewer or other neighbours.
pub trait KnnIndex: Send + Sync {
    /// Descriptor dimension.
    fn dim(&self) -> usize;
    /// Number of indexed rows.
    fn len(&self) -> usize;
    /// True when the index holds no rows.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The `k` nearest rows of each query row (`queries` is `m × dim`, row-major); each list
    /// has `min(k, len)` entries.
    fn search(&self, queries: &[f32], k: usize) -> Result<Vec<Vec<Neighbor>>>;
}

/// Exact search by blocked dot products over all rows, parallel over blocks of rows and of
/// queries.
///
/// Rows are stored L2-normalised and transposed in tiles of 32 rows, so that the kernel
/// multiplies one query value into 32 row values at a time (SIMD over rows). Every score is
/// the sequential sum over the dimensions, computed in the same order whatever the split, and
/// the per-block top-k lists are merged by (score, index), so results are bitwise identical for
/// any thread count.
#[derive(Clone, Debug)]
pub struct BruteForceIndex {
    dim: usize,
    len: usize,
    /// Tiles of `TILE` rows, each `dim × TILE` floats, dimension-major; the last tile is
    /// zero-padded.
    tiles: Vec<f32>,
}

/// Rows per transposed tile.
const TILE: usize = 32;
/// Database rows per parallel task (a multiple of `TILE`), fixed so the split does not depend
/// on the thread count.
const ROW_BLOCK: usize = 256 * TILE;

impl BruteForceIndex {
    /// Indexes `data` (`n × dim`, row-major). Rows are L2-normalised on the way in.
    pub fn new(data: &[f32], dim: usize) -> Result<Self> {
        if dim == 0 {
            return Err(LocalizeError::invalid("knn.dim", "0 is not a dimension"));
        }
        if !data.len().is_multiple_of(dim) {
            return Err(LocalizeError::shape(
                "knn.data.len (multiple of dim)",
                data.len() / dim * dim,
                data.len(),
            ));
        }
        let len = data.len() / dim;
        let mut tiles = vec![0.0f32; len.div_ceil(TILE) * TILE * dim];
        let mut row = vec![0.0f32; dim];
        for (i, src) in data.chunks_exact(dim).enumerate() {
            row.copy_from_slice(src);
            normalize(&mut row);
            let tile = &mut tiles[i / TILE * TILE * dim..(i / TILE + 1) * TILE * dim];
            for (d, v) in row.iter().enumerate() {
                tile[d * TILE + i % TILE] = *v;
            }
        }
        Ok(Self { dim, len, tiles })
    }
}

/// L2-normalises one row in place; non-finite or zero rows become zero.
pub fn normalize(row: &mut [f32]) {
    let n = row.iter().map(|v| v * v).sum::<f32>().sqrt();
    if n.is_finite() && n > 0.0 {
        row.iter_mut().for_each(|v| *v /= n);
    } else {
        row.iter_mut().for_each(|v| *v = 0.0);
    }
}

impl KnnIndex for BruteForceIndex {
    fn dim(&self) -> usize {
        self.dim
    }

    fn len(&self) -> usize {
        self.len
    }

    fn search(&self, queries: &[f32], k: usize) -> Result<Vec<Vec<Neighbor>>> {
        let dim = self.dim;
        if !queries.len().is_multiple_of(dim) {
            return Err(LocalizeError::shape(
                "knn.queries.len (multiple of dim)",
                queries.len() / dim * dim,
                queries.len(),
            ));
        }
        let mut q = queries.to_vec();
        q.chunks_exact_mut(dim).for_each(normalize);
        let nq = q.len() / dim;
        let k = k.min(self.len);
        if k == 0 || nq == 0 {
            return Ok(vec![Vec::new(); nq]);
        }
        let n_row_blocks = self.len.div_ceil(ROW_BLOCK);
        let n_query_chunks = nq.div_ceil(QUERY_CHUNK);
        // Task t covers query chunk t / n_row_blocks and row block t % n_row_blocks.
        let parts: Vec<Vec<TopK>> = (0..n_query_chunks * n_row_blocks)
            .into_par_iter()
            .map(|t| {
                let (qc, rb) = (t / n_row_blocks, t % n_row_blocks);
                let qs = &q[qc * QUERY_CHUNK * dim..((qc + 1) * QUERY_CHUNK).min(nq) * dim];
                self.search_rows(qs, rb * ROW_BLOCK, ((rb + 1) * ROW_BLOCK).min(self.len), k)
            })
            .collect();
        let mut out: Vec<Vec<Neighbor>> = Vec::with_capacity(nq);
        for qc in 0..n_query_chunks {
            let chunk = &parts[qc * n_row_blocks..(qc + 1) * n_row_blocks];
            for j in 0..chunk[0].len() {
                let mut all: Vec<(u32, f32)> =
                    chunk.iter().flat_map(|p| p[j].items.iter().copied()).collect();
                all.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
                all.truncate(k);
                out.push(all.into_iter().map(|(i, s)| (i, 1.0 - s)).collect());
            }
        }
        Ok(out)
    }
}

impl BruteForceIndex {
    /// The top-k of each normalised query in `qs` among rows `start..end` (`start` a multiple
    /// of `TILE`).
    fn search_rows(&self, qs: &[f32], start: usize, end: usize, k: usize) -> Vec<TopK> {
        let dim = self.dim;
        let mut tops: Vec<TopK> = (0..qs.len() / dim).map(|_| TopK::new(k)).collect();
        let mut scores = [0.0f32; TILE];
        for t0 in (start..end).step_by(TILE) {
            let tile = &self.tiles[t0 * dim..(t0 + TILE) * dim];
            let valid = (end - t0).min(TILE);
            for (top, q) in tops.iter_mut().zip(qs.chunks_exact(dim)) {
                tile_scores_best(tile, q, &mut scores);
                if max_score(&scores[..valid]) < top.floor() {
                    continue;
                }
                for (r, &s) in scores[..valid].iter().enumerate() {
                    top.push((t0 + r) as u32, s);
                }
            }
        }
        tops
    }
}

/// The dot products of one normalised query `q` with the `T` rows of one transposed tile
/// (`dim × T` floats, dimension-major): each score is the sequential sum over the dimensions,
/// starting from 0, so every index that uses this kernel computes bitwise the same score for
/// the same (row, query) pair.
#[inline(always)]
pub(crate) fn tile_scores<const T: usize>(tile: &[f32], q: &[f32], scores: &mut [f32; T]) {
    scores.fill(0.0);
    for (col, &qd) in tile.chunks_exact(T).zip(q) {
        for (s, x) in scores.iter_mut().zip(col) {
            *s += x * qd;
        }
    }
}

/// The largest of `scores`, NaN ignored (−∞ when there is none).
#[inline]
pub(crate) fn max_score(scores: &[f32]) -> f32 {
    scores.iter().fold(f32::NEG_INFINITY, |m, &s| if s > m { s } else { m })
}

/// Transposes `n` row-major rows (`n × dim`) into tiles of `T` rows, each `dim × T` floats,
/// dimension-major; the last tile is zero-padded.
pub(crate) fn to_tiles<const T: usize>(rows: &[f32], dim: usize) -> Vec<f32> {
    let n = rows.len() / dim;
    let mut tiles = vec![0.0f32; n.div_ceil(T) * T * dim];
    for (i, src) in rows.chunks_exact(dim).enumerate() {
        let tile = &mut tiles[i / T * T * dim..(i / T + 1) * T * dim];
        for (d, v) in src.iter().enumerate() {
            tile[d * T + i % T] = *v;
        }
    }
    tiles
}

/// The k best entries by (highest dot, then lowest index), kept sorted; NaN scores are
/// ignored. Entries may arrive in any index order.
pub(crate) struct TopK {
    k: usize,
    items: Vec<(u32, f32)>,
}

impl TopK {
    pub(crate) fn new(k: usize) -> Self {
        Self { k, items: Vec::with_capacity(k + 1) }
    }

    /// True when `(a_index, a_score)` ranks before `(b_index, b_score)`.
    #[inline]
    fn before(a_index: u32, a_score: f32, b_index: u32, b_score: f32) -> bool {
        a_score > b_score || (a_score == b_score && a_index < b_index)
    }

    #[inline]
    pub(crate) fn push(&mut self, index: u32, score: f32) {
        if score.is_nan()
            || self.k == 0
            || (self.items.len() == self.k
                && self.items.last().is_some_and(|&(wi, ws)| !Self::before(index, score, wi, ws)))
        {
            return;
        }
        let pos = self.items.partition_point(|&(i, s)| Self::before(i, s, index, score));
        self.items.insert(pos, (index, score));
        self.items.truncate(self.k);
    }

    /// A score below this one cannot enter: the worst kept when full, else −∞. (A score equal
    /// to it may, with a lower index.)
    #[inline]
    pub(crate) fn floor(&self) -> f32 {
        match self.items.last() {
            Some(&(_, s)) if self.items.len() == self.k => s,
            _ => f32::NEG_INFINITY,
        }
    }

    /// The neighbours, nearest first, as (index, cosine distance `1 − dot`).
    pub(crate) fn into_neighbors(self) -> Vec<Neighbor> {
        self.items.into_iter().map(|(i, s)| (i, 1.0 - s)).collect()
    }
}

crate::simd::dispatched!(
    /// [`tile_scores`] for tiles of 32 rows on the best copy for this CPU.
    tile_scores_best, tile_scores_avx2, tile_scores::<32>,
    (tile: &[f32], q: &[f32], scores: &mut [f32; 32])
);

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn the_dispatched_tile_kernel_gives_the_baseline_bits() {
        let values = crate::model::native::kernels::tests::values;
        let (tile, q) = (values(32 * 30, 11), values(30, 12));
        let (mut base, mut best) = ([0.0f32; 32], [0.0f32; 32]);
        tile_scores(&tile, &q, &mut base);
        tile_scores_best(&tile, &q, &mut best);
        let isa = crate::simd::isa();
        assert!(base.iter().zip(&best).all(|(a, b)| a.to_bits() == b.to_bits()), "tile scores on {isa}");
    }

    fn random_rows(n: usize, dim: usize, seed: u64) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n * dim).map(|_| rng.random::<f32>() - 0.5).collect()
    }

    /// Reference: f64 scores, full sort.
    fn naive(data: &[f32], queries: &[f32], dim: usize, k: usize) -> Vec<Vec<u32>> {
        let unit = |r: &[f32]| {
            let n = r.iter().map(|v| (*v as f64).powi(2)).sum::<f64>().sqrt();
            r.iter().map(|v| *v as f64 / n).collect::<Vec<f64>>()
        };
        queries
            .chunks_exact(dim)
            .map(|q| {
                let q = unit(q);
                let mut s: Vec<(f64, u32)> = data
                    .chunks_exact(dim)
                    .enumerate()
                    .map(|(i, r)| (-unit(r).iter().zip(&q).map(|(a, b)| a * b).sum::<f64>(), i as u32))
                    .collect();
                s.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                s.into_iter().take(k).map(|x| x.1).collect()
            })
            .collect()
    }

    #[test]
    fn matches_a_naive_sort_and_orders_by_distance() {
        // 20 000 rows span three row blocks, so the block merge is exercised too.
        for (n, dim) in [(3000, 30usize), (3000, 128), (20_000, 13)] {
            let data = random_rows(n, dim, 1);
            let queries = random_rows(37, dim, 2);
            let idx = BruteForceIndex::new(&data, dim).unwrap();
            let got = idx.search(&queries, PAPER_KNN_K).unwrap();
            let want = naive(&data, &queries, dim, PAPER_KNN_K);
            assert_eq!(got.len(), 37);
            let mut agree = 0;
            for (g, w) in got.iter().zip(&want) {
                assert_eq!(g.len(), PAPER_KNN_K);
                assert!(g.windows(2).all(|p| p[0].1 <= p[1].1));
                // f32 vs f64 rounding may swap near-ties; the first neighbour must agree.
                assert_eq!(g[0].0, w[0]);
                agree += g.iter().filter(|(i, _)| w.contains(i)).count();
            }
            assert!(agree as f64 >= 0.99 * (37 * PAPER_KNN_K) as f64, "dim {dim}: {agree}");
        }
    }

    #[test]
    fn a_query_equal_to_a_row_finds_it_at_distance_zero() {
        let data = random_rows(500, 30, 5);
        let idx = BruteForceIndex::new(&data, 30).unwrap();
        let q: Vec<f32> = data[30 * 123..30 * 124].iter().map(|v| v * 3.0).collect();
        let r = idx.search(&q, 3).unwrap();
        assert_eq!(r[0][0].0, 123);
        assert!(r[0][0].1.abs() < 1e-6);
        // k larger than the index, and k = 0.
        assert_eq!(idx.search(&q, 10_000).unwrap()[0].len(), 500);
        assert!(idx.search(&q, 0).unwrap()[0].is_empty());
    }

    #[test]
    fn identical_for_any_thread_count() {
        let data = random_rows(20_000, 30, 8);
        let queries = random_rows(70, 30, 9);
        let idx = BruteForceIndex::new(&data, 30).unwrap();
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| idx.search(&queries, 20).unwrap())
        };
        let bits = |r: Vec<Vec<Neighbor>>| -> Vec<(u32, u32)> {
            r.into_iter().flatten().map(|(i, d)| (i, d.to_bits())).collect()
        };
        let one = bits(run(1));
        assert_eq!(one, bits(run(3)));
        assert_eq!(one, bits(run(7)));
    }

    #[test]
    fn topk_orders_by_score_then_index_whatever_the_arrival_order() {
        let mut t = TopK::new(3);
        for (i, s) in [(9, 0.5), (4, 0.5), (7, 0.9), (2, f32::NAN), (1, 0.1), (5, 0.5), (3, 0.5)] {
            t.push(i, s);
        }
        let got: Vec<u32> = t.into_neighbors().into_iter().map(|n| n.0).collect();
        assert_eq!(got, vec![7, 3, 4]);
    }

    #[test]
    fn ties_keep_the_lower_index_and_shapes_are_checked() {
        let data = vec![1.0f32, 0.0, 1.0, 0.0, 0.0, 1.0, 1.0, 0.0];
        let idx = BruteForceIndex::new(&data, 2).unwrap();
        let r = idx.search(&[1.0, 0.0], 2).unwrap();
        assert_eq!(r[0].iter().map(|n| n.0).collect::<Vec<_>>(), vec![0, 1]);
        assert!(idx.search(&[1.0, 0.0, 1.0], 2).is_err());
        assert!(BruteForceIndex::new(&[1.0, 2.0, 3.0], 2).is_err());
    }
}
