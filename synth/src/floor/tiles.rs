//! The camera's hot path: a per-worker cache of fixed-resolution floor tiles.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};
use std::sync::Arc;

use rayon::prelude::*;

use super::shape::floor_i64;
use super::{Floor, FloorClass, FloorWindow};
use crate::rng::mix64;

/// A fast hasher for tile keys (SipHash is needlessly slow for two trusted integers).
#[derive(Default)]
struct KeyHasher(u64);

impl Hasher for KeyHasher {
    fn finish(&self) -> u64 {
        mix64(self.0)
    }

    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 ^ b as u64).wrapping_mul(0x0100_0000_01b3);
        }
    }

    fn write_i64(&mut self, v: i64) {
        self.0 = mix64(self.0 ^ v as u64);
    }
}

type TileIndex = HashMap<(i64, i64), usize, BuildHasherDefault<KeyHasher>>;

/// Smallest tile side, texels.
const MIN_TILE_PX: usize = 8;
/// Largest tile side, texels.
const MAX_TILE_PX: usize = 4096;
/// Texel size used when the caller passes a non-finite or non-positive one, metres.
const FALLBACK_M_PER_PX: f64 = 30e-6;
/// Key of "no tile".
const NO_KEY: (i64, i64) = (i64::MIN, i64::MIN);

/// One tile: `tile_px + 1` texels per side (a one-texel apron on the +x and +y sides, so that a
/// bilinear lookup never needs the neighbouring tile), planar reflectance and labels.
struct Tile {
    key: (i64, i64),
    planes: [Vec<f32>; 3],
    /// Index into `labels` per texel.
    label_index: Vec<u16>,
    /// (class, granule id) of each distinct label of the tile; entry 0 is the matrix.
    labels: Vec<(FloorClass, u64)>,
    last_used: u64,
}

/// A per-worker cache of fixed-resolution floor tiles, for fast repeated sampling by the camera.
/// Consecutive frames overlap by > 80 %, so most tiles are reused. Not shared between threads:
/// each worker owns one.
///
/// Texel `(i, j)` of the global grid has its centre at `((i + 0.5), (j + 0.5)) · m_per_px`, as in
/// [`FloorWindow`]; tile `(tx, ty)` holds texels `tx · tile_px ..= (tx + 1) · tile_px` (the last one
/// is the apron). Tiles are drawn by [`Floor::render`] on windows aligned to that grid, so a
/// texel equals the pixel of any grid-aligned `render` bit for bit.
pub struct TileCache {
    floor: Arc<Floor>,
    m_per_px: f64,
    inv_m_per_px: f64,
    tile_px: usize,
    stride: usize,
    capacity: usize,
    slots: Vec<Tile>,
    index: TileIndex,
    last_key: (i64, i64),
    last_slot: usize,
    /// First global texel of the last tile used.
    last_base: (i64, i64),
    tick: u64,
    tiles_drawn: u64,
}

impl std::fmt::Debug for TileCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TileCache")
            .field("m_per_px", &self.m_per_px)
            .field("tile_px", &self.tile_px)
            .field("capacity", &self.capacity)
            .field("tiles", &self.slots.len())
            .field("tiles_drawn", &self.tiles_drawn)
            .finish_non_exhaustive()
    }
}

/// Where a point falls: slot, texel index of the lower-left bilinear neighbour, fractions.
struct Hit {
    slot: usize,
    index: usize,
    fx: f32,
    fy: f32,
}

impl TileCache {
    /// A cache over `floor` with tiles of `tile_px`² texels at `m_per_px`, keeping at most
    /// `capacity_tiles` tiles.
    ///
    /// Out-of-range arguments are clamped, never refused: `tile_px` to [8, 4096],
    /// `capacity_tiles` to at least 1, and a non-finite or non-positive `m_per_px` becomes 30 µm.
    pub fn new(floor: Arc<Floor>, m_per_px: f64, tile_px: usize, capacity_tiles: usize) -> Self {
        let m_per_px = if m_per_px.is_finite() && m_per_px > 0.0 { m_per_px } else { FALLBACK_M_PER_PX };
        let tile_px = tile_px.clamp(MIN_TILE_PX, MAX_TILE_PX);
        Self {
            floor,
            m_per_px,
            inv_m_per_px: 1.0 / m_per_px,
            tile_px,
            stride: tile_px + 1,
            capacity: capacity_tiles.max(1),
            slots: Vec::new(),
            index: TileIndex::default(),
            last_key: NO_KEY,
            last_slot: 0,
            last_base: (0, 0),
            tick: 0,
            tiles_drawn: 0,
        }
    }

    /// Makes sure every tile that covers `[min_m, max_m]` is drawn, evicting the least recently
    /// used ones. After this, the `sample_*` calls inside the rectangle do not draw (as long as
    /// the rectangle needs no more tiles than the capacity). Missing tiles are drawn in parallel.
    pub fn prefetch(&mut self, min_m: [f64; 2], max_m: [f64; 2]) {
        let t = self.tile_px as i64;
        let lo = [self.texel_floor(min_m[0] - self.m_per_px), self.texel_floor(min_m[1] - self.m_per_px)];
        let hi = [self.texel_floor(max_m[0] + self.m_per_px), self.texel_floor(max_m[1] + self.m_per_px)];
        let (tx0, tx1) = (lo[0].div_euclid(t), hi[0].div_euclid(t));
        let (ty0, ty1) = (lo[1].div_euclid(t), hi[1].div_euclid(t));
        let mut wanted = Vec::new();
        'rows: for ty in ty0..=ty1 {
            for tx in tx0..=tx1 {
                if wanted.len() >= self.capacity {
                    break 'rows;
                }
                wanted.push((tx, ty));
            }
        }
        // Stamp the tiles already present so that they are not evicted below.
        for key in &wanted {
            if let Some(&slot) = self.index.get(key) {
                self.tick += 1;
                self.slots[slot].last_used = self.tick;
            }
        }
        let missing: Vec<(i64, i64)> =
            wanted.iter().copied().filter(|k| !self.index.contains_key(k)).collect();
        let drawn: Vec<Tile> = missing.par_iter().map(|&key| self.draw(key)).collect();
        for tile in drawn {
            self.insert(tile);
        }
    }

    /// A read-only view of the tiles covering `[min_m, max_m]` for fast batched sampling (no
    /// hashing, no drawing: each point finds its tile through a small grid). `None` when some of
    /// those tiles are not cached (call [`TileCache::prefetch`] on the same rectangle first; it
    /// can only fail when the rectangle needs more tiles than the capacity) or when the tile side
    /// is not a power of two. Inside the rectangle the view returns the same bits as
    /// [`TileCache::sample_channel`]; points outside it are clamped to its border texels.
    pub fn view(&self, min_m: [f64; 2], max_m: [f64; 2]) -> Option<TileView<'_>> {
        if !self.tile_px.is_power_of_two() {
            return None;
        }
        let shift = self.tile_px.trailing_zeros();
        let t = self.tile_px as i64;
        let [tx0, tx1, ty0, ty1] = self.tile_block(min_m, max_m);
        let gw = usize::try_from(tx1.checked_sub(tx0)?.checked_add(1)?).ok()?;
        let gh = usize::try_from(ty1.checked_sub(ty0)?.checked_add(1)?).ok()?;
        if gw.checked_mul(gh)? > self.capacity {
            return None;
        }
        let mut grid = Vec::with_capacity(gw * gh);
        for ty in ty0..=ty1 {
            for tx in tx0..=tx1 {
                let &slot = self.index.get(&(tx, ty))?;
                let planes = &self.slots[slot].planes;
                grid.push([planes[0].as_slice(), planes[1].as_slice(), planes[2].as_slice()]);
            }
        }
        Some(TileView {
            inv_m_per_px: self.inv_m_per_px,
            shift,
            mask: t - 1,
            stride: self.stride,
            k_min: [tx0 * t, ty0 * t],
            k_max: [(tx1 + 1) * t - 1, (ty1 + 1) * t - 1],
            tx0,
            ty0,
            gw,
            grid,
        })
    }

    /// The origin and span a [`TileView`] of `[min_m, max_m]` has (see [`TileView::origin`] and
    /// [`TileView::span`]), whether or not the view can be formed.
    pub fn view_frame(&self, min_m: [f64; 2], max_m: [f64; 2]) -> ([i64; 2], [f32; 2]) {
        let t = self.tile_px as i64;
        let [tx0, tx1, ty0, ty1] = self.tile_block(min_m, max_m);
        let k_min = [tx0.saturating_mul(t), ty0.saturating_mul(t)];
        let k_max = [
            tx1.saturating_add(1).saturating_mul(t).saturating_sub(1),
            ty1.saturating_add(1).saturating_mul(t).saturating_sub(1),
        ];
        (k_min, [k_max[0].saturating_sub(k_min[0]) as f32, k_max[1].saturating_sub(k_min[1]) as f32])
    }

    /// The tiles `[tx0, tx1, ty0, ty1]` (inclusive) covering `[min_m, max_m]` with a one-texel
    /// margin: the block of [`Self::view`] and [`Self::view_frame`].
    fn tile_block(&self, min_m: [f64; 2], max_m: [f64; 2]) -> [i64; 4] {
        let t = self.tile_px as i64;
        let lo = [self.texel_floor(min_m[0] - self.m_per_px), self.texel_floor(min_m[1] - self.m_per_px)];
        let hi = [self.texel_floor(max_m[0] + self.m_per_px), self.texel_floor(max_m[1] + self.m_per_px)];
        [lo[0].div_euclid(t), hi[0].div_euclid(t), lo[1].div_euclid(t), hi[1].div_euclid(t)]
    }

    /// [`TileView::add_bayer_row_affine`] through the cache (drawing tiles as needed), for a
    /// footprint whose tiles do not fit the cache at once; same bits for the same origin and span.
    pub fn add_bayer_row_affine(
        &mut self,
        rays: &[[f32; 2]],
        acc: &mut [f32],
        map: &TexelAffine,
        frame: ([i64; 2], [f32; 2]),
        c_even: usize,
        c_odd: usize,
    ) {
        let (origin, span) = frame;
        for (q, a) in rays.chunks_exact(2).zip(acc.chunks_exact_mut(2)) {
            for (k, c) in [(0, c_even), (1, c_odd)] {
                let (ku, kv, fx, fy) = map.texel(q[k], span);
                let (slot, index) = self
                    .texel(origin[0].saturating_add(i64::from(ku)), origin[1].saturating_add(i64::from(kv)));
                a[k] += bilinear(&self.slots[slot].planes[c.min(2)], index, self.stride, fx, fy);
            }
        }
    }

    /// Bilinearly interpolated linear reflectance of one channel (0 = R, 1 = G, 2 = B; larger
    /// values read B).
    #[inline]
    pub fn sample_channel(&mut self, point_m: [f64; 2], channel: usize) -> f32 {
        let hit = self.locate(point_m);
        let plane = &self.slots[hit.slot].planes[channel.min(2)];
        bilinear(plane, hit.index, self.stride, hit.fx, hit.fy)
    }

    /// Bilinearly interpolated linear RGB reflectance.
    #[inline]
    pub fn sample_rgb(&mut self, point_m: [f64; 2]) -> [f32; 3] {
        let hit = self.locate(point_m);
        let tile = &self.slots[hit.slot];
        let s = self.stride;
        [
            bilinear(&tile.planes[0], hit.index, s, hit.fx, hit.fy),
            bilinear(&tile.planes[1], hit.index, s, hit.fx, hit.fy),
            bilinear(&tile.planes[2], hit.index, s, hit.fx, hit.fy),
        ]
    }

    /// Nearest-texel class and granule id (the texel that contains the point).
    pub fn sample_label(&mut self, point_m: [f64; 2]) -> (FloorClass, u64) {
        let kx = self.texel_floor(point_m[0]);
        let ky = self.texel_floor(point_m[1]);
        let (slot, index) = self.texel(kx, ky);
        let tile = &self.slots[slot];
        tile.labels[tile.label_index[index] as usize]
    }

    /// The floor this cache draws from (e.g. for `floor().recipe().gloss`).
    pub fn floor(&self) -> &Arc<Floor> {
        &self.floor
    }

    /// Texel size, metres.
    pub fn m_per_px(&self) -> f64 {
        self.m_per_px
    }

    /// Tile side, texels (without the apron).
    pub fn tile_px(&self) -> usize {
        self.tile_px
    }

    /// How many tiles this cache has drawn so far (a measure of its hit rate).
    pub fn tiles_drawn(&self) -> u64 {
        self.tiles_drawn
    }

    #[inline]
    fn texel_floor(&self, x_m: f64) -> i64 {
        floor_i64(x_m * self.inv_m_per_px)
    }

    #[inline]
    fn locate(&mut self, p: [f64; 2]) -> Hit {
        let u = p[0] * self.inv_m_per_px - 0.5;
        let v = p[1] * self.inv_m_per_px - 0.5;
        let (ku, kv) = (floor_i64(u), floor_i64(v));
        let (slot, index) = self.texel(ku, kv);
        Hit { slot, index, fx: (u - ku as f64) as f32, fy: (v - kv as f64) as f32 }
    }

    /// Slot and in-tile index of global texel `(kx, ky)`.
    #[inline]
    fn texel(&mut self, kx: i64, ky: i64) -> (usize, usize) {
        // Fast path: inside the last tile used (no division, no hashing).
        let dx = kx.wrapping_sub(self.last_base.0) as u64;
        let dy = ky.wrapping_sub(self.last_base.1) as u64;
        let t = self.tile_px as u64;
        if dx < t && dy < t && self.last_key != NO_KEY {
            return (self.last_slot, dy as usize * self.stride + dx as usize);
        }
        self.texel_slow(kx, ky)
    }

    #[cold]
    fn texel_slow(&mut self, kx: i64, ky: i64) -> (usize, usize) {
        let t = self.tile_px as i64;
        let key = (kx.div_euclid(t), ky.div_euclid(t));
        let lx = kx.rem_euclid(t) as usize;
        let ly = ky.rem_euclid(t) as usize;
        let slot = if key == self.last_key { self.last_slot } else { self.slot_for(key) };
        self.last_base = (kx.wrapping_sub(lx as i64), ky.wrapping_sub(ly as i64));
        (slot, ly * self.stride + lx)
    }

    /// The slot of a tile, drawing it if needed; also the new fast-path tile.
    fn slot_for(&mut self, key: (i64, i64)) -> usize {
        let slot = match self.index.get(&key) {
            Some(&slot) => slot,
            None => {
                let tile = self.draw(key);
                self.insert(tile)
            }
        };
        self.tick += 1;
        self.slots[slot].last_used = self.tick;
        self.last_key = key;
        self.last_slot = slot;
        slot
    }

    /// Stores a drawn tile, evicting the least recently used one when full.
    fn insert(&mut self, mut tile: Tile) -> usize {
        self.tick += 1;
        tile.last_used = self.tick;
        self.tiles_drawn += 1;
        let slot = if self.slots.len() < self.capacity {
            self.slots.push(tile);
            self.slots.len() - 1
        } else {
            let mut victim = 0;
            for (i, s) in self.slots.iter().enumerate() {
                if s.last_used < self.slots[victim].last_used {
                    victim = i;
                }
            }
            let old = std::mem::replace(&mut self.slots[victim], tile);
            self.index.remove(&old.key);
            if self.last_key == old.key {
                self.last_key = NO_KEY;
            }
            victim
        };
        self.index.insert(self.slots[slot].key, slot);
        slot
    }

    /// Draws one tile (with its apron) through `Floor::render`.
    fn draw(&self, key: (i64, i64)) -> Tile {
        let t = self.tile_px as i64;
        let origin =
            [key.0.saturating_mul(t) as f64 * self.m_per_px, key.1.saturating_mul(t) as f64 * self.m_per_px];
        let window = FloorWindow {
            origin_m: origin,
            width_px: self.stride,
            height_px: self.stride,
            m_per_px: self.m_per_px,
        };
        let raster = self.floor.render(&window);
        let n = self.stride * self.stride;
        let mut planes = [Vec::with_capacity(n), Vec::with_capacity(n), Vec::with_capacity(n)];
        for px in &raster.reflectance {
            planes[0].push(px[0]);
            planes[1].push(px[1]);
            planes[2].push(px[2]);
        }
        let mut labels: Vec<(FloorClass, u64)> = vec![(FloorClass::Black, 0)];
        let mut label_index = Vec::with_capacity(n);
        let mut last = (0u64, 0u16);
        for (&class, &id) in raster.class.iter().zip(&raster.granule_id) {
            let index = if id == 0 {
                0
            } else if id == last.0 {
                last.1
            } else {
                let found = labels.iter().position(|&(_, g)| g == id);
                let i = match found {
                    Some(i) => i,
                    None if labels.len() < u16::MAX as usize => {
                        labels.push((class_from_u8(class), id));
                        labels.len() - 1
                    }
                    // More than 65 534 granules in one tile: the rest read as matrix.
                    None => 0,
                } as u16;
                last = (id, i);
                i
            };
            label_index.push(index);
        }
        Tile { key, planes, label_index, labels, last_used: 0 }
    }
}

/// A read-only view of a block of cached tiles (see [`TileCache::view`]): bilinear sampling
/// without hashing or drawing, for the camera's inner loop.
pub struct TileView<'a> {
    inv_m_per_px: f64,
    shift: u32,
    mask: i64,
    stride: usize,
    /// First and last global texel (lower-left bilinear neighbour) the view covers.
    k_min: [i64; 2],
    k_max: [i64; 2],
    tx0: i64,
    ty0: i64,
    gw: usize,
    /// Planes of each tile, row-major over the block.
    grid: Vec<[&'a [f32]; 3]>,
}

impl std::fmt::Debug for TileView<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TileView").field("k_min", &self.k_min).field("k_max", &self.k_max).finish()
    }
}

impl<'a> TileView<'a> {
    /// The planes of channels `c_even` and `c_odd` of every tile of the view, for
    /// [`Self::add_bayer_row_affine`] (one pair per Bayer row parity, built once per frame).
    pub fn bayer_planes(&self, c_even: usize, c_odd: usize) -> BayerPlanes<'a> {
        let (even, odd) =
            self.grid.iter().map(|planes| (planes[c_even.min(2)], planes[c_odd.min(2)])).unzip();
        BayerPlanes { even, odd }
    }
}

impl TileView<'_> {
    /// Bilinearly interpolated linear reflectance of one channel (0 = R, 1 = G, 2 = B; larger
    /// values read B), bit for bit as [`TileCache::sample_channel`].
    #[inline(always)]
    pub fn sample_channel(&self, point_m: [f64; 2], channel: usize) -> f32 {
        let u = point_m[0] * self.inv_m_per_px - 0.5;
        let v = point_m[1] * self.inv_m_per_px - 0.5;
        let (ku, kv) = (floor_i64(u), floor_i64(v));
        let (fx, fy) = ((u - ku as f64) as f32, (v - kv as f64) as f32);
        let ku = ku.clamp(self.k_min[0], self.k_max[0]);
        let kv = kv.clamp(self.k_min[1], self.k_max[1]);
        let cell =
            ((kv >> self.shift) - self.ty0) as usize * self.gw + ((ku >> self.shift) - self.tx0) as usize;
        let index = (kv & self.mask) as usize * self.stride + (ku & self.mask) as usize;
        bilinear(self.grid[cell][channel.min(2)], index, self.stride, fx, fy)
    }

    /// Adds one sample to each photosite pair of (a stretch of) a Bayer row through an affine
    /// ray → texel map (see [`TexelAffine`]): the even rays read `planes.even`, the odd ones
    /// `planes.odd`. Gives the same bits as [`TileCache::add_bayer_row_affine`] with this view's
    /// origin and span.
    #[inline]
    pub fn add_bayer_row_affine(
        &self,
        rays: &[[f32; 2]],
        acc: &mut [f32],
        map: &TexelAffine,
        planes: &BayerPlanes,
    ) {
        let span = self.span();
        for (q, a) in rays.chunks_exact(2).zip(acc.chunks_exact_mut(2)) {
            a[0] += self.sample_in(&planes.even, map, span, q[0]);
            a[1] += self.sample_in(&planes.odd, map, span, q[1]);
        }
    }

    /// One bilinear sample in one plane per tile (`planes`) through `map`, clamped to `span`.
    #[inline(always)]
    fn sample_in(&self, planes: &[&[f32]], map: &TexelAffine, span: [f32; 2], q: [f32; 2]) -> f32 {
        let (shift, mask, stride) = (self.shift, self.mask as u32, self.stride);
        let (ku, kv, fx, fy) = map.texel(q, span);
        let cell = (kv >> shift) as usize * self.gw + (ku >> shift) as usize;
        let index = (kv & mask) as usize * stride + (ku & mask) as usize;
        let Some(plane) = planes.get(cell) else { return 0.0 };
        let (Some(top), Some(bottom)) =
            (plane.get(index..index + 2), plane.get(index + stride..index + stride + 2))
        else {
            return 0.0;
        };
        lerp2(top[0], top[1], bottom[0], bottom[1], fx, fy)
    }

    /// First global texel of the view (the origin of its relative texel coordinates).
    pub fn origin(&self) -> [i64; 2] {
        self.k_min
    }

    /// Largest relative texel index along x and y (the clamp of [`TexelAffine::texel`]).
    pub fn span(&self) -> [f32; 2] {
        [(self.k_max[0] - self.k_min[0]) as f32, (self.k_max[1] - self.k_min[1]) as f32]
    }

    /// Bilinearly interpolated linear RGB reflectance, bit for bit as [`TileCache::sample_rgb`].
    #[inline(always)]
    pub fn sample_rgb(&self, point_m: [f64; 2]) -> [f32; 3] {
        [self.sample_channel(point_m, 0), self.sample_channel(point_m, 1), self.sample_channel(point_m, 2)]
    }
}

/// One plane per tile of a [`TileView`] for the even and for the odd photosites of a Bayer row.
#[derive(Debug)]
pub struct BayerPlanes<'a> {
    even: Vec<&'a [f32]>,
    odd: Vec<&'a [f32]>,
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
    /// coordinates clamped to `[0, span]`.
    #[inline(always)]
    pub fn texel(&self, q: [f32; 2], span: [f32; 2]) -> (u32, u32, f32, f32) {
        let a = &self.a;
        let u = (a[0] * q[0] + a[1] * q[1] + a[2]).clamp(0.0, span[0]);
        let v = (a[3] * q[0] + a[4] * q[1] + a[5]).clamp(0.0, span[1]);
        // Non-negative, so truncation is the floor.
        let (ku, kv) = (u as u32, v as u32);
        (ku, kv, u - ku as f32, v - kv as f32)
    }
}

/// Bilinear interpolation of four texels: `v00`, `v10` on one row, `v01`, `v11` on the next.
#[inline(always)]
fn lerp2(v00: f32, v10: f32, v01: f32, v11: f32, fx: f32, fy: f32) -> f32 {
    let a = v00 + (v10 - v00) * fx;
    let b = v01 + (v11 - v01) * fx;
    a + (b - a) * fy
}

/// Bilinear interpolation of a planar texel array.
#[inline]
fn bilinear(plane: &[f32], index: usize, stride: usize, fx: f32, fy: f32) -> f32 {
    lerp2(plane[index], plane[index + 1], plane[index + stride], plane[index + stride + 1], fx, fy)
}

/// The class of a `FloorClass as u8` (unknown values read as black).
pub(super) fn class_from_u8(v: u8) -> FloorClass {
    match v {
        1 => FloorClass::Red,
        2 => FloorClass::Green,
        3 => FloorClass::Blue,
        4 => FloorClass::White,
        _ => FloorClass::Black,
    }
}
