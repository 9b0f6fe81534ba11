//! Query latency of the kNN indexes: one query per call, exact against IVF, on 10⁵ random unit
//! rows of 30 (SIM) and 128 (SIFT) dimensions.
//!
//! `cargo bench -p koala-localize --bench knn` (add `--profile dev` to match `koala bench knn`
//! in a dev build). Recall and build time, and real descriptors, are in `koala bench knn`; this
//! bench is the latency baseline beside the thing measured. Run it with `RAYON_NUM_THREADS=1`
//! for single-thread latency, as `koala bench knn` reports it. A hand-written timer (median
//! and 95th percentile of 50 samples of a batch of queries each), like the other benches:
//! divan, the harness this used to run on, changed the features of shared dependencies and
//! made `cargo test` compile tract a second time.

use std::hint::black_box;
use std::time::Instant;

use koala_localize::geometry::{BruteForceIndex, IvfIndex, KnnIndex, auto_ivf_params, normalize};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Index rows.
const ROWS: usize = 100_000;
/// Distinct queries cycled through, so that no single cached query flatters the index.
const QUERIES: usize = 256;
/// Neighbours per query (the paper's k).
const K: usize = 20;
/// Timed samples per row of the table.
const SAMPLES: usize = 50;

fn main() {
    // The library never reads the environment: the bench honours KOALA_NATIVE_SIMD=off itself.
    if koala_localize::baseline_simd_requested(std::env::var(koala_localize::NATIVE_SIMD_ENV).ok().as_deref())
    {
        koala_localize::force_baseline_simd(true);
    }
    println!("{:<28} {:>12} {:>12}", "index", "median µs", "p95 µs");
    for dim in [30, 128] {
        let index = BruteForceIndex::new(&unit_rows(ROWS, dim, 1), dim).expect("index");
        report(&format!("exact, {dim}-d"), &index, dim);
    }
    // IVF with the lists `IndexConfig::Auto` uses at this size, probing 8, 24 (auto) and 64.
    for dim in [30, 128] {
        for nprobe in [8, 24, 64] {
            let mut params = auto_ivf_params(ROWS);
            params.nprobe = nprobe;
            let index = IvfIndex::new(&unit_rows(ROWS, dim, 1), dim, params).expect("index");
            report(&format!("ivf, {dim}-d, nprobe {nprobe}"), &index, dim);
        }
    }
}

fn unit_rows(n: usize, dim: usize, seed: u64) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut v: Vec<f32> = (0..n * dim).map(|_| rng.random::<f32>() - 0.5).collect();
    v.chunks_exact_mut(dim).for_each(normalize);
    v
}

/// One query at a time, cycling through the queries: the median and 95th percentile of
/// [`SAMPLES`] samples, each the mean of a pass over all the queries, in µs per query.
fn report(name: &str, index: &dyn KnnIndex, dim: usize) {
    let queries = unit_rows(QUERIES, dim, 2);
    let pass = || {
        for q in queries.chunks_exact(dim) {
            black_box(index.search(black_box(q), K).expect("search"));
        }
    };
    pass(); // warm-up
    let mut us: Vec<f64> = (0..SAMPLES)
        .map(|_| {
            let start = Instant::now();
            pass();
            start.elapsed().as_secs_f64() * 1e6 / QUERIES as f64
        })
        .collect();
    us.sort_by(f64::total_cmp);
    println!("{name:<28} {:>12.1} {:>12.1}", us[SAMPLES / 2], us[SAMPLES * 95 / 100]);
}
