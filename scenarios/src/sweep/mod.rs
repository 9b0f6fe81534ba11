//! Robustness sweeps: a scenario run once per value of one or more of its fields, with every
//! method, measuring where each method breaks (`koala sweep`).
//!
//! Each `--set FIELD=v1,v2,…` names a dotted field of the resolved scenario (`koala scenario
//! show`); a field inside `[[evaluation]]` or `[[mapping]]` is set in every run of the list.
//! Several sets vary together, value by value (they must have as many values), and the first is
//! the x axis. A field that changes only what the evaluation sees (the evaluation runs, the
//! camera, the wear layer) reuses the map built once from the unchanged scenario, as a robot
//! that mapped on a good day; any other field (the floor, the mapping runs, the motion capture,
//! the estimator) rebuilds the map for each value. [`builtin`] holds the named sweeps.
//!
//! Every value's reports are kept in `OUT/values/` with the key of what made them, so an
//! interrupted sweep goes on where it stopped when the same command runs again.

mod builtin;
mod output;

use std::path::{Path, PathBuf};

use koala_localize::{EstimateConfig, Method};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

pub use self::builtin::{BUILTIN_SWEEPS, BuiltinSweep, builtin_sweep};
pub use self::output::{SweepPoint, SweepResult};
use crate::error::{Result, ScenarioError};
use crate::localization::{MapOptions, Report, Stage, evaluate_scenario, scenario_localizers};
use crate::outputs::write_atomic;
use crate::scenario::Scenario;

/// One varied field and its values, as TOML values.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepAxis {
    /// Dotted path, e.g. `evaluation.path.speed_m_s`.
    pub field: String,
    /// The values, in order.
    pub values: Vec<toml::Value>,
}

impl SweepAxis {
    /// Parses `FIELD=v1,v2,…`; each value is a TOML literal (`0.3`, `true`, `"png"`, an array
    /// `[1.0, 2.0]` whose commas do not split values; a bare word is read as a string). Errors
    /// name `--set`.
    pub fn parse(spec: &str) -> Result<Self> {
        let (field, values) = spec
            .split_once('=')
            .ok_or_else(|| ScenarioError::option("--set", format!("`{spec}`: expected FIELD=v1,v2,…")))?;
        let field = field.trim();
        if field.is_empty() || field.split('.').any(str::is_empty) {
            return Err(ScenarioError::option(
                "--set",
                format!("`{spec}`: `{field}` is not a dotted field name"),
            ));
        }
        let values: Vec<toml::Value> = top_level_items(values)
            .into_iter()
            .map(|v| {
                let v = v.trim();
                toml::from_str::<toml::Table>(&format!("v = {v}"))
                    .ok()
                    .and_then(|mut t| t.remove("v"))
                    .unwrap_or_else(|| toml::Value::String(v.to_owned()))
            })
            .collect();
        if values.is_empty() || values.iter().any(|v| v.as_str() == Some("")) {
            return Err(ScenarioError::option("--set", format!("`{spec}`: an empty value")));
        }
        Ok(Self { field: field.to_owned(), values })
    }

    /// Whether changing this field leaves the map as it was (only what the evaluation sees).
    pub fn evaluation_only(&self) -> bool {
        let top = self.field.split('.').next().unwrap_or("");
        matches!(top, "evaluation" | "camera" | "wear")
    }
}

/// `text` split at the commas outside brackets, braces and quotes.
fn top_level_items(text: &str) -> Vec<&str> {
    let (mut items, mut depth, mut quote, mut start) = (Vec::new(), 0i32, None, 0);
    for (i, c) in text.char_indices() {
        match (quote, c) {
            (Some(q), _) if c == q => quote = None,
            (Some(_), _) => {}
            (None, '"' | '\'') => quote = Some(c),
            (None, '[' | '{') => depth += 1,
            (None, ']' | '}') => depth -= 1,
            (None, ',') if depth == 0 => {
                items.push(&text[start..i]);
                start = i + 1;
            }
            _ => {}
        }
    }
    items.push(&text[start..]);
    items
}

/// `scenario` with `field` set to `value`, checked as a whole scenario: an unknown field or an
/// out-of-range value is an error naming the field.
pub fn set_field(scenario: &Scenario, field: &str, value: &toml::Value) -> Result<Scenario> {
    set_field_for("--set", scenario, field, value)
}

/// [`set_field`], with errors under `option` (the caller's name for it, e.g. `with_field`).
pub fn set_field_for(
    option: &str,
    scenario: &Scenario,
    field: &str,
    value: &toml::Value,
) -> Result<Scenario> {
    let bad = |why: String| ScenarioError::option(option, format!("`{field}`: {why}"));
    let mut root: toml::Value = toml::from_str(&scenario.to_toml()?).map_err(|e| bad(e.to_string()))?;
    let parts: Vec<&str> = field.split('.').collect();
    let mut found = false;
    set_in(&mut root, &parts, value, &mut found).map_err(bad)?;
    if !found {
        return Err(bad("no such field in the resolved scenario (`koala scenario show` lists them)".into()));
    }
    let text = toml::to_string(&root).map_err(|e| bad(e.to_string()))?;
    Scenario::from_toml_str(&text, Path::new(option)).map_err(|e| bad(format!("= {value}: {e}")))
}

/// Sets `path` under `node`, in every element of an array of tables on the way.
fn set_in(
    node: &mut toml::Value,
    path: &[&str],
    value: &toml::Value,
    found: &mut bool,
) -> std::result::Result<(), String> {
    match node {
        toml::Value::Array(items) if items.iter().all(toml::Value::is_table) => {
            items.iter_mut().try_for_each(|item| set_in(item, path, value, found))
        }
        toml::Value::Table(t) => {
            let (head, rest) = path.split_first().expect("a non-empty path");
            // A field the resolved form leaves out at its default (`camera.leds.failed`) is
            // added; a misspelt one is then refused by the scenario's own parser.
            if rest.is_empty() && !t.contains_key(*head) {
                t.insert((*head).to_owned(), value.clone());
                *found = true;
                return Ok(());
            }
            let Some(child) = t.get_mut(*head) else { return Ok(()) };
            if !rest.is_empty() {
                return set_in(child, rest, value, found);
            }
            let is_table = |v: &toml::Value| v.is_table();
            if child.is_table() || child.as_array().is_some_and(|a| !a.is_empty() && a.iter().all(is_table)) {
                return Err(format!("`{head}` is a table, not a value"));
            }
            *child = value.clone();
            *found = true;
            Ok(())
        }
        _ => Err(format!("`{}` is inside a value, not a table", path[0])),
    }
}

/// What to sweep, and over what.
pub struct SweepSpec<'a> {
    /// The unchanged scenario.
    pub scenario: &'a Scenario,
    /// The varied fields (varied together; the first is the x axis).
    pub axes: &'a [SweepAxis],
    /// The methods, each on every value.
    pub methods: &'a [Method],
    /// Map building options.
    pub options: &'a MapOptions,
    /// The estimator.
    pub estimate: &'a EstimateConfig,
}

impl SweepSpec<'_> {
    /// The number of values (every axis has as many).
    fn len(&self) -> Result<usize> {
        let n = self
            .axes
            .first()
            .map(|a| a.values.len())
            .ok_or_else(|| ScenarioError::option("--set", "nothing to sweep"))?;
        if let Some(a) = self.axes.iter().find(|a| a.values.len() != n) {
            return Err(ScenarioError::option(
                "--set",
                format!(
                    "`{}` has {} values, `{}` {n}: sets vary together, value by value",
                    a.field,
                    a.values.len(),
                    self.axes[0].field
                ),
            ));
        }
        Ok(n)
    }

    /// The scenario at value `i` of every axis.
    fn scenario_at(&self, i: usize) -> Result<Scenario> {
        let mut s = self.scenario.clone();
        for a in self.axes {
            s = set_field(&s, &a.field, &a.values[i])?;
        }
        Ok(s)
    }
}

/// What a value's stored reports were made from: refused when it differs, never reused.
#[derive(Serialize, Deserialize, PartialEq)]
struct ValueKey {
    scenario_sha256: String,
    map_scenario_sha256: String,
    methods: Vec<String>,
    estimate: String,
    /// Map building, and where the models are and how they run.
    options: String,
    koala: String,
}

/// Runs the sweep, writing every value's reports into `out/values/` as it finishes (a value
/// already there with the same key is read back), then the table, JSON and plot. Returns the
/// result and the files written.
pub fn run_sweep(
    spec: &SweepSpec<'_>,
    out: &Path,
    progress: &(dyn Fn(Stage<'_>) + Sync),
) -> Result<(SweepResult, Vec<PathBuf>)> {
    let n = spec.len()?;
    let scenarios: Vec<Scenario> = (0..n).map(|i| spec.scenario_at(i)).collect::<Result<_>>()?;
    let reuse_map = spec.axes.iter().all(SweepAxis::evaluation_only);
    let values_dir = out.join("values");
    std::fs::create_dir_all(&values_dir)
        .map_err(|e| ScenarioError::Write { path: values_dir.clone(), reason: e.to_string() })?;
    let sha =
        |s: &Scenario| -> Result<String> { Ok(format!("{:x}", Sha256::digest(s.to_toml()?.as_bytes()))) };
    let mut shared = None;
    let mut points = Vec::new();
    for (i, scenario) in scenarios.iter().enumerate() {
        let map_scenario = if reuse_map { spec.scenario } else { scenario };
        let key = ValueKey {
            scenario_sha256: sha(scenario)?,
            map_scenario_sha256: sha(map_scenario)?,
            methods: spec.methods.iter().map(|m| m.name().to_owned()).collect(),
            estimate: serde_json::to_string(spec.estimate).unwrap_or_default(),
            options: format!("{:?}", spec.options),
            koala: env!("CARGO_PKG_VERSION").to_owned(),
        };
        let path = values_dir.join(format!("{i:03}.json"));
        let reports = match read_value(&path, &key)? {
            Some(reports) => reports,
            None => {
                let fresh;
                let localizers = if reuse_map {
                    if shared.is_none() {
                        shared = Some(scenario_localizers(
                            spec.scenario,
                            spec.methods,
                            spec.options,
                            spec.estimate,
                            progress,
                        )?);
                    }
                    shared.as_ref().expect("built above")
                } else {
                    fresh =
                        scenario_localizers(scenario, spec.methods, spec.options, spec.estimate, progress)?;
                    &fresh
                };
                let reports: Vec<Report> =
                    evaluate_scenario(scenario, localizers, progress)?.into_iter().map(|(r, _)| r).collect();
                let stored = StoredValue { key, reports };
                let json = serde_json::to_string_pretty(&stored)
                    .map_err(|e| ScenarioError::Write { path: path.clone(), reason: e.to_string() })?;
                write_atomic(&path, json.as_bytes())?;
                stored.reports
            }
        };
        let values: Vec<toml::Value> = spec.axes.iter().map(|a| a.values[i].clone()).collect();
        points.extend(reports.iter().map(|r| SweepPoint::new(&values, r)));
    }
    let result = SweepResult {
        scenario: spec.scenario.name.clone(),
        fields: spec.axes.iter().map(|a| a.field.clone()).collect(),
        map_reused: reuse_map,
        points,
    };
    let files = result.write(out)?;
    Ok((result, files))
}

/// One value's reports, with their key.
#[derive(Serialize, Deserialize)]
struct StoredValue {
    key: ValueKey,
    reports: Vec<Report>,
}

/// The reports stored at `path` when they were made with `key`; `None` when there are none or
/// they were made otherwise (then they are made again).
fn read_value(path: &Path, key: &ValueKey) -> Result<Option<Vec<Report>>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(ScenarioError::Read { path: path.to_path_buf(), source: e }),
    };
    Ok(serde_json::from_str::<StoredValue>(&text).ok().filter(|s| s.key == *key).map(|s| s.reports))
}

#[cfg(test)]
mod tests;
