//! `koala synth`: write a scenario's datasets.

use std::sync::Mutex;
use std::time::Instant;

use anyhow::Context;
use koala_scenarios::synth::{Progress, SynthOptions, synthesize};
use koala_synth::dataset::DatasetFormat;

use super::progress::Bar;
use crate::cli::{FormatArg, SynthArgs};

pub fn run(args: &SynthArgs, json: bool) -> anyhow::Result<()> {
    let scenario = koala_scenarios::load(&args.scenario)?;
    let shard = args.shard;
    let options = SynthOptions {
        out_dir: args.out.clone(),
        format: args.format.map(|f| match f {
            FormatArg::Mcap => DatasetFormat::Mcap,
            FormatArg::Folder => DatasetFormat::Folder,
            FormatArg::Ros2 => DatasetFormat::Ros2,
        }),
        runs: args.runs.clone(),
        shard,
        jobs: args.jobs,
        overwrite: args.overwrite,
    };
    let started = Instant::now();
    let bar: Mutex<Option<Bar>> = Mutex::new(None);
    let on_progress = |event: Progress<'_>| {
        if json {
            return;
        }
        let Ok(mut bar) = bar.lock() else { return };
        match event {
            Progress::RunStarted { run, frames } => {
                *bar = Some(Bar::new(false, run, 12, frames, "frames"));
            }
            Progress::Frames { done, .. } => {
                if let Some(b) = bar.as_ref() {
                    b.set_position(done);
                }
            }
            Progress::RunFinished { summary } => {
                if let Some(b) = bar.take() {
                    b.finish();
                }
                let what = if summary.skipped { "complete, skipped" } else { "written" };
                eprintln!(
                    "{:>12} {} frames {what}: {}",
                    summary.name,
                    summary.frames,
                    summary.path.display()
                );
            }
        }
    };
    let summaries = synthesize(&scenario, &options, &on_progress)
        .with_context(|| format!("synthesising scenario `{}`", scenario.name))?;
    let frames: u64 = summaries.iter().filter(|s| !s.skipped).map(|s| s.frames).sum();
    let secs = started.elapsed().as_secs_f64();
    if json {
        let runs: Vec<_> = summaries
            .iter()
            .map(|s| {
                serde_json::json!({
                    "name": s.name, "kind": s.kind.as_str(), "path": s.path,
                    "frames": s.frames, "skipped": s.skipped,
                })
            })
            .collect();
        let out = serde_json::json!({"scenario": scenario.name, "runs": runs, "frames_written": frames, "seconds": secs});
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        eprintln!(
            "{}: {} runs, {frames} frames in {secs:.1} s ({:.1} frames/s) -> {}",
            scenario.name,
            summaries.len(),
            frames as f64 / secs.max(1e-9),
            args.out.display()
        );
    }
    Ok(())
}
