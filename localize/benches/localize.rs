//! Per-frame localization time per stage, map-build frames/s, and kNN latency and recall@20.
//!
//! `cargo bench -p koala-localize --bench localize`. A hand-written timer (medians of
//! repeated runs) rather than divan, because the per-stage split comes from the localizer's own
//! [`StageTiming`](koala_localize::StageTiming).
//!
//! - Localization: `tests/data/frame-a.png` against a map of 10⁵ synthetic map points (random
//!   unit descriptors, positions over 12 × 12 m): extraction, kNN (k = 20) and mode (or pose
//!   voting) + RANSAC.
//! - Map building: frames/s of `MapBuilder::add_frames` + `finish` for both methods over
//!   frame-a and frame-b at 32 poses.
//! - kNN: one frame's 70 queries against 10⁵ and 10⁶ rows. Brute force is exact, so its
//!   recall@20 is 1.0 by construction (checked against a plain scan on 10⁵).

use std::path::Path;
use std::time::{Duration, Instant};

use koala_localize::geometry::{BruteForceIndex, KnnIndex, normalize};
use koala_localize::{
    DescriptorSet, EstimateConfig, Extractor, ExtractorOptions, Localizer, Map, MapBuilder, MapConfig,
    MapFrame, MapKeypoint, MapStats, MatchFilter, Method, PixelCalibration, Pose2, RgbImageView,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const DIM: usize = 128;

fn load(name: &str) -> (u32, u32, Vec<u8>) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data").join(name);
    let img = image::open(&path).expect("test frame").to_rgb8();
    (img.width(), img.height(), img.into_raw())
}

fn random_rows(n: usize, seed: u64) -> Vec<f32> {
    random_rows_of(n, DIM, seed)
}

fn random_rows_of(n: usize, dim: usize, seed: u64) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut data: Vec<f32> = (0..n * dim).map(|_| rng.random::<f32>()).collect();
    data.chunks_exact_mut(dim).for_each(normalize);
    data
}

fn synthetic_map(method: Method, n: usize) -> Map {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let keypoints = (0..n)
        .map(|_| MapKeypoint {
            position_in_world_m: [rng.random::<f64>() * 12.0, rng.random::<f64>() * 12.0],
            member_count: 4,
            spread_m: 0.0,
        })
        .collect();
    Map {
        method,
        calibration: PixelCalibration::paper(),
        keypoints,
        descriptors: DescriptorSet {
            kind: method.descriptor_kind(),
            data: random_rows_of(n, method.descriptor_kind().dim(), 6),
        },
        stats: MapStats { frames: 0, keypoints: n as u64, clusters: n as u64, ..Default::default() },
        config: MapConfig::default(),
        models: Vec::new(),
    }
}

fn median(mut v: Vec<Duration>) -> Duration {
    v.sort();
    v[v.len() / 2]
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// The method's extractor on the workspace's shipped models (any backend `auto` picks).
fn extractor(method: Method) -> Extractor {
    // A bench, not the library, reads the environment: KOALA_ONNX_BACKEND picks the backend.
    let backend = std::env::var(koala_localize::model::BACKEND_ENV).ok();
    let runtime =
        koala_localize::model::RuntimeOptions::from_backend_name(backend.as_deref()).expect("backend");
    let options = ExtractorOptions {
        models_dir: Path::new(env!("CARGO_MANIFEST_DIR")).join("../models"),
        runtime,
        ..ExtractorOptions::default()
    };
    method.extractor_with(&PixelCalibration::paper(), &options).expect("extractor")
}

fn bench_localize(frame: &(u32, u32, Vec<u8>)) {
    let view = RgbImageView::new(frame.0, frame.1, &frame.2).expect("frame size");
    for &method in Method::ALL {
        for filter in [MatchFilter::Mode, MatchFilter::Vote] {
            let ex = extractor(method);
            let mut map = synthetic_map(method, 100_000);
            map.models = ex.models();
            let config = EstimateConfig { filter, ..EstimateConfig::default() };
            let loc = Localizer::with_extractor(map, config, ex).expect("localizer");
            let runs: Vec<_> = (0..15).map(|s| loc.localize(view, s).timing).collect();
            let p = loc.localize(view, 0);
            println!(
                "localize {method:>12} vs 1e5 map points, {} filter: extract {:6.2} ms  knn {:6.2} ms  {}+ransac {:6.2} ms  total {:6.2} ms  ({} keypoints, {} matches)",
                filter.name(),
                ms(median(runs.iter().map(|t| t.extract).collect())),
                ms(median(runs.iter().map(|t| t.knn).collect())),
                filter.name(),
                ms(median(runs.iter().map(|t| t.ransac).collect())),
                ms(median(runs.iter().map(|t| t.total()).collect())),
                p.keypoints,
                p.matches,
            );
        }
    }
}

fn bench_map_build(frames: &[(u32, u32, Vec<u8>)]) {
    let cal = PixelCalibration::paper();
    let n = 32;
    let mapping: Vec<MapFrame<'_>> = (0..n)
        .map(|i| {
            let f = &frames[i % frames.len()];
            MapFrame {
                image: RgbImageView::new(f.0, f.1, &f.2).expect("frame size"),
                world_from_camera: Pose2::new(nalgebra::Vector2::new(0.003 * i as f64, 0.0), 0.0),
                frame_id: i as u64,
            }
        })
        .collect();
    for &method in Method::ALL {
        let t = Instant::now();
        let mut b = MapBuilder::with_extractor(extractor(method), cal.clone(), MapConfig::default())
            .expect("builder");
        b.add_frames(&mapping).expect("frames");
        let map = b.finish().expect("map");
        let dt = t.elapsed();
        println!(
            "map build {method:>12}: {n} frames in {:7.1} ms = {:6.1} frames/s on {} threads ({} keypoints, {} clusters)",
            ms(dt),
            n as f64 / dt.as_secs_f64(),
            rayon::current_num_threads(),
            map.stats.keypoints,
            map.stats.clusters,
        );
    }
}

fn bench_knn() {
    let queries = random_rows(70, 99);
    for n in [100_000usize, 1_000_000] {
        let data = random_rows(n, n as u64);
        let t = Instant::now();
        let index = BruteForceIndex::new(&data, DIM).expect("index");
        let build = t.elapsed();
        let _ = index.search(&queries, 20).expect("search");
        let runs: Vec<Duration> = (0..5)
            .map(|_| {
                let t = Instant::now();
                let r = index.search(&queries, 20).expect("search");
                std::hint::black_box(r);
                t.elapsed()
            })
            .collect();
        let recall = if n <= 100_000 {
            format!("{:.3}", recall_at_20(&index, &data, &queries))
        } else {
            "1 (exact)".into()
        };
        println!(
            "knn brute force {n:>8} rows: build {:7.1} ms, 70 queries k=20 {:7.2} ms, recall@20 {recall}",
            ms(build),
            ms(median(runs)),
        );
    }
}

/// Fraction of the true 20 nearest rows (plain scan) that the index returns.
fn recall_at_20(index: &BruteForceIndex, data: &[f32], queries: &[f32]) -> f64 {
    let got = index.search(queries, 20).expect("search");
    let mut hits = 0usize;
    for (q, g) in queries.chunks_exact(DIM).zip(&got) {
        let mut scores: Vec<(f32, u32)> = data
            .chunks_exact(DIM)
            .enumerate()
            .map(|(i, r)| (r.iter().zip(q).map(|(a, b)| a * b).sum::<f32>(), i as u32))
            .collect();
        scores.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        let truth: Vec<u32> = scores[..20].iter().map(|s| s.1).collect();
        hits += g.iter().filter(|(i, _)| truth.contains(i)).count();
    }
    hits as f64 / (20 * queries.len() / DIM) as f64
}

fn main() {
    // The library never reads the environment: the bench honours KOALA_NATIVE_SIMD=off itself.
    if koala_localize::baseline_simd_requested(std::env::var(koala_localize::NATIVE_SIMD_ENV).ok().as_deref())
    {
        koala_localize::force_baseline_simd(true);
    }
    let frames = [load("frame-a.png"), load("frame-b.png")];
    bench_localize(&frames[0]);
    bench_map_build(&frames);
    bench_knn();
}
