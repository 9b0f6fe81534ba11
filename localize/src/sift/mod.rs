//! SIFT keypoints and descriptors, faithful to OpenCV 4.x `cv::SIFT`.
//!
//! [`Sift`] implements both [`Detector`] and [`Describer`]; [`SiftConfig`] holds OpenCV's
//! parameters with the paper's settings as defaults (`nfeatures = 70`,
//! `contrastThreshold = 0.03`, everything else at OpenCV's defaults). The pipeline is
//! OpenCV's float one (OpenCV 4.x; OpenCV 5 moved to fixed point):
//!
//! 1. grey levels as `cv2.cvtColor(…, COLOR_RGB2GRAY)`;
//! 2. the image doubled with bilinear interpolation and blurred to σ = 1.6 (first octave −1);
//! 3. `nOctaveLayers + 3` Gaussian images per octave, each octave started from the
//!    nearest-neighbour half of the previous one's layer `nOctaveLayers`;
//! 4. DoG extrema over 26 neighbours above `⌊0.5·contrastThreshold/nOctaveLayers·255⌋`,
//!    five Newton refinement steps, the contrast test `|D̂|·nOctaveLayers ≥ contrastThreshold`
//!    and the edge test `tr²·r < (r+1)²·det`;
//! 5. a 36-bin smoothed orientation histogram; every peak ≥ 0.8 of the maximum gives a
//!    keypoint;
//! 6. duplicates removed and the `nfeatures` strongest kept (ties at the boundary kept, as
//!    `KeyPointsFilter::retainBest` does);
//! 7. 4×4×8 descriptors with trilinear interpolation, clamped at 0.2, scaled by 512 and
//!    rounded to whole numbers in 0..=255 (stored as `f32`, like OpenCV's `CV_32F` output).
//!
//! Gradient directions use OpenCV's polynomial `fastAtan2`, so histogram bins fall where
//! OpenCV's do. Remaining differences come from float summation order in the blurs (OpenCV may
//! use FMA or IPP there); see the cross-check test for how close the result is.
//!
//! Output order: keypoints by decreasing response (OpenCV leaves them in `nth_element` order,
//! which is unspecified). Single-threaded and deterministic.
//!
//! ```
//! use koala_localize::sift::{Sift, SiftConfig};
//! use koala_localize::{Detector, RgbImageView};
//!
//! // A dark square on a bright background has strong blob-like DoG extrema.
//! let (w, h) = (64u32, 64u32);
//! let mut rgb = vec![200u8; (3 * w * h) as usize];
//! for y in 24..40 {
//!     for x in 24..40 {
//!         let i = 3 * (y * w + x) as usize;
//!         rgb[i..i + 3].copy_from_slice(&[20, 20, 20]);
//!     }
//! }
//! let sift = Sift::new(SiftConfig::default()).unwrap();
//! let kps = sift.detect(RgbImageView::new(w, h, &rgb).unwrap());
//! assert!(!kps.is_empty());
//! ```

pub(crate) mod describe;
pub(crate) mod detect;
pub(crate) mod pyramid;
#[cfg(test)]
mod reference_tests;

use serde::{Deserialize, Serialize};

use crate::{Describer, DescriptorKind, DescriptorSet, Detector, Keypoint, RgbImageView};
use describe::DESCR_LEN;
use pyramid::{GaussianPyramid, Plane};

/// SIFT parameters, named after OpenCV's `SIFT_create` arguments. Defaults are the paper's
/// settings: OpenCV's defaults except `n_features = 70` and `contrast_threshold = 0.03`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SiftConfig {
    /// Keypoints kept, strongest response first; 0 keeps all (OpenCV `nfeatures`). Keypoints
    /// tied with the weakest kept one are kept too, so a few more may come out. Default 70.
    pub n_features: usize,
    /// Layers per octave (OpenCV `nOctaveLayers`), 1..=32. Default 3.
    pub n_octave_layers: usize,
    /// Contrast threshold on the refined DoG value, on a 0–1 grey scale, divided by
    /// `n_octave_layers` (OpenCV `contrastThreshold`), ≥ 0. Default 0.03.
    pub contrast_threshold: f64,
    /// Edge threshold: the largest allowed ratio of principal curvatures (OpenCV
    /// `edgeThreshold`), > 0. Default 10.
    pub edge_threshold: f64,
    /// Blur of the octave-0 image, pixels of the input image (OpenCV `sigma`), in 0.5..=10.
    /// Default 1.6.
    pub sigma: f64,
}

impl Default for SiftConfig {
    fn default() -> Self {
        Self {
            n_features: 70,
            n_octave_layers: 3,
            contrast_threshold: 0.03,
            edge_threshold: 10.0,
            sigma: 1.6,
        }
    }
}

/// Largest accepted `n_octave_layers` (the layer is packed into 8 bits of `Keypoint::octave`).
const MAX_OCTAVE_LAYERS: usize = 32;
/// Accepted range of `sigma`, pixels.
const SIGMA_RANGE: (f64, f64) = (0.5, 10.0);

impl SiftConfig {
    /// Checks every field; the error names the dotted field path and the valid range.
    pub fn validate(&self) -> Result<(), String> {
        if !(1..=MAX_OCTAVE_LAYERS).contains(&self.n_octave_layers) {
            return Err(format!(
                "sift.n_octave_layers = {}: must be in 1..={MAX_OCTAVE_LAYERS}",
                self.n_octave_layers
            ));
        }
        if !(self.contrast_threshold.is_finite() && self.contrast_threshold >= 0.0) {
            return Err(format!(
                "sift.contrast_threshold = {}: must be finite and >= 0",
                self.contrast_threshold
            ));
        }
        if !(self.edge_threshold.is_finite() && self.edge_threshold > 0.0) {
            return Err(format!("sift.edge_threshold = {}: must be finite and > 0", self.edge_threshold));
        }
        if !(SIGMA_RANGE.0..=SIGMA_RANGE.1).contains(&self.sigma) {
            return Err(format!(
                "sift.sigma = {}: must be in {}..={}",
                self.sigma, SIGMA_RANGE.0, SIGMA_RANGE.1
            ));
        }
        Ok(())
    }
}

/// The SIFT detector and descriptor (OpenCV 4.x `cv::SIFT`).
#[derive(Clone, Debug)]
pub struct Sift {
    config: SiftConfig,
}

impl Default for Sift {
    /// The paper's settings ([`SiftConfig::default`]).
    fn default() -> Self {
        Self { config: SiftConfig::default() }
    }
}

/// OpenCV's `fastAtan2` (degrees in [0, 360]): a 7th-order polynomial, about 0.01° off.
#[inline(always)]
pub(crate) fn fast_atan2_deg(y: f32, x: f32) -> f32 {
    const DEG: f32 = (180.0 / std::f64::consts::PI) as f32;
    const P1: f32 = (0.999_787_841_279_480_7_f64 as f32) * DEG;
    const P3: f32 = (-0.325_808_397_464_097_5_f64 as f32) * DEG;
    const P5: f32 = (0.155_578_651_846_328_1_f64 as f32) * DEG;
    const P7: f32 = (-0.044_326_555_547_921_28_f64 as f32) * DEG;
    const EPS: f32 = f64::EPSILON as f32;
    // Branch-free (selects only), so that a loop over it vectorises; each path does the same
    // operations as OpenCV's branches.
    let (ax, ay) = (x.abs(), y.abs());
    let flat = ax >= ay;
    let (num, den) = if flat { (ay, ax) } else { (ax, ay) };
    let c = num / (den + EPS);
    let c2 = c * c;
    let p = (((P7 * c2 + P5) * c2 + P3) * c2 + P1) * c;
    let a = if flat { p } else { 90.0 - p };
    let a = if x < 0.0 { 180.0 - a } else { a };
    if y < 0.0 { 360.0 - a } else { a }
}

/// OpenCV's `unpackOctave`: (octave, layer, scale from base-image to octave pixels).
fn unpack_octave(packed: i32) -> (i32, i32, f32) {
    let octave = packed & 255;
    let layer = (packed >> 8) & 255;
    let octave = if octave < 128 { octave } else { -128 | octave };
    // A power of two, exact (and no shift overflow for any packed value).
    (octave, layer, 2f32.powi(-octave))
}

/// OpenCV's `KeyPoint12_LessThan` order, used to find duplicates.
fn dedup_order(a: &Keypoint, b: &Keypoint) -> std::cmp::Ordering {
    a.x_px
        .total_cmp(&b.x_px)
        .then(a.y_px.total_cmp(&b.y_px))
        .then(b.size_px.total_cmp(&a.size_px))
        .then(a.angle_deg.total_cmp(&b.angle_deg))
        .then(b.response.total_cmp(&a.response))
        .then(b.octave.cmp(&a.octave))
}

/// `removeDuplicatedSorted` then `retainBest`, then sorted by decreasing response.
fn filter_keypoints(kps: &mut Vec<Keypoint>, n_features: usize) {
    kps.sort_by(dedup_order);
    kps.dedup_by(|b, a| {
        a.x_px == b.x_px && a.y_px == b.y_px && a.size_px == b.size_px && a.angle_deg == b.angle_deg
    });
    // Stable: equal responses stay in the dedup order, so the output is fully determined.
    kps.sort_by(|a, b| b.response.total_cmp(&a.response));
    if n_features > 0 && kps.len() > n_features {
        let boundary = kps[n_features - 1].response;
        let keep = n_features + kps[n_features..].iter().take_while(|k| k.response >= boundary).count();
        kps.truncate(keep);
    }
}

impl Sift {
    /// A SIFT with `config`, or the validation error (see [`SiftConfig::validate`]).
    pub fn new(config: SiftConfig) -> Result<Self, String> {
        config.validate()?;
        Ok(Self { config })
    }

    /// The configuration.
    pub fn config(&self) -> &SiftConfig {
        &self.config
    }

    fn build_pyramid(
        &self,
        gray: &Plane,
        double_size: bool,
        n_octaves: Option<usize>,
        last_layers: Option<usize>,
    ) -> GaussianPyramid {
        let c = &self.config;
        GaussianPyramid::build(gray, double_size, n_octaves, c.n_octave_layers, c.sigma, last_layers)
    }

    fn detect_in(&self, pyr: &GaussianPyramid) -> Vec<Keypoint> {
        let c = &self.config;
        let params = detect::DetectParams {
            n_layers: c.n_octave_layers,
            contrast_threshold: c.contrast_threshold as f32,
            edge_threshold: c.edge_threshold as f32,
            sigma: c.sigma as f32,
        };
        let mut kps = Vec::new();
        detect::find_keypoints_best(pyr, &params, &mut kps);
        filter_keypoints(&mut kps, c.n_features);
        // Back to input-image pixels and OpenCV's octave numbering.
        if pyr.first_octave < 0 {
            let scale = 1.0 / (1u32 << -pyr.first_octave) as f32;
            for k in &mut kps {
                k.octave = (k.octave & !255) | ((k.octave + pyr.first_octave) & 255);
                k.x_px *= scale;
                k.y_px *= scale;
                k.size_px *= scale;
            }
        }
        kps
    }

    /// Describes `kps` from `pyr`, dropping those whose octave or layer the pyramid lacks.
    fn describe_in(&self, pyr: &GaussianPyramid, kps: &[Keypoint]) -> (Vec<Keypoint>, DescriptorSet) {
        let mut kept = Vec::with_capacity(kps.len());
        let mut data = Vec::with_capacity(kps.len() * DESCR_LEN);
        let mut desc = [0f32; DESCR_LEN];
        for k in kps {
            let (octave, layer, scale) = unpack_octave(k.octave);
            let Ok(o) = usize::try_from(octave - pyr.first_octave) else { continue };
            let Some(img) = pyr.octaves.get(o).and_then(|l| l.get(layer as usize)) else { continue };
            if !(k.x_px.is_finite() && k.y_px.is_finite() && k.size_px.is_finite() && k.angle_deg.is_finite())
            {
                continue;
            }
            let mut angle = 360.0 - k.angle_deg;
            if (angle - 360.0).abs() < f32::EPSILON {
                angle = 0.0;
            }
            let size = k.size_px * scale;
            describe::descriptor_best(img, k.x_px * scale, k.y_px * scale, angle, size * 0.5, &mut desc);
            kept.push(*k);
            data.extend_from_slice(&desc);
        }
        (kept, DescriptorSet { kind: DescriptorKind::Sift, data })
    }

    /// Detects keypoints and describes them from the same pyramid, as OpenCV's
    /// `detectAndCompute` does.
    pub fn detect_and_describe(&self, image: RgbImageView<'_>) -> (Vec<Keypoint>, DescriptorSet) {
        self.detect_and_describe_all(image).1
    }

    /// [`Sift::detect_and_describe`], also returning every detected keypoint (what
    /// [`Detector::detect`] gives, before the describer drops any), from the one pyramid.
    pub fn detect_and_describe_all(
        &self,
        image: RgbImageView<'_>,
    ) -> (Vec<Keypoint>, (Vec<Keypoint>, DescriptorSet)) {
        let gray = pyramid::gray_from_rgb(image);
        let pyr = self.build_pyramid(&gray, true, None, None);
        let kps = self.detect_in(&pyr);
        let described = self.describe_in(&pyr, &kps);
        (kps, described)
    }
}

impl Detector for Sift {
    fn detect(&self, image: RgbImageView<'_>) -> Vec<Keypoint> {
        let gray = pyramid::gray_from_rgb(image);
        let pyr = self.build_pyramid(&gray, true, None, None);
        self.detect_in(&pyr)
    }
}

impl Describer for Sift {
    fn kind(&self) -> DescriptorKind {
        DescriptorKind::Sift
    }

    /// Describes keypoints as OpenCV's `compute` does: the pyramid starts at the lowest octave
    /// among the keypoints (doubled when one has octave −1, as SIFT's own do) and goes up to
    /// the highest; `octave` and `size_px` select the layer and scale. Keypoints from other
    /// detectors have octave 0, layer 0. Keypoints with an octave below −1, a layer above
    /// `n_octave_layers + 2`, an octave the image is too small for, or non-finite fields are
    /// dropped.
    fn describe(&self, image: RgbImageView<'_>, keypoints: &[Keypoint]) -> (Vec<Keypoint>, DescriptorSet) {
        let max_layer = self.config.n_octave_layers as i32 + 2;
        let usable: Vec<Keypoint> = keypoints
            .iter()
            .filter(|k| {
                let (o, l, _) = unpack_octave(k.octave);
                o >= -1 && l <= max_layer
            })
            .copied()
            .collect();
        if usable.is_empty() {
            return (Vec::new(), DescriptorSet { kind: DescriptorKind::Sift, data: Vec::new() });
        }
        let octaves = usable.iter().map(|k| unpack_octave(k.octave).0);
        let first = octaves.clone().min().unwrap_or(0).min(0);
        let last = octaves.max().unwrap_or(0);
        // The top octave only up to the highest layer a keypoint there reads (layer 0 for
        // keypoints of other detectors: the base image alone).
        let top_layer = usable
            .iter()
            .map(|k| unpack_octave(k.octave))
            .filter(|&(o, _, _)| o == last)
            .map(|(_, l, _)| l.max(0) as usize)
            .max()
            .unwrap_or(0);
        let gray = pyramid::gray_from_rgb(image);
        let n = (last - first + 1) as usize;
        let pyr = self.build_pyramid(&gray, first < 0, Some(n), Some(top_layer + 1));
        self.describe_in(&pyr, &usable)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const OPENCV_UPSCALE_SHIFT_PX: f32 = 0.25;

    fn blob_image(w: u32, h: u32, blobs: &[(f32, f32, f32)]) -> Vec<u8> {
        let mut rgb = vec![0u8; (3 * w * h) as usize];
        for y in 0..h {
            for x in 0..w {
                let mut v = 40.0f32;
                for &(bx, by, r) in blobs {
                    let d2 = (x as f32 - bx).powi(2) + (y as f32 - by).powi(2);
                    v += 180.0 * (-d2 / (2.0 * r * r)).exp();
                }
                let i = 3 * (y * w + x) as usize;
                let g = v.min(255.0) as u8;
                rgb[i..i + 3].copy_from_slice(&[g, g, g]);
            }
        }
        rgb
    }

    #[test]
    fn fast_atan2_is_within_a_hundredth_of_a_degree() {
        for k in 0..720 {
            let t = (k as f64 + 0.3) * std::f64::consts::PI / 360.0;
            let (y, x) = (t.sin() as f32 * 7.0, t.cos() as f32 * 7.0);
            let want = (t.to_degrees()).rem_euclid(360.0);
            let got = f64::from(fast_atan2_deg(y, x));
            assert!((got - want).abs() < 0.011, "{k}: {got} vs {want}");
        }
        assert_eq!(fast_atan2_deg(0.0, 1.0), 0.0);
        assert!((fast_atan2_deg(1.0, 0.0) - 90.0).abs() < 1e-4);
    }

    #[test]
    fn default_config_is_the_papers_and_round_trips_through_serde() {
        let c = SiftConfig::default();
        assert_eq!((c.n_features, c.n_octave_layers), (70, 3));
        assert_eq!((c.contrast_threshold, c.edge_threshold, c.sigma), (0.03, 10.0, 1.6));
        let json = serde_json::to_string(&c).unwrap();
        assert_eq!(serde_json::from_str::<SiftConfig>(&json).unwrap(), c);
        let partial: SiftConfig = serde_json::from_str(r#"{"n_features": 5}"#).unwrap();
        assert_eq!(partial, SiftConfig { n_features: 5, ..SiftConfig::default() });
        assert!(serde_json::from_str::<SiftConfig>(r#"{"nfeatures": 5}"#).is_err());
    }

    #[test]
    fn validate_names_the_field_and_the_range() {
        let bad = SiftConfig { n_octave_layers: 0, ..SiftConfig::default() };
        let e = Sift::new(bad).unwrap_err();
        assert!(e.contains("sift.n_octave_layers") && e.contains("1..=32"), "{e}");
        let e = SiftConfig { sigma: 0.1, ..SiftConfig::default() }.validate().unwrap_err();
        assert!(e.contains("sift.sigma"), "{e}");
        let e = SiftConfig { edge_threshold: 0.0, ..SiftConfig::default() }.validate().unwrap_err();
        assert!(e.contains("sift.edge_threshold"), "{e}");
        let e = SiftConfig { contrast_threshold: f64::NAN, ..SiftConfig::default() }.validate().unwrap_err();
        assert!(e.contains("sift.contrast_threshold"), "{e}");
        assert!(SiftConfig::default().validate().is_ok());
    }

    #[test]
    fn gaussian_blob_gives_a_keypoint_at_its_centre_with_its_scale() {
        // A Gaussian blob of σ_b has its DoG extremum at scale σ ≈ σ_b, i.e. size ≈ 2σ_b.
        let (w, h) = (96, 96);
        let sigma_blob = 4.0;
        let rgb = blob_image(w, h, &[(47.3, 50.6, sigma_blob)]);
        let sift = Sift::default();
        let kps = sift.detect(RgbImageView::new(w, h, &rgb).unwrap());
        let best = kps
            .iter()
            .min_by(|a, b| {
                let da = (a.x_px - 47.3).hypot(a.y_px - 50.6);
                let db = (b.x_px - 47.3).hypot(b.y_px - 50.6);
                da.total_cmp(&db)
            })
            .expect("a keypoint");
        // OpenCV's ×2 resize uses half-pixel centres but its keypoints are halved as if it did
        // not, so every keypoint is shifted by +0.25 px in x and y (OpenCV 4.8 added
        // `enable_precise_upscale` to avoid this; its default keeps the shift, and so do we).
        let (ex, ey) = (47.3 + OPENCV_UPSCALE_SHIFT_PX, 50.6 + OPENCV_UPSCALE_SHIFT_PX);
        assert!((best.x_px - ex).hypot(best.y_px - ey) < 0.1, "{best:?}");
        let ratio = best.size_px / (2.0 * sigma_blob);
        assert!((0.8..1.25).contains(&ratio), "{best:?}");
    }

    #[test]
    fn n_features_caps_the_count_and_keeps_the_strongest() {
        let blobs: Vec<(f32, f32, f32)> = (0..25)
            .map(|i| (12.0 + (i % 5) as f32 * 18.0, 12.0 + (i / 5) as f32 * 18.0, 1.5 + 0.1 * i as f32))
            .collect();
        let rgb = blob_image(104, 104, &blobs);
        let view = RgbImageView::new(104, 104, &rgb).unwrap();
        let all = Sift::new(SiftConfig { n_features: 0, ..SiftConfig::default() }).unwrap().detect(view);
        let capped = Sift::new(SiftConfig { n_features: 10, ..SiftConfig::default() }).unwrap().detect(view);
        assert!(all.len() > 10, "{}", all.len());
        assert!(capped.len() >= 10);
        let boundary = all[9].response;
        assert!(capped.iter().all(|k| k.response >= boundary));
        assert_eq!(capped.len(), all.iter().filter(|k| k.response >= boundary).count());
        assert!(all.windows(2).all(|p| p[0].response >= p[1].response));
    }

    #[test]
    fn describe_of_detect_equals_detect_and_describe_and_is_deterministic() {
        let rgb = blob_image(80, 72, &[(20.0, 30.0, 3.0), (55.0, 40.0, 2.0), (40.0, 55.0, 5.0)]);
        let view = RgbImageView::new(80, 72, &rgb).unwrap();
        let sift = Sift::default();
        let (k1, d1) = sift.detect_and_describe(view);
        assert!(!k1.is_empty());
        assert_eq!(d1.len(), k1.len());
        assert_eq!(d1.kind, DescriptorKind::Sift);
        let k2 = sift.detect(view);
        assert_eq!(k1, k2);
        let (k3, d3) = sift.describe(view, &k2);
        assert_eq!(k3, k1);
        let bits = |d: &DescriptorSet| d.data.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&d3), bits(&d1));
        let (_, d4) = sift.detect_and_describe(view);
        assert_eq!(bits(&d4), bits(&d1));
    }

    #[test]
    fn describe_drops_keypoints_it_cannot_describe_and_handles_octave_zero() {
        let rgb = blob_image(64, 64, &[(32.0, 32.0, 4.0)]);
        let view = RgbImageView::new(64, 64, &rgb).unwrap();
        let ok =
            Keypoint { x_px: 32.0, y_px: 32.0, size_px: 12.0, angle_deg: -1.0, response: 1.0, octave: 0 };
        let too_deep = Keypoint { octave: 40, ..ok };
        let below = Keypoint { octave: 254, ..ok }; // octave −2
        let nan = Keypoint { x_px: f32::NAN, ..ok };
        let (kept, d) = Sift::default().describe(view, &[too_deep, ok, below, nan]);
        assert_eq!(kept, vec![ok]);
        assert_eq!(d.len(), 1);
        assert!(d.get(0).iter().any(|&v| v > 0.0));
    }

    #[test]
    fn unpack_octave_reads_opencv_packing() {
        // octave −1, layer 2, sub-layer bits above.
        let packed = (200 << 16) | (2 << 8) | 255;
        assert_eq!(unpack_octave(packed), (-1, 2, 2.0));
        assert_eq!(unpack_octave((1 << 8) | 2), (2, 1, 0.25));
    }
}
