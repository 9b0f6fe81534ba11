//! Scalar-quantised rows for [`IvfIndex`](super::IvfIndex) (`codes = "i8"`): every component
//! of a normalised row stored as one signed byte, a quarter of the f32 rows' memory traffic,
//! with the candidates re-ranked by their exact scores.
//!
//! Dimension `d` has the scale `s_d = 127 / max |x_d|` over the rows, and a row's code is
//! `round(x_d · s_d)`. A query `q` scores a code `c` approximately as `Σ_d w_d · c_d` with
//! the integer weights `w_d = round((q_d / s_d) · u)`, `u` chosen per query so that the
//! largest `|w_d|` is the largest that cannot overflow the i32 sum (at most 32767). The sum is
//! exact integer arithmetic, so every copy of the kernel gives the same scores; codes are
//! stored in pairs of dimensions (row-major within a pair), so that the AVX2 copy multiplies
//! and adds two dimensions of eight rows with one `vpmaddwd`. The
//! scan keeps the [`rerank_candidates`]`(k)` best approximate scores (4k, at least 64); those candidates are then
//! scored exactly against the normalised f32 rows, with the same sequential sum as the exact
//! index, and the best `k` of them are returned by (exact score, lower index). So whenever the
//! true k nearest are among the candidates, the result equals exact search bit for bit.

use serde::{Deserialize, Serialize};

use super::knn::TopK;
use crate::mapped::Slab;

/// Candidates re-ranked per neighbour asked for.
pub const RERANK_PER_K: usize = 4;
/// Candidates re-ranked at least (a small `k` still gets a pool large enough to hold the true
/// nearest through the quantisation's reordering of near-ties).
pub const RERANK_MIN: usize = 64;

/// The candidates a scan for `k` neighbours keeps: `max(RERANK_PER_K · k, RERANK_MIN)`.
pub fn rerank_candidates(k: usize) -> usize {
    k.saturating_mul(RERANK_PER_K).max(RERANK_MIN)
}

/// How an IVF index stores its rows.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Codes {
    /// f32 rows (IVF-Flat): exact scores in the scan.
    #[default]
    F32,
    /// One byte a component (IVF-SQ8), candidates re-ranked exactly.
    I8,
    /// Four bits a component, scanned by table lookups (IVF-PQ4 fast scan, see
    /// [`super::pq4`]), candidates re-ranked exactly (or by IVF-SQ8 codes in a compact map).
    Pq4,
}

impl Codes {
    /// Whether this is the default, f32 (for serde's `skip_serializing_if`).
    pub fn is_f32(&self) -> bool {
        *self == Codes::F32
    }
}

/// The quantised rows of an IVF index, in its slot order, and the f32 rows by row index.
#[derive(Clone, Debug)]
pub(crate) struct Sq8 {
    /// `1 / s_d` per dimension.
    pub(crate) inv_scale: Vec<f32>,
    /// Bytes of one slot's code: the dimension rounded up to even.
    pub(crate) padded: usize,
    /// Codes by slot, in tiles of `T` slots: for each pair of dimensions `(2p, 2p + 1)`, the
    /// `T` slots' two bytes in slot order (`padded × T` bytes a tile).
    pub(crate) tiles: Slab<i8>,
    /// The normalised rows, row-major by row index (for re-ranking); `None` in a compact map,
    /// which re-ranks by the decoded codes.
    pub(crate) rows: Option<Vec<f32>>,
}

impl Sq8 {
    /// Quantises `rows` (normalised, row-major) into tiles of `T` slots; `ids[slot]` is the
    /// row of each slot, `pad` marks an empty slot (zero codes).
    pub(crate) fn new<const T: usize>(rows: Vec<f32>, dim: usize, ids: &[u32], pad: u32) -> Self {
        let mut max_abs = vec![0.0f32; dim];
        Self::fold_max_abs(&mut max_abs, &rows);
        let scale = Self::scales(&max_abs);
        let padded = Self::padded_dim(dim);
        let mut tiles = vec![0i8; ids.len() * padded];
        for (t, tile) in tiles.chunks_exact_mut(T * padded).enumerate() {
            for (r, &id) in ids[t * T..(t + 1) * T].iter().enumerate() {
                if id != pad {
                    let row = &rows[id as usize * dim..(id as usize + 1) * dim];
                    for (d, (&v, &s)) in row.iter().zip(&scale).enumerate() {
                        tile[code_offset::<T>(d, r)] = Self::code(v, s);
                    }
                }
            }
        }
        Self {
            inv_scale: scale.iter().map(|s| 1.0 / s).collect(),
            padded,
            tiles: tiles.into(),
            rows: Some(rows),
        }
    }

    /// Raises `max_abs` (one value a dimension) to each dimension's largest magnitude over
    /// `rows` (row-major, `max_abs.len()` values a row; NaN ignored).
    pub(crate) fn fold_max_abs(max_abs: &mut [f32], rows: &[f32]) {
        for row in rows.chunks_exact(max_abs.len()) {
            for (m, v) in max_abs.iter_mut().zip(row) {
                if v.abs() > *m {
                    *m = v.abs();
                }
            }
        }
    }

    /// The scale of every dimension from its largest magnitude over the rows: 127 / max, or 1
    /// for a dimension that is all zero (or not finite).
    pub(crate) fn scales(max_abs: &[f32]) -> Vec<f32> {
        max_abs.iter().map(|&m| if m > 0.0 && m.is_finite() { 127.0 / m } else { 1.0 }).collect()
    }

    /// The code of value `v` of a dimension with scale `s`.
    #[inline]
    pub(crate) fn code(v: f32, s: f32) -> i8 {
        (v * s).round().clamp(-127.0, 127.0) as i8
    }

    /// Bytes of one slot's code (the dimension rounded up to even).
    pub(crate) fn padded_dim(dim: usize) -> usize {
        dim.next_multiple_of(2)
    }

    /// The codes of the `T` slots from `slot` on (a tile start).
    #[inline]
    pub(crate) fn tile<const T: usize>(tiles: &[i8], padded: usize, slot: usize) -> &[i8] {
        &tiles[slot * padded..(slot + T) * padded]
    }

    /// The integer weights of a normalised query (`padded` of them, the pad 0).
    pub(crate) fn weights(&self, q: &[f32], out: &mut Vec<i16>) {
        let w = || q.iter().zip(&self.inv_scale).map(|(a, b)| a * b);
        let max = w().fold(0.0f32, |m, v| if v.abs() > m { v.abs() } else { m });
        // |Σ w_d c_d| ≤ padded · 127 · max|w| must stay below 2^31.
        let limit = (i32::MAX as usize / (127 * self.padded.max(1))).min(i16::MAX as usize) as f32;
        let u = if max > 0.0 && max.is_finite() { limit / max } else { 0.0 };
        out.clear();
        out.extend(w().map(|v| (v * u).round().clamp(-limit, limit) as i16));
        out.resize(self.padded, 0);
    }

    /// The best `k` of the candidates (by slot; `ids[slot]` is the row) by exact score against
    /// the f32 rows (sequential sum over the dimensions, as the exact index), or without rows
    /// by the score of the decoded code, as (row index, cosine distance). The candidates are
    /// scored eight at a time, each still by its own sequential sum, so that their memory
    /// reads and sums overlap; the neighbours kept do not depend on the order.
    pub(crate) fn rerank<const T: usize>(
        &self,
        q: &[f32],
        candidates: Candidates,
        ids: &[u32],
        k: usize,
    ) -> Vec<super::Neighbor> {
        const GROUP: usize = 8;
        let dim = q.len();
        let mut top = TopK::new(k);
        let tiles: &[i8] = &self.tiles;
        let slots: Vec<u32> = candidates.into_set().map(|(slot, _)| slot).collect();
        // Where each candidate's values start: (row, or tile base) and the lane in the tile.
        let place = |slot: u32| -> (usize, usize) {
            match &self.rows {
                Some(_) => (ids[slot as usize] as usize * dim, 0),
                None => (slot as usize / T * T * self.padded, slot as usize % T),
            }
        };
        let touch = |slot: u32| {
            let (at, lane) = place(slot);
            match &self.rows {
                Some(rows) => {
                    crate::simd::prefetch(&rows[at..]);
                    crate::simd::prefetch(&rows[at + dim - 1..]);
                }
                None => crate::simd::prefetch(&tiles[at + code_offset::<T>(0, lane)..]),
            }
        };
        slots.iter().take(GROUP).for_each(|&s| touch(s));
        for (g, group) in slots.chunks(GROUP).enumerate() {
            // The next group's values are fetched while this one is scored.
            slots.iter().skip((g + 1) * GROUP).take(GROUP).for_each(|&s| touch(s));
            // A short last group repeats its last candidate (scored, then not pushed).
            let mut at = [0usize; GROUP];
            let mut lane = [0usize; GROUP];
            for j in 0..GROUP {
                (at[j], lane[j]) = place(group[j.min(group.len() - 1)]);
            }
            let mut s = [0.0f32; GROUP];
            match &self.rows {
                Some(rows) => {
                    for (d, qd) in q.iter().enumerate() {
                        for j in 0..GROUP {
                            s[j] += rows[at[j] + d] * qd;
                        }
                    }
                }
                None => {
                    // The decoded row, normalised as the rows it stands for were: its length
                    // differs from 1 by the quantisation, row to row.
                    let mut norm2 = [0.0f32; GROUP];
                    for (d, (qd, inv)) in q.iter().zip(&self.inv_scale).enumerate() {
                        for j in 0..GROUP {
                            let x = f32::from(tiles[at[j] + code_offset::<T>(d, lane[j])]) * inv;
                            s[j] += x * qd;
                            norm2[j] += x * x;
                        }
                    }
                    for (sj, n2) in s.iter_mut().zip(norm2) {
                        if n2 > 0.0 {
                            *sj /= n2.sqrt();
                        }
                    }
                }
            }
            for (&slot, &sj) in group.iter().zip(&s) {
                top.push(ids[slot as usize], sj);
            }
        }
        top.into_neighbors()
    }
}

/// Where dimension `d` of slot `r` of a tile of `T` slots lies in the tile (pairs of
/// dimensions, row-major within a pair; see [`Sq8`]).
#[inline(always)]
pub(crate) fn code_offset<const T: usize>(d: usize, r: usize) -> usize {
    (d / 2) * 2 * T + 2 * r + d % 2
}

/// The best `r` (index, score) pairs by (higher score, lower index), NaN ignored, kept in an
/// unsorted buffer that is cut back to the best `r` whenever it holds `4r`: amortised O(1) a
/// push, where a sorted list of `r` pays O(r). The set kept does not depend on when the cuts
/// happen, since the order is total.
pub(crate) struct Candidates {
    r: usize,
    buf: Vec<(u32, f32)>,
    /// A score below this cannot be among the best `r` (−∞ until the first cut).
    floor: f32,
}

impl Candidates {
    pub(crate) fn new(r: usize) -> Self {
        Self { r, buf: Vec::with_capacity(r.max(1).saturating_mul(4)), floor: f32::NEG_INFINITY }
    }

    /// Scores below this cannot enter.
    #[inline]
    pub(crate) fn floor(&self) -> f32 {
        self.floor
    }

    #[inline]
    pub(crate) fn push(&mut self, index: u32, score: f32) {
        // NaN fails the comparison and is dropped.
        if self.r == 0 || score.is_nan() || score < self.floor {
            return;
        }
        self.buf.push((index, score));
        if self.buf.len() >= 4 * self.r {
            self.cut();
        }
    }

    fn cut(&mut self) {
        let order = |a: &(u32, f32), b: &(u32, f32)| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0));
        if self.buf.len() > self.r {
            self.buf.select_nth_unstable_by(self.r - 1, order);
            self.buf.truncate(self.r);
            self.floor = self.buf.iter().map(|c| c.1).fold(f32::INFINITY, f32::min);
        }
    }

    /// The best `r`, best first.
    #[cfg(test)]
    pub(crate) fn into_best(mut self) -> impl Iterator<Item = (u32, f32)> {
        self.cut();
        self.buf.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        self.buf.into_iter()
    }

    /// The best `r`, in no particular order (for a re-ranking whose result does not depend on
    /// it).
    pub(crate) fn into_set(mut self) -> impl Iterator<Item = (u32, f32)> {
        self.cut();
        self.buf.into_iter()
    }
}

/// The integer scores of one query's weights `w` (even length) against the `T` codes of a
/// tile (pairs of dimensions, see [`Sq8`]): exact i32 sums, so the order does not matter.
#[inline(always)]
pub(crate) fn tile_scores_i8<const T: usize>(tile: &[i8], w: &[i16], scores: &mut [i32; T]) {
    scores.fill(0);
    for (pair, wp) in tile.chunks_exact(2 * T).zip(w.chunks_exact(2)) {
        let (w0, w1) = (i32::from(wp[0]), i32::from(wp[1]));
        for (s, c) in scores.iter_mut().zip(pair.chunks_exact(2)) {
            *s += i32::from(c[0]) * w0 + i32::from(c[1]) * w1;
        }
    }
}

/// [`tile_scores_i8`] for tiles of 32 codes: on AVX2 with `vpmaddwd` where the CPU has it
/// ([`crate::simd::tile_scores_i8_avx2`]), else the plain loop. Both are exact integer sums, so
/// they give the same scores.
pub(crate) fn tile_scores_i8_best(tile: &[i8], w: &[i16], scores: &mut [i32; 32]) {
    if !crate::simd::tile_scores_i8_avx2(tile, w, scores) {
        tile_scores_i8::<32>(tile, w, scores);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_avx2_i8_kernel_gives_the_plain_sums() {
        let values = crate::model::native::kernels::tests::values;
        let codes: Vec<i8> = values(32 * 30, 13).iter().map(|v| (v * 127.0) as i8).collect();
        let w: Vec<i16> = values(30, 14).iter().map(|v| (v * 32767.0) as i16).collect();
        let (mut base, mut best) = ([0i32; 32], [0i32; 32]);
        tile_scores_i8(&codes, &w, &mut base);
        tile_scores_i8_best(&codes, &w, &mut best);
        assert_eq!(base, best, "i8 tile scores on {}", crate::simd::isa());
        // Against a plain sum over the pair layout.
        for (r, &got) in base.iter().enumerate() {
            let want: i32 =
                (0..30).map(|d| i32::from(codes[(d / 2) * 64 + 2 * r + d % 2]) * i32::from(w[d])).sum();
            assert_eq!(got, want, "row {r}");
        }
    }

    #[test]
    fn candidates_keep_the_best_by_score_then_index_whatever_the_cuts() {
        let scores: Vec<f32> = (0..1000u32).map(|i| ((i * 7919) % 101) as f32 / 10.0).collect();
        for r in [1, 5, 20, 80, 2000] {
            let mut c = Candidates::new(r);
            for (i, &s) in scores.iter().enumerate() {
                c.push(i as u32, s);
            }
            c.push(5000, f32::NAN);
            let got: Vec<_> = c.into_best().collect();
            let mut want: Vec<(u32, f32)> = scores.iter().enumerate().map(|(i, &s)| (i as u32, s)).collect();
            want.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
            want.truncate(r);
            assert_eq!(got, want, "r {r}");
        }
        assert_eq!(Candidates::new(0).into_best().count(), 0);
    }
}
