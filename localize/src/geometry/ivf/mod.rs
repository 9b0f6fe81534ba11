//! IVF: an approximate cosine k-nearest-neighbour index (inverted file over a spherical
//! k-means coarse quantiser, a scan of the probed lists): IVF-Flat with f32 rows by default,
//! IVF-SQ8 with `codes = "i8"` (one byte a component, the candidates re-ranked exactly: see
//! [`super::sq8`]).
//!
//! Build: the rows are L2-normalised ([`normalize`]); a seeded sample of
//! `nlist × TRAIN_ROWS_PER_LIST` rows trains `nlist` unit centroids by spherical k-means
//! (initialised with distinct random sample rows, at most [`KMEANS_ITERATIONS`] Lloyd
//! iterations, stopping early when no assignment changes); every row then joins the list of its
//! nearest centroid (highest dot product, ties to the lower centroid). Search: each query scans
//! the rows of its `nprobe` nearest lists (exactly with f32 rows; with i8 codes approximately,
//! then re-ranks the best candidates exactly) and keeps the top k by the same score and tie
//! rule as [`BruteForceIndex`](super::BruteForceIndex). The queries of one call (a frame's
//! keypoints) are scanned together, list by list ([`scan`]), with the results of a scan query
//! by query.
//!
//! Scores come from the same kernel as the exact index (the sequential sum over dimensions of
//! the same normalised values), so with f32 rows and `nprobe = nlist` the results equal the
//! exact index's bit for bit; with i8 codes every returned distance is still the exact one. Parallel work (assignments, queries) is split per row or per query and every
//! reduction runs in a fixed order, so the index and the results do not depend on the thread
//! count.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::knn::{KnnIndex, Neighbor, normalize, to_tiles};
use super::pq4::Pq4;
use super::sq8::{Codes, Sq8};
use crate::error::{LocalizeError, Result};
use crate::mapped::Slab;

/// Default seed of the k-means training sample and initialisation.
pub const DEFAULT_IVF_SEED: u64 = 0x6b6f_616c_6169_7666;
/// Lloyd iterations at most (training stops earlier when no sample changes list).
pub const KMEANS_ITERATIONS: usize = 10;
/// Training rows per list: the k-means sample is `nlist × TRAIN_ROWS_PER_LIST` rows (all rows
/// when there are fewer). FAISS warns below 39 per list.
pub const TRAIN_ROWS_PER_LIST: usize = 64;
/// The largest `nlist` accepted.
pub const MAX_NLIST: usize = 1 << 20;

/// Rows per transposed tile of a list (lists are padded to a multiple of it). 32, as in the
/// exact index: LLVM vectorises the 32-lane kernel at opt-level 2 (the dev profile) but not
/// the 16-lane one (measured 2.2 vs 10 ns per 30-d row).
pub(crate) const IVF_TILE: usize = 32;
/// Rows per parallel assignment task, fixed so the split does not depend on the thread count.
const ASSIGN_CHUNK: usize = 512;
/// Queries per parallel search task, scanned together list by list ([`scan`]): a frame's
/// keypoints (up to about a hundred) are one task.
const QUERY_BATCH: usize = 128;
/// Marks a padding slot of a list.
pub(crate) const PAD: u32 = u32::MAX;

fn default_seed() -> u64 {
    DEFAULT_IVF_SEED
}

/// IVF settings.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IvfParams {
    /// Number of lists (k-means centroids), 1 ..= [`MAX_NLIST`]. An index over fewer rows
    /// than `nlist` uses one list per row.
    pub nlist: usize,
    /// Lists scanned per query, 1 ..= `nlist`. `nprobe = nlist` is exact search.
    pub nprobe: usize,
    /// Seed of the training sample and the initial centroids. Default [`DEFAULT_IVF_SEED`].
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// How the rows are stored and scanned: `f32` (the default) or `i8`.
    #[serde(default, skip_serializing_if = "Codes::is_f32")]
    pub codes: Codes,
}

impl IvfParams {
    /// `nlist` and `nprobe` with the default seed.
    pub fn new(nlist: usize, nprobe: usize) -> Self {
        Self { nlist, nprobe, seed: DEFAULT_IVF_SEED, codes: Codes::F32 }
    }

    /// The same settings with rows stored as `codes`.
    pub fn with_codes(self, codes: Codes) -> Self {
        Self { codes, ..self }
    }

    /// Checks the ranges; errors name `index.nlist` or `index.nprobe`.
    pub fn validate(&self) -> Result<()> {
        if self.nlist == 0 || self.nlist > MAX_NLIST {
            return Err(LocalizeError::invalid(
                "index.nlist",
                format!("{} is not in 1..={MAX_NLIST}", self.nlist),
            ));
        }
        if self.nprobe == 0 {
            return Err(LocalizeError::invalid("index.nprobe", "must be at least 1"));
        }
        if self.nprobe > self.nlist {
            return Err(LocalizeError::invalid(
                "index.nprobe",
                format!("{} is more than index.nlist = {}", self.nprobe, self.nlist),
            ));
        }
        Ok(())
    }
}

/// An IVF index (IVF-Flat, or IVF-SQ8 with i8 codes) over L2-normalised rows (see the module
/// docs).
#[derive(Clone, Debug)]
pub struct IvfIndex {
    dim: usize,
    len: usize,
    /// Lists actually built: `min(params.nlist, len)`.
    nlist: usize,
    /// The settings asked for.
    params: IvfParams,
    /// Unit centroids, row-major (`nlist × dim`).
    centroids: Vec<f32>,
    /// The centroids transposed in tiles of `IVF_TILE`.
    centroid_tiles: Vec<f32>,
    /// Slot range of list `l`: `list_starts[l]..list_starts[l + 1]` (multiples of `IVF_TILE`).
    list_starts: Vec<usize>,
    /// Row index of every slot (`PAD` in padding slots); rows of a list in ascending order.
    ids: Slab<u32>,
    /// Normalised rows by slot, in tiles of `IVF_TILE` (`dim × IVF_TILE` floats each); empty
    /// with i8 codes.
    tiles: Vec<f32>,
    /// The i8 codes and the rows for re-ranking, with `codes = "i8"` (in tiles of
    /// `IVF_TILE`, scanned) or `"pq4"` (a slot's code contiguous, for re-ranking only).
    sq8: Option<Box<Sq8>>,
    /// The 4-bit codes, with `codes = "pq4"`.
    pq4: Option<Box<Pq4>>,
}

impl IvfIndex {
    /// Trains the coarse quantiser on `data` (`n × dim`, row-major) and fills the lists. Rows
    /// are L2-normalised on the way in. Errors: invalid `params`, `dim` 0, a data length that is
    /// not a multiple of `dim`, more than `u32::MAX` rows.
    pub fn new(data: &[f32], dim: usize, params: IvfParams) -> Result<Self> {
        params.validate()?;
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
        if u32::try_from(len).map_or(true, |n| n == PAD) {
            return Err(LocalizeError::invalid("knn.data", format!("{len} rows: at most 2^32 - 2")));
        }
        let mut rows = data.to_vec();
        rows.par_chunks_mut(dim * ASSIGN_CHUNK).for_each(|c| c.chunks_exact_mut(dim).for_each(normalize));
        let nlist = params.nlist.min(len);
        let centroids = train(&rows, dim, nlist, params.seed);
        let centroid_tiles = to_tiles::<IVF_TILE>(&centroids, dim);
        let labels = assign(&rows, dim, &centroid_tiles, nlist);
        let (list_starts, ids) = lists_of(&labels, nlist)?;
        let slots = list_starts[nlist];
        let (tiles, sq8, pq4) = match params.codes {
            Codes::I8 => (Vec::new(), Some(Box::new(Sq8::new::<IVF_TILE>(rows, dim, &ids, PAD))), None),
            Codes::Pq4 => {
                let pq4 = Pq4::new(&rows, dim, &labels, &centroids, &ids, PAD, params.seed);
                (Vec::new(), Some(Box::new(Sq8::new::<1>(rows, dim, &ids, PAD))), Some(Box::new(pq4)))
            }
            Codes::F32 => {
                let mut tiles = vec![0.0f32; slots * dim];
                tiles.par_chunks_mut(IVF_TILE * dim).enumerate().for_each(|(t, tile)| {
                    for (r, &id) in ids[t * IVF_TILE..(t + 1) * IVF_TILE].iter().enumerate() {
                        if id != PAD {
                            let row = &rows[id as usize * dim..(id as usize + 1) * dim];
                            for (d, v) in row.iter().enumerate() {
                                tile[d * IVF_TILE + r] = *v;
                            }
                        }
                    }
                });
                (tiles, None, None)
            }
        };
        Ok(Self {
            dim,
            len,
            nlist,
            params,
            centroids,
            centroid_tiles,
            list_starts,
            ids: ids.into(),
            tiles,
            sq8,
            pq4,
        })
    }

    /// Drops the f32 rows of an index with i8 codes (a no-op otherwise): candidates are then
    /// re-ranked by their decoded codes, as a compact map's ([`crate::CompactMap`]).
    pub fn drop_rows(&mut self) {
        if let Some(sq8) = self.sq8.as_deref_mut() {
            sq8.rows = None;
        }
    }

    /// Whether rows are re-ranked against f32 copies (false for a compact map's index).
    pub fn has_rows(&self) -> bool {
        self.sq8.as_ref().is_none_or(|s| s.rows.is_some())
    }

    /// The settings the index was built with.
    pub fn params(&self) -> IvfParams {
        self.params
    }

    /// Lists built: `min(params.nlist, len)`.
    pub fn nlist(&self) -> usize {
        self.nlist
    }

    /// Lists scanned per query by [`KnnIndex::search`]: `min(params.nprobe, nlist)`.
    pub fn nprobe(&self) -> usize {
        self.params.nprobe.min(self.nlist)
    }

    /// The unit centroids, row-major (`nlist × dim`).
    pub fn centroids(&self) -> &[f32] {
        &self.centroids
    }

    /// The row indices of every list, ascending within a list.
    pub fn lists(&self) -> Vec<Vec<u32>> {
        (0..self.nlist).map(|l| self.list(l).iter().copied().filter(|&i| i != PAD).collect()).collect()
    }

    fn list(&self, l: usize) -> &[u32] {
        &self.ids[self.list_starts[l]..self.list_starts[l + 1]]
    }

    /// Slots of every list, padding included.
    pub fn slots(&self) -> usize {
        self.ids.len()
    }

    /// Like [`KnnIndex::search`] with `nprobe` lists per query instead of the built setting
    /// (clamped to `1..=nlist`), so that one index serves a sweep of settings.
    pub fn search_nprobe(&self, queries: &[f32], k: usize, nprobe: usize) -> Result<Vec<Vec<Neighbor>>> {
        self.search_candidates(queries, k, nprobe, None)
    }

    /// Like [`Self::search_nprobe`], with `candidates` re-ranked a query instead of the
    /// default for the codes (`None`; ignored with f32 rows, which are scanned exactly).
    pub fn search_candidates(
        &self,
        queries: &[f32],
        k: usize,
        nprobe: usize,
        candidates: Option<usize>,
    ) -> Result<Vec<Vec<Neighbor>>> {
        let dim = self.dim;
        if !queries.len().is_multiple_of(dim) {
            return Err(LocalizeError::shape(
                "knn.queries.len (multiple of dim)",
                queries.len() / dim * dim,
                queries.len(),
            ));
        }
        let nq = queries.len() / dim;
        let k = k.min(self.len);
        if k == 0 || nq == 0 {
            return Ok(vec![Vec::new(); nq]);
        }
        let nprobe = nprobe.clamp(1, self.nlist);
        Ok(queries
            .par_chunks(QUERY_BATCH * dim)
            .flat_map_iter(|batch| self.search_batch(batch, k, nprobe, candidates))
            .collect())
    }
}

impl KnnIndex for IvfIndex {
    fn dim(&self) -> usize {
        self.dim
    }

    fn len(&self) -> usize {
        self.len
    }

    fn search(&self, queries: &[f32], k: usize) -> Result<Vec<Vec<Neighbor>>> {
        self.search_nprobe(queries, k, self.nprobe())
    }
}

/// Scores of a normalised query against every centroid (tiles of `IVF_TILE`, padded).
fn centroid_scores(centroid_tiles: &[f32], dim: usize, q: &[f32], out: &mut Vec<f32>) {
    out.clear();
    let mut s = [0.0f32; IVF_TILE];
    for tile in centroid_tiles.chunks_exact(IVF_TILE * dim) {
        crate::geometry::knn::tile_scores_best(tile, q, &mut s);
        out.extend_from_slice(&s);
    }
}

/// The nearest of `nlist` centroids of every row (ties to the lower centroid; a row whose
/// scores are all NaN joins list 0), in parallel over fixed chunks of rows.
pub(crate) fn assign(rows: &[f32], dim: usize, centroid_tiles: &[f32], nlist: usize) -> Vec<u32> {
    rows.par_chunks(ASSIGN_CHUNK * dim)
        .flat_map_iter(|chunk| {
            let mut scores = Vec::with_capacity(centroid_tiles.len() / dim);
            chunk
                .chunks_exact(dim)
                .map(|row| {
                    centroid_scores(centroid_tiles, dim, row, &mut scores);
                    let mut best = 0usize;
                    for (c, &s) in scores[..nlist].iter().enumerate() {
                        // Strictly greater keeps the lower centroid on ties; NaN never wins.
                        if s > scores[best] || (scores[best].is_nan() && !s.is_nan()) {
                            best = c;
                        }
                    }
                    best as u32
                })
                .collect::<Vec<_>>()
        })
        .collect()
}

/// The training sample of an index over `n` rows with `nlist` lists: row indices in sample
/// order, `min(n, nlist × TRAIN_ROWS_PER_LIST)` of them, the first `nlist` distinct (the
/// initial centroids). A partial Fisher–Yates shuffle seeded by `seed`.
pub(crate) fn sample_indices(n: usize, nlist: usize, seed: u64) -> Vec<u32> {
    if nlist == 0 {
        return Vec::new();
    }
    let m = n.min(nlist.saturating_mul(TRAIN_ROWS_PER_LIST));
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut perm: Vec<u32> = (0..n as u32).collect();
    for i in 0..m {
        let j = rng.random_range(i as u64..n as u64) as usize;
        perm.swap(i, j);
    }
    perm.truncate(m);
    perm
}

/// Spherical k-means on a seeded sample of the normalised `rows`: `nlist` unit centroids,
/// row-major. `nlist ≤ rows / dim`.
fn train(rows: &[f32], dim: usize, nlist: usize, seed: u64) -> Vec<f32> {
    let picks = sample_indices(rows.len() / dim, nlist, seed);
    let mut sample = Vec::with_capacity(picks.len() * dim);
    for &i in &picks {
        sample.extend_from_slice(&rows[i as usize * dim..(i as usize + 1) * dim]);
    }
    drop(picks);
    train_on_sample(&sample, dim, nlist)
}

/// Spherical k-means on `sample` (normalised rows in [`sample_indices`] order): `nlist` unit
/// centroids, row-major, starting from the first `nlist` rows.
pub(crate) fn train_on_sample(sample: &[f32], dim: usize, nlist: usize) -> Vec<f32> {
    if nlist == 0 {
        return Vec::new();
    }
    let mut centroids = sample[..nlist * dim].to_vec();
    let mut labels: Vec<u32> = Vec::new();
    let mut sums = vec![0.0f64; nlist * dim];
    let mut counts = vec![0usize; nlist];
    for _ in 0..KMEANS_ITERATIONS {
        let tiles = to_tiles::<IVF_TILE>(&centroids, dim);
        let next = assign(sample, dim, &tiles, nlist);
        if next == labels {
            break;
        }
        labels = next;
        sums.fill(0.0);
        counts.fill(0);
        for (row, &l) in sample.chunks_exact(dim).zip(&labels) {
            counts[l as usize] += 1;
            for (s, v) in sums[l as usize * dim..(l as usize + 1) * dim].iter_mut().zip(row) {
                *s += f64::from(*v);
            }
        }
        for ((c, s), &count) in centroids.chunks_exact_mut(dim).zip(sums.chunks_exact(dim)).zip(&counts) {
            let norm = s.iter().map(|v| v * v).sum::<f64>().sqrt();
            // An empty list, or members that cancel out, keeps its centroid.
            if count > 0 && norm.is_finite() && norm > 0.0 {
                for (cv, sv) in c.iter_mut().zip(s) {
                    *cv = (sv / norm) as f32;
                }
            }
        }
    }
    centroids
}

/// The lists of rows labelled `labels` (list of every row, `< nlist`): the slot range starts of
/// every list (each padded to a multiple of `IVF_TILE`, `nlist + 1` of them) and the row of
/// every slot (`PAD` in padding), ascending row index within each list. Errors: more slots than
/// `u32` counts.
pub(crate) fn lists_of(labels: &[u32], nlist: usize) -> Result<(Vec<usize>, Vec<u32>)> {
    let mut counts = vec![0usize; nlist];
    for &l in labels {
        counts[l as usize] += 1;
    }
    let mut list_starts = Vec::with_capacity(nlist + 1);
    list_starts.push(0usize);
    for &c in &counts {
        list_starts.push(list_starts[list_starts.len() - 1] + c.div_ceil(IVF_TILE) * IVF_TILE);
    }
    let slots = list_starts[nlist];
    if u32::try_from(slots).is_err() {
        return Err(LocalizeError::invalid(
            "knn.data",
            format!("{slots} slots with padding: at most 2^32 - 1"),
        ));
    }
    let mut ids = vec![PAD; slots];
    let mut fill: Vec<usize> = list_starts[..nlist].to_vec();
    for (i, &l) in labels.iter().enumerate() {
        ids[fill[l as usize]] = i as u32;
        fill[l as usize] += 1;
    }
    Ok((list_starts, ids))
}

mod parts;
mod scan;
#[cfg(test)]
mod tests;

pub(crate) use parts::IvfParts;
