//! A sweep's results: one point per value and method, written as a table, JSON and a plot.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Result, ScenarioError};
use crate::localization::Report;
use crate::outputs::write_atomic;
use crate::plot::SweepLine;

/// One method at one value.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepPoint {
    /// The value of every varied field, as written (TOML).
    pub values: Vec<String>,
    /// The first field's value as a number, when it is one (the plot's x).
    pub x: Option<f64>,
    /// The method.
    pub method: String,
    /// Evaluation frames.
    pub frames: usize,
    /// True success rate, 0–1.
    pub tsr: f64,
    /// Prediction success rate, 0–1.
    pub psr: f64,
    /// Mean position error of the true successes, metres.
    pub mean_position_error_m: Option<f64>,
    /// Mean angle error of the true successes, degrees.
    pub mean_angle_error_deg: Option<f64>,
}

impl SweepPoint {
    pub(super) fn new(values: &[toml::Value], report: &Report) -> Self {
        let m = &report.overall.metrics;
        let x = values.first().and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)));
        Self {
            values: values.iter().map(ToString::to_string).collect(),
            x,
            method: report.method.clone(),
            frames: m.frames,
            tsr: m.tsr,
            psr: m.psr,
            mean_position_error_m: m.mean_position_error_m,
            mean_angle_error_deg: m.mean_angle_error_deg,
        }
    }
}

/// Every point of a sweep.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepResult {
    /// The unchanged scenario's name.
    pub scenario: String,
    /// The varied fields; the first is the x axis.
    pub fields: Vec<String>,
    /// Whether every value was localized against the one map of the unchanged scenario.
    pub map_reused: bool,
    /// Value by value, method by method.
    pub points: Vec<SweepPoint>,
}

impl SweepResult {
    /// The methods, in their first order.
    fn methods(&self) -> Vec<&str> {
        let mut out: Vec<&str> = Vec::new();
        for p in &self.points {
            if !out.contains(&p.method.as_str()) {
                out.push(&p.method);
            }
        }
        out
    }

    /// The table: a row per value, TSR, PSR and mean position error per method.
    pub fn to_markdown(&self) -> String {
        let methods = self.methods();
        let mut s = format!(
            "# Sweep of `{}` over {}\n\n",
            self.scenario,
            self.fields.iter().map(|f| format!("`{f}`")).collect::<Vec<_>>().join(", ")
        );
        let map = if self.map_reused {
            "Every value is localized against the one map of the unchanged scenario."
        } else {
            "The map is rebuilt for every value."
        };
        let _ = writeln!(s, "{map} TSR / PSR in %, mean position error of the true successes in mm.\n");
        let _ = write!(s, "| {} |", self.fields.join(" | "));
        for m in &methods {
            let _ = write!(s, " {m} TSR | {m} PSR | {m} error |");
        }
        s.push('\n');
        let _ = write!(s, "|{}", "---|".repeat(self.fields.len()));
        s.push_str(&"---:|".repeat(3 * methods.len()));
        s.push('\n');
        let mut values: Vec<&Vec<String>> = Vec::new();
        for p in &self.points {
            if values.last() != Some(&&p.values) {
                values.push(&p.values);
            }
        }
        for v in values {
            let _ = write!(s, "| {} |", v.join(" | "));
            for m in &methods {
                match self.points.iter().find(|p| &p.values == v && p.method == *m) {
                    Some(p) => {
                        let err = p.mean_position_error_m.map_or("—".into(), |e| format!("{:.2}", e * 1e3));
                        let _ = write!(s, " {:.1} | {:.1} | {err} |", 100.0 * p.tsr, 100.0 * p.psr);
                    }
                    None => s.push_str(" | | |"),
                }
            }
            s.push('\n');
        }
        s
    }

    /// The lines of the plot: per method, TSR, PSR (%) and error (mm) at each numeric value.
    fn lines(&self) -> Vec<SweepLine> {
        self.methods()
            .into_iter()
            .map(|m| {
                let pts: Vec<&SweepPoint> =
                    self.points.iter().filter(|p| p.method == m && p.x.is_some()).collect();
                let at = |f: &dyn Fn(&SweepPoint) -> Option<f64>| -> Vec<(f64, f64)> {
                    pts.iter().filter_map(|p| Some((p.x?, f(p)?))).collect()
                };
                SweepLine {
                    method: m.to_owned(),
                    tsr: at(&|p| Some(100.0 * p.tsr)),
                    psr: at(&|p| Some(100.0 * p.psr)),
                    error_mm: at(&|p| p.mean_position_error_m.map(|e| e * 1e3)),
                }
            })
            .collect()
    }

    /// Writes `sweep.json`, `sweep.md` and, when the first field's values are numbers, the plot
    /// `sweep.png` and `sweep.svg` into `out`; returns the files written.
    pub fn write(&self, out: &Path) -> Result<Vec<PathBuf>> {
        let json = out.join("sweep.json");
        let text = serde_json::to_string_pretty(self)
            .map_err(|e| ScenarioError::Write { path: json.clone(), reason: e.to_string() })?;
        write_atomic(&json, text.as_bytes())?;
        let md = out.join("sweep.md");
        write_atomic(&md, self.to_markdown().as_bytes())?;
        let mut files = vec![json, md];
        if self.points.iter().all(|p| p.x.is_some()) {
            let title = format!("{}: sweep of {}", self.scenario, self.fields[0]);
            files.extend(crate::plot::sweep_plot(
                &out.join("sweep.png"),
                &title,
                &self.fields[0],
                &self.lines(),
            )?);
        }
        Ok(files)
    }
}
