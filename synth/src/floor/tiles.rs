//! The camera's hot path: a per-worker cache of fixed-resolution floor tiles.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};
use std::sync::Arc;

use rayon::prelude::*;

use super::shape::floor_i64;
use super::view::{RowRays, TexelAffine, TileView, ViewGeom, bilinear};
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
/// bilinear lookup never needs the neighbouring tile). Its reflectance lives in the cache's
/// arenas (one per channel, slot `s` at `s · stride²`); the tile holds its labels.
struct Tile {
    key: (i64, i64),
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
    /// Reflectance of every slot, one arena per channel (slot `s` at `s · stride²`).
    arenas: [Vec<f32>; 3],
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
            arenas: [Vec::new(), Vec::new(), Vec::new()],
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
        let drawn: Vec<(Tile, Vec<[f32; 3]>)> = missing.par_iter().map(|&key| self.draw(key)).collect();
        for (tile, reflectance) in drawn {
            self.insert(tile, &reflectance);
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
        let n = self.stride * self.stride;
        // The arena offsets are u32 (and the AVX2 gathers i32): far above any camera's cache.
        if self.arenas[0].len() > i32::MAX as usize {
            return None;
        }
        let mut bases = Vec::with_capacity(gw * gh);
        for ty in ty0..=ty1 {
            for tx in tx0..=tx1 {
                let &slot = self.index.get(&(tx, ty))?;
                bases.push((slot * n) as u32);
            }
        }
        Some(TileView {
            inv_m_per_px: self.inv_m_per_px,
            geom: ViewGeom { shift, mask: (t - 1) as u32, stride: self.stride as u32, gw: gw as u32 },
            k_min: [tx0 * t, ty0 * t],
            k_max: [(tx1 + 1) * t - 1, (ty1 + 1) * t - 1],
            tx0,
            ty0,
            arenas: [&self.arenas[0], &self.arenas[1], &self.arenas[2]],
            bases,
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
    #[allow(clippy::too_many_arguments)]
    pub fn add_bayer_row_affine(
        &mut self,
        rays: RowRays,
        acc_even: &mut [f32],
        acc_odd: &mut [f32],
        map: &TexelAffine,
        frame: ([i64; 2], [f32; 2]),
        c_even: usize,
        c_odd: usize,
    ) {
        for (xy, acc, c) in [(rays.even, acc_even, c_even), (rays.odd, acc_odd, c_odd)] {
            for ((&x, &y), a) in xy[0].iter().zip(xy[1]).zip(acc.iter_mut()) {
                *a += self.sample_texel_affine([x, y], map, frame, c);
            }
        }
    }

    /// One bilinear sample through an affine ray → texel map relative to `frame`'s origin.
    #[inline]
    fn sample_texel_affine(
        &mut self,
        q: [f32; 2],
        map: &TexelAffine,
        frame: ([i64; 2], [f32; 2]),
        c: usize,
    ) -> f32 {
        let (origin, span) = frame;
        let (ku, kv, fx, fy) = map.texel(q, span);
        let (slot, index) =
            self.texel(origin[0].saturating_add(i64::from(ku)), origin[1].saturating_add(i64::from(kv)));
        bilinear(self.plane(slot, c), index, self.stride, fx, fy)
    }

    /// Channel `c` (larger values read B) of the tile in `slot`.
    #[inline(always)]
    fn plane(&self, slot: usize, c: usize) -> &[f32] {
        let n = self.stride * self.stride;
        &self.arenas[c.min(2)][slot * n..(slot + 1) * n]
    }

    /// Bilinearly interpolated linear reflectance of one channel (0 = R, 1 = G, 2 = B; larger
    /// values read B).
    #[inline]
    pub fn sample_channel(&mut self, point_m: [f64; 2], channel: usize) -> f32 {
        let hit = self.locate(point_m);
        bilinear(self.plane(hit.slot, channel), hit.index, self.stride, hit.fx, hit.fy)
    }

    /// Bilinearly interpolated linear RGB reflectance.
    #[inline]
    pub fn sample_rgb(&mut self, point_m: [f64; 2]) -> [f32; 3] {
        let hit = self.locate(point_m);
        let s = self.stride;
        [0, 1, 2].map(|c| bilinear(self.plane(hit.slot, c), hit.index, s, hit.fx, hit.fy))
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
                let (tile, reflectance) = self.draw(key);
                self.insert(tile, &reflectance)
            }
        };
        self.tick += 1;
        self.slots[slot].last_used = self.tick;
        self.last_key = key;
        self.last_slot = slot;
        slot
    }

    /// Stores a drawn tile, evicting the least recently used one when full.
    fn insert(&mut self, mut tile: Tile, reflectance: &[[f32; 3]]) -> usize {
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
        let n = self.stride * self.stride;
        for (c, arena) in self.arenas.iter_mut().enumerate() {
            if arena.len() < (slot + 1) * n {
                arena.resize((slot + 1) * n, 0.0);
            }
            for (a, px) in arena[slot * n..(slot + 1) * n].iter_mut().zip(reflectance) {
                *a = px[c];
            }
        }
        slot
    }

    /// Draws one tile (with its apron) through `Floor::render`: the tile and its reflectance.
    fn draw(&self, key: (i64, i64)) -> (Tile, Vec<[f32; 3]>) {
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
        (Tile { key, label_index, labels, last_used: 0 }, raster.reflectance)
    }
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
