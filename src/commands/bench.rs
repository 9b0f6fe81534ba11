//! `koala bench knn`: build time, single-thread query latency and recall@k of the kNN indexes,
//! on random unit vectors and on real descriptors.
//!
//! For every data set the exact [`BruteForceIndex`] answers every query first (its answers are
//! the ground truth and its latency the baseline); then one [`IvfIndex`] is built and searched
//! at each `nprobe`. Latency is per query (one query per call) in a one-thread pool; building
//! and rendering use `--jobs` threads. Results, unlike timings, do not depend on the threads.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, bail};
use koala_localize::RgbImageView;
use koala_localize::geometry::{
    AUTO_EXACT_MAX_ROWS, BruteForceIndex, IvfIndex, IvfParams, KnnIndex, Neighbor, auto_ivf_params, normalize,
};
use koala_localize::sift::Sift;
use koala_scenarios::localization::write_atomic;
use koala_scenarios::synth::{PreparedRun, World};
use koala_synth::dataset::RunKind;
use koala_synth::rng::{derive_seed, hash_unit, mix64};
use rayon::prelude::*;
use serde::Serialize;

use super::progress::Bar;
use crate::cli::{BenchArgs, BenchCommand, BenchKnnArgs, BenchPipelineArgs};

/// Descriptors per evaluation frame assumed when choosing how many frames to render for the
/// queries of a scenario (SIFT keeps at most 70; rendering twice the need leaves room).
const QUERY_DESCRIPTORS_PER_FRAME: usize = 35;
/// Frames rendered and described at once (bounds memory).
const RENDER_BATCH: usize = 64;

pub fn run(args: &BenchArgs, json: bool) -> anyhow::Result<()> {
    match &args.command {
        Some(BenchCommand::Knn(knn_args)) => knn(knn_args, json),
        None => pipeline(&args.pipeline, json),
    }
}

/// `koala bench`: the table of every stage.
fn pipeline(args: &BenchPipelineArgs, json: bool) -> anyhow::Result<()> {
    let python = if args.no_opencv {
        None
    } else {
        args.python
            .clone()
            .or_else(|| std::env::var_os("KOALA_PYREF").filter(|v| !v.is_empty()).map(Into::into))
            .or_else(|| Some(Path::new(".venv/bin/python").to_path_buf()).filter(|p| p.is_file()))
    };
    let options = koala_scenarios::bench::BenchOptions {
        scenario: args.scenario.clone(),
        frames: args.frames,
        map_points: args.map_points,
        models_dir: super::localize::models_dir(&args.models),
        jobs: args.jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, usize::from)),
        python,
    };
    let report = koala_scenarios::bench::run_bench(&options)?;
    let markdown = koala_scenarios::bench::to_markdown(&report);
    std::fs::create_dir_all(&args.out).with_context(|| format!("{}", args.out.display()))?;
    write_atomic(&args.out.join("bench.json"), serde_json::to_string_pretty(&report)?.as_bytes())?;
    write_atomic(&args.out.join("bench.md"), markdown.as_bytes())?;
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{markdown}");
        eprintln!("wrote {}", args.out.join("bench.md").display());
    }
    Ok(())
}

/// Where a data set comes from.
struct DataSet {
    /// Name in the report, e.g. `random`, `ci-small SIFT`, a file name.
    name: String,
    /// `random` or `real`.
    source: &'static str,
    dim: usize,
    /// Index rows, `n × dim`.
    rows: Vec<f32>,
    /// Query rows, `m × dim`.
    queries: Vec<f32>,
}

/// One line of the report.
#[derive(Clone, Debug, Serialize)]
struct Row {
    data: String,
    source: String,
    n: usize,
    dim: usize,
    queries: usize,
    k: usize,
    /// `exact` or `ivf`.
    index: String,
    nlist: Option<usize>,
    nprobe: Option<usize>,
    /// The setting `IndexConfig::Auto` picks for this many rows.
    auto: bool,
    build_s: f64,
    median_us: f64,
    p95_us: f64,
    /// Exact median latency over this one's.
    speedup: f64,
    /// Mean fraction of the exact k nearest returned.
    recall: f64,
    /// Fraction of queries whose exact nearest row comes first.
    top1: f64,
}

#[derive(Debug, Serialize)]
struct Report {
    command: String,
    k: usize,
    threads: usize,
    latency_threads: usize,
    rows: Vec<Row>,
    notes: Vec<String>,
}

fn knn(args: &BenchKnnArgs, json: bool) -> anyhow::Result<()> {
    check_args(args)?;
    let pool =
        rayon::ThreadPoolBuilder::new().num_threads(args.jobs.unwrap_or(0)).build().context("--jobs")?;
    let single = rayon::ThreadPoolBuilder::new().num_threads(1).build().context("one-thread pool")?;
    let mut rows = Vec::new();
    let mut notes = vec![
        "random: Gaussian vectors normalised (uniform on the sphere) with independent random queries, \
         the worst case for any index: no structure to exploit."
            .to_owned(),
    ];
    let measure = |set: DataSet, rows: &mut Vec<Row>| -> anyhow::Result<()> {
        let new = pool.install(|| bench_set(&set, args, &single, json))?;
        if !json {
            eprint!("{}", table(&new, args.k));
        }
        rows.extend(new);
        Ok(())
    };
    for &dim in &args.dims {
        for &n in &args.sizes {
            let set = DataSet {
                name: "random".into(),
                source: "random",
                dim,
                rows: pool.install(|| random_unit_rows(n, dim, args.seed, "bench-knn-rows")),
                queries: pool.install(|| random_unit_rows(args.queries, dim, args.seed, "bench-knn-queries")),
            };
            measure(set, &mut rows)?;
        }
    }
    for path in &args.descriptors {
        let (data, n, dim) = read_npy_f32(path)?;
        let set = held_out(path, data, n, dim, args.queries, args.seed)?;
        notes.push(format!(
            "{}: {n} × {dim} rows from the file; {} of them (seeded) held out as queries.",
            set.name,
            set.queries.len() / dim
        ));
        measure(set, &mut rows)?;
    }
    if !args.no_scenario {
        let (set, note) = pool.install(|| scenario_sift(&args.scenario, args.queries, args.seed, json))?;
        notes.push(note);
        measure(set, &mut rows)?;
    }
    notes.push(format!(
        "auto: the setting `[estimate] index = {{ kind = \"auto\" }}` picks for N rows (exact up to \
         {AUTO_EXACT_MAX_ROWS}, else IVF with nlist = round(2·√N) and nprobe 24)."
    ));
    let report = Report {
        command: std::iter::once("koala".to_owned())
            .chain(std::env::args().skip(1))
            .collect::<Vec<_>>()
            .join(" "),
        k: args.k,
        threads: pool.current_num_threads(),
        latency_threads: 1,
        rows,
        notes,
    };
    let markdown = to_markdown(&report);
    let json_path = args.out.join("bench-knn.json");
    let md_path = args.out.join("bench-knn.md");
    write_atomic(&json_path, serde_json::to_string_pretty(&report)?.as_bytes())?;
    write_atomic(&md_path, markdown.as_bytes())?;
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{markdown}");
        eprintln!("report -> {} (+ {})", json_path.display(), md_path.display());
    }
    Ok(())
}

fn check_args(args: &BenchKnnArgs) -> anyhow::Result<()> {
    if args.sizes.contains(&0) {
        bail!("--sizes: every size must be at least 1");
    }
    if args.dims.contains(&0) {
        bail!("--dims: every dimension must be at least 1");
    }
    if args.nprobe.is_empty() || args.nprobe.contains(&0) {
        bail!("--nprobe: give at least one value, each at least 1");
    }
    if args.queries == 0 {
        bail!("--queries: must be at least 1");
    }
    if args.k == 0 {
        bail!("--k: must be at least 1");
    }
    if args.nlist == Some(0) {
        bail!("--nlist: must be at least 1");
    }
    Ok(())
}

/// Exact first (ground truth, baseline), then IVF at every `nprobe`.
fn bench_set(
    set: &DataSet,
    args: &BenchKnnArgs,
    single: &rayon::ThreadPool,
    quiet: bool,
) -> anyhow::Result<Vec<Row>> {
    let dim = set.dim;
    let n = set.rows.len() / dim;
    let nq = set.queries.len() / dim;
    let k = args.k;
    let label = format!("{} {n}×{dim}", set.name);
    let auto = auto_ivf_params(n);
    let base = |index: &str, nlist, nprobe, is_auto| Row {
        data: set.name.clone(),
        source: set.source.to_owned(),
        n,
        dim,
        queries: nq,
        k,
        index: index.to_owned(),
        nlist,
        nprobe,
        auto: is_auto,
        build_s: 0.0,
        median_us: 0.0,
        p95_us: 0.0,
        speedup: 1.0,
        recall: 1.0,
        top1: 1.0,
    };
    let progress = Bar::new(quiet, &label, 28, nq as u64 * (1 + args.nprobe.len() as u64), "queries");
    let t = Instant::now();
    let exact = BruteForceIndex::new(&set.rows, dim)?;
    let build_s = t.elapsed().as_secs_f64();
    let (truth, lat) = timed_queries(single, &set.queries, dim, &progress, |q| exact.search(q, k))?;
    drop(exact);
    let exact_median = percentile(&lat, 0.5);
    let mut rows = vec![Row {
        build_s,
        median_us: exact_median,
        p95_us: percentile(&lat, 0.95),
        ..base("exact", None, None, n <= AUTO_EXACT_MAX_ROWS)
    }];
    let nlist = args.nlist.unwrap_or(auto.nlist);
    let t = Instant::now();
    let ivf = IvfIndex::new(&set.rows, dim, IvfParams::new(nlist, 1))?;
    let build_s = t.elapsed().as_secs_f64();
    let mut probes: Vec<usize> = args.nprobe.iter().map(|&p| p.min(ivf.nlist())).collect();
    probes.sort_unstable();
    probes.dedup();
    for nprobe in probes {
        let (got, lat) =
            timed_queries(single, &set.queries, dim, &progress, |q| ivf.search_nprobe(q, k, nprobe))?;
        let (recall, top1) = recall(&got, &truth);
        let median = percentile(&lat, 0.5);
        let is_auto = n > AUTO_EXACT_MAX_ROWS && ivf.nlist() == auto.nlist && nprobe == auto.nprobe;
        rows.push(Row {
            build_s,
            median_us: median,
            p95_us: percentile(&lat, 0.95),
            speedup: exact_median / median.max(1e-9),
            recall,
            top1,
            ..base("ivf", Some(ivf.nlist()), Some(nprobe), is_auto)
        });
    }
    progress.finish();
    Ok(rows)
}

/// Every query alone, in the one-thread pool: the answers and the latencies in µs.
fn timed_queries(
    single: &rayon::ThreadPool,
    queries: &[f32],
    dim: usize,
    progress: &Bar,
    search: impl Fn(&[f32]) -> Result<Vec<Vec<Neighbor>>, koala_localize::LocalizeError> + Send + Sync,
) -> anyhow::Result<(Vec<Vec<Neighbor>>, Vec<f64>)> {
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

/// `n` unit vectors of dimension `dim`: Gaussian components (Box–Muller on counter hashes of
/// the seed, the stream and the element index), normalised. The same for any thread count.
fn random_unit_rows(n: usize, dim: usize, seed: u64, stream: &str) -> Vec<f32> {
    let base = derive_seed(seed, stream, &[dim as u64]);
    let mut v = vec![0.0f32; n * dim];
    v.par_chunks_mut(dim).enumerate().for_each(|(i, row)| {
        for (d, x) in row.iter_mut().enumerate() {
            let h = mix64(base ^ mix64((i * dim + d) as u64));
            let u1 = 1.0 - hash_unit(h);
            let u2 = hash_unit(mix64(h ^ 0x5bd1_e995));
            *x = ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32;
        }
        normalize(row);
    });
    v
}

/// Splits `n` rows into index rows and `min(queries, n / 2)` held-out query rows (a seeded
/// sample); the index keeps the others in file order.
fn held_out(
    path: &Path,
    data: Vec<f32>,
    n: usize,
    dim: usize,
    queries: usize,
    seed: u64,
) -> anyhow::Result<DataSet> {
    if n < 2 {
        bail!("{}: {n} rows; at least 2 are needed (index and queries)", path.display());
    }
    let m = queries.min(n / 2);
    let picked = sample_indices(n, m, derive_seed(seed, "bench-knn-held-out", &[]));
    let mut is_query = vec![false; n];
    for &i in &picked {
        is_query[i] = true;
    }
    let mut rows = Vec::with_capacity((n - m) * dim);
    for (i, r) in data.chunks_exact(dim).enumerate() {
        if !is_query[i] {
            rows.extend_from_slice(r);
        }
    }
    let mut q = Vec::with_capacity(m * dim);
    for &i in &picked {
        q.extend_from_slice(&data[i * dim..(i + 1) * dim]);
    }
    let name =
        path.file_name().map_or_else(|| path.display().to_string(), |f| f.to_string_lossy().into_owned());
    Ok(DataSet { name, source: "real", dim, rows, queries: q })
}

/// `m` distinct indices of `0..n` (a partial Fisher–Yates shuffle on counter hashes), in
/// sample order.
fn sample_indices(n: usize, m: usize, seed: u64) -> Vec<usize> {
    let mut perm: Vec<usize> = (0..n).collect();
    for i in 0..m.min(n) {
        let j = i + (mix64(seed ^ mix64(i as u64)) % (n - i) as u64) as usize;
        perm.swap(i, j);
    }
    perm.truncate(m.min(n));
    perm
}

/// SIFT descriptors of a scenario rendered here: every mapping frame's as the index, and as
/// queries a seeded sample of the descriptors of evenly spaced evaluation frames.
fn scenario_sift(name: &str, queries: usize, seed: u64, quiet: bool) -> anyhow::Result<(DataSet, String)> {
    let scenario = koala_scenarios::load(name)?;
    let world = World::new(&scenario)?;
    let sift = Sift::default();
    let plans = scenario.runs()?;
    let mut map_frames = Vec::new();
    let mut eval_frames = Vec::new();
    for plan in plans {
        let kind = plan.kind;
        let run = Arc::new(PreparedRun::new(&scenario, &world.camera, plan)?);
        for &k in &run.frame_indices {
            match kind {
                RunKind::Mapping => map_frames.push((Arc::clone(&run), k)),
                RunKind::Evaluation => eval_frames.push((Arc::clone(&run), k)),
                RunKind::Imported => {}
            }
        }
    }
    if map_frames.is_empty() || eval_frames.is_empty() {
        bail!("scenario `{}` needs mapping and evaluation runs for `koala bench knn`", scenario.name);
    }
    let wanted = queries.div_ceil(QUERY_DESCRIPTORS_PER_FRAME).clamp(1, eval_frames.len());
    let eval_pick: Vec<_> =
        (0..wanted).map(|j| eval_frames[j * eval_frames.len() / wanted].clone()).collect();
    let bar =
        Bar::new(quiet, &format!("{} frames", scenario.name), 28, (map_frames.len() + wanted) as u64, "");
    let rows = describe_frames(&world, &sift, &map_frames, &bar);
    let pool_q = describe_frames(&world, &sift, &eval_pick, &bar);
    bar.finish();
    let dim = 128;
    let available = pool_q.len() / dim;
    if rows.is_empty() || available == 0 {
        bail!("scenario `{}`: SIFT found no keypoints in its frames", scenario.name);
    }
    let picked =
        sample_indices(available, queries.min(available), derive_seed(seed, "bench-knn-queries", &[]));
    let mut q = Vec::with_capacity(picked.len() * dim);
    for &i in &picked {
        q.extend_from_slice(&pool_q[i * dim..(i + 1) * dim]);
    }
    let note = format!(
        "{} SIFT: real descriptors of frames rendered here (sift-sift's SIFT, 70 keypoints per frame at \
         most): {} rows from all {} mapping frames; {} queries sampled from the {available} descriptors of \
         {wanted} evenly spaced evaluation frames (runs {}). Real data at 1e6 rows would need about 15 000 \
         frames rendered and described: not affordable here, so 1e6 is measured on random vectors only.",
        scenario.name,
        rows.len() / dim,
        map_frames.len(),
        picked.len(),
        scenario
            .runs()?
            .iter()
            .filter(|p| p.kind == RunKind::Evaluation)
            .map(|p| p.name.clone())
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok((DataSet { name: format!("{} SIFT", scenario.name), source: "real", dim, rows, queries: q }, note))
}

/// Renders and describes frames in parallel, in order; the descriptors of all, row-major.
fn describe_frames(world: &World, sift: &Sift, frames: &[(Arc<PreparedRun>, u64)], bar: &Bar) -> Vec<f32> {
    let mut out = Vec::new();
    for batch in frames.chunks(RENDER_BATCH) {
        let chunk = batch.len().div_ceil(rayon::current_num_threads().max(1)).max(1);
        let described: Vec<Vec<f32>> = batch
            .par_chunks(chunk)
            .map(|task| {
                let mut out = Vec::new();
                let mut cache: Option<(u64, koala_synth::TileCache)> = None;
                for (run, k) in task {
                    let floor = world.floor_for(&run.plan);
                    let key = u64::from(run.plan.wear);
                    if cache.as_ref().is_none_or(|(w, _)| *w != key) {
                        cache = Some((key, world.camera.tile_cache(Arc::clone(floor))));
                    }
                    let Some((_, tiles)) = cache.as_mut() else { continue };
                    let frame = run.render_frame_with(&world.camera, tiles, *k, false);
                    match RgbImageView::new(frame.width_px, frame.height_px, &frame.rgb) {
                        Some(view) => out.push(sift.detect_and_describe(view).1.data),
                        None => out.push(Vec::new()),
                    }
                    bar.inc();
                }
                out
            })
            .collect::<Vec<_>>()
            .into_iter()
            .flatten()
            .collect();
        for d in described {
            out.extend(d);
        }
    }
    out
}

/// Reads a `.npy` file of little-endian float32 `[N, D]` (C order). Errors name the file and
/// the header field at fault.
fn read_npy_f32(path: &Path) -> anyhow::Result<(Vec<f32>, usize, usize)> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    parse_npy_f32(&bytes).with_context(|| format!("{}: not a float32 [N, D] .npy file", path.display()))
}

fn parse_npy_f32(bytes: &[u8]) -> anyhow::Result<(Vec<f32>, usize, usize)> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        bail!("no `\\x93NUMPY` magic");
    }
    let (header_len, start): (usize, usize) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => {
            (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12)
        }
        v => bail!("format version {v} is not 1, 2 or 3"),
    };
    let end = start.checked_add(header_len).filter(|&e| e <= bytes.len()).context("header: truncated")?;
    let header = std::str::from_utf8(&bytes[start..end]).context("header: not UTF-8")?;
    let descr = header_value(header, "descr")?;
    if !matches!(descr, "'<f4'" | "\"<f4\"") {
        bail!("header field `descr` is {descr}, expected '<f4' (little-endian float32)");
    }
    let fortran = header_value(header, "fortran_order")?;
    if fortran != "False" {
        bail!("header field `fortran_order` is {fortran}, expected False (C order)");
    }
    let shape = header_value(header, "shape")?;
    let dims: Vec<usize> = shape
        .trim_start_matches('(')
        .trim_end_matches(')')
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>().map_err(|_| anyhow::anyhow!("header field `shape`: `{s}` is not a size")))
        .collect::<anyhow::Result<_>>()?;
    let [n, d] = dims[..] else {
        bail!("header field `shape` is {shape}, expected two dimensions (N, D)");
    };
    if d == 0 {
        bail!("header field `shape` is {shape}: D must be at least 1");
    }
    let data = &bytes[end..];
    let expected =
        n.checked_mul(d).and_then(|v| v.checked_mul(4)).context("header field `shape`: too large")?;
    if data.len() != expected {
        bail!("data: {} bytes, but `shape` {shape} of float32 needs {expected}", data.len());
    }
    let values = data.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
    Ok((values, n, d))
}

/// The text of `key`'s value in a `.npy` header dict (`{'descr': '<f4', 'shape': (3, 2), …}`).
fn header_value<'a>(header: &'a str, key: &str) -> anyhow::Result<&'a str> {
    let missing = || anyhow::anyhow!("header field `{key}` is missing");
    let at = header
        .find(&format!("'{key}'"))
        .or_else(|| header.find(&format!("\"{key}\"")))
        .ok_or_else(missing)?;
    let rest = header[at + key.len() + 2..].trim_start();
    let rest = rest.strip_prefix(':').ok_or_else(missing)?.trim_start();
    let len = match rest.chars().next() {
        Some('(') => rest.find(')').map(|i| i + 1),
        Some(q @ ('\'' | '"')) => rest[1..].find(q).map(|i| i + 2),
        Some(_) => rest.find([',', '}']),
        None => None,
    }
    .ok_or_else(|| anyhow::anyhow!("header field `{key}`: unterminated value"))?;
    Ok(rest[..len].trim())
}

fn table(rows: &[Row], k: usize) -> String {
    let mut s = format!(
        "| data | N | dim | index | build s | median µs | p95 µs | speed-up | recall@{k} | top-1 |\n\
         |---|---:|---:|---|---:|---:|---:|---:|---:|---:|\n"
    );
    for r in rows {
        let index = match (r.nlist, r.nprobe) {
            (Some(l), Some(p)) => format!("ivf {l}/{p}"),
            _ => r.index.clone(),
        };
        let index = if r.auto { format!("**{index} (auto)**") } else { index };
        s += &format!(
            "| {} | {} | {} | {index} | {:.2} | {:.0} | {:.0} | {:.1}× | {:.3} | {:.3} |\n",
            r.data, r.n, r.dim, r.build_s, r.median_us, r.p95_us, r.speedup, r.recall, r.top1
        );
    }
    s
}

fn to_markdown(report: &Report) -> String {
    let mut s = format!(
        "# kNN indexes: build time, query latency, recall@{k}\n\n\
         `{}`\n\n\
         Build on {} threads; latency per query (one query per call) on 1 thread, median and p95 over \
         the queries. `ivf L/P`: IVF-Flat with L lists, P probed. recall@{k}: the mean fraction of the \
         exact {k} nearest (cosine, ties to the lower index) that the index returns; top-1: the \
         fraction of queries whose exact nearest row comes first; speed-up: exact median over this \
         median. The exact index has recall 1 by definition.\n\n",
        report.command,
        report.threads,
        k = report.k
    );
    s += &table(&report.rows, report.k);
    s += "\n";
    for n in &report.notes {
        s += &format!("- {n}\n");
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn npy(descr: &str, shape: &str, values: &[f32]) -> Vec<u8> {
        let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
        while (10 + header.len() + 1) % 64 != 0 {
            header.push(' ');
        }
        header.push('\n');
        let mut b = b"\x93NUMPY\x01\x00".to_vec();
        b.extend_from_slice(&(header.len() as u16).to_le_bytes());
        b.extend_from_slice(header.as_bytes());
        for v in values {
            b.extend_from_slice(&v.to_le_bytes());
        }
        b
    }

    #[test]
    fn npy_reads_float32_matrices_and_names_the_bad_field() {
        let (v, n, d) = parse_npy_f32(&npy("<f4", "(2, 3)", &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0])).unwrap();
        assert_eq!((n, d), (2, 3));
        assert_eq!(v, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        let err = |b: &[u8]| format!("{:#}", parse_npy_f32(b).unwrap_err());
        assert!(err(&npy("<f8", "(2, 3)", &[0.0; 6])).contains("`descr`"));
        assert!(err(&npy("<f4", "(6,)", &[0.0; 6])).contains("`shape`"));
        assert!(err(&npy("<f4", "(2, 4)", &[0.0; 6])).contains("data: 24 bytes"));
        assert!(err(b"PK\x03\x04 not npy").contains("magic"));
        let mut fortran = npy("<f4", "(2, 3)", &[0.0; 6]);
        let at = fortran.windows(5).position(|w| w == b"False").unwrap();
        fortran[at..at + 5].copy_from_slice(b"True ");
        assert!(err(&fortran).contains("`fortran_order`"));
    }

    #[test]
    fn random_rows_are_unit_and_seeded_and_samples_distinct() {
        let a = random_unit_rows(50, 7, 1, "s");
        assert_eq!(a, random_unit_rows(50, 7, 1, "s"));
        assert_ne!(a, random_unit_rows(50, 7, 2, "s"));
        for r in a.chunks_exact(7) {
            let n: f32 = r.iter().map(|v| v * v).sum();
            assert!((n - 1.0).abs() < 1e-5);
        }
        let mut s = sample_indices(100, 40, 9);
        assert_eq!(s, sample_indices(100, 40, 9));
        s.sort_unstable();
        s.dedup();
        assert_eq!(s.len(), 40);
    }

    #[test]
    fn recall_and_percentiles() {
        let truth = vec![vec![(1, 0.0), (2, 0.1)], vec![(3, 0.0), (4, 0.2)]];
        let got = vec![vec![(2, 0.1), (1, 0.0)], vec![(3, 0.0), (9, 0.3)]];
        assert_eq!(recall(&got, &truth), (0.75, 0.5));
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(percentile(&v, 0.5), 50.0);
        assert_eq!(percentile(&v, 0.95), 95.0);
    }
}
