//! `koala map`, `koala localize`, `koala eval` and `koala run`.

use std::path::{Path, PathBuf};

use anyhow::Context;
use koala_localize::geometry::{IndexConfig, IvfParams};
use koala_localize::model::{BACKEND_ENV, RuntimeOptions, native_refusal, runtime_notice};
use koala_localize::{
    AnyMap, CompactMap, EstimateConfig, ExtractorOptions, Localizer, Map, MapConfig, Method,
    compact_ivf_params, compact_nprobe,
};
use koala_scenarios::localization::{
    FrameSource, MapOptions, MapSummary, Report, build_map_from_datasets, build_shard, evaluate,
    localize_datasets, merge_shards, plot_run, read_predictions, run_scenario_many, stored_estimate,
    truth_from_datasets, write_predictions,
};
use koala_scenarios::outputs::write_atomic;
use koala_scenarios::outputs::{OutputLock, check_distinct, check_output};

use super::progress::StageBar;
use crate::cli::{
    CompactArgs, EstimateArgs, EvalArgs, IndexArg, LocalizeArgs, MapArgs, MapCommand, MergeArgs, ModelArgs,
    RunArgs,
};

/// The extractor options of the CLI: `--models`, else `$KOALA_MODELS`, else `./models` when it
/// exists, else the source tree's `models/`; the backend from `KOALA_ONNX_BACKEND`. Prints the
/// one-line notice when a model of a learned method falls back to tract.
fn extractor_options(args: &ModelArgs, method: Method, json: bool) -> anyhow::Result<ExtractorOptions> {
    let options = configured_extractor(args)?;
    // The native backend runs the shipped models; warn only when one falls back to tract (the
    // files are read for that only when tract is what `auto` falls back to).
    if !json
        && let Some(notice) = runtime_notice(&options.runtime)
        && method
            .model_files()
            .iter()
            .any(|f| native_refusal(&options.models_dir.join(f)).is_ok_and(|why| why.is_some()))
    {
        eprintln!("{notice}");
    }
    Ok(options)
}

/// The models folder: `--models`, else `$KOALA_MODELS`, else `./models` when it exists, else
/// the source tree's `models/`.
/// The extractor options the environment and `--models` configure: the one place koala reads
/// `KOALA_MODELS` ([`models_dir`]) and `KOALA_ONNX_BACKEND`; the libraries take the result.
pub fn configured_extractor(args: &ModelArgs) -> anyhow::Result<ExtractorOptions> {
    let backend = match std::env::var(BACKEND_ENV) {
        Ok(v) => Some(v),
        Err(std::env::VarError::NotPresent) => None,
        Err(std::env::VarError::NotUnicode(v)) => anyhow::bail!("{BACKEND_ENV}: {v:?} is not UTF-8"),
    };
    let runtime = RuntimeOptions::from_backend_name(backend.as_deref())?;
    Ok(ExtractorOptions { models_dir: models_dir(args), runtime, ..ExtractorOptions::default() })
}

pub fn models_dir(args: &ModelArgs) -> PathBuf {
    match &args.models {
        Some(dir) => dir.clone(),
        None => match std::env::var_os(koala_localize::MODELS_DIR_ENV) {
            Some(dir) if !dir.is_empty() => PathBuf::from(dir),
            _ if Path::new("models").is_dir() => PathBuf::from("models"),
            _ => Path::new(env!("CARGO_MANIFEST_DIR")).join("models"),
        },
    }
}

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

fn summary(map: &Map) -> MapSummary {
    MapSummary {
        method: map.method.name().to_owned(),
        frames: map.stats.frames,
        keypoints: map.stats.keypoints,
        clusters: map.stats.clusters,
        bytes: map.bytes(),
    }
}

pub fn map(args: &MapArgs, json: bool) -> anyhow::Result<()> {
    match &args.command {
        Some(MapCommand::Merge(merge)) => return map_merge(merge, json),
        Some(MapCommand::Compact(compact)) => return map_compact(compact, json),
        None => {}
    }
    let method = args.method;
    let out = args.out.as_deref().context("--out is required")?;
    let datasets: Vec<&Path> = args.dataset.iter().map(PathBuf::as_path).collect();
    check_distinct("--dataset", &datasets)?;
    check_output(out, "--out", &datasets)?;
    let bar = StageBar::new(json);
    let options = MapOptions {
        frame_step: args.frame_step,
        outliers: args.outliers.config(),
        extractor: Some(extractor_options(&args.models, method, json)?),
        ..MapOptions::default()
    };
    if let Some(shard) = args.shard {
        let s = build_shard(&args.dataset, method, &options, shard, out, &|s| bar.update(s))?;
        bar.finish();
        if json {
            println!("{}", serde_json::json!({"written": s.written, "kept": s.kept}));
        } else {
            eprintln!(
                "shard {}/{}: {} map parts written, {} kept from before -> {}",
                shard.index,
                shard.count,
                s.written.len(),
                s.kept.len(),
                out.display()
            );
        }
        return Ok(());
    }
    let map = build_map_from_datasets(&args.dataset, method, &options, &|s| bar.update(s))?;
    bar.finish();
    save_map(&map, out, json)
}

/// `koala map merge`: every shard's parts into one map.
fn map_merge(args: &MergeArgs, json: bool) -> anyhow::Result<()> {
    check_output(&args.out, "--out", &[args.parts.as_path()])?;
    let bar = StageBar::new(json);
    let map = merge_shards(&args.parts, &MapConfig::default(), &|s| bar.update(s))?;
    bar.finish();
    save_map(&map, &args.out, json)
}

/// How reports name an index's codes.
fn codes_name(codes: koala_localize::geometry::Codes) -> &'static str {
    match codes {
        koala_localize::geometry::Codes::F32 => "IVF-Flat",
        koala_localize::geometry::Codes::I8 => "IVF-SQ8",
        koala_localize::geometry::Codes::Pq4 => "IVF-PQ4",
    }
}

/// `koala map compact`: the compact, memory-mappable form of a full map.
fn map_compact(args: &CompactArgs, json: bool) -> anyhow::Result<()> {
    check_output(&args.out, "--out", &[args.map.as_path()])?;
    let map = Map::load(&args.map)?;
    let mut params = compact_ivf_params(map.len());
    if let Some(nlist) = args.nlist {
        params.nlist = nlist;
        params.nprobe = compact_nprobe(nlist);
    }
    if let Some(nprobe) = args.nprobe {
        params.nprobe = nprobe;
    }
    if let Some(codes) = args.codes {
        params.codes = codes.into();
    }
    params.validate().context("--nlist/--nprobe")?;
    let compact =
        CompactMap::from_map(&map, params).with_context(|| format!("compacting {}", args.map.display()))?;
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    compact.save(&args.out).with_context(|| format!("writing {}", args.out.display()))?;
    let bytes = std::fs::metadata(&args.out).map(|m| m.len()).unwrap_or(0);
    let (full, n) = (std::fs::metadata(&args.map).map(|m| m.len()).unwrap_or(0), map.len().max(1) as f64);
    let p = compact.index().params();
    if json {
        let v = serde_json::json!({
            "keypoints": map.len(), "bytes": bytes, "full_bytes": full,
            "bytes_per_keypoint": bytes as f64 / n, "nlist": p.nlist, "nprobe": p.nprobe, "codes": p.codes,
            "out": args.out,
        });
        println!("{v}");
    } else {
        eprintln!(
            "compact map {}: {} keypoints, {:.1} MB ({:.1} bytes a keypoint, full map {:.1}), {} {} lists, {} probed -> {}",
            map.method,
            map.len(),
            bytes as f64 / 1e6,
            bytes as f64 / n,
            full as f64 / n,
            codes_name(p.codes),
            p.nlist,
            p.nprobe,
            args.out.display()
        );
    }
    Ok(())
}

/// Saves a built map and says what it holds (a warning when it has no clusters).
fn save_map(map: &Map, out: &Path, json: bool) -> anyhow::Result<()> {
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    map.save(out).with_context(|| format!("writing {}", out.display()))?;
    let s = summary(map);
    if s.clusters == 0 {
        // Not an error (a tiny test map may be empty on purpose), but never silent.
        eprintln!(
            "warning: {}: the map has no clusters ({} keypoints from {} frames never met the \
             clustering's {} members from different frames): every frame localized against it will fail; \
             map more densely (overlapping lanes, a smaller --frame-step)",
            out.display(),
            s.keypoints,
            s.frames,
            map.config.cluster.min_members
        );
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&s)?);
    } else {
        eprintln!(
            "map {}: {} frames, {} keypoints -> {} clusters ({:.1} MB) -> {}",
            s.method,
            s.frames,
            s.keypoints,
            s.clusters,
            s.bytes as f64 / 1e6,
            out.display()
        );
    }
    Ok(())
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
    if !json {
        let kind = if localizer.compact_map().is_some() { "compact map, memory-mapped" } else { "full map" };
        let index = match localizer.index_config() {
            IndexConfig::Ivf(p) if localizer.compact_map().is_some() => {
                format!("its {} index, {} lists, {} probed", codes_name(p.codes), p.nlist, p.nprobe)
            }
            IndexConfig::Ivf(p) => {
                format!("{} index built now, {} lists, {} probed", codes_name(p.codes), p.nlist, p.nprobe)
            }
            _ => "exact search".to_owned(),
        };
        eprintln!(
            "{}: {kind}, {} keypoints of `{}`, {index}",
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
        println!("{}", serde_json::json!({"frames": rows.len(), "predictions": predicted, "out": args.out}));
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
    let report = evaluate("datasets", "", None, &rows, &truth)?;
    emit(&report, args.out.as_deref(), json)
}

/// `--index`, `--nlist`, `--nprobe`, `--codes` and `--min-inliers` over `estimate`.
fn apply_estimate_args(args: &EstimateArgs, estimate: &mut EstimateConfig) -> anyhow::Result<()> {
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
    estimate.validate().context("--index/--nlist/--nprobe/--min-inliers")?;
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
    let seg = methods.iter().copied().find(|m| m.uses_seg()).unwrap_or(methods[0]);
    let options = MapOptions {
        frame_step: args.frame_step,
        outliers: args.outliers.config(),
        extractor: Some(extractor_options(&args.models, seg, json)?),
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
