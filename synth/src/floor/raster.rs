//! Rasterisation of a floor window: matrix texture at pixel centres, wear marks and granules
//! area-averaged over a 4×4 subsample grid per pixel, labels exact at pixel centres.
//!
//! Granules are composited front to back (highest id on top): each subsample takes the colour
//! of the highest-id granule that covers it, so reflectance, class and id agree. Work per
//! granule is proportional to its bounding box, never to the window or the number of granules.

use rayon::prelude::*;

use super::grain::Grain;
use super::matrix::{MatrixRun, NoiseRow};
use super::model::{Feature, Model};
use super::noise_row::apply_noise_row_best;
use super::shape::{self, MAX_VERTICES};
use super::wear::Mark;
use super::{FloorClass, FloorRaster, FloorWindow};

/// Subsamples per pixel along each axis (4 × 4 = 16 bits of a `u16` coverage mask).
const SUB: usize = 4;
/// Subsample offsets from the pixel centre, in pixels.
const SUB_OFFSETS: [f64; SUB] = [-0.375, -0.125, 0.125, 0.375];
/// Quantum of the sub-pixel residual of a window origin, metres: windows whose origins differ
/// by whole pixels get bitwise-identical pixel centres.
const ORIGIN_RESIDUAL_QUANTUM_M: f64 = 1e-10;

/// Pixel-centre coordinates along one axis, on the global lattice `(k + 0.5) · m_per_px` shifted
/// by the origin's (quantised) sub-pixel residual.
pub(super) fn pixel_centres(origin_m: f64, count: usize, m_per_px: f64) -> Vec<f64> {
    let k = (origin_m / m_per_px).round();
    let residual = origin_m - k * m_per_px;
    let residual = (residual / ORIGIN_RESIDUAL_QUANTUM_M).round() * ORIGIN_RESIDUAL_QUANTUM_M;
    (0..count).map(|i| residual + (k + i as f64 + 0.5) * m_per_px).collect()
}

/// Subsample coordinates along one axis (`SUB` per pixel, increasing).
fn subsample_positions(centres: &[f64], m_per_px: f64) -> Vec<f64> {
    let mut out = Vec::with_capacity(centres.len() * SUB);
    for &c in centres {
        for off in SUB_OFFSETS {
            out.push(c + off * m_per_px);
        }
    }
    out
}

/// Matrix features and noise lattice values precomputed over a window.
struct MatrixCache<'a> {
    model: &'a Model,
    cx0: i64,
    cy0: i64,
    cw: usize,
    ch: usize,
    features: Vec<Feature>,
    kx0: i64,
    ky0: i64,
    kw: usize,
    kh: usize,
    noise: Vec<f32>,
}

impl<'a> MatrixCache<'a> {
    fn new(model: &'a Model, xs: &[f64], ys: &[f64]) -> Self {
        let (first, last) = ([xs[0], ys[0]], [xs[xs.len() - 1], ys[ys.len() - 1]]);
        let span = |lo: i64, hi: i64| (hi.saturating_sub(lo).saturating_add(1)).max(0) as usize;
        let (c_lo, c_hi) = (model.matrix_cell(first), model.matrix_cell(last));
        let (cx0, cy0) = (c_lo.0.saturating_sub(1), c_lo.1.saturating_sub(1));
        let (cw, ch) = (span(cx0, c_hi.0.saturating_add(1)), span(cy0, c_hi.1.saturating_add(1)));
        let (k_lo, k_hi) = (model.noise_cell(first), model.noise_cell(last));
        let (kx0, ky0) = k_lo;
        let (kw, kh) = (span(kx0, k_hi.0.saturating_add(1)), span(ky0, k_hi.1.saturating_add(1)));
        let mut features = Vec::with_capacity(cw * ch);
        for j in 0..ch {
            for i in 0..cw {
                features.push(model.feature(cx0 + i as i64, cy0 + j as i64));
            }
        }
        let mut noise = Vec::with_capacity(kw * kh);
        for j in 0..kh {
            for i in 0..kw {
                noise.push(model.noise_value(kx0 + i as i64, ky0 + j as i64));
            }
        }
        Self { model, cx0, cy0, cw, ch, features, kx0, ky0, kw, kh, noise }
    }

    #[inline]
    fn feature(&self, cx: i64, cy: i64) -> Feature {
        let i = cx.wrapping_sub(self.cx0);
        let j = cy.wrapping_sub(self.cy0);
        if i >= 0 && j >= 0 && (i as usize) < self.cw && (j as usize) < self.ch {
            self.features[j as usize * self.cw + i as usize]
        } else {
            self.model.feature(cx, cy)
        }
    }

    #[inline]
    fn noise(&self, kx: i64, ky: i64) -> f32 {
        let i = kx.wrapping_sub(self.kx0);
        let j = ky.wrapping_sub(self.ky0);
        if i >= 0 && j >= 0 && (i as usize) < self.kw && (j as usize) < self.kh {
            self.noise[j as usize * self.kw + i as usize]
        } else {
            self.model.noise_value(kx, ky)
        }
    }
}

/// Range of indices `[lo, hi)` of the sorted `v` with values in `[a, b)`.
#[inline]
fn index_range(v: &[f64], a: f64, b: f64) -> (usize, usize) {
    (v.partition_point(|&x| x < a), v.partition_point(|&x| x < b))
}

/// Pixel range `[lo, hi)` (clamped to `count`) whose centres or subsamples may lie in `[a, b]`.
#[inline]
fn pixel_span(centres: &[f64], subs: &[f64], a: f64, b: f64) -> (usize, usize) {
    let lo = (subs.partition_point(|&x| x < a) / SUB).min(centres.partition_point(|&x| x < a));
    let hi = subs.partition_point(|&x| x <= b).div_ceil(SUB).max(centres.partition_point(|&x| x <= b));
    (lo, hi.min(centres.len()))
}

/// Draws a window of the floor.
pub(super) fn render(model: &Model, window: &FloorWindow) -> FloorRaster {
    let (w, h) = (window.width_px, window.height_px);
    let n = w.saturating_mul(h);
    let m = window.m_per_px;
    let base = model.recipe.matrix_reflectance;
    if n == 0
        || !(m.is_finite() && m > 0.0)
        || !(window.origin_m[0].is_finite() && window.origin_m[1].is_finite())
    {
        return FloorRaster {
            window: *window,
            reflectance: vec![base; n],
            class: vec![0; n],
            granule_id: vec![0; n],
        };
    }
    let xs = pixel_centres(window.origin_m[0], w, m);
    let ys = pixel_centres(window.origin_m[1], h, m);
    if n < PARALLEL_MIN_PIXELS || h < 2 * BAND_ROWS {
        let (reflectance, class, granule_id) = render_rows(model, m, &xs, &ys);
        return FloorRaster { window: *window, reflectance, class, granule_id };
    }
    // Large windows: independent bands of rows in parallel. Each pixel depends only on its own
    // centre and subsamples, so the bytes do not depend on the banding or the thread count.
    let bands: Vec<_> = ys.par_chunks(BAND_ROWS).map(|band| render_rows(model, m, &xs, band)).collect();
    let mut reflectance = Vec::with_capacity(n);
    let mut class = Vec::with_capacity(n);
    let mut granule_id = Vec::with_capacity(n);
    for (r, c, g) in bands {
        reflectance.extend_from_slice(&r);
        class.extend_from_slice(&c);
        granule_id.extend_from_slice(&g);
    }
    FloorRaster { window: *window, reflectance, class, granule_id }
}

/// Pixels from which [`render`] splits a window into parallel bands.
const PARALLEL_MIN_PIXELS: usize = 1 << 19;
/// Rows per parallel band.
const BAND_ROWS: usize = 64;

/// Reflectance, class and granule id of the pixels with centres `xs × ys`, row-major.
fn render_rows(model: &Model, m: f64, xs: &[f64], ys: &[f64]) -> (Vec<[f32; 3]>, Vec<u8>, Vec<u64>) {
    let (w, h) = (xs.len(), ys.len());
    let n = w * h;
    let base = model.recipe.matrix_reflectance;
    let xsub = subsample_positions(xs, m);
    let ysub = subsample_positions(ys, m);
    let min = [xsub[0], ysub[0]];
    let max = [xsub[xsub.len() - 1], ysub[ysub.len() - 1]];

    // 1. Matrix texture at pixel centres.
    let mut matrix = vec![base; n];
    if !model.matrix_is_uniform() {
        let cache = MatrixCache::new(model, xs, ys);
        // The Worley neighbourhood changes every few tens of pixels: each run of pixels that
        // shares it goes through the batched loop; then the fine noise over the whole row.
        let mut t = vec![0.0_f32; w];
        let (mut lo, mut hi) = (Vec::new(), Vec::new());
        let mut row_run = None;
        for (j, row) in matrix.chunks_exact_mut(w).enumerate() {
            let y = ys[j];
            let mut i = 0;
            while i < w {
                let c = model.matrix_cell([xs[i], y]);
                // The run's end: the first texel of another cell (a row shares its cell row, and
                // the cell column grows with x).
                let e = i + 1 + xs[i + 1..].partition_point(|&x| model.matrix_cell([x, y]).0 == c.0);
                let run = MatrixRun::new(model, y, model.features_around(c, |a, b| cache.feature(a, b)));
                super::matrix::worley_run_best(&run, &xs[i..e], &mut t[i..e]);
                row_run = Some(run);
                i = e;
            }
            if let Some(run) = row_run.as_ref() {
                let (k_first, ky) = model.noise_cell([xs[0], y]);
                let k_last = model.noise_cell([xs[w - 1], y]).0;
                lo.clear();
                hi.clear();
                for k in k_first..=k_last.saturating_add(1) {
                    lo.push(cache.noise(k, ky));
                    hi.push(cache.noise(k, ky.wrapping_add(1)));
                }
                let noise_row = NoiseRow { k0: k_first, lo: &lo, hi: &hi };
                apply_noise_row_best(run, &noise_row, xs, &mut t);
            }
            for (px, &t) in row.iter_mut().zip(&t) {
                *px = [base[0] * t, base[1] * t, base[2] * t];
            }
        }
    }

    // 2. Wear marks on the matrix, area-averaged.
    if let Some(wear) = model.wear.as_ref().filter(|w| w.has_marks()) {
        for mark in wear.marks_in(min, max) {
            let (lo, hi) = mark.bounds();
            let (j0, j1) = pixel_span(ys, &ysub, lo[1], hi[1]);
            for j in j0..j1 {
                let (i0, i1) = mark_columns(&mark, xs, &xsub, ysub[j * SUB], ysub[j * SUB + SUB - 1]);
                for i in i0..i1 {
                    let mut count = 0u32;
                    for sy in 0..SUB {
                        for sx in 0..SUB {
                            if mark.covers([xsub[i * SUB + sx], ysub[j * SUB + sy]]) {
                                count += 1;
                            }
                        }
                    }
                    if count > 0 {
                        let p = j * w + i;
                        matrix[p] = wear.composite(&mark, matrix[p], count as f32 / (SUB * SUB) as f32);
                    }
                }
            }
        }
    }

    // 3. Granules, front to back.
    let mut covered = vec![0u16; n];
    let mut sum = vec![[0.0f32; 3]; n];
    let mut class = vec![0u8; n];
    let mut granule_id = vec![0u64; n];
    let mut grains = model.grains_near(min, max);
    grains.reverse();
    let mut row_masks: Vec<u16> = Vec::new();
    let mut xcross = [0.0f64; MAX_VERTICES];
    for g in &grains {
        let (i0, i1) = pixel_span(xs, &xsub, g.min[0], g.max[0]);
        let (j0, j1) = pixel_span(ys, &ysub, g.min[1], g.max[1]);
        if i0 >= i1 || j0 >= j1 {
            continue;
        }
        row_masks.clear();
        row_masks.resize(i1 - i0, 0);
        let verts = g.vertices();
        for j in j0..j1 {
            row_masks.iter_mut().for_each(|v| *v = 0);
            let mut any = false;
            for sy in 0..SUB {
                let nc = shape::crossings(verts, ysub[j * SUB + sy], &mut xcross);
                let mut k = 0;
                while k + 1 < nc {
                    let (a, b) = index_range(&xsub[i0 * SUB..i1 * SUB], xcross[k], xcross[k + 1]);
                    if a < b {
                        fill_span(&mut row_masks, a, b, sy);
                        any = true;
                    }
                    k += 2;
                }
            }
            // Label at the pixel centres (the same predicate as `shape::contains`).
            let nc = shape::crossings(verts, ys[j], &mut xcross);
            let mut k = 0;
            while k + 1 < nc {
                let (a, b) = index_range(&xs[i0..i1], xcross[k], xcross[k + 1]);
                for i in a..b {
                    let p = j * w + i0 + i;
                    if granule_id[p] == 0 {
                        granule_id[p] = g.id;
                        class[p] = g.class as u8;
                    }
                }
                k += 2;
            }
            if !any {
                continue;
            }
            for (di, &mask) in row_masks.iter().enumerate() {
                if mask == 0 {
                    continue;
                }
                let p = j * w + i0 + di;
                let fresh = mask & !covered[p];
                if fresh != 0 {
                    let c = fresh.count_ones() as f32;
                    let s = &mut sum[p];
                    s[0] += g.reflectance[0] * c;
                    s[1] += g.reflectance[1] * c;
                    s[2] += g.reflectance[2] * c;
                    covered[p] |= mask;
                }
            }
        }
    }

    // 4. Resolve: granule subsamples plus the matrix under the rest.
    let inv = 1.0 / (SUB * SUB) as f32;
    let reflectance = (0..n)
        .map(|p| {
            let rest = (SUB * SUB) as f32 - covered[p].count_ones() as f32;
            let (s, mx) = (sum[p], matrix[p]);
            [(s[0] + mx[0] * rest) * inv, (s[1] + mx[1] * rest) * inv, (s[2] + mx[2] * rest) * inv]
        })
        .collect();
    (reflectance, class, granule_id)
}

/// Sets the coverage bits of subsample row `sy` for subsample columns `[a, b)` of a row.
#[inline]
fn fill_span(masks: &mut [u16], a: usize, b: usize, sy: usize) {
    let row_bits = ((1u16 << SUB) - 1) << (sy * SUB);
    let (pa, pb) = (a / SUB, (b - 1) / SUB);
    // Bits of columns [lo, hi) within one pixel (hi ≤ SUB).
    let bits = |lo: usize, hi: usize| (((1u16 << hi) - 1) & !((1u16 << lo) - 1)) << (sy * SUB);
    if pa == pb {
        masks[pa] |= bits(a % SUB, (b - 1) % SUB + 1);
        return;
    }
    masks[pa] |= bits(a % SUB, SUB);
    for m in &mut masks[pa + 1..pb] {
        *m |= row_bits;
    }
    masks[pb] |= bits(0, (b - 1) % SUB + 1);
}

/// Pixel columns of one row (subsample rows `y_lo..=y_hi`) that a mark may cover.
fn mark_columns(mark: &Mark, xs: &[f64], xsub: &[f64], y_lo: f64, y_hi: f64) -> (usize, usize) {
    match *mark {
        Mark::Dust { c, r } => pixel_span(xs, xsub, c[0] - r, c[0] + r),
        Mark::Scratch { a, b, hw } => {
            let (ylo, yhi) = (y_lo - hw, y_hi + hw);
            let dy = b[1] - a[1];
            let (t0, t1) = if dy.abs() < 1e-15 {
                if a[1] < ylo || a[1] > yhi {
                    return (0, 0);
                }
                (0.0, 1.0)
            } else {
                let ta = (ylo - a[1]) / dy;
                let tb = (yhi - a[1]) / dy;
                (ta.min(tb).max(0.0), ta.max(tb).min(1.0))
            };
            if t0 > t1 {
                return (0, 0);
            }
            let x0 = a[0] + t0 * (b[0] - a[0]);
            let x1 = a[0] + t1 * (b[0] - a[0]);
            pixel_span(xs, xsub, x0.min(x1) - hw, x0.max(x1) + hw)
        }
    }
}

/// The exact point query.
pub(super) fn sample(model: &Model, p: [f64; 2]) -> (FloorClass, u64, [f32; 3]) {
    let grains: Vec<Grain> = model.grains_near(p, p);
    for g in grains.iter().rev() {
        if shape::contains(g.vertices(), p) {
            return (g.class, g.id, g.reflectance);
        }
    }
    (FloorClass::Black, 0, model.matrix_at(p))
}
