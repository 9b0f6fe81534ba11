//! `koala bench` and `koala bench knn`: the options resolved, the bench run in koala-scenarios
//! ([`koala_scenarios::bench`], [`koala_scenarios::knn_bench`]), the report written.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use anyhow::{Context, bail};
use koala_localize::geometry::Codes;
use koala_scenarios::knn_bench::{KnnBenchOptions, Progress, ScenarioSet, SceneDescriptor};
use koala_scenarios::outputs::write_atomic;

use super::progress::Bar;
use crate::cli::{BenchArgs, BenchCommand, BenchKnnArgs, BenchPipelineArgs};

pub fn run(args: &BenchArgs, json: bool) -> anyhow::Result<()> {
    match &args.command {
        Some(BenchCommand::Knn(knn_args)) => knn(knn_args, json),
        None => pipeline(&args.pipeline, json),
    }
}

/// `koala bench`: the table of every stage.
fn pipeline(args: &BenchPipelineArgs, json: bool) -> anyhow::Result<()> {
    let python = if args.no_opencv { None } else { reference_python(args.python.as_ref()) };
    let options = koala_scenarios::bench::BenchOptions {
        scenario: args.scenario.clone(),
        frames: args.frames,
        map_points: args.map_points,
        extractor: super::models::configured_extractor(&args.models)?,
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

/// The Python of the peer references: `--python`, else `$KOALA_PYREF`, else `.venv/bin/python`
/// when it exists.
fn reference_python(given: Option<&PathBuf>) -> Option<PathBuf> {
    given
        .cloned()
        .or_else(|| std::env::var_os("KOALA_PYREF").filter(|v| !v.is_empty()).map(Into::into))
        .or_else(|| Some(Path::new(".venv/bin/python").to_path_buf()).filter(|p| p.is_file()))
}

/// A progress bar per step, from the bench's events.
struct Bars {
    quiet: bool,
    bar: Mutex<Option<Bar>>,
}

impl Progress for Bars {
    fn start(&self, label: &str, total: u64) {
        let bar = Bar::new(self.quiet, label, 28, total, "");
        if let Ok(mut b) = self.bar.lock() {
            *b = Some(bar);
        }
    }

    fn inc(&self) {
        if let Ok(b) = self.bar.lock()
            && let Some(b) = b.as_ref()
        {
            b.inc();
        }
    }

    fn finish(&self) {
        if let Ok(mut b) = self.bar.lock()
            && let Some(b) = b.take()
        {
            b.finish();
        }
    }
}

fn knn(args: &BenchKnnArgs, json: bool) -> anyhow::Result<()> {
    if !args.query_descriptors.is_empty() && args.query_descriptors.len() != args.descriptors.len() {
        bail!(
            "--query-descriptors: {} files for {} --descriptors files; give one per file, in the same order",
            args.query_descriptors.len(),
            args.descriptors.len()
        );
    }
    let descriptors = args
        .descriptors
        .iter()
        .enumerate()
        .map(|(i, p)| (p.clone(), args.query_descriptors.get(i).cloned()))
        .collect();
    let mut scenarios = Vec::new();
    if !args.no_scenario {
        scenarios.push(ScenarioSet { scenario: args.scenario.clone(), descriptor: SceneDescriptor::Sift });
    }
    scenarios.extend(
        args.sim_scenario
            .iter()
            .map(|s| ScenarioSet { scenario: s.clone(), descriptor: SceneDescriptor::SegSim3 }),
    );
    let extractor = super::models::configured_extractor(&args.models)?;
    let options = KnnBenchOptions {
        sizes: if args.no_random { Vec::new() } else { args.sizes.clone() },
        dims: args.dims.clone(),
        queries: args.queries,
        k: args.k,
        descriptors,
        scenarios,
        save_descriptors: args.save_descriptors.clone(),
        real_prefixes: args.real_prefixes.clone(),
        extend_to: args.extend_to.clone(),
        extractor,
        nlist: args.nlist,
        nprobe: args.nprobe.clone(),
        codes: args.codes.iter().map(|&c| Codes::from(c)).collect(),
        candidates: args.candidates.clone(),
        python: if args.no_peer { None } else { reference_python(args.python.as_ref()) },
        peer_ef: args.peer_ef.clone(),
        seed: args.seed,
        command: std::iter::once("koala".to_owned())
            .chain(std::env::args().skip(1))
            .collect::<Vec<_>>()
            .join(" "),
    };
    let pool =
        rayon::ThreadPoolBuilder::new().num_threads(args.jobs.unwrap_or(0)).build().context("--jobs")?;
    let bars = Bars { quiet: json, bar: Mutex::new(None) };
    let report = pool.install(|| koala_scenarios::knn_bench::run(&options, &bars))?;
    let markdown = koala_scenarios::knn_bench::to_markdown(&report);
    std::fs::create_dir_all(&args.out).with_context(|| format!("{}", args.out.display()))?;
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
