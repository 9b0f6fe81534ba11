//! `koala bench knn`: build time, single-thread query latency and recall@k of the kNN indexes,
//! on random unit vectors and on real descriptors, with a maintained ANN library (usearch's
//! HNSW, through Python) measured on the same data in the same run when it is installed.
//!
//! For every data set the exact [`BruteForceIndex`] answers every query first (its answers are
//! the ground truth and its latency the baseline); then one [`IvfIndex`] is built and searched
//! at each `nprobe`, then the peer at each of its settings. Latency is per query (one query per
//! call) on one thread; building and rendering use the calling pool's threads. Results, unlike
//! timings, do not depend on the threads.

mod data;
mod peer;
mod report;

use std::path::PathBuf;
use std::time::Instant;

use koala_localize::ExtractorOptions;
use koala_localize::geometry::{
    AUTO_EXACT_MAX_ROWS, BruteForceIndex, Codes, IvfIndex, IvfParams, KnnIndex, Neighbor, auto_ivf_params,
};
use serde::Serialize;

pub use data::{DataSet, SceneDescriptor};
pub use report::to_markdown;

use crate::{Result, ScenarioError};

/// Progress of the long steps (rendering, queries), for a progress bar.
pub trait Progress: Sync {
    /// A step of `total` units begins.
    fn start(&self, label: &str, total: u64);
    /// One unit is done (called from any thread).
    fn inc(&self);
    /// The step is over.
    fn finish(&self);
}

/// No progress shown.
pub struct Silent;

impl Progress for Silent {
    fn start(&self, _: &str, _: u64) {}
    fn inc(&self) {}
    fn finish(&self) {}
}

/// A scenario whose frames give real descriptors.
#[derive(Clone, Debug)]
pub struct ScenarioSet {
    /// Built-in name or TOML path.
    pub scenario: String,
    /// Which descriptor.
    pub descriptor: SceneDescriptor,
}

/// What to measure.
#[derive(Clone, Debug)]
pub struct KnnBenchOptions {
    /// Rows of the random unit vectors (none: no random sets).
    pub sizes: Vec<usize>,
    /// Dimensions of the random unit vectors.
    pub dims: Vec<usize>,
    /// Queries per data set.
    pub queries: usize,
    /// Neighbours per query.
    pub k: usize,
    /// `.npy` files of float32 `[N, D]`, each with its own query file or `None` (queries held
    /// out of the rows).
    pub descriptors: Vec<(PathBuf, Option<PathBuf>)>,
    /// Scenarios whose rendered frames give real descriptors.
    pub scenarios: Vec<ScenarioSet>,
    /// Where the scenario sets' rows and queries are written as `.npy` (to measure again
    /// without rendering), or `None`.
    pub save_descriptors: Option<PathBuf>,
    /// Besides every real set at full size, the sets of its first N rows, for each N here
    /// below the full size (a smaller floor of the same kind).
    pub real_prefixes: Vec<usize>,
    /// Also measure each real set extended to each of these many rows by a smoothed bootstrap
    /// ([`data::bootstrap`]), when it has fewer.
    pub extend_to: Vec<usize>,
    /// Models and backend for SIM-3 descriptors.
    pub extractor: ExtractorOptions,
    /// IVF lists (default: the auto setting for each size).
    pub nlist: Option<usize>,
    /// IVF lists probed, one row each.
    pub nprobe: Vec<usize>,
    /// IVF row storage, one index each: f32 (IVF-Flat), i8 (IVF-SQ8) and/or pq4 (IVF-PQ4
    /// fast scan).
    pub codes: Vec<Codes>,
    /// Candidates re-ranked a query with i8 or pq4 codes, one row each (empty: the codes'
    /// default).
    pub candidates: Vec<usize>,
    /// A Python with `usearch` for the peer rows (`None`: skipped).
    pub python: Option<PathBuf>,
    /// usearch HNSW `expansion_search` values, one row each per dtype.
    pub peer_ef: Vec<usize>,
    /// Seed of the random vectors and of the query samples.
    pub seed: u64,
    /// The command line, for the report.
    pub command: String,
}

/// One line of the report.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    /// Data set name.
    pub data: String,
    /// `random` or `real`.
    pub source: String,
    /// Index rows.
    pub n: usize,
    /// Dimension.
    pub dim: usize,
    /// Queries.
    pub queries: usize,
    /// Neighbours per query.
    pub k: usize,
    /// `exact`, `ivf` or `usearch-hnsw-f32` / `usearch-hnsw-i8`.
    pub index: String,
    /// IVF lists.
    pub nlist: Option<usize>,
    /// IVF lists probed.
    pub nprobe: Option<usize>,
    /// HNSW `expansion_search`.
    pub ef: Option<usize>,
    /// Candidates re-ranked a query, where set by `--candidates`.
    pub candidates: Option<usize>,
    /// The setting `IndexConfig::Auto` picks for this many rows.
    pub auto: bool,
    /// Build seconds on the pool's threads.
    pub build_s: f64,
    /// Median latency per query, µs, one thread.
    pub median_us: f64,
    /// 95th percentile latency per query, µs.
    pub p95_us: f64,
    /// Time per query when all queries are searched in one call on one thread, µs (a frame's
    /// keypoints are searched so).
    pub batch_us: f64,
    /// Exact median latency over this one's.
    pub speedup: f64,
    /// Mean fraction of the exact k nearest returned.
    pub recall: f64,
    /// Fraction of queries whose exact nearest row comes first.
    pub top1: f64,
}

/// The report.
#[derive(Debug, Serialize)]
pub struct KnnReport {
    /// The command that made it.
    pub command: String,
    /// Neighbours per query.
    pub k: usize,
    /// Threads for building.
    pub threads: usize,
    /// Threads for the latency (always 1).
    pub latency_threads: usize,
    /// The rows.
    pub rows: Vec<Row>,
    /// How each set was made, and what was not measured.
    pub notes: Vec<String>,
}

/// Runs the bench in the current rayon pool. Errors: bad options, an unreadable `.npy`, a
/// scenario that cannot be rendered or described.
pub fn run(options: &KnnBenchOptions, progress: &dyn Progress) -> Result<KnnReport> {
    check(options)?;
    let single = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .map_err(|e| ScenarioError::Bench(format!("cannot start a one-thread pool: {e}")))?;
    let mut rows = Vec::new();
    let mut notes = Vec::new();
    if !options.sizes.is_empty() && !options.dims.is_empty() {
        notes.push(
            "random: Gaussian vectors normalised (uniform on the sphere) with independent random queries, \
             the worst case for any index: no structure to exploit."
                .to_owned(),
        );
    }
    let mut peer_note = None;
    let mut measure = |set: &DataSet, rows: &mut Vec<Row>| -> Result<()> {
        rows.extend(bench_set(set, options, &single, progress, &mut peer_note)?);
        Ok(())
    };
    for &dim in &options.dims {
        for &n in &options.sizes {
            let set = DataSet {
                name: "random".into(),
                source: "random",
                dim,
                rows: data::random_unit_rows(n, dim, options.seed, "bench-knn-rows"),
                queries: data::random_unit_rows(options.queries, dim, options.seed, "bench-knn-queries"),
            };
            measure(&set, &mut rows)?;
        }
    }
    let mut real = Vec::new();
    for (path, queries) in &options.descriptors {
        let (values, n, dim) = crate::npy::read_f32_matrix(path)?;
        let set = match queries {
            None => {
                let set = data::held_out(path, values, dim, options.queries, options.seed)?;
                notes.push(format!(
                    "{}: {n} × {dim} rows from the file; {} of them (seeded) held out as queries.",
                    set.name,
                    set.queries.len() / dim
                ));
                set
            }
            Some(qpath) => {
                let (q, m, qdim) = crate::npy::read_f32_matrix(qpath)?;
                if qdim != dim {
                    return Err(ScenarioError::Invalid {
                        path: qpath.clone(),
                        field: "shape".into(),
                        reason: format!("{qdim} columns, but the rows in {} have {dim}", path.display()),
                    });
                }
                let take = options.queries.min(m);
                notes.push(format!(
                    "{}: {n} × {dim} rows from the file, the first {take} of the {m} rows of {} as queries.",
                    data::file_name(path),
                    data::file_name(qpath)
                ));
                DataSet {
                    name: data::file_name(path).trim_end_matches("-rows.npy").to_owned(),
                    source: "real",
                    dim,
                    rows: values,
                    queries: q[..take * dim].to_vec(),
                }
            }
        };
        real.push(set);
    }
    for s in &options.scenarios {
        let (set, note) = data::scenario_descriptors(
            &s.scenario,
            s.descriptor,
            &options.extractor,
            options.queries,
            options.seed,
            progress,
        )?;
        if let Some(dir) = &options.save_descriptors {
            let stem = set.name.replace([' ', '/'], "-");
            let rows_path = dir.join(format!("{stem}-rows.npy"));
            let q_path = dir.join(format!("{stem}-queries.npy"));
            crate::npy::write(&rows_path, &[set.len(), set.dim], &set.rows)?;
            crate::npy::write(&q_path, &[set.queries.len() / set.dim, set.dim], &set.queries)?;
            notes.push(format!(
                "{}: rows and queries saved as {} and {}.",
                set.name,
                rows_path.display(),
                q_path.display()
            ));
        }
        notes.push(note);
        real.push(set);
    }
    for set in &real {
        let mut sizes: Vec<usize> =
            options.real_prefixes.iter().copied().filter(|&n| n < set.len()).collect();
        sizes.sort_unstable();
        sizes.dedup();
        for n in sizes {
            measure(&set.prefix(n), &mut rows)?;
        }
        measure(set, &mut rows)?;
        let mut extend: Vec<usize> = options.extend_to.iter().copied().filter(|&n| n > set.len()).collect();
        extend.sort_unstable();
        extend.dedup();
        for n in extend {
            check_set_size("extend-to", n, set.dim)?;
            let (big, spread) = data::bootstrap(set, n, options.seed).map_err(|e| {
                ScenarioError::Localize { context: format!("bench knn: {}", set.name), source: e }
            })?;
            notes.push(format!(
                "{}: the {} real rows, then {} copies of them (in order, cycling) each with Gaussian noise \
                 of σ = d/√{} per component, renormalised, where d = {spread:.4} is the median distance from a \
                 real row to its nearest other real row (a smoothed bootstrap: copies fill the space between \
                 the real rows at their own scale); the same real queries.",
                big.name,
                set.len(),
                n - set.len(),
                set.dim
            ));
            measure(&big, &mut rows)?;
        }
    }
    if !options.real_prefixes.is_empty() && !real.is_empty() {
        notes.push(
            "Real sets below their full size are their first N rows: the descriptors of the first mapping \
             frames, a smaller floor of the same kind, queried with the same queries."
                .to_owned(),
        );
    }
    notes.push(format!(
        "auto: the setting `[estimate] index = {{ kind = \"auto\" }}` picks for N rows (exact up to \
         {AUTO_EXACT_MAX_ROWS}, else IVF with nlist = round(2·√N) and nprobe 24)."
    ));
    notes.extend(peer_note);
    Ok(KnnReport {
        command: options.command.clone(),
        k: options.k,
        threads: rayon::current_num_threads(),
        latency_threads: 1,
        rows,
        notes,
    })
}

/// The most f32 values one data set may hold (16 GiB): sizes above it are refused before any
/// allocation instead of aborting on it.
pub const MAX_SET_VALUES: usize = 1 << 32;
/// The most queries a data set may have.
pub const MAX_QUERIES: usize = 10_000_000;

/// Refuses `n` rows of `dim` values above [`MAX_SET_VALUES`], naming the option.
fn check_set_size(option: &str, n: usize, dim: usize) -> Result<()> {
    match n.checked_mul(dim) {
        Some(v) if v <= MAX_SET_VALUES => Ok(()),
        _ => Err(ScenarioError::Bench(format!(
            "--{option}: {n} rows of {dim} values is more than {MAX_SET_VALUES} values (16 GiB of f32)"
        ))),
    }
}

fn check(options: &KnnBenchOptions) -> Result<()> {
    let bad = |field: &str, why: &str| Err(ScenarioError::Bench(format!("--{field}: {why}")));
    for &n in &options.sizes {
        for &dim in &options.dims {
            check_set_size("sizes", n, dim)?;
        }
    }
    // `--extend-to` is checked against each real set's width before its bootstrap; here only
    // what no width allows.
    for &n in &options.extend_to {
        check_set_size("extend-to", n, 1)?;
    }
    if options.queries > MAX_QUERIES {
        return bad("queries", &format!("{} is more than {MAX_QUERIES}", options.queries));
    }
    if options.sizes.contains(&0) {
        return bad("sizes", "every size must be at least 1");
    }
    if options.dims.contains(&0) {
        return bad("dims", "every dimension must be at least 1");
    }
    if options.codes.is_empty() {
        return bad("codes", "give at least one of f32, i8, pq4");
    }
    if options.nprobe.is_empty() || options.nprobe.contains(&0) {
        return bad("nprobe", "give at least one value, each at least 1");
    }
    if options.peer_ef.contains(&0) {
        return bad("peer-ef", "every value must be at least 1");
    }
    if options.queries == 0 {
        return bad("queries", "must be at least 1");
    }
    if options.k == 0 {
        return bad("k", "must be at least 1");
    }
    if options.nlist == Some(0) {
        return bad("nlist", "must be at least 1");
    }
    Ok(())
}

/// Exact first (ground truth, baseline), then IVF at every `nprobe`, then the peer.
fn bench_set(
    set: &DataSet,
    options: &KnnBenchOptions,
    single: &rayon::ThreadPool,
    progress: &dyn Progress,
    peer_note: &mut Option<String>,
) -> Result<Vec<Row>> {
    let dim = set.dim;
    let n = set.len();
    let nq = set.queries.len() / dim;
    let k = options.k;
    let auto = auto_ivf_params(n);
    let base = |index: &str, is_auto| Row {
        data: set.name.clone(),
        source: set.source.to_owned(),
        n,
        dim,
        queries: nq,
        k,
        index: index.to_owned(),
        nlist: None,
        nprobe: None,
        ef: None,
        candidates: None,
        auto: is_auto,
        build_s: 0.0,
        median_us: 0.0,
        p95_us: 0.0,
        batch_us: 0.0,
        speedup: 1.0,
        recall: 1.0,
        top1: 1.0,
    };
    let loc = |e| ScenarioError::Localize { context: format!("bench knn: {}", set.name), source: e };
    // The index keeps at most one list a row; every setting is measured once.
    let nlist = options.nlist.unwrap_or(auto.nlist).min(n);
    let mut probes: Vec<usize> = options.nprobe.iter().map(|&p| p.clamp(1, nlist.max(1))).collect();
    probes.sort_unstable();
    probes.dedup();
    let mut codes_list: Vec<Codes> = Vec::with_capacity(options.codes.len());
    for &codes in &options.codes {
        if !codes_list.contains(&codes) {
            codes_list.push(codes);
        }
    }
    let pools: Vec<Option<usize>> = if options.candidates.is_empty() {
        vec![None]
    } else {
        options.candidates.iter().map(|&c| Some(c)).collect()
    };
    let variants_of = |codes: Codes| -> &'static [&'static str] {
        match codes {
            Codes::F32 => &["ivf"],
            Codes::I8 => &["ivf-sq8", "compact-map"],
            Codes::Pq4 => &["ivf-pq4", "compact-pq4"],
        }
    };
    let searches = 1 + probes.len()
        * codes_list
            .iter()
            .map(|&c| variants_of(c).len() * if c == Codes::F32 { 1 } else { pools.len() })
            .sum::<usize>();
    progress.start(&format!("{} {n}×{dim}", set.name), (nq * searches) as u64);
    let t = Instant::now();
    let exact = BruteForceIndex::new(&set.rows, dim).map_err(loc)?;
    let build_s = t.elapsed().as_secs_f64();
    let (truth, lat) =
        timed_queries(single, &set.queries, dim, progress, |q| exact.search(q, k)).map_err(loc)?;
    let batch_us = timed_batch(single, set, || exact.search(&set.queries, k)).map_err(loc)?;
    drop(exact);
    let exact_median = percentile(&lat, 0.5);
    let mut rows = vec![Row {
        build_s,
        median_us: exact_median,
        p95_us: percentile(&lat, 0.95),
        batch_us,
        ..base("exact", n <= AUTO_EXACT_MAX_ROWS)
    }];
    for &codes in &codes_list {
        let t = Instant::now();
        let mut ivf =
            IvfIndex::new(&set.rows, dim, IvfParams::new(nlist, 1).with_codes(codes)).map_err(loc)?;
        let build_s = t.elapsed().as_secs_f64();
        // Codes are measured twice: re-ranked exactly against the f32 rows, then as a compact
        // map keeps them (no f32 rows, re-ranked by the decoded i8 codes).
        let pools: &[Option<usize>] = if codes == Codes::F32 { &[None] } else { &pools };
        for (v, &name) in variants_of(codes).iter().enumerate() {
            if v == 1 {
                ivf.drop_rows();
            }
            for (&nprobe, &pool) in probes.iter().flat_map(|p| pools.iter().map(move |c| (p, c))) {
                let search = |q: &[f32]| ivf.search_candidates(q, k, nprobe, pool);
                let (got, lat) = timed_queries(single, &set.queries, dim, progress, search).map_err(loc)?;
                let batch_us = timed_batch(single, set, || search(&set.queries)).map_err(loc)?;
                let (recall, top1) = recall(&got, &truth);
                let median = percentile(&lat, 0.5);
                let is_auto = codes == Codes::F32
                    && n > AUTO_EXACT_MAX_ROWS
                    && ivf.nlist() == auto.nlist
                    && nprobe == auto.nprobe;
                rows.push(Row {
                    build_s,
                    median_us: median,
                    p95_us: percentile(&lat, 0.95),
                    batch_us,
                    speedup: exact_median / median.max(1e-9),
                    recall,
                    top1,
                    nlist: Some(ivf.nlist()),
                    nprobe: Some(nprobe),
                    candidates: pool,
                    ..base(name, is_auto)
                });
            }
        }
    }
    progress.finish();
    if let Some(python) = &options.python {
        match peer::usearch(python, set, k, &options.peer_ef, rayon::current_num_threads()) {
            Ok((peer_rows, version)) => {
                *peer_note = Some(format!(
                    "usearch {version} (a maintained ANN library, through its Python package; a peer \
                     reference, never a dependency): HNSW with connectivity 16 and expansion_add 128, cosine \
                     metric, built on the pool's threads; each query timed alone in a Python loop on one \
                     thread, so its latency includes a few µs of Python call overhead."
                ));
                for p in peer_rows {
                    let (recall, top1) = recall(&p.neighbors, &truth);
                    rows.push(Row {
                        build_s: p.build_s,
                        median_us: p.median_us,
                        p95_us: p.p95_us,
                        batch_us: p.batch_us,
                        speedup: exact_median / p.median_us.max(1e-9),
                        recall,
                        top1,
                        ef: Some(p.ef),
                        ..base(&p.index, false)
                    });
                }
            }
            Err(e) => *peer_note = Some(format!("usearch not measured: {e}")),
        }
    } else if peer_note.is_none() {
        *peer_note = Some(
            "usearch not measured: `--no-peer`, or no Python found (`--python`, KOALA_PYREF or .venv)".into(),
        );
    }
    Ok(rows)
}

/// Every query alone, in the one-thread pool: the answers and the latencies in µs.
fn timed_queries(
    single: &rayon::ThreadPool,
    queries: &[f32],
    dim: usize,
    progress: &dyn Progress,
    search: impl Fn(&[f32]) -> std::result::Result<Vec<Vec<Neighbor>>, koala_localize::LocalizeError>
    + Send
    + Sync,
) -> std::result::Result<(Vec<Vec<Neighbor>>, Vec<f64>), koala_localize::LocalizeError> {
    single.install(|| {
        // One untimed warm-up query.
        if let Some(q) = queries.chunks_exact(dim).next() {
            search(q)?;
        }
        let mut out = Vec::with_capacity(queries.len() / dim);
        let mut lat = Vec::with_capacity(queries.len() / dim);
        for q in queries.chunks_exact(dim) {
            let t = Instant::now();
            let r = search(q)?;
            lat.push(t.elapsed().as_secs_f64() * 1e6);
            out.push(r.into_iter().next().unwrap_or_default());
            progress.inc();
        }
        Ok((out, lat))
    })
}

/// All queries in one call on one thread: µs per query.
fn timed_batch(
    single: &rayon::ThreadPool,
    set: &DataSet,
    search: impl Fn() -> std::result::Result<Vec<Vec<Neighbor>>, koala_localize::LocalizeError> + Send + Sync,
) -> std::result::Result<f64, koala_localize::LocalizeError> {
    single.install(|| {
        let t = Instant::now();
        search()?;
        Ok(t.elapsed().as_secs_f64() * 1e6 / (set.queries.len() / set.dim).max(1) as f64)
    })
}

/// recall@k (mean fraction of the true lists found) and the top-1 rate.
fn recall(got: &[Vec<Neighbor>], truth: &[Vec<Neighbor>]) -> (f64, f64) {
    let (mut hits, mut total, mut top1) = (0usize, 0usize, 0usize);
    for (g, t) in got.iter().zip(truth) {
        total += t.len();
        hits += t.iter().filter(|n| g.iter().any(|m| m.0 == n.0)).count();
        top1 += usize::from(!t.is_empty() && g.first().map(|m| m.0) == t.first().map(|m| m.0));
    }
    let nq = truth.len().max(1) as f64;
    (if total == 0 { 1.0 } else { hits as f64 / total as f64 }, top1 as f64 / nq)
}

/// The `p` quantile (nearest rank) of `values`.
fn percentile(values: &[f64], p: f64) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let rank = ((p * v.len() as f64).ceil() as usize).clamp(1, v.len());
    v[rank - 1]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recall_and_percentiles() {
        let truth = vec![vec![(1, 0.0), (2, 0.1)], vec![(3, 0.0), (4, 0.2)]];
        let got = vec![vec![(2, 0.1), (1, 0.0)], vec![(3, 0.0), (9, 0.3)]];
        assert_eq!(recall(&got, &truth), (0.75, 0.5));
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(percentile(&v, 0.5), 50.0);
        assert_eq!(percentile(&v, 0.95), 95.0);
    }

    #[test]
    fn a_small_random_run_gives_exact_and_ivf_rows() {
        let options = KnnBenchOptions {
            sizes: vec![3000],
            dims: vec![8],
            queries: 20,
            k: 5,
            descriptors: Vec::new(),
            scenarios: Vec::new(),
            save_descriptors: None,
            real_prefixes: Vec::new(),
            extend_to: Vec::new(),
            extractor: ExtractorOptions::default(),
            nlist: Some(20),
            nprobe: vec![1, 20],
            codes: vec![Codes::F32],
            candidates: Vec::new(),
            python: None,
            peer_ef: vec![16],
            seed: 1,
            command: "test".into(),
        };
        let report = run(&options, &Silent).unwrap();
        let kinds: Vec<_> = report.rows.iter().map(|r| (r.index.as_str(), r.nprobe)).collect();
        assert_eq!(kinds, [("exact", None), ("ivf", Some(1)), ("ivf", Some(20))]);
        // All lists probed is exact search.
        assert_eq!(report.rows[2].recall, 1.0);
        assert!(report.rows[1].recall < 1.0);
        let bad = KnnBenchOptions { nprobe: vec![0], ..options.clone() };
        assert!(run(&bad, &Silent).unwrap_err().to_string().contains("--nprobe"));
        // Sizes that would not fit in memory are refused before anything is allocated.
        let huge = KnnBenchOptions { sizes: vec![1 << 40], ..options.clone() };
        assert!(run(&huge, &Silent).unwrap_err().to_string().contains("--sizes"));
        let huge = KnnBenchOptions { extend_to: vec![usize::MAX], ..options.clone() };
        assert!(run(&huge, &Silent).unwrap_err().to_string().contains("--extend-to"));
        let huge = KnnBenchOptions { queries: MAX_QUERIES + 1, ..options };
        assert!(run(&huge, &Silent).unwrap_err().to_string().contains("--queries"));
    }
}
