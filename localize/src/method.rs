//! Detector/descriptor combinations, by the names the paper and the CLI use.
//!
//! CONTRACT (lead's skeleton; the map engineer fills in the bodies and may add items).

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::error::{LocalizeError, Result};
use crate::types::{DescriptorKind, DescriptorSet, Keypoint, RgbImageView};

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
        unimplemented!()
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

/// Detects and describes keypoints of one frame.
pub struct Extractor {}

impl Extractor {
    /// Keypoints of `image` with their descriptors (the describer may drop some keypoints).
    pub fn extract(&self, _image: RgbImageView<'_>) -> (Vec<Keypoint>, DescriptorSet) {
        unimplemented!()
    }
}
