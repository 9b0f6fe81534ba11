//! A read-only view of a block of cached tiles, and the camera's inner loop over it.
//!
//! The tile cache keeps each channel of every tile in one arena (a slot is a fixed-size range),
//! so a view is the three arenas plus, per tile of the block, its slot's offset. The inner loop
//! ([`add_samples`]) adds one bilinear sample per photosite of a stretch of a raw row; it has a
//! baseline copy here and an AVX2 copy with hardware gathers in [`gather`], and both give
//! the same bits.

mod gather;

use super::shape::floor_i64;

/// Where a view's tiles lie in the arenas: the texel grid a sample is looked up on.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ViewGeom {
    /// log2 of the tile side.
    pub(crate) shift: u32,
    /// Tile side − 1.
    pub(crate) mask: u32,
    /// Texels per tile row (tile side + the one-texel apron).
    pub(crate) stride: u32,
    /// Tiles per row of the block.
    pub(crate) gw: u32,
}

/// A read-only view of a block of cached tiles (see [`super::TileCache::view`]): bilinear
/// sampling without hashing or drawing, for the camera's inner loop.
pub struct TileView<'a> {
    pub(super) inv_m_per_px: f64,
    pub(super) geom: ViewGeom,
    /// First and last global texel (lower-left bilinear neighbour) the view covers.
    pub(super) k_min: [i64; 2],
    pub(super) k_max: [i64; 2],
    pub(super) tx0: i64,
    pub(super) ty0: i64,
    /// The cache's arena of each channel.
    pub(super) arenas: [&'a [f32]; 3],
    /// Arena offset of each tile of the block, row-major.
    pub(super) bases: Vec<u32>,
}

impl std::fmt::Debug for TileView<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TileView").field("k_min", &self.k_min).field("k_max", &self.k_max).finish()
    }
}

/// The arenas a Bayer row reads: one channel for its even photosites, one for its odd ones.
#[derive(Clone, Copy, Debug)]
pub struct BayerPlanes<'a> {
    even: &'a [f32],
    odd: &'a [f32],
}

/// A stretch of a Bayer row's rays split by photosite parity: `[x, y]` of the even photosites
/// and `[x, y]` of the odd ones (all four the same length).
#[derive(Clone, Copy, Debug)]
pub struct RowRays<'a> {
    /// x and y of the even photosites' rays.
    pub even: [&'a [f32]; 2],
    /// x and y of the odd photosites' rays.
    pub odd: [&'a [f32]; 2],
}

impl<'a> TileView<'a> {
    /// The arenas of channels `c_even` and `c_odd`, for [`Self::add_bayer_row_affine`] (one
    /// pair per Bayer row parity).
    pub fn bayer_planes(&self, c_even: usize, c_odd: usize) -> BayerPlanes<'a> {
        BayerPlanes { even: self.arenas[c_even.min(2)], odd: self.arenas[c_odd.min(2)] }
    }
}

impl TileView<'_> {
    /// Bilinearly interpolated linear reflectance of one channel (0 = R, 1 = G, 2 = B; larger
    /// values read B), bit for bit as [`super::TileCache::sample_channel`].
    #[inline(always)]
    pub fn sample_channel(&self, point_m: [f64; 2], channel: usize) -> f32 {
        let g = &self.geom;
        let u = point_m[0] * self.inv_m_per_px - 0.5;
        let v = point_m[1] * self.inv_m_per_px - 0.5;
        let (ku, kv) = (floor_i64(u), floor_i64(v));
        let (fx, fy) = ((u - ku as f64) as f32, (v - kv as f64) as f32);
        let ku = ku.clamp(self.k_min[0], self.k_max[0]);
        let kv = kv.clamp(self.k_min[1], self.k_max[1]);
        let cell =
            ((kv >> g.shift) - self.ty0) as usize * g.gw as usize + ((ku >> g.shift) - self.tx0) as usize;
        let index = self.bases[cell] as usize
            + (kv & i64::from(g.mask)) as usize * g.stride as usize
            + (ku & i64::from(g.mask)) as usize;
        bilinear(self.arenas[channel.min(2)], index, g.stride as usize, fx, fy)
    }

    /// Adds one sample to each photosite of (a stretch of) a Bayer row through an affine ray →
    /// texel map (see [`TexelAffine`]): the even photosites read `planes.even`, the odd ones
    /// `planes.odd`. Gives the same bits as [`super::TileCache::add_bayer_row_affine`] with this
    /// view's origin and span, on either copy of the loop.
    #[inline]
    pub fn add_bayer_row_affine(
        &self,
        rays: RowRays,
        acc_even: &mut [f32],
        acc_odd: &mut [f32],
        map: &TexelAffine,
        planes: &BayerPlanes,
    ) {
        let span = self.span();
        let g = &self.geom;
        gather::add_samples_best(rays.even, acc_even, map, span, g, &self.bases, planes.even);
        gather::add_samples_best(rays.odd, acc_odd, map, span, g, &self.bases, planes.odd);
    }

    /// Starts loading the texels [`Self::add_bayer_row_affine`] will read for these rays through
    /// `map` (a hint: it changes no result).
    #[inline]
    pub fn prefetch_bayer_row_affine(&self, rays: RowRays, map: &TexelAffine, planes: &BayerPlanes) {
        let span = self.span();
        let g = &self.geom;
        gather::prefetch_samples(rays.even, map, span, g, &self.bases, planes.even);
        gather::prefetch_samples(rays.odd, map, span, g, &self.bases, planes.odd);
    }

    /// First global texel of the view (the origin of its relative texel coordinates).
    pub fn origin(&self) -> [i64; 2] {
        self.k_min
    }

    /// Largest relative texel index along x and y (the clamp of [`TexelAffine::texel`]).
    pub fn span(&self) -> [f32; 2] {
        [(self.k_max[0] - self.k_min[0]) as f32, (self.k_max[1] - self.k_min[1]) as f32]
    }

    /// Bilinearly interpolated linear RGB reflectance, bit for bit as
    /// [`super::TileCache::sample_rgb`].
    #[inline(always)]
    pub fn sample_rgb(&self, point_m: [f64; 2]) -> [f32; 3] {
        [self.sample_channel(point_m, 0), self.sample_channel(point_m, 1), self.sample_channel(point_m, 2)]
    }
}

/// The baseline copy of the camera's inner loop: adds to each `acc[i]` the bilinear sample of
/// `plane` at the texel that `map` sends ray `(xs[i], ys[i])` to, clamped to `span`. `bases`
/// holds each tile's offset in `plane` ([`ViewGeom`] says how a texel finds its tile).
///
/// Every operation is one IEEE single-precision operation or an integer one, written in the
/// order the AVX2 copy ([`crate::simd`]) performs them, so both give the same bits. The
/// clamps of the tile and texel indices never bind for a view's own texels; they make every
/// read in bounds whatever the inputs.
#[inline(always)]
pub(crate) fn add_samples(
    rays: [&[f32]; 2],
    acc: &mut [f32],
    map: &TexelAffine,
    span: [f32; 2],
    g: &ViewGeom,
    bases: &[u32],
    plane: &[f32],
) {
    let (last_cell, last_index) = sample_limits(g, bases, plane);
    let a = &map.a;
    let stride = g.stride as usize;
    for ((&x, &y), acc) in rays[0].iter().zip(rays[1]).zip(acc.iter_mut()) {
        let u = min_ps(max_ps(a[0] * x + a[1] * y + a[2], 0.0), span[0]);
        let v = min_ps(max_ps(a[3] * x + a[4] * y + a[5], 0.0), span[1]);
        let (ku, kv) = (u as u32, v as u32);
        let (fx, fy) = (u - ku as f32, v - kv as f32);
        let cell = ((kv >> g.shift).wrapping_mul(g.gw).wrapping_add(ku >> g.shift)).min(last_cell);
        let index = bases[cell as usize]
            .wrapping_add((kv & g.mask).wrapping_mul(g.stride))
            .wrapping_add(ku & g.mask)
            .min(last_index) as usize;
        *acc +=
            lerp2(plane[index], plane[index + 1], plane[index + stride], plane[index + stride + 1], fx, fy);
    }
}

/// The largest tile index and texel index [`add_samples`] may read at (the lower-left
/// neighbour; the other three are `+1`, `+stride`, `+stride + 1`). `plane` and `bases` are never
/// empty for a view.
#[inline(always)]
pub(crate) fn sample_limits(g: &ViewGeom, bases: &[u32], plane: &[f32]) -> (u32, u32) {
    let last_cell = bases.len().saturating_sub(1) as u32;
    let last_index = plane.len().saturating_sub(g.stride as usize + 2) as u32;
    (last_cell, last_index)
}

/// `maxps` semantics: `a` if `a > b`, else `b` (so NaN gives `b`).
#[inline(always)]
fn max_ps(a: f32, b: f32) -> f32 {
    if a > b { a } else { b }
}

/// `minps` semantics: `a` if `a < b`, else `b` (so NaN gives `b`).
#[inline(always)]
fn min_ps(a: f32, b: f32) -> f32 {
    if a < b { a } else { b }
}

/// An affine map from a camera ray (x, y) to texel coordinates relative to an origin texel, in
/// f32: `u = a[0]·x + a[1]·y + a[2]`, `v = a[3]·x + a[4]·y + a[5]`, where texel `origin + k` has
/// its centre at `k`. The camera builds one per (raw row, time sample); f32 keeps the position
/// error near 10⁻⁴ texel over a frame's footprint and lets the inner loop run in single precision.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TexelAffine {
    /// The six coefficients, row-major.
    pub a: [f32; 6],
}

impl TexelAffine {
    /// The map of the floor-metre affine `p = m · (x, y, 1)` for texels of `m_per_px` relative to
    /// global texel `origin`.
    pub fn new(m: [[f64; 3]; 2], m_per_px: f64, origin: [i64; 2]) -> Self {
        let inv = 1.0 / m_per_px;
        let row = |r: [f64; 3], o: i64| [r[0] * inv, r[1] * inv, r[2] * inv - 0.5 - o as f64];
        let (x, y) = (row(m[0], origin[0]), row(m[1], origin[1]));
        Self { a: [x[0], x[1], x[2], y[0], y[1], y[2]].map(|v| v as f32) }
    }

    /// Relative texel of the lower-left bilinear neighbour of ray `q` and the fractions, with the
    /// coordinates clamped to `[0, span]` (as [`add_samples`] does).
    #[inline(always)]
    pub fn texel(&self, q: [f32; 2], span: [f32; 2]) -> (u32, u32, f32, f32) {
        let a = &self.a;
        let u = min_ps(max_ps(a[0] * q[0] + a[1] * q[1] + a[2], 0.0), span[0]);
        let v = min_ps(max_ps(a[3] * q[0] + a[4] * q[1] + a[5], 0.0), span[1]);
        // Non-negative, so truncation is the floor.
        let (ku, kv) = (u as u32, v as u32);
        (ku, kv, u - ku as f32, v - kv as f32)
    }
}

/// Bilinear interpolation of four texels: `v00`, `v10` on one row, `v01`, `v11` on the next.
#[inline(always)]
pub(super) fn lerp2(v00: f32, v10: f32, v01: f32, v11: f32, fx: f32, fy: f32) -> f32 {
    let a = v00 + (v10 - v00) * fx;
    let b = v01 + (v11 - v01) * fx;
    a + (b - a) * fy
}

/// Bilinear interpolation of a planar texel array.
#[inline]
pub(super) fn bilinear(plane: &[f32], index: usize, stride: usize, fx: f32, fy: f32) -> f32 {
    lerp2(plane[index], plane[index + 1], plane[index + stride], plane[index + stride + 1], fx, fy)
}
