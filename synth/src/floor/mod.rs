//! Procedural RGBW granulate floor, drawn lazily and deterministically.
//!
//! A [`Floor`] is a seed and a [`FloorRecipe`]: a black ground-rubber matrix (low-contrast
//! Worley grains, seams and fine noise) with irregular polygonal R/G/B/W granules scattered as a
//! Boolean model, plus an optional [`WearRecipe`] layer (dust, scratches, faded and missing
//! granules). Granules are generated per hashed 5 mm cell from
//! `stream_rng(seed, "floor-granules", [ix, iy])`, so any window is drawn from the cells it
//! touches alone. [`TileCache`] is the camera's fast bilinear sampler over that.
//!
//! Invariants:
//! - Every value is a pure function of (seed, recipe, wear seed, wear recipe, world point):
//!   windows aligned to the same pixel lattice agree bit for bit, in any order, on any thread.
//! - Overlapping granules: the highest id is on top, in reflectance and in both masks.

mod distributions;
mod grain;
mod matrix;
mod model;
mod noise_row;
mod raster;
mod shape;
mod tiles;
mod view;
mod wear;

use serde::{Deserialize, Serialize};

use crate::error::{Result, SynthError};
use crate::validate::check_range;
use model::Model;
use shape::MAX_VERTICES;
pub use tiles::TileCache;
pub use view::{BayerPlanes, RowRays, TexelAffine, TileView};

/// Largest |x| or |y| of a floor point a scenario or a render may ask for, metres (1000 km): far
/// beyond any hall, and small enough that tile and cell indices never overflow.
pub const MAX_FLOOR_COORD_M: f64 = 1.0e6;

/// Ground-truth class of a floor point, as in the paper's segmentation masks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[repr(u8)]
pub enum FloorClass {
    /// Black matrix (also dust and scratches: they are not granules).
    Black = 0,
    /// Red granule.
    Red = 1,
    /// Green granule.
    Green = 2,
    /// Blue granule.
    Blue = 3,
    /// White granule.
    White = 4,
}

/// The recipe of a floor. Every field is documented with its default and unit.
///
/// The defaults describe a "90/10 EPDM" industrial floor: black ground-rubber matrix with 10 %
/// of its area covered by red, green, blue and white granules of sieve grade 1–3 mm.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FloorRecipe {
    /// Linear RGB reflectance of the black rubber matrix. Default `[0.040, 0.040, 0.042]`;
    /// each in [0, 1].
    pub matrix_reflectance: [f32; 3],
    /// Relative brightness standard deviation of the matrix's own rubber grains (hashed Worley
    /// cells), which also scales the fine noise and the seams. 0 = perfectly uniform matrix
    /// (for flat-field tests). Default 0.12; in [0, 1].
    pub matrix_texture_contrast: f32,
    /// Mean spacing of the matrix rubber grains, metres. Default 2.0e-3; in [1e-4, 2e-2].
    pub matrix_grain_size_m: f64,
    /// Peak amplitude of the fine value noise, relative to `matrix_texture_contrast`.
    /// Default 0.5; in [0, 4].
    pub matrix_fine_noise_ratio: f32,
    /// Lattice spacing of the fine value noise, metres. Default 2.0e-4; in [1e-5, 1e-2].
    pub matrix_fine_noise_scale_m: f64,
    /// Darkening at the seams between matrix grains, relative to `matrix_texture_contrast`.
    /// Default 1.0; in [0, 5].
    pub matrix_seam_darkening: f32,
    /// Half width of the seams between matrix grains, metres (0 = no seams). Default 6.0e-5;
    /// in [0, 1e-3].
    pub matrix_seam_width_m: f64,
    /// Area fraction φ covered by coloured granules (Boolean model: φ = 1 − exp(−λ·E[A]), from
    /// which the granule density λ is derived). 0 = no granules. Default 0.10; in [0, 0.95].
    pub coloured_fraction: f64,
    /// Relative mix of the colours [red, green, blue, white] (normalised internally).
    /// Default `[1, 1, 1, 1]`; each ≥ 0, and their sum > 0 when `coloured_fraction` > 0.
    pub colour_weights: [f64; 4],
    /// Median equivalent diameter (diameter of the disc of the same area) of the log-normal
    /// size distribution, metres. Default 2.0e-3; in [1e-4, 2e-2].
    pub granule_median_diameter_m: f64,
    /// Standard deviation of ln(diameter) of the log-normal, dimensionless. Default 0.35;
    /// in [0.01, 2].
    pub granule_diameter_log_sigma: f64,
    /// Smallest equivalent diameter that passes the sieve, metres. Default 1.0e-3;
    /// in [1e-4, 2e-2] and below `granule_sieve_max_m`.
    pub granule_sieve_min_m: f64,
    /// Largest equivalent diameter that passes the sieve, metres. Default 3.0e-3;
    /// in [1e-4, 2e-2].
    pub granule_sieve_max_m: f64,
    /// Fewest polygon vertices of a granule. Default 6; in [3, 16].
    pub granule_vertices_min: u32,
    /// Most polygon vertices of a granule. Default 10; in [`granule_vertices_min`, 16].
    pub granule_vertices_max: u32,
    /// Radial jitter of the vertices, relative: radii are uniform in [1 − j, 1 + j].
    /// Default 0.25; in [0, 0.6].
    pub granule_radial_jitter: f64,
    /// Angular jitter of the vertices, as a fraction of the vertex spacing. Default 0.25;
    /// in [0, 0.45], and small enough that no gap between vertices exceeds π.
    pub granule_angular_jitter: f64,
    /// Largest elongation (aspect ratio) of a granule; each one draws uniformly in [1, this].
    /// Default 1.8; in [1, 4].
    pub granule_max_aspect: f64,
    /// Mean linear RGB reflectance per colour class [red, green, blue, white].
    /// Default `[[0.45, 0.05, 0.04], [0.06, 0.30, 0.08], [0.04, 0.08, 0.40], [0.75, 0.75, 0.72]]`;
    /// each in [0, 1].
    pub granule_reflectance: [[f32; 3]; 4],
    /// Relative standard deviation of a granule's brightness (clipped at 3σ). Default 0.08;
    /// in [0, 0.3].
    pub granule_brightness_jitter: f32,
    /// Relative standard deviation of each channel of a granule (hue/saturation jitter, clipped
    /// at 3σ). Default 0.03; in [0, 0.3].
    pub granule_chroma_jitter: f32,
    /// Specular strength of the floor (0 = perfectly matte, 1 = a dielectric with F0 ≈ 0.04
    /// at full strength). Read by the camera through [`Floor::recipe`]. Default 0; in [0, 1].
    pub gloss: f32,
}

impl Default for FloorRecipe {
    fn default() -> Self {
        Self {
            matrix_reflectance: [0.040, 0.040, 0.042],
            matrix_texture_contrast: 0.12,
            matrix_grain_size_m: 2.0e-3,
            matrix_fine_noise_ratio: 0.5,
            matrix_fine_noise_scale_m: 2.0e-4,
            matrix_seam_darkening: 1.0,
            matrix_seam_width_m: 6.0e-5,
            coloured_fraction: 0.10,
            colour_weights: [1.0; 4],
            granule_median_diameter_m: 2.0e-3,
            granule_diameter_log_sigma: 0.35,
            granule_sieve_min_m: 1.0e-3,
            granule_sieve_max_m: 3.0e-3,
            granule_vertices_min: 6,
            granule_vertices_max: 10,
            granule_radial_jitter: 0.25,
            granule_angular_jitter: 0.25,
            granule_max_aspect: 1.8,
            granule_reflectance: [
                [0.45, 0.05, 0.04],
                [0.06, 0.30, 0.08],
                [0.04, 0.08, 0.40],
                [0.75, 0.75, 0.72],
            ],
            granule_brightness_jitter: 0.08,
            granule_chroma_jitter: 0.03,
            gloss: 0.0,
        }
    }
}

/// Smallest probability mass of the log-normal that the sieve grade must keep.
const MIN_SIEVE_MASS: f64 = 1e-3;

impl FloorRecipe {
    /// Checks every range; errors name the field (`floor.…`).
    pub fn validate(&self) -> Result<()> {
        for (c, v) in self.matrix_reflectance.iter().enumerate() {
            check_range(&format!("floor.matrix_reflectance[{c}]"), *v as f64, 0.0, 1.0)?;
        }
        check_range("floor.matrix_texture_contrast", self.matrix_texture_contrast as f64, 0.0, 1.0)?;
        check_range("floor.matrix_grain_size_m", self.matrix_grain_size_m, 1e-4, 2e-2)?;
        check_range("floor.matrix_fine_noise_ratio", self.matrix_fine_noise_ratio as f64, 0.0, 4.0)?;
        check_range("floor.matrix_fine_noise_scale_m", self.matrix_fine_noise_scale_m, 1e-5, 1e-2)?;
        check_range("floor.matrix_seam_darkening", self.matrix_seam_darkening as f64, 0.0, 5.0)?;
        check_range("floor.matrix_seam_width_m", self.matrix_seam_width_m, 0.0, 1e-3)?;
        check_range("floor.coloured_fraction", self.coloured_fraction, 0.0, 0.95)?;
        for (c, w) in self.colour_weights.iter().enumerate() {
            check_range(&format!("floor.colour_weights[{c}]"), *w, 0.0, 1e12)?;
        }
        if self.coloured_fraction > 0.0 && self.colour_weights.iter().sum::<f64>() <= 0.0 {
            return Err(SynthError::invalid(
                "floor.colour_weights",
                "must not all be 0 when floor.coloured_fraction > 0",
            ));
        }
        check_range("floor.granule_median_diameter_m", self.granule_median_diameter_m, 1e-4, 2e-2)?;
        check_range("floor.granule_diameter_log_sigma", self.granule_diameter_log_sigma, 0.01, 2.0)?;
        check_range("floor.granule_sieve_min_m", self.granule_sieve_min_m, 1e-4, 2e-2)?;
        check_range("floor.granule_sieve_max_m", self.granule_sieve_max_m, 1e-4, 2e-2)?;
        if self.granule_sieve_min_m >= self.granule_sieve_max_m {
            return Err(SynthError::invalid(
                "floor.granule_sieve_min_m",
                format!(
                    "must be below floor.granule_sieve_max_m ({}), got {}",
                    self.granule_sieve_max_m, self.granule_sieve_min_m
                ),
            ));
        }
        let sieve = distributions::SieveLogNormal::new(
            self.granule_median_diameter_m,
            self.granule_diameter_log_sigma,
            self.granule_sieve_min_m,
            self.granule_sieve_max_m,
        );
        if sieve.mass() < MIN_SIEVE_MASS {
            return Err(SynthError::invalid(
                "floor.granule_median_diameter_m",
                format!(
                    "the sieve grade [{}, {}] m keeps under {MIN_SIEVE_MASS} of the log-normal around {} m",
                    self.granule_sieve_min_m, self.granule_sieve_max_m, self.granule_median_diameter_m
                ),
            ));
        }
        check_range(
            "floor.granule_vertices_min",
            self.granule_vertices_min as f64,
            3.0,
            MAX_VERTICES as f64,
        )?;
        check_range(
            "floor.granule_vertices_max",
            self.granule_vertices_max as f64,
            self.granule_vertices_min as f64,
            MAX_VERTICES as f64,
        )?;
        check_range("floor.granule_radial_jitter", self.granule_radial_jitter, 0.0, 0.6)?;
        check_range("floor.granule_angular_jitter", self.granule_angular_jitter, 0.0, 0.45)?;
        if (1.0 + 2.0 * self.granule_angular_jitter) * 2.0 / self.granule_vertices_min as f64 > 1.0 {
            return Err(SynthError::invalid(
                "floor.granule_angular_jitter",
                format!(
                    "must keep every vertex gap below π: (1 + 2·{}) · 2π / {} > π",
                    self.granule_angular_jitter, self.granule_vertices_min
                ),
            ));
        }
        check_range("floor.granule_max_aspect", self.granule_max_aspect, 1.0, 4.0)?;
        for (k, rgb) in self.granule_reflectance.iter().enumerate() {
            for (c, v) in rgb.iter().enumerate() {
                check_range(&format!("floor.granule_reflectance[{k}][{c}]"), *v as f64, 0.0, 1.0)?;
            }
        }
        check_range("floor.granule_brightness_jitter", self.granule_brightness_jitter as f64, 0.0, 0.3)?;
        check_range("floor.granule_chroma_jitter", self.granule_chroma_jitter as f64, 0.0, 0.3)?;
        check_range("floor.gloss", self.gloss as f64, 0.0, 1.0)?;
        Ok(())
    }
}

/// The wear-and-dirt layer: the same floor "weeks later".
///
/// Dust and scratches lie on the matrix (granules stay clean, and both stay class
/// [`FloorClass::Black`]); faded granules lose saturation and brightness; missing granules are
/// gone from the reflectance, the masks and [`Floor::granules_in`]. Every surviving granule keeps
/// its id and geometry. [`WearRecipe::none`] (all amounts 0) leaves the floor bit-identical.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WearRecipe {
    /// Dust specks per square metre of floor. Default 4000 (about 5 per camera frame);
    /// in [0, 1e6].
    pub dust_density_per_m2: f64,
    /// Smallest dust speck radius, metres. Default 2.0e-5; in [1e-6, 1e-3].
    pub dust_radius_min_m: f64,
    /// Largest dust speck radius, metres. Default 1.0e-4; in [`dust_radius_min_m`, 1e-3].
    pub dust_radius_max_m: f64,
    /// Linear reflectance of dust (light grey). Default 0.30; in [0, 1].
    pub dust_reflectance: f32,
    /// Opacity of a dust speck. Default 0.7; in [0, 1].
    pub dust_opacity: f32,
    /// Scratches per square metre of floor. Default 60; in [0, 1e4].
    pub scratch_density_per_m2: f64,
    /// Shortest scratch, metres. Default 3.0e-3; in [0, 0.2].
    pub scratch_length_min_m: f64,
    /// Longest scratch, metres. Default 2.0e-2; in [`scratch_length_min_m`, 0.2].
    pub scratch_length_max_m: f64,
    /// Mean scratch width, metres (each varies by ±50 %). Default 4.0e-5; in [1e-6, 1e-3].
    pub scratch_width_m: f64,
    /// Linear reflectance of a scratch (lighter than the matrix). Default 0.12; in [0, 1].
    pub scratch_reflectance: f32,
    /// Opacity of a scratch. Default 0.6; in [0, 1].
    pub scratch_opacity: f32,
    /// Fraction of granules that are faded. Default 0.15; in [0, 1].
    pub faded_fraction: f64,
    /// Saturation lost by a faded granule (0 = none, 1 = grey). Default 0.4; in [0, 1].
    pub fade_saturation_loss: f32,
    /// Brightness lost by a faded granule, relative. Default 0.15; in [0, 1].
    pub fade_brightness_loss: f32,
    /// Fraction of granules that are missing (torn out). Default 0.02; in [0, 1].
    pub missing_fraction: f64,
}

impl Default for WearRecipe {
    fn default() -> Self {
        Self {
            dust_density_per_m2: 4000.0,
            dust_radius_min_m: 2.0e-5,
            dust_radius_max_m: 1.0e-4,
            dust_reflectance: 0.30,
            dust_opacity: 0.7,
            scratch_density_per_m2: 60.0,
            scratch_length_min_m: 3.0e-3,
            scratch_length_max_m: 2.0e-2,
            scratch_width_m: 4.0e-5,
            scratch_reflectance: 0.12,
            scratch_opacity: 0.6,
            faded_fraction: 0.15,
            fade_saturation_loss: 0.4,
            fade_brightness_loss: 0.15,
            missing_fraction: 0.02,
        }
    }
}

impl WearRecipe {
    /// No wear at all: every amount 0 (the other fields keep their defaults).
    pub fn none() -> Self {
        Self {
            dust_density_per_m2: 0.0,
            scratch_density_per_m2: 0.0,
            faded_fraction: 0.0,
            missing_fraction: 0.0,
            ..Self::default()
        }
    }

    /// Checks every range; errors name the field (`wear.…`).
    pub fn validate(&self) -> Result<()> {
        check_range("wear.dust_density_per_m2", self.dust_density_per_m2, 0.0, 1e6)?;
        check_range("wear.dust_radius_min_m", self.dust_radius_min_m, 1e-6, 1e-3)?;
        check_range("wear.dust_radius_max_m", self.dust_radius_max_m, self.dust_radius_min_m, 1e-3)?;
        check_range("wear.dust_reflectance", self.dust_reflectance as f64, 0.0, 1.0)?;
        check_range("wear.dust_opacity", self.dust_opacity as f64, 0.0, 1.0)?;
        check_range("wear.scratch_density_per_m2", self.scratch_density_per_m2, 0.0, 1e4)?;
        check_range("wear.scratch_length_min_m", self.scratch_length_min_m, 0.0, 0.2)?;
        check_range("wear.scratch_length_max_m", self.scratch_length_max_m, self.scratch_length_min_m, 0.2)?;
        check_range("wear.scratch_width_m", self.scratch_width_m, 1e-6, 1e-3)?;
        check_range("wear.scratch_reflectance", self.scratch_reflectance as f64, 0.0, 1.0)?;
        check_range("wear.scratch_opacity", self.scratch_opacity as f64, 0.0, 1.0)?;
        check_range("wear.faded_fraction", self.faded_fraction, 0.0, 1.0)?;
        check_range("wear.fade_saturation_loss", self.fade_saturation_loss as f64, 0.0, 1.0)?;
        check_range("wear.fade_brightness_loss", self.fade_brightness_loss as f64, 0.0, 1.0)?;
        check_range("wear.missing_fraction", self.missing_fraction, 0.0, 1.0)?;
        Ok(())
    }
}

/// One coloured granule with its exact geometry.
#[derive(Clone, Debug, PartialEq)]
pub struct Granule {
    /// Stable id, unique over the whole floor, never 0 (0 means "no granule").
    pub id: u64,
    /// Colour class (never [`FloorClass::Black`]).
    pub class: FloorClass,
    /// Exact area centroid in world metres.
    pub centroid_m: [f64; 2],
    /// Exact polygon area, square metres.
    pub area_m2: f64,
    /// Polygon vertices in world metres, counter-clockwise.
    pub vertices_m: Vec<[f64; 2]>,
    /// Linear RGB reflectance in [0, 1].
    pub reflectance: [f32; 3],
}

/// A point sample of the floor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FloorSample {
    /// Linear RGB reflectance in [0, 1].
    pub reflectance: [f32; 3],
    /// Class at the point.
    pub class: FloorClass,
    /// Granule id at the point, 0 on the matrix.
    pub granule_id: u64,
}

/// An axis-aligned raster window of the floor. Pixel (i, j) has its centre at
/// `origin_m + ((i + 0.5) * m_per_px, (j + 0.5) * m_per_px)`: columns go along world +x and
/// rows along world +y.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FloorWindow {
    /// World position of the window's lower-left corner, metres.
    pub origin_m: [f64; 2],
    /// Width, pixels.
    pub width_px: usize,
    /// Height, pixels.
    pub height_px: usize,
    /// Pixel size, metres (isotropic).
    pub m_per_px: f64,
}

/// A drawn window: reflectance, class and granule id per pixel, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct FloorRaster {
    /// The window drawn.
    pub window: FloorWindow,
    /// Linear RGB reflectance per pixel (area-averaged over the pixel).
    pub reflectance: Vec<[f32; 3]>,
    /// Class at the pixel centre, as `FloorClass as u8`.
    pub class: Vec<u8>,
    /// Granule id at the pixel centre, 0 on the matrix.
    pub granule_id: Vec<u64>,
}

/// A floor: a seed, a recipe, and optionally a wear layer.
///
/// Nothing is stored per area: every query draws the hashed cells it needs, so a floor of any
/// size (coordinates anywhere, negative included) costs O(1) memory, and any window is a pure
/// function of (seed, recipe, wear).
///
/// ```
/// use koala_synth::{Floor, FloorClass, FloorRecipe, FloorWindow, WearRecipe};
///
/// let floor = Floor::new(7, FloorRecipe::default())?;
/// let window = FloorWindow { origin_m: [100.0, -3.0], width_px: 200, height_px: 100, m_per_px: 5e-5 };
/// let raster = floor.render(&window);
/// // Labels are exact at pixel centres and agree with the point query.
/// let centre = [100.0 + 10.5 * 5e-5, -3.0 + 20.5 * 5e-5];
/// let s = floor.sample(centre);
/// assert_eq!(raster.granule_id[20 * 200 + 10], s.granule_id);
/// // "Weeks later": the same granules, minus the missing ones, plus dust and scratches.
/// let worn = floor.clone().with_wear(1, WearRecipe::default())?;
/// let before = floor.granules_in([100.0, -3.0], [100.01, -2.995]);
/// let after = worn.granules_in([100.0, -3.0], [100.01, -2.995]);
/// assert!(after.iter().all(|g| before.iter().any(|b| b.id == g.id && b.vertices_m == g.vertices_m)));
/// assert!(before.iter().all(|g| g.class != FloorClass::Black));
/// # Ok::<(), koala_synth::SynthError>(())
/// ```
#[derive(Clone, Debug)]
pub struct Floor {
    model: Model,
}

impl Floor {
    /// A floor from a seed and a validated recipe.
    pub fn new(seed: u64, recipe: FloorRecipe) -> Result<Self> {
        recipe.validate()?;
        Ok(Self { model: Model::new(seed, recipe) })
    }

    /// The same floor with a wear layer drawn from its own seed (replacing any earlier one).
    pub fn with_wear(mut self, wear_seed: u64, wear: WearRecipe) -> Result<Self> {
        wear.validate()?;
        let layer = wear::WearModel::new(wear_seed, wear);
        self.model.wear = if layer.is_noop() { None } else { Some(layer) };
        Ok(self)
    }

    /// The recipe.
    pub fn recipe(&self) -> &FloorRecipe {
        &self.model.recipe
    }

    /// The wear layer, if any (an all-zero layer counts as none).
    pub fn wear(&self) -> Option<&WearRecipe> {
        self.model.wear.as_ref().map(|w| &w.recipe)
    }

    /// The seed.
    pub fn seed(&self) -> u64 {
        self.model.seed
    }

    /// Density of granule seed points derived from the recipe (Boolean model), per m².
    pub fn granule_density_per_m2(&self) -> f64 {
        self.model.lambda_per_m2
    }

    /// Upper bound on the distance from a granule's seed point to any of its vertices, metres
    /// (the margin by which a window is grown to find its granules).
    pub fn max_granule_radius_m(&self) -> f64 {
        self.model.max_radius_m
    }

    /// Every granule that intersects the rectangle `[min_m, max_m]`, sorted by id.
    pub fn granules_in(&self, min_m: [f64; 2], max_m: [f64; 2]) -> Vec<Granule> {
        let lo = [min_m[0].min(max_m[0]), min_m[1].min(max_m[1])];
        let hi = [min_m[0].max(max_m[0]), min_m[1].max(max_m[1])];
        if !(lo[0].is_finite() && lo[1].is_finite() && hi[0].is_finite() && hi[1].is_finite()) {
            return Vec::new();
        }
        self.model
            .grains_near(lo, hi)
            .into_iter()
            .filter(|g| shape::intersects_rect(g.vertices(), lo, hi))
            .map(|g| {
                let (area_m2, centroid_m) = shape::area_centroid(g.vertices());
                Granule {
                    id: g.id,
                    class: g.class,
                    centroid_m,
                    area_m2,
                    vertices_m: g.vertices().to_vec(),
                    reflectance: g.reflectance,
                }
            })
            .collect()
    }

    /// Exact point query (reference path, slow): the highest-id granule containing the point,
    /// else the matrix (with its texture and wear marks) at the point, unaveraged.
    pub fn sample(&self, point_m: [f64; 2]) -> FloorSample {
        if !(point_m[0].is_finite() && point_m[1].is_finite()) {
            return FloorSample {
                reflectance: self.model.recipe.matrix_reflectance,
                class: FloorClass::Black,
                granule_id: 0,
            };
        }
        let (class, granule_id, reflectance) = raster::sample(&self.model, point_m);
        FloorSample { reflectance, class, granule_id }
    }

    /// Draws a window. Memory and time are O(window), never O(floor area).
    ///
    /// Reflectance is averaged over a 4×4 subsample grid per pixel for granules, dust and
    /// scratches (edges stay sharp: one pixel of anti-aliasing), and taken at the pixel centre
    /// for the smooth matrix texture. Class and granule id are exact at the pixel centre.
    /// Windows whose origins differ by whole pixels give bitwise-identical values at the same
    /// world pixel. A window with a non-finite or non-positive `m_per_px` or origin reads as
    /// plain matrix.
    pub fn render(&self, window: &FloorWindow) -> FloorRaster {
        raster::render(&self.model, window)
    }
}

#[cfg(test)]
mod tests;
