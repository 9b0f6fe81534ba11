//! ONNX inference time: SEG per frame and SIM per patch (batch 1, 16 and 64) on each available
//! backend.
//!
//! `cargo bench -p koala-localize --bench model` (tract only), or with ONNX Runtime:
//! `ORT_DYLIB_PATH=.../libonnxruntime.so.1.31.1 cargo bench -p koala-localize --features onnxruntime --bench model`.
//!
//! Models: the committed test models (`tests/data/models/seg-tiny.onnx`, `sim-tiny.onnx`) and,
//! when present, the shipped `models/seg.onnx` and `models/sim-3.onnx`. A hand-written timer
//! (medians of repeated runs), like `benches/localize.rs`.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use koala_localize::model::{
    BackendChoice, ModelKind, ModelRequest, OnnxModel, RuntimeOptions, SEG_FRAME_HEIGHT_PX,
    SEG_FRAME_WIDTH_PX,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Stop repeating a measurement after this long (and at least `MIN_RUNS` runs).
const BUDGET: Duration = Duration::from_secs(3);
const MIN_RUNS: usize = 3;
const MAX_RUNS: usize = 50;

fn random(count: usize, seed: u64) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..count).map(|_| rng.random::<f32>()).collect()
}

/// Median wall time of `f`, after one warm-up call.
fn median_time(mut f: impl FnMut()) -> Duration {
    f();
    let start = Instant::now();
    let mut times = Vec::new();
    while times.len() < MIN_RUNS || (times.len() < MAX_RUNS && start.elapsed() < BUDGET) {
        let t = Instant::now();
        f();
        times.push(t.elapsed());
    }
    times.sort();
    times[times.len() / 2]
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

fn backends() -> Vec<RuntimeOptions> {
    let mut out = vec![
        RuntimeOptions { backend: BackendChoice::Tract, ..RuntimeOptions::default() },
        RuntimeOptions { backend: BackendChoice::Native, ..RuntimeOptions::default() },
    ];
    let ort = RuntimeOptions { backend: BackendChoice::OnnxRuntime, ..RuntimeOptions::default() };
    let probe = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/models/sim-tiny.onnx");
    match OnnxModel::load(&probe, &ModelRequest::new(ModelKind::Sim, None), &ort) {
        Ok(_) => out.push(ort),
        Err(e) => println!("onnxruntime not benchmarked: {e}"),
    }
    out
}

fn bench_seg(path: &Path, options: &RuntimeOptions) {
    let model = match OnnxModel::load(path, &ModelRequest::new(ModelKind::Seg, None), options) {
        Ok(m) => m,
        Err(e) => return println!("{e}"),
    };
    let (h, w) = model.seg_input_size().unwrap_or((SEG_FRAME_HEIGHT_PX, SEG_FRAME_WIDTH_PX));
    let image = random(3 * h * w, 1);
    let t = median_time(|| {
        model.segment_logits(&image, h, w).expect("inference");
    });
    println!("{:>12}  {:<24} SEG {h}x{w}: {:8.2} ms/frame", model.backend(), model.info().name, ms(t));
}

fn bench_sim(path: &Path, options: &RuntimeOptions) {
    let model = match OnnxModel::load(path, &ModelRequest::new(ModelKind::Sim, None), options) {
        Ok(m) => m,
        Err(e) => return println!("{e}"),
    };
    let info = model.info();
    let per = info.patch_channels().unwrap_or(0) * info.patch_size.unwrap_or(0).pow(2);
    for batch in [1usize, 16, 64] {
        let patches = random(batch * per, 2);
        let t = median_time(|| {
            model.describe_patches(&patches, batch).expect("inference");
        });
        println!(
            "{:>12}  {:<24} SIM batch {batch:>2}: {:8.3} ms/patch",
            model.backend(),
            info.name,
            ms(t) / batch as f64
        );
    }
}

fn main() {
    // The library never reads the environment: the bench honours KOALA_NATIVE_SIMD=off itself.
    if koala_localize::baseline_simd_requested(std::env::var(koala_localize::NATIVE_SIMD_ENV).ok().as_deref())
    {
        koala_localize::force_baseline_simd(true);
    }
    println!("native backend loops: {}", koala_localize::model::native_isa());
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let data = root.join("tests/data/models");
    let shipped = root.join("../models");
    let segs: Vec<PathBuf> =
        [data.join("seg-tiny.onnx"), shipped.join("seg.onnx")].into_iter().filter(|p| p.is_file()).collect();
    let sims: Vec<PathBuf> = [data.join("sim-tiny.onnx"), shipped.join("sim-3.onnx")]
        .into_iter()
        .filter(|p| p.is_file())
        .collect();

    for options in backends() {
        for path in &segs {
            bench_seg(path, &options);
        }
        for path in &sims {
            bench_sim(path, &options);
        }
    }
}
