//! The compact map: what a localizer needs of a [`Map`] and nothing else, in about 50 bytes a
//! keypoint, memory-mapped when opened so that a map larger than RAM still queries, with its
//! kNN index stored in the file so that it queries at once.
//!
//! A keypoint keeps its position (f32 offsets from a f64 origin: 12 µm steps at 100 m), its
//! member count and its spread (f32); its descriptor becomes one signed byte a component, in
//! the IVF-SQ8 lists of the index ([`crate::geometry::Codes::I8`]), and the f32 descriptors are
//! not kept. A query's candidates are therefore re-ranked by their decoded codes (renormalised),
//! not by exact scores, so a compact map's neighbours can differ from the full map's IVF-SQ8 ones where two
//! candidates' scores differ by less than the quantisation; `docs/compact-maps.md` has the
//! measured recall and TSR.
//!
//! It is a map for localizing: shards are merged, and maps compared, in the full format
//! ([`Map`]), and [`CompactMap::from_map`] makes the compact one from it. The layout is in
//! [`CompactMap::save`].

mod file;
mod stream;
#[cfg(test)]
mod tests;

use std::path::Path;

use super::{Map, MapConfig, MapKeypoint, MapStats};
use crate::calibration::PixelCalibration;
use crate::error::{LocalizeError, Result};
use crate::geometry::{Codes, IvfIndex, IvfParams, auto_ivf_params};
use crate::mapped::Slab;
use crate::method::{Method, ModelStamp};

pub use file::COMPACT_MAP_FILE_VERSION;
pub use stream::{BatchFn, KeypointBatches, MapInfo, StreamedMap, write_streamed};

/// The codes of a compact map's index when [`CompactMap::from_map`] is asked for f32.
pub const COMPACT_CODES: Codes = Codes::I8;
/// Probes of a compact map's index at least ([`compact_ivf_params`]).
pub const COMPACT_MIN_NPROBE: usize = 64;
/// A compact map's index probes at least one list in this many ([`compact_ivf_params`]).
pub const COMPACT_NPROBE_DIVISOR: usize = 48;

/// The index a compact map of `rows` keypoints gets by default: `nlist = round(2 √rows)` (as
/// [`crate::geometry::auto_ivf_params`]), i8 codes, and `nprobe = max(64, ⌈nlist / 48⌉)` (at
/// most `nlist`), which scales the probes with the lists: the auto setting's fixed 24 probes
/// fall to recall@20 0.857 at 5·10⁶ SIM-3 rows; 64 of 1057 lists give 0.970 at 279 483 real
/// rows and 96 of 4472 give 0.957 at 5·10⁶, where these give 94 (`docs/compact-maps.md`).
pub fn compact_ivf_params(rows: usize) -> IvfParams {
    let nlist = auto_ivf_params(rows).nlist;
    IvfParams::new(nlist, compact_nprobe(nlist)).with_codes(Codes::I8)
}

/// The probes a compact map's index of `nlist` lists gets by default: `max(64, ⌈nlist / 48⌉)`,
/// at most `nlist`.
pub fn compact_nprobe(nlist: usize) -> usize {
    COMPACT_MIN_NPROBE.max(nlist.div_ceil(COMPACT_NPROBE_DIVISOR)).min(nlist)
}

/// A map for localizing only, compact and memory-mapped (see the module docs).
#[derive(Clone, Debug)]
pub struct CompactMap {
    /// The method that built it.
    pub method: Method,
    /// Calibration of the mapping images.
    pub calibration: PixelCalibration,
    /// Build statistics of the full map.
    pub stats: MapStats,
    /// The settings the full map was built with.
    pub config: MapConfig,
    /// The models its method ran (as [`Map::models`]).
    pub models: Vec<ModelStamp>,
    /// Positions are offsets from this, metres.
    origin_m: [f64; 2],
    /// x, y offsets from the origin per keypoint, metres.
    positions: Slab<f32>,
    member_count: Slab<u32>,
    spread_m: Slab<f32>,
    /// IVF-SQ8 over the descriptors, without f32 rows.
    index: IvfIndex,
}

impl CompactMap {
    /// The compact form of `map`, its index built with `params` (`codes` i8 or pq4; f32
    /// becomes [`COMPACT_CODES`]; [`compact_ivf_params`] is the default). The keypoints keep
    /// their order. Errors: invalid `params`, a map whose descriptors do not match its
    /// keypoints.
    pub fn from_map(map: &Map, params: IvfParams) -> Result<Self> {
        let n = map.keypoints.len();
        let dim = map.descriptors.kind.dim();
        if map.descriptors.data.len() != n * dim {
            return Err(LocalizeError::shape(
                "map.descriptors.data.len",
                n * dim,
                map.descriptors.data.len(),
            ));
        }
        let codes = if params.codes == Codes::F32 { COMPACT_CODES } else { params.codes };
        let mut index = IvfIndex::new(&map.descriptors.data, dim, params.with_codes(codes))?;
        index.drop_rows();
        let origin_m = if n == 0 {
            [0.0, 0.0]
        } else {
            let min = |a: usize| {
                map.keypoints.iter().map(|k| k.position_in_world_m[a]).fold(f64::INFINITY, f64::min)
            };
            [min(0), min(1)]
        };
        let positions: Vec<f32> = map
            .keypoints
            .iter()
            .flat_map(|k| {
                [
                    (k.position_in_world_m[0] - origin_m[0]) as f32,
                    (k.position_in_world_m[1] - origin_m[1]) as f32,
                ]
            })
            .collect();
        if !origin_m.iter().all(|v| v.is_finite()) || !positions.iter().all(|v| v.is_finite()) {
            return Err(LocalizeError::invalid("map.keypoints", "a position is not finite"));
        }
        Ok(Self {
            method: map.method,
            calibration: map.calibration.clone(),
            stats: map.stats.clone(),
            config: map.config.clone(),
            models: map.models.clone(),
            origin_m,
            positions: positions.into(),
            member_count: map.keypoints.iter().map(|k| k.member_count).collect::<Vec<_>>().into(),
            spread_m: map.keypoints.iter().map(|k| k.spread_m as f32).collect::<Vec<_>>().into(),
            index,
        })
    }

    /// Saves atomically, streaming (a temporary file beside `path`, synced, renamed over it).
    /// Format version 2, little-endian; every section starts at a multiple of 64 bytes (zero
    /// padding before it), so that an opened file's sections are read in place:
    ///
    /// | bytes | content |
    /// |---|---|
    /// | 8 | magic `KOALAMAP` |
    /// | 4 | format version, u32 (2) |
    /// | 8 | header length H, u64 |
    /// | H | JSON header: method, descriptor kind, dimension, calibration, keypoint count n, stats, map config, models, origin, the index's settings, lists L and slots S |
    /// | 8 n | positions: f32 x, y offsets from the origin |
    /// | 4 n | member counts, u32 |
    /// | 4 n | spreads, f32 metres |
    /// | 4 L·dim | unit centroids, f32, row-major |
    /// | 8 (L + 1) | list starts (slots), u64 |
    /// | 4 dim | the codes' inverse scales, f32 |
    /// | 4 S | row of every slot, u32 (`u32::MAX` for padding) |
    /// | S·dim' | codes, i8, in tiles of 32 slots by pairs of dimensions (dim' = dim rounded up to even) |
    /// | 32 | SHA-256 of every byte before it |
    pub fn save(&self, path: &Path) -> Result<()> {
        file::save(self, path)
    }

    /// Opens a compact map file memory-mapped: its sections are read where they lie, so only
    /// the pages a query touches need RAM. Checks what [`Map::load`] checks (magic, version,
    /// header, sizes, SHA-256 of every byte, finite values) and that the index's parts fit
    /// together; errors are [`LocalizeError::MapFile`] naming the file and the fault.
    pub fn open(path: &Path) -> Result<Self> {
        file::open(path)
    }

    /// Number of map keypoints.
    pub fn len(&self) -> usize {
        self.member_count.len()
    }

    /// True when the map holds no keypoint.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The world position of keypoint `i`, metres (panics when `i ≥ len`, as a slice).
    #[inline]
    pub fn position(&self, i: usize) -> [f64; 2] {
        let p = &self.positions[2 * i..2 * i + 2];
        [self.origin_m[0] + f64::from(p[0]), self.origin_m[1] + f64::from(p[1])]
    }

    /// Keypoint `i` as the full map's type (position, member count, spread).
    pub fn keypoint(&self, i: usize) -> MapKeypoint {
        MapKeypoint {
            position_in_world_m: self.position(i),
            member_count: self.member_count[i],
            spread_m: f64::from(self.spread_m[i]),
        }
    }

    /// The stored index (IVF-SQ8 without f32 rows).
    pub fn index(&self) -> &IvfIndex {
        &self.index
    }

    /// Whether the data lives in a memory-mapped file ([`CompactMap::open`]).
    pub fn is_mapped(&self) -> bool {
        self.positions.is_mapped()
    }

    /// The size of the file [`CompactMap::save`] writes, bytes.
    pub fn file_bytes(&self) -> Result<u64> {
        file::file_len(self)
    }
}

/// A map file of either format: the full map ([`Map`], version 1) or a compact one
/// ([`CompactMap`], version 2).
#[derive(Clone, Debug)]
pub enum AnyMap {
    /// A full map.
    Full(Box<Map>),
    /// A compact map (memory-mapped).
    Compact(Box<CompactMap>),
}

impl AnyMap {
    /// Opens a map file of either format (by its version). Errors as [`Map::load`] and
    /// [`CompactMap::open`].
    pub fn open(path: &Path) -> Result<Self> {
        if file::is_compact(path)? {
            CompactMap::open(path).map(|m| AnyMap::Compact(Box::new(m)))
        } else {
            Map::load(path).map(|m| AnyMap::Full(Box::new(m)))
        }
    }

    /// [`AnyMap::open`], then refuses a map built with another method than `method`
    /// ([`LocalizeError::MethodMismatch`]).
    pub fn open_for(path: &Path, method: Method) -> Result<Self> {
        let map = Self::open(path)?;
        if map.method() != method {
            return Err(LocalizeError::MethodMismatch {
                path: path.to_path_buf(),
                expected: method.name().to_owned(),
                found: map.method().name().to_owned(),
            });
        }
        Ok(map)
    }

    /// The method that built it.
    pub fn method(&self) -> Method {
        match self {
            AnyMap::Full(m) => m.method,
            AnyMap::Compact(m) => m.method,
        }
    }

    /// Calibration of the mapping images.
    pub fn calibration(&self) -> &PixelCalibration {
        match self {
            AnyMap::Full(m) => &m.calibration,
            AnyMap::Compact(m) => &m.calibration,
        }
    }
}
