//! `koala map`, `koala localize`, `koala eval` and `koala run`.

use std::path::{Path, PathBuf};

use anyhow::Context;
use koala_localize::{EstimateConfig, Localizer, Map, Method};
use koala_scenarios::localization::{
    MapOptions, MapSummary, Report, build_map_from_datasets, evaluate, localize_datasets, plot_run,
    read_predictions, run_scenario, truth_from_datasets, write_atomic, write_predictions,
};

use super::progress::StageBar;
use crate::cli::{EvalArgs, LocalizeArgs, MapArgs, RunArgs};

fn method(name: &str) -> anyhow::Result<Method> {
    name.parse::<Method>().map_err(anyhow::Error::from).context("--method")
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
    let method = method(&args.method)?;
    let bar = StageBar::new(json);
    let options = MapOptions { frame_step: args.frame_step.max(1), ..MapOptions::default() };
    let map = build_map_from_datasets(&args.dataset, method, &options, &|s| bar.update(s))?;
    bar.finish();
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    map.save(&args.out).with_context(|| format!("writing {}", args.out.display()))?;
    let s = summary(&map);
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
            args.out.display()
        );
    }
    Ok(())
}

pub fn localize(args: &LocalizeArgs, json: bool) -> anyhow::Result<()> {
    let map = match &args.method {
        Some(name) => Map::load_for(&args.map, method(name)?)?,
        None => Map::load(&args.map)?,
    };
    let localizer = Localizer::new(map, EstimateConfig { k: args.k, ..EstimateConfig::default() })?;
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
    let rows = read_predictions(&args.predictions)?;
    let truth = truth_from_datasets(&args.dataset)?;
    let report = evaluate("datasets", "", None, &rows, &truth)?;
    emit(&report, args.out.as_deref(), json)
}

pub fn run(args: &RunArgs, json: bool) -> anyhow::Result<()> {
    let method = method(&args.method)?;
    let scenario = koala_scenarios::load(&args.scenario)?;
    let out =
        args.out.clone().unwrap_or_else(|| PathBuf::from(format!("out/run-{}-{}", scenario.name, method)));
    let pool =
        rayon::ThreadPoolBuilder::new().num_threads(args.jobs.unwrap_or(0)).build().context("--jobs")?;
    let bar = StageBar::new(json);
    let options = MapOptions { frame_step: args.frame_step.max(1), ..MapOptions::default() };
    let output = pool
        .install(|| {
            let mut estimate = scenario.estimate.clone();
            if let Some(k) = args.k {
                estimate.k = k;
            }
            run_scenario(&scenario, method, &options, &estimate, &|s| bar.update(s))
        })
        .with_context(|| format!("running scenario `{}` with {method}", scenario.name))?;
    bar.finish();
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    output.localizer.map().save(&out.join("map.koalamap"))?;
    write_predictions(&out.join("predictions.csv"), &output.predictions)?;
    for plot in plot_run(&out, &output)? {
        if !json {
            eprintln!("plot -> {}", plot.display());
        }
    }
    emit(&output.report, Some(&out.join("report.json")), json)
}

/// Prints the report and writes it as JSON and markdown.
fn emit(report: &Report, out: Option<&Path>, json: bool) -> anyhow::Result<()> {
    let markdown = report.to_markdown();
    if let Some(path) = out {
        write_atomic(path, serde_json::to_string_pretty(report)?.as_bytes())?;
        write_atomic(&path.with_extension("md"), markdown.as_bytes())?;
    }
    if json {
        println!("{}", serde_json::to_string_pretty(report)?);
    } else {
        print!("{markdown}");
        if let Some(path) = out {
            eprintln!("report -> {} (+ .md)", path.display());
        }
    }
    Ok(())
}
