//! SEG and SIM: the paper's learned detector and descriptor, each an ONNX network
//! ([`crate::model`]) joined to its pure-Rust pre- and post-processing ([`crate::seg`]).
//!
//! - [`SegDetector`]: frame → `[1, 3, H, W]` RGB / 255 → SEG logits → [`ClassMap`] (argmax) →
//!   [`detect_blobs`] (the paper's three rules, ellipse orientation).
//! - [`SimDescriber`]: keypoints → patches as the model's metadata asks ([`PatchSpec`] from
//!   `koala.input`, `koala.rotation`, `koala.patch_size`, `koala.patch_radius_px`) → SIM →
//!   L2-normalised 30-d descriptors.

use std::path::Path;
use std::sync::Arc;

use crate::calibration::PixelCalibration;
use crate::error::{LocalizeError, Result};
use crate::model::{ModelKind, ModelRequest, OnnxModel, PatchInput, PatchRotation, RuntimeOptions};
use crate::seg::{
    self, ClassMap, PatchSource, PatchSpec, SegConfig, SegDetections, cut_patches, detect_blobs,
};
use crate::types::{DescriptorKind, DescriptorSet, Keypoint, RgbImageView};

/// The SIM descriptor dimension the built-in methods store (`koala.dim`).
pub const SIM_DIM: usize = 30;

/// The SEG detector: a segmentation network and the paper's blob rules.
#[derive(Clone, Debug)]
pub struct SegDetector {
    model: Arc<OnnxModel>,
    calibration: PixelCalibration,
    config: SegConfig,
}

impl SegDetector {
    /// A detector from a loaded SEG model. Errors: the model is not a SEG model
    /// (`model.kind`), its input size differs from the calibration's image size, or `config` is
    /// invalid.
    pub fn new(model: Arc<OnnxModel>, calibration: PixelCalibration, config: SegConfig) -> Result<Self> {
        if model.info().kind != ModelKind::Seg {
            return Err(LocalizeError::invalid(
                "model.kind",
                format!(
                    "{} is a {} model, SEG needs a seg model",
                    model.info().path.display(),
                    model.info().kind.as_str()
                ),
            ));
        }
        if let Some((h, w)) = model.seg_input_size()
            && (h, w) != (calibration.height_px as usize, calibration.width_px as usize)
        {
            return Err(LocalizeError::invalid(
                "model.input",
                format!(
                    "{} takes {w}x{h} frames, the calibration's are {}x{}",
                    model.info().path.display(),
                    calibration.width_px,
                    calibration.height_px
                ),
            ));
        }
        config.validate()?;
        Ok(Self { model, calibration, config })
    }

    /// Loads `path` (which must be a SEG model named `seg`, or `name`) and makes a detector.
    pub fn load(
        path: &Path,
        name: Option<&str>,
        calibration: PixelCalibration,
        runtime: &RuntimeOptions,
    ) -> Result<Self> {
        let model = OnnxModel::load(path, &ModelRequest::new(ModelKind::Seg, name), runtime)?;
        Self::new(Arc::new(model), calibration, SegConfig::default())
    }

    /// The model.
    pub fn model(&self) -> &Arc<OnnxModel> {
        &self.model
    }

    /// The per-pixel classes of a frame.
    pub fn segment(&self, image: RgbImageView<'_>) -> Result<ClassMap> {
        let (w, h) = (image.width as usize, image.height as usize);
        if image.data.len() != 3 * w * h {
            return Err(LocalizeError::shape("image.data.len", 3 * w * h, image.data.len()));
        }
        let plane = w * h;
        let mut chw = vec![0f32; 3 * plane];
        for (i, px) in image.data.chunks_exact(3).enumerate() {
            chw[i] = f32::from(px[0]) / 255.0;
            chw[plane + i] = f32::from(px[1]) / 255.0;
            chw[2 * plane + i] = f32::from(px[2]) / 255.0;
        }
        let logits = self.model.segment_logits(&chw, h, w)?;
        ClassMap::from_logits(&logits, image.width, image.height)
    }

    /// Segments a frame and finds its blob keypoints.
    pub fn detect_with_map(&self, image: RgbImageView<'_>) -> Result<(ClassMap, SegDetections)> {
        let map = self.segment(image)?;
        let found = self.detect_in(&map)?;
        Ok((map, found))
    }

    /// The blob keypoints of a frame already segmented (by this detector's model).
    pub fn detect_in(&self, map: &ClassMap) -> Result<SegDetections> {
        detect_blobs(map, &self.calibration, &self.config)
    }

    /// The blob rules.
    pub fn config(&self) -> &SegConfig {
        &self.config
    }
}

/// The SIM descriptor: patches cut as the model asks, encoded by the network.
#[derive(Clone, Debug)]
pub struct SimDescriber {
    model: Arc<OnnxModel>,
    calibration: PixelCalibration,
    spec: PatchSpec,
}

impl SimDescriber {
    /// A describer from a loaded SIM model; the patch geometry comes from its metadata.
    /// Errors: not a SIM model, or a descriptor dimension other than [`SIM_DIM`].
    pub fn new(model: Arc<OnnxModel>, calibration: PixelCalibration) -> Result<Self> {
        let info = model.info();
        let file = info.path.display().to_string();
        if info.kind != ModelKind::Sim {
            return Err(LocalizeError::invalid(
                "model.kind",
                format!("{file} is a {} model, SIM needs a sim model", info.kind.as_str()),
            ));
        }
        if info.dim != Some(SIM_DIM) {
            return Err(LocalizeError::invalid(
                "model.dim",
                format!("{file} gives {:?}-d descriptors, koala's SIM maps store {SIM_DIM}-d ones", info.dim),
            ));
        }
        let spec = PatchSpec {
            size: info
                .patch_size
                .ok_or_else(|| LocalizeError::invalid("model.patch_size", format!("{file}: missing")))?,
            radius_px: info.patch_radius_px.unwrap_or(seg::PAPER_PATCH_RADIUS_PX),
            input: match info.input {
                Some(PatchInput::Rgb) => seg::PatchInput::Rgb,
                _ => seg::PatchInput::Mask,
            },
            rotate: info.rotation != Some(PatchRotation::Learned),
        };
        spec.validate()?;
        Ok(Self { model, calibration, spec })
    }

    /// Loads `path`, which must be a SIM model named `name`.
    pub fn load(
        path: &Path,
        name: &str,
        calibration: PixelCalibration,
        runtime: &RuntimeOptions,
    ) -> Result<Self> {
        let model = OnnxModel::load(path, &ModelRequest::new(ModelKind::Sim, Some(name)), runtime)?;
        Self::new(Arc::new(model), calibration)
    }

    /// The model.
    pub fn model(&self) -> &Arc<OnnxModel> {
        &self.model
    }

    /// How this model's patches are cut.
    pub fn spec(&self) -> &PatchSpec {
        &self.spec
    }

    /// Describes `keypoints` (SEG's, or any with an `angle_deg`) of a frame whose segmentation
    /// is `map`: one 30-d L2-normalised descriptor per keypoint, in order.
    pub fn describe(
        &self,
        image: RgbImageView<'_>,
        map: &ClassMap,
        keypoints: &[Keypoint],
    ) -> Result<DescriptorSet> {
        if keypoints.is_empty() {
            return Ok(DescriptorSet { kind: DescriptorKind::Sim, data: Vec::new() });
        }
        let source = match self.spec.input {
            seg::PatchInput::Mask => PatchSource::Mask(map),
            seg::PatchInput::Rgb => PatchSource::Rgb(image),
        };
        let patches = cut_patches(source, &self.calibration, keypoints, &self.spec)?;
        let data = self.model.describe_patches(&patches.data, patches.len)?;
        if data.len() != keypoints.len() * SIM_DIM {
            return Err(LocalizeError::shape("sim.descriptor.len", keypoints.len() * SIM_DIM, data.len()));
        }
        Ok(DescriptorSet { kind: DescriptorKind::Sim, data })
    }
}
