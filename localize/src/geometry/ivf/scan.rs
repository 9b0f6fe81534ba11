//! The search of an [`IvfIndex`], a batch of queries at a time.
//!
//! Each query of a batch probes its `nprobe` nearest lists. With f32 rows or i8 codes the
//! batch is then scanned list by list: each probed list's tiles are read once for every query
//! of the batch that probes it, so a tile is scored against those queries while it is in L1.
//! A frame's keypoints come from one patch of floor, so their probe sets overlap (on a 36 m²
//! SEG-SIM-3 map a frame's 40 queries probe each of their lists 1.8 times on average,
//! `docs/bench/knn-batch/probe_overlap.py`): the scan
//! reads the lists' memory about that much less often than query by query.
//!
//! The results equal a scan query by query, bit for bit. Each query keeps the best entries
//! under a total order (higher score, then lower index) whatever the order of its pushes, and
//! a tile is skipped only when none of its rows can enter, so the list order does not show.
//! Tested against batches of one query in `tests.rs`.
//!
//! IVF-PQ4 keeps the query-by-query scan: its lookup tables are built per query.

use super::{IVF_TILE, IvfIndex, PAD, centroid_scores};
use crate::geometry::knn::{Neighbor, TopK, max_score, normalize};
use crate::geometry::pq4::{Lut, Pq4, block_sums_best, pq4_rerank_candidates};
use crate::geometry::sq8::{Candidates, Sq8, rerank_candidates};

impl IvfIndex {
    /// The `k` nearest rows of each query of `batch` (raw, `nq × dim`), scanning `nprobe` lists
    /// a query; `candidates` as in [`IvfIndex::search_candidates`].
    pub(super) fn search_batch(
        &self,
        batch: &[f32],
        k: usize,
        nprobe: usize,
        candidates: Option<usize>,
    ) -> Vec<Vec<Neighbor>> {
        let dim = self.dim;
        let mut qs = batch.to_vec();
        qs.chunks_exact_mut(dim).for_each(normalize);
        let mut scores = Vec::with_capacity(self.centroid_tiles.len() / dim);
        let mut order: Vec<u32> = Vec::with_capacity(self.nlist);
        let mut keys: Vec<u64> = Vec::with_capacity(self.nlist);
        if let (Some(sq8), Some(pq4)) = (&self.sq8, &self.pq4) {
            let r = candidates.unwrap_or_else(|| pq4_rerank_candidates(k)).min(self.len);
            let mut lut = Lut::default();
            return qs
                .chunks_exact(dim)
                .map(|q| {
                    self.probe(q, nprobe, &mut scores, &mut keys, &mut order);
                    self.scan_pq4(pq4, sq8, q, k, r, &order, &scores, &mut lut)
                })
                .collect();
        }
        // Every (list, query) probe, grouped by list (queries ascending within a list).
        let mut probes: Vec<(u32, u32)> = Vec::with_capacity(qs.len() / dim * nprobe);
        for (qi, q) in (0u32..).zip(qs.chunks_exact(dim)) {
            self.probe(q, nprobe, &mut scores, &mut keys, &mut order);
            probes.extend(order.iter().map(|&l| (l, qi)));
        }
        probes.sort_unstable();
        match &self.sq8 {
            Some(sq8) => {
                let r = candidates.unwrap_or_else(|| rerank_candidates(k)).min(self.len);
                self.scan_i8_batch(sq8, &qs, k, r, &probes)
            }
            None => self.scan_f32_batch(&qs, k, &probes),
        }
    }

    /// The `nprobe` best lists of a normalised query, into `order`, best first (by higher
    /// score, then lower list; `keys` is scratch).
    fn probe(
        &self,
        q: &[f32],
        nprobe: usize,
        scores: &mut Vec<f32>,
        keys: &mut Vec<u64>,
        order: &mut Vec<u32>,
    ) {
        centroid_scores(&self.centroid_tiles, self.dim, q, scores);
        // One u64 a list whose ascending order is (higher score, lower list), so that the
        // selection compares plain integers: the score's bits mapped to an unsigned key in
        // `f32::total_cmp`'s order, inverted, above the list.
        keys.clear();
        keys.extend(scores[..self.nlist].iter().zip(0u32..).map(|(&s, l)| {
            let bits = s.to_bits();
            let ordered = if bits >> 31 == 1 { !bits } else { bits | 1 << 31 };
            u64::from(!ordered) << 32 | u64::from(l)
        }));
        if nprobe < self.nlist {
            keys.select_nth_unstable(nprobe - 1);
            keys.truncate(nprobe);
        }
        // Nearest lists first, for the PQ4 scan, which goes query by query: the best
        // candidates come early, so its floor rises soon and fewer rows are pushed. The batched
        // scans regroup the probes by list. (The results do not depend on the order: the
        // candidates and neighbours kept are the best under a total order.)
        keys.sort_unstable();
        order.clear();
        order.extend(keys.iter().map(|&k| k as u32));
    }

    /// Scans the probed lists' f32 rows exactly, list by list for every query that probes
    /// each (`probes`: (list, query) pairs sorted by list).
    fn scan_f32_batch(&self, qs: &[f32], k: usize, probes: &[(u32, u32)]) -> Vec<Vec<Neighbor>> {
        let dim = self.dim;
        let mut tops: Vec<TopK> = (0..qs.len() / dim).map(|_| TopK::new(k)).collect();
        let mut tile_score = [0.0f32; IVF_TILE];
        let ids: &[u32] = &self.ids;
        for group in probes.chunk_by(|a, b| a.0 == b.0) {
            let l = group[0].0 as usize;
            for t0 in (self.list_starts[l]..self.list_starts[l + 1]).step_by(IVF_TILE) {
                let tile = &self.tiles[t0 * dim..(t0 + IVF_TILE) * dim];
                for &(_, qi) in group {
                    let qi = qi as usize;
                    let top = &mut tops[qi];
                    crate::geometry::knn::tile_scores_best(
                        tile,
                        &qs[qi * dim..(qi + 1) * dim],
                        &mut tile_score,
                    );
                    // Padding rows can only raise the maximum, so the skip never drops a neighbour.
                    if max_score(&tile_score) < top.floor() {
                        continue;
                    }
                    for (&id, &s) in ids[t0..t0 + IVF_TILE].iter().zip(&tile_score) {
                        if id != PAD {
                            top.push(id, s);
                        }
                    }
                }
            }
        }
        tops.into_iter().map(TopK::into_neighbors).collect()
    }

    /// Scans the probed lists' i8 codes for `r` candidates a query (by slot), list by list for
    /// every query that probes each (`probes` as in [`Self::scan_f32_batch`]), then re-ranks
    /// each query's exactly (or by their decoded codes, without f32 rows).
    fn scan_i8_batch(
        &self,
        sq8: &Sq8,
        qs: &[f32],
        k: usize,
        r: usize,
        probes: &[(u32, u32)],
    ) -> Vec<Vec<Neighbor>> {
        let dim = self.dim;
        let weights: Vec<Vec<i16>> = qs
            .chunks_exact(dim)
            .map(|q| {
                let mut w = Vec::new();
                sq8.weights(q, &mut w);
                w
            })
            .collect();
        let mut found: Vec<Candidates> = (0..qs.len() / dim).map(|_| Candidates::new(r.max(k))).collect();
        let mut tile_score = [0i32; IVF_TILE];
        let ids: &[u32] = &self.ids;
        let codes: &[i8] = &sq8.tiles;
        for group in probes.chunk_by(|a, b| a.0 == b.0) {
            let l = group[0].0 as usize;
            for t0 in (self.list_starts[l]..self.list_starts[l + 1]).step_by(IVF_TILE) {
                let tile = Sq8::tile::<IVF_TILE>(codes, sq8.padded, t0);
                for &(_, qi) in group {
                    let candidates = &mut found[qi as usize];
                    crate::geometry::sq8::tile_scores_i8_best(tile, &weights[qi as usize], &mut tile_score);
                    // Scores are integers; as f32 they keep their order (ties stay ties or merge,
                    // and merged ties go to the lower index, deterministically).
                    let best = tile_score.iter().copied().max().unwrap_or(i32::MIN) as f32;
                    if best < candidates.floor() {
                        continue;
                    }
                    for (slot, (&id, &s)) in (t0 as u32..).zip(ids[t0..t0 + IVF_TILE].iter().zip(&tile_score))
                    {
                        if id != PAD {
                            candidates.push(slot, s as f32);
                        }
                    }
                }
            }
        }
        found
            .into_iter()
            .zip(qs.chunks_exact(dim))
            .map(|(candidates, q)| sq8.rerank::<IVF_TILE>(q, candidates, ids, k))
            .collect()
    }

    /// Scans the probed lists' 4-bit codes for `r` candidates (by slot), then re-ranks them
    /// exactly (or by their i8 codes, without f32 rows). `scores` are the query's centroid
    /// scores.
    #[allow(clippy::too_many_arguments)]
    fn scan_pq4(
        &self,
        pq4: &Pq4,
        sq8: &Sq8,
        q: &[f32],
        k: usize,
        r: usize,
        order: &[u32],
        scores: &[f32],
        lut: &mut Lut,
    ) -> Vec<Neighbor> {
        pq4.lut(q, lut);
        let mut candidates = Candidates::new(r.max(k));
        let mut sums = [0u16; IVF_TILE];
        let ids: &[u32] = &self.ids;
        for &l in order {
            let base = scores[l as usize] + lut.bias;
            let (start, end) = (self.list_starts[l as usize], self.list_starts[l as usize + 1]);
            for t0 in (start..end).step_by(IVF_TILE) {
                // The sums that can reach the floor, one below for rounding: `push` decides on
                // the score itself.
                let floor = candidates.floor();
                // A margin of a few ulps of the scores' size keeps a row whose computed score
                // equals the floor whatever the rounding of `floor − base` (the skip must not
                // depend on when the floor rose, i.e. on the scan order).
                let least = if floor == f32::NEG_INFINITY {
                    0
                } else {
                    let tol = 8.0 * f32::EPSILON * (floor.abs() + base.abs() + lut.delta * 65535.0);
                    (((floor - base - tol) / lut.delta).ceil().clamp(1.0, 65536.0) - 1.0) as u16
                };
                let mut pass = block_sums_best(pq4.block(t0 / IVF_TILE), &lut.bytes, least, &mut sums);
                while pass != 0 {
                    let i = pass.trailing_zeros() as usize;
                    pass &= pass - 1;
                    let id = ids[t0 + i];
                    if id != PAD {
                        candidates.push((t0 + i) as u32, base + lut.delta * f32::from(sums[i]));
                    }
                }
            }
        }
        sq8.rerank::<1>(q, candidates, ids, k)
    }
}
