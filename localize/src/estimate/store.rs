//! What a [`Localizer`](super::Localizer) searches: a full map with the kNN index its settings
//! build, or a compact map with the index stored in it.

use crate::calibration::PixelCalibration;
use crate::error::{LocalizeError, Result};
use crate::geometry::{IndexConfig, KnnIndex, MapIndex, Neighbor};
use crate::map::{CompactMap, Map};
use crate::method::Method;
use crate::types::DescriptorKind;

/// A map and its index.
pub(super) enum MapStore {
    /// A full map and the index `[estimate] index` chose for it.
    Full { map: Map, index: MapIndex },
    /// A compact map, its stored index probed `nprobe` lists a query.
    Compact { map: CompactMap, nprobe: usize },
}

impl MapStore {
    /// A full map with the index `config` builds. Errors: descriptors that do not match the
    /// keypoints or the method's kind (`map.descriptors.*`), an invalid index setting.
    pub(super) fn full(map: Map, config: &IndexConfig) -> Result<Self> {
        let kind = map.method.descriptor_kind();
        if map.descriptors.kind != kind {
            return Err(LocalizeError::invalid(
                "map.descriptors.kind",
                format!("{:?} does not belong to method `{}`", map.descriptors.kind, map.method),
            ));
        }
        let n = map.keypoints.len();
        if map.descriptors.data.len() != n * kind.dim() {
            return Err(LocalizeError::shape(
                "map.descriptors.data.len",
                n * kind.dim(),
                map.descriptors.data.len(),
            ));
        }
        let index = config.build(&map.descriptors.data, kind.dim())?;
        Ok(MapStore::Full { map, index })
    }

    /// A compact map with its stored index. `config` may only choose the probes: `auto`
    /// keeps the stored `nprobe`, `exact` probes every list (still on the i8 codes), and `ivf`
    /// must name the stored `nlist` (error `index.nlist` otherwise: the lists are in the file).
    pub(super) fn compact(map: CompactMap, config: &IndexConfig) -> Result<Self> {
        let index = map.index();
        let nprobe = match config {
            IndexConfig::Auto => index.nprobe(),
            IndexConfig::Exact => index.nlist().max(1),
            IndexConfig::Ivf(p) if p.nlist == index.params().nlist => p.nprobe.min(index.nlist()).max(1),
            IndexConfig::Ivf(p) => {
                return Err(LocalizeError::invalid(
                    "index.nlist",
                    format!(
                        "{}: the compact map's index has nlist {} built in; keep that nlist and set nprobe, use `auto` (`koala localize --index auto`) for its stored probes, or rebuild it with `koala map compact --nlist`",
                        p.nlist,
                        index.params().nlist
                    ),
                ));
            }
        };
        Ok(MapStore::Compact { map, nprobe })
    }

    pub(super) fn method(&self) -> Method {
        match self {
            MapStore::Full { map, .. } => map.method,
            MapStore::Compact { map, .. } => map.method,
        }
    }

    pub(super) fn calibration(&self) -> &PixelCalibration {
        match self {
            MapStore::Full { map, .. } => &map.calibration,
            MapStore::Compact { map, .. } => &map.calibration,
        }
    }

    pub(super) fn descriptor_kind(&self) -> DescriptorKind {
        self.method().descriptor_kind()
    }

    pub(super) fn len(&self) -> usize {
        match self {
            MapStore::Full { map, .. } => map.len(),
            MapStore::Compact { map, .. } => map.len(),
        }
    }

    /// The index actually searched: `Exact` or `Ivf` with the probes used.
    pub(super) fn index_config(&self) -> IndexConfig {
        match self {
            MapStore::Full { index, .. } => index.config(),
            MapStore::Compact { map, nprobe } => {
                IndexConfig::Ivf(crate::geometry::IvfParams { nprobe: *nprobe, ..map.index().params() })
            }
        }
    }

    /// The `k` nearest map rows of every query row.
    pub(super) fn search(&self, queries: &[f32], k: usize) -> Result<Vec<Vec<Neighbor>>> {
        match self {
            MapStore::Full { index, .. } => index.search(queries, k),
            MapStore::Compact { map, nprobe } => map.index().search_nprobe(queries, k, *nprobe),
        }
    }

    /// The world position of map row `j`.
    #[inline]
    pub(super) fn position(&self, j: usize) -> [f64; 2] {
        match self {
            MapStore::Full { map, .. } => map.keypoints[j].position_in_world_m,
            MapStore::Compact { map, .. } => map.position(j),
        }
    }
}
