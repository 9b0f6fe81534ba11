//! The steps after rendering: datasets written (`synthesize`), maps built and opened (`Map`),
//! frames localized (`Localizer`, `Predictions`), the paper's metrics (`evaluate`), and whole
//! scenarios run in memory (`run_scenario`): the library calls behind `koala synth`, `map`,
//! `localize`, `eval` and `run`, with their defaults.

use std::path::{Path, PathBuf};
use std::str::FromStr;

use koala_localize::{AnyMap, EstimateConfig, ExtractorOptions, Method};
use koala_scenarios::localization::{
    FrameSource, MapOptions, PredictionRow, build_map_from_datasets, evaluate as evaluate_rows,
    localize_datasets, read_predictions, run_scenario_many, stored_estimate, truth_from_datasets,
    write_predictions,
};
use koala_scenarios::models::ModelsEnv;
use koala_scenarios::synth::{SynthOptions, synthesize as synthesize_runs};
use koala_synth::dataset::{DatasetFormat, RunKind};
use pyo3::prelude::*;

use crate::frames::Pose;
use crate::scenario::Scenario;
use crate::{KoalaError, koala_err, source_models};

/// The extractor options: `models`, else `$KOALA_MODELS`, else `./models`, else the source
/// tree's; the backend from `KOALA_ONNX_BACKEND`. The one place the package reads them.
fn extractor(models: Option<&Path>) -> PyResult<ExtractorOptions> {
    let (models_var, backend_var) = ModelsEnv::NAMES;
    let env = ModelsEnv { models_dir: std::env::var_os(models_var), backend: std::env::var_os(backend_var) };
    koala_scenarios::models::extractor_options(models, &env, &source_models()).map_err(koala_err)
}

fn method(name: &str) -> PyResult<Method> {
    Method::from_str(name).map_err(koala_err)
}

/// `base` with the keys of the JSON object `overrides` replaced (a shallow merge, checked by the
/// type's own deserializer, so an unknown key or a bad value is an error naming it).
fn merged<T: Clone + serde::Serialize + serde::de::DeserializeOwned>(
    what: &str,
    base: &T,
    overrides: Option<&str>,
) -> PyResult<T> {
    let Some(text) = overrides else { return Ok(base.clone()) };
    let mut value = serde_json::to_value(base).map_err(koala_err)?;
    let extra: serde_json::Value = serde_json::from_str(text).map_err(koala_err)?;
    let (Some(target), Some(extra)) = (value.as_object_mut(), extra.as_object()) else {
        return Err(KoalaError::new_err(format!("{what}: expected a dict of settings")));
    };
    for (k, v) in extra {
        target.insert(k.clone(), v.clone());
    }
    serde_json::from_value(value).map_err(|e| KoalaError::new_err(format!("{what}: {e}")))
}

/// Writes the scenario's runs (all, or `runs`) into `out` as `koala synth` does, resuming runs
/// already complete unless `overwrite`. Returns a JSON list: name, kind, path, frames, skipped.
#[pyfunction]
#[pyo3(signature = (scenario, out, runs = None, format = None, jobs = None, overwrite = false))]
pub fn synthesize(
    py: Python<'_>,
    scenario: &Scenario,
    out: PathBuf,
    runs: Option<Vec<String>>,
    format: Option<&str>,
    jobs: Option<usize>,
    overwrite: bool,
) -> PyResult<String> {
    let format = format
        .map(|f| {
            serde_json::from_value::<DatasetFormat>(serde_json::Value::String(f.to_owned()))
                .map_err(|_| KoalaError::new_err(format!("format: `{f}` is not one of mcap, ros2, folder")))
        })
        .transpose()?;
    let options =
        SynthOptions { out_dir: out, format, runs: runs.unwrap_or_default(), shard: None, jobs, overwrite };
    let inner = &scenario.inner;
    let summaries = py.detach(|| synthesize_runs(inner, &options, &|_| {})).map_err(koala_err)?;
    let rows: Vec<serde_json::Value> = summaries
        .iter()
        .map(|s| {
            serde_json::json!({
                "name": s.name,
                "kind": if s.kind == RunKind::Mapping { "mapping" } else { "evaluation" },
                "path": s.path,
                "frames": s.frames,
                "skipped": s.skipped,
            })
        })
        .collect();
    serde_json::to_string(&rows).map_err(koala_err)
}

/// A KOALA map: built from mapping datasets, or opened from a file (full or compact).
#[pyclass(module = "koala._koala", frozen)]
pub struct Map {
    inner: AnyMap,
}

#[pymethods]
impl Map {
    /// Opens a map file `koala map` or `Map.save` wrote (full or compact).
    #[staticmethod]
    fn open(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        Ok(Self { inner: py.detach(|| AnyMap::open(&path)).map_err(koala_err)? })
    }

    /// The method whose descriptors the map holds.
    #[getter]
    fn method(&self) -> &'static str {
        self.inner.method().name()
    }

    fn __len__(&self) -> usize {
        match &self.inner {
            AnyMap::Full(m) => m.len(),
            AnyMap::Compact(m) => m.len(),
        }
    }

    /// Writes a full map to `path` (a compact map is already a file).
    fn save(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        let AnyMap::Full(map) = &self.inner else {
            return Err(KoalaError::new_err("save: a compact map is read from its file; copy the file"));
        };
        py.detach(|| map.save(&path)).map_err(koala_err)
    }

    /// Every map keypoint as `(x_m, y_m, member_count, spread_m)`, in the map's order (full
    /// maps).
    fn keypoints(&self) -> PyResult<Vec<(f64, f64, u32, f64)>> {
        let AnyMap::Full(map) = &self.inner else {
            return Err(KoalaError::new_err("keypoints: only a full map holds them in memory"));
        };
        Ok(map
            .keypoints
            .iter()
            .map(|k| (k.position_in_world_m[0], k.position_in_world_m[1], k.member_count, k.spread_m))
            .collect())
    }

    /// The build statistics (frames, keypoints, clusters, what was dropped, the map's source)
    /// as JSON.
    fn stats_json(&self) -> PyResult<String> {
        match &self.inner {
            AnyMap::Full(m) => serde_json::to_string(&m.stats),
            AnyMap::Compact(m) => serde_json::to_string(&m.stats),
        }
        .map_err(koala_err)
    }

    fn __repr__(&self) -> String {
        format!("Map(method={:?}, points={})", self.method(), self.__len__())
    }
}

/// Builds a map of `method` from mapping datasets, as `koala map` does. `options` is a JSON
/// object over the defaults (`frame_step`, `map`, `outliers`).
#[pyfunction]
#[pyo3(signature = (datasets, method = "seg-sim-3", models = None, options = None))]
pub fn build_map(
    py: Python<'_>,
    datasets: Vec<PathBuf>,
    method: &str,
    models: Option<PathBuf>,
    options: Option<&str>,
) -> PyResult<Map> {
    let method = self::method(method)?;
    let mut options: MapOptions = merged("options", &MapOptions::default(), options)?;
    options.extractor = Some(extractor(models.as_deref())?);
    let map =
        py.detach(|| build_map_from_datasets(&datasets, method, &options, &|_| {})).map_err(koala_err)?;
    Ok(Map { inner: AnyMap::Full(Box::new(map)) })
}

/// A map with its extractor and estimation settings, ready to localize frames.
#[pyclass(module = "koala._koala", frozen)]
pub struct Localizer {
    inner: koala_localize::Localizer,
}

#[pymethods]
impl Localizer {
    /// A localizer over `map` (a `Map`, copied, or a map file's path). `estimate` is a JSON
    /// object over the scenario's `[estimate]` stored in `datasets` (else the paper's
    /// defaults): `k`, `filter`, `min_inliers`, `index`, `mode`, `ransac`, `vote`.
    #[new]
    #[pyo3(signature = (map, datasets = None, models = None, estimate = None))]
    fn new(
        py: Python<'_>,
        map: &Bound<'_, PyAny>,
        datasets: Option<Vec<PathBuf>>,
        models: Option<PathBuf>,
        estimate: Option<&str>,
    ) -> PyResult<Self> {
        let any = if let Ok(m) = map.cast::<Map>() {
            match &m.get().inner {
                AnyMap::Full(full) => AnyMap::Full(full.clone()),
                AnyMap::Compact(_) => {
                    return Err(KoalaError::new_err("Localizer: pass a compact map by its path"));
                }
            }
        } else {
            let path: PathBuf = map.extract()?;
            py.detach(|| AnyMap::open(&path)).map_err(koala_err)?
        };
        let stored = match &datasets {
            Some(paths) => stored_estimate(paths).map_err(koala_err)?,
            None => None,
        };
        let estimate: EstimateConfig = merged("estimate", &stored.unwrap_or_default(), estimate)?;
        let options = extractor(models.as_deref())?;
        let inner = py
            .detach(|| {
                let extractor = any.method().extractor_with(any.calibration(), &options)?;
                koala_localize::Localizer::with_any(any, estimate, extractor)
            })
            .map_err(koala_err)?;
        Ok(Self { inner })
    }

    /// The estimation settings in use, as JSON.
    fn estimate_json(&self) -> PyResult<String> {
        serde_json::to_string(self.inner.config()).map_err(koala_err)
    }

    /// Localizes every frame of evaluation datasets, as `koala localize` does.
    fn localize(&self, py: Python<'_>, datasets: Vec<PathBuf>) -> PyResult<Predictions> {
        let rows = py.detach(|| localize_datasets(&self.inner, &datasets, &|_| {})).map_err(koala_err)?;
        Ok(Predictions { rows })
    }
}

/// Every localized frame's prediction, as `koala localize` writes them.
#[pyclass(module = "koala._koala", frozen)]
pub struct Predictions {
    rows: Vec<PredictionRow>,
}

#[pymethods]
impl Predictions {
    /// Reads a predictions CSV.
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        Ok(Self { rows: read_predictions(&path).map_err(koala_err)? })
    }

    /// Writes the predictions CSV (`koala eval` reads it).
    fn save(&self, path: PathBuf) -> PyResult<()> {
        write_predictions(&path, &self.rows).map_err(koala_err)
    }

    fn __len__(&self) -> usize {
        self.rows.len()
    }

    /// The rows: `(run, index, t_s, predicted pose or None, keypoints, matches, inliers,
    /// failure code or None, extract_ms, knn_ms, ransac_ms)`.
    #[allow(clippy::type_complexity)]
    fn rows(
        &self,
    ) -> Vec<(String, u64, f64, Option<Pose>, usize, usize, usize, Option<String>, f64, f64, f64)> {
        self.rows
            .iter()
            .map(|r| {
                (
                    r.run.clone(),
                    r.index,
                    r.t_s,
                    r.predicted.map(crate::frames::pose),
                    r.keypoints,
                    r.matches,
                    r.inliers,
                    r.failure.as_ref().map(|f| f.code()),
                    r.extract_ms,
                    r.knn_ms,
                    r.ransac_ms,
                )
            })
            .collect()
    }
}

/// The paper's metrics (PSR, TSR within 10 cm and 20°, per run, per area group, overall) of
/// `predictions` against the exact poses in `datasets`, as `koala eval`; the report as JSON.
#[pyfunction]
pub fn evaluate(py: Python<'_>, predictions: &Predictions, datasets: Vec<PathBuf>) -> PyResult<String> {
    let report = py
        .detach(|| {
            let truth = truth_from_datasets(&datasets)?;
            evaluate_rows("datasets", "", None, &predictions.rows, &truth)
        })
        .map_err(koala_err)?;
    serde_json::to_string(&report).map_err(koala_err)
}

/// The whole experiment in memory, as `koala run` (without writing anything): the scenario's
/// mapping runs rendered into one map per method, its evaluation runs localized and evaluated
/// with the scenario's `[estimate]`. One report per method, as a JSON list.
#[pyfunction]
#[pyo3(signature = (scenario, methods, models = None))]
pub fn run_scenario(
    py: Python<'_>,
    scenario: &Scenario,
    methods: Vec<String>,
    models: Option<PathBuf>,
) -> PyResult<String> {
    let methods: Vec<Method> = methods.iter().map(|m| method(m)).collect::<PyResult<_>>()?;
    let options = MapOptions { extractor: Some(extractor(models.as_deref())?), ..MapOptions::default() };
    let inner = &scenario.inner;
    let outputs = py
        .detach(|| {
            run_scenario_many(
                inner,
                &methods,
                &options,
                &inner.estimate,
                FrameSource::Synthesize,
                None,
                &|_| {},
            )
        })
        .map_err(koala_err)?;
    let reports: Vec<_> = outputs.iter().map(|o| &o.report).collect();
    serde_json::to_string(&reports).map_err(koala_err)
}
