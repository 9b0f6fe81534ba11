//! `koala train seg|sim|export`: training data from synthetic scenarios, then the Python
//! trainer under `train/`.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, bail};
use koala_scenarios::synth::{SynthOptions, synthesize};
use koala_scenarios::training::{
    ExportSummary, SegExportOptions, SimExportOptions, SimLabels, SimSource, export_seg, export_sim,
};

use crate::cli::{
    LabelsArg, PatchInputArg, RotationArg, SimFrom, TrainCommand, TrainExportCommand, TrainSegArgs,
    TrainSimArgs, TrainSource, TrainerArgs,
};

/// The workspace root this binary was built from (for `train/` and `.venv`).
fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

pub fn run(cmd: &TrainCommand, json: bool) -> anyhow::Result<()> {
    match cmd {
        TrainCommand::Seg(args) => seg(args, json),
        TrainCommand::Sim(args) => sim(args, json),
        TrainCommand::Export(TrainExportCommand::Seg { source, paper_set, every, out }) => {
            let datasets = datasets_of(source, json)?;
            let summary = export_seg(&datasets, out, &seg_options(&datasets, *paper_set, *every)?)?;
            report_export(&summary, json)
        }
        TrainCommand::Export(TrainExportCommand::Sim {
            source,
            from,
            labels,
            input,
            rotation,
            patch_size,
            models,
            out,
        }) => {
            let datasets = datasets_of(source, json)?;
            let (src, options) = sim_plan(*from, *labels, *input, *rotation, *patch_size, models)?;
            let summary = with_jobs(source.jobs, || {
                export_sim(&datasets, out, &models.join("seg.onnx"), &src, &options)
            })??;
            report_export(&summary, json)
        }
    }
}

fn with_jobs<T: Send>(jobs: Option<usize>, f: impl FnOnce() -> T + Send) -> anyhow::Result<T> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs.unwrap_or(0))
        .build()
        .context("--jobs: cannot start the thread pool")?;
    Ok(pool.install(f))
}

/// The work folder of a training source.
fn work_dir(source: &TrainSource) -> anyhow::Result<PathBuf> {
    if let Some(w) = &source.work {
        return Ok(w.clone());
    }
    let scenario = koala_scenarios::load(&source.scenario)?;
    Ok(PathBuf::from("out/train").join(scenario.name))
}

/// The datasets to train on: those given, or the scenario's mapping runs (synthesised once
/// under the work folder; finished runs are reused).
fn datasets_of(source: &TrainSource, json: bool) -> anyhow::Result<Vec<PathBuf>> {
    if !source.dataset.is_empty() {
        return Ok(source.dataset.clone());
    }
    let scenario = koala_scenarios::load(&source.scenario)?;
    let mapping: Vec<String> = scenario
        .runs()?
        .into_iter()
        .filter(|r| r.kind == koala_synth::dataset::RunKind::Mapping)
        .map(|r| r.name)
        .collect();
    if mapping.is_empty() {
        bail!("scenario `{}` has no mapping run to train on", scenario.name);
    }
    let out_dir = work_dir(source)?.join("datasets");
    let options = SynthOptions {
        out_dir: out_dir.clone(),
        format: None,
        runs: mapping,
        shard: None,
        jobs: source.jobs,
        overwrite: false,
    };
    if !json {
        eprintln!("training data: scenario `{}` -> {}", scenario.name, out_dir.display());
    }
    let summaries = synthesize(&scenario, &options, &|_| {})
        .with_context(|| format!("synthesising training scenario `{}`", scenario.name))?;
    Ok(summaries.into_iter().map(|s| s.path).collect())
}

fn seg_options(
    datasets: &[PathBuf],
    paper_set: bool,
    every: Option<usize>,
) -> anyhow::Result<SegExportOptions> {
    if !paper_set {
        let d = SegExportOptions::default();
        return Ok(SegExportOptions { every: every.unwrap_or(d.every), ..d });
    }
    let mut frames = 0;
    for d in datasets {
        frames += koala_synth::dataset::DatasetReader::open(d)?.frame_count();
    }
    Ok(SegExportOptions::paper_set(frames))
}

fn report_export(summary: &ExportSummary, json: bool) -> anyhow::Result<()> {
    if json {
        println!("{}", serde_json::to_string_pretty(summary)?);
    } else {
        eprintln!(
            "exported {} training and {} validation samples ({} labels) -> {}",
            summary.train,
            summary.val,
            summary.labels,
            summary.out_dir.display()
        );
    }
    Ok(())
}

fn seg(args: &TrainSegArgs, json: bool) -> anyhow::Result<()> {
    create_out_folder(&args.out)?;
    let datasets = datasets_of(&args.source, json)?;
    let data = work_dir(&args.source)?.join(if args.paper_set { "seg-data-paper" } else { "seg-data" });
    let summary = export_seg(&datasets, &data, &seg_options(&datasets, args.paper_set, args.every)?)?;
    if !json {
        report_export(&summary, false)?;
    }
    // The paper's route: its 20 frames with its augmentation (flips, crops, free rotation,
    // shear, translation: the trainer's `--augment paper`).
    let mut extra = vec!["--name".to_owned(), "seg".to_owned()];
    if args.paper_set {
        extra.extend(["--augment".to_owned(), "paper".to_owned()]);
    }
    train(&args.trainer, "seg", &data, &args.out, &extra, json)
}

/// The model name `koala train sim` gives by default.
fn default_sim_name(
    from: SimFrom,
    labels: LabelsArg,
    input: PatchInputArg,
    rotation: RotationArg,
) -> anyhow::Result<String> {
    let base = match from {
        SimFrom::Sift => "sim-1",
        SimFrom::Sim1 => "sim-2",
        SimFrom::Sim2 => "sim-3",
    };
    let mut name = base.to_owned();
    if input == PatchInputArg::Rgb {
        name.push_str("-rgb");
    }
    if rotation == RotationArg::Learned {
        name.push_str("-learned-rotation");
    }
    if labels == LabelsArg::Oracle {
        name.push_str("-oracle");
    }
    Ok(name)
}

fn sim_plan(
    from: SimFrom,
    labels: LabelsArg,
    input: PatchInputArg,
    rotation: RotationArg,
    patch_size: usize,
    models: &Path,
) -> anyhow::Result<(SimSource, SimExportOptions)> {
    let source = match from {
        SimFrom::Sift => SimSource::Sift,
        SimFrom::Sim1 | SimFrom::Sim2 => SimSource::Model(models.join(format!("{}.onnx", from.name()))),
    };
    let options = SimExportOptions {
        labels: match labels {
            LabelsArg::Clusters => SimLabels::Clusters,
            LabelsArg::Oracle => SimLabels::Oracle,
        },
        input: match input {
            PatchInputArg::Mask => koala_localize::model::PatchInput::Mask,
            PatchInputArg::Rgb => koala_localize::model::PatchInput::Rgb,
        },
        rotation: match rotation {
            RotationArg::Ellipse => koala_localize::model::PatchRotation::Ellipse,
            RotationArg::Learned => koala_localize::model::PatchRotation::Learned,
        },
        patch_size,
        ..SimExportOptions::default()
    };
    Ok((source, options))
}

fn sim(args: &TrainSimArgs, json: bool) -> anyhow::Result<()> {
    let name = match &args.name {
        Some(n) => n.clone(),
        None => default_sim_name(args.from, args.labels, args.input, args.rotation)?,
    };
    let out = args.out.clone().unwrap_or_else(|| args.models.join(format!("{name}.onnx")));
    create_out_folder(&out)?;
    let datasets = datasets_of(&args.source, json)?;
    let (src, options) =
        sim_plan(args.from, args.labels, args.input, args.rotation, args.patch_size, &args.models)?;
    // The export of another patch size goes in a folder of its own.
    let data_name = if args.patch_size == koala_localize::seg::DEFAULT_PATCH_SIZE {
        format!("sim-data-{name}")
    } else {
        format!("sim-data-{name}-p{}", args.patch_size)
    };
    let data = work_dir(&args.source)?.join(data_name);
    let summary = with_jobs(args.source.jobs, || {
        export_sim(&datasets, &data, &args.models.join("seg.onnx"), &src, &options)
    })??;
    if !json {
        report_export(&summary, false)?;
    }
    train(&args.trainer, "sim", &data, &out, &["--name".to_owned(), name], json)
}

/// Creates the folder the model will be written to, before the export (which takes minutes)
/// rather than after it.
fn create_out_folder(out: &Path) -> anyhow::Result<()> {
    match out.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => std::fs::create_dir_all(dir)
            .with_context(|| format!("--out {}: cannot create the folder {}", out.display(), dir.display())),
        _ => Ok(()),
    }
}

/// The Python that runs the trainer.
fn python(args: &TrainerArgs) -> PathBuf {
    if let Some(p) = &args.python {
        return p.clone();
    }
    if let Some(p) = std::env::var_os("KOALA_PYTHON") {
        return PathBuf::from(p);
    }
    let venv = workspace_root().join(".venv/bin/python");
    if venv.exists() {
        return venv;
    }
    PathBuf::from("python3")
}

/// Runs `python -m koala_train <what>` on an exported folder.
fn train(
    args: &TrainerArgs,
    what: &str,
    data: &Path,
    out: &Path,
    extra: &[String],
    json: bool,
) -> anyhow::Result<()> {
    let py = python(args);
    let train_dir = std::env::var_os("KOALA_TRAIN_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join("train"));
    if !train_dir.join("koala_train").is_dir() {
        bail!(
            "the trainer package is not at {} (set KOALA_TRAIN_DIR to the folder holding `koala_train/`)",
            train_dir.display()
        );
    }
    let report = out.with_extension("report.json");
    let mut cmd = Command::new(&py);
    cmd.env("PYTHONPATH", &train_dir)
        .arg("-m")
        .arg("koala_train")
        .arg(what)
        .arg("--data")
        .arg(data)
        .arg("--out")
        .arg(out)
        .arg("--report")
        .arg(&report)
        .arg("--seed")
        .arg(args.seed.to_string())
        .args(extra);
    if let Some(steps) = args.steps {
        cmd.arg("--steps").arg(steps.to_string());
    }
    cmd.args(&args.extra);
    if !json {
        eprintln!("training: {} -m koala_train {what} … -> {}", py.display(), out.display());
    }
    let started = Instant::now();
    let status = cmd.status().with_context(|| {
        format!(
            "cannot start the trainer with `{}` (install train/requirements.txt into .venv, or pass --python)",
            py.display()
        )
    })?;
    if !status.success() {
        bail!("the trainer failed ({status}); its report would be {}", report.display());
    }
    if json {
        let text =
            std::fs::read_to_string(&report).with_context(|| format!("reading {}", report.display()))?;
        println!("{text}");
    } else {
        eprintln!(
            "trained {} in {:.0} s; report: {}",
            out.display(),
            started.elapsed().as_secs_f64(),
            report.display()
        );
    }
    Ok(())
}
