//! The derived floor model: granules per hashed cell and the matrix texture's features (the wear
//! marks are in `wear.rs`, the distributions they draw from in `distributions.rs`).
//!
//! Everything here is a pure function of (seed, recipe, cell / lattice index).

use std::f64::consts::{PI, TAU};

use rand::Rng;
use rand_distr::StandardNormal;

use super::distributions::{SieveLogNormal, poisson};
use super::grain::{Grain, for_cells};
use super::shape::{self, MAX_VERTICES};
use super::wear::WearModel;
use super::{FloorClass, FloorRecipe};
use crate::rng::{derive_seed, hash_unit, mix64, stream_rng};

/// Side of a granule cell when the density is moderate, metres.
const GRANULE_CELL_MAX_M: f64 = 5e-3;
/// Largest mean number of granules per cell: denser floors use smaller cells, so that the
/// Poisson draw stays exact in f64.
const MAX_GRANULES_PER_CELL: f64 = 20.0;
/// Clip of the per-granule brightness factor, in standard deviations.
const BRIGHTNESS_CLIP_SIGMA: f64 = 3.0;

/// One matrix rubber grain (a Worley feature point and its brightness factor).
#[derive(Clone, Copy, Debug)]
pub(super) struct Feature {
    pub p: [f64; 2],
    pub brightness: f32,
}

/// The derived model of a floor.
#[derive(Clone, Debug)]
pub(super) struct Model {
    pub seed: u64,
    pub recipe: FloorRecipe,
    /// Granule seed density, per m².
    pub lambda_per_m2: f64,
    /// Granule cell side, metres.
    pub cell_m: f64,
    cell_mean: f64,
    /// Upper bound on the distance from a granule's seed point to any of its vertices, metres.
    pub max_radius_m: f64,
    sieve: SieveLogNormal,
    class_cdf: [f64; 4],
    matrix_seed: u64,
    noise_seed: u64,
    inv_grain_m: f64,
    /// 1 / fine-noise lattice spacing, per metre.
    pub inv_noise_m: f64,
    /// The wear layer, `None` when absent or a no-op.
    pub wear: Option<WearModel>,
}

impl Model {
    /// The derived model; the recipe must be validated.
    pub fn new(seed: u64, recipe: FloorRecipe) -> Self {
        let sieve = SieveLogNormal::new(
            recipe.granule_median_diameter_m,
            recipe.granule_diameter_log_sigma,
            recipe.granule_sieve_min_m,
            recipe.granule_sieve_max_m,
        );
        let mean_area_m2 = 0.25 * PI * sieve.mean_d2();
        let lambda_per_m2 = if recipe.coloured_fraction > 0.0 {
            -(1.0 - recipe.coloured_fraction).ln() / mean_area_m2
        } else {
            0.0
        };
        let cell_m = if lambda_per_m2 > 0.0 {
            GRANULE_CELL_MAX_M.min((MAX_GRANULES_PER_CELL / lambda_per_m2).sqrt())
        } else {
            GRANULE_CELL_MAX_M
        };
        let cell_mean = lambda_per_m2 * cell_m * cell_m;
        let max_radius_m = max_radius_bound(&recipe);
        let total: f64 = recipe.colour_weights.iter().sum();
        let mut class_cdf = [1.0; 4];
        if total > 0.0 {
            let mut acc = 0.0;
            for (c, w) in class_cdf.iter_mut().zip(recipe.colour_weights) {
                acc += w / total;
                *c = acc;
            }
            class_cdf[3] = 1.0;
        }
        Self {
            seed,
            lambda_per_m2,
            cell_m,
            cell_mean,
            max_radius_m,
            sieve,
            class_cdf,
            matrix_seed: derive_seed(seed, "floor-matrix", &[]),
            noise_seed: derive_seed(seed, "floor-matrix-noise", &[]),
            inv_grain_m: 1.0 / recipe.matrix_grain_size_m,
            inv_noise_m: 1.0 / recipe.matrix_fine_noise_scale_m,
            wear: None,
            recipe,
        }
    }

    /// The granules of one cell, before wear, in index order.
    pub fn cell_grains(&self, ix: i64, iy: i64, out: &mut Vec<Grain>) {
        if self.cell_mean <= 0.0 {
            return;
        }
        let r = &self.recipe;
        let mut rng = stream_rng(self.seed, "floor-granules", &[ix as u64, iy as u64]);
        let count = poisson(&mut rng, self.cell_mean);
        let aspect_span = r.granule_max_aspect - 1.0;
        for k in 0..count {
            let seed_m = [
                (ix as f64 + rng.random::<f64>()) * self.cell_m,
                (iy as f64 + rng.random::<f64>()) * self.cell_m,
            ];
            let diameter_m = self.sieve.draw(rng.random::<f64>());
            let n = rng.random_range(r.granule_vertices_min..=r.granule_vertices_max) as usize;
            let stretch = (1.0 + aspect_span * rng.random::<f64>()).sqrt();
            let rotation = TAU * rng.random::<f64>();
            let (sin_r, cos_r) = rotation.sin_cos();
            let mut local = [[0.0f64; 2]; MAX_VERTICES];
            for (q, l) in local.iter_mut().enumerate().take(n) {
                let radius = 1.0 + r.granule_radial_jitter * (2.0 * rng.random::<f64>() - 1.0);
                let theta = (q as f64 + r.granule_angular_jitter * (2.0 * rng.random::<f64>() - 1.0)) * TAU
                    / n as f64;
                let (s, c) = theta.sin_cos();
                let e = [radius * c * stretch, radius * s / stretch];
                *l = [e[0] * cos_r - e[1] * sin_r, e[0] * sin_r + e[1] * cos_r];
            }
            let (unit_area, _) = shape::area_centroid(&local[..n]);
            let scale = (0.25 * PI * diameter_m * diameter_m / unit_area.max(f64::MIN_POSITIVE)).sqrt();
            let mut v = [[0.0f64; 2]; MAX_VERTICES];
            let mut min = [f64::INFINITY; 2];
            let mut max = [f64::NEG_INFINITY; 2];
            for q in 0..n {
                let p = [seed_m[0] + scale * local[q][0], seed_m[1] + scale * local[q][1]];
                min = [min[0].min(p[0]), min[1].min(p[1])];
                max = [max[0].max(p[0]), max[1].max(p[1])];
                v[q] = p;
            }
            let u_class: f64 = rng.random();
            let class_index = self.class_cdf.iter().position(|&c| u_class < c).unwrap_or(3);
            let class =
                [FloorClass::Red, FloorClass::Green, FloorClass::Blue, FloorClass::White][class_index];
            let g: f64 = rng.sample(StandardNormal);
            let brightness = 1.0
                + r.granule_brightness_jitter as f64 * g.clamp(-BRIGHTNESS_CLIP_SIGMA, BRIGHTNESS_CLIP_SIGMA);
            let base = r.granule_reflectance[class_index];
            let mut reflectance = [0.0f32; 3];
            for (ch, out_c) in reflectance.iter_mut().enumerate() {
                let c: f64 = rng.sample(StandardNormal);
                let chroma = 1.0
                    + r.granule_chroma_jitter as f64 * c.clamp(-BRIGHTNESS_CLIP_SIGMA, BRIGHTNESS_CLIP_SIGMA);
                *out_c = ((base[ch] as f64) * brightness.max(0.0) * chroma.max(0.0)).clamp(0.0, 1.0) as f32;
            }
            let id = match derive_seed(self.seed, "floor-granule-id", &[ix as u64, iy as u64, k as u64]) {
                0 => 1,
                h => h,
            };
            out.push(Grain { id, class, reflectance, n, v, min, max, seed_m });
        }
    }

    /// Every surviving (worn) granule whose bounding box touches `[min, max]`, sorted by id.
    pub fn grains_near(&self, min: [f64; 2], max: [f64; 2]) -> Vec<Grain> {
        let mut all = Vec::new();
        if self.cell_mean <= 0.0 {
            return all;
        }
        for_cells(min, max, self.max_radius_m, self.cell_m, |ix, iy| self.cell_grains(ix, iy, &mut all));
        all.retain(|g| g.min[0] <= max[0] && g.max[0] >= min[0] && g.min[1] <= max[1] && g.max[1] >= min[1]);
        if let Some(w) = &self.wear {
            all = all.into_iter().filter_map(|g| w.apply(g)).collect();
        }
        all.sort_by_key(|g| g.id);
        all
    }

    /// The matrix rubber grain (Worley feature) of a matrix cell.
    #[inline]
    pub fn feature(&self, cx: i64, cy: i64) -> Feature {
        let h =
            mix64(self.matrix_seed ^ mix64((cx as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ (cy as u64)));
        let h2 = mix64(h ^ 0x2545_f491_4f6c_dd1d);
        let s = self.recipe.matrix_grain_size_m;
        let p = [(cx as f64 + hash_unit(h)) * s, (cy as f64 + hash_unit(h2)) * s];
        let g = (2.0 * hash_unit(mix64(h2 ^ 0x1234_5678_9abc_def1)) - 1.0) * 3f64.sqrt();
        Feature { p, brightness: (1.0 + self.recipe.matrix_texture_contrast as f64 * g).max(0.0) as f32 }
    }

    /// Fine-noise lattice value in [−1, 1].
    #[inline]
    pub fn noise_value(&self, kx: i64, ky: i64) -> f32 {
        let h = mix64(self.noise_seed ^ mix64((kx as u64).wrapping_mul(0xd6e8_feb8_6659_fd93) ^ (ky as u64)));
        (2.0 * hash_unit(h) - 1.0) as f32
    }

    /// Whether the matrix texture is perfectly uniform.
    pub fn matrix_is_uniform(&self) -> bool {
        self.recipe.matrix_texture_contrast == 0.0
    }

    /// The matrix cell of a point (the centre of its 3 × 3 Worley neighbourhood).
    #[inline]
    pub fn matrix_cell(&self, p: [f64; 2]) -> (i64, i64) {
        (shape::floor_i64(p[0] * self.inv_grain_m), shape::floor_i64(p[1] * self.inv_grain_m))
    }

    /// The fine-noise lattice cell of a point.
    #[inline]
    pub fn noise_cell(&self, p: [f64; 2]) -> (i64, i64) {
        (shape::floor_i64(p[0] * self.inv_noise_m), shape::floor_i64(p[1] * self.inv_noise_m))
    }

    /// The 9 features around a matrix cell, row-major from (−1, −1).
    pub fn features_around(&self, c: (i64, i64), feature: impl Fn(i64, i64) -> Feature) -> [Feature; 9] {
        let mut out = [Feature { p: [0.0; 2], brightness: 0.0 }; 9];
        for (k, f) in out.iter_mut().enumerate() {
            *f = feature(c.0.wrapping_add(k as i64 % 3 - 1), c.1.wrapping_add(k as i64 / 3 - 1));
        }
        out
    }

    /// The 4 noise lattice values of a noise cell: [n00, n10, n01, n11].
    pub fn noise_around(&self, k: (i64, i64), noise: impl Fn(i64, i64) -> f32) -> [f32; 4] {
        let (x1, y1) = (k.0.wrapping_add(1), k.1.wrapping_add(1));
        [noise(k.0, k.1), noise(x1, k.1), noise(k.0, y1), noise(x1, y1)]
    }

    /// The matrix texture factor at a point (1 = base reflectance), from the features around
    /// [`Self::matrix_cell`] and the noise values of [`Self::noise_cell`] of that point. The
    /// point query and the rasteriser both go through here, so they agree bit for bit.
    #[inline]
    pub fn texture_from(&self, p: [f64; 2], features: &[Feature; 9], noise: &[f32; 4]) -> f32 {
        let r = &self.recipe;
        let mut best = (f64::INFINITY, [0.0; 2], 1.0f32);
        let mut second = (f64::INFINITY, [0.0; 2]);
        for f in features {
            let d = [p[0] - f.p[0], p[1] - f.p[1]];
            let d2 = d[0] * d[0] + d[1] * d[1];
            if d2 < best.0 {
                second = (best.0, best.1);
                best = (d2, f.p, f.brightness);
            } else if d2 < second.0 {
                second = (d2, f.p);
            }
        }
        let mut value = best.2;
        // Seam between two rubber grains: distance to their bisector.
        if r.matrix_seam_width_m > 0.0 {
            let sep = [second.1[0] - best.1[0], second.1[1] - best.1[1]];
            let sep_len2 = sep[0] * sep[0] + sep[1] * sep[1];
            let gap = second.0 - best.0;
            // dist = gap / (2 |sep|) < width  ⇔  gap² < 4 width² |sep|² (gap ≥ 0).
            let w = r.matrix_seam_width_m;
            if gap * gap < 4.0 * w * w * sep_len2 {
                let dist = gap / (2.0 * sep_len2.sqrt());
                let t = 1.0 - dist / w;
                value *= 1.0 - r.matrix_seam_darkening * r.matrix_texture_contrast * t as f32;
            }
        }
        // Fine value noise (smoothstep-bilinear).
        let gx = p[0] * self.inv_noise_m;
        let gy = p[1] * self.inv_noise_m;
        let tx = (gx - shape::floor_i64(gx) as f64) as f32;
        let ty = (gy - shape::floor_i64(gy) as f64) as f32;
        let sx = tx * tx * (3.0 - 2.0 * tx);
        let sy = ty * ty * (3.0 - 2.0 * ty);
        let n0 = noise[0] + (noise[1] - noise[0]) * sx;
        let n1 = noise[2] + (noise[3] - noise[2]) * sx;
        let n = n0 + (n1 - n0) * sy;
        value *= 1.0 + r.matrix_fine_noise_ratio * r.matrix_texture_contrast * n;
        clamp_at_zero(value)
    }

    /// The matrix reflectance at a point, with wear marks (point-sampled).
    pub fn matrix_at(&self, p: [f64; 2]) -> [f32; 3] {
        let base = self.recipe.matrix_reflectance;
        let mut value = if self.matrix_is_uniform() {
            base
        } else {
            let features = self.features_around(self.matrix_cell(p), |x, y| self.feature(x, y));
            let noise = self.noise_around(self.noise_cell(p), |x, y| self.noise_value(x, y));
            let t = self.texture_from(p, &features, &noise);
            [base[0] * t, base[1] * t, base[2] * t]
        };
        if let Some(w) = self.wear.as_ref().filter(|w| w.has_marks()) {
            for m in w.marks_in(p, p) {
                if m.covers(p) {
                    value = w.composite(&m, value, 1.0);
                }
            }
        }
        value
    }
}

/// Upper bound on the seed-to-vertex distance of any granule of this recipe, metres.
///
/// The stretch has determinant 1, so the unit polygon's area is that of the unstretched star
/// polygon, at least ½ (1 − J)² Σ sin Δθ ≥ ½ (1 − J)² · 2π · sin(θmax)/θmax (sin is concave on
/// [0, π]); the scale that sets the area to π d²/4 is then bounded, and the farthest vertex is
/// at most (1 + J) · √aspect away in unit coordinates.
pub(super) fn max_radius_bound(r: &FloorRecipe) -> f64 {
    let j = r.granule_radial_jitter;
    let theta_max = (1.0 + 2.0 * r.granule_angular_jitter) * TAU / r.granule_vertices_min.max(3) as f64;
    let min_unit_area = 0.5 * (1.0 - j) * (1.0 - j) * TAU * theta_max.sin() / theta_max;
    let max_scale = 0.5 * r.granule_sieve_max_m * (PI / min_unit_area).sqrt();
    // 1 % slack for rounding.
    1.01 * max_scale * (1.0 + j) * r.granule_max_aspect.sqrt()
}

/// `v` where it is above 0, else +0 (NaN and -0 included): what `maxss v, 0` gives, spelled
/// out so that the safe loops, the point query and the AVX2 copy agree whatever the compiler
/// does with `f32::max`'s unspecified sign of zero.
#[inline(always)]
pub(super) fn clamp_at_zero(v: f32) -> f32 {
    if v > 0.0 { v } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn radius_bound_holds() {
        let recipe = FloorRecipe { coloured_fraction: 0.5, ..FloorRecipe::default() };
        let model = Model::new(11, recipe);
        let mut grains = Vec::new();
        for ix in 0..40 {
            model.cell_grains(ix, 3, &mut grains);
        }
        assert!(grains.len() > 100);
        let mut farthest: f64 = 0.0;
        for g in &grains {
            for v in g.vertices() {
                farthest = farthest.max((v[0] - g.seed_m[0]).hypot(v[1] - g.seed_m[1]));
            }
        }
        assert!(farthest <= model.max_radius_m, "{farthest} > {}", model.max_radius_m);
        // The bound is not absurdly loose either (it sets how many cells a window enumerates).
        assert!(farthest > 0.3 * model.max_radius_m, "{farthest} vs {}", model.max_radius_m);
    }
}
