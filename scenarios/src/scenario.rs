//! The scenario format: everything a synthetic dataset is made from, in one TOML file.

use std::path::{Path, PathBuf};

use koala_localize::EstimateConfig;
use koala_localize::seg::PAPER_BORDER_MARGIN_PX;
use koala_synth::camera::CameraConfig;
use koala_synth::dataset::{DatasetFormat, ImageFormat, RunKind};
use koala_synth::mocap::MocapConfig;
use koala_synth::rng::{derive_seed, stream_id};
use koala_synth::trajectory::{EvalSpec, MappingSpec, default_lane_spacing_m};
use koala_synth::{FloorRecipe, SynthError, WearRecipe};
use serde::{Deserialize, Serialize};

use crate::error::{Result, ScenarioError};

/// Largest seed a scenario may use (TOML integers are signed 64-bit).
pub const MAX_SEED: u64 = i64::MAX as u64;

/// A scenario: floor, camera, motion capture, runs and seeds. Every table has defaults, so a
/// scenario file only needs `name`, `seed` and its runs; `koala scenario show` prints the
/// fully resolved form.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name of the scenario, used in reports.
    pub name: String,
    /// One line on what the scenario is for. Default empty.
    #[serde(default)]
    pub description: String,
    /// Master seed. Every random stream (floor, wear, trajectories, mocap, camera noise) is a
    /// named sub-stream of it, so adding a run never changes the others. At most 2⁶³ − 1.
    pub seed: u64,
    /// The floor recipe (see `koala_synth::FloorRecipe` for every field and default).
    #[serde(default)]
    pub floor: FloorRecipe,
    /// The wear layer, applied to runs with `wear = true` (the floor "weeks later").
    #[serde(default)]
    pub wear: WearRecipe,
    /// The camera (see `koala_synth::CameraConfig`).
    #[serde(default)]
    pub camera: CameraConfig,
    /// Motion capture (see `koala_synth::mocap::MocapConfig`).
    #[serde(default)]
    pub mocap: MocapConfig,
    /// How datasets are written.
    #[serde(default)]
    pub dataset: DatasetOptions,
    /// Mapping run groups: each covers a rectangle with a zigzag, split into cells.
    #[serde(default)]
    pub mapping: Vec<MappingGroup>,
    /// Evaluation runs.
    #[serde(default)]
    pub evaluation: Vec<EvaluationRun>,
    /// Position estimation for `koala run` (see `koala_localize::EstimateConfig`; the paper's
    /// k = 20, mode filter and RANSAC by default).
    #[serde(default)]
    pub estimate: EstimateConfig,
}

/// Image encoding of dataset frames.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ImageKind {
    /// Lossless PNG.
    Png,
    /// Baseline JPEG at `dataset.jpeg_quality`.
    Jpeg,
    /// Uncompressed rgb8 (`foxglove.RawImage` in MCAP).
    Raw,
}

/// How datasets are written.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DatasetOptions {
    /// Container: `"mcap"` (default), `"ros2"` (a ROS 2 bag) or `"folder"`. `koala synth --format` overrides it.
    pub format: DatasetFormat,
    /// Frame encoding: `"png"` (default), `"jpeg"` or `"raw"`.
    pub image: ImageKind,
    /// JPEG quality, 1–100. Default 92. Used only with `image = "jpeg"`.
    pub jpeg_quality: u8,
    /// Also write exact class and granule-id masks per frame. Default false.
    pub labels: bool,
}

impl Default for DatasetOptions {
    fn default() -> Self {
        Self { format: DatasetFormat::Mcap, image: ImageKind::Png, jpeg_quality: 92, labels: false }
    }
}

impl DatasetOptions {
    /// The frame encoding.
    pub fn image_format(&self) -> ImageFormat {
        match self.image {
            ImageKind::Png => ImageFormat::Png,
            ImageKind::Jpeg => ImageFormat::Jpeg { quality: self.jpeg_quality },
            ImageKind::Raw => ImageFormat::Raw,
        }
    }
}

/// A group of mapping runs: a boustrophedon zigzag over `path.min_m`–`path.max_m`, split into
/// square cells of `cell_m` (the paper maps 144 m² as 36 cells of 2×2 m), one run per cell.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MappingGroup {
    /// Run name; with several cells the runs are `NAME-00`, `NAME-01`, … (row-major from the
    /// lower-left cell).
    pub name: String,
    /// Cell edge, metres. Default 0: one run over the whole rectangle.
    #[serde(default)]
    pub cell_m: f64,
    /// Keep every n-th camera frame (frame indices and timestamps stay those of the 60 Hz
    /// stream). Default 1.
    #[serde(default = "one")]
    pub frame_stride: u32,
    /// Draw the floor with the scenario's wear layer. Default false.
    #[serde(default)]
    pub wear: bool,
    /// Derive `path.lane_spacing_m` from the camera footprint and the 64 px detector border.
    /// Default true.
    #[serde(default = "yes")]
    pub auto_lane_spacing: bool,
    /// The zigzag (see `koala_synth::trajectory::MappingSpec`).
    #[serde(default)]
    pub path: MappingSpec,
}

/// One evaluation run: a smooth random path inside an area.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvaluationRun {
    /// Run name.
    pub name: String,
    /// Area group for the report, e.g. `"4m2"`. Default empty.
    #[serde(default)]
    pub group: String,
    /// Keep every n-th camera frame. Default 1.
    #[serde(default = "one")]
    pub frame_stride: u32,
    /// Draw the floor with the scenario's wear layer ("weeks later"). Default false.
    #[serde(default)]
    pub wear: bool,
    /// The path (see `koala_synth::trajectory::EvalSpec`).
    #[serde(default)]
    pub path: EvalSpec,
}

fn one() -> u32 {
    1
}

fn yes() -> bool {
    true
}

/// The path of one run.
#[derive(Clone, Debug, PartialEq)]
pub enum RunPath {
    /// A mapping zigzag.
    Mapping(MappingSpec),
    /// An evaluation path.
    Evaluation(EvalSpec),
}

/// One run, expanded from the scenario: what `koala synth` writes as one dataset.
#[derive(Clone, Debug, PartialEq)]
pub struct RunPlan {
    /// Unique run name.
    pub name: String,
    /// Mapping or evaluation.
    pub kind: RunKind,
    /// Area group (evaluation runs), or the mapping group's name.
    pub group: String,
    /// The run's seed: `derive_seed(scenario.seed, "run", [stream_id(name)])`.
    pub seed: u64,
    /// Keep every n-th frame.
    pub frame_stride: u32,
    /// Draw the floor with the wear layer.
    pub wear: bool,
    /// The path.
    pub path: RunPath,
}

impl Scenario {
    /// Parses, resolves and validates a scenario. `origin` names the file in errors.
    pub fn from_toml_str(text: &str, origin: &Path) -> Result<Self> {
        let mut scenario: Scenario = toml::from_str(text)
            .map_err(|e| ScenarioError::Parse { path: origin.to_path_buf(), message: e.to_string() })?;
        scenario.resolve();
        scenario.validate(origin)?;
        Ok(scenario)
    }

    /// The fully resolved TOML: every default filled in.
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string(self).map_err(|e| ScenarioError::Parse {
            path: PathBuf::from(format!("scenario `{}`", self.name)),
            message: format!("cannot serialise: {e}"),
        })
    }

    /// Fills in derived values (the automatic lane spacing).
    /// Values out of range here are refused by [`Scenario::validate`] afterwards.
    fn resolve(&mut self) {
        let geometry = &self.camera.geometry;
        let across_m = geometry.footprint_height_m;
        // The default lane spacing puts every floor point inside the SEG detector's border-free
        // region in at least one lane.
        let border_m = PAPER_BORDER_MARGIN_PX * geometry.m_per_px_y();
        for group in &mut self.mapping {
            if group.auto_lane_spacing {
                group.path.lane_spacing_m = default_lane_spacing_m(across_m, border_m);
            }
        }
    }

    /// Checks every value; errors name the file and the dotted field.
    pub fn validate(&self, origin: &Path) -> Result<()> {
        let invalid = |field: String, reason: String| ScenarioError::Invalid {
            path: origin.to_path_buf(),
            field,
            reason,
        };
        if self.name.trim().is_empty() {
            return Err(invalid("name".into(), "must not be empty".into()));
        }
        if self.seed > MAX_SEED {
            return Err(invalid("seed".into(), format!("{} exceeds {MAX_SEED}", self.seed)));
        }
        self.floor.validate().map_err(|e| at(origin, e))?;
        self.wear.validate().map_err(|e| at(origin, e))?;
        self.camera.validate().map_err(|e| at(origin, e))?;
        self.mocap.validate().map_err(|e| at_prefixed(origin, "mocap", e))?;
        self.estimate.validate().map_err(|e| match e {
            koala_localize::LocalizeError::InvalidParameter { field, reason } => ScenarioError::Invalid {
                path: origin.to_path_buf(),
                field: if field.starts_with("estimate") { field } else { format!("estimate.{field}") },
                reason,
            },
            other => ScenarioError::Localize { context: origin.display().to_string(), source: other },
        })?;
        if self.dataset.image == ImageKind::Jpeg && !(1..=100).contains(&self.dataset.jpeg_quality) {
            return Err(invalid("dataset.jpeg_quality".into(), "must be within 1..=100".into()));
        }
        if self.mapping.is_empty() && self.evaluation.is_empty() {
            return Err(invalid("mapping".into(), "the scenario has no runs".into()));
        }
        for (i, group) in self.mapping.iter().enumerate() {
            let prefix = format!("mapping[{i}]");
            check_name(&group.name).map_err(|r| invalid(format!("{prefix}.name"), r))?;
            if group.frame_stride == 0 {
                return Err(invalid(format!("{prefix}.frame_stride"), "must be >= 1".into()));
            }
            if !(group.cell_m.is_finite() && group.cell_m >= 0.0) {
                return Err(invalid(format!("{prefix}.cell_m"), format!("{} must be >= 0", group.cell_m)));
            }
            group.path.validate_at(&format!("{prefix}.path")).map_err(|e| at(origin, e))?;
            // Each run must fit: the whole path, or each of its cells.
            let path = format!("{prefix}.path");
            if group.cell_m > 0.0 {
                let cells = group
                    .path
                    .cells(group.path.min_m, group.path.max_m, group.cell_m)
                    .map_err(|e| at(origin, e))?;
                for cell in cells {
                    cell.check_size_at(&path).map_err(|e| at(origin, e))?;
                }
            } else {
                group.path.check_size_at(&path).map_err(|e| at(origin, e))?;
            }
        }
        for (i, run) in self.evaluation.iter().enumerate() {
            let prefix = format!("evaluation[{i}]");
            check_name(&run.name).map_err(|r| invalid(format!("{prefix}.name"), r))?;
            if run.frame_stride == 0 {
                return Err(invalid(format!("{prefix}.frame_stride"), "must be >= 1".into()));
            }
            run.path.validate_at(&format!("{prefix}.path")).map_err(|e| at(origin, e))?;
        }
        let runs = self.runs().map_err(|e| at(origin, e))?;
        let mut names: Vec<&str> = runs.iter().map(|r| r.name.as_str()).collect();
        names.sort_unstable();
        if let Some(w) = names.windows(2).find(|w| w[0] == w[1]) {
            return Err(invalid("evaluation".into(), format!("two runs are named `{}`", w[0])));
        }
        Ok(())
    }

    /// Every run, mapping runs first, in a stable order.
    pub fn runs(&self) -> Result<Vec<RunPlan>, SynthError> {
        let mut out = Vec::new();
        for group in &self.mapping {
            let cells = if group.cell_m > 0.0 {
                group.path.cells(group.path.min_m, group.path.max_m, group.cell_m)?
            } else {
                vec![group.path]
            };
            let single = cells.len() == 1;
            let digits = (cells.len().max(2) - 1).to_string().len();
            for (k, cell) in cells.into_iter().enumerate() {
                let name = if single { group.name.clone() } else { format!("{}-{k:0digits$}", group.name) };
                out.push(RunPlan {
                    seed: self.run_seed(&name),
                    name,
                    kind: RunKind::Mapping,
                    group: group.name.clone(),
                    frame_stride: group.frame_stride,
                    wear: group.wear,
                    path: RunPath::Mapping(cell),
                });
            }
        }
        for run in &self.evaluation {
            out.push(RunPlan {
                seed: self.run_seed(&run.name),
                name: run.name.clone(),
                kind: RunKind::Evaluation,
                group: run.group.clone(),
                frame_stride: run.frame_stride,
                wear: run.wear,
                path: RunPath::Evaluation(run.path),
            });
        }
        Ok(out)
    }

    /// Seed of the floor.
    pub fn floor_seed(&self) -> u64 {
        derive_seed(self.seed, "floor", &[])
    }

    /// Seed of the wear layer.
    pub fn wear_seed(&self) -> u64 {
        derive_seed(self.seed, "wear", &[])
    }

    /// Seed of a run, from its name alone.
    pub fn run_seed(&self, run_name: &str) -> u64 {
        derive_seed(self.seed, "run", &[stream_id(run_name)])
    }
}

fn check_name(name: &str) -> std::result::Result<(), String> {
    if name.is_empty() {
        return Err("must not be empty".into());
    }
    if !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.')
        || name.starts_with('.')
    {
        return Err(format!(
            "`{name}` may only hold letters, digits, '-', '_' and '.' (it becomes a file name)"
        ));
    }
    Ok(())
}

/// Attaches the file to a simulator validation error.
fn at(origin: &Path, e: SynthError) -> ScenarioError {
    match e {
        SynthError::InvalidParameter { field, reason } => {
            ScenarioError::Invalid { path: origin.to_path_buf(), field, reason }
        }
        other => ScenarioError::Synth(other),
    }
}

/// Like [`at`], prefixing fields that the simulator names bare.
fn at_prefixed(origin: &Path, prefix: &str, e: SynthError) -> ScenarioError {
    match e {
        SynthError::InvalidParameter { field, reason } if !field.starts_with(prefix) => {
            ScenarioError::Invalid { path: origin.to_path_buf(), field: format!("{prefix}.{field}"), reason }
        }
        other => at(origin, other),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny() -> Scenario {
        let text = include_str!("../../tests/data/tiny.toml");
        Scenario::from_toml_str(text, Path::new("tiny.toml")).unwrap()
    }

    #[test]
    fn adding_a_run_changes_no_other_seed() {
        let a = tiny();
        let mut b = a.clone();
        let mut extra = b.evaluation[0].clone();
        extra.name = "eval-extra".into();
        b.evaluation.insert(0, extra);
        let seeds = |s: &Scenario| -> Vec<(String, u64)> {
            s.runs().unwrap().into_iter().map(|r| (r.name, r.seed)).collect()
        };
        let (sa, sb) = (seeds(&a), seeds(&b));
        for (name, seed) in &sa {
            assert!(sb.contains(&(name.clone(), *seed)), "{name} changed seed");
        }
        assert_eq!(sb.len(), sa.len() + 1);
        assert_ne!(a.floor_seed(), a.wear_seed());
    }

    #[test]
    fn cells_split_the_mapped_rectangle_into_named_runs() {
        let s = tiny();
        let names: Vec<String> = s.runs().unwrap().into_iter().map(|r| r.name).collect();
        assert_eq!(names, ["map-0", "map-1", "eval"]);
    }

    #[test]
    fn auto_lane_spacing_follows_the_camera_footprint() {
        let mut s = tiny();
        let paper = s.mapping[0].path.lane_spacing_m;
        s.camera.geometry.footprint_height_m *= 2.0;
        let text = s.to_toml().unwrap();
        let wider = Scenario::from_toml_str(&text, Path::new("x.toml")).unwrap();
        assert!((wider.mapping[0].path.lane_spacing_m / paper - 2.0).abs() < 1e-9);
    }

    #[test]
    fn synth_default_lane_spacing_uses_the_seg_detector_border() {
        // synth cannot depend on the localizer, so it mirrors the border; this ties the two.
        use koala_synth::trajectory::{
            PAPER_DETECTOR_BORDER_PX, PAPER_FOOTPRINT_ACROSS_M, PAPER_IMAGE_HEIGHT_PX,
        };
        assert_eq!(f64::from(PAPER_DETECTOR_BORDER_PX), PAPER_BORDER_MARGIN_PX);
        let border_m = PAPER_BORDER_MARGIN_PX * PAPER_FOOTPRINT_ACROSS_M / f64::from(PAPER_IMAGE_HEIGHT_PX);
        let paper = default_lane_spacing_m(PAPER_FOOTPRINT_ACROSS_M, border_m);
        assert_eq!(MappingSpec::default().lane_spacing_m, paper);
        // A scenario with the paper's camera resolves to the same spacing.
        assert_eq!(tiny().mapping[0].path.lane_spacing_m, paper);
    }

    #[test]
    fn a_mapping_run_too_large_for_memory_is_refused_before_any_allocation() {
        // 1000 × 1000 m in one run would ask for hundreds of GB of path (issue 14, item 5).
        let mut s = tiny();
        s.mapping[0].cell_m = 0.0;
        s.mapping[0].path.min_m = [0.0, 0.0];
        s.mapping[0].path.max_m = [1000.0, 1000.0];
        let err = s.validate(Path::new("big.toml")).unwrap_err().to_string();
        assert!(
            err.contains("big.toml") && err.contains("mapping[0].path.max_m") && err.contains("cell_m"),
            "{err}"
        );
        // The same area in 2 m cells is fine (each cell is a run of its own).
        s.mapping[0].cell_m = 2.0;
        s.validate(Path::new("big.toml")).unwrap();
    }

    #[test]
    fn duplicate_run_names_are_refused() {
        let mut s = tiny();
        s.evaluation.push(s.evaluation[0].clone());
        let err = s.validate(Path::new("dup.toml")).unwrap_err().to_string();
        assert!(err.contains("dup.toml") && err.contains("`eval`"), "{err}");
    }
}
