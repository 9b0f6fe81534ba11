//! The paper's keypoint rules on colour blobs, and the ellipse orientation of each keypoint.

use serde::{Deserialize, Serialize};

use super::class_map::{CLASS_BLACK, ClassMap};
use super::components::{Component, label_components};
use super::patch::angle_of_metric_direction;
use crate::calibration::PixelCalibration;
use crate::error::{LocalizeError, Result};
use crate::types::Keypoint;

/// Paper rule 1: a blob centre must lie at least this far from every image border, pixels.
pub const PAPER_BORDER_MARGIN_PX: f64 = 64.0;
/// Paper rule 2: a blob must have more than this many pixels.
pub const PAPER_MIN_AREA_PX: u32 = 150;
/// Paper rule 3: the radius of the disc around the centre whose coloured pixels are counted,
/// pixels.
pub const PAPER_NEIGHBOURHOOD_RADIUS_PX: f64 = 64.0;
/// Paper rule 3: at least this many coloured pixels (any colour class) in that disc.
pub const PAPER_MIN_COLOURED_IN_RADIUS: u32 = 500;

/// Which colour blobs become keypoints, and how they are oriented (paper defaults).
///
/// A blob is kept when all three of the paper's rules hold:
/// 1. its centroid `(x, y)` is at least `border_margin_px` from every border, measured to the
///    outermost pixel centres: `margin ≤ x ≤ width − 1 − margin` and the same for `y`
///    (inclusive, so with the default a blob centred on column 64 is kept, on 63 dropped; a
///    disc of 64 px around a kept centre then holds only pixel centres inside the image);
/// 2. its area is strictly more than `min_area_px` ("more than 150 px");
/// 3. at least `min_coloured_in_radius` pixels of any colour class (the blob's own included)
///    have their centre within `neighbourhood_radius_px` of the centroid (inclusive
///    distance, a disc in pixel units as the paper counts pixels).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SegConfig {
    /// Rule 1 margin, pixels, ≥ 0. Default 64.
    pub border_margin_px: f64,
    /// Rule 2: the area must exceed this, pixels. Default 150.
    pub min_area_px: u32,
    /// Rule 3 disc radius, pixels, ≥ 0. Default 64.
    pub neighbourhood_radius_px: f64,
    /// Rule 3: at least this many coloured pixels in the disc. Default 500.
    pub min_coloured_in_radius: u32,
    /// Radius, in the geometric-mean pixels of [`super::PatchSpec::radius_px`], of the metric
    /// disc whose coloured pixels decide the 180° ambiguity of the orientation: the patch's
    /// upper half must hold at least as many as its lower half. Keep it equal to the patch
    /// radius. Default 64, > 0.
    pub orientation_radius_px: f64,
    /// Keep at most this many keypoints per frame, the largest blobs (ties: the earlier first
    /// pixel in raster order). The paper has no cap. Default `None`.
    pub max_keypoints: Option<usize>,
}

impl Default for SegConfig {
    fn default() -> Self {
        Self {
            border_margin_px: PAPER_BORDER_MARGIN_PX,
            min_area_px: PAPER_MIN_AREA_PX,
            neighbourhood_radius_px: PAPER_NEIGHBOURHOOD_RADIUS_PX,
            min_coloured_in_radius: PAPER_MIN_COLOURED_IN_RADIUS,
            orientation_radius_px: f64::from(super::patch::PAPER_PATCH_RADIUS_PX),
            max_keypoints: None,
        }
    }
}

impl SegConfig {
    /// Checks the ranges; errors name the field.
    pub fn validate(&self) -> Result<()> {
        let non_negative = |field: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(LocalizeError::invalid(field, format!("must be finite and ≥ 0, got {v}")))
            }
        };
        non_negative("border_margin_px", self.border_margin_px)?;
        non_negative("neighbourhood_radius_px", self.neighbourhood_radius_px)?;
        if !(self.orientation_radius_px.is_finite() && self.orientation_radius_px > 0.0) {
            return Err(LocalizeError::invalid(
                "orientation_radius_px",
                format!("must be finite and > 0, got {}", self.orientation_radius_px),
            ));
        }
        Ok(())
    }
}

/// What SEG found out about the blob behind a keypoint.
///
/// Directions are in the *image-aligned metric frame*: metres along columns (u) and along rows
/// (v, downwards), so that an angle is measured from +columns towards +rows, the sense of
/// OpenCV's keypoint angles; on square pixels it is the pixel angle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Blob {
    /// Colour class, 1..=4 (red, green, blue, white).
    pub class: u8,
    /// Number of pixels.
    pub area_px: u32,
    /// (column, row) of the first pixel in raster order.
    pub first_px: [u32; 2],
    /// Centroid (column, row), pixels: the keypoint position.
    pub centroid_px: [f64; 2],
    /// Major axis of the ellipse with the blob's second moments (of the pixel squares, i.e.
    /// the centre moments plus 1/12 px² per axis), full length 4√λ₁, metres.
    pub major_axis_m: f64,
    /// Minor axis, full length 4√λ₂, metres.
    pub minor_axis_m: f64,
    /// Direction of the major axis towards the side with more coloured pixels (the patch's
    /// "up"), in the image-aligned metric frame, degrees in [0, 360).
    pub up_angle_deg: f64,
    /// Whether the 180° rule turned the moment-derived axis, whose angle lies in (−90°, 90°].
    pub flipped: bool,
    /// Coloured pixels in the rule-3 disc.
    pub coloured_in_radius: u32,
    /// Coloured pixels of the orientation disc in the upper (up) half.
    pub coloured_upper: u32,
    /// Coloured pixels of the orientation disc in the lower half.
    pub coloured_lower: u32,
}

/// The keypoints of one frame and, in the same order, their blobs.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct SegDetections {
    /// The keypoints, in raster order of their blob's first pixel. `x_px`, `y_px`: the
    /// centroid; `size_px`: the blob's equivalent-circle diameter 2√(area/π); `response`: the
    /// area in pixels; `octave`: 0; `angle_deg`: see [`detect_blobs`].
    pub keypoints: Vec<Keypoint>,
    /// The blob of each keypoint.
    pub blobs: Vec<Blob>,
}

/// Per-row prefix sums of the coloured (non-black) pixels of a map.
pub(crate) struct ColouredPrefix {
    width: usize,
    height: usize,
    /// `(width + 1)` entries per row: coloured pixels left of each column.
    sums: Vec<u32>,
}

impl ColouredPrefix {
    pub(crate) fn new(map: &ClassMap) -> Self {
        let (width, height) = (map.width() as usize, map.height() as usize);
        let mut sums = vec![0u32; (width + 1) * height];
        for (row, out) in map.classes().chunks_exact(width.max(1)).zip(sums.chunks_exact_mut(width + 1)) {
            let mut acc = 0;
            for (c, o) in row.iter().zip(out[1..].iter_mut()) {
                acc += u32::from(*c != CLASS_BLACK);
                *o = acc;
            }
        }
        Self { width, height, sums }
    }

    /// Coloured pixels of row `y` in columns `xa..=xb` (clipped to the image).
    #[inline]
    fn row(&self, y: i64, xa: i64, xb: i64) -> u32 {
        let xa = xa.max(0);
        let xb = xb.min(self.width as i64 - 1);
        if y < 0 || y >= self.height as i64 || xa > xb {
            return 0;
        }
        let r = &self.sums[y as usize * (self.width + 1)..];
        r[xb as usize + 1] - r[xa as usize]
    }

    /// Coloured pixels whose centre lies within `radius_px` of `centre` (inclusive).
    pub(crate) fn disc(&self, centre: [f64; 2], radius_px: f64) -> u32 {
        let [cx, cy] = centre;
        let (y0, y1) = ((cy - radius_px).ceil() as i64, (cy + radius_px).floor() as i64);
        let mut n = 0;
        for y in y0.max(0)..=y1.min(self.height as i64 - 1) {
            let dy = y as f64 - cy;
            let h2 = radius_px * radius_px - dy * dy;
            if h2 < 0.0 {
                continue;
            }
            let h = h2.sqrt();
            n += self.row(y, (cx - h).ceil() as i64, (cx + h).floor() as i64);
        }
        n
    }

    /// Coloured pixels of the metric disc of radius `radius_m` around `centre` on either side
    /// of the line through it perpendicular to the metric unit vector `dir`: (on the `dir`
    /// side, on the other side); pixels on the line count for neither.
    pub(crate) fn halves(
        &self,
        centre: [f64; 2],
        radius_m: f64,
        dir: [f64; 2],
        sx: f64,
        sy: f64,
    ) -> (u32, u32) {
        let [cx, cy] = centre;
        let ry = radius_m / sy;
        let (y0, y1) = ((cy - ry).ceil() as i64, (cy + ry).floor() as i64);
        let (mut pos, mut neg) = (0, 0);
        // Keep the line crossing finite when it falls far outside the row.
        let clamp = |v: f64| v.clamp(-1e9, 1e9);
        for y in y0.max(0)..=y1.min(self.height as i64 - 1) {
            let v = (y as f64 - cy) * sy;
            let h2 = radius_m * radius_m - v * v;
            if h2 < 0.0 {
                continue;
            }
            let hx = h2.sqrt() / sx;
            let (xa, xb) = ((cx - hx).ceil() as i64, (cx + hx).floor() as i64);
            if dir[0] == 0.0 {
                let side = v * dir[1];
                if side > 0.0 {
                    pos += self.row(y, xa, xb);
                } else if side < 0.0 {
                    neg += self.row(y, xa, xb);
                }
                continue;
            }
            // dot(x) = (x − cx)·sx·dir_u + v·dir_v is zero at x*.
            let x_star = clamp(cx - v * dir[1] / (sx * dir[0]));
            let above = (x_star.floor() as i64 + 1, xb); // x > x*
            let below = (xa, x_star.ceil() as i64 - 1); // x < x*
            let (p, q) = if dir[0] > 0.0 { (above, below) } else { (below, above) };
            pos += self.row(y, p.0.max(xa), p.1.min(xb));
            neg += self.row(y, q.0.max(xa), q.1.min(xb));
        }
        (pos, neg)
    }
}

/// Central second moments of a component in the image-aligned metric frame, m²:
/// (μ_uu, μ_uv, μ_vv), including the 1/12 px² of each pixel square.
fn metric_moments(c: &Component, sx: f64, sy: f64) -> (f64, f64, f64) {
    const PIXEL_SQUARE_VARIANCE: f64 = 1.0 / 12.0;
    (
        (c.mu20_px2 + PIXEL_SQUARE_VARIANCE) * sx * sx,
        c.mu11_px2 * sx * sy,
        (c.mu02_px2 + PIXEL_SQUARE_VARIANCE) * sy * sy,
    )
}

/// Finds the SEG keypoints of a segmented frame: colour blobs (8-connected, one class, see
/// [`label_components`]) that pass the paper's three rules ([`SegConfig`]), each oriented by
/// its ellipse.
///
/// Orientation: the major axis of the blob's moment ellipse is computed in metric space (the
/// pixel moments scaled by `m_per_px_x` and `m_per_px_y`, since pixels are anisotropic), as an
/// angle in (−90°, 90°]. Then the paper's rule: of the two directions along the axis, "up" is
/// the one whose half of the metric disc of radius `orientation_radius_px · √(m_per_px_x ·
/// m_per_px_y)` (the patch's disc) holds more coloured pixels; on a tie the (−90°, 90°] one.
/// A rotation-normalised patch ([`super::cut_patches`]) puts "up" at its row 0, so the major
/// axis runs along the patch's vertical and its upper half holds more colour.
///
/// `Keypoint::angle_deg` is in OpenCV's convention: the pixel direction `(cos a, sin a)`
/// (column, row) is the patch's +column axis, as SIFT's descriptor grid puts its keypoint
/// direction; here that is "up" turned 90° clockwise on screen (right of up), converted from
/// metres to pixels ([`angle_of_metric_direction`]). A blob whose "up" is the image's up thus
/// has angle 0, and SIFT can describe SEG keypoints in the same frame.
///
/// Errors: a calibration whose size differs from the map's or whose pixel sizes are not
/// finite and positive, or an invalid config.
pub fn detect_blobs(map: &ClassMap, cal: &PixelCalibration, config: &SegConfig) -> Result<SegDetections> {
    config.validate()?;
    cal.check_image(map.width(), map.height(), "class_map")?;
    let (sx, sy) = (cal.m_per_px_x, cal.m_per_px_y);
    let (w, h) = (f64::from(map.width()), f64::from(map.height()));
    let labelled = label_components(map);
    let prefix = ColouredPrefix::new(map);
    let m = config.border_margin_px;
    let radius_m = config.orientation_radius_px * (sx * sy).sqrt();
    let mut found: Vec<(Keypoint, Blob)> = Vec::new();
    for c in &labelled.components {
        let [cx, cy] = c.centroid_px;
        if c.area_px <= config.min_area_px || cx < m || cy < m || cx > w - 1.0 - m || cy > h - 1.0 - m {
            continue;
        }
        let coloured = prefix.disc(c.centroid_px, config.neighbourhood_radius_px);
        if coloured < config.min_coloured_in_radius {
            continue;
        }
        let (a, b, d) = metric_moments(c, sx, sy);
        let theta = 0.5 * (2.0 * b).atan2(a - d);
        let half_diff = (0.25 * (a - d) * (a - d) + b * b).sqrt();
        let (l1, l2) = (0.5 * (a + d) + half_diff, (0.5 * (a + d) - half_diff).max(0.0));
        let mut up = [theta.cos(), theta.sin()];
        let (mut upper, mut lower) = prefix.halves(c.centroid_px, radius_m, up, sx, sy);
        let flipped = lower > upper;
        if flipped {
            up = [-up[0], -up[1]];
            std::mem::swap(&mut upper, &mut lower);
        }
        let up_angle_deg = up[1].atan2(up[0]).to_degrees().rem_euclid(360.0);
        // The patch's +column axis: "up" turned by +90° in the (u, v-down) frame.
        let right = [-up[1], up[0]];
        let keypoint = Keypoint {
            x_px: cx as f32,
            y_px: cy as f32,
            size_px: (2.0 * (f64::from(c.area_px) / std::f64::consts::PI).sqrt()) as f32,
            angle_deg: angle_of_metric_direction(right, cal),
            response: c.area_px as f32,
            octave: 0,
        };
        let blob = Blob {
            class: c.class,
            area_px: c.area_px,
            first_px: c.first_px,
            centroid_px: c.centroid_px,
            major_axis_m: 4.0 * l1.sqrt(),
            minor_axis_m: 4.0 * l2.sqrt(),
            up_angle_deg: if up_angle_deg >= 360.0 { 0.0 } else { up_angle_deg },
            flipped,
            coloured_in_radius: coloured,
            coloured_upper: upper,
            coloured_lower: lower,
        };
        found.push((keypoint, blob));
    }
    if let Some(cap) = config.max_keypoints
        && found.len() > cap
    {
        // Largest first; the stable sort keeps raster order among equal areas.
        found.sort_by_key(|(_, b)| std::cmp::Reverse(b.area_px));
        found.truncate(cap);
        found.sort_by_key(|(_, b)| (b.first_px[1], b.first_px[0]));
    }
    let (keypoints, blobs) = found.into_iter().unzip();
    Ok(SegDetections { keypoints, blobs })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn cal(width: u32, height: u32, sx: f64, sy: f64) -> PixelCalibration {
        PixelCalibration {
            width_px: width,
            height_px: height,
            cx_px: f64::from(width) / 2.0 - 0.5,
            cy_px: f64::from(height) / 2.0 - 0.5,
            m_per_px_x: sx,
            m_per_px_y: sy,
        }
    }

    /// A canvas of black pixels with rectangle painting.
    struct Canvas {
        w: u32,
        h: u32,
        classes: Vec<u8>,
    }

    impl Canvas {
        fn new(w: u32, h: u32) -> Self {
            Self { w, h, classes: vec![0; (w * h) as usize] }
        }
        /// Paints columns `x0..x0 + cols`, rows `y0..y0 + rows`.
        fn rect(&mut self, x0: u32, y0: u32, cols: u32, rows: u32, class: u8) -> &mut Self {
            for y in y0..y0 + rows {
                for x in x0..x0 + cols {
                    self.classes[(y * self.w + x) as usize] = class;
                }
            }
            self
        }
        fn map(&self) -> ClassMap {
            ClassMap::new(self.w, self.h, self.classes.clone()).unwrap()
        }
    }

    /// Only the rule under test is active.
    fn only(rule: &str) -> SegConfig {
        let paper = SegConfig::default();
        SegConfig {
            border_margin_px: if rule == "border" { paper.border_margin_px } else { 0.0 },
            min_area_px: if rule == "area" { paper.min_area_px } else { 0 },
            min_coloured_in_radius: if rule == "coloured" { paper.min_coloured_in_radius } else { 0 },
            ..paper
        }
    }

    fn centres(d: &SegDetections) -> Vec<[f64; 2]> {
        d.blobs.iter().map(|b| b.centroid_px).collect()
    }

    #[test]
    fn defaults_are_the_papers() {
        let c = SegConfig::default();
        assert_eq!(
            (c.border_margin_px, c.min_area_px, c.neighbourhood_radius_px, c.min_coloured_in_radius),
            (64.0, 150, 64.0, 500)
        );
        assert_eq!((c.orientation_radius_px, c.max_keypoints), (64.0, None));
        let back: SegConfig = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
        assert!(serde_json::from_str::<SegConfig>(r#"{"min_area": 3}"#).is_err());
    }

    #[test]
    fn border_rule_keeps_64_and_drops_63() {
        // 5×5 squares (centre = middle pixel) on a 300×200 map: centres at 63/64 from each
        // border.
        let (w, h) = (300u32, 200u32);
        let mut cv = Canvas::new(w, h);
        let centres_px = [
            (63, 100),
            (64, 80),
            (120, 63),
            (180, 64),
            (w - 1 - 63, 110),
            (w - 1 - 64, 70),
            (140, h - 1 - 63),
            (200, h - 1 - 64),
        ];
        for &(x, y) in &centres_px {
            cv.rect(x - 2, y - 2, 5, 5, 1);
        }
        let d = detect_blobs(&cv.map(), &cal(w, h, 1e-4, 1e-4), &only("border")).unwrap();
        let mut got = centres(&d);
        got.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let mut want: Vec<[f64; 2]> = [(64, 80), (180, 64), (w - 1 - 64, 70), (200, h - 1 - 64)]
            .iter()
            .map(|&(x, y)| [f64::from(x), f64::from(y)])
            .collect();
        want.sort_by(|a, b| a.partial_cmp(b).unwrap());
        assert_eq!(got, want);
    }

    #[test]
    fn area_rule_drops_150_and_keeps_151() {
        let mut cv = Canvas::new(200, 100);
        cv.rect(20, 20, 10, 15, 2); // 150 px
        cv.rect(100, 20, 10, 15, 3).rect(110, 20, 1, 1, 3); // 151 px
        let d = detect_blobs(&cv.map(), &cal(200, 100, 1e-4, 1e-4), &only("area")).unwrap();
        assert_eq!(d.blobs.len(), 1);
        assert_eq!((d.blobs[0].class, d.blobs[0].area_px), (3, 151));
        assert_eq!(d.keypoints[0].response, 151.0);
    }

    #[test]
    fn coloured_rule_needs_500_in_the_disc() {
        // A 10×20 blob (200 px) with its centroid at (99.5, 99.5).
        // Neighbours well inside the 64 px disc bring the count to 499 or 500; a large block
        // just outside it (nearest pixel centre 65 px away) must not count.
        for (extra, kept) in [((13, 23), false), ((15, 20), true)] {
            let mut cv = Canvas::new(400, 300);
            cv.rect(95, 90, 10, 20, 1); // centroid (99.5, 99.5)
            cv.rect(120, 80, extra.0, extra.1, 4);
            // Outside: columns ≥ 99.5 + 65 on rows around the centre.
            cv.rect(165, 60, 40, 80, 2);
            let d = detect_blobs(&cv.map(), &cal(400, 300, 1e-4, 1e-4), &only("coloured")).unwrap();
            let blob = d.blobs.iter().find(|b| b.class == 1);
            assert_eq!(blob.is_some(), kept, "neighbour {extra:?}");
            if let Some(b) = blob {
                assert_eq!(b.coloured_in_radius, 500);
            }
        }
    }

    #[test]
    fn disc_and_halves_match_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let (w, h) = (90u32, 70u32);
        let classes =
            (0..w * h).map(|_| if rng.random_bool(0.4) { rng.random_range(1..=4) } else { 0 }).collect();
        let map = ClassMap::new(w, h, classes).unwrap();
        let p = ColouredPrefix::new(&map);
        let (sx, sy): (f64, f64) = (0.0495 / 632.0, 0.028 / 480.0);
        for _ in 0..200 {
            let c = [rng.random_range(-10.0..100.0), rng.random_range(-10.0..80.0)];
            let r: f64 = rng.random_range(0.0..50.0);
            let t: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let dir = if rng.random_bool(0.1) { [0.0, 1.0] } else { [t.cos(), t.sin()] };
            let rm = r * (sx * sy).sqrt();
            let (mut disc, mut pos, mut neg) = (0, 0, 0);
            for y in 0..h {
                for x in 0..w {
                    if map.get(x, y).unwrap() == 0 {
                        continue;
                    }
                    let (dx, dy) = (f64::from(x) - c[0], f64::from(y) - c[1]);
                    disc += u32::from(dx * dx + dy * dy <= r * r);
                    let (u, v) = (dx * sx, dy * sy);
                    if u * u + v * v <= rm * rm {
                        let dot = u * dir[0] + v * dir[1];
                        pos += u32::from(dot > 0.0);
                        neg += u32::from(dot < 0.0);
                    }
                }
            }
            assert_eq!(p.disc(c, r), disc, "disc {c:?} {r}");
            assert_eq!(p.halves(c, rm, dir, sx, sy), (pos, neg), "halves {c:?} {r} {dir:?}");
        }
    }

    #[test]
    fn cap_keeps_the_largest_in_raster_order() {
        let mut cv = Canvas::new(200, 100);
        cv.rect(10, 10, 5, 5, 1).rect(40, 10, 6, 6, 2).rect(80, 5, 4, 4, 3).rect(120, 50, 7, 7, 4);
        let config = SegConfig { max_keypoints: Some(2), ..only("none") };
        let d = detect_blobs(&cv.map(), &cal(200, 100, 1e-4, 1e-4), &config).unwrap();
        let areas: Vec<u32> = d.blobs.iter().map(|b| b.area_px).collect();
        assert_eq!(areas, vec![36, 49]);
        let all = detect_blobs(&cv.map(), &cal(200, 100, 1e-4, 1e-4), &only("none")).unwrap();
        assert_eq!(all.blobs.iter().map(|b| b.area_px).collect::<Vec<_>>(), vec![16, 25, 36, 49]);
    }

    #[test]
    fn bad_inputs_are_errors() {
        let map = Canvas::new(20, 10).map();
        let e = detect_blobs(&map, &cal(21, 10, 1e-4, 1e-4), &SegConfig::default()).unwrap_err();
        assert_eq!(e, LocalizeError::shape("class_map.width", 21, 20));
        let e = detect_blobs(&map, &cal(20, 10, 0.0, 1e-4), &SegConfig::default()).unwrap_err();
        assert!(e.to_string().contains("calibration.m_per_px_x"), "{e}");
        let config = SegConfig { border_margin_px: f64::NAN, ..SegConfig::default() };
        let e = detect_blobs(&map, &cal(20, 10, 1e-4, 1e-4), &config).unwrap_err();
        assert!(e.to_string().contains("border_margin_px"), "{e}");
        let config = SegConfig { orientation_radius_px: 0.0, ..SegConfig::default() };
        assert!(detect_blobs(&map, &cal(20, 10, 1e-4, 1e-4), &config).is_err());
        let empty = ClassMap::new(0, 0, vec![]).unwrap();
        let d = detect_blobs(&empty, &cal(0, 0, 1e-4, 1e-4), &SegConfig::default());
        assert_eq!(d.map(|d| d.keypoints.len()), Ok(0));
    }
}
