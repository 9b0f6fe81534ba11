//! `koala localize`, `koala eval`, `koala run` and `koala methods`.

use std::path::{Path, PathBuf};

use anyhow::Context;
use koala_localize::geometry::{IndexConfig, IvfParams};
use koala_localize::{AnyMap, EstimateConfig, Localizer, MapSource, MatchFilter, Method};
use koala_scenarios::localization::{
    FrameSource, MapOptions, Report, evaluate, localize_datasets, plot_run, read_predictions,
    run_scenario_many, stored_estimate, truth_from_datasets, write_predictions,
};
use koala_scenarios::outputs::write_atomic;
use koala_scenarios::outputs::{OutputLock, check_distinct, check_output};

use super::map::codes_name;
use super::models::{extractor_options, methods_extractor_options};
use super::progress::StageBar;
use crate::cli::{EstimateArgs, EvalArgs, FilterArg, IndexArg, LocalizeArgs, ModelArgs, RunArgs};

pub fn methods(args: &ModelArgs, json: bool) -> anyhow::Result<()> {
    let options = extractor_options(args, Method::SiftSift, true)?;
    let rows: Vec<serde_json::Value> = Method::ALL
        .iter()
        .map(|m| {
            let files = m.model_files();
            let missing: Vec<&String> =
                files.iter().filter(|f| !options.models_dir.join(f).is_file()).collect();
            // A file that is there must also be the model the method needs.
            let invalid: Vec<serde_json::Value> = files
                .iter()
                .filter(|f| !missing.contains(f))
                .filter_map(|f| {
                    let problem = model_problem(&options.models_dir.join(f), f)?;
                    Some(serde_json::json!({"file": f, "reason": problem}))
                })
                .collect();
            serde_json::json!({"method": m.name(), "models": files, "missing": missing, "invalid": invalid})
        })
        .collect();
    if json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
        return Ok(());
    }
    println!("models folder: {}", options.models_dir.display());
    let files: Vec<String> = Method::ALL
        .iter()
        .map(|m| if m.model_files().is_empty() { "-".to_owned() } else { m.model_files().join(" + ") })
        .collect();
    let name_w = Method::ALL.iter().map(|m| m.name().len()).max().unwrap_or(0);
    let files_w = files.iter().map(String::len).max().unwrap_or(0);
    for ((m, r), files) in Method::ALL.iter().zip(&rows).zip(&files) {
        let empty = |key: &str| r[key].as_array().is_none_or(|a| a.is_empty());
        let state = if !empty("missing") {
            "missing models".to_owned()
        } else if !empty("invalid") {
            format!("invalid model: {}", r["invalid"][0]["reason"].as_str().unwrap_or(""))
        } else {
            "ready".to_owned()
        };
        println!("{:<name_w$} {files:<files_w$} {state}", m.name());
    }
    Ok(())
}

/// Why the file at `path` (named `file` in a models folder, e.g. `sim-3.onnx`) is not the model
/// a method needs: unreadable, not ONNX, against the contract, or another kind or name.
fn model_problem(path: &Path, file: &str) -> Option<String> {
    let info = match koala_localize::model::read_info(path) {
        Ok(info) => info,
        Err(e) => return Some(e.to_string()),
    };
    let name = file.strip_suffix(".onnx").unwrap_or(file);
    let kind = if name == "seg" { "seg" } else { "sim" };
    if info.kind.as_str() != kind || info.name != name {
        return Some(format!(
            "{}: a {} model named `{}`, expected a {kind} model named `{name}`",
            path.display(),
            info.kind.as_str(),
            info.name
        ));
    }
    None
}

pub fn localize(args: &LocalizeArgs, json: bool) -> anyhow::Result<()> {
    let datasets: Vec<&Path> = args.dataset.iter().map(PathBuf::as_path).collect();
    check_distinct("--dataset", &datasets)?;
    let inputs: Vec<&Path> = std::iter::once(args.map.as_path()).chain(datasets).collect();
    check_output(&args.out, "--out", &inputs)?;
    // A full map or a compact one (`koala map compact`), by the file's format version.
    let map = match &args.method {
        Some(method) => AnyMap::open_for(&args.map, *method)?,
        None => AnyMap::open(&args.map)?,
    };
    let options = extractor_options(&args.models, map.method(), json)?;
    let extractor = map.method().extractor_with(map.calibration(), &options)?;
    // The scenario's own settings, as `koala run` uses them; the flags override them.
    let mut estimate = stored_estimate(&args.dataset)?.unwrap_or_default();
    if let Some(k) = args.k {
        estimate.k = k;
    }
    apply_estimate_args(&args.estimate, &mut estimate)?;
    let localizer = Localizer::with_any(map, estimate, extractor)?;
    // Which kind of map this is, always said: a map from the floor model is never used silently.
    let source = match (localizer.map(), localizer.compact_map()) {
        (Some(m), _) => m.stats.source.name(),
        (_, Some(c)) => c.stats.source.name(),
        _ => MapSource::Frames.name(),
    };
    if !json {
        let kind = if localizer.compact_map().is_some() { "compact map (memory-mapped)" } else { "full map" };
        let index = match localizer.index_config() {
            IndexConfig::Ivf(p) if localizer.compact_map().is_some() => {
                format!("its {} index, {} lists, {} probed", codes_name(p.codes), p.nlist, p.nprobe)
            }
            IndexConfig::Ivf(p) => {
                format!("{} index built now, {} lists, {} probed", codes_name(p.codes), p.nlist, p.nprobe)
            }
            _ => "exact search".to_owned(),
        };
        let filter = match localizer.config().filter {
            MatchFilter::Mode => String::new(),
            f => format!(", matches filtered by `{}`", f.name()),
        };
        eprintln!(
            "{}: {kind} built from {source}, {} keypoints of `{}`, {index}{filter}",
            args.map.display(),
            localizer.map_len(),
            localizer.method()
        );
    }
    let bar = StageBar::new(json);
    let rows = localize_datasets(&localizer, &args.dataset, &|s| bar.update(s))?;
    bar.finish();
    write_predictions(&args.out, &rows)?;
    let predicted = rows.iter().filter(|r| r.predicted.is_some()).count();
    if json {
        println!(
            "{}",
            serde_json::json!({"frames": rows.len(), "predictions": predicted, "out": args.out, "map_source": source})
        );
    } else {
        eprintln!("{predicted} of {} frames localized -> {}", rows.len(), args.out.display());
    }
    Ok(())
}

pub fn eval(args: &EvalArgs, json: bool) -> anyhow::Result<()> {
    check_distinct("--dataset", &args.dataset.iter().map(PathBuf::as_path).collect::<Vec<_>>())?;
    if let Some(out) = &args.out {
        let inputs: Vec<&Path> = std::iter::once(args.predictions.as_path())
            .chain(args.dataset.iter().map(PathBuf::as_path))
            .collect();
        // The report is written as OUT and OUT with the extension md.
        check_output(out, "--out", &inputs)?;
        check_output(&out.with_extension("md"), "--out", &inputs)?;
    }
    let rows = read_predictions(&args.predictions)?;
    let truth = truth_from_datasets(&args.dataset)?;
    let report = evaluate("datasets", &args.method, None, &rows, &truth)?;
    emit(&report, args.out.as_deref(), json)
}

/// `--index`, `--nlist`, `--nprobe`, `--codes`, `--min-inliers`, `--filter` and
/// `--rolling-shutter-line-s` over `estimate`.
pub(super) fn apply_estimate_args(args: &EstimateArgs, estimate: &mut EstimateConfig) -> anyhow::Result<()> {
    let ivf = match (args.nlist, args.nprobe) {
        (Some(nlist), Some(nprobe)) => {
            Some(IvfParams::new(nlist, nprobe).with_codes(args.codes.map(Into::into).unwrap_or_default()))
        }
        _ => None,
    };
    match (args.index, ivf) {
        (Some(IndexArg::Ivf), Some(p)) | (None, Some(p)) => estimate.index = IndexConfig::Ivf(p),
        (Some(IndexArg::Ivf), None) => anyhow::bail!("--index ivf needs --nlist and --nprobe"),
        (Some(_), Some(_)) => anyhow::bail!("--nlist and --nprobe go with --index ivf"),
        (Some(IndexArg::Auto), None) => estimate.index = IndexConfig::Auto,
        (Some(IndexArg::Exact), None) => estimate.index = IndexConfig::Exact,
        (None, None) => {}
    }
    if let Some(n) = args.min_inliers {
        estimate.min_inliers = n;
    }
    if let Some(f) = args.filter {
        estimate.filter = match f {
            FilterArg::Mode => MatchFilter::Mode,
            FilterArg::Vote => MatchFilter::Vote,
        };
    }
    if let Some(line) = args.rolling_shutter_line_s {
        estimate.rolling_shutter_line_s = line;
    }
    estimate.validate().context("--index/--nlist/--nprobe/--min-inliers/--rolling-shutter-line-s")?;
    Ok(())
}

pub fn run(args: &RunArgs, json: bool) -> anyhow::Result<()> {
    let methods = args.method.0.clone();
    let scenario = koala_scenarios::load(&args.scenario)?;
    let several = methods.len() > 1;
    let names: Vec<&str> = methods.iter().map(|m| m.name()).collect();
    let out = args.out.clone().unwrap_or_else(|| {
        if several {
            PathBuf::from(format!("out/run-{}", scenario.name))
        } else {
            PathBuf::from(format!("out/run-{}-{}", scenario.name, names[0]))
        }
    });
    // Held until the reports are written: a second `koala run` into the same folder is refused
    // at once, not after its run.
    let _lock = OutputLock::acquire(&out)?;
    let pool =
        rayon::ThreadPoolBuilder::new().num_threads(args.jobs.unwrap_or(0)).build().context("--jobs")?;
    let bar = StageBar::new(json);
    let options = MapOptions {
        frame_step: args.frame_step,
        outliers: args.outliers.config(),
        extractor: Some(methods_extractor_options(&args.models, &methods, json)?),
        ..MapOptions::default()
    };
    let source = match &args.data {
        Some(dir) => FrameSource::Datasets(dir),
        None => FrameSource::Synthesize,
    };
    let mut estimate = scenario.estimate.clone();
    if let Some(k) = args.k {
        estimate.k = k;
    }
    apply_estimate_args(&args.estimate, &mut estimate)?;
    let checkpoints = out.join(CHECKPOINTS_DIR);
    if args.fresh && checkpoints.exists() {
        std::fs::remove_dir_all(&checkpoints)
            .with_context(|| format!("--fresh: removing {}", checkpoints.display()))?;
    }
    let outputs = pool
        .install(|| {
            run_scenario_many(&scenario, &methods, &options, &estimate, source, Some(&checkpoints), &|s| {
                bar.update(s)
            })
        })
        .with_context(|| format!("running scenario `{}` with {}", scenario.name, names.join(", ")))?;
    bar.finish();
    for output in &outputs {
        let dir = if several { out.join(output.map().method.name()) } else { out.clone() };
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        output.map().save(&dir.join("map.koalamap"))?;
        write_predictions(&dir.join("predictions.csv"), &output.predictions)?;
        for plot in plot_run(&dir, output)? {
            if !json {
                eprintln!("plot -> {}", plot.display());
            }
        }
        let report_path = dir.join("report.json");
        write_report(&output.report, &report_path)?;
        if !several {
            print_report(&output.report, Some(&report_path), json)?;
        }
    }
    if several {
        let reports: Vec<Report> = outputs.into_iter().map(|o| o.report).collect();
        let table = Report::comparison_markdown(&reports);
        write_atomic(&out.join("summary.json"), serde_json::to_string_pretty(&reports)?.as_bytes())?;
        write_atomic(&out.join("summary.md"), table.as_bytes())?;
        write_atomic(&out.join("summary.svg"), koala_scenarios::chart::tsr_chart_svg(&reports).as_bytes())?;
        if json {
            println!("{}", serde_json::to_string_pretty(&reports)?);
        } else {
            print!("{table}");
            eprintln!(
                "reports -> {}/METHOD/report.json, summary -> {} (+ .json, the TSR chart .svg)",
                out.display(),
                out.join("summary.md").display()
            );
        }
    }
    // Every output is written: the checkpoints have served (a rerun starts over).
    std::fs::remove_dir_all(&checkpoints).with_context(|| format!("removing {}", checkpoints.display()))?;
    Ok(())
}

/// Where `koala run` keeps its checkpoints inside its output folder.
const CHECKPOINTS_DIR: &str = "checkpoints";

/// Prints the report and writes it as JSON and markdown.
fn emit(report: &Report, out: Option<&Path>, json: bool) -> anyhow::Result<()> {
    if let Some(path) = out {
        write_report(report, path)?;
    }
    print_report(report, out, json)
}

/// Writes the report as JSON to `path` and as markdown beside it (`.md`).
fn write_report(report: &Report, path: &Path) -> anyhow::Result<()> {
    write_atomic(path, serde_json::to_string_pretty(report)?.as_bytes())?;
    write_atomic(&path.with_extension("md"), report.to_markdown().as_bytes())?;
    Ok(())
}

/// Prints the report (JSON or markdown), and where it was written.
fn print_report(report: &Report, written: Option<&Path>, json: bool) -> anyhow::Result<()> {
    if json {
        println!("{}", serde_json::to_string_pretty(report)?);
    } else {
        print!("{}", report.to_markdown());
        if let Some(path) = written {
            eprintln!("report -> {} (+ .md)", path.display());
        }
    }
    Ok(())
}
