//! The paper's Figure 8 as an SVG file: TSR per method per area, in grouped bars. `koala run`
//! with several methods writes it beside `summary.md` (`summary.svg`); on `paper-144m2`, whose
//! evaluation runs are grouped by nested area (4, 36 and 144 m²), it is the figure itself.
//!
//! SVG rather than a raster: the method names need text, and a README shows it as it is.

use std::fmt::Write as _;

use crate::localization::Report;

/// Bar colours, one per method in order (then repeating): colour-blind-safe (Okabe–Ito, then
/// Tol's muted).
const PALETTE: [&str; 12] = [
    "#0072B2", "#E69F00", "#009E73", "#D55E00", "#CC79A7", "#56B4E9", "#F0E442", "#000000", "#882255",
    "#44AA99", "#999933", "#AA4499",
];
const BAR_W: f64 = 16.0;
const GAP_W: f64 = 28.0;
const LEFT: f64 = 56.0;
const TOP: f64 = 40.0;
const PLOT_H: f64 = 260.0;
const LEGEND_ROW_H: f64 = 18.0;

/// The chart of several methods' reports of one scenario: a group of bars per area (each
/// report's area groups in the order they first appear; the pooled `all` when no report has
/// any), a bar per method with its TSR written above it, and a legend. A method without a
/// figure for an area gets no bar there.
pub fn tsr_chart_svg(reports: &[Report]) -> String {
    tsr_chart_svg_titled(reports, &default_title(reports))
}

/// The chart's title unless given one: the first report's scenario.
pub fn default_title(reports: &[Report]) -> String {
    let scenario = reports.first().map(|r| r.scenario.as_str()).unwrap_or("");
    format!("{scenario}: TSR per method and area")
}

/// [`tsr_chart_svg`] under its own title.
pub fn tsr_chart_svg_titled(reports: &[Report], title: &str) -> String {
    let mut areas = Report::area_groups(reports);
    let pooled = areas.is_empty();
    if pooled {
        areas.push("all");
    }
    let tsr = |r: &Report, area: &str| -> Option<f64> {
        if pooled {
            Some(r.overall.metrics.tsr)
        } else {
            r.groups.iter().find(|g| g.name == area).map(|g| g.metrics.tsr)
        }
    };
    let n = reports.len().max(1) as f64;
    let group_w = n * BAR_W + GAP_W;
    // Wide enough for the bars, the title and the longest legend entry (about 7 px a letter).
    let text_w = |t: &str| 7.0 * t.chars().count() as f64;
    let legend_w = reports.iter().map(|r| LEFT + 18.0 + text_w(&r.method)).fold(0.0, f64::max);
    let title_w = LEFT + 8.0 * title.chars().count() as f64 + 20.0; // 13 px type
    let width = (LEFT + areas.len() as f64 * group_w + 20.0).max(legend_w + 20.0).max(title_w);
    let legend_top = TOP + PLOT_H + 40.0;
    let height = legend_top + reports.len() as f64 * LEGEND_ROW_H + 10.0;
    let y_of = |v: f64| TOP + PLOT_H * (1.0 - v.clamp(0.0, 1.0));
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width:.0}" height="{height:.0}" viewBox="0 0 {width:.0} {height:.0}" font-family="sans-serif" font-size="11">"#
    );
    let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
    let _ = writeln!(s, r#"<text x="{LEFT}" y="20" font-size="13">{}</text>"#, escape(title));
    for k in 0..=5 {
        let v = f64::from(k) * 0.2;
        let y = y_of(v);
        let _ = writeln!(
            s,
            r##"<line x1="{LEFT}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#dddddd"/><text x="{:.1}" y="{:.1}" text-anchor="end">{:.0} %</text>"##,
            width - 20.0,
            LEFT - 6.0,
            y + 4.0,
            100.0 * v
        );
    }
    for (a, area) in areas.iter().enumerate() {
        let x0 = LEFT + GAP_W / 2.0 + a as f64 * group_w;
        for (m, r) in reports.iter().enumerate() {
            let Some(v) = tsr(r, area) else { continue };
            let x = x0 + m as f64 * BAR_W;
            let y = y_of(v);
            let _ = writeln!(
                s,
                r#"<rect x="{x:.1}" y="{y:.1}" width="{:.1}" height="{:.1}" fill="{}"><title>{} {}: {:.1} %</title></rect>"#,
                BAR_W - 2.0,
                TOP + PLOT_H - y,
                PALETTE[m % PALETTE.len()],
                escape(&r.method),
                escape(area),
                100.0 * v
            );
            let _ = writeln!(
                s,
                r#"<text x="{:.1}" y="{:.1}" font-size="8" text-anchor="middle">{:.0}</text>"#,
                x + (BAR_W - 2.0) / 2.0,
                y - 3.0,
                100.0 * v
            );
        }
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
            x0 + n * BAR_W / 2.0,
            TOP + PLOT_H + 18.0,
            escape(area)
        );
    }
    let _ = writeln!(
        s,
        r##"<line x1="{LEFT}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="#555555"/>"##,
        TOP + PLOT_H,
        width - 20.0,
        TOP + PLOT_H
    );
    for (m, r) in reports.iter().enumerate() {
        let y = legend_top + m as f64 * LEGEND_ROW_H;
        let _ = writeln!(
            s,
            r#"<rect x="{LEFT}" y="{:.1}" width="12" height="12" fill="{}"/><text x="{:.1}" y="{:.1}">{}</text>"#,
            y - 10.0,
            PALETTE[m % PALETTE.len()],
            LEFT + 18.0,
            y,
            escape(&r.method)
        );
    }
    s.push_str("</svg>\n");
    s
}

/// The chart's figures as one markdown table under `# title`: a row per report, with its
/// frames, pooled TSR and PSR, and each area group's TSR and PSR (— where it has none), then
/// the map each report used where any says (`koala eval`'s reports do not).
pub fn tsr_table_markdown(reports: &[Report], title: &str) -> String {
    let areas = Report::area_groups(reports);
    let maps = reports.iter().any(|r| r.map.is_some());
    let mut s = format!("# {title}\n\n| method | frames | TSR | PSR |");
    for a in &areas {
        let _ = write!(s, " TSR {a} | PSR {a} |");
    }
    s.push_str(if maps { " map |\n|---|---:|---:|---:|" } else { "\n|---|---:|---:|---:|" });
    s.push_str(&"---:|---:|".repeat(areas.len()));
    s.push_str(if maps { "---|\n" } else { "\n" });
    let pct = |v: f64| format!("{:.1} %", 100.0 * v);
    for r in reports {
        let m = &r.overall.metrics;
        let _ = write!(s, "| {} | {} | {} | {} |", r.method, m.frames, pct(m.tsr), pct(m.psr));
        for a in &areas {
            match r.groups.iter().find(|g| g.name == *a) {
                Some(g) => {
                    let _ = write!(s, " {} | {} |", pct(g.metrics.tsr), pct(g.metrics.psr));
                }
                None => s.push_str(" — | — |"),
            }
        }
        if maps {
            let map = r.map.as_ref().map(|m| format!("{} clusters, from {}", m.clusters, m.source));
            let _ = write!(s, " {} |", map.as_deref().unwrap_or("—"));
        }
        s.push('\n');
    }
    s
}

/// Text for SVG: `&`, `<`, `>` and quotes escaped.
fn escape(text: &str) -> String {
    text.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

#[cfg(test)]
mod tests {
    use koala_localize::geometry::{Metrics, MetricsConfig};

    use super::*;
    use crate::localization::MetricsRow;

    fn row(name: &str, tsr: f64) -> MetricsRow {
        let mut metrics = Metrics::from_results(&[], &MetricsConfig::default()).unwrap();
        metrics.tsr = tsr;
        MetricsRow { name: name.into(), metrics, extract_ms: 0.0, knn_ms: 0.0, ransac_ms: 0.0 }
    }

    fn report(method: &str, groups: &[(&str, f64)]) -> Report {
        Report {
            scenario: "paper-144m2".into(),
            method: method.into(),
            map: None,
            runs: Vec::new(),
            groups: groups.iter().map(|(g, t)| row(g, *t)).collect(),
            overall: row("all", 0.5),
            confidence: Default::default(),
            filter: None,
        }
    }

    #[test]
    fn a_bar_per_method_and_area_with_its_value_and_a_legend() {
        let reports = [
            report("seg-sim-3", &[("4m2", 0.9), ("36m2", 0.8), ("144m2", 0.757)]),
            report("sift<sift>", &[("4m2", 0.4), ("144m2", 0.327)]),
        ];
        let svg = tsr_chart_svg(&reports);
        assert!(svg.starts_with("<svg ") && svg.ends_with("</svg>\n"));
        // Five bars: sift has no 36 m² figure.
        assert_eq!(svg.matches("<rect x=").count() - reports.len(), 5, "{svg}");
        assert!(svg.contains("<title>seg-sim-3 144m2: 75.7 %</title>"), "{svg}");
        assert!(svg.contains(">sift&lt;sift&gt;</text>"), "the names are escaped: {svg}");
        for area in ["4m2", "36m2", "144m2"] {
            assert!(svg.contains(&format!(">{area}</text>")), "{area}");
        }
        // Area names go from the smallest area up whatever order the reports give them in;
        // other group names keep their order.
        let svg = tsr_chart_svg(&[report("a", &[("144m2", 0.1), ("4m2", 0.3), ("36m2", 0.2)])]);
        let at = |area: &str| svg.find(&format!(">{area}</text>")).unwrap();
        assert!(at("4m2") < at("36m2") && at("36m2") < at("144m2"), "{svg}");
        let named = [report("a", &[("west", 0.1), ("east", 0.3)])];
        assert_eq!(Report::area_groups(&named), ["west", "east"]);
        // The table: a row per report, TSR and PSR per area, no map column without maps.
        let table = tsr_table_markdown(&reports, "T");
        assert!(
            table.starts_with("# T\n\n| method | frames | TSR | PSR | TSR 4m2 | PSR 4m2 | TSR 36m2 |"),
            "{table}"
        );
        assert!(table.contains("| sift<sift> | 0 | 50.0 % |") && !table.contains(" map |"), "{table}");
        assert!(table.contains("| 40.0 % |") && table.contains(" — | — |"), "{table}");
        // Without area groups, one group of the pooled TSR.
        let svg = tsr_chart_svg(&[report("a", &[])]);
        assert!(svg.contains("<title>a all: 50.0 %</title>"), "{svg}");
    }
}
