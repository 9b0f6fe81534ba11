//! Training data for the SEG and SIM networks, exported from synthetic datasets.
//!
//! The trainer (the `koala_train` Python package under `train/`) reads what this module writes:
//! `.npy` arrays plus a `meta.json`, in a `train/` and a `val/` folder. The layouts are in
//! `train/README.md`. No hand labels are needed: the simulator writes exact class masks (SEG
//! targets) and granule ids (SIM oracle labels).
//!
//! Every export is deterministic: the same datasets and options give the same bytes.

use std::path::{Path, PathBuf};

use std::sync::Arc;

use koala_localize::geometry::{ClusterConfig, OutlierConfig, normalize};
use koala_localize::model::{ModelKind, ModelRequest, OnnxModel, PatchInput, PatchRotation, RuntimeOptions};
use koala_localize::seg::{PatchSource, PatchSpec, SegConfig, cut_patches_u8};
use koala_localize::sift::Sift;
use koala_localize::{Describer, PixelCalibration, Pose2, RgbImageView, SegDetector, SimDescriber};
use koala_synth::SynthError;
use koala_synth::dataset::{DatasetReader, decode_frame};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::localization::{pixel_calibration, recorded_poses};

mod labels;
use crate::npy::NpyWriter;
use crate::{Result, ScenarioError};

/// Options of [`export_seg`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SegExportOptions {
    /// Take every n-th frame of each dataset (≥ 1). Default 20.
    pub every: usize,
    /// Of the taken frames, every n-th goes to validation (≥ 2). Default 5.
    pub val_every: usize,
    /// At most this many frames in all (0: no cap). Default 0.
    pub max_frames: usize,
}

impl Default for SegExportOptions {
    fn default() -> Self {
        Self { every: 20, val_every: 5, max_frames: 0 }
    }
}

impl SegExportOptions {
    /// The paper's route: 20 frames in all, 16 for training and 4 for validation (the trainer
    /// then augments with flips, crops, shear, translation and rotation).
    pub fn paper_set(frames_available: usize) -> Self {
        Self { every: (frames_available / 20).max(1), val_every: 5, max_frames: 20 }
    }

    fn validate(&self) -> Result<()> {
        if self.every == 0 {
            return Err(ScenarioError::option("seg export `every`", "must be >= 1"));
        }
        if self.val_every < 2 {
            return Err(ScenarioError::option("seg export `val_every`", "must be >= 2"));
        }
        Ok(())
    }
}

/// What an export wrote.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExportSummary {
    /// The output folder.
    pub out_dir: PathBuf,
    /// Samples (frames or patches) in `train/`.
    pub train: usize,
    /// Samples in `val/`.
    pub val: usize,
    /// Distinct labels (SIM: clusters or granules) in `train/` and `val/`; 0 for SEG.
    pub labels: usize,
}

/// Reads a dataset's metadata line for `meta.json`.
fn source_of(paths: &[PathBuf]) -> Result<Vec<serde_json::Value>> {
    paths
        .iter()
        .map(|p| {
            let r = DatasetReader::open(p)?;
            Ok(serde_json::json!({
                "path": p.display().to_string(),
                "run": r.meta().run_name,
                "seed": r.meta().seed,
                "frames": r.frame_count(),
            }))
        })
        .collect()
}

/// Exports SEG training data: frames and their exact class masks (`images.npy` u8
/// `[N, H, W, 3]`, `masks.npy` u8 `[N, H, W]`, class ids as `FloorClass`) in `out_dir/train`
/// and `out_dir/val`, and `meta.json`. Every dataset needs class masks (`[dataset] labels =
/// true`). The folder is written under a temporary name and renamed into place.
pub fn export_seg(datasets: &[PathBuf], out_dir: &Path, options: &SegExportOptions) -> Result<ExportSummary> {
    options.validate()?;
    check_export_target(out_dir)?;
    if datasets.is_empty() {
        return Err(ScenarioError::option("--dataset", "seg export: no dataset given"));
    }
    let tmp = staging_dir(out_dir)?;
    let mut size: Option<(u32, u32)> = None;
    let mut writers: Option<[(NpyWriter<u8>, NpyWriter<u8>); 2]> = None;
    let mut taken = 0usize;
    'datasets: for path in datasets {
        let reader = DatasetReader::open(path)?;
        let cal = &reader.meta().calibration;
        let (w, h) = (cal.width_px, cal.height_px);
        match size {
            Some(s) if s != (w, h) => {
                return Err(
                    SynthError::dataset(path, "its image size differs from the first dataset's").into()
                );
            }
            _ => size = Some((w, h)),
        }
        let (w, h) = (w as usize, h as usize);
        if writers.is_none() {
            let mk = |split: &str| -> Result<(NpyWriter<u8>, NpyWriter<u8>)> {
                Ok((
                    NpyWriter::create(&tmp.path().join(split).join("images.npy"), &[h, w, 3])?,
                    NpyWriter::create(&tmp.path().join(split).join("masks.npy"), &[h, w])?,
                ))
            };
            writers = Some([mk("train")?, mk("val")?]);
        }
        let ws = writers
            .as_mut()
            .ok_or_else(|| ScenarioError::option("--dataset", "seg export: no dataset given"))?;
        for (i, frame) in reader.frames().enumerate() {
            let frame = frame?;
            if !i.is_multiple_of(options.every) {
                continue;
            }
            if options.max_frames > 0 && taken >= options.max_frames {
                break 'datasets;
            }
            let mask = frame.class_mask.ok_or_else(|| {
                SynthError::dataset(
                    path,
                    format!(
                        "frame {} has no class mask: SEG training needs labels (synthesize with `[dataset] labels = true`)",
                        frame.index
                    ),
                )
            })?;
            let rgb = decode_frame(path, frame.index, &frame.image)?;
            let split = usize::from((taken + 1).is_multiple_of(options.val_every));
            ws[split].0.push(&rgb)?;
            ws[split].1.push(&mask)?;
            taken += 1;
        }
    }
    let [(ti, tm), (vi, vm)] =
        writers.ok_or_else(|| ScenarioError::option("--dataset", "seg export: no dataset given"))?;
    let (train, val) = (ti.rows(), vi.rows());
    if train == 0 || val == 0 {
        return Err(ScenarioError::input(
            "seg export",
            format!("{train} training and {val} validation frames; take more frames (a smaller `every`)"),
        ));
    }
    for w in [ti, tm, vi, vm] {
        w.finish()?;
    }
    let meta = serde_json::json!({
        "kind": "seg",
        "classes": ["black", "red", "green", "blue", "white"],
        "options": options,
        "datasets": source_of(datasets)?,
        "train": train,
        "val": val,
    });
    write_json(&tmp.path().join("meta.json"), &meta)?;
    commit_dir(tmp, out_dir)?;
    Ok(ExportSummary { out_dir: out_dir.to_path_buf(), train, val, labels: 0 })
}

/// A fresh staging folder next to `out_dir`, this process's own
/// (`.NAME.<pid>.<random>.partial`, [`koala_synth::dataset::create_partial_tempdir`]),
/// removed when dropped: an export that fails or is interrupted by an error leaves nothing
/// behind, and two exports never share one. The single `.NAME.partial` of older versions and
/// the staging folders of killed exports are removed.
fn staging_dir(out_dir: &Path) -> Result<tempfile::TempDir> {
    if out_dir.file_name().is_none() {
        return Err(ScenarioError::Output {
            path: out_dir.to_path_buf(),
            reason: "has no folder name; an export writes a folder: choose another --out".into(),
        });
    }
    if let Some(parent) = out_dir.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| SynthError::io(parent, e))?;
    }
    Ok(koala_synth::dataset::create_partial_tempdir(out_dir)?)
}

/// The kinds an export writes into its `meta.json`.
const EXPORT_KINDS: [&str; 2] = ["seg", "sim"];

/// An export may replace `out_dir` only if it does not exist, is an empty folder, or is an
/// earlier export (a folder whose `meta.json` has `"kind": "seg"` or `"sim"`): never a folder
/// or file koala did not write.
fn check_export_target(out_dir: &Path) -> Result<()> {
    let refuse = |reason: String| Err(ScenarioError::Output { path: out_dir.to_path_buf(), reason });
    let meta = match std::fs::symlink_metadata(out_dir) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(SynthError::io(out_dir, e).into()),
        Ok(m) => m,
    };
    if !meta.is_dir() {
        return refuse("exists and is not a folder; an export writes a folder: choose another --out".into());
    }
    let mut entries = std::fs::read_dir(out_dir).map_err(|e| SynthError::io(out_dir, e))?;
    if entries.next().is_none() {
        return Ok(());
    }
    let kind = std::fs::read(out_dir.join("meta.json"))
        .ok()
        .and_then(|bytes| serde_json::from_slice::<serde_json::Value>(&bytes).ok())
        .and_then(|v| v.get("kind").and_then(|k| k.as_str()).map(str::to_owned));
    match kind {
        Some(k) if EXPORT_KINDS.contains(&k.as_str()) => Ok(()),
        _ => refuse(
            "exists, is not empty and is not a koala training export (no meta.json with \"kind\": \"seg\" or \"sim\"), \
             so the export will not replace it: choose another --out, or empty or remove it yourself"
                .into(),
        ),
    }
}

/// Replaces `out_dir` (checked again by [`check_export_target`]) by the finished staging
/// folder; on an error the staging folder is removed.
fn commit_dir(tmp: tempfile::TempDir, out_dir: &Path) -> Result<()> {
    check_export_target(out_dir)?;
    if out_dir.exists() {
        std::fs::remove_dir_all(out_dir).map_err(|e| SynthError::io(out_dir, e))?;
    }
    std::fs::rename(tmp.path(), out_dir).map_err(|e| SynthError::io(out_dir, e))?;
    koala_synth::dataset::sync_parent_dir(out_dir);
    // Renamed away: nothing is left to remove.
    let _ = tmp.keep();
    Ok(())
}

fn write_json(path: &Path, value: &serde_json::Value) -> Result<()> {
    let text = serde_json::to_string_pretty(value)
        .map_err(|e| ScenarioError::Write { path: path.to_owned(), reason: e.to_string() })?;
    crate::outputs::write_atomic(path, format!("{text}\n").as_bytes())
}

/// The descriptor whose clusters label SIM training patches.
#[derive(Clone, Debug, PartialEq)]
pub enum SimSource {
    /// SIFT descriptors of the SEG keypoints (the data of SIM-1).
    Sift,
    /// A SIM model's descriptors of the SEG keypoints (SIM-1 makes SIM-2's data, SIM-2 SIM-3's).
    Model(PathBuf),
}

/// How SIM training patches are labelled.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SimLabels {
    /// The paper's: the map's clustering of the source descriptors (within 0.5 cm, cosine
    /// distance < 0.1, ≥ 4 members, no two from one frame).
    Clusters,
    /// The simulator's granule id under each keypoint (needs id masks): every observation of
    /// a granule from ≥ 4 frames is one label. It measures what clustering noise costs.
    Oracle,
}

/// Options of [`export_sim`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimExportOptions {
    /// Labels. Default clusters.
    pub labels: SimLabels,
    /// Patch input of the model to train. Default mask.
    pub input: PatchInput,
    /// Patch rotation of the model to train. Default ellipse.
    pub rotation: PatchRotation,
    /// P, patch side in samples. Default 64.
    pub patch_size: usize,
    /// Patches sampled uniformly per label (the paper: 4). Labels with fewer are dropped.
    pub per_label: usize,
    /// Fraction of the labels held out for validation, in (0, 1). Default 0.1.
    pub val_fraction: f64,
    /// Seed of the sampling and the split.
    pub seed: u64,
    /// Clustering (the map's, the paper's values by default).
    pub cluster: ClusterConfig,
    /// Outlier removal on the recorded poses (the map's).
    pub outliers: OutlierConfig,
    /// Use every n-th frame of each dataset. Default 1.
    pub frame_step: usize,
    /// The ONNX backend.
    pub runtime: RuntimeOptions,
}

impl Default for SimExportOptions {
    fn default() -> Self {
        Self {
            labels: SimLabels::Clusters,
            input: PatchInput::Mask,
            rotation: PatchRotation::Ellipse,
            patch_size: koala_localize::seg::DEFAULT_PATCH_SIZE,
            per_label: 4,
            val_fraction: 0.1,
            seed: 0,
            cluster: ClusterConfig::default(),
            outliers: OutlierConfig::default(),
            frame_step: 1,
            runtime: RuntimeOptions::default(),
        }
    }
}

impl SimExportOptions {
    fn validate(&self) -> Result<()> {
        let bad = |field: &str, why: String| Err(ScenarioError::option(format!("sim export `{field}`"), why));
        if self.per_label < 2 {
            return bad("per_label", format!("must be >= 2, got {}", self.per_label));
        }
        if !(self.val_fraction > 0.0 && self.val_fraction < 1.0) {
            return bad("val_fraction", format!("must be in (0, 1), got {}", self.val_fraction));
        }
        if self.frame_step == 0 {
            return bad("frame_step", "must be >= 1".into());
        }
        // The SIM net pools twice by 2x2.
        if self.patch_size == 0
            || !self.patch_size.is_multiple_of(4)
            || self.patch_size > koala_localize::seg::MAX_PATCH_SIZE
        {
            return bad(
                "patch_size",
                format!(
                    "must be a positive multiple of 4 up to {}, got {}",
                    koala_localize::seg::MAX_PATCH_SIZE,
                    self.patch_size
                ),
            );
        }
        self.cluster
            .validate()
            .map_err(|e| ScenarioError::Localize { context: "sim export".into(), source: e })
    }

    fn patch_spec(&self) -> PatchSpec {
        PatchSpec {
            size: self.patch_size,
            radius_px: koala_localize::seg::PAPER_PATCH_RADIUS_PX,
            input: match self.input {
                PatchInput::Mask => koala_localize::seg::PatchInput::Mask,
                PatchInput::Rgb => koala_localize::seg::PatchInput::Rgb,
            },
            rotate: self.rotation == PatchRotation::Ellipse,
        }
    }
}

/// The source descriptor of the export.
enum Describe {
    Sift(Sift),
    Sim(SimDescriber),
}

/// Everything kept of one keypoint until labels are chosen.
struct Observed {
    position_in_world_m: [f64; 2],
    frame: u32,
    granule: u64,
    /// The floor of the observation's dataset ([`labels::Floors`]).
    floor: u32,
}

/// One frame's keypoints: observations, unit descriptors and training patches.
struct FrameOut {
    observed: Vec<Observed>,
    descriptors: Vec<f32>,
    patches: Vec<u8>,
}

fn loc(context: &str) -> impl Fn(koala_localize::LocalizeError) -> ScenarioError + '_ {
    move |e| ScenarioError::Localize { context: context.to_owned(), source: e }
}

/// Exports SIM training data: patches of SEG keypoints of mapping datasets (which need
/// recorded poses; oracle labels also need id masks), labelled by clusters of the `source`
/// descriptor or by granule id, `per_label` patches sampled per label. Writes
/// `train/patches.npy` u8 `[N, C, P, P]` and `train/labels.npy` i64 `[N]` (and `val/`), and
/// `meta.json` (input, rotation, patch size and radius, source, label counts). Runs in the
/// current rayon pool; the bytes do not depend on its size.
pub fn export_sim(
    datasets: &[PathBuf],
    out_dir: &Path,
    seg_model: &Path,
    source: &SimSource,
    options: &SimExportOptions,
) -> Result<ExportSummary> {
    options.validate()?;
    check_export_target(out_dir)?;
    if datasets.is_empty() {
        return Err(ScenarioError::option("--dataset", "sim export: no dataset given"));
    }
    let spec = options.patch_spec();
    spec.validate().map_err(loc("sim export"))?;
    let first = DatasetReader::open(&datasets[0])?;
    let cal: PixelCalibration = pixel_calibration(&first.meta().calibration);
    drop(first);
    let seg_net =
        OnnxModel::load(seg_model, &ModelRequest::new(ModelKind::Seg, Some("seg")), &options.runtime)
            .map_err(loc("sim export: seg model"))?;
    let seg =
        SegDetector::new(Arc::new(seg_net), cal.clone(), SegConfig::default()).map_err(loc("sim export"))?;
    let (describe, source_name, dim) = match source {
        SimSource::Sift => (Describe::Sift(Sift::default()), "sift".to_owned(), 128),
        SimSource::Model(path) => {
            let net = OnnxModel::load(path, &ModelRequest::new(ModelKind::Sim, None), &options.runtime)
                .map_err(loc("sim export: source model"))?;
            let name = net.info().name.clone();
            let d = SimDescriber::new(Arc::new(net), cal.clone()).map_err(loc("sim export: source model"))?;
            (Describe::Sim(d), name, koala_localize::SIM_DIM)
        }
    };
    let per_patch = spec.channels() * spec.size * spec.size;

    let mut observed: Vec<Observed> = Vec::new();
    let mut descriptors: Vec<f32> = Vec::new();
    let mut patches: Vec<u8> = Vec::new();
    let mut frame_count = 0u32;
    let mut floors = labels::Floors::default();
    for path in datasets {
        let reader = DatasetReader::open(path)?;
        let floor = floors.index(reader.meta());
        if pixel_calibration(&reader.meta().calibration) != cal {
            return Err(SynthError::dataset(path, "its calibration differs from the first dataset's").into());
        }
        let (poses, keep) =
            recorded_poses(&reader, path, &options.outliers, "SIM data", "sim export: outliers")?;
        let mut batch = Vec::new();
        let mut kept_seen = 0usize;
        for (i, frame) in reader.frames().enumerate() {
            let frame = frame?;
            if !keep.get(i).copied().unwrap_or(false) {
                continue;
            }
            kept_seen += 1;
            if !(kept_seen - 1).is_multiple_of(options.frame_step) {
                continue;
            }
            if options.labels == SimLabels::Oracle && frame.id_mask.is_none() {
                return Err(SynthError::dataset(
                    path,
                    format!(
                        "frame {} has no granule-id mask: oracle labels need `[dataset] labels = true`",
                        frame.index
                    ),
                )
                .into());
            }
            batch.push((frame_count, poses[i], frame));
            frame_count += 1;
            if batch.len() == 64 {
                for out in process(path, &batch, &cal, &seg, &describe, &spec, dim)? {
                    observed.extend(out.observed.into_iter().map(|o| Observed { floor, ..o }));
                    descriptors.extend(out.descriptors);
                    patches.extend(out.patches);
                }
                batch.clear();
            }
        }
        for out in process(path, &batch, &cal, &seg, &describe, &spec, dim)? {
            observed.extend(out.observed.into_iter().map(|o| Observed { floor, ..o }));
            descriptors.extend(out.descriptors);
            patches.extend(out.patches);
        }
    }

    // Labels: groups of keypoint indices, one floor at a time.
    let groups = labels::label_groups(&observed, &descriptors, dim, options)?;
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
    let mut usable: Vec<Vec<u32>> = groups.into_iter().filter(|g| g.len() >= options.per_label).collect();
    for g in usable.iter_mut() {
        g.shuffle(&mut rng);
        g.truncate(options.per_label);
        g.sort_unstable();
    }
    let mut order: Vec<usize> = (0..usable.len()).collect();
    order.shuffle(&mut rng);
    let n_val = ((usable.len() as f64 * options.val_fraction).round() as usize)
        .clamp(1, usable.len().saturating_sub(1).max(1));
    if usable.len() < 2 {
        return Err(ScenarioError::input(
            "sim export",
            format!(
                "{} labels with >= {} members: too few to train on (use more frames)",
                usable.len(),
                options.per_label
            ),
        ));
    }
    let mut is_val = vec![false; usable.len()];
    for &i in &order[..n_val] {
        is_val[i] = true;
    }
    let tmp = staging_dir(out_dir)?;
    let shape = [spec.channels(), spec.size, spec.size];
    let mut pw = [
        NpyWriter::<u8>::create(&tmp.path().join("train/patches.npy"), &shape)?,
        NpyWriter::<u8>::create(&tmp.path().join("val/patches.npy"), &shape)?,
    ];
    let mut labels: [Vec<i64>; 2] = [Vec::new(), Vec::new()];
    for (label, g) in usable.iter().enumerate() {
        let split = usize::from(is_val[label]);
        for &i in g {
            let i = i as usize;
            pw[split].push(&patches[i * per_patch..(i + 1) * per_patch])?;
            labels[split].push(label as i64);
        }
    }
    let [pt, pv] = pw;
    let (train, val) = (pt.rows(), pv.rows());
    pt.finish()?;
    pv.finish()?;
    crate::npy::write(&tmp.path().join("train/labels.npy"), &[labels[0].len()], &labels[0])?;
    crate::npy::write(&tmp.path().join("val/labels.npy"), &[labels[1].len()], &labels[1])?;
    let meta = serde_json::json!({
        "kind": "sim",
        "input": options.input.as_str(),
        "rotation": options.rotation.as_str(),
        "patch_size": spec.size,
        "patch_radius_px": spec.radius_px,
        "source": source_name,
        "labels": match options.labels { SimLabels::Clusters => "clusters", SimLabels::Oracle => "oracle" },
        "options": options,
        "datasets": source_of(datasets)?,
        "frames": frame_count,
        "keypoints": observed.len(),
        "floors": floors.count(),
        "label_count": usable.len(),
        "train": train,
        "val": val,
    });
    write_json(&tmp.path().join("meta.json"), &meta)?;
    commit_dir(tmp, out_dir)?;
    Ok(ExportSummary { out_dir: out_dir.to_path_buf(), train, val, labels: usable.len() })
}

/// Decodes, segments and describes a batch of frames in parallel.
fn process(
    path: &Path,
    batch: &[(u32, Pose2, koala_synth::dataset::FrameRecord)],
    cal: &PixelCalibration,
    seg: &SegDetector,
    describe: &Describe,
    spec: &PatchSpec,
    dim: usize,
) -> Result<Vec<FrameOut>> {
    batch
        .par_iter()
        .map(|(frame_id, pose, record)| {
            let rgb = decode_frame(path, record.index, &record.image)?;
            let view = RgbImageView::new(cal.width_px, cal.height_px, &rgb).ok_or_else(|| {
                ScenarioError::input("sim export", "a frame's size differs from the calibration")
            })?;
            let (map, found) = seg.detect_with_map(view).map_err(loc("sim export: seg"))?;
            let (kps, mut desc) = match describe {
                Describe::Sift(sift) => {
                    let (k, d) = sift.describe(view, &found.keypoints);
                    (k, d.data)
                }
                Describe::Sim(sim) => {
                    let d = sim.describe(view, &map, &found.keypoints).map_err(loc("sim export: sim"))?;
                    (found.keypoints.clone(), d.data)
                }
            };
            desc.chunks_exact_mut(dim).for_each(normalize);
            let patch_source = match spec.input {
                koala_localize::seg::PatchInput::Mask => PatchSource::Mask(&map),
                koala_localize::seg::PatchInput::Rgb => PatchSource::Rgb(view),
            };
            let patches =
                cut_patches_u8(patch_source, cal, &kps, spec).map_err(loc("sim export: patches"))?;
            let observed = kps
                .iter()
                .map(|k| {
                    let c = cal.pixel_to_camera([f64::from(k.x_px), f64::from(k.y_px)]);
                    let p = pose * nalgebra::Point2::new(c[0], c[1]);
                    let granule = record.id_mask.as_ref().map_or(0, |ids| {
                        let (x, y) = (k.x_px.round() as usize, k.y_px.round() as usize);
                        ids.get(y * cal.width_px as usize + x).copied().unwrap_or(0)
                    });
                    Observed { position_in_world_m: [p.x, p.y], frame: *frame_id, granule, floor: 0 }
                })
                .collect();
            Ok(FrameOut { observed, descriptors: desc, patches: patches.data })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exports_replace_only_empty_folders_and_earlier_exports() {
        // `koala train export … --out ~/data` used to remove whatever `~/data` held.
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("new");
        check_export_target(&missing).unwrap();
        let empty = dir.path().join("empty");
        std::fs::create_dir(&empty).unwrap();
        check_export_target(&empty).unwrap();
        let earlier = dir.path().join("earlier");
        std::fs::create_dir(&earlier).unwrap();
        std::fs::write(earlier.join("meta.json"), br#"{"kind": "sim", "train": 3}"#).unwrap();
        check_export_target(&earlier).unwrap();
        let precious = dir.path().join("precious");
        std::fs::create_dir(&precious).unwrap();
        std::fs::write(precious.join("thesis.tex"), b"years of work").unwrap();
        let err = check_export_target(&precious).unwrap_err().to_string();
        assert!(err.contains("precious") && err.contains("not a koala training export"), "{err}");
        std::fs::write(precious.join("meta.json"), br#"{"kind": "photos"}"#).unwrap();
        assert!(check_export_target(&precious).is_err());
        let file = dir.path().join("file.npy");
        std::fs::write(&file, b"x").unwrap();
        assert!(check_export_target(&file).unwrap_err().to_string().contains("not a folder"));
        // The staging and commit path refuses it too, and the folder is untouched.
        let tmp = staging_dir(&precious).unwrap();
        let staged = tmp.path().to_path_buf();
        assert!(staged.is_dir());
        assert!(commit_dir(tmp, &precious).is_err());
        assert_eq!(std::fs::read(precious.join("thesis.tex")).unwrap(), b"years of work");
        // The refused export left no staging folder behind.
        assert!(!staged.exists());
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn a_killed_exports_staging_folder_is_removed_by_the_next_export() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("sim-export");
        // A process id above the kernel's pid_max (never running), one that always runs (init),
        // and the legacy single name.
        let dead = dir.path().join(".sim-export.4194305.AbCdEf.partial");
        let running = dir.path().join(".sim-export.1.AbCdEf.partial");
        let legacy = dir.path().join(".sim-export.partial");
        for d in [&dead, &running, &legacy] {
            std::fs::create_dir(d).unwrap();
            std::fs::write(d.join("patches.npy"), b"half an export").unwrap();
        }
        let tmp = staging_dir(&out).unwrap();
        assert!(!dead.exists() && !legacy.exists() && running.is_dir() && tmp.path().is_dir());
        let name = tmp.path().file_name().unwrap().to_string_lossy().into_owned();
        assert!(
            name.starts_with(&format!(".sim-export.{}.", std::process::id())) && name.ends_with(".partial"),
            "{name}"
        );
    }
}
