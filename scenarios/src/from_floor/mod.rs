//! Maps straight from the floor model (`koala map --from-floor`): what a test bed can do and a
//! robot cannot, the map of a floor built without driving it.
//!
//! The region is tiled by a grid of cells, one view each. A cell is the part of a frame where
//! SEG keeps blob centres (at least [`PAPER_BORDER_MARGIN_PX`] inside the border), less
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
//! Determinism: a view's pose and noise stream depend on its index only, and the views are
//! rendered [`FRAMES_PER_TASK`] at a time with per-worker tile caches (which change speed,
//! never values), so the map's bytes do not depend on the thread count.

use std::path::{Path, PathBuf};

use koala_localize::geometry::normalize;
use koala_localize::seg::PAPER_BORDER_MARGIN_PX;
use koala_localize::{
    DescriptorSet, Extractor, ExtractorOptions, Map, MapConfig, MapKeypoint, MapSource, MapStats, Method,
    PixelCalibration, Pose2, RgbImageView,
};
use koala_synth::ConstantVelocity;
use koala_synth::camera::FrameRequest;
use koala_synth::rng::derive_seed;
use koala_synth::{RobotPose, dataset::RunKind};
use serde::Serialize;

use crate::error::{Result, ScenarioError};
use crate::localization::{localize_err, pixel_calibration};
use crate::render_pool::{FRAMES_PER_TASK, RenderPool};
use crate::scenario::{RunPath, Scenario};
use crate::synth::{Shard, World};

pub mod chunks;
mod compact;

pub use compact::build_floor_compact;

use chunks::{Chunk, ChunkKey, ChunkStore};

/// The fraction of SEG's kept area by which neighbouring views overlap.
pub const VIEW_OVERLAP: f64 = 0.1;
/// The most views one floor map may take.
pub const MAX_VIEWS: u64 = u32::MAX as u64;
/// Views rendered and extracted between two progress reports (and held in memory at once).
const VIEWS_PER_BATCH: usize = 4 * FRAMES_PER_TASK;

/// Views a chunk holds by default: the unit a build keeps and resumes from, and that shards
/// divide (about a minute of work on 2 cores).
pub const DEFAULT_VIEWS_PER_CHUNK: u64 = 1024;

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

/// The grid of views over a region.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViewGrid {
    /// The region, `[x_min, y_min, x_max, y_max]`, metres.
    pub region_m: [f64; 4],
    /// Cell size = step between view centres, metres.
    pub step_m: [f64; 2],
    /// Cells along x and y.
    pub cells: [u64; 2],
}

impl ViewGrid {
    /// The grid of `region_m` for frames of `cal` at heading 0. Errors name `--region`.
    pub fn new(region_m: [f64; 4], cal: &PixelCalibration) -> Result<Self> {
        let [x0, y0, x1, y1] = region_m;
        if !region_m.iter().all(|v| v.is_finite()) || x1 <= x0 || y1 <= y0 {
            return Err(ScenarioError::option(
                "--region",
                format!(
                    "{region_m:?} is not a rectangle x_min,y_min,x_max,y_max with finite corners, max > min"
                ),
            ));
        }
        let kept = |px: u32, m_per_px: f64| (f64::from(px) - 1.0 - 2.0 * PAPER_BORDER_MARGIN_PX) * m_per_px;
        let step_m = [
            kept(cal.width_px, cal.m_per_px_x) * (1.0 - VIEW_OVERLAP),
            kept(cal.height_px, cal.m_per_px_y) * (1.0 - VIEW_OVERLAP),
        ];
        if !(step_m[0] > 0.0 && step_m[1] > 0.0) {
            return Err(ScenarioError::option(
                "--from-floor",
                format!(
                    "a {}×{} px frame keeps no blob centres {PAPER_BORDER_MARGIN_PX} px inside its border",
                    cal.width_px, cal.height_px
                ),
            ));
        }
        let cells = [((x1 - x0) / step_m[0]).ceil() as u64, ((y1 - y0) / step_m[1]).ceil() as u64];
        if cells[0].saturating_mul(cells[1]) > MAX_VIEWS {
            return Err(ScenarioError::option(
                "--region",
                format!("{region_m:?} needs {} × {} views, more than {MAX_VIEWS}", cells[0], cells[1]),
            ));
        }
        Ok(Self { region_m, step_m, cells })
    }

    /// Views in all.
    pub fn views(&self) -> u64 {
        self.cells[0] * self.cells[1]
    }

    /// The cell of view `v` (row-major from `[x_min, y_min]`, along x first), clipped to the
    /// region: `[x_min, y_min, x_max, y_max]`, half-open on the max sides.
    pub fn cell(&self, v: u64) -> [f64; 4] {
        let (i, j) = ((v % self.cells[0]) as f64, (v / self.cells[0]) as f64);
        let [x0, y0, x1, y1] = self.region_m;
        let [sx, sy] = self.step_m;
        [x0 + i * sx, y0 + j * sy, (x0 + (i + 1.0) * sx).min(x1), (y0 + (j + 1.0) * sy).min(y1)]
    }

    /// `views` in the order to render them: column by column (x), each column's rows (y)
    /// upwards in even columns and downwards in odd ones. A chunk of views spans a few rows of
    /// the grid; rendered row by row, consecutive views share only the floor of a tenth of a
    /// view, while a column's views share their rows' tiles with the next column's.
    pub fn band_order(&self, views: &[u64]) -> Vec<u64> {
        let mut order = views.to_vec();
        let cols = self.cells[0];
        order.sort_by_key(|&v| {
            let (i, j) = (v % cols, v / cols);
            (i, if i % 2 == 0 { j as i64 } else { -(j as i64) })
        });
        order
    }

    /// The centre of view `v`'s full (unclipped) cell.
    pub fn centre(&self, v: u64) -> [f64; 2] {
        let (i, j) = ((v % self.cells[0]) as f64, (v / self.cells[0]) as f64);
        [self.region_m[0] + (i + 0.5) * self.step_m[0], self.region_m[1] + (j + 0.5) * self.step_m[1]]
    }
}

/// Whether `p` is in the half-open `cell`.
fn holds(cell: &[f64; 4], p: [f64; 2]) -> bool {
    p[0] >= cell[0] && p[0] < cell[2] && p[1] >= cell[1] && p[1] < cell[3]
}

/// The union of the scenario's mapping rectangles, or an error naming `--region`.
fn mapping_region(scenario: &Scenario) -> Result<([f64; 4], f64)> {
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

/// Everything the views need, prepared once.
struct Plan<'a> {
    scenario: &'a Scenario,
    world: World,
    floor: std::sync::Arc<koala_synth::Floor>,
    cal: PixelCalibration,
    grid: ViewGrid,
    extractor: Extractor,
    method: Method,
    heading_rad: f64,
    speed_m_s: f64,
    velocity_m_s: [f64; 2],
    /// The camera's pose at frame 0's time for a robot starting at the origin.
    offset: [f64; 3],
    /// Seconds between image rows (0 without the rolling shutter).
    line_s: f64,
    /// The image row exposed at the frame's time.
    centre_row: f64,
    views_per_chunk: u64,
}

impl<'a> Plan<'a> {
    fn new(scenario: &'a Scenario, method: Method, options: &FloorMapOptions) -> Result<Self> {
        let (mapped, speed_m_s) = mapping_region(scenario).or_else(|e| match options.region_m {
            // Without a mapping run the views are rendered at the paper's mapping speed.
            Some(r) => Ok((r, 0.2)),
            None => Err(e),
        })?;
        let region_m = options.region_m.unwrap_or(mapped);
        let world = World::new(scenario)?;
        let cal = pixel_calibration(&world.camera.calibration());
        let grid = ViewGrid::new(region_m, &cal)?;
        if options.views_per_chunk == 0 {
            return Err(ScenarioError::option("--views-per-chunk", "must be at least 1"));
        }
        let extractor = method
            .extractor_with(&cal, &options.extractor.clone().unwrap_or_default())
            .map_err(|e| localize_err(method.name(), e))?;
        // The floor of the first mapping run (its wear), else the scenario's first run's.
        let plans = scenario.runs()?;
        let floor = match plans.iter().find(|p| p.kind == RunKind::Mapping).or(plans.first()) {
            Some(plan) => world.floor_for(plan).clone(),
            None => return Err(ScenarioError::input(format!("scenario `{}`", scenario.name), "has no runs")),
        };
        let heading_rad = 0.0f64;
        let velocity_m_s = [speed_m_s * heading_rad.cos(), speed_m_s * heading_rad.sin()];
        let offset =
            world.camera.world_from_camera_at(&Self::motion_at([0.0, 0.0], heading_rad, velocity_m_s), 0);
        // With the rolling shutter, image row y is exposed `(y - row_c) · line` after the
        // frame's time (its centre row's): each keypoint is placed by the camera's pose at its
        // own row's time, which the test bed knows exactly (a frame-built map instead averages
        // the shear out over lanes driven both ways).
        let config = world.camera.config();
        let line_s = if config.effects.rolling_shutter { config.timing.line_time_s } else { 0.0 };
        let centre_row = cal.cy_px - 0.5;
        Ok(Self {
            scenario,
            world,
            floor,
            cal,
            grid,
            extractor,
            method,
            heading_rad,
            speed_m_s,
            velocity_m_s,
            offset,
            line_s,
            centre_row,
            views_per_chunk: options.views_per_chunk,
        })
    }

    fn motion_at(start: [f64; 2], heading_rad: f64, velocity_m_s: [f64; 2]) -> ConstantVelocity {
        ConstantVelocity {
            start: RobotPose::planar(start[0], start[1], heading_rad),
            velocity_m_s,
            yaw_rate_rad_s: 0.0,
            duration_s: 1e6,
        }
    }

    fn chunks(&self) -> u64 {
        self.grid.views().div_ceil(self.views_per_chunk)
    }

    fn key(&self) -> ChunkKey<'_> {
        ChunkKey {
            format: ChunkKey::format(),
            koala: env!("CARGO_PKG_VERSION"),
            scenario: self.scenario,
            method: self.method.name(),
            models: self.extractor.models(),
            backends: self.extractor.backends(),
            region_m: self.grid.region_m,
            view_step_m: self.grid.step_m,
            heading_rad: self.heading_rad,
            speed_m_s: self.speed_m_s,
            views_per_chunk: self.views_per_chunk,
        }
    }

    /// Renders and extracts chunk `c`'s views, keeping each view's keypoints in its cell.
    fn render_chunk(&self, c: u64, pool: &RenderPool<'_>, progress: &dyn Fn(u64)) -> Result<Chunk> {
        let dim = self.method.descriptor_kind().dim();
        let first = c * self.views_per_chunk;
        let views: Vec<u64> = (first..(first + self.views_per_chunk).min(self.grid.views())).collect();
        let camera = &self.world.camera;
        // Rendered a column of the chunk's rows at a time (see `ViewGrid::band_order`), so that
        // the tile caches keep the floor the next column's views share; kept in view order.
        let mut found = vec![None; views.len()];
        for batch in self.grid.band_order(&views).chunks(VIEWS_PER_BATCH) {
            let results = pool.map(batch, |cache, v| {
                let centre = self.grid.centre(v);
                let start = [centre[0] - self.offset[0], centre[1] - self.offset[1]];
                let motion = Self::motion_at(start, self.heading_rad, self.velocity_m_s);
                let request = FrameRequest {
                    index: 0,
                    noise_seed: derive_seed(self.scenario.seed, "floor-map-view-noise", &[v]),
                    labels: false,
                };
                let frame = camera.render(cache, &motion, &request);
                let view =
                    RgbImageView::new(frame.width_px, frame.height_px, &frame.rgb).ok_or_else(|| {
                        ScenarioError::input(
                            "floor map view",
                            "the camera's frame does not match its own size",
                        )
                    })?;
                let (kps, desc) =
                    self.extractor.extract(view).map_err(|e| localize_err(self.method.name(), e))?;
                let [x, y, yaw] = frame.world_from_camera;
                let pose = Pose2::new(nalgebra::Vector2::new(x, y), yaw);
                let cell = self.grid.cell(v);
                let mut kept = (Vec::new(), Vec::new());
                for (k, d) in kps.iter().zip(desc.data.chunks_exact(dim)) {
                    let pc = self.cal.pixel_to_camera([k.x_px as f64, k.y_px as f64]);
                    let p = pose * nalgebra::Point2::new(pc[0], pc[1]);
                    let dt = (k.y_px as f64 - self.centre_row) * self.line_s;
                    let p = [p.x + self.velocity_m_s[0] * dt, p.y + self.velocity_m_s[1] * dt];
                    if holds(&cell, p) {
                        kept.0.push(p);
                        kept.1.extend_from_slice(d);
                    }
                }
                Ok((kps.len() as u64, kept))
            })?;
            for (&v, r) in batch.iter().zip(results) {
                found[(v - first) as usize] = Some(r);
            }
            progress(batch.len() as u64);
        }
        let mut chunk = Chunk::default();
        for (n, (positions, mut d)) in found.into_iter().flatten() {
            chunk.detected += n;
            d.chunks_exact_mut(dim).for_each(normalize);
            chunk.positions.extend(positions);
            chunk.descriptors.extend(d);
        }
        Ok(chunk)
    }

    fn store(&self, dir: Option<&Path>) -> Result<Option<ChunkStore>> {
        dir.map(|d| ChunkStore::open(d, &self.key(), self.method.descriptor_kind().dim())).transpose()
    }

    /// Chunk `c`, read from `store` when kept there, else rendered (and kept).
    fn chunk(
        &self,
        c: u64,
        store: Option<&ChunkStore>,
        pool: &RenderPool<'_>,
        progress: &dyn Fn(u64),
    ) -> Result<(Chunk, bool)> {
        if let Some(found) = store.map(|s| s.load(c)).transpose()?.flatten() {
            progress(self.views_in(c));
            return Ok((found, true));
        }
        let chunk = self.render_chunk(c, pool, progress)?;
        if let Some(s) = store {
            s.save(c, &chunk)?;
        }
        Ok((chunk, false))
    }

    /// Chunks `chunks` in order, each read from `store` when kept there, else rendered (and
    /// kept), handed to `each` with whether it was kept. `progress(done, views)` follows the
    /// views of `chunks`.
    fn for_chunks(
        &self,
        chunks: &[u64],
        store: Option<&ChunkStore>,
        progress: &(dyn Fn(u64, u64) + Sync),
        mut each: impl FnMut(u64, Chunk, bool),
    ) -> Result<()> {
        let pool = RenderPool::new(&self.world.camera, &self.floor);
        let total: u64 = chunks.iter().map(|&c| self.views_in(c)).sum();
        let done = std::sync::atomic::AtomicU64::new(0);
        let step = |n: u64| progress(done.fetch_add(n, std::sync::atomic::Ordering::Relaxed) + n, total);
        progress(0, total);
        for &c in chunks {
            let (chunk, kept) = self.chunk(c, store, &pool, &step)?;
            each(c, chunk, kept);
        }
        Ok(())
    }

    /// The map's statistics: every view, the keypoints found in them, those kept.
    fn stats(&self, detected: u64, kept: u64) -> MapStats {
        MapStats {
            frames: self.grid.views(),
            keypoints: detected,
            clusters: kept,
            source: MapSource::Floor {
                region_m: self.grid.region_m,
                view_step_m: self.grid.step_m,
                heading_rad: self.heading_rad,
                speed_m_s: self.speed_m_s,
            },
        }
    }

    fn views_in(&self, c: u64) -> u64 {
        (self.grid.views() - c * self.views_per_chunk).min(self.views_per_chunk)
    }
}

/// Builds `method`'s map of the scenario's floor from rendered views (see the module docs).
/// With `options.checkpoints`, finished chunks of views are kept there and read back instead
/// of rendered again. `progress(done, views)` follows the views.
pub fn build_floor_map(
    scenario: &Scenario,
    method: Method,
    options: &FloorMapOptions,
    progress: &(dyn Fn(u64, u64) + Sync),
) -> Result<Map> {
    let plan = Plan::new(scenario, method, options)?;
    let store = plan.store(options.checkpoints.as_deref())?;
    let (mut keypoints, mut data, mut detected) = (Vec::new(), Vec::new(), 0u64);
    let all: Vec<u64> = (0..plan.chunks()).collect();
    plan.for_chunks(&all, store.as_ref(), progress, |_, chunk, _| {
        detected += chunk.detected;
        keypoints.extend(chunk.positions.into_iter().map(|p| MapKeypoint {
            position_in_world_m: p,
            member_count: 1,
            spread_m: 0.0,
        }));
        data.extend(chunk.descriptors);
    })?;
    let clusters = keypoints.len() as u64;
    Ok(Map {
        method,
        calibration: plan.cal.clone(),
        keypoints,
        descriptors: DescriptorSet { kind: method.descriptor_kind(), data },
        stats: plan.stats(detected, clusters),
        config: MapConfig::default(),
        models: plan.extractor.models(),
    })
}

/// What [`build_floor_shard`] did.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct FloorShardSummary {
    /// The shard's chunks rendered now.
    pub rendered: Vec<u64>,
    /// The shard's chunks found finished in the folder.
    pub kept: Vec<u64>,
    /// Chunks of the whole map.
    pub chunks: u64,
}

/// Shard `shard` of a floor map: chunks `c` with `c % count == index`, kept in `dir` (a chunk
/// already there is kept, not rendered again). [`build_floor_map`] with `dir` as its
/// checkpoints then assembles the map from every shard's chunks, the same bytes as one process.
pub fn build_floor_shard(
    scenario: &Scenario,
    method: Method,
    options: &FloorMapOptions,
    shard: Shard,
    dir: &Path,
    progress: &(dyn Fn(u64, u64) + Sync),
) -> Result<FloorShardSummary> {
    let plan = Plan::new(scenario, method, options)?;
    let store = plan.store(Some(dir))?.expect("a folder was given");
    let mine: Vec<u64> =
        (0..plan.chunks()).filter(|c| c % u64::from(shard.count) == u64::from(shard.index)).collect();
    let mut summary = FloorShardSummary { rendered: Vec::new(), kept: Vec::new(), chunks: plan.chunks() };
    plan.for_chunks(&mine, Some(&store), progress, |c, _, kept| {
        if kept { summary.kept.push(c) } else { summary.rendered.push(c) }
    })?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cells_partition_the_region() {
        let grid = ViewGrid::new([0.0, 0.0, 0.1, 0.05], &PixelCalibration::paper()).unwrap();
        // SEG keeps 503 × 351 px of a 632 × 480 frame: 39.4 × 20.5 mm, less a tenth.
        assert!((grid.step_m[0] - 503.0 * 0.0495 / 632.0 * 0.9).abs() < 1e-12, "{grid:?}");
        assert_eq!(grid.cells, [3, 3]);
        // Every point of the region is in exactly one cell, points outside in none.
        for (x, y) in [(0.0, 0.0), (0.0354, 0.0184), (0.0999, 0.0499), (0.05, 0.03), (0.0355, 0.01)] {
            let n = (0..grid.views()).filter(|&v| holds(&grid.cell(v), [x, y])).count();
            assert_eq!(n, 1, "({x}, {y})");
        }
        for (x, y) in [(0.1, 0.01), (-1e-9, 0.01), (0.05, 0.05)] {
            assert!((0..grid.views()).all(|v| !holds(&grid.cell(v), [x, y])), "({x}, {y})");
        }
        // A view's centre lies in its cell, and the last cell is clipped to the region.
        for v in 0..grid.views() {
            let c = grid.centre(v);
            assert!(c[0] >= grid.cell(v)[0] && c[1] >= grid.cell(v)[1]);
        }
        assert_eq!(grid.cell(8)[2], 0.1);
    }

    #[test]
    fn views_render_column_by_column_snaking_through_the_rows() {
        let grid = ViewGrid::new([0.0, 0.0, 0.1, 0.06], &PixelCalibration::paper()).unwrap();
        assert_eq!(grid.cells, [3, 4]);
        // Views 2..9: the end of row 0, rows 1 and 2, the start of row 3 would be 9.
        let order = grid.band_order(&(2..9).collect::<Vec<_>>());
        assert_eq!(order, vec![3, 6, 7, 4, 2, 5, 8]);
        let mut sorted = order.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (2..9).collect::<Vec<_>>(), "a permutation");
    }

    #[test]
    fn bad_regions_are_refused_naming_the_option() {
        let cal = PixelCalibration::paper();
        for r in [[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 1.0, f64::NAN], [1.0, 0.0, 0.0, 1.0]] {
            let e = ViewGrid::new(r, &cal).unwrap_err().to_string();
            assert!(e.contains("--region"), "{e}");
        }
        let e = ViewGrid::new([0.0, 0.0, 1e6, 1e6], &cal).unwrap_err().to_string();
        assert!(e.contains("views, more than"), "{e}");
    }
}
