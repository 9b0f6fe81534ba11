//! The matrix texture along a run of texels of one row: the rasteriser's batched form of
//! [`Model::texture_from`], bit for bit.
//!
//! Within a run every texel shares its Worley neighbourhood, so the nearest and
//! second-nearest feature search and the seam are the same arithmetic for each texel. Here that
//! arithmetic is branch-free (selects instead of the point query's `if`s, the same IEEE
//! operations in the same order), so the compiler vectorises it across texels;
//! [`crate::simd`] runs the loop on an AVX2 copy when the CPU has it. The fine noise, whose
//! cells are ten times smaller, is applied afterwards per noise cell ([`apply_noise`]).

use super::model::{Feature, Model, clamp_at_zero};

/// Everything a run shares: its row, its features, and the recipe's factors.
#[derive(Clone, Copy, Debug)]
pub(crate) struct MatrixRun {
    features: [Feature; 9],
    y: f64,
    /// Smoothstep of the row's fraction in its noise cell.
    pub(super) sy: f32,
    pub(super) inv_noise_m: f64,
    seam_width_m: f64,
    seam_factor: f32,
    pub(super) noise_factor: f32,
}

impl MatrixRun {
    /// The run of row `y` in the Worley neighbourhood `features`.
    pub(super) fn new(model: &Model, y: f64, features: [Feature; 9]) -> Self {
        let r = &model.recipe;
        let inv_noise_m = model.inv_noise_m;
        let gy = y * inv_noise_m;
        let ty = (gy - super::shape::floor_i64(gy) as f64) as f32;
        Self {
            features,
            y,
            sy: ty * ty * (3.0 - 2.0 * ty),
            inv_noise_m,
            seam_width_m: r.matrix_seam_width_m,
            seam_factor: r.matrix_seam_darkening * r.matrix_texture_contrast,
            noise_factor: r.matrix_fine_noise_ratio * r.matrix_texture_contrast,
        }
    }
}

/// The Worley part of the texture factor (grain brightness and seam) of each texel centre
/// `xs[i]` of the run into `out[i]`: the safe loop that [`worley_run_best`]
/// dispatches. [`apply_noise`] completes it.
///
/// Only the features that can be the nearest or the second nearest of some texel of the run
/// are scanned ([`candidates`]), in their order, so the result is the nine features' bit for
/// bit; each count has its own unrolled loop, which the compiler vectorises across texels.
#[inline(always)]
pub(crate) fn worley_run(run: &MatrixRun, xs: &[f64], out: &mut [f32]) {
    let (features, n) = candidates(run, xs);
    macro_rules! scan {
        ($($n:literal)*) => {
            match n {
                $($n => {
                    let f: &[Feature; $n] = features[..$n].try_into().expect("n features");
                    for (&x, o) in xs.iter().zip(out.iter_mut()) {
                        *o = worley(run, f, x);
                    }
                })*
                _ => {
                    for (&x, o) in xs.iter().zip(out.iter_mut()) {
                        *o = worley(run, &run.features, x);
                    }
                }
            }
        };
    }
    scan!(1 2 3 4 5 6 7 8);
}

/// The features of `run` that are the nearest or the second nearest of some point of row
/// `run.y` between the least and the greatest of `xs`, in their order, and how many. A feature
/// is left out when two others are nearer than it to every point of that span by a margin
/// (relative 10⁻⁶ and 10⁻¹² m²) far above the rounding of a squared distance, so it is never
/// among the two nearest of a texel, and the scan of the rest finds the same two (the first
/// nearest and the first second-nearest in the features' order, ties included).
#[inline]
fn candidates(run: &MatrixRun, xs: &[f64]) -> ([Feature; 9], usize) {
    let (lo, hi) = xs.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| (lo.min(x), hi.max(x)));
    // `min` and `max` pass over NaN texels, which is safe: a NaN texel's distances are all NaN,
    // so no feature is ever its nearest, whichever are scanned. No texel, or only NaN ones:
    // scan every feature.
    if lo > hi {
        return (run.features, run.features.len());
    }
    let y = run.y;
    // The least and the greatest squared distance from the span to each feature.
    let bounds = run.features.map(|f| {
        let dy = y - f.p[1];
        let (a, b) = ((lo - f.p[0]).abs(), (hi - f.p[0]).abs());
        let near = if f.p[0] >= lo && f.p[0] <= hi { 0.0 } else { a.min(b) };
        let far = a.max(b);
        (near * near + dy * dy, far * far + dy * dy)
    });
    let mut kept = run.features;
    let mut n = 0;
    for (i, f) in run.features.iter().enumerate() {
        let nearer = bounds
            .iter()
            .enumerate()
            .filter(|&(j, &(_, far))| j != i && far * (1.0 + 1e-6) + 1e-12 < bounds[i].0)
            .count();
        if nearer < 2 {
            kept[n] = *f;
            n += 1;
        }
    }
    (kept, n)
}

/// Multiplies the Worley values `out` of texel centres `xs` (all in the noise cell whose
/// corner values are `noise`) by the fine noise, and clamps at 0: the rest of
/// [`Model::texture_from`]. [`apply_noise_row`] does the same for a whole row at once.
/// Kept as the per-cell reference that the tests compare [`apply_noise_row`] with.
#[cfg(test)]
pub(crate) fn apply_noise(run: &MatrixRun, noise: &[f32; 4], xs: &[f64], out: &mut [f32]) {
    for (&x, value) in xs.iter().zip(out.iter_mut()) {
        let gx = x * run.inv_noise_m;
        let tx = (gx - super::shape::floor_i64(gx) as f64) as f32;
        let sx = tx * tx * (3.0 - 2.0 * tx);
        let n0 = noise[0] + (noise[1] - noise[0]) * sx;
        let n1 = noise[2] + (noise[3] - noise[2]) * sx;
        let n = n0 + (n1 - n0) * run.sy;
        *value *= 1.0 + run.noise_factor * n;
        *value = clamp_at_zero(*value);
    }
}

/// The fine-noise lattice values along one texel row: `lo[i]` and `hi[i]` are the values at
/// lattice column `k0 + i` of the row's noise cell row and of the one above it.
pub(crate) struct NoiseRow<'a> {
    pub k0: i64,
    pub lo: &'a [f32],
    pub hi: &'a [f32],
}

/// [`apply_noise`] over a whole row of texel centres `xs` (increasing), each texel taking the
/// corner values of its own noise cell from `row`: the same operations in the same order, so
/// the same bits, without splitting the row at noise-cell borders (about every seven texels).
/// `row` must hold lattice columns `floor(xs[0] · inv_noise_m)` to one past
/// `floor(xs[last] · inv_noise_m)`.
#[inline(always)]
pub(crate) fn apply_noise_row(run: &MatrixRun, row: &NoiseRow<'_>, xs: &[f64], out: &mut [f32]) {
    for (&x, value) in xs.iter().zip(out.iter_mut()) {
        let gx = x * run.inv_noise_m;
        let k = super::shape::floor_i64(gx);
        let tx = (gx - k as f64) as f32;
        let sx = tx * tx * (3.0 - 2.0 * tx);
        let i = k.wrapping_sub(row.k0) as usize;
        let (n00, n10, n01, n11) = (row.lo[i], row.lo[i + 1], row.hi[i], row.hi[i + 1]);
        let n0 = n00 + (n10 - n00) * sx;
        let n1 = n01 + (n11 - n01) * sx;
        let n = n0 + (n1 - n0) * run.sy;
        *value *= 1.0 + run.noise_factor * n;
        *value = clamp_at_zero(*value);
    }
}

/// The grain brightness and seam of [`Model::texture_from`] at `(x, run.y)`, without branches.
/// `features` are the run's, or those of them that [`candidates`] keeps.
#[inline(always)]
fn worley<const N: usize>(run: &MatrixRun, features: &[Feature; N], x: f64) -> f32 {
    let y = run.y;
    let (mut best_d, mut best_x, mut best_y, mut best_b) = (f64::INFINITY, 0.0_f64, 0.0_f64, 1.0_f32);
    let (mut second_d, mut second_x, mut second_y) = (f64::INFINITY, 0.0_f64, 0.0_f64);
    for f in features {
        let (dx, dy) = (x - f.p[0], y - f.p[1]);
        let d2 = dx * dx + dy * dy;
        let (nearer, second) = (d2 < best_d, d2 < second_d);
        second_d = if nearer {
            best_d
        } else if second {
            d2
        } else {
            second_d
        };
        second_x = if nearer {
            best_x
        } else if second {
            f.p[0]
        } else {
            second_x
        };
        second_y = if nearer {
            best_y
        } else if second {
            f.p[1]
        } else {
            second_y
        };
        best_d = if nearer { d2 } else { best_d };
        best_x = if nearer { f.p[0] } else { best_x };
        best_y = if nearer { f.p[1] } else { best_y };
        best_b = if nearer { f.brightness } else { best_b };
    }
    let mut value = best_b;
    let w = run.seam_width_m;
    if w > 0.0 {
        let sep = [second_x - best_x, second_y - best_y];
        let sep_len2 = sep[0] * sep[0] + sep[1] * sep[1];
        let gap = second_d - best_d;
        let dist = gap / (2.0 * sep_len2.sqrt());
        let t = 1.0 - dist / w;
        let seamed = value * (1.0 - run.seam_factor * t as f32);
        value = if gap * gap < 4.0 * w * w * sep_len2 { seamed } else { value };
    }
    value
}

crate::simd::dispatched!(
    /// [`worley_run`] on the best copy for this CPU (four f64 lanes in the AVX2 copy).
    worley_run_best, worley_run_avx2, worley_run,
    (run: &MatrixRun, xs: &[f64], out: &mut [f32])
);

/// Test helpers the matrix's and the noise row's tests share.
#[cfg(test)]
pub(super) mod testing {
    use super::super::model::Model;
    use super::MatrixRun;

    /// The runs `[i, e)` of `xs` (increasing) on row `y` that share a Worley cell, each with
    /// its [`MatrixRun`].
    pub(in crate::floor) fn cell_runs(model: &Model, xs: &[f64], y: f64) -> Vec<(usize, usize, MatrixRun)> {
        let mut runs = Vec::new();
        let mut i = 0;
        while i < xs.len() {
            let c = model.matrix_cell([xs[i], y]);
            let mut e = i + 1;
            while e < xs.len() && model.matrix_cell([xs[e], y]) == c {
                e += 1;
            }
            runs.push((i, e, MatrixRun::new(model, y, model.features_around(c, |a, b| model.feature(a, b)))));
            i = e;
        }
        runs
    }

    /// The noise lattice row under `xs` (non-empty, increasing) on row `y`: its first column
    /// and the values of its two lattice rows, one column past the last texel's.
    pub(in crate::floor) fn noise_lattice(model: &Model, xs: &[f64], y: f64) -> (i64, Vec<f32>, Vec<f32>) {
        let (k0, ky) = model.noise_cell([xs[0], y]);
        let k1 = model.noise_cell([xs[xs.len() - 1], y]).0;
        let lo = (k0..=k1 + 1).map(|k| model.noise_value(k, ky)).collect();
        let hi = (k0..=k1 + 1).map(|k| model.noise_value(k, ky + 1)).collect();
        (k0, lo, hi)
    }
}

#[cfg(test)]
mod tests {
    use super::testing::{cell_runs, noise_lattice};
    use super::*;
    use crate::floor::FloorRecipe;

    /// Runs of a real floor's rows: the batched loop (on the CPU's best copy) and the noise
    /// give the point query's bits.
    #[test]
    fn runs_match_the_point_query() {
        let model = Model::new(11, FloorRecipe::default());
        let m = 2.9e-5;
        for row in 0..40 {
            let y = -3.0 + row as f64 * 7.7 * m;
            let xs: Vec<f64> = (0..400).map(|i| 12.0 + i as f64 * m).collect();
            for (i, e, run) in cell_runs(&model, &xs, y) {
                let features = run.features;
                let mut out = vec![0.0; e - i];
                worley_run_best(&run, &xs[i..e], &mut out);
                for (x, t) in xs[i..e].iter().zip(&mut out) {
                    let k = model.noise_cell([*x, y]);
                    let noise = model.noise_around(k, |a, b| model.noise_value(a, b));
                    apply_noise(&run, &noise, std::slice::from_ref(x), std::slice::from_mut(t));
                    let want = model.texture_from([*x, y], &features, &noise);
                    assert_eq!(t.to_bits(), want.to_bits(), "({x}, {y})");
                }
            }
        }
    }

    /// Scanning only the candidates gives the nine features' bits, on the runs of a real
    /// floor's rows (seams on) and on spans cut anywhere, and leaves out some features.
    #[test]
    fn the_candidates_give_the_nine_features_bits() {
        let model = Model::new(14, FloorRecipe::default());
        let m = 2.9e-5;
        let (mut scanned, mut texels, mut runs) = (0usize, 0usize, 0usize);
        for row in 0..80 {
            let y = 4.0 + row as f64 * 3.3 * m;
            let xs: Vec<f64> = (0..600).map(|i| -0.002 + i as f64 * m).collect();
            for (i, e, run) in cell_runs(&model, &xs, y) {
                // The run itself, and parts of it from one texel up.
                for (a, b) in [(i, e), (i, i + 1), (i + (e - i) / 3, e), (i, (i + 3).min(e))] {
                    let mut got = vec![0.0; b - a];
                    worley_run_best(&run, &xs[a..b], &mut got);
                    for (x, g) in xs[a..b].iter().zip(&got) {
                        let want = worley(&run, &run.features, *x);
                        assert_eq!(g.to_bits(), want.to_bits(), "({x}, {y}): {g} against {want}");
                    }
                }
                scanned += candidates(&run, &xs[i..e]).1 * (e - i);
                texels += e - i;
                runs += 1;
            }
        }
        let mean = scanned as f64 / texels as f64;
        // The figure docs/perf-camera.md quotes (`-- the_candidates --nocapture`).
        eprintln!("{mean:.2} of 9 features scanned a texel over {runs} runs");
        assert!(mean < 6.5, "{mean} features a texel over {runs} runs");
    }

    /// The whole-row noise pass gives the per-cell pass's bits, across noise-cell borders.
    #[test]
    fn the_row_noise_pass_matches_the_per_cell_pass() {
        let model = Model::new(12, FloorRecipe::default());
        let m = 2.9e-5;
        for row in 0..40 {
            let y = -1.0 + row as f64 * 5.3 * m;
            let xs: Vec<f64> = (0..300).map(|i| -0.004 + i as f64 * m).collect();
            let c = model.matrix_cell([xs[0], y]);
            let run = MatrixRun::new(&model, y, model.features_around(c, |a, b| model.feature(a, b)));
            let start: Vec<f32> = (0..xs.len()).map(|i| 0.8 + (i % 13) as f32 * 0.03).collect();
            let (k0, lo, hi) = noise_lattice(&model, &xs, y);
            let mut whole = start.clone();
            apply_noise_row(&run, &NoiseRow { k0, lo: &lo, hi: &hi }, &xs, &mut whole);
            for (i, &x) in xs.iter().enumerate() {
                let noise = model.noise_around(model.noise_cell([x, y]), |a, b| model.noise_value(a, b));
                let mut one = [start[i]];
                apply_noise(&run, &noise, std::slice::from_ref(&x), &mut one);
                assert_eq!(whole[i].to_bits(), one[0].to_bits(), "({x}, {y})");
            }
        }
    }
}
