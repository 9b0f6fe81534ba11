//! Core types shared by every detector, descriptor and the map.

use serde::{Deserialize, Serialize};

/// A borrowed 8-bit RGB image, row-major, `3 * width` bytes per row.
#[derive(Clone, Copy, Debug)]
pub struct RgbImageView<'a> {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// RGBRGB… bytes, `3 * width * height` of them.
    pub data: &'a [u8],
}

impl<'a> RgbImageView<'a> {
    /// A view over `data`, or `None` when its length does not match the size.
    pub fn new(width: u32, height: u32, data: &'a [u8]) -> Option<Self> {
        (data.len() == 3 * width as usize * height as usize).then_some(Self { width, height, data })
    }
}

/// A detected keypoint, with OpenCV's conventions: pixel centres at integer coordinates,
/// `angle_deg` in [0, 360) counter-clockwise in the image as OpenCV measures it (or −1 when the
/// detector gives none), `size_px` the diameter of the meaningful neighbourhood.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Keypoint {
    /// Column, pixels.
    pub x_px: f32,
    /// Row, pixels.
    pub y_px: f32,
    /// Neighbourhood diameter, pixels.
    pub size_px: f32,
    /// Orientation, degrees (−1 if none).
    pub angle_deg: f32,
    /// Detector response (larger is stronger).
    pub response: f32,
    /// Pyramid octave (detector-specific packing, as OpenCV's `KeyPoint::octave`).
    pub octave: i32,
}

/// What a descriptor vector means.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DescriptorKind {
    /// SIFT, 128-d.
    Sift,
    /// SIM, the paper's learned descriptor: 30-d, L2-normalised.
    Sim,
}

impl DescriptorKind {
    /// Dimension of the vectors.
    pub fn dim(&self) -> usize {
        match self {
            DescriptorKind::Sift => 128,
            DescriptorKind::Sim => 30,
        }
    }
}

/// Descriptors of a set of keypoints: `len × dim` floats, row-major.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DescriptorSet {
    /// The kind (and so the dimension).
    pub kind: DescriptorKind,
    /// `len × kind.dim()` values, row-major.
    pub data: Vec<f32>,
}

impl DescriptorSet {
    /// Number of descriptors.
    pub fn len(&self) -> usize {
        self.data.len() / self.kind.dim()
    }

    /// True when there are none.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// Descriptor `i`.
    pub fn get(&self, i: usize) -> &[f32] {
        let d = self.kind.dim();
        &self.data[i * d..(i + 1) * d]
    }
}

/// A keypoint detector that cannot fail: SIFT and CenSure implement it (SEG, which runs a
/// network, has its own fallible methods in `learned.rs`).
pub trait Detector: Send + Sync {
    /// Detects keypoints in a corrected frame.
    fn detect(&self, image: RgbImageView<'_>) -> Vec<Keypoint>;
}

/// A descriptor extractor that cannot fail: SIFT implements it (SIM has its own fallible
/// methods in `learned.rs`). It may drop keypoints it
/// cannot describe; it returns the keypoints it kept with their descriptors, in order.
pub trait Describer: Send + Sync {
    /// The kind of descriptor this extractor makes.
    fn kind(&self) -> DescriptorKind;

    /// Describes `keypoints` of `image`.
    fn describe(&self, image: RgbImageView<'_>, keypoints: &[Keypoint]) -> (Vec<Keypoint>, DescriptorSet);
}
