//! 4-bit residual codes scanned by table lookups ("fast scan"), for
//! [`IvfIndex`](super::IvfIndex) with `codes = "pq4"`: half a byte a component, half of
//! IVF-SQ8's memory traffic in the scan, with the candidates re-ranked by IVF-SQ8 codes (or
//! exactly, against the f32 rows where the index keeps them).
//!
//! **Codes.** A row `x` in the list of centroid `c` is stored as its residual `x − c`, each
//! component replaced by the nearest of 16 levels of its own codebook (product quantisation
//! with one-dimensional sub-quantisers; [`Pq4::subs`] is the dimension rounded up to even, the
//! pad component zero). The codebooks are trained by seeded k-means on the residuals of a
//! sample of rows (the same for every list). Two-dimensional sub-quantisers (a quarter byte a
//! component) were measured first and lost: on SIM-3 descriptors at 5·10⁶ rows they need 8×
//! the re-ranked candidates for the recall of i8 codes, and were slower
//! (`docs/compact-maps.md`).
//!
//! **Scan.** For a unit query `q`, the score of a row is approximated as
//! `⟨q, c⟩ + Σ_d q_d · C_d[code_d]`. The sum's table, 16 entries a component, does not depend
//! on the list (the residual is scored, not the row), so it is built once a query and
//! quantised to bytes: entry `e` of component `d` becomes `round((e − b_d) / δ)` with `b_d`
//! the smallest entry of `d` and `δ` one step for all of them, so that the integer sums of a
//! row's [`Pq4::subs`] bytes cannot overflow 16 bits. The approximate score is then
//! `⟨q, c⟩ + Σ_d b_d + δ · sum`. The sums are exact integer arithmetic, so the AVX2 kernel
//! (`vpshufb`, 32 rows a block, [`crate::simd::pq4_block_sums_avx2`]) and the plain loop give the
//! same scores, and the candidates do not depend on the CPU.
//!
//! **Layout.** Codes are stored by slot in blocks of [`BLOCK`] slots (a list's slots are a
//! whole number of blocks): for each component, 16 bytes, byte `i` holding slot `i`'s code in
//! its low nibble and slot `i + 16`'s in its high nibble.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::mapped::Slab;

/// Slots a block of codes: the IVF lists' tile.
pub(crate) const BLOCK: usize = 32;
/// Levels a component (4 bits).
const LEVELS: usize = 16;
/// Residuals sampled to train the codebooks (all rows when there are fewer).
const TRAIN_SAMPLE: usize = 1 << 16;
/// Lloyd iterations of a codebook at most (stopping early when no sample changes level).
const ITERATIONS: usize = 25;
/// Seed offset of the codebook sample, so that it differs from the coarse quantiser's.
const SEED_SALT: u64 = 0x7071_3466_6173_7473;

/// Candidates the scan keeps per neighbour asked for, for the re-ranking.
pub const PQ4_RERANK_PER_K: usize = 4;
/// Candidates the scan keeps at least.
pub const PQ4_RERANK_MIN: usize = 128;

/// The candidates a 4-bit scan for `k` neighbours keeps by default:
/// `max(PQ4_RERANK_PER_K · k, PQ4_RERANK_MIN)`.
pub fn pq4_rerank_candidates(k: usize) -> usize {
    k.saturating_mul(PQ4_RERANK_PER_K).max(PQ4_RERANK_MIN)
}

/// The 4-bit codes of an index's slots and their codebooks (see the module docs).
#[derive(Clone, Debug)]
pub(crate) struct Pq4 {
    /// Sub-quantisers (components): the dimension rounded up to even (the AVX2 kernel takes
    /// two at a time).
    pub(crate) subs: usize,
    /// Codebooks, `subs × 16` f32: level `j` of component `d` at `d · 16 + j`.
    pub(crate) codebooks: Vec<f32>,
    /// Codes by slot in blocks of [`BLOCK`] (`subs × 16` bytes a block).
    pub(crate) blocks: Slab<u8>,
}

/// A query's quantised table: `subs × 16` bytes, the sum of the biases, and the step.
#[derive(Clone, Debug, Default)]
pub(crate) struct Lut {
    pub(crate) bytes: Vec<u8>,
    pub(crate) bias: f32,
    pub(crate) delta: f32,
}

impl Pq4 {
    /// Sub-quantisers for dimension `dim`.
    pub(crate) fn subs_for(dim: usize) -> usize {
        dim.next_multiple_of(2)
    }

    /// Bytes of codes a block for dimension `dim`.
    pub(crate) fn block_bytes(dim: usize) -> usize {
        Self::subs_for(dim) * LEVELS
    }

    /// Values of the codebooks for dimension `dim`.
    pub(crate) fn codebook_len(dim: usize) -> usize {
        Self::subs_for(dim) * LEVELS
    }

    /// Trains the codebooks on a seeded sample of residuals and encodes every slot. `rows` are
    /// the normalised rows (row-major), `labels[i]` row `i`'s list, `centroids` the lists'
    /// (row-major) and `ids[slot]` the row of each slot (`pad` in padding slots, encoded as
    /// zeros; a list's slots are whole blocks).
    pub(crate) fn new(
        rows: &[f32],
        dim: usize,
        labels: &[u32],
        centroids: &[f32],
        ids: &[u32],
        pad: u32,
        seed: u64,
    ) -> Self {
        let subs = Self::subs_for(dim);
        let n = labels.len();
        let residual = |i: usize, d: usize| -> f32 {
            if d < dim { rows[i * dim + d] - centroids[labels[i] as usize * dim + d] } else { 0.0 }
        };
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ SEED_SALT);
        let sample: Vec<usize> = if n <= TRAIN_SAMPLE {
            (0..n).collect()
        } else {
            (0..TRAIN_SAMPLE).map(|_| rng.random_range(0..n as u64) as usize).collect()
        };
        let codebooks: Vec<f32> = (0..subs)
            .into_par_iter()
            .flat_map_iter(|d| {
                let points: Vec<f32> = sample.iter().map(|&i| residual(i, d)).collect();
                train_codebook(&points)
            })
            .collect();
        let block_bytes = subs * LEVELS;
        let mut blocks = vec![0u8; ids.len() / BLOCK * block_bytes];
        blocks.par_chunks_mut(block_bytes).enumerate().for_each(|(b, block)| {
            for (s, &id) in ids[b * BLOCK..(b + 1) * BLOCK].iter().enumerate() {
                if id == pad {
                    continue;
                }
                for d in 0..subs {
                    let code = nearest(&codebooks[d * LEVELS..(d + 1) * LEVELS], residual(id as usize, d));
                    block[d * LEVELS + s % 16] |= if s < 16 { code } else { code << 4 };
                }
            }
        });
        Self { subs, codebooks, blocks: blocks.into() }
    }

    /// The codes of block `b`.
    #[inline]
    pub(crate) fn block(&self, b: usize) -> &[u8] {
        let len = self.subs * LEVELS;
        &self.blocks[b * len..(b + 1) * len]
    }

    /// The quantised table of a normalised query `q` (see the module docs).
    pub(crate) fn lut(&self, q: &[f32], out: &mut Lut) {
        // Sums of `subs` bytes stay within u16.
        let steps = (usize::from(u16::MAX) / self.subs.max(1)).min(255) as f32;
        let mut widest = 0.0f32;
        let mut bias = 0.0f32;
        for (d, book) in self.codebooks.chunks_exact(LEVELS).enumerate() {
            let qd = q.get(d).copied().unwrap_or(0.0);
            // The levels ascend, so the extremes are the first and last.
            let (a, b) = (qd * book[0], qd * book[LEVELS - 1]);
            widest = widest.max((a - b).abs());
            bias += a.min(b);
        }
        let delta = if widest > 0.0 && widest.is_finite() { widest / steps } else { 1.0 };
        out.bytes.clear();
        for (d, book) in self.codebooks.chunks_exact(LEVELS).enumerate() {
            let qd = q.get(d).copied().unwrap_or(0.0);
            let low = (qd * book[0]).min(qd * book[LEVELS - 1]);
            out.bytes.extend(book.iter().map(|&c| ((qd * c - low) / delta).round().clamp(0.0, steps) as u8));
        }
        out.bias = bias;
        out.delta = delta;
    }
}

/// The level of an ascending codebook nearest to `x` (ties to the lower).
#[inline]
fn nearest(book: &[f32], x: f32) -> u8 {
    let mut best = (0u8, f32::INFINITY);
    for (j, &c) in book.iter().enumerate() {
        let d = (x - c).abs();
        if d < best.1 {
            best = (j as u8, d);
        }
    }
    best.0
}

/// 16 ascending levels for the values `points` by Lloyd's algorithm (k-means in one dimension,
/// f64 sums, sequential, so the result is the same on every run), initialised at the
/// quantiles `(j + ½) / 16`; a level left without members keeps its place. Fewer than 16
/// distinct points: every value still gets a level.
fn train_codebook(points: &[f32]) -> Vec<f32> {
    let mut sorted: Vec<f32> = points.iter().copied().filter(|v| v.is_finite()).collect();
    if sorted.is_empty() {
        return vec![0.0; LEVELS];
    }
    sorted.sort_unstable_by(f32::total_cmp);
    let mut book: Vec<f32> = (0..LEVELS).map(|j| sorted[(2 * j + 1) * sorted.len() / (2 * LEVELS)]).collect();
    let mut labels = vec![u8::MAX; sorted.len()];
    for _ in 0..ITERATIONS {
        let mut changed = false;
        let mut sums = [[0.0f64; 2]; LEVELS];
        for (&x, label) in sorted.iter().zip(labels.iter_mut()) {
            let j = nearest(&book, x);
            changed |= j != *label;
            *label = j;
            sums[j as usize][0] += f64::from(x);
            sums[j as usize][1] += 1.0;
        }
        if !changed {
            break;
        }
        for (c, s) in book.iter_mut().zip(&sums) {
            if s[1] > 0.0 {
                *c = (s[0] / s[1]) as f32;
            }
        }
        // Means of ordered cells stay ordered; equal levels (repeated quantiles) stay equal.
        book.sort_unstable_by(f32::total_cmp);
    }
    book
}

/// The 32 integer sums of a block's codes (`subs × 16` bytes) over the quantised table `lut`
/// (as many bytes): exact u16 arithmetic (the table keeps every sum within u16). Returns the
/// mask of the slots whose sum is at least `least` (bit `i` for slot `i`).
#[inline(always)]
pub(crate) fn block_sums(block: &[u8], lut: &[u8], least: u16, out: &mut [u16; BLOCK]) -> u32 {
    out.fill(0);
    for (codes, table) in block.chunks_exact(LEVELS).zip(lut.chunks_exact(LEVELS)) {
        for (i, &c) in codes.iter().enumerate() {
            out[i] += u16::from(table[usize::from(c & 15)]);
            out[i + 16] += u16::from(table[usize::from(c >> 4)]);
        }
    }
    out.iter().enumerate().fold(0u32, |mask, (i, &s)| mask | (u32::from(s >= least) << i))
}

/// [`block_sums`] on AVX2 where the CPU has it ([`crate::simd::pq4_block_sums_avx2`]), else the
/// plain loop: the same exact sums and mask.
#[inline]
pub(crate) fn block_sums_best(block: &[u8], lut: &[u8], least: u16, out: &mut [u16; BLOCK]) -> u32 {
    match crate::simd::pq4_block_sums_avx2(block, lut, least, out) {
        Some(mask) => mask,
        None => block_sums(block, lut, least, out),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_avx2_kernel_gives_the_plain_sums() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for subs in [2usize, 16, 64] {
            let block: Vec<u8> = (0..subs * 16).map(|_| rng.random()).collect();
            let levels = (65535 / subs).min(255) as u8;
            let lut: Vec<u8> = (0..subs * 16).map(|_| rng.random_range(0..=levels)).collect();
            let (mut plain, mut best) = ([0u16; 32], [0u16; 32]);
            for least in [0u16, 1, 800, 2000, u16::MAX] {
                let mask = block_sums(&block, &lut, least, &mut plain);
                assert_eq!(block_sums_best(&block, &lut, least, &mut best), mask, "mask at {least}");
                assert_eq!(plain, best, "{subs} sub-quantisers on {}", crate::simd::isa());
                for (i, &s) in plain.iter().enumerate() {
                    assert_eq!(mask >> i & 1 == 1, s >= least, "slot {i} at {least}");
                }
            }
            for (s, &got) in plain.iter().enumerate() {
                let want: u32 = (0..subs)
                    .map(|m| {
                        let byte = block[m * 16 + s % 16];
                        let code = if s < 16 { byte & 15 } else { byte >> 4 };
                        u32::from(lut[m * 16 + usize::from(code)])
                    })
                    .sum();
                assert_eq!(u32::from(got), want, "slot {s}");
            }
        }
    }

    #[test]
    fn a_codebook_of_sixteen_clusters_finds_them() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let points: Vec<f32> =
            (0..4000).map(|i| (i % 16) as f32 * 0.5 + rng.random_range(-0.05..0.05)).collect();
        let book = train_codebook(&points);
        assert!(book.windows(2).all(|w| w[0] <= w[1]), "ascending: {book:?}");
        for j in 0..16 {
            let c = j as f32 * 0.5;
            let d = (book[usize::from(nearest(&book, c))] - c).abs();
            assert!(d < 0.02, "centre {c}: nearest level {d} away");
        }
        assert_eq!(train_codebook(&points), book, "deterministic");
        // Degenerate samples still give 16 levels.
        assert_eq!(train_codebook(&[]), vec![0.0; 16]);
        assert_eq!(train_codebook(&[1.0, 1.0, f32::NAN]), vec![1.0; 16]);
    }

    #[test]
    fn the_table_approximates_the_residual_score() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let dim = 30;
        let n = 2000;
        let mut rows: Vec<f32> = (0..n * dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        rows.chunks_exact_mut(dim).for_each(super::super::knn::normalize);
        let centroids = vec![0.0f32; dim];
        let labels = vec![0u32; n];
        let slots = n.next_multiple_of(BLOCK);
        let ids: Vec<u32> = (0..slots as u32).map(|i| if (i as usize) < n { i } else { u32::MAX }).collect();
        let pq = Pq4::new(&rows, dim, &labels, &centroids, &ids, u32::MAX, 5);
        let q = &rows[..dim];
        let mut lut = Lut::default();
        pq.lut(q, &mut lut);
        let mut sums = [0u16; 32];
        let mut err2 = 0.0f64;
        for b in 0..slots / BLOCK {
            block_sums(pq.block(b), &lut.bytes, 0, &mut sums);
            for (s, &sum) in sums.iter().enumerate() {
                let id = b * BLOCK + s;
                if id < n {
                    let exact: f32 = rows[id * dim..(id + 1) * dim].iter().zip(q).map(|(a, b)| a * b).sum();
                    let approx = lut.bias + lut.delta * f32::from(sum);
                    err2 += f64::from(approx - exact).powi(2);
                }
            }
        }
        let rms = (err2 / n as f64).sqrt();
        assert!(rms < 0.02, "rms score error {rms}");
    }
}
