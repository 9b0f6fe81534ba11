//! Checkpoints of a long `koala run`: each finished mapping run's placed keypoints (one
//! [`MapPart`] per method) and each finished evaluation run's predictions, so that the same
//! command run again after a kill, Ctrl-C or a restart goes on where it stopped and computes
//! nothing twice.
//!
//! A checkpoint folder holds `key.json`, what its checkpoints were made from: the resolved
//! scenario (seeds included), where the frames came from, the methods, their models' SHA-256,
//! the map options, the estimation settings and koala's version. A run whose key differs is
//! refused with the fields that differ, never reused. Each file also names the key's digest and
//! its run, so a file copied in from another folder is refused too. Every file is written
//! atomically, so a kill leaves either the whole checkpoint or none.

mod rows;

use std::path::{Path, PathBuf};

use koala_localize::model::Backend;
use koala_localize::{EstimateConfig, Extractor, MapPart, Method, ModelStamp};
use koala_synth::SynthError;
use serde::Serialize;
use serde_json::Value;
use sha2::{Digest, Sha256};

use super::MapOptions;
use crate::error::{Result, ScenarioError};
use crate::outputs::write_atomic;
use crate::predictions::PredictionRow;
use crate::scenario::Scenario;

/// Bumped whenever what a checkpoint holds, or how koala computes it, changes.
const CHECKPOINT_FORMAT: u32 = 1;

/// The manifest's file name in a checkpoint folder.
pub const KEY_FILE: &str = "key.json";

/// Everything a run's results depend on (besides the code): two runs with equal keys give the
/// same bytes, whatever their thread counts.
#[derive(Debug, Serialize)]
pub(crate) struct CheckpointKey<'a> {
    pub format: u32,
    pub koala: &'static str,
    pub scenario: &'a Scenario,
    /// `rendered` (in memory) or `datasets` (read back from `koala synth`'s files, whose poses
    /// are rounded to their file format).
    pub source: &'static str,
    pub methods: Vec<&'static str>,
    /// Per method, the models it runs.
    pub models: Vec<Vec<ModelStamp>>,
    /// Per method, the backend each model runs on (they agree only to the last bits).
    pub backends: Vec<Vec<Backend>>,
    pub map: &'a MapOptions,
    pub estimate: &'a EstimateConfig,
}

impl<'a> CheckpointKey<'a> {
    /// The key of a run of `scenario` with these extractors (one per method, its models
    /// loaded) and settings.
    pub fn new(
        scenario: &'a Scenario,
        rendered: bool,
        extractors: &[Extractor],
        map: &'a MapOptions,
        estimate: &'a EstimateConfig,
    ) -> Self {
        Self {
            format: CHECKPOINT_FORMAT,
            koala: env!("CARGO_PKG_VERSION"),
            scenario,
            source: if rendered { "rendered" } else { "datasets" },
            methods: extractors.iter().map(|e| e.method().name()).collect(),
            models: extractors.iter().map(Extractor::models).collect(),
            backends: extractors.iter().map(Extractor::backends).collect(),
            map,
            estimate,
        }
    }
}

/// An open checkpoint folder whose key matches this run.
#[derive(Debug)]
pub struct Checkpoints {
    dir: PathBuf,
    /// SHA-256 of the key's JSON, lowercase hex.
    digest: String,
    methods: Vec<Method>,
}

impl Checkpoints {
    /// Opens `dir` for a run with `key`, creating it and its `key.json` when new. Refuses a
    /// folder whose key differs, naming the fields that differ.
    pub(crate) fn open(dir: &Path, key: &CheckpointKey<'_>, methods: &[Method]) -> Result<Self> {
        let value = serde_json::to_value(key).map_err(|e| write_error(dir, &e.to_string()))?;
        let digest = open_keyed(
            dir,
            &value,
            "these checkpoints were made by another run",
            "They are never reused for a different run: pass --fresh to discard them, or choose another --out",
        )?;
        Ok(Self { dir: dir.to_owned(), digest, methods: methods.to_vec() })
    }

    /// What a file of `run` records as its origin.
    fn provenance(&self, kind: &str, run: &str) -> String {
        format!("koala run checkpoint {} {kind} {run}", self.digest)
    }

    fn part_path(&self, run: &str, method: Method) -> PathBuf {
        self.dir.join(format!("map.{run}.{}.koalapart", method.name()))
    }

    fn rows_path(&self, run: &str) -> PathBuf {
        self.dir.join(format!("eval.{run}.koalarows"))
    }

    /// Whether mapping run `run` is checkpointed for every method.
    pub(crate) fn has_parts(&self, run: &str) -> bool {
        self.methods.iter().all(|&m| self.part_path(run, m).is_file())
    }

    /// Whether evaluation run `run` is checkpointed.
    pub(crate) fn has_rows(&self, run: &str) -> bool {
        self.rows_path(run).is_file()
    }

    /// Mapping run `run`'s parts, one per method in order, when all are checkpointed.
    pub(crate) fn load_parts(&self, run: &str) -> Result<Option<Vec<MapPart>>> {
        if !self.has_parts(run) {
            return Ok(None);
        }
        let want = self.provenance("map", run);
        let parts = self
            .methods
            .iter()
            .map(|&m| {
                let path = self.part_path(run, m);
                let part = MapPart::load(&path).map_err(|e| super::localize_err("checkpoint", e))?;
                if part.provenance != want || part.method != m {
                    return Err(refused(&path));
                }
                Ok(part)
            })
            .collect::<Result<_>>()?;
        Ok(Some(parts))
    }

    /// Checkpoints mapping run `run`'s parts (one per method, in order).
    pub(crate) fn save_parts(&self, run: &str, parts: &mut [MapPart]) -> Result<()> {
        let provenance = self.provenance("map", run);
        for (part, &m) in parts.iter_mut().zip(&self.methods) {
            part.provenance.clone_from(&provenance);
            part.save(&self.part_path(run, m)).map_err(|e| super::localize_err("checkpoint", e))?;
        }
        Ok(())
    }

    /// Evaluation run `run`'s predictions, one list per method in order, when checkpointed.
    pub(crate) fn load_rows(&self, run: &str) -> Result<Option<Vec<Vec<PredictionRow>>>> {
        let path = self.rows_path(run);
        if !path.is_file() {
            return Ok(None);
        }
        let bytes = std::fs::read(&path).map_err(|e| SynthError::io(&path, e))?;
        let (provenance, rows) = rows::decode(&bytes, &path)?;
        if provenance != self.provenance("eval", run)
            || rows.len() != self.methods.len()
            || rows.iter().flatten().any(|r| r.run != run)
        {
            return Err(refused(&path));
        }
        Ok(Some(rows))
    }

    /// Checkpoints evaluation run `run`'s predictions (one list per method, in order).
    pub(crate) fn save_rows(&self, run: &str, rows: &[Vec<PredictionRow>]) -> Result<()> {
        write_atomic(&self.rows_path(run), &rows::encode(&self.provenance("eval", run), rows))
    }
}

/// A checkpoint whose key file matches but which was not made for this run and key.
/// Opens the keyed folder `dir` for `key`: creates it and its `key.json` when new, refuses it
/// when its key differs (`made_by`, the fields that differ, `advice`). Returns the SHA-256 of
/// the key's text, lowercase hex, which the folder's files name.
pub(crate) fn open_keyed(dir: &Path, key: &Value, made_by: &str, advice: &str) -> Result<String> {
    let text = serde_json::to_string_pretty(key).map_err(|e| write_error(dir, &e.to_string()))?;
    let key_path = dir.join(KEY_FILE);
    match std::fs::read(&key_path) {
        // The text decides (JSON numbers need not read back to the same bits); the parsed
        // values only say what differs.
        Ok(bytes) if bytes != text.as_bytes() => {
            let old: Value = serde_json::from_slice(&bytes).map_err(|e| {
                ScenarioError::input(key_path.display().to_string(), format!("not a key of koala's: {e}"))
            })?;
            let mut differ = Vec::new();
            differences("", &old, key, &mut differ);
            if differ.is_empty() {
                differ.push("the key's text".to_owned());
            }
            let shown = differ.iter().take(6).cloned().collect::<Vec<_>>().join(", ");
            let more =
                if differ.len() > 6 { format!(" and {} more", differ.len() - 6) } else { String::new() };
            return Err(ScenarioError::input(
                key_path.display().to_string(),
                format!("{made_by}: {shown}{more} differ. {advice}"),
            ));
        }
        Ok(_) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            std::fs::create_dir_all(dir).map_err(|e| SynthError::io(dir, e))?;
            write_atomic(&key_path, text.as_bytes())?;
        }
        Err(e) => return Err(SynthError::io(&key_path, e).into()),
    }
    Ok(Sha256::digest(text.as_bytes()).iter().map(|b| format!("{b:02x}")).collect())
}

fn refused(path: &Path) -> ScenarioError {
    ScenarioError::input(
        path.display().to_string(),
        "refused: this checkpoint was made for another run or key (copied in from another folder?); \
         remove it, or pass --fresh to discard every checkpoint",
    )
}

fn write_error(dir: &Path, reason: &str) -> ScenarioError {
    ScenarioError::Write {
        path: dir.to_owned(),
        reason: format!("cannot write the checkpoint key: {reason}"),
    }
}

/// Dotted paths of the leaves where `old` and `new` differ.
fn differences(at: &str, old: &Value, new: &Value, out: &mut Vec<String>) {
    let join = |k: &str| if at.is_empty() { k.to_owned() } else { format!("{at}.{k}") };
    match (old, new) {
        (Value::Object(a), Value::Object(b)) => {
            let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
            keys.sort();
            keys.dedup();
            for k in keys {
                match (a.get(k), b.get(k)) {
                    (Some(x), Some(y)) => differences(&join(k), x, y, out),
                    _ => out.push(join(k)),
                }
            }
        }
        // Element by element, so that an array's read-back rounding is not named either.
        (Value::Array(a), Value::Array(b)) if a.len() == b.len() => {
            for (i, (x, y)) in a.iter().zip(b).enumerate() {
                differences(&format!("{at}[{i}]"), x, y, out);
            }
        }
        (Value::Number(a), Value::Number(b)) => {
            // Within a read-back's rounding is not a difference worth naming.
            let (x, y) = (a.as_f64().unwrap_or(f64::NAN), b.as_f64().unwrap_or(f64::NAN));
            let close = (x - y).abs() <= 1e-12 * x.abs().max(y.abs());
            if a != b && !close {
                out.push(at.to_owned());
            }
        }
        (a, b) if a != b => out.push(if at.is_empty() { "the key".to_owned() } else { at.to_owned() }),
        _ => {}
    }
}

#[cfg(test)]
mod tests;
