//! `koala scenario list|show`.

use anyhow::Context;

use crate::cli::ScenarioCommand;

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
    }
    Ok(())
}
