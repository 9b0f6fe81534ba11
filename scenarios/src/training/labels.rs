//! SIM training labels, one floor at a time: which floor each dataset shows, and the groups of
//! keypoint observations that share a label (clusters of the source descriptors, or granule
//! ids).
//!
//! Positions are only comparable on one floor: mapping runs of two floor recipes both start at
//! the origin, so clustering them together would join keypoints of different floors that
//! happen to lie at the same place, and granule ids repeat across floors of one seed. So the
//! observations are grouped by floor first (datasets whose resolved scenario has the same floor
//! seed, `[floor]` recipe and wear), each floor is labelled on its own, and the labels are
//! concatenated in order of the floors' first datasets. With one floor this is exactly the
//! labelling of all observations together.

use std::collections::BTreeMap;
use std::path::Path;

use koala_localize::geometry::{WorldKeypoints, cluster_keypoints};
use koala_synth::dataset::RunMeta;

use super::{Observed, SimExportOptions, SimLabels, loc};
use crate::Result;
use crate::scenario::Scenario;

/// The distinct floors of an export's datasets, in order of first appearance.
#[derive(Debug, Default)]
pub(super) struct Floors {
    keys: Vec<String>,
}

impl Floors {
    /// The index of the floor `meta`'s run shows, adding it when new.
    pub(super) fn index(&mut self, meta: &RunMeta) -> u32 {
        let key = floor_key(meta);
        let i = self.keys.iter().position(|k| *k == key).unwrap_or_else(|| {
            self.keys.push(key);
            self.keys.len() - 1
        });
        i as u32
    }

    /// How many floors were seen.
    pub(super) fn count(&self) -> usize {
        self.keys.len()
    }
}

/// What a run's floor is made of: the floor seed, the recipe and, for a worn run, the wear.
/// Runs without a scenario (imported data) share one key; a scenario that does not parse is
/// keyed by its text.
fn floor_key(meta: &RunMeta) -> String {
    if meta.scenario_toml.trim().is_empty() {
        return String::new();
    }
    let Ok(scenario) = Scenario::from_toml_str(&meta.scenario_toml, Path::new(&meta.run_name)) else {
        return meta.scenario_toml.clone();
    };
    let worn = scenario
        .runs()
        .ok()
        .and_then(|runs| runs.into_iter().find(|p| p.name == meta.run_name))
        .is_some_and(|p| p.wear);
    serde_json::json!({
        "floor_seed": scenario.floor_seed(),
        "floor": scenario.floor,
        "wear": worn.then_some(&scenario.wear),
    })
    .to_string()
}

/// The label groups (indices into `observed`), each floor's in turn.
pub(super) fn label_groups(
    observed: &[Observed],
    descriptors: &[f32],
    dim: usize,
    options: &SimExportOptions,
) -> Result<Vec<Vec<u32>>> {
    let mut by_floor: BTreeMap<u32, Vec<u32>> = BTreeMap::new();
    for (i, o) in observed.iter().enumerate() {
        by_floor.entry(o.floor).or_default().push(i as u32);
    }
    let mut groups = Vec::new();
    for members in by_floor.values() {
        match options.labels {
            SimLabels::Clusters => {
                let positions: Vec<[f64; 2]> =
                    members.iter().map(|&i| observed[i as usize].position_in_world_m).collect();
                let frames: Vec<u32> = members.iter().map(|&i| observed[i as usize].frame).collect();
                let desc: Vec<f32> = members
                    .iter()
                    .flat_map(|&i| descriptors[i as usize * dim..(i as usize + 1) * dim].iter().copied())
                    .collect();
                let kps = WorldKeypoints {
                    positions_in_world_m: &positions,
                    frame_ids: &frames,
                    descriptors: &desc,
                    dim,
                };
                let clusters =
                    cluster_keypoints(&kps, &options.cluster).map_err(loc("sim export: clustering"))?;
                groups.extend(
                    clusters
                        .into_iter()
                        .map(|c| c.members.into_iter().map(|m| members[m as usize]).collect()),
                );
            }
            SimLabels::Oracle => {
                let mut by_granule: BTreeMap<u64, Vec<u32>> = BTreeMap::new();
                for &i in members {
                    let o = &observed[i as usize];
                    if o.granule != 0 {
                        by_granule.entry(o.granule).or_default().push(i);
                    }
                }
                groups.extend(
                    by_granule
                        .into_values()
                        .map(|mut m| {
                            // One observation per frame, as the clustering allows.
                            m.dedup_by_key(|&mut i| observed[i as usize].frame);
                            m
                        })
                        .filter(|m| m.len() >= options.cluster.min_members),
                );
            }
        }
    }
    Ok(groups)
}
