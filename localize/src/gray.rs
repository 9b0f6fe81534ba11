//! 8-bit RGB → grey, exactly as OpenCV converts (`cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)`): the
//! one definition SIFT and CenSure share.
//!
//! OpenCV's 8-bit path is fixed point with the BT.601 weights 0.299, 0.587, 0.114 scaled by
//! 2^15 and rounded: `(9798 R + 19235 G + 3735 B + 2^14) >> 15`. The test below checks that
//! formula on every one of the 2^24 colours against OpenCV 5.1's own table (its SHA-256 is
//! committed; `scripts/opencv_gray_table_digest.py` recomputes it).

use crate::RgbImageView;

/// The fixed-point weights of R, G and B, scaled by 2^[`GRAY_SHIFT`].
const GRAY_WEIGHTS: [u32; 3] = [9798, 19235, 3735];
/// The fixed-point shift of [`GRAY_WEIGHTS`].
const GRAY_SHIFT: u32 = 15;

/// The grey level of one colour.
#[inline]
pub fn luma(r: u8, g: u8, b: u8) -> u8 {
    let [wr, wg, wb] = GRAY_WEIGHTS;
    let y = u32::from(r) * wr + u32::from(g) * wg + u32::from(b) * wb + (1 << (GRAY_SHIFT - 1));
    // At most (255 · 32768 + 16384) >> 15 = 255.
    (y >> GRAY_SHIFT) as u8
}

/// The grey image of an RGB frame, row-major. `None` when the data does not match the size.
pub fn gray_from_rgb(image: RgbImageView<'_>) -> Option<Vec<u8>> {
    let n = (image.width as usize).checked_mul(image.height as usize)?;
    if image.data.len() != n.checked_mul(3)? {
        return None;
    }
    Some(image.data.chunks_exact(3).map(|p| luma(p[0], p[1], p[2])).collect())
}

#[cfg(test)]
mod tests {
    use sha2::{Digest, Sha256};

    use super::*;

    /// SHA-256 of OpenCV 5.1's `COLOR_RGB2GRAY` of every colour, in the order
    /// `0xRRGGBB` = 0, 1, …, 2^24 − 1 (one byte each), as
    /// `scripts/opencv_gray_table_digest.py` computes it.
    const OPENCV_5_1_TABLE_SHA256: &str = "6d4f6d7f4301c52d2672db66451b4a06a5502bef956dd81b577660f956f410ae";

    #[test]
    fn every_colour_converts_as_opencv_does() {
        let mut table = Vec::with_capacity(1 << 24);
        for v in 0u32..1 << 24 {
            table.push(luma((v >> 16) as u8, (v >> 8) as u8, v as u8));
        }
        let digest: String = Sha256::digest(&table).iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(digest, OPENCV_5_1_TABLE_SHA256);
        // A colour on which the 2^14-scaled weights koala's SIFT used before differ (they gave 29).
        assert_eq!(luma(0, 0, 250), 28);
    }

    #[test]
    fn frames_convert_pixel_by_pixel_and_a_short_buffer_is_refused() {
        let px = [255u8, 0, 0, 0, 255, 0, 0, 0, 255, 255, 255, 255, 10, 20, 30, 0, 0, 0];
        let view = RgbImageView::new(6, 1, &px).unwrap();
        assert_eq!(gray_from_rgb(view).unwrap(), vec![76, 150, 29, 255, 18, 0]);
        let bad = RgbImageView { width: 7, height: 1, data: &px };
        assert!(gray_from_rgb(bad).is_none());
    }
}
