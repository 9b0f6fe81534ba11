//! Sharded map building: `koala map --shard i/N` places the keypoints of shard i's mapping
//! datasets (dealt round-robin by position, as `koala synth --shard` deals runs) into one
//! [`MapPart`] file per dataset; `koala map merge` joins every shard's parts in dataset order
//! and clusters them once, across shard borders, so the merged map has the bytes of the
//! unsharded `koala map` on the same datasets.
//!
//! Shards are independent processes with files in and out. Each part is written atomically and
//! a finished one is skipped when its shard runs again, so a failed shard is rerun alone and
//! goes on where it stopped. Every part names its key (the datasets' runs and seeds, the
//! method, its models, the settings, koala's version) and its position; a part of another key
//! is refused, never reused or merged.

use std::path::{Path, PathBuf};

use koala_localize::{Map, MapBuilder, MapConfig, MapPart, Method};
use koala_synth::dataset::read_meta;
use serde::Serialize;
use sha2::{Digest, Sha256};

use super::mapping::{MapOptions, map_run};
use super::source::{DatasetRun, RunSource};
use super::{Stage, localize_err};
use crate::error::{Result, ScenarioError};
use crate::synth::Shard;

/// What a shard did.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ShardSummary {
    /// Part files written now.
    pub written: Vec<PathBuf>,
    /// Part files that were there already, finished, and were kept.
    pub kept: Vec<PathBuf>,
}

/// The key every part of one sharded map names.
#[derive(Serialize)]
struct PartKey<'a> {
    format: u32,
    koala: &'static str,
    method: &'static str,
    models: &'a [koala_localize::ModelStamp],
    /// Each mapping dataset's run name and seed, in order.
    runs: Vec<(String, u64)>,
    frame_step: usize,
    outliers: &'a koala_localize::geometry::OutlierConfig,
}

/// The part file of the dataset at `position`.
pub fn part_path(dir: &Path, position: usize) -> PathBuf {
    dir.join(format!("run-{position:05}.koalapart"))
}

/// What a part records: the key's digest, its position and the number of datasets.
fn provenance(digest: &str, position: usize, count: usize) -> String {
    format!("koala map part {digest} {position}/{count}")
}

/// Builds shard `shard` of the map of `paths` (all the mapping datasets, in the same order in
/// every shard): one part per dataset at a position `p` with `p % N == i`, in `out_dir`.
pub fn build_shard(
    paths: &[PathBuf],
    method: Method,
    options: &MapOptions,
    shard: Shard,
    out_dir: &Path,
    progress: &(dyn Fn(Stage<'_>) + Sync),
) -> Result<ShardSummary> {
    let runs = paths
        .iter()
        .map(|p| read_meta(p).map(|m| (m.run_name, m.seed)))
        .collect::<std::result::Result<Vec<_>, _>>()?;
    let mine: Vec<usize> =
        (0..paths.len()).filter(|p| p % shard.count as usize == shard.index as usize).collect();
    let mut summary = ShardSummary::default();
    let Some(&first) = mine.first() else { return Ok(summary) };
    std::fs::create_dir_all(out_dir).map_err(|e| koala_synth::SynthError::io(out_dir, e))?;
    let first = DatasetRun::open(&paths[first])?;
    let extractor = options.extractor(method, first.calibration())?;
    let models = extractor.models();
    let key = PartKey {
        format: 1,
        koala: env!("CARGO_PKG_VERSION"),
        method: method.name(),
        models: &models,
        runs,
        frame_step: options.frame_step.max(1),
        outliers: &options.outliers,
    };
    let digest = digest(&key)?;
    let template =
        MapBuilder::with_extractor(extractor.clone(), first.calibration().clone(), options.map.clone())
            .map_err(|e| localize_err("map", e))?;
    drop(first);
    for p in mine {
        let path = part_path(out_dir, p);
        let want = provenance(&digest, p, paths.len());
        if path.is_file() {
            let part = MapPart::load(&path).map_err(|e| localize_err("map part", e))?;
            if part.provenance != want {
                return Err(foreign(&path));
            }
            progress(Stage::Resumed {
                what: "map",
                run: &key.runs[p].0,
                frames: part.frame_ids.len() as u64,
            });
            summary.kept.push(path);
            continue;
        }
        let source = DatasetRun::open(&paths[p])?;
        let mut parts = map_run(
            &source,
            p,
            std::slice::from_ref(&template),
            std::slice::from_ref(&extractor),
            options,
            progress,
        )?;
        let mut part = parts.pop().ok_or_else(|| ScenarioError::input("map", "no part was built"))?;
        part.provenance = want;
        part.save(&path).map_err(|e| localize_err("map part", e))?;
        summary.written.push(path);
    }
    Ok(summary)
}

/// Joins the parts every shard wrote into `dir` (all of them, or an error naming the missing
/// ones) in dataset order, and clusters them into one map with `config`.
pub fn merge_shards(dir: &Path, config: &MapConfig, progress: &(dyn Fn(Stage<'_>) + Sync)) -> Result<Map> {
    let entries = std::fs::read_dir(dir).map_err(|e| koala_synth::SynthError::io(dir, e))?;
    let mut found: Vec<usize> = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|e| koala_synth::SynthError::io(dir, e))?;
        let name = entry.file_name();
        let Some(position) = name
            .to_str()
            .and_then(|n| n.strip_prefix("run-")?.strip_suffix(".koalapart"))
            .and_then(|n| n.parse::<usize>().ok())
        else {
            continue;
        };
        found.push(position);
    }
    found.sort_unstable();
    let Some(&first) = found.first() else {
        return Err(ScenarioError::input(
            dir.display().to_string(),
            "no map parts (run-NNNNN.koalapart) here: build them with `koala map --shard I/N --out DIR`",
        ));
    };
    let mut joined = MapPart::load(&part_path(dir, first)).map_err(|e| localize_err("map part", e))?;
    let (digest, count) =
        parse_provenance(&joined.provenance).ok_or_else(|| foreign(&part_path(dir, first)))?;
    let missing: Vec<String> =
        (0..count).filter(|p| found.binary_search(p).is_err()).map(|p| p.to_string()).collect();
    if !missing.is_empty() {
        return Err(ScenarioError::input(
            dir.display().to_string(),
            format!(
                "the parts of datasets {} of {count} are missing: run the shards that build them",
                missing.join(", ")
            ),
        ));
    }
    // Every part, the first included, must be the one its file name says, of this map.
    if joined.provenance != provenance(&digest, first, count) {
        return Err(foreign(&part_path(dir, first)));
    }
    for p in found.into_iter().skip(1) {
        let path = part_path(dir, p);
        let part = MapPart::load(&path).map_err(|e| localize_err("map part", e))?;
        if part.provenance != provenance(&digest, p, count) {
            return Err(foreign(&path));
        }
        joined.append(part).map_err(|e| localize_err(&path.display().to_string(), e))?;
    }
    progress(Stage::Clustering);
    joined.cluster(config).map_err(|e| localize_err("map", e))
}

/// The key's digest and the dataset count of a part's provenance.
fn parse_provenance(p: &str) -> Option<(String, usize)> {
    let rest = p.strip_prefix("koala map part ")?;
    let (digest, at) = rest.split_once(' ')?;
    let (_, count) = at.split_once('/')?;
    Some((digest.to_owned(), count.parse().ok()?))
}

fn digest(key: &PartKey<'_>) -> Result<String> {
    let text = serde_json::to_vec(key)
        .map_err(|e| ScenarioError::input("map part", format!("the key does not serialise: {e}")))?;
    Ok(Sha256::digest(&text).iter().map(|b| format!("{b:02x}")).collect())
}

fn foreign(path: &Path) -> ScenarioError {
    ScenarioError::input(
        path.display().to_string(),
        "refused: this map part belongs to another sharded map (other datasets, method, models or \
         settings); remove it, or use another --out",
    )
}
