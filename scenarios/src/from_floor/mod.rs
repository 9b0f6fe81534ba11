//! Maps straight from the floor model (`koala map --from-floor`): what a test bed can do and a
//! robot cannot, the map of a floor built without driving it.
//!
//! The region is tiled by a grid of cells, one view each. A cell is the part of a frame where
//! SEG keeps blob centres (at least
//! [`PAPER_BORDER_MARGIN_PX`](koala_localize::seg::PAPER_BORDER_MARGIN_PX) inside the border), less
//! [`VIEW_OVERLAP`] of it, so neighbouring views overlap and a keypoint at a cell's edge is
//! still well inside its view. Every view is rendered by the scenario's own camera with every
//! effect on, moving along its heading at the first mapping run's speed (so its motion blur is
//! a mapping frame's), and the method's real extractor (SEG and SIM, or SIFT) runs on it. A
//! view keeps the keypoints whose world position lies in its own cell (half-open, so the cells
//! partition the region): each floor point is kept from exactly one view, and each kept
//! keypoint becomes one map point of one member, placed by the view's exact pose at the time
//! its image row was exposed (the rolling shutter's shear taken out). Nothing is clustered:
//! there is one observation of each point.
//!
//! A frame-built map sees a point in many frames and keeps only points seen at least four times
//! (the paper's clustering); a floor map keeps every detection, so it has more points, and its
//! descriptors are single observations. `docs/from-floor-maps.md` compares the two on
//! `paper-4m2-s2`. The map records its source ([`MapSource::Floor`]), and `koala localize` and
//! the reports name it.
//!
//! Several methods build their maps in one pass ([`build_floor_maps`], `koala map --from-floor
//! --method seg-sim-1,seg-sim-2,seg-sim-3`): each view is rendered once and SEG or SIFT
//! detection runs once for the methods that share it, and each method's map is the same bytes
//! as its build alone ([`plan`]).
//!
//! Determinism: a view's pose and noise stream depend on its index only, and the views are
//! rendered a grid column at a time, each worker along its own strip of columns with its own
//! tile cache (which changes speed, never values; [`strips`]), so the map's bytes do not
//! depend on the thread count.

use std::path::{Path, PathBuf};

use koala_localize::{DescriptorSet, ExtractorOptions, Map, MapConfig, MapKeypoint, Method};
use koala_synth::dataset::RunKind;
use serde::Serialize;

use crate::error::{Result, ScenarioError};
use crate::scenario::{RunPath, Scenario};
use crate::synth::Shard;

mod audit;
pub mod chunks;
mod compact;
mod grid;
mod plan;
mod strips;

pub use compact::{build_floor_compact, build_floor_compacts};
pub use grid::ViewGrid;
pub use plan::method_folder;

use plan::Plan;

/// The fraction of SEG's kept area by which neighbouring views overlap.
pub const VIEW_OVERLAP: f64 = 0.1;
/// The most views one floor map may take.
pub const MAX_VIEWS: u64 = u32::MAX as u64;

/// Views a chunk holds by default: the unit a build keeps and resumes from, and that shards
/// divide (about a minute of work on 2 cores).
pub const DEFAULT_VIEWS_PER_CHUNK: u64 = 1024;

/// Where a floor-map build stands, for its progress display: handed to the build's `progress`
/// callback as views are done.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FloorProgress {
    /// Views done so far: rendered and extracted now, or read back from kept chunks.
    pub done: u64,
    /// Of `done`, the views read back from chunks kept from before (nothing rendered), so a
    /// rate and an ETA can count only the views rendered now.
    pub kept: u64,
    /// Views in chunks that every method had kept when the build started: what this build
    /// resumes from (known before the first view; `kept` reaches it as they are read back).
    pub resumed: u64,
    /// Views of the whole build (of the shard's chunks, for a shard).
    pub total: u64,
    /// Floor tiles drawn so far for the views rendered now (`done - kept` of them). Tiles a
    /// view tell how well the render order reuses them: the least is the view step's area
    /// over a tile's (about 11.7 with the paper's camera).
    pub tiles_drawn: u64,
}

/// What to build.
#[derive(Clone, Debug)]
pub struct FloorMapOptions {
    /// The region to map, world metres `[x_min, y_min, x_max, y_max]`; `None`: the union of
    /// the scenario's mapping rectangles.
    pub region_m: Option<[f64; 4]>,
    /// Where the models are and how they run; `None`: [`ExtractorOptions::default`].
    pub extractor: Option<ExtractorOptions>,
    /// A folder that keeps finished chunks of views ([`chunks`]), for a build that resumes.
    pub checkpoints: Option<PathBuf>,
    /// Views a chunk holds (≥ 1; part of the checkpoints' key).
    pub views_per_chunk: u64,
}

impl Default for FloorMapOptions {
    fn default() -> Self {
        Self { region_m: None, extractor: None, checkpoints: None, views_per_chunk: DEFAULT_VIEWS_PER_CHUNK }
    }
}

/// The union of the scenario's mapping rectangles, or an error naming `--region`.
pub(crate) fn mapping_region(scenario: &Scenario) -> Result<([f64; 4], f64)> {
    let mut region: Option<[f64; 4]> = None;
    let mut speed = None;
    for plan in scenario.runs()? {
        if let (RunKind::Mapping, RunPath::Mapping(spec)) = (plan.kind, &plan.path) {
            let r =
                region.get_or_insert([f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY]);
            *r = [
                r[0].min(spec.min_m[0]),
                r[1].min(spec.min_m[1]),
                r[2].max(spec.max_m[0]),
                r[3].max(spec.max_m[1]),
            ];
            speed.get_or_insert(spec.speed_m_s);
        }
    }
    match (region, speed) {
        (Some(r), Some(s)) => Ok((r, s)),
        _ => Err(ScenarioError::option(
            "--region",
            format!("scenario `{}` has no mapping run to take the region from; give --region", scenario.name),
        )),
    }
}

/// Builds `method`'s map of the scenario's floor from rendered views (see the module docs).
/// With `options.checkpoints`, finished chunks of views are kept there and read back instead
/// of rendered again. `progress` follows the views ([`FloorProgress`]).
pub fn build_floor_map(
    scenario: &Scenario,
    method: Method,
    options: &FloorMapOptions,
    progress: &(dyn Fn(FloorProgress) + Sync),
) -> Result<Map> {
    let mut maps = build_floor_maps(scenario, &[method], options, progress)?;
    Ok(maps.pop().expect("one map a method"))
}

/// [`build_floor_map`] for several methods in one pass: each view rendered once, one map a
/// method in the order of `methods`, each the same bytes as its own build. With
/// `options.checkpoints`, each method's chunks are kept in [`method_folder`].
pub fn build_floor_maps(
    scenario: &Scenario,
    methods: &[Method],
    options: &FloorMapOptions,
    progress: &(dyn Fn(FloorProgress) + Sync),
) -> Result<Vec<Map>> {
    let plan = Plan::new(scenario, methods, options)?;
    let stores = plan.stores(options.checkpoints.as_deref())?;
    let mut parts: Vec<(Vec<MapKeypoint>, Vec<f32>, u64)> = vec![Default::default(); methods.len()];
    let all: Vec<u64> = (0..plan.chunks()).collect();
    plan.for_chunks(&all, &stores, progress, |_, found| {
        for ((keypoints, data, detected), (chunk, _)) in parts.iter_mut().zip(found) {
            *detected += chunk.detected;
            keypoints.extend(chunk.positions.into_iter().map(|p| MapKeypoint {
                position_in_world_m: p,
                member_count: 1,
                spread_m: 0.0,
            }));
            data.extend(chunk.descriptors);
        }
    })?;
    Ok(parts
        .into_iter()
        .zip(&plan.extractors)
        .map(|((keypoints, data, detected), extractor)| {
            let method = extractor.method();
            let clusters = keypoints.len() as u64;
            Map {
                method,
                calibration: plan.cal.clone(),
                keypoints,
                descriptors: DescriptorSet { kind: method.descriptor_kind(), data },
                stats: plan.stats(detected, clusters),
                config: MapConfig::default(),
                models: extractor.models(),
            }
        })
        .collect())
}

/// What [`build_floor_shard`] did.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct FloorShardSummary {
    /// The shard's chunks rendered now (for at least one of the methods).
    pub rendered: Vec<u64>,
    /// The shard's chunks found finished in the folder (for every method).
    pub kept: Vec<u64>,
    /// Chunks of the whole map.
    pub chunks: u64,
}

/// Shard `shard` of the floor maps of `methods`: chunks `c` with `c % count == index`, kept in
/// `dir` (each method's in [`method_folder`]; a chunk already there is kept, not rendered
/// again). [`build_floor_maps`] with `dir` as its checkpoints then assembles the maps from
/// every shard's chunks, the same bytes as one process.
pub fn build_floor_shard(
    scenario: &Scenario,
    methods: &[Method],
    options: &FloorMapOptions,
    shard: Shard,
    dir: &Path,
    progress: &(dyn Fn(FloorProgress) + Sync),
) -> Result<FloorShardSummary> {
    let plan = Plan::new(scenario, methods, options)?;
    let stores = plan.stores(Some(dir))?;
    let mine: Vec<u64> =
        (0..plan.chunks()).filter(|c| c % u64::from(shard.count) == u64::from(shard.index)).collect();
    let mut summary = FloorShardSummary { rendered: Vec::new(), kept: Vec::new(), chunks: plan.chunks() };
    plan.for_chunks(&mine, &stores, progress, |c, found| {
        if found.iter().all(|(_, kept)| *kept) { summary.kept.push(c) } else { summary.rendered.push(c) }
    })?;
    Ok(summary)
}
