//! PNG plots of a localization run: the trajectory against the ground truth (the paper's
//! Figure 9) and the map around one frame (its Figure 7). Drawn directly into an RGB raster,
//! with a small built-in digit font for the axis ticks, so no system font is needed.

use std::path::Path;

use image::{Rgb, RgbImage};

use crate::error::Result;
use crate::outputs::write_atomic;

/// Plot size, pixels.
const SIZE_PX: u32 = 900;
/// Margin around the data, pixels (room for the tick labels).
const MARGIN_PX: f64 = 56.0;

const WHITE: Rgb<u8> = Rgb([255, 255, 255]);
const GRID: Rgb<u8> = Rgb([225, 225, 225]);
const AXIS: Rgb<u8> = Rgb([90, 90, 90]);
/// Ground truth (the paper's red).
pub const TRUTH: Rgb<u8> = Rgb([215, 40, 40]);
/// Predictions (the paper's blue).
pub const PREDICTED: Rgb<u8> = Rgb([30, 90, 220]);
/// Map keypoints (red dots in the paper's Figure 7).
pub const MAP_POINT: Rgb<u8> = Rgb([230, 120, 120]);
/// Queried matches (green in Figure 7).
pub const MATCH: Rgb<u8> = Rgb([30, 170, 60]);
/// True footprint (cyan in Figure 7).
pub const TRUE_FOOTPRINT: Rgb<u8> = Rgb([0, 190, 210]);

/// 3×5 glyphs for tick labels: digits, '-', '.'; one row per u8, high bits left.
fn glyph(c: char) -> Option<[u8; 5]> {
    Some(match c {
        '0' => [0b111, 0b101, 0b101, 0b101, 0b111],
        '1' => [0b010, 0b110, 0b010, 0b010, 0b111],
        '2' => [0b111, 0b001, 0b111, 0b100, 0b111],
        '3' => [0b111, 0b001, 0b111, 0b001, 0b111],
        '4' => [0b101, 0b101, 0b111, 0b001, 0b001],
        '5' => [0b111, 0b100, 0b111, 0b001, 0b111],
        '6' => [0b111, 0b100, 0b111, 0b101, 0b111],
        '7' => [0b111, 0b001, 0b010, 0b010, 0b010],
        '8' => [0b111, 0b101, 0b111, 0b101, 0b111],
        '9' => [0b111, 0b101, 0b111, 0b001, 0b111],
        '-' => [0b000, 0b000, 0b111, 0b000, 0b000],
        '.' => [0b000, 0b000, 0b000, 0b000, 0b010],
        _ => return None,
    })
}

/// A square plot canvas mapping world metres to pixels (y up).
struct Canvas {
    img: RgbImage,
    min_m: [f64; 2],
    px_per_m: f64,
}

impl Canvas {
    /// A canvas that shows `[min, max]` with equal scales on both axes.
    fn new(min_m: [f64; 2], max_m: [f64; 2]) -> Self {
        let span = (max_m[0] - min_m[0]).max(max_m[1] - min_m[1]).max(1e-6);
        let px_per_m = (f64::from(SIZE_PX) - 2.0 * MARGIN_PX) / span;
        let mut c = Self { img: RgbImage::from_pixel(SIZE_PX, SIZE_PX, WHITE), min_m, px_per_m };
        c.grid(span);
        c
    }

    fn to_px(&self, p: [f64; 2]) -> (f64, f64) {
        let x = MARGIN_PX + (p[0] - self.min_m[0]) * self.px_per_m;
        let y = f64::from(SIZE_PX) - MARGIN_PX - (p[1] - self.min_m[1]) * self.px_per_m;
        (x, y)
    }

    fn put(&mut self, x: i64, y: i64, c: Rgb<u8>) {
        if x >= 0 && y >= 0 && x < i64::from(SIZE_PX) && y < i64::from(SIZE_PX) {
            self.img.put_pixel(x as u32, y as u32, c);
        }
    }

    fn line_px(&mut self, a: (f64, f64), b: (f64, f64), c: Rgb<u8>, width: i64) {
        let steps = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).clamp(1, 100_000);
        for i in 0..=steps {
            let t = i as f64 / steps as f64;
            let (x, y) = (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
            for dx in -(width / 2)..=(width / 2) {
                for dy in -(width / 2)..=(width / 2) {
                    self.put(x.round() as i64 + dx, y.round() as i64 + dy, c);
                }
            }
        }
    }

    fn line(&mut self, a: [f64; 2], b: [f64; 2], c: Rgb<u8>, width: i64) {
        let (pa, pb) = (self.to_px(a), self.to_px(b));
        self.line_px(pa, pb, c, width);
    }

    fn dot(&mut self, p: [f64; 2], radius: i64, c: Rgb<u8>) {
        let (x, y) = self.to_px(p);
        for dx in -radius..=radius {
            for dy in -radius..=radius {
                if dx * dx + dy * dy <= radius * radius {
                    self.put(x.round() as i64 + dx, y.round() as i64 + dy, c);
                }
            }
        }
    }

    fn polygon(&mut self, corners: &[[f64; 2]], c: Rgb<u8>) {
        for i in 0..corners.len() {
            self.line(corners[i], corners[(i + 1) % corners.len()], c, 3);
        }
    }

    fn text(&mut self, x: i64, y: i64, s: &str, c: Rgb<u8>) {
        const SCALE: i64 = 2;
        for (k, ch) in s.chars().enumerate() {
            let Some(rows) = glyph(ch) else { continue };
            for (r, bits) in rows.iter().enumerate() {
                for col in 0..3 {
                    if bits & (0b100 >> col) != 0 {
                        for sx in 0..SCALE {
                            for sy in 0..SCALE {
                                self.put(x + (k as i64 * 4 + col) * SCALE + sx, y + r as i64 * SCALE + sy, c);
                            }
                        }
                    }
                }
            }
        }
    }

    /// Grid lines at a round step, labelled in metres.
    fn grid(&mut self, span_m: f64) {
        let raw = span_m / 6.0;
        let mag = 10f64.powf(raw.log10().floor());
        let step = [1.0, 2.0, 5.0, 10.0].iter().map(|m| m * mag).find(|s| *s >= raw).unwrap_or(10.0 * mag);
        let decimals = (-step.log10().floor()).max(0.0) as usize;
        let max_m = [self.min_m[0] + span_m, self.min_m[1] + span_m];
        for axis in 0..2 {
            let mut v = (self.min_m[axis] / step).ceil() * step;
            while v <= max_m[axis] + 1e-9 {
                let (a, b) = if axis == 0 {
                    ([v, self.min_m[1]], [v, max_m[1]])
                } else {
                    ([self.min_m[0], v], [max_m[0], v])
                };
                self.line(a, b, GRID, 1);
                let label = format!("{v:.decimals$}");
                let (px, py) = self.to_px(a);
                if axis == 0 {
                    self.text(px as i64 - 8, i64::from(SIZE_PX) - MARGIN_PX as i64 + 8, &label, AXIS);
                } else {
                    self.text(4, py as i64 - 5, &label, AXIS);
                }
                v += step;
            }
        }
        let (x0, y0) = self.to_px(self.min_m);
        let (x1, y1) = self.to_px(max_m);
        self.line_px((x0, y0), (x1, y0), AXIS, 1);
        self.line_px((x0, y0), (x0, y1), AXIS, 1);
    }

    fn save(self, path: &Path) -> Result<()> {
        let mut bytes = Vec::new();
        self.img
            .write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)
            .map_err(|e| koala_synth::SynthError::Image(e.to_string()))?;
        write_atomic(path, &bytes)
    }
}

fn bounds<'a>(points: impl Iterator<Item = &'a [f64; 2]>, pad: f64) -> ([f64; 2], [f64; 2]) {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in points.filter(|p| p[0].is_finite() && p[1].is_finite()) {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    if !lo[0].is_finite() {
        return ([0.0, 0.0], [1.0, 1.0]);
    }
    ([lo[0] - pad, lo[1] - pad], [hi[0] + pad, hi[1] + pad])
}

/// The trajectory of a run: ground truth as a red line, predictions as blue dots (failed frames
/// have none), like the paper's Figure 9. Predictions far outside the truth's extent are clipped
/// by the frame. Axes in metres.
pub fn trajectory(path: &Path, truth: &[[f64; 2]], predicted: &[Option<[f64; 2]>]) -> Result<()> {
    let (lo, hi) = bounds(truth.iter(), 0.05);
    let mut c = Canvas::new(lo, hi);
    for w in truth.windows(2) {
        c.line(w[0], w[1], TRUTH, 3);
    }
    for p in predicted.iter().flatten() {
        c.dot(*p, 3, PREDICTED);
    }
    c.save(path)
}

/// The map around one frame, like the paper's Figure 7: map keypoints (light red), the map
/// points the frame's keypoints matched (green), the estimated footprint (blue) and the true
/// footprint (cyan). Footprints are the four image corners in the world.
pub fn map_view(
    path: &Path,
    map_points: &[[f64; 2]],
    matches: &[[f64; 2]],
    estimated_footprint: Option<[[f64; 2]; 4]>,
    true_footprint: [[f64; 2]; 4],
) -> Result<()> {
    let (lo, hi) = bounds(true_footprint.iter(), 0.03);
    let mut c = Canvas::new(lo, hi);
    let span = (hi[0] - lo[0]).max(hi[1] - lo[1]);
    let inside =
        |p: &[f64; 2]| p[0] >= lo[0] && p[1] >= lo[1] && p[0] <= lo[0] + span && p[1] <= lo[1] + span;
    for p in map_points.iter().filter(|p| inside(p)) {
        c.dot(*p, 2, MAP_POINT);
    }
    for p in matches.iter().filter(|p| inside(p)) {
        c.dot(*p, 4, MATCH);
    }
    c.polygon(&true_footprint, TRUE_FOOTPRINT);
    if let Some(f) = estimated_footprint {
        c.polygon(&f, PREDICTED);
    }
    c.save(path)
}

/// The confidence curve of a run: TSR (%, up) against PSR − TSR (points, right), one blue dot
/// per threshold on the RANSAC inliers joined in threshold order, the chosen threshold as a red
/// dot. Both axes 0–100 on one scale, so the curve's two costs read alike.
pub fn confidence_curve(path: &Path, points: &[[f64; 2]], chosen: Option<[f64; 2]>) -> Result<()> {
    let mut c = Canvas::new([0.0, 0.0], [100.0, 100.0]);
    for w in points.windows(2) {
        c.line(w[0], w[1], PREDICTED, 2);
    }
    for p in points {
        c.dot(*p, 3, PREDICTED);
    }
    if let Some(p) = chosen {
        c.dot(p, 7, TRUTH);
    }
    c.save(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plots_draw_their_data_in_their_colours() {
        let dir = tempfile::tempdir().unwrap();
        let truth: Vec<[f64; 2]> =
            (0..100).map(|i| [f64::from(i) * 0.01, (f64::from(i) * 0.1).sin() * 0.3]).collect();
        let predicted: Vec<Option<[f64; 2]>> =
            truth.iter().enumerate().map(|(i, p)| (i % 3 != 0).then_some([p[0] + 0.002, p[1]])).collect();
        let t = dir.path().join("t.png");
        trajectory(&t, &truth, &predicted).unwrap();
        let img = image::open(&t).unwrap().to_rgb8();
        let count = |c: Rgb<u8>| img.pixels().filter(|p| **p == c).count();
        assert!(count(TRUTH) > 500 && count(PREDICTED) > 500, "{} {}", count(TRUTH), count(PREDICTED));

        let fp = [[0.0, 0.0], [0.0495, 0.0], [0.0495, 0.028], [0.0, 0.028]];
        let m = dir.path().join("m.png");
        map_view(
            &m,
            &[[0.01, 0.01], [0.03, 0.02]],
            &[[0.02, 0.01]],
            Some(fp),
            fp.map(|p| [p[0] + 0.001, p[1]]),
        )
        .unwrap();
        let img = image::open(&m).unwrap().to_rgb8();
        let count = |c: Rgb<u8>| img.pixels().filter(|p| **p == c).count();
        assert!(count(MATCH) > 20 && count(TRUE_FOOTPRINT) > 100 && count(PREDICTED) > 100);
        // Without an estimate, no blue footprint.
        map_view(&m, &[], &[], None, fp).unwrap();
        let img = image::open(&m).unwrap().to_rgb8();
        assert_eq!(img.pixels().filter(|p| **p == PREDICTED).count(), 0);

        let c = dir.path().join("c.png");
        confidence_curve(&c, &[[60.0, 10.0], [20.0, 9.0], [0.5, 5.0]], Some([0.5, 5.0])).unwrap();
        let img = image::open(&c).unwrap().to_rgb8();
        let count = |c: Rgb<u8>| img.pixels().filter(|p| **p == c).count();
        assert!(count(PREDICTED) > 200 && count(TRUTH) > 100, "{} {}", count(PREDICTED), count(TRUTH));
        confidence_curve(&c, &[[0.0, 95.0]], None).unwrap();
        let img = image::open(&c).unwrap().to_rgb8();
        assert_eq!(img.pixels().filter(|p| **p == TRUTH).count(), 0);
    }
}
