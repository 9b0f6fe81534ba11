//! `koala bench`: the whole path timed in one run, one row per stage, on frames rendered here.
//!
//! Every stage is timed on one thread (a one-thread rayon pool), as the median over the frames
//! of the time of each frame; only map building uses the `jobs` threads. The frames are
//! consecutive frames of a scenario's first evaluation run (so the camera's tile cache works
//! as in `koala synth`). The ONNX stages run on every backend available here. OpenCV's SIFT
//! and StarDetector + SIFT are timed on the same frames, in the same run, when a Python with
//! `cv2` is given (a peer reference only; koala never needs it): before and after koala's SIFT
//! and CenSure, which run twice in ABBA order, so that the ratios survive a drifting machine.

use std::path::{Path, PathBuf};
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

use crate::synth::{PreparedRun, World};
use crate::{Result, ScenarioError};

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
        rows.push(row("SEG network + argmax", &name, median(t_seg)));
        rows.push(row("SEG blobs (the paper's rules)", &name, median(t_blobs)));
        rows.push(row("SIM-3 patches + network, a frame's keypoints", &name, median(t_sim)));
        let all = median(t_all);
        rows.push(row("seg-sim-3 extraction", &name, all));
        if best_extract.as_ref().is_none_or(|(_, t)| all < *t) {
            best_extract = Some((name, all));
        }
    }

    // SIFT and CenSure, against OpenCV on the same frames. OpenCV is timed before and after
    // koala, and koala twice, its methods in order and then reversed (ABBA): each figure is the
    // mean of its two medians, so a steady drift of the machine's speed through the section
    // cancels in the ratios.
    let methods = [
        (Method::SiftSift, "sift-sift extraction (SIFT, 70 keypoints)", "sift"),
        (Method::CensureSift, "censure-sift extraction (CenSure + SIFT)", "star_sift"),
    ];
    let extractors = methods
        .iter()
        .map(|(m, _, _)| m.extractor(&cal).map_err(loc("bench")))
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
    for (m, (method, stage, cv_key)) in methods.iter().enumerate() {
        keypoints.push(format!("{method} {:.0}", found[m] as f64 / frames.len().max(1) as f64));
        let mut r = row(stage, "-", 0.5 * (medians[m][0] + medians[m][1]));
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

    // kNN and RANSAC against a map of random unit SIM descriptors, on each frame's real queries.
    let auto = options.extractor.clone();
    // One extractor (models loaded once) for the kNN rows and map building.
    let auto_extractor = Method::SegSim3.extractor_with(&cal, &auto);
    match &auto_extractor {
        Ok(extractor) => {
            let map = random_map(options.map_points, &cal, extractor.models());
            let t = Instant::now();
            let localizer = Localizer::with_extractor(map, EstimateConfig::default(), extractor.clone())
                .map_err(loc("bench: map"))?;
            let full_ready = t.elapsed();
            let (mut knn, mut ransac) = (Vec::new(), Vec::new());
            one.install(|| {
                for (i, f) in frames.iter().enumerate() {
                    let Ok((kps, desc)) = extractor.extract(f.view()) else { continue };
                    let p = localizer.localize_features(&kps, &desc, Duration::ZERO, i as u64);
                    knn.push(ms(p.timing.knn));
                    ransac.push(ms(p.timing.ransac));
                }
            });
            let index = match localizer.index_config() {
                IndexConfig::Ivf(p) => format!("IVF, {} lists, {} probed", p.nlist, p.nprobe),
                _ => "exact".to_owned(),
            };
            let (knn, ransac) = (median(knn), median(ransac));
            rows.push(row(&format!("kNN, k = 20, {} map points ({index})", options.map_points), "-", knn));
            rows.push(row("mode + RANSAC", "-", ransac));
            if let Some((backend, extract)) = &best_extract {
                rows.push(row("localize one frame, seg-sim-3 end to end", backend, extract + knn + ransac));
            }
            let compact = compact_rows(&localizer, &frames, extractor, full_ready, &one)?;
            rows.push(compact.0);
            notes.push(compact.1);
        }
        Err(e) => notes.push(format!("kNN and RANSAC not measured: {e}")),
    }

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
    rows.push(row("map building, seg-sim-3 (extraction to clusters)", &threads, per(added + finished)));
    rows.push(row("  extraction and placing", &threads, per(added)));
    rows.push(row("  clustering and merging", &threads, per(finished)));

    Ok(BenchReport { frames_from, frames: frames.len(), native_isa: native_isa().to_owned(), rows, notes })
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
        row("camera model, full (every effect on)", "1 thread", pick(|s| s.total())),
        row("  floor tiles", "1 thread", pick(|s| s.floor_tiles)),
        row("  exposure + rolling shutter", "1 thread", pick(|s| s.exposure)),
        row("  noise + ADC", "1 thread", pick(|s| s.noise_adc)),
        row("  ISP", "1 thread", pick(|s| s.isp)),
        row("  undistort", "1 thread", pick(|s| s.undistort)),
    ];
    Ok((frames, rows, name))
}

/// A map of `n` random unit SIM descriptors over 12 × 12 m, stamped with `models`.
fn random_map(n: usize, cal: &PixelCalibration, models: Vec<ModelStamp>) -> Map {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let dim = DescriptorKind::Sim.dim();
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
        method: Method::SegSim3,
        calibration: cal.clone(),
        keypoints,
        descriptors: DescriptorSet { kind: DescriptorKind::Sim, data },
        stats: MapStats { frames: 0, keypoints: n as u64, clusters: n as u64 },
        config: MapConfig::default(),
        models,
    }
}

/// The kNN row of the same map in its compact form ([`CompactMap`]: written, opened
/// memory-mapped, searched with its stored index), and a note comparing how long each form
/// takes from file to the first query.
fn compact_rows(
    full: &Localizer,
    frames: &[Frame],
    extractor: &koala_localize::Extractor,
    full_ready: Duration,
    one: &rayon::ThreadPool,
) -> Result<(Row, String)> {
    let loc = |e| ScenarioError::Localize { context: "bench: compact map".into(), source: e };
    let map = full.map().expect("the bench builds a full map");
    let compact = CompactMap::from_map(map, compact_ivf_params(map.len())).map_err(loc)?;
    let path = std::env::temp_dir().join(format!("koala-bench-{}.koalamap", std::process::id()));
    compact.save(&path).map_err(loc)?;
    let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    let full_bytes = map.to_bytes().map_err(loc)?.len();
    let t = Instant::now();
    let opened = CompactMap::open(&path);
    let _ = std::fs::remove_file(&path);
    let localizer =
        Localizer::with_compact(opened.map_err(loc)?, EstimateConfig::default(), extractor.clone())
            .map_err(loc)?;
    let ready = t.elapsed();
    let mut knn = Vec::new();
    one.install(|| {
        for (i, f) in frames.iter().enumerate() {
            let Ok((kps, desc)) = extractor.extract(f.view()) else { continue };
            knn.push(ms(localizer.localize_features(&kps, &desc, Duration::ZERO, i as u64).timing.knn));
        }
    });
    let index = match localizer.index_config() {
        IndexConfig::Ivf(p) => format!("{} lists, {} probed", p.nlist, p.nprobe),
        _ => "exact".to_owned(),
    };
    let name = format!("kNN, k = 20, {} map points, compact map ({index})", map.len());
    let note = format!(
        "the {} map points as a compact map: {:.1} bytes a point on disk ({:.1} in the full map's file); \
         from nothing to a map ready to query took {:.0} ms for the full map in memory (its index built) \
         and {:.0} ms for the compact file (opened memory-mapped, checksum verified, its index stored)",
        map.len(),
        bytes as f64 / map.len().max(1) as f64,
        full_bytes as f64 / map.len().max(1) as f64,
        ms(full_ready),
        ms(ready)
    );
    Ok((row(&name, "-", median(knn)), note))
}

/// The mean of two OpenCV measurements, key by key (keys missing from either are dropped).
fn mean_times(
    a: &std::collections::HashMap<String, f64>,
    b: &std::collections::HashMap<String, f64>,
) -> std::collections::HashMap<String, f64> {
    a.iter().filter_map(|(k, &x)| b.get(k).map(|&y| (k.clone(), 0.5 * (x + y)))).collect()
}

/// OpenCV's median milliseconds per frame (`sift`, `star_sift`) on the same frames, one
/// thread, from `python` with `cv2`.
fn opencv_times(
    python: &Path,
    frames: &[Frame],
) -> std::result::Result<std::collections::HashMap<String, f64>, String> {
    let Some(first) = frames.first() else { return Err("no frames".to_owned()) };
    // censure-sift's detector (Method::CensureSift uses the paper's settings).
    let star = koala_localize::censure::Censure::paper().config().clone();
    let dir = std::env::temp_dir().join(format!("koala-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let path = dir.join("frames.rgb");
    let bytes: Vec<u8> = frames.iter().flat_map(|f| f.rgb.iter().copied()).collect();
    std::fs::write(&path, bytes).map_err(|e| format!("{}: {e}", path.display()))?;
    let out = std::process::Command::new(python)
        .args([
            "-c",
            OPENCV_SCRIPT,
            &path.to_string_lossy(),
            &first.width.to_string(),
            &first.height.to_string(),
            &star.max_size.to_string(),
            &star.response_threshold.to_string(),
            &star.line_threshold_projected.to_string(),
            &star.line_threshold_binarized.to_string(),
            &star.suppress_nonmax_size.to_string(),
        ])
        .output();
    let _ = std::fs::remove_dir_all(&dir);
    let out = out.map_err(|e| format!("cannot run {}: {e}", python.display()))?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        return Err(format!("{} failed: {}", python.display(), err.lines().last().unwrap_or("")));
    }
    serde_json::from_slice(&out.stdout).map_err(|e| format!("{} printed no JSON: {e}", python.display()))
}

/// Times OpenCV on the frames: SIFT as sift-sift configures it (70 features, contrast 0.03) on
/// the grey frame, and StarDetector (with censure-sift's settings, passed after the frame size,
/// so both find the same keypoints) + SIFT descriptors, one thread.
const OPENCV_SCRIPT: &str = r#"
import json, sys, time
import cv2, numpy as np
cv2.setNumThreads(1)
path, w, h = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
max_size, response, projected, binarized, nonmax = map(int, sys.argv[4:9])
frames = np.fromfile(path, dtype=np.uint8).reshape(-1, h, w, 3)
sift = cv2.SIFT_create(nfeatures=70, contrastThreshold=0.03)
star = cv2.xfeatures2d.StarDetector_create(maxSize=max_size, responseThreshold=response,
    lineThresholdProjected=projected, lineThresholdBinarized=binarized, suppressNonmaxSize=nonmax)
desc = cv2.SIFT_create()
def median(f):
    times, found = [], 0
    for rgb in frames:
        t = time.perf_counter()
        found += f(rgb)
        times.append((time.perf_counter() - t) * 1e3)
    times.sort()
    return times[len(times) // 2], found / len(frames)
def sift_one(rgb):
    return len(sift.detectAndCompute(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), None)[0])
def star_one(rgb):
    g = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    return len(desc.compute(g, star.detect(g))[0])
sift_one(frames[0]); star_one(frames[0])
(s, sk), (c, ck) = median(sift_one), median(star_one)
print(json.dumps({"sift": s, "sift_keypoints": sk, "star_sift": c, "star_sift_keypoints": ck, "version": float(cv2.__version__.split(".")[0])}))
"#;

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
    s
}
