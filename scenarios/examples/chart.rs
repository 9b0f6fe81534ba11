//! Draws the TSR chart (`koala run`'s `summary.svg`, the paper's Figure 8) of a `summary.json`
//! written before the chart existed, or of several joined:
//!
//! ```sh
//! cargo run -p koala-scenarios --example chart -- out/run/summary.json > summary.svg
//! ```

use koala_scenarios::localization::Report;

fn main() {
    let mut reports: Vec<Report> = Vec::new();
    for path in std::env::args().skip(1) {
        let text = std::fs::read_to_string(&path).unwrap_or_else(|e| fail(&format!("{path}: {e}")));
        let more: Vec<Report> =
            serde_json::from_str(&text).unwrap_or_else(|e| fail(&format!("{path}: not a summary.json: {e}")));
        reports.extend(more);
    }
    if reports.is_empty() {
        fail("usage: chart SUMMARY.json [SUMMARY.json…] > chart.svg");
    }
    print!("{}", koala_scenarios::chart::tsr_chart_svg(&reports));
}

fn fail(message: &str) -> ! {
    eprintln!("{message}");
    std::process::exit(2)
}
