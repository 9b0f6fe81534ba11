//! SIM patches: the floor disc around a keypoint, resampled on an isotropic metric grid and
//! optionally rotated by the keypoint's angle (see the module docs of [`super`] for the exact
//! geometry).

use serde::{Deserialize, Serialize};

use super::class_map::{ClassMap, NUM_CLASSES};
use crate::calibration::PixelCalibration;
use crate::error::{LocalizeError, Result};
use crate::types::{Keypoint, RgbImageView};

/// The paper's patch radius, frame pixels (`koala.patch_radius_px`).
pub const PAPER_PATCH_RADIUS_PX: f32 = 64.0;
/// The default patch side, samples (`koala.patch_size`).
pub const DEFAULT_PATCH_SIZE: usize = 64;
/// The largest patch side [`PatchSpec::validate`] accepts, samples.
pub const MAX_PATCH_SIZE: usize = 1024;

/// What a patch holds (`koala.input`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PatchInput {
    /// 4 planes: the one-hot red, green, blue and white classes of a [`ClassMap`] (black is
    /// all zeros), bilinearly resampled, so values in [0, 1].
    Mask,
    /// 3 planes: red, green and blue of the frame / 255, bilinearly resampled.
    Rgb,
}

impl PatchInput {
    /// Planes per patch: 4 for `Mask`, 3 for `Rgb`.
    pub fn channels(self) -> usize {
        match self {
            PatchInput::Mask => NUM_CLASSES - 1,
            PatchInput::Rgb => 3,
        }
    }
}

/// How patches are cut (the SIM model's metadata says which one it needs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PatchSpec {
    /// P, the patch side in samples, 1..=1024. Default 64.
    pub size: usize,
    /// Radius of the floor disc the patch covers, in geometric-mean frame pixels: the disc has
    /// radius `radius_px · √(m_per_px_x · m_per_px_y)` metres. Default 64, > 0.
    pub radius_px: f32,
    /// Mask or RGB planes. Default mask.
    pub input: PatchInput,
    /// Rotate each patch by its keypoint's angle (`koala.rotation = ellipse`); `false` for the
    /// learned-rotation model, whose patches keep the image axes. Default true.
    pub rotate: bool,
}

impl Default for PatchSpec {
    fn default() -> Self {
        Self {
            size: DEFAULT_PATCH_SIZE,
            radius_px: PAPER_PATCH_RADIUS_PX,
            input: PatchInput::Mask,
            rotate: true,
        }
    }
}

impl PatchSpec {
    /// Checks the ranges; errors name `patch.size` or `patch.radius_px`.
    pub fn validate(&self) -> Result<()> {
        if !(1..=MAX_PATCH_SIZE).contains(&self.size) {
            return Err(LocalizeError::invalid(
                "patch.size",
                format!("must be in 1..={MAX_PATCH_SIZE}, got {}", self.size),
            ));
        }
        if !(self.radius_px.is_finite() && self.radius_px > 0.0) {
            return Err(LocalizeError::invalid(
                "patch.radius_px",
                format!("must be finite and > 0, got {}", self.radius_px),
            ));
        }
        Ok(())
    }

    /// Planes per patch.
    pub fn channels(&self) -> usize {
        self.input.channels()
    }

    /// The disc radius in metres under `cal`.
    pub fn radius_m(&self, cal: &PixelCalibration) -> f64 {
        f64::from(self.radius_px) * (cal.m_per_px_x * cal.m_per_px_y).sqrt()
    }
}

/// The image patches are cut from.
#[derive(Clone, Copy, Debug)]
pub enum PatchSource<'a> {
    /// A segmentation, for [`PatchInput::Mask`].
    Mask(&'a ClassMap),
    /// A corrected frame, for [`PatchInput::Rgb`].
    Rgb(RgbImageView<'a>),
}

impl PatchSource<'_> {
    fn input(&self) -> PatchInput {
        match self {
            PatchSource::Mask(_) => PatchInput::Mask,
            PatchSource::Rgb(_) => PatchInput::Rgb,
        }
    }

    fn size(&self) -> (u32, u32) {
        match self {
            PatchSource::Mask(m) => (m.width(), m.height()),
            PatchSource::Rgb(v) => (v.width, v.height),
        }
    }
}

/// A batch of patches, `[len, channels, size, size]` row-major (NCHW), as the SIM model's
/// `patch` input.
#[derive(Clone, Debug, PartialEq)]
pub struct Patches<T> {
    /// N, the number of patches (one per keypoint, in order).
    pub len: usize,
    /// C, planes per patch.
    pub channels: usize,
    /// P, the side.
    pub size: usize,
    /// `len · channels · size · size` values.
    pub data: Vec<T>,
}

impl<T> Patches<T> {
    /// `[N, C, P, P]`.
    pub fn shape(&self) -> [usize; 4] {
        [self.len, self.channels, self.size, self.size]
    }

    /// Patch `i`: `C · P · P` values, planes one after the other, rows top to bottom.
    pub fn get(&self, i: usize) -> &[T] {
        let n = self.channels * self.size * self.size;
        &self.data[i * n..(i + 1) * n]
    }
}

/// The metric unit direction (image-aligned frame: u along columns, v along rows, downwards)
/// of the pixel direction `(cos a, sin a)` (column, row) of an OpenCV keypoint angle `a`.
pub fn metric_direction_of_angle(angle_deg: f32, cal: &PixelCalibration) -> [f64; 2] {
    let a = f64::from(angle_deg).to_radians();
    let (u, v) = (a.cos() * cal.m_per_px_x, a.sin() * cal.m_per_px_y);
    let n = u.hypot(v);
    [u / n, v / n]
}

/// The OpenCV keypoint angle, degrees in [0, 360), of the metric direction `direction_m`
/// (image-aligned frame); the inverse of [`metric_direction_of_angle`].
pub fn angle_of_metric_direction(direction_m: [f64; 2], cal: &PixelCalibration) -> f32 {
    let a = (direction_m[1] / cal.m_per_px_y).atan2(direction_m[0] / cal.m_per_px_x).to_degrees();
    let a = a.rem_euclid(360.0) as f32;
    if a >= 360.0 { 0.0 } else { a }
}

/// Whether sample (`row`, `col`) of a `size`-sided patch lies in the disc: its centre, in
/// sample units from the patch centre, is at most `size / 2` away.
#[inline]
fn in_disc(size: usize, row: usize, col: usize) -> bool {
    let h = size as f64 / 2.0;
    let (t, s) = (row as f64 + 0.5 - h, col as f64 + 0.5 - h);
    s * s + t * t <= h * h
}

/// Where the samples of one keypoint's patch lie in the frame.
///
/// Sample (row `a`, column `b`) of a P-sided patch sits at the metric offset
/// `s · right_m + t · down_m` from the keypoint, with `s = (b + ½ − P/2) · Δ`,
/// `t = (a + ½ − P/2) · Δ` and `Δ = 2 r_m / P`, then at pixel
/// `(x + off_u / m_per_px_x, y + off_v / m_per_px_y)`. `right_m` is the metric direction of
/// the keypoint angle, and `down_m` is `right_m` turned by +90° in the image-aligned frame
/// (from +columns towards +rows), so the patch is a rotation (no mirror) of the image, and
/// row 0 lies towards `−down_m`, "up".
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PatchFrame {
    /// The keypoint, (column, row) pixels.
    pub centre_px: [f64; 2],
    /// Unit metric direction of the patch's +column axis (image-aligned frame).
    pub right_m: [f64; 2],
    /// Unit metric direction of the patch's +row axis.
    pub down_m: [f64; 2],
    /// Δ, the sample spacing along both axes, metres.
    pub spacing_m: f64,
    /// P.
    pub size: usize,
    m_per_px: [f64; 2],
}

impl PatchFrame {
    /// The frame of `keypoint`'s patch. It is rotated when `spec.rotate` and the keypoint has
    /// an angle (`angle_deg ≥ 0`; OpenCV writes −1 for none); otherwise the patch keeps the
    /// image axes (`right_m = (1, 0)`, `down_m = (0, 1)`).
    ///
    /// Errors: a non-finite position or angle (`keypoint.x_px`, …), an invalid spec, or a
    /// calibration with non-positive pixel sizes.
    pub fn new(keypoint: &Keypoint, cal: &PixelCalibration, spec: &PatchSpec) -> Result<Self> {
        spec.validate()?;
        cal.check_scales()?;
        for (field, v) in [
            ("keypoint.x_px", keypoint.x_px),
            ("keypoint.y_px", keypoint.y_px),
            ("keypoint.angle_deg", keypoint.angle_deg),
        ] {
            if !v.is_finite() {
                return Err(LocalizeError::invalid(field, format!("must be finite, got {v}")));
            }
        }
        let right_m = if spec.rotate && keypoint.angle_deg >= 0.0 {
            metric_direction_of_angle(keypoint.angle_deg, cal)
        } else {
            [1.0, 0.0]
        };
        Ok(Self {
            centre_px: [f64::from(keypoint.x_px), f64::from(keypoint.y_px)],
            right_m,
            down_m: [-right_m[1], right_m[0]],
            spacing_m: 2.0 * spec.radius_m(cal) / spec.size as f64,
            size: spec.size,
            m_per_px: [cal.m_per_px_x, cal.m_per_px_y],
        })
    }

    /// The metric offset (image-aligned frame) of sample (`row`, `col`) from the keypoint.
    pub fn offset_m(&self, row: usize, col: usize) -> [f64; 2] {
        let h = self.size as f64 / 2.0;
        let s = (col as f64 + 0.5 - h) * self.spacing_m;
        let t = (row as f64 + 0.5 - h) * self.spacing_m;
        [s * self.right_m[0] + t * self.down_m[0], s * self.right_m[1] + t * self.down_m[1]]
    }

    /// The frame pixel (column, row) sample (`row`, `col`) reads.
    pub fn sample_px(&self, row: usize, col: usize) -> [f64; 2] {
        let o = self.offset_m(row, col);
        [self.centre_px[0] + o[0] / self.m_per_px[0], self.centre_px[1] + o[1] / self.m_per_px[1]]
    }

    /// Whether sample (`row`, `col`) lies in the disc (samples outside it are 0).
    pub fn in_disc(&self, row: usize, col: usize) -> bool {
        row < self.size && col < self.size && in_disc(self.size, row, col)
    }
}

/// Bilinear weights and the clamped top-left neighbour of a sample position.
#[inline(always)]
fn bilinear(x: f32, y: f32, w: usize, h: usize) -> (i64, i64, [f32; 4]) {
    // Clamp far-away positions: everything beyond one pixel outside reads zeros anyway.
    let xf = x.floor().clamp(-2.0, w as f32 + 1.0);
    let yf = y.floor().clamp(-2.0, h as f32 + 1.0);
    let (fx, fy) = ((x - xf).clamp(0.0, 1.0), (y - yf).clamp(0.0, 1.0));
    let weights = [(1.0 - fx) * (1.0 - fy), fx * (1.0 - fy), (1.0 - fx) * fy, fx * fy];
    (xf as i64, yf as i64, weights)
}

/// The four bilinear neighbours of `(x, y)` as (pixel index, weight), with `None` for those
/// outside a `w × h` image.
#[inline(always)]
fn neighbours(x: f32, y: f32, w: usize, h: usize) -> [(Option<usize>, f32); 4] {
    let (x0, y0, wt) = bilinear(x, y, w, h);
    if x0 >= 0 && y0 >= 0 && (x0 as usize) + 1 < w && (y0 as usize) + 1 < h {
        let i = y0 as usize * w + x0 as usize;
        return [(Some(i), wt[0]), (Some(i + 1), wt[1]), (Some(i + w), wt[2]), (Some(i + w + 1), wt[3])];
    }
    let at = |dx: i64, dy: i64| {
        let (xi, yi) = (x0 + dx, y0 + dy);
        (xi >= 0 && yi >= 0 && (xi as usize) < w && (yi as usize) < h).then(|| yi as usize * w + xi as usize)
    };
    [(at(0, 0), wt[0]), (at(1, 0), wt[1]), (at(0, 1), wt[2]), (at(1, 1), wt[3])]
}

/// The top-left neighbour and the bilinear weights of `(x, y)` when all four neighbours lie
/// inside a `w × h` image.
#[inline(always)]
fn inside(x: f32, y: f32, w: usize, h: usize) -> Option<(usize, [f32; 4])> {
    let (xf, yf) = (x.floor(), y.floor());
    if !(xf >= 0.0 && yf >= 0.0 && xf + 1.0 < w as f32 && yf + 1.0 < h as f32) {
        return None;
    }
    let (fx, fy) = (x - xf, y - yf);
    let i = yf as usize * w + xf as usize;
    Some((i, [(1.0 - fx) * (1.0 - fy), fx * (1.0 - fy), (1.0 - fx) * fy, fx * fy]))
}

/// One sample of the one-hot red, green, blue, white planes; out-of-image neighbours read 0.
#[inline(always)]
fn sample_mask(classes: &[u8], w: usize, h: usize, x: f32, y: f32) -> [f32; 4] {
    // Indexed by class (black's slot 0 is dropped); classes are < 5, so `& 7` never wraps
    // and spares the bounds check.
    let mut acc = [0f32; 8];
    let mut add = |i: usize, weight: f32| acc[usize::from(classes[i]) & 7] += weight;
    match inside(x, y, w, h) {
        Some((i, wt)) => {
            add(i, wt[0]);
            add(i + 1, wt[1]);
            add(i + w, wt[2]);
            add(i + w + 1, wt[3]);
        }
        None => {
            for (i, weight) in neighbours(x, y, w, h) {
                if let Some(i) = i {
                    add(i, weight);
                }
            }
        }
    }
    [acc[1], acc[2], acc[3], acc[4]]
}

/// One sample of the RGB planes / 255; out-of-image neighbours read 0.
#[inline(always)]
fn sample_rgb(rgb: &[u8], w: usize, h: usize, x: f32, y: f32) -> [f32; 4] {
    const INV_255: f32 = 1.0 / 255.0;
    let mut sum = [0f32; 3];
    let mut add = |i: usize, weight: f32| {
        let p = &rgb[3 * i..][..3];
        sum[0] += weight * f32::from(p[0]);
        sum[1] += weight * f32::from(p[1]);
        sum[2] += weight * f32::from(p[2]);
    };
    match inside(x, y, w, h) {
        Some((i, wt)) => {
            add(i, wt[0]);
            add(i + 1, wt[1]);
            add(i + w, wt[2]);
            add(i + w + 1, wt[3]);
        }
        None => {
            for (i, weight) in neighbours(x, y, w, h) {
                if let Some(i) = i {
                    add(i, weight);
                }
            }
        }
    }
    [sum[0] * INV_255, sum[1] * INV_255, sum[2] * INV_255, 0.0]
}

/// For each row of a `size`-sided patch, the columns `lo..hi` inside the disc (an interval,
/// symmetric about the middle column).
fn disc_columns(size: usize) -> Vec<(usize, usize)> {
    (0..size)
        .map(|a| {
            let n = (0..size).filter(|&b| in_disc(size, a, b)).count();
            let lo = (size - n) / 2;
            (lo, lo + n)
        })
        .collect()
}

/// [`cut_one`] from a class map (one-hot red, green, blue, white planes): the baseline copy of
/// [`cut_mask_patch_best`].
#[inline(always)]
pub(crate) fn cut_mask_patch(
    frame: &PatchFrame,
    columns: &[(usize, usize)],
    channels: usize,
    out: &mut [f32],
    classes: &[u8],
    size: (usize, usize),
) {
    cut_one(frame, columns, channels, out, &MaskSource { classes, size })
}

/// [`cut_one`] from an RGB frame: the baseline copy of [`cut_rgb_patch_best`].
#[inline(always)]
pub(crate) fn cut_rgb_patch(
    frame: &PatchFrame,
    columns: &[(usize, usize)],
    channels: usize,
    out: &mut [f32],
    rgb: &[u8],
    size: (usize, usize),
) {
    cut_one(frame, columns, channels, out, &RgbSource { rgb, size })
}

/// Where [`cut_one`] reads its samples: a trait rather than a closure so that the sampler is
/// inlined into the AVX2 copies (a closure stays a separate baseline function).
trait Source {
    /// The four planes' values at frame position (x, y).
    fn sample(&self, x: f32, y: f32) -> [f32; 4];
}

/// A class map of `size` (width, height), sampled by [`sample_mask`].
struct MaskSource<'a> {
    classes: &'a [u8],
    size: (usize, usize),
}

impl Source for MaskSource<'_> {
    #[inline(always)]
    fn sample(&self, x: f32, y: f32) -> [f32; 4] {
        sample_mask(self.classes, self.size.0, self.size.1, x, y)
    }
}

/// An RGB frame of `size` (width, height), sampled by [`sample_rgb`].
struct RgbSource<'a> {
    rgb: &'a [u8],
    size: (usize, usize),
}

impl Source for RgbSource<'_> {
    #[inline(always)]
    fn sample(&self, x: f32, y: f32) -> [f32; 4] {
        sample_rgb(self.rgb, self.size.0, self.size.1, x, y)
    }
}

/// Fills one patch (`channels · P · P` values, already zero) from `source`; `columns` is
/// [`disc_columns`] of P.
#[inline(always)]
fn cut_one(
    frame: &PatchFrame,
    columns: &[(usize, usize)],
    channels: usize,
    out: &mut [f32],
    source: &impl Source,
) {
    let p = frame.size;
    let plane = p * p;
    // Pixel steps per patch column and per patch row, and the pixel of sample (0, 0).
    let step = |d: [f64; 2]| {
        [d[0] * frame.spacing_m / frame.m_per_px[0], d[1] * frame.spacing_m / frame.m_per_px[1]]
    };
    let (ec, er) = (step(frame.right_m), step(frame.down_m));
    let o = frame.sample_px(0, 0);
    let (ecx, ecy) = (ec[0] as f32, ec[1] as f32);
    for (a, &(lo, hi)) in columns.iter().enumerate() {
        // f32 from here: sub-millipixel error at frame coordinates below 10⁴.
        let (rx, ry) = ((o[0] + a as f64 * er[0]) as f32, (o[1] + a as f64 * er[1]) as f32);
        let row = &mut out[a * p..];
        for b in lo..hi {
            let v = source.sample(rx + b as f32 * ecx, ry + b as f32 * ecy);
            for (c, &v) in v[..channels].iter().enumerate() {
                row[c * plane + b] = v;
            }
        }
    }
}

/// Cuts one patch per keypoint, `[N, C, P, P]` f32 in the layout of the ONNX contract
/// (`docs/onnx-models.md`): values in [0, 1], zero outside the disc and where the disc leaves
/// the image (out-of-image pixels read as 0 in the bilinear sampler).
///
/// Works for any keypoints: SEG's, or SIFT's for `sift-sim` (their `angle_deg` rotates the
/// patch; −1 leaves it unrotated). See [`PatchFrame`] for the geometry.
///
/// Errors: `source` not of the kind `spec.input` names (`patch.input`), a calibration of
/// another size (`class_map.width`, `image.height`, …) or with non-positive pixel sizes, an
/// RGB view of the wrong length, an invalid spec, or a keypoint with a non-finite position or
/// angle (`keypoints[i].x_px`, …).
pub fn cut_patches(
    source: PatchSource<'_>,
    cal: &PixelCalibration,
    keypoints: &[Keypoint],
    spec: &PatchSpec,
) -> Result<Patches<f32>> {
    spec.validate()?;
    if source.input() != spec.input {
        return Err(LocalizeError::invalid(
            "patch.input",
            format!("the spec asks for {:?} patches but the source is {:?}", spec.input, source.input()),
        ));
    }
    let (w, h) = source.size();
    let what = match source {
        PatchSource::Mask(_) => "class_map",
        PatchSource::Rgb(view) => {
            let expected = super::class_map::checked_len("image.size", view.width, view.height, 3)?;
            if view.data.len() != expected {
                return Err(LocalizeError::shape("image.data.len", expected, view.data.len()));
            }
            "image"
        }
    };
    cal.check_image(w, h, what)?;
    let frames = keypoints
        .iter()
        .enumerate()
        .map(|(i, k)| {
            PatchFrame::new(k, cal, spec).map_err(|e| match e {
                LocalizeError::InvalidParameter { field, reason } if field.starts_with("keypoint.") => {
                    LocalizeError::invalid(format!("keypoints[{i}].{}", &field["keypoint.".len()..]), reason)
                }
                other => other,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let channels = spec.channels();
    let per_patch = channels * spec.size * spec.size;
    let mut data = vec![0f32; per_patch * frames.len()];
    let columns = disc_columns(spec.size);
    let (w, h) = (w as usize, h as usize);
    for (frame, out) in frames.iter().zip(data.chunks_exact_mut(per_patch.max(1))) {
        match source {
            PatchSource::Mask(map) => {
                cut_mask_patch_best(frame, &columns, channels, out, map.classes(), (w, h))
            }
            PatchSource::Rgb(view) => cut_rgb_patch_best(frame, &columns, channels, out, view.data, (w, h)),
        }
    }
    Ok(Patches { len: frames.len(), channels, size: spec.size, data })
}

/// [`cut_patches`] as bytes, `round(255 · value)`, for training-data export.
pub fn cut_patches_u8(
    source: PatchSource<'_>,
    cal: &PixelCalibration,
    keypoints: &[Keypoint],
    spec: &PatchSpec,
) -> Result<Patches<u8>> {
    let p = cut_patches(source, cal, keypoints, spec)?;
    let data = p.data.iter().map(|&v| (v * 255.0).round().clamp(0.0, 255.0) as u8).collect();
    Ok(Patches { len: p.len, channels: p.channels, size: p.size, data })
}

crate::simd::dispatched!(
    /// [`cut_mask_patch`] on the best copy for this CPU (as
    /// [`crate::sift::describe::descriptor_best`], for the bilinear sampler's floors).
    cut_mask_patch_best, cut_mask_patch_avx2, cut_mask_patch,
    (frame: &PatchFrame, columns: &[(usize, usize)], channels: usize, out: &mut [f32], classes: &[u8], size: (usize, usize))
);

crate::simd::dispatched!(
    /// [`cut_rgb_patch`] on the best copy for this CPU (as [`cut_mask_patch_best`]).
    cut_rgb_patch_best, cut_rgb_patch_avx2, cut_rgb_patch,
    (frame: &PatchFrame, columns: &[(usize, usize)], channels: usize, out: &mut [f32], rgb: &[u8], size: (usize, usize))
);

#[cfg(test)]
mod tests;
