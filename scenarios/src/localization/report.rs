//! The evaluation report: predictions joined with the ground truth, the paper's metrics per
//! run, per area group and overall, and its markdown tables.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::Path;

use koala_localize::Pose2;
use koala_localize::geometry::{ConfidenceCurve, MAX_WRONG_POINTS, Metrics, MetricsConfig};
use serde::{Deserialize, Serialize};

use super::localize_err;
use super::localizing::TruthRow;
use crate::error::{Result, ScenarioError};
use crate::predictions::PredictionRow;
use crate::synth::pose3;

/// Metrics of one run or group, with mean stage times.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MetricsRow {
    /// Run or group name.
    pub name: String,
    /// The paper's metrics and percentiles.
    pub metrics: Metrics,
    /// Mean detection + description time, ms.
    pub extract_ms: f64,
    /// Mean kNN time, ms.
    pub knn_ms: f64,
    /// Mean mode + RANSAC time, ms.
    pub ransac_ms: f64,
}

/// Map statistics in a report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MapSummary {
    /// Method.
    pub method: String,
    /// Mapping frames used.
    pub frames: u64,
    /// Keypoints detected before clustering.
    pub keypoints: u64,
    /// Map keypoints (clusters).
    pub clusters: u64,
    /// Bytes of map data.
    pub bytes: usize,
    /// Where its keypoints came from: `frames` (the paper's map) or `floor model` (`koala map
    /// --from-floor`), so that a report never uses a floor map silently.
    #[serde(default = "frames_source")]
    pub source: String,
}

impl MapSummary {
    /// The summary of `map`.
    pub fn of(map: &koala_localize::Map) -> Self {
        Self {
            method: map.method.name().to_owned(),
            frames: map.stats.frames,
            keypoints: map.stats.keypoints,
            clusters: map.stats.clusters,
            bytes: map.bytes(),
            source: map.stats.source.name().to_owned(),
        }
    }
}

fn frames_source() -> String {
    koala_localize::MapSource::Frames.name().to_owned()
}

/// An evaluation report: per run, per area group, and overall.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// Scenario name (or "datasets").
    pub scenario: String,
    /// Method.
    pub method: String,
    /// The map.
    pub map: Option<MapSummary>,
    /// Per run.
    pub runs: Vec<MetricsRow>,
    /// Per area group.
    pub groups: Vec<MetricsRow>,
    /// All frames pooled.
    pub overall: MetricsRow,
    /// All frames pooled: TSR against PSR − TSR for each threshold on the RANSAC inliers
    /// (absent from reports written before it existed).
    #[serde(default)]
    pub confidence: ConfidenceCurve,
    /// The match filter, when it is not the paper's mode filter (`"vote"`: pose voting);
    /// absent for the mode filter, and from `koala eval`, which reads only predictions.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub filter: Option<String>,
}

fn metrics_row(name: &str, pairs: &[(Option<Pose2>, Pose2)], rows: &[&PredictionRow]) -> Result<MetricsRow> {
    let metrics = Metrics::from_results(pairs, &MetricsConfig::default())
        .map_err(|e| localize_err("eval.metrics", e))?;
    let n = rows.len().max(1) as f64;
    Ok(MetricsRow {
        name: name.to_owned(),
        metrics,
        extract_ms: rows.iter().map(|r| r.extract_ms).sum::<f64>() / n,
        knn_ms: rows.iter().map(|r| r.knn_ms).sum::<f64>() / n,
        ransac_ms: rows.iter().map(|r| r.ransac_ms).sum::<f64>() / n,
    })
}

/// (prediction, truth) pairs of some frames, and their prediction rows.
type Joined<'a> = (Vec<(Option<Pose2>, Pose2)>, Vec<&'a PredictionRow>);

/// Joins predictions with ground truth and computes the paper's metrics per run, per group and
/// overall. Every truth frame must have a prediction row (with or without a pose).
pub fn evaluate(
    scenario: &str,
    method: &str,
    map: Option<MapSummary>,
    predictions: &[PredictionRow],
    truth: &[TruthRow],
) -> Result<Report> {
    let by_key: BTreeMap<(&str, u64), &PredictionRow> =
        predictions.iter().map(|r| ((r.run.as_str(), r.index), r)).collect();
    // A prediction no dataset has a truth for would silently drop out of the metrics.
    let known: BTreeSet<(&str, u64)> = truth.iter().map(|t| (t.run.as_str(), t.index)).collect();
    let unknown: Vec<&PredictionRow> =
        predictions.iter().filter(|r| !known.contains(&(r.run.as_str(), r.index))).collect();
    if let Some(first) = unknown.first() {
        return Err(ScenarioError::input(
            "predictions",
            format!(
                "{} have no frame in the datasets, the first for run `{}` frame {}: pass every \
             dataset the predictions were made on",
                unknown.len(),
                first.run,
                first.index
            ),
        ));
    }
    let mut runs: BTreeMap<&str, Joined<'_>> = BTreeMap::new();
    let mut groups: BTreeMap<&str, Joined<'_>> = BTreeMap::new();
    let mut all = (Vec::new(), Vec::new());
    let mut order: Vec<&str> = Vec::new();
    for t in truth {
        let row = by_key.get(&(t.run.as_str(), t.index)).ok_or_else(|| {
            ScenarioError::input("predictions", format!("none for run `{}` frame {}", t.run, t.index))
        })?;
        let pair = (row.predicted.map(pose3), t.truth);
        if !runs.contains_key(t.run.as_str()) {
            order.push(&t.run);
        }
        let r = runs.entry(&t.run).or_default();
        r.0.push(pair);
        r.1.push(row);
        if !t.group.is_empty() {
            let g = groups.entry(&t.group).or_default();
            g.0.push(pair);
            g.1.push(row);
        }
        all.0.push(pair);
        all.1.push(*row);
    }
    let scored: Vec<_> = all.0.iter().zip(&all.1).map(|(&(p, t), r)| (p, t, r.inliers)).collect();
    let confidence = ConfidenceCurve::from_results(&scored, &MetricsConfig::default())
        .map_err(|e| localize_err("eval.confidence", e))?;
    let runs =
        order.iter().map(|name| metrics_row(name, &runs[name].0, &runs[name].1)).collect::<Result<_>>()?;
    let groups = groups.iter().map(|(name, (p, r))| metrics_row(name, p, r)).collect::<Result<_>>()?;
    Ok(Report {
        scenario: scenario.to_owned(),
        method: method.to_owned(),
        map,
        runs,
        groups,
        overall: metrics_row("all", &all.0, &all.1)?,
        confidence,
        filter: None,
    })
}

impl Report {
    /// The metric table as markdown, like the paper's Table 1 plus percentiles and timing.
    pub fn to_markdown(&self) -> String {
        let mut s = format!("# {} — {}\n\n", self.scenario, self.method);
        if let Some(m) = &self.map {
            let _ = writeln!(
                s,
                "Map{}: {} frames, {} keypoints, {} clusters, {:.1} MB.\n",
                if m.source == frames_source() { String::new() } else { format!(" (from the {})", m.source) },
                m.frames,
                m.keypoints,
                m.clusters,
                m.bytes as f64 / 1e6
            );
        }
        if let Some(f) = &self.filter {
            let _ = writeln!(
                s,
                "Matches filtered by `{f}` (`[estimate] filter`), not the paper's mode filter.\n"
            );
        }
        s.push_str("| | frames | TSR | PSR | position error | angle error | p90 position | extract | kNN | RANSAC |\n");
        s.push_str("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
        let rows = self.runs.iter().chain(self.groups.iter()).chain(std::iter::once(&self.overall));
        for (k, r) in rows.enumerate() {
            let label = if k < self.runs.len() {
                format!("run `{}`", r.name)
            } else if r.name == "all" {
                "**all**".to_owned()
            } else {
                format!("area {}", r.name)
            };
            let m = &r.metrics;
            let opt = |v: Option<f64>, f: &dyn Fn(f64) -> String| v.map(f).unwrap_or_else(|| "—".into());
            let _ = writeln!(
                s,
                "| {label} | {} | {:.1} % | {:.1} % | {} | {} | {} | {:.1} ms | {:.1} ms | {:.2} ms |",
                m.frames,
                100.0 * m.tsr,
                100.0 * m.psr,
                opt(m.mean_position_error_m, &|v| format!("{:.1} mm", 1e3 * v)),
                opt(m.mean_angle_error_deg, &|v| format!("{:.2}°", v)),
                opt(m.position_error_percentiles_m.map(|p| p.p90), &|v| format!("{:.1} mm", 1e3 * v)),
                r.extract_ms,
                r.knn_ms,
                r.ransac_ms
            );
        }
        s.push_str(&self.confidence_markdown());
        s
    }

    /// The confidence section of [`Report::to_markdown`]: the threshold on the RANSAC inliers
    /// that brings PSR − TSR within [`MAX_WRONG_POINTS`], what it costs, and a few points of the
    /// curve. Empty without evaluated frames.
    pub fn confidence_markdown(&self) -> String {
        let c = &self.confidence;
        let (Some(none), Some(t)) = (c.unthresholded(), c.threshold) else { return String::new() };
        let mut s =
            String::from("\nConfidence (all frames; a prediction's confidence is its RANSAC inlier count): ");
        if t.min_inliers == none.min_inliers {
            let _ = writeln!(s, "PSR − TSR is {:.1} points without a threshold.", none.wrong_points());
            return s;
        }
        let _ = writeln!(
            s,
            "`[estimate] min_inliers = {}` brings PSR − TSR from {:.1} to {:.1} points (≤ {MAX_WRONG_POINTS}), \
             at {:.1} points of TSR ({:.1} → {:.1} %).\n",
            t.min_inliers,
            none.wrong_points(),
            t.wrong_points(),
            100.0 * (none.tsr - t.tsr),
            100.0 * none.tsr,
            100.0 * t.tsr
        );
        s.push_str("| min inliers | TSR | PSR | PSR − TSR |\n|---:|---:|---:|---:|\n");
        // No threshold, a few thresholds up to the chosen one, and one past it.
        let upto = c.points.iter().position(|p| p.min_inliers == t.min_inliers).unwrap_or(0);
        let mut shown: Vec<usize> = (0..=4).map(|k| k * upto / 4).collect();
        shown.push((upto + 1).min(c.points.len() - 1));
        shown.dedup();
        for i in shown {
            let p = &c.points[i];
            let _ = writeln!(
                s,
                "| {}{} | {:.1} % | {:.1} % | {:.1} |",
                p.min_inliers,
                if i == upto { " (chosen)" } else { "" },
                100.0 * p.tsr,
                100.0 * p.psr,
                p.wrong_points()
            );
        }
        s
    }

    /// The reports in a JSON file that koala wrote: one report (`koala eval --out`, `koala
    /// run`'s `report.json`) or an array of them (`summary.json`).
    pub fn read(path: &Path) -> Result<Vec<Report>> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| ScenarioError::Read { path: path.to_path_buf(), source })?;
        let parse = |message: String| ScenarioError::Parse { path: path.to_path_buf(), message };
        let value: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| parse(format!("not JSON: {e}")))?;
        let not_a_report = |e: serde_json::Error| {
            parse(format!("not a koala report (`koala eval --out`, report.json or summary.json): {e}"))
        };
        if value.is_array() {
            serde_json::from_value(value).map_err(not_a_report)
        } else {
            serde_json::from_value(value).map(|r| vec![r]).map_err(not_a_report)
        }
    }

    /// Every report's area groups, in the order they first appear, except that names that are
    /// all areas (`4m2`, `36m2`, `144m2`) go from the smallest up, as the paper's nested areas.
    pub fn area_groups(reports: &[Report]) -> Vec<&str> {
        let mut groups: Vec<&str> = Vec::new();
        for g in reports.iter().flat_map(|r| &r.groups) {
            if !groups.contains(&g.name.as_str()) {
                groups.push(&g.name);
            }
        }
        let area = |name: &str| {
            name.strip_suffix("m2").and_then(|n| n.parse::<f64>().ok()).filter(|a| a.is_finite())
        };
        let areas: Option<Vec<(f64, &str)>> = groups.iter().map(|g| area(g).map(|a| (a, *g))).collect();
        match areas {
            Some(mut areas) => {
                areas.sort_by(|a, b| a.0.total_cmp(&b.0));
                areas.into_iter().map(|(_, g)| g).collect()
            }
            None => groups,
        }
    }

    /// One markdown table comparing several methods' reports of one scenario: a row per
    /// method with the pooled metrics and the map size, then each area group's TSR.
    pub fn comparison_markdown(reports: &[Report]) -> String {
        let scenario = reports.first().map(|r| r.scenario.as_str()).unwrap_or("");
        let groups = Report::area_groups(reports);
        let mut s = format!("# {scenario}: {} methods\n\n", reports.len());
        s.push_str("| method | frames | TSR | PSR | position error | angle error | map clusters | extract |");
        for g in &groups {
            let _ = write!(s, " TSR {g} |");
        }
        s.push_str("\n|---|---:|---:|---:|---:|---:|---:|---:|");
        s.push_str(&"---:|".repeat(groups.len()));
        s.push('\n');
        for r in reports {
            let m = &r.overall.metrics;
            let opt = |v: Option<f64>, f: &dyn Fn(f64) -> String| v.map(f).unwrap_or_else(|| "—".into());
            let _ = write!(
                s,
                "| {} | {} | {:.1} % | {:.1} % | {} | {} | {} | {:.1} ms |",
                r.method,
                m.frames,
                100.0 * m.tsr,
                100.0 * m.psr,
                opt(m.mean_position_error_m, &|v| format!("{:.1} mm", 1e3 * v)),
                opt(m.mean_angle_error_deg, &|v| format!("{:.2}°", v)),
                r.map.as_ref().map(|m| m.clusters.to_string()).unwrap_or_else(|| "—".into()),
                r.overall.extract_ms,
            );
            for g in &groups {
                match r.groups.iter().find(|x| x.name == *g) {
                    Some(x) => {
                        let _ = write!(s, " {:.1} % |", 100.0 * x.metrics.tsr);
                    }
                    None => s.push_str(" — |"),
                }
            }
            s.push('\n');
        }
        s.push_str(
            "\nOne pass over the frames for all methods: SEG runs once per frame, and its time is \
             charged to the first method that uses it.\n",
        );
        if let Some(f) = reports.iter().find_map(|r| r.filter.as_deref()) {
            let _ = writeln!(
                s,
                "\nMatches filtered by `{f}` (`[estimate] filter`), not the paper's mode filter."
            );
        }
        s
    }
}
