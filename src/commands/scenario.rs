//! `koala scenario list|show|runs`.

use anyhow::Context;
use koala_synth::dataset::{DatasetFormat, RunKind};

use crate::cli::{RunKindArg, ScenarioCommand};

pub fn run(cmd: &ScenarioCommand, json: bool) -> anyhow::Result<()> {
    match cmd {
        ScenarioCommand::List => {
            let mut rows = Vec::new();
            for b in koala_scenarios::BUILTINS {
                let s = koala_scenarios::load(b.name)
                    .with_context(|| format!("built-in scenario `{}`", b.name))?;
                let runs = s.runs()?;
                let mapping =
                    runs.iter().filter(|r| r.kind == koala_synth::dataset::RunKind::Mapping).count();
                rows.push((b.name, s.description.clone(), mapping, runs.len() - mapping));
            }
            if json {
                let v: Vec<_> = rows
                    .iter()
                    .map(|(n, d, m, e)| {
                        serde_json::json!({"name": n, "description": d, "mapping_runs": m, "evaluation_runs": e})
                    })
                    .collect();
                println!("{}", serde_json::to_string_pretty(&v)?);
            } else {
                println!("{:<14} {:>8} {:>6}  description", "name", "mapping", "eval");
                for (n, d, m, e) in rows {
                    println!("{n:<14} {m:>8} {e:>6}  {d}");
                }
            }
        }
        ScenarioCommand::Show { name } => {
            let s = koala_scenarios::load(name)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&s)?);
            } else {
                print!("{}", s.to_toml()?);
            }
        }
        ScenarioCommand::Runs { name, kind, data } => {
            let s = koala_scenarios::load(name)?;
            let want = kind.map(|k| match k {
                RunKindArg::Mapping => RunKind::Mapping,
                RunKindArg::Evaluation => RunKind::Evaluation,
            });
            let mut lines = Vec::new();
            for plan in s.runs()?.iter().filter(|p| want.is_none_or(|k| p.kind == k)) {
                if data.is_empty() {
                    lines.push(plan.name.clone());
                    continue;
                }
                let found = data
                    .iter()
                    .flat_map(|dir| {
                        [DatasetFormat::Mcap, DatasetFormat::Folder]
                            .map(|f| koala_scenarios::synth::run_path(dir, &plan.name, f))
                    })
                    .find(|p| p.exists())
                    .with_context(|| {
                        let dirs: Vec<String> = data.iter().map(|d| d.display().to_string()).collect();
                        format!("--data: no dataset of run `{}` in {}", plan.name, dirs.join(", "))
                    })?;
                lines.push(found.display().to_string());
            }
            if json {
                println!("{}", serde_json::to_string_pretty(&lines)?);
            } else {
                lines.iter().for_each(|l| println!("{l}"));
            }
        }
    }
    Ok(())
}
