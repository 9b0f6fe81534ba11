//! One floor-map build, prepared once: the world, the grid of views, the camera motion of a
//! view, and one extractor per method. Each view is rendered once and every method that still
//! needs its chunk extracts from it ([`Extractor::extract_many`], which runs a SEG network or a
//! SIFT detection once for all the methods that share it), so several maps cost one rendering.
//! Each method's chunks are kept in its own folder under its own key, so a method's map is the
//! same bytes whether it was built alone or beside others.

use std::path::{Path, PathBuf};

use koala_localize::geometry::normalize;
use koala_localize::{Extractor, MapSource, MapStats, Method, PixelCalibration, Pose2, RgbImageView};
use koala_synth::ConstantVelocity;
use koala_synth::camera::FrameRequest;
use koala_synth::rng::derive_seed;
use koala_synth::{RobotPose, dataset::RunKind};

use super::audit;
use super::chunks::{Chunk, ChunkKey, ChunkStore};
use super::grid::{ViewGrid, holds};
use super::strips::StripPool;
use super::{FloorMapOptions, FloorProgress, mapping_region};
use crate::error::{Result, ScenarioError};
use crate::localization::{localize_err, pixel_calibration};
use crate::scenario::Scenario;
use crate::synth::World;

/// Where method `method`'s chunks of a build of `methods` are kept under `dir`: `dir` itself
/// for a build of one method (so a one-method folder is what it always was), else its
/// sub-folder named by the method (`dir/seg-sim-3`).
pub fn method_folder(dir: &Path, methods: &[Method], method: Method) -> PathBuf {
    if methods.len() == 1 { dir.to_owned() } else { dir.join(method.name()) }
}

/// Everything the views need, prepared once.
pub(super) struct Plan<'a> {
    scenario: &'a Scenario,
    world: World,
    floor: std::sync::Arc<koala_synth::Floor>,
    pub(super) cal: PixelCalibration,
    grid: ViewGrid,
    /// One per method, in the order asked for.
    pub(super) extractors: Vec<Extractor>,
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
    /// The build of `methods` (at least one, each once). Errors name the option at fault.
    pub(super) fn new(scenario: &'a Scenario, methods: &[Method], options: &FloorMapOptions) -> Result<Self> {
        if methods.is_empty() {
            return Err(ScenarioError::option("--method", "a floor map needs at least one method"));
        }
        if let Some(m) = methods.iter().enumerate().find_map(|(i, m)| methods[..i].contains(m).then_some(m)) {
            return Err(ScenarioError::option("--method", format!("`{m}` is given twice")));
        }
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
        let extractor_options = options.extractor.clone().unwrap_or_default();
        let extractors = methods
            .iter()
            .map(|&m| m.extractor_with(&cal, &extractor_options).map_err(|e| localize_err(m.name(), e)))
            .collect::<Result<Vec<_>>>()?;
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
            extractors,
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

    /// The methods, in the order asked for.
    pub(super) fn methods(&self) -> Vec<Method> {
        self.extractors.iter().map(Extractor::method).collect()
    }

    pub(super) fn chunks(&self) -> u64 {
        self.grid.views().div_ceil(self.views_per_chunk)
    }

    fn key(&self, m: usize) -> ChunkKey<'_> {
        let e = &self.extractors[m];
        ChunkKey {
            format: ChunkKey::format(),
            koala: env!("CARGO_PKG_VERSION"),
            scenario: self.scenario,
            method: e.method().name(),
            models: e.models(),
            backends: e.backends(),
            region_m: self.grid.region_m,
            view_step_m: self.grid.step_m,
            heading_rad: self.heading_rad,
            speed_m_s: self.speed_m_s,
            views_per_chunk: self.views_per_chunk,
        }
    }

    /// Chunk `c`'s views, in view order.
    fn views_of(&self, c: u64) -> std::ops::Range<u64> {
        let first = c * self.views_per_chunk;
        first..(first + self.views_per_chunk).min(self.grid.views())
    }

    /// Renders `views` (consecutive, ascending) once and extracts them with the extractors
    /// `need` (indices into [`Plan::extractors`]), keeping each view's keypoints in its cell:
    /// one chunk per entry of `need`, in its order, its keypoints in view order.
    pub(super) fn render_views(
        &self,
        views: std::ops::Range<u64>,
        need: &[usize],
        pool: &StripPool<'_>,
        progress: &(dyn Fn(u64) + Sync),
    ) -> Result<Vec<Chunk>> {
        let extractors: Vec<Extractor> = need.iter().map(|&m| self.extractors[m].clone()).collect();
        let dims: Vec<usize> = extractors.iter().map(|e| e.method().descriptor_kind().dim()).collect();
        let first = views.start;
        let views: Vec<u64> = views.collect();
        let camera = &self.world.camera;
        type Kept = Vec<(u64, Vec<[f64; 2]>, Vec<f32>)>;
        // Rendered a column of the chunk's rows at a time (see `ViewGrid::band_order`), each
        // worker along its own strip of columns (`strips`), so that its tile cache keeps the
        // floor the next column's views share; kept in view order.
        let columns = self.grid.band_columns(&views);
        let mut found: Vec<Option<Kept>> = vec![None; views.len()];
        let results = pool.map(
            &columns,
            |cache, v| {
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
                let features = Extractor::extract_many(&extractors, view)
                    .map_err(|e| localize_err(extractors[0].method().name(), e))?;
                let [x, y, yaw] = frame.world_from_camera;
                let pose = Pose2::new(nalgebra::Vector2::new(x, y), yaw);
                let cell = self.grid.cell(v);
                let mut kept: Kept = Vec::with_capacity(features.len());
                for (f, &dim) in features.iter().zip(&dims) {
                    let (mut positions, mut descriptors) = (Vec::new(), Vec::new());
                    for (k, d) in f.keypoints.iter().zip(f.descriptors.data.chunks_exact(dim)) {
                        let pc = self.cal.pixel_to_camera([k.x_px as f64, k.y_px as f64]);
                        let p = pose * nalgebra::Point2::new(pc[0], pc[1]);
                        let dt = (k.y_px as f64 - self.centre_row) * self.line_s;
                        let p = [p.x + self.velocity_m_s[0] * dt, p.y + self.velocity_m_s[1] * dt];
                        if holds(&cell, p) {
                            positions.push(p);
                            descriptors.extend_from_slice(d);
                        }
                    }
                    kept.push((f.keypoints.len() as u64, positions, descriptors));
                }
                Ok(kept)
            },
            progress,
        )?;
        for (column, kept) in columns.iter().zip(results) {
            for (&v, r) in column.iter().zip(kept) {
                found[(v - first) as usize] = Some(r);
            }
        }
        let mut chunks = vec![Chunk::default(); need.len()];
        for view in found.into_iter().flatten() {
            for ((chunk, (n, positions, mut d)), &dim) in chunks.iter_mut().zip(view).zip(&dims) {
                chunk.detected += n;
                d.chunks_exact_mut(dim).for_each(normalize);
                chunk.positions.extend(positions);
                chunk.descriptors.extend(d);
            }
        }
        Ok(chunks)
    }

    /// Each method's chunk folder under `dir` ([`method_folder`]), opened under its key; none
    /// without a folder.
    pub(super) fn stores(&self, dir: Option<&Path>) -> Result<Vec<Option<ChunkStore>>> {
        let methods = self.methods();
        (0..self.extractors.len())
            .map(|m| {
                dir.map(|d| {
                    let folder = method_folder(d, &methods, methods[m]);
                    ChunkStore::open(&folder, &self.key(m), methods[m].descriptor_kind().dim())
                })
                .transpose()
            })
            .collect()
    }

    /// Chunk `c` of every method, each read from its store when kept there; the views are
    /// rendered once for the methods whose chunk is not kept (and kept now). Each chunk comes
    /// with whether it was kept from before. `progress(views, kept)` counts the views done,
    /// with `kept` when they were read back rather than rendered. A chunk read back is first
    /// checked against views rendered again now ([`Self::audit`], on `audit_pool`'s caches).
    fn chunk(
        &self,
        c: u64,
        stores: &[Option<ChunkStore>],
        pool: &StripPool<'_>,
        progress: &(dyn Fn(u64, bool) + Sync),
        audit_pool: &StripPool<'_>,
    ) -> Result<Vec<(Chunk, bool)>> {
        let mut out: Vec<Option<(Chunk, bool)>> = Vec::with_capacity(stores.len());
        for s in stores {
            out.push(s.as_ref().map(|s| s.load(c)).transpose()?.flatten().map(|chunk| (chunk, true)));
        }
        if out.iter().any(Option::is_some) {
            self.audit(c, stores, &out, audit_pool)?;
        }
        let need: Vec<usize> = (0..out.len()).filter(|&m| out[m].is_none()).collect();
        if need.is_empty() {
            progress(self.views_in(c), true);
        } else {
            let rendered = |n: u64| progress(n, false);
            for (&m, chunk) in need.iter().zip(self.render_views(self.views_of(c), &need, pool, &rendered)?) {
                if let Some(s) = &stores[m] {
                    s.save(c, &chunk)?;
                }
                out[m] = Some((chunk, false));
            }
        }
        Ok(out.into_iter().map(|c| c.expect("every method's chunk was loaded or rendered")).collect())
    }

    /// Chunks `chunks` in order, each method's read from its store when kept there, else
    /// rendered (and kept), handed to `each` (one entry a method, with whether it was kept).
    /// `progress` follows the views of `chunks` ([`FloorProgress`]).
    pub(super) fn for_chunks(
        &self,
        chunks: &[u64],
        stores: &[Option<ChunkStore>],
        progress: &(dyn Fn(FloorProgress) + Sync),
        mut each: impl FnMut(u64, Vec<(Chunk, bool)>),
    ) -> Result<()> {
        use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
        let rows = self.grid.rows_per_chunk_column(self.views_per_chunk);
        let pool = StripPool::new(&self.world.camera, &self.floor, self.grid.step_m, rows);
        let total: u64 = chunks.iter().map(|&c| self.views_in(c)).sum();
        // Kept for every method: read back, never rendered (a chunk file that turns out
        // damaged is refused when it is read).
        let resumed: u64 = chunks
            .iter()
            .filter(|&&c| stores.iter().all(|s| s.as_ref().is_some_and(|s| s.has(c))))
            .map(|&c| self.views_in(c))
            .sum();
        let (done, kept) = (AtomicU64::new(0), AtomicU64::new(0));
        let step = |n: u64, was_kept: bool| {
            let kept = if was_kept { kept.fetch_add(n, Relaxed) + n } else { kept.load(Relaxed) };
            let done = done.fetch_add(n, Relaxed) + n;
            progress(FloorProgress { done, kept, resumed, total, tiles_drawn: pool.tiles_drawn() });
        };
        progress(FloorProgress { done: 0, kept: 0, resumed, total, tiles_drawn: 0 });
        // The audits' own caches, so that the build's tile count covers its own views only.
        let audit_pool = StripPool::new(&self.world.camera, &self.floor, self.grid.step_m, 1);
        for &c in chunks {
            let found = self.chunk(c, stores, &pool, &step, &audit_pool)?;
            each(c, found);
        }
        Ok(())
    }

    /// Checks the chunks `kept` holds for chunk `c` (one entry a method, `None` where it was
    /// not kept) against this binary: the chunk's first view is rendered again (and the next,
    /// one at a time, while a method's hold no keypoint) and their keypoints must be the first
    /// of the chunk's, bit for bit, all of them once every view is rendered ([`audit`]). A chunk's key
    /// names what its views were made from but not the code that made them, so this is what
    /// refuses chunks from a renderer or an extractor that has changed since. Errors name
    /// the chunk file.
    fn audit(
        &self,
        c: u64,
        stores: &[Option<ChunkStore>],
        kept: &[Option<(Chunk, bool)>],
        pool: &StripPool<'_>,
    ) -> Result<()> {
        let methods: Vec<usize> = (0..kept.len()).filter(|&m| kept[m].is_some()).collect();
        let views = self.views_of(c);
        // The views rendered again so far, one chunk a method, a view at a time while some
        // method's hold no keypoint (up to `audit::MAX_VIEWS`).
        let mut again = vec![Chunk::default(); methods.len()];
        let mut end = views.start;
        loop {
            let next = self.render_views(end..end + 1, &methods, pool, &|_| {})?;
            end += 1;
            let whole = end == views.end;
            let mut vacuous = false;
            for ((&m, now), view) in methods.iter().zip(&mut again).zip(next) {
                now.detected += view.detected;
                now.positions.extend(view.positions);
                now.descriptors.extend(view.descriptors);
                let (was, _) = kept[m].as_ref().expect("a kept chunk");
                let dim = self.extractors[m].method().descriptor_kind().dim();
                if let Some(why) = audit::prefix_difference(was, now, dim, whole) {
                    let file = stores[m]
                        .as_ref()
                        .map_or_else(|| format!("chunk {c}"), |s| s.file(c).display().to_string());
                    return Err(ScenarioError::input(file, audit::refusal(end - views.start, &why)));
                }
                vacuous |= now.positions.is_empty();
            }
            if !vacuous || whole || end - views.start >= audit::MAX_VIEWS {
                return Ok(());
            }
        }
    }

    /// The map's statistics: every view, the keypoints found in them, those kept.
    pub(super) fn stats(&self, detected: u64, kept: u64) -> MapStats {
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

    /// How many views chunk `c` holds ([`Self::views_of`]).
    fn views_in(&self, c: u64) -> u64 {
        let views = self.views_of(c);
        views.end - views.start
    }
}
