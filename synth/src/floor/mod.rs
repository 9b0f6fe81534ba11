//! Procedural RGBW granulate floor, drawn lazily and deterministically.
//!
//! CONTRACT (skeleton written by the lead; the floor owner fills in the bodies and may add
//! private items, fields and helper modules under `floor/`, but keeps these public signatures
//! so that `camera` and `scenarios` can build against them).

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::error::Result;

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
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FloorRecipe {}

impl Default for FloorRecipe {
    fn default() -> Self {
        unimplemented!()
    }
}

impl FloorRecipe {
    /// Checks every range; errors name the field (`floor.…`).
    pub fn validate(&self) -> Result<()> {
        unimplemented!()
    }
}

/// The wear-and-dirt layer: the same floor "weeks later".
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WearRecipe {}

impl Default for WearRecipe {
    fn default() -> Self {
        unimplemented!()
    }
}

impl WearRecipe {
    /// Checks every range; errors name the field (`wear.…`).
    pub fn validate(&self) -> Result<()> {
        unimplemented!()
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
#[derive(Clone, Debug)]
pub struct Floor {}

impl Floor {
    /// A floor from a seed and a validated recipe.
    pub fn new(_seed: u64, _recipe: FloorRecipe) -> Result<Self> {
        unimplemented!()
    }

    /// The same floor with a wear layer drawn from its own seed.
    pub fn with_wear(self, _wear_seed: u64, _wear: WearRecipe) -> Result<Self> {
        unimplemented!()
    }

    /// The recipe.
    pub fn recipe(&self) -> &FloorRecipe {
        unimplemented!()
    }

    /// Every granule that intersects the rectangle `[min_m, max_m]`, sorted by id.
    pub fn granules_in(&self, _min_m: [f64; 2], _max_m: [f64; 2]) -> Vec<Granule> {
        unimplemented!()
    }

    /// Exact point query (reference path, slow).
    pub fn sample(&self, _point_m: [f64; 2]) -> FloorSample {
        unimplemented!()
    }

    /// Draws a window. Memory and time are O(window), never O(floor area).
    pub fn render(&self, _window: &FloorWindow) -> FloorRaster {
        unimplemented!()
    }
}

/// A per-worker cache of fixed-resolution floor tiles, for fast repeated sampling by the camera.
/// Consecutive frames overlap by > 80 %, so most tiles are reused. Not shared between threads:
/// each worker owns one.
#[derive(Debug)]
pub struct TileCache {}

impl TileCache {
    /// A cache over `floor` with tiles of `tile_px`² texels at `m_per_px`, keeping at most
    /// `capacity_tiles` tiles.
    pub fn new(_floor: Arc<Floor>, _m_per_px: f64, _tile_px: usize, _capacity_tiles: usize) -> Self {
        unimplemented!()
    }

    /// Makes sure every tile that covers `[min_m, max_m]` is drawn, evicting the least recently
    /// used ones. After this, the `sample_*` calls inside the rectangle do not draw.
    pub fn prefetch(&mut self, _min_m: [f64; 2], _max_m: [f64; 2]) {
        unimplemented!()
    }

    /// Bilinearly interpolated linear reflectance of one channel (0 = R, 1 = G, 2 = B).
    pub fn sample_channel(&mut self, _point_m: [f64; 2], _channel: usize) -> f32 {
        unimplemented!()
    }

    /// Bilinearly interpolated linear RGB reflectance.
    pub fn sample_rgb(&mut self, _point_m: [f64; 2]) -> [f32; 3] {
        unimplemented!()
    }

    /// Nearest-texel class and granule id.
    pub fn sample_label(&mut self, _point_m: [f64; 2]) -> (FloorClass, u64) {
        unimplemented!()
    }

    /// Texel size, metres.
    pub fn m_per_px(&self) -> f64 {
        unimplemented!()
    }
}
