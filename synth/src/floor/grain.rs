//! A granule as the floor model draws it, and the walk over the hashed cells that granules,
//! dust and scratches are seeded in: shared by the model (`model.rs`) and its wear (`wear.rs`).

use super::FloorClass;
use super::shape::MAX_VERTICES;

/// One coloured granule (internal form: fixed-size vertex array, bounding box).
#[derive(Clone, Debug)]
pub(super) struct Grain {
    pub id: u64,
    pub class: FloorClass,
    pub reflectance: [f32; 3],
    pub n: usize,
    pub v: [[f64; 2]; MAX_VERTICES],
    pub min: [f64; 2],
    pub max: [f64; 2],
    /// The seed point (inside the granule's cell); read by the tests of the radius bound.
    #[cfg_attr(not(test), allow(dead_code))]
    pub seed_m: [f64; 2],
}

impl Grain {
    #[inline]
    pub fn vertices(&self) -> &[[f64; 2]] {
        &self.v[..self.n]
    }
}

/// Calls `f(ix, iy)` for every cell of side `cell_m` whose seed points can reach
/// `[min, max]` grown by `margin_m`, row-major.
pub(super) fn for_cells(
    min: [f64; 2],
    max: [f64; 2],
    margin_m: f64,
    cell_m: f64,
    mut f: impl FnMut(i64, i64),
) {
    let ix0 = ((min[0] - margin_m) / cell_m).floor() as i64;
    let ix1 = ((max[0] + margin_m) / cell_m).floor() as i64;
    let iy0 = ((min[1] - margin_m) / cell_m).floor() as i64;
    let iy1 = ((max[1] + margin_m) / cell_m).floor() as i64;
    let mut iy = iy0;
    while iy <= iy1 {
        let mut ix = ix0;
        while ix <= ix1 {
            f(ix, iy);
            ix = match ix.checked_add(1) {
                Some(v) => v,
                None => break,
            };
        }
        iy = match iy.checked_add(1) {
            Some(v) => v,
            None => break,
        };
    }
}
