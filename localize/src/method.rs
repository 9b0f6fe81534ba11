//! Detector/descriptor combinations, by the names the paper and the CLI use.
//!
//! - `sift-sift`: [`Sift::detect_and_describe`] (one pyramid for both, as OpenCV's
//!   `detectAndCompute`), the paper's settings (70 features, contrast 0.03).
//! - `censure-sift`: [`Censure::paper`] keypoints described by [`Sift`]'s [`Describer`] (as
//!   OpenCV's `StarDetector.detect` then `SIFT.compute`). CenSure gives no orientation
//!   (angle −1), and OpenCV's `compute` does not assign one, so these descriptors are *not*
//!   rotation invariant: frames must be seen at about the mapping yaw.
//! - `seg-sim-1`, `seg-sim-2`, `seg-sim-3`: the paper's SEG keypoints (blob centres of the
//!   segmentation network's mask) with the SIM descriptor of the iteration named.
//! - `seg-sim-3-learned-rotation`, `seg-sim-3-rgb`: two of the three ablations: SIM-3 trained
//!   on unrotated patches with random rotations, and on RGB instead of mask patches.
//! - `seg-sim-3-rgb-learned-rotation`: the third, both at once, the paper's "RGB" ablation row (its RGB
//!   model also learns rotation).
//! - `sift-sim-3`: SIFT keypoints (and their orientation) with SIM-3 descriptors of the SEG mask.
//! - `seg-sift`: SEG keypoints (oriented by their blob ellipse) with SIFT descriptors.
//!
//! The learned methods load their ONNX models from a folder ([`ExtractorOptions::models_dir`]):
//! `seg.onnx` and `<sim name>.onnx` (see docs/onnx-models.md and models/MODELS.md).

use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;
use std::sync::Arc;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use crate::calibration::PixelCalibration;
use crate::censure::Censure;
use crate::error::{LocalizeError, Result};
use crate::learned::{SegDetector, SimDescriber};
use crate::model::RuntimeOptions;
use crate::seg::{ClassMap, SegConfig, SegDetections};
use crate::sift::{Sift, SiftConfig};
use crate::types::{Describer, DescriptorKind, DescriptorSet, Detector, Keypoint, RgbImageView};

/// The environment variable naming the default models folder (read by the CLI).
pub const MODELS_DIR_ENV: &str = "KOALA_MODELS";

/// A detector/descriptor combination.
///
/// It has one name table, [`Method::name`] (`seg-sim-3`): the CLI, reports and files (map
/// headers, through serde) all use it. Map headers written before this table was the only one
/// spelled SIM numbers without their hyphen (`seg-sim3`, serde's kebab case); those still read.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Method {
    /// SIFT keypoints with SIFT descriptors (OpenCV settings of the paper).
    SiftSift,
    /// CenSure (StarDetector) keypoints with SIFT descriptors.
    CensureSift,
    /// SEG keypoints with SIM-1 descriptors.
    SegSim1,
    /// SEG keypoints with SIM-2 descriptors.
    SegSim2,
    /// SEG keypoints with SIM-3 descriptors: the paper's best method.
    SegSim3,
    /// Ablation: SEG keypoints, SIM-3 trained for rotation invariance on unrotated patches.
    SegSim3LearnedRotation,
    /// Ablation: SEG keypoints, SIM-3 on RGB patches instead of mask patches.
    SegSim3Rgb,
    /// Ablation: SEG keypoints, SIM-3 on unrotated RGB patches (the paper's RGB row).
    SegSim3RgbLearnedRotation,
    /// SIFT keypoints with SIM-3 descriptors.
    SiftSim3,
    /// SEG keypoints with SIFT descriptors.
    SegSift,
}

impl Method {
    /// Every method: the paper's table order, then the ablations.
    pub const ALL: &'static [Method] = &[
        Method::SiftSift,
        Method::CensureSift,
        Method::SiftSim3,
        Method::SegSift,
        Method::SegSim1,
        Method::SegSim2,
        Method::SegSim3,
        Method::SegSim3LearnedRotation,
        Method::SegSim3Rgb,
        Method::SegSim3RgbLearnedRotation,
    ];

    /// The CLI name, e.g. `sift-sift`.
    pub fn name(&self) -> &'static str {
        match self {
            Method::SiftSift => "sift-sift",
            Method::CensureSift => "censure-sift",
            Method::SegSim1 => "seg-sim-1",
            Method::SegSim2 => "seg-sim-2",
            Method::SegSim3 => "seg-sim-3",
            Method::SegSim3LearnedRotation => "seg-sim-3-learned-rotation",
            Method::SegSim3Rgb => "seg-sim-3-rgb",
            Method::SegSim3RgbLearnedRotation => "seg-sim-3-rgb-learned-rotation",
            Method::SiftSim3 => "sift-sim-3",
            Method::SegSift => "seg-sift",
        }
    }

    /// The descriptor kind the method's map stores.
    pub fn descriptor_kind(&self) -> DescriptorKind {
        match self.sim_model() {
            Some(_) => DescriptorKind::Sim,
            None => DescriptorKind::Sift,
        }
    }

    /// Whether the method runs the SEG network (for keypoints or for SIM's mask patches).
    pub fn uses_seg(&self) -> bool {
        !matches!(self, Method::SiftSift | Method::CensureSift)
    }

    /// The `koala.name` of the SIM model the method describes with, if any.
    pub fn sim_model(&self) -> Option<&'static str> {
        match self {
            Method::SegSim1 => Some("sim-1"),
            Method::SegSim2 => Some("sim-2"),
            Method::SegSim3 | Method::SiftSim3 => Some("sim-3"),
            Method::SegSim3LearnedRotation => Some("sim-3-learned-rotation"),
            Method::SegSim3Rgb => Some("sim-3-rgb"),
            Method::SegSim3RgbLearnedRotation => Some("sim-3-rgb-learned-rotation"),
            Method::SiftSift | Method::CensureSift | Method::SegSift => None,
        }
    }

    /// The model files the method needs in a models folder.
    pub fn model_files(&self) -> Vec<String> {
        let mut files = Vec::new();
        if self.uses_seg() {
            files.push("seg.onnx".to_owned());
        }
        if let Some(sim) = self.sim_model() {
            files.push(format!("{sim}.onnx"));
        }
        files
    }

    /// The feature extractor of this method with the default options
    /// ([`ExtractorOptions::default`]) for frames of `calibration`.
    pub fn extractor(&self, calibration: &PixelCalibration) -> Result<Extractor> {
        self.extractor_with(calibration, &ExtractorOptions::default())
    }

    /// The feature extractor of this method, loading its models (if any) as `options` say.
    /// Errors: a missing or unfit model file ([`LocalizeError::ModelFile`],
    /// [`LocalizeError::ModelMismatch`]: each names the file and what was expected), or an
    /// ONNX backend that cannot be used.
    pub fn extractor_with(
        &self,
        calibration: &PixelCalibration,
        options: &ExtractorOptions,
    ) -> Result<Extractor> {
        let seg = || -> Result<SegDetector> {
            let path = options.models_dir.join("seg.onnx");
            let model = crate::model::OnnxModel::load(
                &path,
                &crate::model::ModelRequest::new(crate::model::ModelKind::Seg, Some("seg")),
                &options.runtime,
            )?;
            SegDetector::new(Arc::new(model), calibration.clone(), options.seg.clone())
        };
        let sim = |name: &str| -> Result<SimDescriber> {
            SimDescriber::load(
                &options.models_dir.join(format!("{name}.onnx")),
                name,
                calibration.clone(),
                &options.runtime,
            )
        };
        let inner = match self {
            Method::SiftSift => Inner::SiftSift(Sift::default()),
            Method::CensureSift => Inner::CensureSift { censure: Censure::paper(), sift: Sift::default() },
            Method::SegSift => Inner::SegSift { seg: seg()?, sift: Sift::default() },
            Method::SiftSim3 => Inner::SiftSim { sift: Sift::default(), seg: seg()?, sim: sim("sim-3")? },
            m => {
                let name = m.sim_model().ok_or_else(|| LocalizeError::invalid("method", "no SIM model"))?;
                Inner::SegSim { seg: seg()?, sim: sim(name)? }
            }
        };
        Ok(Extractor { method: *self, inner: Arc::new(inner) })
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl Serialize for Method {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> std::result::Result<S::Ok, S::Error> {
        serializer.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for Method {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> std::result::Result<Self, D::Error> {
        let name = String::deserialize(deserializer)?;
        // Older map headers: the same names with `sim-N` spelled `simN`.
        Method::ALL
            .iter()
            .copied()
            .find(|m| m.name() == name || m.name().replace("sim-", "sim") == name)
            .ok_or_else(|| serde::de::Error::custom(format!("unknown method `{name}`")))
    }
}

impl FromStr for Method {
    type Err = LocalizeError;

    fn from_str(s: &str) -> Result<Self> {
        Method::ALL.iter().copied().find(|m| m.name() == s).ok_or_else(|| {
            let names: Vec<&str> = Method::ALL.iter().map(Method::name).collect();
            LocalizeError::invalid("method", format!("unknown method `{s}` (known: {})", names.join(", ")))
        })
    }
}

/// Where the learned methods find their models and how they run them.
#[derive(Clone, Debug, PartialEq)]
pub struct ExtractorOptions {
    /// Folder with `seg.onnx` and the `sim-*.onnx` models. Default `models` (relative to the
    /// working directory; the CLI's `--models`, `$KOALA_MODELS` and its own fallbacks choose
    /// another).
    pub models_dir: PathBuf,
    /// ONNX backend and threads.
    pub runtime: RuntimeOptions,
    /// SEG's keypoint rules (the paper's by default).
    pub seg: SegConfig,
}

impl Default for ExtractorOptions {
    /// `models`, the `auto` backend, the paper's SEG rules. Libraries never read the
    /// environment: the CLI turns `KOALA_MODELS` and `KOALA_ONNX_BACKEND` into these options.
    fn default() -> Self {
        Self {
            models_dir: PathBuf::from("models"),
            runtime: RuntimeOptions::default(),
            seg: SegConfig::default(),
        }
    }
}

/// A model an extractor runs: its `koala.name` and the SHA-256 of its file. A map records the
/// models it was built with, so that a map is never queried with other weights.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ModelStamp {
    /// `koala.name`.
    pub name: String,
    /// SHA-256 of the file, lowercase hex.
    pub sha256: String,
}

/// What one frame gave: keypoints with their descriptors and, for methods that run SEG, the
/// segmentation (the training-data export cuts its patches from it).
#[derive(Clone, Debug)]
pub struct Extraction {
    /// The described keypoints, in the detector's order.
    pub keypoints: Vec<Keypoint>,
    /// Their descriptors.
    pub descriptors: DescriptorSet,
    /// The SEG class map, for methods that run SEG.
    pub class_map: Option<ClassMap>,
}

/// Detects and describes keypoints of one frame. `Send + Sync` and cheap to clone: one
/// extractor (and one copy of its models) serves every thread.
#[derive(Clone, Debug)]
pub struct Extractor {
    method: Method,
    inner: Arc<Inner>,
}

#[derive(Debug)]
enum Inner {
    SiftSift(Sift),
    CensureSift { censure: Censure, sift: Sift },
    SegSift { seg: SegDetector, sift: Sift },
    SiftSim { sift: Sift, seg: SegDetector, sim: SimDescriber },
    SegSim { seg: SegDetector, sim: SimDescriber },
}

impl Extractor {
    /// The method this extractor implements.
    pub fn method(&self) -> Method {
        self.method
    }

    /// The models it runs, SEG first.
    pub fn models(&self) -> Vec<ModelStamp> {
        let stamp = |m: &crate::model::OnnxModel| ModelStamp {
            name: m.info().name.clone(),
            sha256: m.info().sha256.clone(),
        };
        match self.inner.as_ref() {
            Inner::SiftSift(_) | Inner::CensureSift { .. } => Vec::new(),
            Inner::SegSift { seg, .. } => vec![stamp(seg.model())],
            Inner::SiftSim { seg, sim, .. } | Inner::SegSim { seg, sim } => {
                vec![stamp(seg.model()), stamp(sim.model())]
            }
        }
    }

    /// The backend each of its models runs on, in [`Extractor::models`]' order. Backends agree
    /// only to the last bits, so results that must be reproduced (a resumed run's) record them.
    pub fn backends(&self) -> Vec<crate::model::Backend> {
        match self.inner.as_ref() {
            Inner::SiftSift(_) | Inner::CensureSift { .. } => Vec::new(),
            Inner::SegSift { seg, .. } => vec![seg.model().backend()],
            Inner::SiftSim { seg, sim, .. } | Inner::SegSim { seg, sim } => {
                vec![seg.model().backend(), sim.model().backend()]
            }
        }
    }

    /// Keypoints of `image` with their descriptors (the describer may drop some keypoints), in
    /// the detector's order; raw (not normalised) SIFT descriptors as OpenCV gives them, SIM's
    /// L2-normalised. An image whose data does not hold `3 × width × height` bytes gives no
    /// keypoints. Errors: a model failed to run (the error names the file and the backend).
    pub fn extract(&self, image: RgbImageView<'_>) -> Result<(Vec<Keypoint>, DescriptorSet)> {
        let e = self.extract_full(image)?;
        Ok((e.keypoints, e.descriptors))
    }

    /// [`Extractor::extract`], also returning the SEG class map.
    pub fn extract_full(&self, image: RgbImageView<'_>) -> Result<Extraction> {
        let mut work = SharedWork::default();
        let (keypoints, descriptors) = self.run(image, &mut work)?;
        let class_map = work.seg.pop().map(|s| s.map);
        Ok(Extraction { keypoints, descriptors, class_map })
    }

    /// Runs several extractors on one frame, sharing the work they have in common: a SEG
    /// network is run once per model file (by SHA-256), its blobs are found once per
    /// blob-rule setting, and SIFT keypoints are detected once per SIFT setting (sift-sift's
    /// detection serves sift-sim-3 when sift-sift comes first). Each result, in the order of `extractors`, equals that extractor's
    /// own [`Extractor::extract`] bit for bit; its `elapsed` is the time of its own steps, so
    /// shared work is charged to the first extractor that needs it.
    pub fn extract_many(extractors: &[Extractor], image: RgbImageView<'_>) -> Result<Vec<Features>> {
        let mut work = SharedWork::default();
        extractors
            .iter()
            .map(|e| {
                let t0 = Instant::now();
                let (keypoints, descriptors) = e.run(image, &mut work)?;
                Ok(Features { keypoints, descriptors, elapsed: t0.elapsed() })
            })
            .collect()
    }

    fn run(&self, image: RgbImageView<'_>, work: &mut SharedWork) -> Result<(Vec<Keypoint>, DescriptorSet)> {
        let kind = self.method.descriptor_kind();
        let empty = || (Vec::new(), DescriptorSet { kind, data: Vec::new() });
        let expected =
            (image.width as usize).checked_mul(image.height as usize).and_then(|n| n.checked_mul(3));
        if expected != Some(image.data.len()) || image.width == 0 || image.height == 0 {
            return Ok(empty());
        }
        Ok(match self.inner.as_ref() {
            Inner::SiftSift(sift) => {
                let (all, described) = sift.detect_and_describe_all(image);
                work.sift_detected(sift, || all);
                described
            }
            Inner::CensureSift { censure, sift } => {
                let kps = censure.detect(image);
                if kps.is_empty() {
                    return Ok(empty());
                }
                sift.describe(image, &kps)
            }
            Inner::SegSift { seg, sift } => {
                let (_, found) = work.detections(seg, image)?;
                if found.keypoints.is_empty() {
                    return Ok(empty());
                }
                let kps = found.keypoints.clone();
                sift.describe(image, &kps)
            }
            Inner::SiftSim { sift, seg, sim } => {
                let kps = work.sift_detected(sift, || sift.detect(image)).to_vec();
                let map = work.class_map(seg, image)?;
                let d = sim.describe(image, map, &kps)?;
                (kps, d)
            }
            Inner::SegSim { seg, sim } => {
                let (map, found) = work.detections(seg, image)?;
                let d = sim.describe(image, map, &found.keypoints)?;
                (found.keypoints.clone(), d)
            }
        })
    }
}

/// One extractor's output on a frame from [`Extractor::extract_many`].
#[derive(Clone, Debug)]
pub struct Features {
    /// The described keypoints, in the detector's order.
    pub keypoints: Vec<Keypoint>,
    /// Their descriptors.
    pub descriptors: DescriptorSet,
    /// Time this extractor's own steps took (shared work is charged to its first user).
    pub elapsed: Duration,
}

/// SEG outputs and SIFT detections of one frame, kept while several extractors run on it.
#[derive(Default)]
struct SharedWork {
    seg: Vec<SegWork>,
    /// SIFT keypoints detected per SIFT setting (sift-sift's, reused by sift-sim-3).
    sift: Vec<(SiftConfig, Vec<Keypoint>)>,
}

struct SegWork {
    sha256: String,
    map: ClassMap,
    /// Blobs found per blob-rule setting.
    found: Vec<(SegConfig, SegDetections)>,
}

impl SharedWork {
    /// The index of `seg`'s class map of `image`, segmenting on first use.
    fn segmented(&mut self, seg: &SegDetector, image: RgbImageView<'_>) -> Result<usize> {
        let sha = &seg.model().info().sha256;
        if let Some(i) = self.seg.iter().position(|w| &w.sha256 == sha) {
            return Ok(i);
        }
        let map = seg.segment(image)?;
        self.seg.push(SegWork { sha256: sha.clone(), map, found: Vec::new() });
        Ok(self.seg.len() - 1)
    }

    /// `sift`'s detections of the frame: those stored for its setting, else `detect()`'s,
    /// stored.
    fn sift_detected(&mut self, sift: &Sift, detect: impl FnOnce() -> Vec<Keypoint>) -> &[Keypoint] {
        let i = match self.sift.iter().position(|(c, _)| c == sift.config()) {
            Some(i) => i,
            None => {
                self.sift.push((sift.config().clone(), detect()));
                self.sift.len() - 1
            }
        };
        &self.sift[i].1
    }

    fn class_map(&mut self, seg: &SegDetector, image: RgbImageView<'_>) -> Result<&ClassMap> {
        let i = self.segmented(seg, image)?;
        Ok(&self.seg[i].map)
    }

    fn detections(
        &mut self,
        seg: &SegDetector,
        image: RgbImageView<'_>,
    ) -> Result<(&ClassMap, &SegDetections)> {
        let i = self.segmented(seg, image)?;
        let w = &mut self.seg[i];
        let j = match w.found.iter().position(|(c, _)| c == seg.config()) {
            Some(j) => j,
            None => {
                let found = seg.detect_in(&w.map)?;
                w.found.push((seg.config().clone(), found));
                w.found.len() - 1
            }
        };
        Ok((&w.map, &w.found[j].1))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame_a() -> (u32, u32, Vec<u8>) {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/frame-a.png");
        let img = image::open(path).unwrap().to_rgb8();
        (img.width(), img.height(), img.into_raw())
    }

    #[test]
    fn both_methods_extract_described_keypoints_from_a_frame() {
        let (w, h, rgb) = frame_a();
        let view = RgbImageView::new(w, h, &rgb).unwrap();
        for m in [Method::SiftSift, Method::CensureSift].iter() {
            let (kps, desc) = m.extractor(&PixelCalibration::paper()).unwrap().extract(view).unwrap();
            assert!(kps.len() >= 10, "{m}: {} keypoints", kps.len());
            assert_eq!(desc.len(), kps.len(), "{m}");
            assert_eq!(desc.kind, DescriptorKind::Sift);
            assert!(desc.data.iter().any(|v| *v > 0.0), "{m}: all-zero descriptors");
        }
        // sift-sift keeps the paper's cap of 70 (ties at the boundary aside).
        let (kps, _) = Method::SiftSift.extractor(&PixelCalibration::paper()).unwrap().extract(view).unwrap();
        assert!(kps.len() <= 75, "{} keypoints", kps.len());
        // censure-sift keypoints carry CenSure's positions, not SIFT's.
        let (ck, _) =
            Method::CensureSift.extractor(&PixelCalibration::paper()).unwrap().extract(view).unwrap();
        assert_ne!(ck, kps);
    }

    #[test]
    fn a_shared_pass_gives_each_method_what_it_gives_alone() {
        let (w, h, rgb) = frame_a();
        let view = RgbImageView::new(w, h, &rgb).unwrap();
        let options = ExtractorOptions {
            models_dir: std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models"),
            runtime: RuntimeOptions::default(),
            seg: SegConfig::default(),
        };
        let cal = PixelCalibration::paper();
        // Every method whose models are shipped; SEG runs once for all of them. sift-sift
        // comes twice: repeated extractors are fine.
        let mut extractors: Vec<Extractor> =
            Method::ALL.iter().filter_map(|m| m.extractor_with(&cal, &options).ok()).collect();
        assert!(extractors.iter().filter(|e| e.method().uses_seg()).count() >= 3);
        extractors.push(extractors[0].clone());
        let shared = Extractor::extract_many(&extractors, view).unwrap();
        assert_eq!(shared.len(), extractors.len());
        for (e, got) in extractors.iter().zip(&shared) {
            let (kps, desc) = e.extract(view).unwrap();
            assert!(!kps.is_empty(), "{}", e.method());
            assert_eq!(got.keypoints, kps, "{}", e.method());
            assert_eq!(got.descriptors, desc, "{}", e.method());
        }
        // A SEG keypoint set differs from a SIFT one, so the sharing kept them apart.
        let seg = extractors.iter().position(|e| e.method() == Method::SegSift).unwrap();
        assert_ne!(shared[seg].keypoints, shared[0].keypoints);
    }

    #[test]
    fn a_malformed_view_gives_nothing_and_names_round_trip() {
        let data = [0u8; 10];
        let bad = RgbImageView { width: 632, height: 480, data: &data };
        let models = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models");
        let options = ExtractorOptions {
            models_dir: models.clone(),
            runtime: RuntimeOptions::default(),
            seg: SegConfig::default(),
        };
        for m in Method::ALL {
            assert_eq!(m.name().parse::<Method>().unwrap(), *m);
            let shipped = m.model_files().iter().all(|f| models.join(f).is_file());
            match m.extractor_with(&PixelCalibration::paper(), &options) {
                Ok(e) => {
                    let (kps, desc) = e.extract(bad).unwrap();
                    assert!(kps.is_empty() && desc.is_empty(), "{m}");
                    assert_eq!(desc.kind, m.descriptor_kind(), "{m}");
                }
                // Only a method whose models are not shipped may fail, naming the file.
                Err(err) => {
                    assert!(!shipped, "{m}: {err}");
                    let missing = m.model_files().into_iter().find(|f| !models.join(f).is_file()).unwrap();
                    assert!(err.to_string().contains(&missing), "{m}: {err}");
                }
            }
        }
        assert!("orb-orb".parse::<Method>().is_err());
    }

    #[test]
    fn files_spell_methods_by_their_one_name_and_old_spellings_still_read() {
        for m in Method::ALL {
            let json = serde_json::to_string(m).unwrap();
            assert_eq!(json, format!("\"{}\"", m.name()));
            assert_eq!(serde_json::from_str::<Method>(&json).unwrap(), *m);
        }
        // What map headers held before: serde's kebab case of the variant names.
        let old = [
            ("seg-sim3", Method::SegSim3),
            ("seg-sim1", Method::SegSim1),
            ("sift-sim3", Method::SiftSim3),
            ("seg-sim3-rgb-learned-rotation", Method::SegSim3RgbLearnedRotation),
            ("sift-sift", Method::SiftSift),
        ];
        for (name, m) in old {
            assert_eq!(serde_json::from_str::<Method>(&format!("\"{name}\"")).unwrap(), m, "{name}");
        }
        assert!(serde_json::from_str::<Method>("\"orb-orb\"").is_err());
    }
}
