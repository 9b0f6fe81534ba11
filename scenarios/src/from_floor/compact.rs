//! A floor map written straight as a compact map (`koala map --from-floor --compact`): its
//! chunks of views rendered into a folder, then streamed into
//! [`koala_localize::write_streamed`], so that the map's f32 descriptors are never all in
//! memory (the 10 000 m² hall's are about 36 GB). The file's bytes are those of `koala map
//! compact` on the full floor map.

use std::path::{Path, PathBuf};

use koala_localize::{
    BatchFn, KeypointBatches, LocalizeError, MapConfig, MapInfo, MapKeypoint, Method, StreamedMap,
    compact_ivf_params, write_streamed,
};

use super::chunks::ChunkStore;
use super::plan::Plan;
use super::{FloorMapOptions, FloorProgress};
use crate::error::{Result, ScenarioError};
use crate::scenario::Scenario;

/// The chunks of a folder, in order, as keypoint batches.
struct StoredChunks<'a> {
    store: &'a ChunkStore,
    chunks: u64,
}

impl KeypointBatches for StoredChunks<'_> {
    fn for_each_batch(&self, each: &mut BatchFn<'_>) -> std::result::Result<(), LocalizeError> {
        let lost = |why: String| LocalizeError::map_file(self.store.dir(), why);
        for c in 0..self.chunks {
            let chunk =
                self.store.load(c).map_err(|e| lost(e.to_string()))?.ok_or_else(|| {
                    lost(format!("chunk {c} went missing while the compact map was written"))
                })?;
            let keypoints: Vec<MapKeypoint> = chunk
                .positions
                .iter()
                .map(|&p| MapKeypoint { position_in_world_m: p, member_count: 1, spread_m: 0.0 })
                .collect();
            each(&keypoints, &chunk.descriptors)?;
        }
        Ok(())
    }
}

/// Builds `method`'s floor map of the scenario (as [`super::build_floor_map`]) and writes it
/// to `out` as a compact map with the default index ([`compact_ivf_params`]). The chunks are
/// kept in `options.checkpoints` (a build that resumes), else in a temporary folder beside
/// `out`, removed at the end. `progress` follows the views ([`FloorProgress`]).
pub fn build_floor_compact(
    scenario: &Scenario,
    method: Method,
    options: &FloorMapOptions,
    out: &Path,
    progress: &(dyn Fn(FloorProgress) + Sync),
) -> Result<StreamedMap> {
    let mut maps = build_floor_compacts(scenario, &[method], options, &[out.to_owned()], progress)?;
    Ok(maps.pop().expect("one map a method"))
}

/// [`build_floor_compact`] for several methods in one pass (each view rendered once): method
/// `methods[i]`'s compact map is written to `outs[i]`, its chunks kept in
/// [`super::method_folder`] of `options.checkpoints` (or of a temporary folder beside the
/// first output).
pub fn build_floor_compacts(
    scenario: &Scenario,
    methods: &[Method],
    options: &FloorMapOptions,
    outs: &[PathBuf],
    progress: &(dyn Fn(FloorProgress) + Sync),
) -> Result<Vec<StreamedMap>> {
    assert_eq!(methods.len(), outs.len(), "one output a method");
    let plan = Plan::new(scenario, methods, options)?;
    let temporary = match &options.checkpoints {
        Some(_) => None,
        None => {
            let parent = outs
                .first()
                .and_then(|o| o.parent())
                .filter(|p| !p.as_os_str().is_empty())
                .unwrap_or(Path::new("."));
            let dir =
                tempfile::Builder::new().prefix(".koala-floor-chunks-").tempdir_in(parent).map_err(|e| {
                    ScenarioError::Output {
                        path: parent.to_owned(),
                        reason: format!("cannot make a chunk folder: {e}"),
                    }
                })?;
            Some(dir)
        }
    };
    let dir = options.checkpoints.as_deref().or(temporary.as_ref().map(|t| t.path())).expect("a folder");
    let stores = plan.stores(Some(dir))?;
    let all: Vec<u64> = (0..plan.chunks()).collect();
    let mut counts = vec![(0u64, 0u64); methods.len()];
    plan.for_chunks(&all, &stores, progress, |_, found| {
        for ((detected, kept), (chunk, _)) in counts.iter_mut().zip(found) {
            *detected += chunk.detected;
            *kept += chunk.positions.len() as u64;
        }
    })?;
    let mut written = Vec::with_capacity(methods.len());
    for (((extractor, store), &(detected, kept)), out) in
        plan.extractors.iter().zip(&stores).zip(&counts).zip(outs)
    {
        let info = MapInfo {
            method: extractor.method(),
            calibration: plan.cal.clone(),
            stats: plan.stats(detected, kept),
            config: MapConfig::default(),
            models: extractor.models(),
        };
        let store = store.as_ref().expect("a folder was given");
        let source = StoredChunks { store, chunks: plan.chunks() };
        written.push(write_streamed(&info, &source, compact_ivf_params(kept as usize), out).map_err(
            |e| ScenarioError::Localize {
                context: format!("compact floor map {}", out.display()),
                source: e,
            },
        )?);
    }
    Ok(written)
}
