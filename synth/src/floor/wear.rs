//! The wear layer: dust specks and scratches on the matrix, each a pure function of (seed,
//! recipe, cell index), and how they tint what lies under them.

use std::f64::consts::PI;

use rand::Rng;

use super::WearRecipe;
use super::distributions::poisson;
use super::grain::{Grain, for_cells};
use super::shape;
use crate::rng::{derive_seed, hash_unit, mix64, stream_rng};

/// Side of a dust cell, metres.
const DUST_CELL_M: f64 = 5e-3;
/// Side of a scratch cell, metres.
const SCRATCH_CELL_M: f64 = 20e-3;
/// Scratch widths vary uniformly in [1 − this, 1 + this] × the recipe's width.
const SCRATCH_WIDTH_JITTER: f64 = 0.5;

/// A wear mark on the matrix: a dust speck (disc) or a scratch (capsule).
#[derive(Clone, Copy, Debug)]
pub(super) enum Mark {
    /// Disc of centre `c` and radius `r`.
    Dust { c: [f64; 2], r: f64 },
    /// Capsule around the segment `a → b` of half width `hw`.
    Scratch { a: [f64; 2], b: [f64; 2], hw: f64 },
}

impl Mark {
    /// Bounding box of the mark.
    pub fn bounds(&self) -> ([f64; 2], [f64; 2]) {
        match *self {
            Mark::Dust { c, r } => ([c[0] - r, c[1] - r], [c[0] + r, c[1] + r]),
            Mark::Scratch { a, b, hw } => {
                ([a[0].min(b[0]) - hw, a[1].min(b[1]) - hw], [a[0].max(b[0]) + hw, a[1].max(b[1]) + hw])
            }
        }
    }

    /// Whether the point is covered.
    #[inline]
    pub fn covers(&self, p: [f64; 2]) -> bool {
        match *self {
            Mark::Dust { c, r } => {
                let d = [p[0] - c[0], p[1] - c[1]];
                d[0] * d[0] + d[1] * d[1] <= r * r
            }
            Mark::Scratch { a, b, hw } => shape::segment_distance2(p, a, b) <= hw * hw,
        }
    }
}

/// The derived wear layer.
#[derive(Clone, Debug)]
pub(super) struct WearModel {
    pub seed: u64,
    pub recipe: WearRecipe,
    dust_cell_mean: f64,
    scratch_cell_mean: f64,
    dust_margin_m: f64,
    scratch_margin_m: f64,
}

impl WearModel {
    pub fn new(seed: u64, recipe: WearRecipe) -> Self {
        let dust_cell_mean = recipe.dust_density_per_m2 * DUST_CELL_M * DUST_CELL_M;
        let scratch_cell_mean = recipe.scratch_density_per_m2 * SCRATCH_CELL_M * SCRATCH_CELL_M;
        let dust_margin_m = recipe.dust_radius_max_m;
        let scratch_margin_m =
            0.5 * recipe.scratch_length_max_m + 0.5 * recipe.scratch_width_m * (1.0 + SCRATCH_WIDTH_JITTER);
        Self { seed, recipe, dust_cell_mean, scratch_cell_mean, dust_margin_m, scratch_margin_m }
    }

    /// Whether this layer changes anything at all.
    pub fn is_noop(&self) -> bool {
        let r = &self.recipe;
        r.dust_density_per_m2 == 0.0
            && r.scratch_density_per_m2 == 0.0
            && r.faded_fraction == 0.0
            && r.missing_fraction == 0.0
    }

    /// Whether the matrix marks (dust, scratches) exist.
    pub fn has_marks(&self) -> bool {
        self.dust_cell_mean > 0.0 || self.scratch_cell_mean > 0.0
    }

    /// The two per-granule wear decisions: (missing, faded).
    fn granule_fate(&self, id: u64) -> (bool, bool) {
        let h = derive_seed(self.seed, "floor-wear-granules", &[id]);
        let missing = hash_unit(h) < self.recipe.missing_fraction;
        let faded = hash_unit(mix64(h ^ 0x5f0e_d000_0000_0001)) < self.recipe.faded_fraction;
        (missing, faded)
    }

    /// Applies the wear to a granule: `None` when it is missing.
    pub fn apply(&self, mut g: Grain) -> Option<Grain> {
        let (missing, faded) = self.granule_fate(g.id);
        if missing {
            return None;
        }
        if faded {
            let r = &self.recipe;
            let lum = (g.reflectance[0] + g.reflectance[1] + g.reflectance[2]) / 3.0;
            for c in &mut g.reflectance {
                *c = ((lum + (*c - lum) * (1.0 - r.fade_saturation_loss)) * (1.0 - r.fade_brightness_loss))
                    .clamp(0.0, 1.0);
            }
        }
        Some(g)
    }

    /// Every mark whose bounding box may touch `[min, max]`, in a global order (dust before
    /// scratches, cells row-major, marks in draw order), so that compositing is order-stable.
    pub fn marks_in(&self, min: [f64; 2], max: [f64; 2]) -> Vec<Mark> {
        let mut out = Vec::new();
        let r = &self.recipe;
        if self.dust_cell_mean > 0.0 {
            for_cells(min, max, self.dust_margin_m, DUST_CELL_M, |ix, iy| {
                let mut rng = stream_rng(self.seed, "floor-wear-dust", &[ix as u64, iy as u64]);
                let n = poisson(&mut rng, self.dust_cell_mean);
                for _ in 0..n {
                    let c = [
                        (ix as f64 + rng.random::<f64>()) * DUST_CELL_M,
                        (iy as f64 + rng.random::<f64>()) * DUST_CELL_M,
                    ];
                    let radius = r.dust_radius_min_m
                        + (r.dust_radius_max_m - r.dust_radius_min_m) * rng.random::<f64>();
                    out.push(Mark::Dust { c, r: radius });
                }
            });
        }
        if self.scratch_cell_mean > 0.0 {
            for_cells(min, max, self.scratch_margin_m, SCRATCH_CELL_M, |ix, iy| {
                let mut rng = stream_rng(self.seed, "floor-wear-scratches", &[ix as u64, iy as u64]);
                let n = poisson(&mut rng, self.scratch_cell_mean);
                for _ in 0..n {
                    let mid = [
                        (ix as f64 + rng.random::<f64>()) * SCRATCH_CELL_M,
                        (iy as f64 + rng.random::<f64>()) * SCRATCH_CELL_M,
                    ];
                    let len = r.scratch_length_min_m
                        + (r.scratch_length_max_m - r.scratch_length_min_m) * rng.random::<f64>();
                    let angle = PI * rng.random::<f64>();
                    let width =
                        r.scratch_width_m * (1.0 + SCRATCH_WIDTH_JITTER * (2.0 * rng.random::<f64>() - 1.0));
                    let h = [0.5 * len * angle.cos(), 0.5 * len * angle.sin()];
                    out.push(Mark::Scratch {
                        a: [mid[0] - h[0], mid[1] - h[1]],
                        b: [mid[0] + h[0], mid[1] + h[1]],
                        hw: 0.5 * width,
                    });
                }
            });
        }
        out.retain(|m| {
            let (lo, hi) = m.bounds();
            lo[0] <= max[0] && hi[0] >= min[0] && lo[1] <= max[1] && hi[1] >= min[1]
        });
        out
    }

    /// Composites one mark of coverage `coverage` (0..1) over a matrix value.
    #[inline]
    pub fn composite(&self, mark: &Mark, value: [f32; 3], coverage: f32) -> [f32; 3] {
        let r = &self.recipe;
        let (grey, opacity) = match mark {
            Mark::Dust { .. } => (r.dust_reflectance, r.dust_opacity),
            Mark::Scratch { .. } => (r.scratch_reflectance, r.scratch_opacity),
        };
        let a = opacity * coverage;
        [value[0] * (1.0 - a) + grey * a, value[1] * (1.0 - a) + grey * a, value[2] * (1.0 - a) + grey * a]
    }
}
