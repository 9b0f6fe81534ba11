//! `koala sweep`.

use std::path::PathBuf;

use anyhow::Context;
use koala_scenarios::localization::MapOptions;
use koala_scenarios::outputs::OutputLock;
use koala_scenarios::sweep::{BUILTIN_SWEEPS, SweepAxis, SweepSpec, builtin_sweep, run_sweep};

use super::localize::apply_estimate_args;
use super::models::methods_extractor_options;
use super::progress::StageBar;
use crate::cli::SweepArgs;

pub fn run(args: &SweepArgs, json: bool) -> anyhow::Result<()> {
    let scenario = koala_scenarios::load(&args.scenario)?;
    let axes: Vec<SweepAxis> = match &args.sweep {
        Some(name) => builtin_sweep(name).map(|(_, axes)| axes).with_context(|| {
            let names: Vec<&str> = BUILTIN_SWEEPS.iter().map(|b| b.name).collect();
            format!("--sweep: no sweep named `{name}` (the named sweeps: {})", names.join(", "))
        })?,
        None if args.set.is_empty() => anyhow::bail!("give --set FIELD=v1,v2,… or --sweep NAME"),
        None => args.set.iter().map(|s| SweepAxis::parse(s)).collect::<Result<_, _>>()?,
    };
    let methods = args.method.0.clone();
    let field = axes[0].field.rsplit('.').next().unwrap_or("value").to_owned();
    let out =
        args.out.clone().unwrap_or_else(|| PathBuf::from(format!("out/sweep-{}-{field}", scenario.name)));
    let _lock = OutputLock::acquire(&out)?;
    let options = MapOptions {
        extractor: Some(methods_extractor_options(&args.models, &methods, json)?),
        ..MapOptions::default()
    };
    let mut estimate = scenario.estimate.clone();
    apply_estimate_args(&args.estimate, &mut estimate)?;
    let pool =
        rayon::ThreadPoolBuilder::new().num_threads(args.jobs.unwrap_or(0)).build().context("--jobs")?;
    let bar = StageBar::new(json);
    let spec = SweepSpec {
        scenario: &scenario,
        axes: &axes,
        methods: &methods,
        options: &options,
        estimate: &estimate,
    };
    let (result, files) = pool
        .install(|| run_sweep(&spec, &out, &|s| bar.update(s)))
        .with_context(|| format!("sweeping `{}` over {}", scenario.name, axes[0].field))?;
    bar.finish();
    if json {
        println!("{}", serde_json::to_string_pretty(&result)?);
    } else {
        print!("{}", result.to_markdown());
        for f in files {
            eprintln!("-> {}", f.display());
        }
    }
    Ok(())
}
