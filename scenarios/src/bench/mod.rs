//! `koala bench`: the whole path timed in one run, one row per stage, on frames rendered here.
//!
//! Every stage is timed on one thread (a one-thread rayon pool), as the median over the frames
//! of the time of each frame; only map building uses the `jobs` threads. The frames are
//! consecutive frames of a scenario's first evaluation run (so the camera's tile cache works
//! as in `koala synth`). The ONNX stages run on every backend available here. OpenCV's SIFT
//! and StarDetector + SIFT are timed on the same frames, in the same run, when a Python with
//! `cv2` is given (a peer reference only; koala never needs it): before and after koala's SIFT
//! and CenSure, which run twice in ABBA order, so that the ratios survive a drifting machine.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use koala_localize::geometry::{IndexConfig, normalize};
use koala_localize::model::{BackendChoice, RuntimeOptions, native_isa};
use koala_localize::{
    CompactMap, DescriptorKind, DescriptorSet, EstimateConfig, ExtractorOptions, Localizer, Map, MapBuilder,
    MapConfig, MapFrame, MapKeypoint, MapStats, Method, ModelStamp, PixelCalibration, Pose2, RgbImageView,
    SegDetector, SimDescriber, compact_ivf_params,
};
use koala_synth::camera::StageTimes;
use koala_synth::dataset::RunKind;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::synth::{PreparedRun, SynthOptions, World, synthesize};
use crate::{Result, ScenarioError};

mod opencv;
mod targets;

use opencv::{mean_times, opencv_times};
pub use targets::{Target, TargetStatus};

/// The camera's frame period: the budget of a stage that keeps up with the camera.
pub const BUDGET_MS: f64 = 1000.0 / 60.0;

/// What to measure.
#[derive(Clone, Debug)]
pub struct BenchOptions {
    /// Scenario (built-in name or path) whose first evaluation run gives the frames.
    pub scenario: String,
    /// Frames rendered and timed (after 5 untimed ones that fill the tile cache).
    pub frames: usize,
    /// Points of the map the kNN and end-to-end rows query (random unit SIM descriptors).
    pub map_points: usize,
    /// The models and the backend of the `auto` rows (the other rows name their backend).
    pub extractor: ExtractorOptions,
    /// Threads for map building.
    pub jobs: usize,
    /// A Python with `cv2` for the OpenCV rows (`None`: skipped).
    pub python: Option<PathBuf>,
}

/// One row of the table.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    /// What was timed.
    pub stage: String,
    /// Backend (ONNX stages), threads, or `-`.
    pub backend: String,
    /// Median milliseconds per frame.
    pub ms_per_frame: f64,
    /// Frames per second at that time.
    pub frames_per_s: f64,
    /// Time over the 60 Hz budget (below 1: keeps up with the camera).
    pub budget_ratio: f64,
    /// Time over OpenCV's on the same frames, where measured.
    pub opencv_ratio: Option<f64>,
    /// What the row measures, for the targets ([`targets`]); `None` for rows no target reads.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub key: Option<Key>,
}

/// The rows that issue 12's targets are set against.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Key {
    /// The camera model, every effect on.
    Camera,
    /// One of the camera model's stages.
    CameraStage,
    /// `koala synth` end to end.
    Synth,
    /// The SEG network and its argmax.
    SegNetwork,
    /// SEG's blob rules.
    SegBlobs,
    /// SIM-3's patches and network.
    SimNetwork,
    /// seg-sim-3 extraction.
    SegSim,
    /// sift-sift extraction.
    Sift,
    /// censure-sift extraction.
    CensureSift,
    /// kNN of a frame's SIM queries, compact map.
    KnnCompact,
    /// Mode and RANSAC.
    Ransac,
    /// A frame localized with seg-sim-3, compact map.
    LocalizeSegSim,
    /// A frame localized with sift-sift, compact map.
    LocalizeSift,
    /// Map building.
    Mapping,
}

impl Row {
    fn key(self, key: Key) -> Self {
        Self { key: Some(key), ..self }
    }
}

/// The report.
#[derive(Clone, Debug, Serialize)]
pub struct BenchReport {
    /// Scenario and run the frames came from.
    pub frames_from: String,
    /// Frames timed.
    pub frames: usize,
    /// Instruction set of the native backend's loops.
    pub native_isa: String,
    /// The rows.
    pub rows: Vec<Row>,
    /// Points of the random maps the kNN and end-to-end rows query.
    pub map_points: usize,
    /// Issue 12's targets set against the rows.
    pub targets: Vec<Target>,
    /// What could not be measured, and why.
    pub notes: Vec<String>,
}

fn loc(context: &str) -> impl Fn(koala_localize::LocalizeError) -> ScenarioError + '_ {
    move |e| ScenarioError::Localize { context: context.to_owned(), source: e }
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn row(stage: &str, backend: &str, ms_per_frame: f64) -> Row {
    Row {
        stage: stage.to_owned(),
        backend: backend.to_owned(),
        ms_per_frame,
        frames_per_s: 1e3 / ms_per_frame,
        budget_ratio: ms_per_frame / BUDGET_MS,
        opencv_ratio: None,
        key: None,
    }
}

/// A rendered frame.
struct Frame {
    width: u32,
    height: u32,
    rgb: Vec<u8>,
    world_from_camera: [f64; 3],
}

impl Frame {
    fn view(&self) -> RgbImageView<'_> {
        RgbImageView::new(self.width, self.height, &self.rgb).expect("the camera's frame size")
    }
}

/// Runs the bench. Errors: an unknown scenario, a scenario without an evaluation run, or a
/// model that fails to load on every backend.
pub fn run_bench(options: &BenchOptions) -> Result<BenchReport> {
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .map_err(|e| ScenarioError::Bench(format!("cannot start a one-thread pool: {e}")))?;
    let mut notes = Vec::new();
    let (frames, camera_rows, frames_from) = one.install(|| render(options))?;
    let mut rows = camera_rows;
    // `koala synth` first, before the large maps below have churned the heap.
    match synth_row(options, &format!("{} threads", options.jobs.max(1))) {
        Ok(r) => rows.push(r),
        Err(e) => notes.push(format!("koala synth not measured: {e}")),
    }
    let cal = PixelCalibration::paper();

    // SEG and SIM on every backend.
    let mut best_extract: Option<(String, f64)> = None;
    for backend in [BackendChoice::OnnxRuntime, BackendChoice::Native, BackendChoice::Tract] {
        let runtime = RuntimeOptions { backend, ..RuntimeOptions::default() };
        let extractor_options = ExtractorOptions { runtime, ..options.extractor.clone() };
        let seg = SegDetector::load(
            &options.extractor.models_dir.join("seg.onnx"),
            Some("seg"),
            cal.clone(),
            &runtime,
        );
        let sim = SimDescriber::load(
            &options.extractor.models_dir.join("sim-3.onnx"),
            "sim-3",
            cal.clone(),
            &runtime,
        );
        let (seg, sim) = match (seg, sim) {
            (Ok(seg), Ok(sim)) => (seg, sim),
            (Err(e), _) | (_, Err(e)) => {
                notes.push(format!("{backend}: not measured: {e}"));
                continue;
            }
        };
        let extractor = Method::SegSim3.extractor_with(&cal, &extractor_options).map_err(loc("bench"))?;
        let name = backend.to_string();
        let (mut t_seg, mut t_blobs, mut t_sim, mut t_all) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        one.install(|| -> Result<()> {
            for f in &frames {
                let t = Instant::now();
                let map = seg.segment(f.view()).map_err(loc("bench: seg"))?;
                t_seg.push(ms(t.elapsed()));
                let t = Instant::now();
                let found = seg.detect_in(&map).map_err(loc("bench: seg blobs"))?;
                t_blobs.push(ms(t.elapsed()));
                let t = Instant::now();
                sim.describe(f.view(), &map, &found.keypoints).map_err(loc("bench: sim"))?;
                t_sim.push(ms(t.elapsed()));
                let t = Instant::now();
                extractor.extract(f.view()).map_err(loc("bench: seg-sim-3"))?;
                t_all.push(ms(t.elapsed()));
            }
            Ok(())
        })?;
        rows.push(row("SEG network + argmax", &name, median(t_seg)).key(Key::SegNetwork));
        rows.push(row("SEG blobs (the paper's rules)", &name, median(t_blobs)).key(Key::SegBlobs));
        rows.push(
            row("SIM-3 patches + network, a frame's keypoints", &name, median(t_sim)).key(Key::SimNetwork),
        );
        let all = median(t_all);
        rows.push(row("seg-sim-3 extraction", &name, all).key(Key::SegSim));
        if best_extract.as_ref().is_none_or(|(_, t)| all < *t) {
            best_extract = Some((name, all));
        }
    }

    // SIFT and CenSure, against OpenCV on the same frames. OpenCV is timed before and after
    // koala, and koala twice, its methods in order and then reversed (ABBA): each figure is the
    // mean of its two medians, so a steady drift of the machine's speed through the section
    // cancels in the ratios.
    let methods = [
        (Method::SiftSift, "sift-sift extraction (SIFT, 70 keypoints)", "sift", Key::Sift),
        (Method::CensureSift, "censure-sift extraction (CenSure + SIFT)", "star_sift", Key::CensureSift),
    ];
    let extractors = methods
        .iter()
        .map(|(m, _, _, _)| m.extractor(&cal).map_err(loc("bench")))
        .collect::<Result<Vec<_>>>()?;
    let before = options.python.as_deref().map(|py| opencv_times(py, &frames));
    let mut medians = [[0.0; 2]; 2];
    let mut found = [0_usize; 2];
    for (pass, order) in [[0, 1], [1, 0]].iter().enumerate() {
        for &m in order {
            let times: Vec<f64> = one.install(|| {
                frames
                    .iter()
                    .map(|f| {
                        let t = Instant::now();
                        let n = extractors[m].extract(f.view()).map_or(0, |(k, _)| k.len());
                        let elapsed = ms(t.elapsed());
                        if pass == 0 {
                            found[m] += n;
                        }
                        elapsed
                    })
                    .collect()
            });
            medians[m][pass] = median(times);
        }
    }
    let after = options.python.as_deref().map(|py| opencv_times(py, &frames));
    let opencv = match (before, after) {
        (Some(Ok(a)), Some(Ok(b))) => Some(Ok(mean_times(&a, &b))),
        (Some(Err(e)), _) | (_, Some(Err(e))) => Some(Err(e)),
        _ => None,
    };
    let mut keypoints = Vec::new();
    for (m, (method, stage, cv_key, key)) in methods.iter().enumerate() {
        keypoints.push(format!("{method} {:.0}", found[m] as f64 / frames.len().max(1) as f64));
        let mut r = row(stage, "-", 0.5 * (medians[m][0] + medians[m][1])).key(*key);
        if let Some(Ok(cv)) = &opencv
            && let Some(&t) = cv.get(*cv_key)
        {
            r.opencv_ratio = Some(r.ms_per_frame / t);
        }
        rows.push(r);
    }
    if let Some(Ok(cv)) = &opencv {
        for (key, stage) in
            [("sift", "OpenCV SIFT (peer reference)"), ("star_sift", "OpenCV StarDetector + SIFT")]
        {
            if let Some(&t) = cv.get(key) {
                rows.push(row(stage, "opencv", t));
            }
            if let Some(&k) = cv.get(&format!("{key}_keypoints")) {
                keypoints.push(format!("OpenCV {} {k:.0}", key.replace('_', " + ")));
            }
        }
        if let Some(&v) = cv.get("version") {
            notes.push(format!(
                "OpenCV {v:.0}.x, one thread (cv2.setNumThreads(1)), timed before and after koala's \
                 SIFT and CenSure (each of the four figures the mean of two medians)"
            ));
        }
    }
    notes.push(format!(
        "keypoints per frame: {} (OpenCV's StarDetector runs with censure-sift's settings)",
        keypoints.join(", ")
    ));
    match &opencv {
        Some(Err(e)) => notes.push(format!("OpenCV not measured: {e}")),
        Some(Ok(_)) => {}
        None => notes.push(
            "OpenCV not measured: no Python with cv2 (`--python`, KOALA_PYREF or .venv), or `--no-opencv`"
                .to_owned(),
        ),
    }

    // kNN and RANSAC against maps of random unit descriptors (SIM, then SIFT) of
    // `map_points` points, on each frame's real queries, in the full and the compact form.
    let auto = options.extractor.clone();
    // One extractor (models loaded once) for the kNN rows and map building.
    let auto_extractor = Method::SegSim3.extractor_with(&cal, &auto);
    let n = options.map_points;
    match &auto_extractor {
        Ok(extractor) => {
            let k = knn_against(extractor, DescriptorKind::Sim, n, &cal, &frames, &one)?;
            rows.push(row(&format!("kNN, k = 20, {n} map points ({})", k.full_index), "-", k.full));
            rows.push(row("mode + RANSAC", "-", k.ransac).key(Key::Ransac));
            rows.push(
                row(
                    &format!("kNN, k = 20, {n} map points, compact map ({})", k.compact_index),
                    "-",
                    k.compact,
                )
                .key(Key::KnnCompact),
            );
            notes.push(k.note);
            if let Some((backend, extract)) = &best_extract {
                rows.push(row(
                    "localize one frame, seg-sim-3 end to end",
                    backend,
                    extract + k.full + k.ransac,
                ));
                rows.push(
                    row(
                        "localize one frame, seg-sim-3 end to end, compact map",
                        backend,
                        extract + k.compact + k.ransac,
                    )
                    .key(Key::LocalizeSegSim),
                );
            }
        }
        Err(e) => notes.push(format!("kNN and RANSAC not measured: {e}")),
    }
    let sift = knn_against(&extractors[0], DescriptorKind::Sift, n, &cal, &frames, &one)?;
    rows.push(row(&format!("kNN, k = 20, {n} SIFT map points ({})", sift.full_index), "-", sift.full));
    rows.push(row(
        &format!("kNN, k = 20, {n} SIFT map points, compact map ({})", sift.compact_index),
        "-",
        sift.compact,
    ));
    let sift_extract = 0.5 * (medians[0][0] + medians[0][1]);
    rows.push(row("localize one frame, sift-sift end to end", "-", sift_extract + sift.full + sift.ransac));
    rows.push(
        row(
            "localize one frame, sift-sift end to end, compact map",
            "-",
            sift_extract + sift.compact + sift.ransac,
        )
        .key(Key::LocalizeSift),
    );
    notes.push(sift.note);

    // Map building, on `jobs` threads.
    let pool = rayon::ThreadPoolBuilder::new().num_threads(options.jobs.max(1)).build().map_err(|e| {
        ScenarioError::option("--jobs", format!("cannot start a pool of {} threads: {e}", options.jobs))
    })?;
    let mapping: Vec<MapFrame<'_>> = frames
        .iter()
        .enumerate()
        .map(|(i, f)| MapFrame {
            image: f.view(),
            world_from_camera: Pose2::new(
                nalgebra::Vector2::new(f.world_from_camera[0], f.world_from_camera[1]),
                f.world_from_camera[2],
            ),
            frame_id: i as u64,
        })
        .collect();
    let extractor = auto_extractor.map_err(loc("bench: map building"))?;
    // Every thread runs the models once first, so that ONNX Runtime's per-thread sessions are
    // built before the clock starts (a long mapping run builds them once too).
    if let Some(f) = frames.first() {
        pool.broadcast(|_| {
            let _ = extractor.extract(f.view());
        });
    }
    let (added, finished) = pool.install(|| -> Result<(Duration, Duration)> {
        let t = Instant::now();
        let mut b =
            MapBuilder::with_extractor(extractor, cal.clone(), MapConfig::default()).map_err(loc("bench"))?;
        b.add_frames(&mapping).map_err(loc("bench: map building"))?;
        let added = t.elapsed();
        let t = Instant::now();
        b.finish().map_err(loc("bench: map building"))?;
        Ok((added, t.elapsed()))
    })?;
    let per = |d: Duration| ms(d) / frames.len().max(1) as f64;
    let threads = format!("{} threads", options.jobs.max(1));
    rows.push(
        row("map building, seg-sim-3 (extraction to clusters)", &threads, per(added + finished))
            .key(Key::Mapping),
    );
    rows.push(row("  extraction and placing", &threads, per(added)));
    rows.push(row("  clustering and merging", &threads, per(finished)));

    let targets = targets::targets(&rows, options.map_points, options.jobs);
    Ok(BenchReport {
        frames_from,
        frames: frames.len(),
        native_isa: native_isa().to_owned(),
        rows,
        map_points: options.map_points,
        targets,
        notes,
    })
}

/// `koala synth` end to end on `jobs` threads: the scenario's first evaluation run rendered,
/// encoded and written, in the scenario's own dataset format, to a temporary folder.
fn synth_row(options: &BenchOptions, threads: &str) -> Result<Row> {
    let scenario = crate::load(&options.scenario)?;
    let plan = scenario.runs()?.into_iter().find(|p| p.kind == RunKind::Evaluation).ok_or_else(|| {
        ScenarioError::input(format!("scenario `{}`", scenario.name), "no evaluation run to write")
    })?;
    let out_dir = std::env::temp_dir().join(format!("koala-bench-synth-{}", std::process::id()));
    let synth = SynthOptions {
        out_dir: out_dir.clone(),
        format: None,
        runs: vec![plan.name.clone()],
        shard: None,
        jobs: Some(options.jobs.max(1)),
        overwrite: true,
    };
    let t = Instant::now();
    let written = synthesize(&scenario, &synth, &|_| {});
    let elapsed = t.elapsed();
    let _ = std::fs::remove_dir_all(&out_dir);
    let frames = written?.iter().map(|r| r.frames).sum::<u64>();
    let stage = format!(
        "koala synth end to end: run {}, {frames} frames rendered, encoded and written ({:?}, {:?}{})",
        plan.name,
        scenario.dataset.format,
        scenario.dataset.image,
        if scenario.dataset.labels { ", with labels" } else { "" }
    );
    Ok(row(&stage, threads, ms(elapsed) / frames.max(1) as f64).key(Key::Synth))
}

/// Renders the frames on the calling thread, timing the camera's stages.
fn render(options: &BenchOptions) -> Result<(Vec<Frame>, Vec<Row>, String)> {
    let scenario = crate::load(&options.scenario)?;
    let world = World::new(&scenario)?;
    let plan = scenario.runs()?.into_iter().find(|p| p.kind == RunKind::Evaluation).ok_or_else(|| {
        ScenarioError::input(format!("scenario `{}`", scenario.name), "no evaluation run to take frames from")
    })?;
    let name = format!("{}, run {}", scenario.name, plan.name);
    let run = PreparedRun::new(&scenario, &world.camera, plan)?;
    let mut cache = world.camera.tile_cache(world.floor_for(&run.plan).clone());
    let warm = 5;
    let mut frames = Vec::new();
    let mut stages: Vec<StageTimes> = Vec::new();
    for (i, &k) in run.frame_indices.iter().take(warm + options.frames.max(1)).enumerate() {
        let (frame, times) = run.render_frame_timed(&world.camera, &mut cache, k, false);
        if i < warm {
            continue;
        }
        stages.push(times);
        frames.push(Frame {
            width: frame.width_px,
            height: frame.height_px,
            rgb: frame.rgb,
            world_from_camera: frame.world_from_camera,
        });
    }
    let pick = |f: fn(&StageTimes) -> Duration| median(stages.iter().map(|s| ms(f(s))).collect());
    let rows = vec![
        row("camera model, full (every effect on)", "1 thread", pick(|s| s.total())).key(Key::Camera),
        row("  floor tiles", "1 thread", pick(|s| s.floor_tiles)).key(Key::CameraStage),
        row("  exposure + rolling shutter", "1 thread", pick(|s| s.exposure)).key(Key::CameraStage),
        row("  noise + ADC", "1 thread", pick(|s| s.noise_adc)).key(Key::CameraStage),
        row("  ISP", "1 thread", pick(|s| s.isp)).key(Key::CameraStage),
        row("  undistort", "1 thread", pick(|s| s.undistort)).key(Key::CameraStage),
    ];
    Ok((frames, rows, name))
}

/// A map of `n` random unit descriptors of `kind` over 12 × 12 m, of the method that
/// describes with `kind` (`seg-sim-3` or `sift-sift`), stamped with `models`.
fn random_map(n: usize, kind: DescriptorKind, cal: &PixelCalibration, models: Vec<ModelStamp>) -> Map {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let dim = kind.dim();
    let keypoints = (0..n)
        .map(|_| MapKeypoint {
            position_in_world_m: [rng.random::<f64>() * 12.0, rng.random::<f64>() * 12.0],
            member_count: 4,
            spread_m: 0.0,
        })
        .collect();
    let mut data: Vec<f32> = (0..n * dim).map(|_| rng.random::<f32>() - 0.5).collect();
    data.chunks_exact_mut(dim).for_each(normalize);
    Map {
        method: if kind == DescriptorKind::Sim { Method::SegSim3 } else { Method::SiftSift },
        calibration: cal.clone(),
        keypoints,
        descriptors: DescriptorSet { kind, data },
        stats: MapStats { frames: 0, keypoints: n as u64, clusters: n as u64, ..Default::default() },
        config: MapConfig::default(),
        models,
    }
}

/// What [`knn_against`] measured: median milliseconds a frame.
struct KnnTimes {
    /// kNN of a frame's keypoints against the full map (its index built in memory).
    full: f64,
    /// The full map's index.
    full_index: String,
    /// Mode + RANSAC after the full map's kNN.
    ransac: f64,
    /// kNN against the same map in its compact form.
    compact: f64,
    /// The compact map's index.
    compact_index: String,
    /// Bytes a point and time to a map ready to query, both forms.
    note: String,
}

fn index_name(localizer: &Localizer) -> String {
    match localizer.index_config() {
        IndexConfig::Ivf(p) => format!("IVF, {} lists, {} probed", p.nlist, p.nprobe),
        _ => "exact".to_owned(),
    }
}

/// kNN and RANSAC for every frame's keypoints (found by `extractor`) against a map of `n`
/// random unit descriptors of `kind`: as a full map in memory, and as a compact map
/// ([`CompactMap`]: written, opened memory-mapped, searched with its stored index).
fn knn_against(
    extractor: &koala_localize::Extractor,
    kind: DescriptorKind,
    n: usize,
    cal: &PixelCalibration,
    frames: &[Frame],
    one: &rayon::ThreadPool,
) -> Result<KnnTimes> {
    let loc = |e| ScenarioError::Localize { context: format!("bench: {kind:?} map"), source: e };
    let map = random_map(n, kind, cal, extractor.models());
    let features: Vec<_> = frames.iter().filter_map(|f| extractor.extract(f.view()).ok()).collect();
    let t = Instant::now();
    let full = Localizer::with_extractor(map, EstimateConfig::default(), extractor.clone()).map_err(loc)?;
    let full_ready = t.elapsed();
    let (mut knn, mut ransac) = (Vec::new(), Vec::new());
    one.install(|| {
        for (i, (kps, desc)) in features.iter().enumerate() {
            let p = full.localize_features(kps, desc, Duration::ZERO, i as u64);
            knn.push(ms(p.timing.knn));
            ransac.push(ms(p.timing.ransac));
        }
    });
    let map = full.map().expect("the bench builds a full map");
    let compact = CompactMap::from_map(map, compact_ivf_params(map.len())).map_err(loc)?;
    let path = std::env::temp_dir().join(format!("koala-bench-{}-{kind:?}.koalamap", std::process::id()));
    compact.save(&path).map_err(loc)?;
    drop(compact);
    let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    let full_bytes = map.to_bytes().map_err(loc)?.len();
    let t = Instant::now();
    let opened = CompactMap::open(&path);
    let _ = std::fs::remove_file(&path);
    let localizer =
        Localizer::with_compact(opened.map_err(loc)?, EstimateConfig::default(), extractor.clone())
            .map_err(loc)?;
    let ready = t.elapsed();
    let mut compact_knn = Vec::new();
    one.install(|| {
        for (i, (kps, desc)) in features.iter().enumerate() {
            compact_knn.push(ms(localizer.localize_features(kps, desc, Duration::ZERO, i as u64).timing.knn));
        }
    });
    let points = map.len().max(1) as f64;
    let keypoints =
        features.iter().map(|(k, _)| k.len()).sum::<usize>() as f64 / features.len().max(1) as f64;
    let note = format!(
        "the {} {kind:?} map points ({keypoints:.1} queries a frame) as a compact map: {:.1} bytes a point \
         on disk ({:.1} in the full map's file); from nothing to a map ready to query took {:.0} ms for the \
         full map in memory (its index built) and {:.0} ms for the compact file (opened memory-mapped, \
         checksum verified, its index stored)",
        map.len(),
        bytes as f64 / points,
        full_bytes as f64 / points,
        ms(full_ready),
        ms(ready)
    );
    Ok(KnnTimes {
        full: median(knn),
        full_index: index_name(&full),
        ransac: median(ransac),
        compact: median(compact_knn),
        compact_index: index_name(&localizer),
        note,
    })
}

/// The report as a Markdown table.
pub fn to_markdown(report: &BenchReport) -> String {
    let mut s = format!(
        "Frames: {} of {} (632×480), each stage timed per frame on one thread (median); native loops: {}.\n\n",
        report.frames, report.frames_from, report.native_isa
    );
    s.push_str("| stage | backend / threads | ms/frame | frames/s | × 60 Hz budget | × OpenCV |\n");
    s.push_str("|---|---|---:|---:|---:|---:|\n");
    for r in &report.rows {
        let cv = r.opencv_ratio.map(|x| format!("{x:.2}")).unwrap_or_else(|| "".to_owned());
        s.push_str(&format!(
            "| {} | {} | {:.2} | {:.1} | {:.2} | {cv} |\n",
            r.stage, r.backend, r.ms_per_frame, r.frames_per_s, r.budget_ratio
        ));
    }
    for n in &report.notes {
        s.push_str(&format!("\n- {n}"));
    }
    s.push('\n');
    s.push_str(&targets::to_markdown(&report.targets));
    s
}
