//! Detector/descriptor combinations, by the names the paper and the CLI use.
//!
//! - `sift-sift`: [`Sift::detect_and_describe`] (one pyramid for both, as OpenCV's
//!   `detectAndCompute`), the paper's settings (70 features, contrast 0.03).
//! - `censure-sift`: [`Censure::paper`] keypoints described by [`Sift`]'s [`Describer`] (as
//!   OpenCV's `StarDetector.detect` then `SIFT.compute`). CenSure gives no orientation
//!   (angle −1), and OpenCV's `compute` does not assign one, so these descriptors are *not*
//!   rotation invariant: frames must be seen at about the mapping yaw.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::censure::Censure;
use crate::error::{LocalizeError, Result};
use crate::sift::Sift;
use crate::types::{Describer, DescriptorKind, DescriptorSet, Detector, Keypoint, RgbImageView};

/// A detector/descriptor combination.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// SIFT keypoints with SIFT descriptors (OpenCV settings of the paper).
    SiftSift,
    /// CenSure (StarDetector) keypoints with SIFT descriptors.
    CensureSift,
}

impl Method {
    /// Every method, in the paper's table order.
    pub const ALL: &'static [Method] = &[Method::SiftSift, Method::CensureSift];

    /// The CLI name, e.g. `sift-sift`.
    pub fn name(&self) -> &'static str {
        match self {
            Method::SiftSift => "sift-sift",
            Method::CensureSift => "censure-sift",
        }
    }

    /// The descriptor kind the method's map stores.
    pub fn descriptor_kind(&self) -> DescriptorKind {
        DescriptorKind::Sift
    }

    /// The feature extractor of this method, with the paper's settings.
    pub fn extractor(&self) -> Result<Extractor> {
        let inner = match self {
            Method::SiftSift => Inner::SiftSift(Sift::default()),
            Method::CensureSift => Inner::CensureSift { censure: Censure::paper(), sift: Sift::default() },
        };
        Ok(Extractor { method: *self, inner })
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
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

/// Detects and describes keypoints of one frame. `Send + Sync`: one extractor serves every
/// thread.
#[derive(Clone, Debug)]
pub struct Extractor {
    method: Method,
    inner: Inner,
}

#[derive(Clone, Debug)]
enum Inner {
    SiftSift(Sift),
    CensureSift { censure: Censure, sift: Sift },
}

impl Extractor {
    /// The method this extractor implements.
    pub fn method(&self) -> Method {
        self.method
    }

    /// Keypoints of `image` with their descriptors (the describer may drop some keypoints), in
    /// the detector's order; raw (not normalised) SIFT descriptors as OpenCV gives them. An
    /// image whose data does not hold `3 × width × height` bytes gives no keypoints.
    pub fn extract(&self, image: RgbImageView<'_>) -> (Vec<Keypoint>, DescriptorSet) {
        let empty = || (Vec::new(), DescriptorSet { kind: self.method.descriptor_kind(), data: Vec::new() });
        let expected =
            (image.width as usize).checked_mul(image.height as usize).and_then(|n| n.checked_mul(3));
        if expected != Some(image.data.len()) || image.width == 0 || image.height == 0 {
            return empty();
        }
        match &self.inner {
            Inner::SiftSift(sift) => sift.detect_and_describe(image),
            Inner::CensureSift { censure, sift } => {
                let kps = censure.detect(image);
                if kps.is_empty() {
                    return empty();
                }
                sift.describe(image, &kps)
            }
        }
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
        for m in Method::ALL {
            let (kps, desc) = m.extractor().unwrap().extract(view);
            assert!(kps.len() >= 10, "{m}: {} keypoints", kps.len());
            assert_eq!(desc.len(), kps.len(), "{m}");
            assert_eq!(desc.kind, DescriptorKind::Sift);
            assert!(desc.data.iter().any(|v| *v > 0.0), "{m}: all-zero descriptors");
        }
        // sift-sift keeps the paper's cap of 70 (ties at the boundary aside).
        let (kps, _) = Method::SiftSift.extractor().unwrap().extract(view);
        assert!(kps.len() <= 75, "{} keypoints", kps.len());
        // censure-sift keypoints carry CenSure's positions, not SIFT's.
        let (ck, _) = Method::CensureSift.extractor().unwrap().extract(view);
        assert_ne!(ck, kps);
    }

    #[test]
    fn a_malformed_view_gives_nothing_and_names_round_trip() {
        let data = [0u8; 10];
        let bad = RgbImageView { width: 632, height: 480, data: &data };
        for m in Method::ALL {
            let (kps, desc) = m.extractor().unwrap().extract(bad);
            assert!(kps.is_empty() && desc.is_empty());
            assert_eq!(m.name().parse::<Method>().unwrap(), *m);
        }
        assert!("orb-orb".parse::<Method>().is_err());
    }
}
