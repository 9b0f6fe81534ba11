//! Pixel ↔ metric calibration of a corrected floor-camera image.

use serde::{Deserialize, Serialize};

use crate::error::{LocalizeError, Result};

/// A planar rigid transform, named by its frames, e.g. `world_from_camera`.
pub type Pose2 = nalgebra::Isometry2<f64>;

/// Maps corrected image pixels to metres in the camera's floor frame.
///
/// The camera floor frame has its origin at the principal point, x along image columns and y
/// against image rows, so that it is right-handed with world z up. Pixels are anisotropic: the
/// paper's camera sees 4.95 cm over 632 columns (78.3 µm/px) but 2.80 cm over 480 rows
/// (58.3 µm/px).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PixelCalibration {
    /// Image width, pixels.
    pub width_px: u32,
    /// Image height, pixels.
    pub height_px: u32,
    /// Principal point column, pixels (pixel centres at integers: 315.5 is the middle of 632).
    pub cx_px: f64,
    /// Principal point row, pixels.
    pub cy_px: f64,
    /// Floor metres per pixel along columns.
    pub m_per_px_x: f64,
    /// Floor metres per pixel along rows.
    pub m_per_px_y: f64,
}

impl PixelCalibration {
    /// The paper's camera: 632×480 px over 4.95×2.80 cm.
    pub fn paper() -> Self {
        Self {
            width_px: 632,
            height_px: 480,
            cx_px: 315.5,
            cy_px: 239.5,
            m_per_px_x: 0.0495 / 632.0,
            m_per_px_y: 0.0280 / 480.0,
        }
    }

    /// A pixel (column, row) to metres in the camera floor frame.
    pub fn pixel_to_camera(&self, pixel: [f64; 2]) -> [f64; 2] {
        [(pixel[0] - self.cx_px) * self.m_per_px_x, -(pixel[1] - self.cy_px) * self.m_per_px_y]
    }

    /// Checks the sizes and scales: a non-empty image, finite positive pixel sizes, a finite
    /// principal point. Errors name `calibration.<field>`. The one calibration check of the
    /// crate; [`Self::check_image`] checks it against an image instead.
    pub fn validate(&self) -> Result<()> {
        if self.width_px == 0 || self.height_px == 0 {
            return Err(LocalizeError::invalid(
                "calibration.width_px",
                format!("{}×{} px is empty", self.width_px, self.height_px),
            ));
        }
        self.check_scales()
    }

    /// That the calibration describes an image of `width × height` (errors on the size name
    /// `{what}.width` or `{what}.height`; an empty image is allowed, it has no keypoints), with
    /// the scales and principal point of [`Self::validate`].
    pub fn check_image(&self, width: u32, height: u32, what: &str) -> Result<()> {
        if self.width_px != width {
            return Err(LocalizeError::shape(
                format!("{what}.width"),
                self.width_px as usize,
                width as usize,
            ));
        }
        if self.height_px != height {
            return Err(LocalizeError::shape(
                format!("{what}.height"),
                self.height_px as usize,
                height as usize,
            ));
        }
        self.check_scales()
    }

    /// The scales and principal point of [`Self::validate`], whatever the image size.
    pub(crate) fn check_scales(&self) -> Result<()> {
        for (field, v) in [("m_per_px_x", self.m_per_px_x), ("m_per_px_y", self.m_per_px_y)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(LocalizeError::invalid(
                    format!("calibration.{field}"),
                    format!("{v} is not finite and > 0"),
                ));
            }
        }
        for (field, v) in [("cx_px", self.cx_px), ("cy_px", self.cy_px)] {
            if !v.is_finite() {
                return Err(LocalizeError::invalid(
                    format!("calibration.{field}"),
                    format!("{v} is not finite"),
                ));
            }
        }
        Ok(())
    }

    /// Metres in the camera floor frame to a pixel (column, row).
    pub fn camera_to_pixel(&self, point_in_camera: [f64; 2]) -> [f64; 2] {
        [
            point_in_camera[0] / self.m_per_px_x + self.cx_px,
            -point_in_camera[1] / self.m_per_px_y + self.cy_px,
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_check_names_the_field() {
        let field = |c: &PixelCalibration, w, h| match c.check_image(w, h, "frame") {
            Err(LocalizeError::InvalidParameter { field, .. }) => field,
            Err(LocalizeError::ShapeMismatch { what, .. }) => what,
            other => panic!("{other:?}"),
        };
        let ok = PixelCalibration::paper();
        assert!(ok.check_image(632, 480, "frame").is_ok());
        assert_eq!(field(&ok, 631, 480), "frame.width");
        assert_eq!(field(&ok, 632, 481), "frame.height");
        let zero = PixelCalibration { width_px: 0, ..ok.clone() };
        assert!(zero.check_image(0, 480, "frame").is_ok(), "an empty image has no keypoints");
        assert!(
            matches!(zero.validate(), Err(LocalizeError::InvalidParameter { field, .. }) if field == "calibration.width_px")
        );
        for (bad, name) in [
            (PixelCalibration { m_per_px_x: 0.0, ..ok.clone() }, "calibration.m_per_px_x"),
            (PixelCalibration { m_per_px_y: f64::INFINITY, ..ok.clone() }, "calibration.m_per_px_y"),
            (PixelCalibration { cx_px: f64::NAN, ..ok.clone() }, "calibration.cx_px"),
            (PixelCalibration { cy_px: f64::NEG_INFINITY, ..ok.clone() }, "calibration.cy_px"),
        ] {
            assert_eq!(field(&bad, 632, 480), name);
        }
    }

    #[test]
    fn round_trip_is_exact_and_anisotropic() {
        let cal = PixelCalibration::paper();
        // The right edge of the last column and the top edge of the first row.
        let p = cal.pixel_to_camera([631.5, -0.5]);
        assert!((p[0] - 0.0495 / 2.0).abs() < 1e-12);
        assert!((p[1] - 0.0280 / 2.0).abs() < 1e-12);
        let back = cal.camera_to_pixel(p);
        assert!((back[0] - 631.5).abs() < 1e-9 && (back[1] + 0.5).abs() < 1e-9);
    }
}
