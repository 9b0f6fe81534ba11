//! The per-pixel colour classes of a segmented frame.

use crate::error::{LocalizeError, Result};

/// Number of segmentation classes (black, red, green, blue, white).
pub const NUM_CLASSES: usize = 5;
/// Class names in logit order, as the SEG model's `koala.classes` metadata lists them.
pub const CLASS_NAMES: [&str; NUM_CLASSES] = ["black", "red", "green", "blue", "white"];
/// The background class: not a colour blob, and not a "coloured pixel" for the rules.
pub const CLASS_BLACK: u8 = 0;
/// Red granules.
pub const CLASS_RED: u8 = 1;
/// Green granules.
pub const CLASS_GREEN: u8 = 2;
/// Blue granules.
pub const CLASS_BLUE: u8 = 3;
/// White granules.
pub const CLASS_WHITE: u8 = 4;

/// The colour class of every pixel of a frame, row-major: 0 black, 1 red, 2 green, 3 blue,
/// 4 white (the order of `FloorClass` in koala-synth and of the SEG model's logits).
///
/// Every value is checked to lie in `0..=4` when the map is made, so later stages index by
/// class without further checks.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ClassMap {
    width: u32,
    height: u32,
    classes: Vec<u8>,
}

/// `width × height × factor` as a `usize`, or an error naming `what` when it overflows.
pub(crate) fn checked_len(what: &str, width: u32, height: u32, factor: usize) -> Result<usize> {
    (width as usize)
        .checked_mul(height as usize)
        .and_then(|n| n.checked_mul(factor))
        .ok_or_else(|| LocalizeError::invalid(what, format!("{width}×{height}×{factor} overflows usize")))
}

impl ClassMap {
    /// A map over `classes` (row-major, `width * height` of them); an error names the length
    /// mismatch (`class_map.classes.len`) or the first value outside `0..=4`
    /// (`class_map.classes[i]`).
    pub fn new(width: u32, height: u32, classes: Vec<u8>) -> Result<Self> {
        let n = checked_len("class_map.size", width, height, 1)?;
        if classes.len() != n {
            return Err(LocalizeError::shape("class_map.classes.len", n, classes.len()));
        }
        if let Some(i) = classes.iter().position(|&c| usize::from(c) >= NUM_CLASSES) {
            return Err(LocalizeError::invalid(
                format!("class_map.classes[{i}]"),
                format!("class {} is not in 0..={}", classes[i], NUM_CLASSES - 1),
            ));
        }
        Ok(Self { width, height, classes })
    }

    /// The per-pixel argmax of SEG logits `[5, height, width]` (NCHW without the batch
    /// dimension, class order black, red, green, blue, white). Ties go to the lowest class.
    ///
    /// Errors: a length other than `5 * width * height` (`logits.len`), or a NaN logit
    /// (`logits[c, y, x]`).
    pub fn from_logits(logits: &[f32], width: u32, height: u32) -> Result<Self> {
        let n = checked_len("logits.size", width, height, 1)?;
        let expected = checked_len("logits.size", width, height, NUM_CLASSES)?;
        if logits.len() != expected {
            return Err(LocalizeError::shape("logits.len", expected, logits.len()));
        }
        let nan_error = |c: usize, i: usize| {
            let w = (width as usize).max(1);
            LocalizeError::invalid(format!("logits[{c}, {}, {}]", i / w, i % w), "NaN logit")
        };
        // NaN first (one vectorised pass), so that the argmax below has no branch.
        if logits.iter().any(|v| v.is_nan()) {
            let i = logits.iter().position(|v| v.is_nan()).unwrap_or(0);
            return Err(nan_error(i / n, i % n));
        }
        let (first, rest) = logits.split_at(n);
        let mut best = first.to_vec();
        let mut classes = vec![CLASS_BLACK; n];
        for (c, plane) in rest.chunks_exact(n).enumerate() {
            let class = (c + 1) as u8;
            for ((&v, b), k) in plane.iter().zip(best.iter_mut()).zip(classes.iter_mut()) {
                let above = v > *b;
                *b = if above { v } else { *b };
                *k = if above { class } else { *k };
            }
        }
        Ok(Self { width, height, classes })
    }

    /// Width, pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height, pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The classes, row-major.
    pub fn classes(&self) -> &[u8] {
        &self.classes
    }

    /// The class at column `x`, row `y`, or `None` outside the map.
    pub fn get(&self, x: u32, y: u32) -> Option<u8> {
        (x < self.width && y < self.height)
            .then(|| self.classes[y as usize * self.width as usize + x as usize])
    }

    /// Gives the classes back.
    pub fn into_classes(self) -> Vec<u8> {
        self.classes
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn argmax_with_ties_to_the_lowest_class() {
        // 3×1 pixels; planes black, red, green, blue, white.
        let logits = [
            0.0, 1.0, 2.0, // black
            0.5, 1.0, -1.0, // red: wins pixel 0, ties pixel 1 with black
            0.5, 0.0, 2.0, // green: ties red at pixel 0, ties black at pixel 2
            -3.0, 0.0, 1.0, // blue
            0.0, 0.0, 3.0, // white: wins pixel 2
        ];
        let map = ClassMap::from_logits(&logits, 3, 1).unwrap();
        assert_eq!(map.classes(), &[CLASS_RED, CLASS_BLACK, CLASS_WHITE]);
        assert_eq!(map.get(2, 0), Some(CLASS_WHITE));
        assert_eq!(map.get(3, 0), None);
        let all_equal = [1.0f32; 5 * 4];
        assert_eq!(ClassMap::from_logits(&all_equal, 2, 2).unwrap().classes(), &[0, 0, 0, 0]);
    }

    #[test]
    fn bad_logits_are_errors() {
        let e = ClassMap::from_logits(&[0.0; 14], 3, 1).unwrap_err();
        assert_eq!(e, LocalizeError::shape("logits.len", 15, 14));
        let mut logits = [0.0f32; 15];
        logits[3 * 3 + 1] = f32::NAN; // blue, pixel 1
        let e = ClassMap::from_logits(&logits, 3, 1).unwrap_err();
        assert!(e.to_string().contains("logits[3, 0, 1]"), "{e}");
        logits[3 * 3 + 1] = 0.0;
        logits[2] = f32::NAN; // black, pixel 2
        let e = ClassMap::from_logits(&logits, 3, 1).unwrap_err();
        assert!(e.to_string().contains("logits[0, 0, 2]"), "{e}");
        assert!(ClassMap::from_logits(&[], u32::MAX, u32::MAX).is_err());
    }

    #[test]
    fn new_validates_length_and_values() {
        assert_eq!(
            ClassMap::new(2, 2, vec![0; 3]).unwrap_err(),
            LocalizeError::shape("class_map.classes.len", 4, 3)
        );
        let e = ClassMap::new(2, 2, vec![0, 4, 5, 0]).unwrap_err();
        assert!(e.to_string().contains("class_map.classes[2]") && e.to_string().contains("class 5"), "{e}");
        let map = ClassMap::new(2, 2, vec![0, 4, 3, 1]).unwrap();
        assert_eq!((map.width(), map.height(), map.get(0, 1)), (2, 2, Some(3)));
        assert_eq!(map.into_classes(), vec![0, 4, 3, 1]);
    }
}
