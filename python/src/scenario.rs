//! `Scenario`: load a built-in or a file, read and edit its resolved fields, list its runs.

use std::path::Path;

use koala_scenarios::sweep::set_field_for;
use koala_synth::dataset::RunKind;
use pyo3::prelude::*;

use crate::koala_err;

/// A resolved, validated scenario (immutable: `with_field` returns an edited copy).
#[pyclass(module = "koala._koala", frozen)]
pub struct Scenario {
    pub(crate) inner: koala_scenarios::Scenario,
}

#[pymethods]
impl Scenario {
    /// A built-in scenario by name, or a scenario TOML file by path.
    #[staticmethod]
    fn load(name_or_path: &str) -> PyResult<Self> {
        Ok(Self { inner: koala_scenarios::load(name_or_path).map_err(koala_err)? })
    }

    /// A scenario from TOML text; `origin` names it in errors.
    #[staticmethod]
    #[pyo3(signature = (text, origin = "<string>"))]
    fn from_toml(text: &str, origin: &str) -> PyResult<Self> {
        let inner = koala_scenarios::Scenario::from_toml_str(text, Path::new(origin)).map_err(koala_err)?;
        Ok(Self { inner })
    }

    /// The scenario's name.
    #[getter]
    fn name(&self) -> &str {
        &self.inner.name
    }

    /// The one-line description.
    #[getter]
    fn description(&self) -> &str {
        &self.inner.description
    }

    /// The master seed.
    #[getter]
    fn seed(&self) -> u64 {
        self.inner.seed
    }

    /// The resolved TOML (loads back to an equal scenario).
    fn to_toml(&self) -> PyResult<String> {
        self.inner.to_toml().map_err(koala_err)
    }

    /// The value of a dotted field of the resolved scenario as JSON text; a field inside an
    /// array of tables (`mapping.cell_m`) gives one value per table.
    fn get_json(&self, field: &str) -> PyResult<String> {
        let root: toml::Value = toml::from_str(&self.to_toml()?).map_err(koala_err)?;
        let parts: Vec<&str> = field.split('.').collect();
        let value = lookup(&root, &parts).ok_or_else(|| {
            crate::KoalaError::new_err(format!(
                "`{field}`: no such field in the resolved scenario (`koala scenario show` lists them)"
            ))
        })?;
        serde_json::to_string(&value).map_err(koala_err)
    }

    /// A copy with `field` set to `value` (JSON text), checked as a whole scenario: an unknown
    /// field or an out-of-range value is an error naming the field. The same rules as
    /// `koala sweep --set`.
    fn with_json(&self, field: &str, value: &str) -> PyResult<Self> {
        let json: serde_json::Value = serde_json::from_str(value).map_err(koala_err)?;
        let value = toml::Value::try_from(json)
            .map_err(|e| crate::KoalaError::new_err(format!("`{field}`: {e} (TOML has no null)")))?;
        Ok(Self { inner: set_field_for("with_field", &self.inner, field, &value).map_err(koala_err)? })
    }

    /// The runs as JSON: name, kind, group, seed, frame_stride, wear.
    fn runs_json(&self) -> PyResult<String> {
        let runs: Vec<serde_json::Value> = self
            .inner
            .runs()
            .map_err(koala_err)?
            .iter()
            .map(|r| {
                serde_json::json!({
                    "name": r.name,
                    "kind": if r.kind == RunKind::Mapping { "mapping" } else { "evaluation" },
                    "group": r.group,
                    "seed": r.seed,
                    "frame_stride": r.frame_stride,
                    "wear": r.wear,
                })
            })
            .collect();
        serde_json::to_string(&runs).map_err(koala_err)
    }

    fn __eq__(&self, other: &Self) -> bool {
        self.inner == other.inner
    }

    fn __repr__(&self) -> String {
        format!("Scenario({:?}, seed={})", self.inner.name, self.inner.seed)
    }
}

/// The built-in scenarios' names, smallest first.
#[pyfunction]
pub fn builtins() -> Vec<&'static str> {
    koala_scenarios::BUILTINS.iter().map(|b| b.name).collect()
}

/// `path` under `node`; through an array of tables, one value per table.
fn lookup(node: &toml::Value, path: &[&str]) -> Option<toml::Value> {
    let Some((head, rest)) = path.split_first() else { return Some(node.clone()) };
    match node {
        toml::Value::Table(t) => lookup(t.get(*head)?, rest),
        toml::Value::Array(items) if !items.is_empty() && items.iter().all(toml::Value::is_table) => {
            let values: Option<Vec<toml::Value>> = items.iter().map(|i| lookup(i, path)).collect();
            values.map(toml::Value::Array)
        }
        _ => None,
    }
}
