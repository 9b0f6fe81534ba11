//! SEG post-processing and SIM patch cutting, in pure Rust: everything of the paper's
//! Segmentation Detector and Similarity Descriptor except the two networks.
//!
//! - [`ClassMap`]: the per-pixel colour class (0 black, 1 red, 2 green, 3 blue, 4 white),
//!   the argmax of the SEG network's logits ([`ClassMap::from_logits`]).
//! - [`detect_blobs`]: 8-connected single-class colour blobs ([`label_components`]), the
//!   paper's three keypoint rules ([`SegConfig`]: centre ≥ 64 px from the borders, more than
//!   150 px of area, ≥ 500 coloured pixels within 64 px), and each blob's orientation from its
//!   moment ellipse in metric space, with the 180° ambiguity resolved so that the patch's upper
//!   half holds more coloured pixels. It returns [`Keypoint`]s and their [`Blob`]s.
//! - [`cut_patches`] / [`cut_patches_u8`]: the SIM network's input, `[N, C, P, P]`, for any
//!   keypoints ([`PatchSpec`]: P = 64 samples over the 64 px disc, mask or RGB planes,
//!   rotated by the keypoint angle or not).
//!
//! # Geometry
//!
//! Pixels are anisotropic (the paper's are 78.3 µm wide and 58.3 µm tall), so orientations and
//! patches are computed in the *image-aligned metric frame*: u = metres along columns, v =
//! metres along rows (downwards). Angles in it are measured from +u towards +v, the sense in
//! which OpenCV measures keypoint angles in pixels (so on square pixels both agree).
//!
//! - A keypoint angle `a` (`Keypoint::angle_deg`, OpenCV's convention, degrees in [0, 360),
//!   −1 for none) is the pixel direction `(cos a, sin a)` (column, row): 0° points right, 90°
//!   down the image (towards larger rows). That is how SIFT's angles behave: SIFT's descriptor
//!   lays its grid with +column along that direction (see `sift::describe`). The metric
//!   direction of `a` is `(cos a · m_per_px_x, sin a · m_per_px_y)` normalised
//!   ([`metric_direction_of_angle`], inverse [`angle_of_metric_direction`]).
//! - A patch ([`PatchFrame`]) samples a P × P grid with spacing `2 r_m / P`, where
//!   `r_m = radius_px · √(m_per_px_x · m_per_px_y)`, centred on the keypoint, isotropic in
//!   metres; samples whose centre lies outside the disc of radius r_m are 0. Its +column axis
//!   is the metric direction of the keypoint angle and its +row axis that direction turned by
//!   +90° (from +u towards +v), exactly the frame of SIFT's descriptor grid; unrotated patches
//!   (`rotate = false`, or angle −1) keep the image axes. Row 0 is the top of the patch: the
//!   direction "up" is the +column axis turned by −90°. Planes are bilinear samples; pixels
//!   outside the image read 0.
//! - SEG orients a blob by "up" = its major axis, pointing to the side with more coloured
//!   pixels, and stores the angle of "up" turned by +90° (the patch's +column axis) in
//!   `angle_deg`. A rotation-normalised SEG patch therefore shows the major axis vertical with
//!   the more coloured half on top; a blob whose "up" is the image's up has angle 0.
//!
//! ```
//! use koala_localize::PixelCalibration;
//! use koala_localize::seg::{ClassMap, PatchSource, PatchSpec, SegConfig, cut_patches, detect_blobs};
//!
//! // A red bar, 81 px wide and 5 px tall, amid white speckle on the paper's frame.
//! let cal = PixelCalibration::paper();
//! let (w, h) = (632usize, 480usize);
//! let mut classes = vec![0u8; w * h];
//! for y in 0..h {
//!     for x in 0..w {
//!         if (200..281).contains(&x) && (238..243).contains(&y) {
//!             classes[y * w + x] = 1;
//!         } else if x % 3 == 0 && y % 3 == 0 {
//!             classes[y * w + x] = 4;
//!         }
//!     }
//! }
//! let map = ClassMap::new(w as u32, h as u32, classes)?;
//! let found = detect_blobs(&map, &cal, &SegConfig::default())?;
//! assert_eq!(found.keypoints.len(), 1);
//! assert_eq!((found.keypoints[0].x_px, found.keypoints[0].y_px), (240.0, 240.0));
//! // The bar is horizontal: its major axis, the patch's vertical, is the image's horizontal,
//! // so the patch's +column axis points down or up the image: 90° or 270°.
//! let a = found.keypoints[0].angle_deg;
//! assert!((a - 90.0).abs() < 1e-3 || (a - 270.0).abs() < 1e-3);
//! let patches = cut_patches(PatchSource::Mask(&map), &cal, &found.keypoints, &PatchSpec::default())?;
//! assert_eq!(patches.shape(), [1, 4, 64, 64]);
//! # Ok::<(), koala_localize::LocalizeError>(())
//! ```

mod class_map;
mod components;
mod detect;
pub(crate) mod patch;
#[cfg(test)]
mod tests;

pub use class_map::{
    CLASS_BLACK, CLASS_BLUE, CLASS_GREEN, CLASS_NAMES, CLASS_RED, CLASS_WHITE, ClassMap, NUM_CLASSES,
};
pub use components::{Component, Components, label_components};
pub use detect::{
    Blob, PAPER_BORDER_MARGIN_PX, PAPER_MIN_AREA_PX, PAPER_MIN_COLOURED_IN_RADIUS,
    PAPER_NEIGHBOURHOOD_RADIUS_PX, SegConfig, SegDetections, detect_blobs,
};
pub use patch::{
    DEFAULT_PATCH_SIZE, MAX_PATCH_SIZE, PAPER_PATCH_RADIUS_PX, PatchFrame, PatchInput, PatchSource,
    PatchSpec, Patches, angle_of_metric_direction, cut_patches, cut_patches_u8, metric_direction_of_angle,
};

#[cfg(doc)]
use crate::Keypoint;
