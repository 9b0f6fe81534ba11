//! `koala chart`: the paper's Figure 8 (TSR per method and area) from reports already written.

use std::path::{Path, PathBuf};

use koala_scenarios::chart::{default_title, tsr_chart_svg_titled, tsr_table_markdown};
use koala_scenarios::localization::Report;
use koala_scenarios::outputs::{check_distinct, check_output, write_atomic};

use crate::cli::ChartArgs;

pub fn run(args: &ChartArgs, json: bool) -> anyhow::Result<()> {
    let inputs: Vec<(Option<&str>, PathBuf)> = args.reports.iter().map(|a| split_label(a)).collect();
    let paths: Vec<&Path> = inputs.iter().map(|(_, p)| p.as_path()).collect();
    check_distinct("reports", &paths)?;
    let md = args.out.with_extension("md");
    anyhow::ensure!(md != args.out, "--out {}: give the chart a .svg name", args.out.display());
    check_output(&args.out, "--out", &paths)?;
    check_output(&md, "--out", &paths)?;
    let mut reports: Vec<Report> = Vec::new();
    for (label, path) in &inputs {
        let mut read = Report::read(path)?;
        if let Some(label) = label {
            anyhow::ensure!(
                read.len() == 1,
                "{label}={}: a name labels one report, and this file holds {}",
                path.display(),
                read.len()
            );
            read[0].method = (*label).to_owned();
        }
        for r in &mut read {
            if r.method.is_empty() {
                r.method = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
            }
        }
        reports.extend(read);
    }
    for (i, r) in reports.iter().enumerate() {
        anyhow::ensure!(
            !reports[..i].iter().any(|o| o.method == r.method),
            "two reports are both named `{}`: name them apart with NAME=FILE",
            r.method
        );
    }
    let title = args.title.clone().unwrap_or_else(|| default_title(&reports));
    write_atomic(&args.out, tsr_chart_svg_titled(&reports, &title).as_bytes())?;
    let table = tsr_table_markdown(&reports, &title);
    write_atomic(&md, table.as_bytes())?;
    let areas = Report::area_groups(&reports);
    if json {
        let methods: Vec<&str> = reports.iter().map(|r| r.method.as_str()).collect();
        let out = serde_json::json!({"chart": args.out, "table": md, "methods": methods, "areas": areas});
        println!("{out}");
    } else {
        print!("{table}");
        eprintln!(
            "wrote {} and {}: {} reports, {} areas",
            args.out.display(),
            md.display(),
            reports.len(),
            areas.len().max(1)
        );
    }
    Ok(())
}

/// `NAME=FILE` into its name and file; a plain `FILE` (or one whose part before `=` holds a
/// path separator) has no name.
fn split_label(arg: &str) -> (Option<&str>, PathBuf) {
    match arg.split_once('=') {
        Some((name, file)) if !name.is_empty() && !name.contains(std::path::MAIN_SEPARATOR) => {
            (Some(name), PathBuf::from(file))
        }
        _ => (None, PathBuf::from(arg)),
    }
}
