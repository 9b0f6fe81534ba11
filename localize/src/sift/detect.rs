//! Scale-space extrema: the DoG pyramid, 26-neighbour extrema, sub-pixel refinement with the
//! contrast and edge tests, and the orientation histogram (OpenCV 4.x `findScaleSpaceExtrema`).

use super::fast_atan2_deg;
use super::pyramid::{GaussianPyramid, Plane};
use crate::Keypoint;

/// Keypoints closer than this to an octave image's border are ignored (`SIFT_IMG_BORDER`).
pub(crate) const IMAGE_BORDER_PX: usize = 5;
/// Sub-pixel refinement steps before a candidate is dropped (`SIFT_MAX_INTERP_STEPS`).
const MAX_INTERP_STEPS: usize = 5;
/// Orientation histogram bins (`SIFT_ORI_HIST_BINS`).
pub(crate) const ORI_HIST_BINS: usize = 36;
/// Orientation window sigma, in keypoint scales (`SIFT_ORI_SIG_FCTR`).
const ORI_SIGMA_FACTOR: f32 = 1.5;
/// Orientation window radius, in keypoint scales (`SIFT_ORI_RADIUS` = 3 · 1.5).
const ORI_RADIUS_FACTOR: f32 = 3.0 * ORI_SIGMA_FACTOR;
/// Secondary orientation peaks at least this fraction of the highest make extra keypoints.
const ORI_PEAK_RATIO: f32 = 0.8;
/// The DoG values are on the 0–255 scale; the refinement works on 0–1.
const IMG_SCALE: f32 = 1.0 / 255.0;

/// Parameters of the detection stage, in the units OpenCV's code uses.
pub(crate) struct DetectParams {
    pub n_layers: usize,
    pub contrast_threshold: f32,
    pub edge_threshold: f32,
    pub sigma: f32,
}

/// Finds all oriented keypoints of the pyramid. Coordinates, sizes and `octave` are those of
/// OpenCV before its final rescaling: pixels of the pyramid's base image, and `octave` packs
/// the octave index from 0 (base image) plus layer and sub-layer offset. The baseline copy of
/// [`find_keypoints_best`].
#[inline(always)]
pub(crate) fn find_keypoints(pyr: &GaussianPyramid, p: &DetectParams, out: &mut Vec<Keypoint>) {
    let n_layers = p.n_layers;
    // cvFloor(0.5 · contrastThreshold / nOctaveLayers · 255).
    let threshold = (0.5 * f64::from(p.contrast_threshold) / n_layers as f64 * 255.0).floor() as f32;
    let mut hist = [0f32; ORI_HIST_BINS];
    let mut scan = ScanScratch::default();
    let mut candidates: Vec<usize> = Vec::new();
    for (o, gauss) in pyr.octaves.iter().enumerate() {
        let (w, h) = (gauss[0].width, gauss[0].height);
        if w <= 2 * IMAGE_BORDER_PX || h <= 2 * IMAGE_BORDER_PX {
            continue;
        }
        for layer in 1..=n_layers {
            let layers =
                [&gauss[layer - 1].data, &gauss[layer].data, &gauss[layer + 1].data, &gauss[layer + 2].data];
            for r in IMAGE_BORDER_PX..h - IMAGE_BORDER_PX {
                candidates.clear();
                row_candidates(layers, w, r, threshold, &mut scan, &mut candidates);
                for &c in &candidates {
                    let Some((kpt, layer1, r1, c1)) = refine(gauss, o, layer, r, c, p) else {
                        continue;
                    };
                    let scl_octv = kpt.size_px * 0.5 / (1u32 << o) as f32;
                    let omax = orientation_hist(
                        &gauss[layer1],
                        c1,
                        r1,
                        round_ties_even_i32(ORI_RADIUS_FACTOR * scl_octv),
                        ORI_SIGMA_FACTOR * scl_octv,
                        &mut hist,
                    );
                    let mag_thr = omax * ORI_PEAK_RATIO;
                    let n = ORI_HIST_BINS;
                    for j in 0..n {
                        let l = if j > 0 { j - 1 } else { n - 1 };
                        let r2 = if j < n - 1 { j + 1 } else { 0 };
                        if hist[j] > hist[l] && hist[j] > hist[r2] && hist[j] >= mag_thr {
                            let mut bin =
                                j as f32 + 0.5 * (hist[l] - hist[r2]) / (hist[l] - 2.0 * hist[j] + hist[r2]);
                            if bin < 0.0 {
                                bin += n as f32;
                            } else if bin >= n as f32 {
                                bin -= n as f32;
                            }
                            let mut angle = 360.0 - (360.0 / n as f32) * bin;
                            if (angle - 360.0).abs() < f32::EPSILON {
                                angle = 0.0;
                            }
                            out.push(Keypoint { angle_deg: angle, ..kpt });
                        }
                    }
                }
            }
        }
    }
}

#[inline]
pub(crate) fn round_ties_even_i32(v: f32) -> i32 {
    v.round_ties_even() as i32
}

/// Row buffers of [`row_candidates`].
#[derive(Default)]
struct ScanScratch {
    dog_rows: [Vec<f32>; 3],
    col_max: Vec<f32>,
    col_min: Vec<f32>,
    flags: Vec<u8>,
}

/// Pushes the columns of row `r` of the middle DoG layer whose value is beyond `threshold` in
/// magnitude and ≥ (or ≤, when negative) all 26 neighbours, as OpenCV's test. DoG layer `l` is
/// Gaussian `l + 1` minus Gaussian `l`, formed on the fly. First a branch-free pass keeps the
/// extrema of the 3×3 block in the middle layer (a value is ≥ its neighbours exactly when it is
/// ≥ the block's maximum, itself included); the few left are checked against the 18 neighbours
/// in the layers below and above. Inlined, so that it runs on the AVX2 copy of
/// [`find_keypoints`] where the CPU has it.
#[inline(always)]
fn row_candidates(
    layers: [&Vec<f32>; 4],
    w: usize,
    r: usize,
    threshold: f32,
    scratch: &mut ScanScratch,
    out: &mut Vec<usize>,
) {
    let max = |a: f32, b: f32| if a > b { a } else { b };
    let min = |a: f32, b: f32| if a < b { a } else { b };
    // Columns border−1 ..= w−border.
    let (c0, c1) = (IMAGE_BORDER_PX - 1, w - IMAGE_BORDER_PX + 1);
    let n = c1 - c0;
    let ScanScratch { dog_rows, col_max, col_min, flags } = scratch;
    for (k, d) in dog_rows.iter_mut().enumerate() {
        let y = r + k - 1;
        let (hi, lo) = (&layers[2][y * w + c0..y * w + c1], &layers[1][y * w + c0..y * w + c1]);
        d.clear();
        d.extend(hi.iter().zip(lo).map(|(&a, &b)| a - b));
    }
    col_max.resize(n, 0.0);
    col_min.resize(n, 0.0);
    let [d0, d1, d2] = &*dog_rows;
    for ((((m, q), &a), &b), &c) in col_max.iter_mut().zip(col_min.iter_mut()).zip(d0).zip(d1).zip(d2) {
        *m = max(max(a, b), c);
        *q = min(min(a, b), c);
    }
    let centre = &d1[1..n - 1];
    let (l, mid, rt) = (&col_max[..n - 2], &col_max[1..n - 1], &col_max[2..]);
    let (ln, midn, rtn) = (&col_min[..n - 2], &col_min[1..n - 1], &col_min[2..]);
    // 1 = 3×3 maximum, 2 = 3×3 minimum, 0 = neither; branch-free so that it vectorises.
    flags.clear();
    flags.resize(n - 2, 0);
    let it = centre.iter().zip(l.iter().zip(mid).zip(rt)).zip(ln.iter().zip(midn).zip(rtn));
    for (fl, (&v, ((&a, &b), &c))) in flags.iter_mut().zip(it.clone().map(|(p, _)| p)) {
        *fl = u8::from((v > threshold) & (v >= max(max(a, b), c)));
    }
    for (fl, (&v, ((&e, &f), &g))) in flags.iter_mut().zip(it.map(|(p, q)| (p.0, q))) {
        *fl |= u8::from((v < -threshold) & (v <= min(min(e, f), g))) << 1;
    }
    for (i, &fl) in flags.iter().enumerate() {
        if fl == 0 {
            continue;
        }
        let (v, is_max, is_min) = (centre[i], fl == 1, fl == 2);
        // The 18 neighbours in DoG layers 0 and 2.
        let col = c0 + 1 + i;
        let dog = |l: usize, y: usize, x: usize| layers[l + 1][y * w + x] - layers[l][y * w + x];
        let mut ok = true;
        'outer: for l in [0usize, 2] {
            for y in r - 1..=r + 1 {
                for x in col - 1..=col + 1 {
                    let u = dog(l, y, x);
                    if (is_max && v < u) || (is_min && v > u) {
                        ok = false;
                        break 'outer;
                    }
                }
            }
        }
        if ok {
            out.push(col);
        }
    }
}

/// Solves the 3×3 system by Cramer's rule, as OpenCV's `Matx33f::solve` does (zeros when
/// singular).
fn solve3(a: [[f32; 3]; 3], b: [f32; 3]) -> [f32; 3] {
    let det = a[0][0] * (a[1][1] * a[2][2] - a[2][1] * a[1][2])
        - a[0][1] * (a[1][0] * a[2][2] - a[2][0] * a[1][2])
        + a[0][2] * (a[1][0] * a[2][1] - a[2][0] * a[1][1]);
    if det == 0.0 {
        return [0.0; 3];
    }
    let d = 1.0 / det;
    [
        d * (b[0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1]) - a[0][1] * (b[1] * a[2][2] - a[1][2] * b[2])
            + a[0][2] * (b[1] * a[2][1] - a[1][1] * b[2])),
        d * (a[0][0] * (b[1] * a[2][2] - a[1][2] * b[2]) - b[0] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
            + a[0][2] * (a[1][0] * b[2] - b[1] * a[2][0])),
        d * (a[0][0] * (a[1][1] * b[2] - b[1] * a[2][1]) - a[0][1] * (a[1][0] * b[2] - b[1] * a[2][0])
            + b[0] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])),
    ]
}

/// Gradient (0–1 scale) and Hessian of the DoG at `(layer, r, c)`.
fn derivatives(gauss: &[Plane], layer: usize, r: usize, c: usize) -> ([f32; 3], [[f32; 3]; 3], f32) {
    let deriv_scale = IMG_SCALE * 0.5;
    let second_deriv_scale = IMG_SCALE;
    let cross_deriv_scale = IMG_SCALE * 0.25;
    // DoG layer l at (rr, cc) = Gaussian l+1 − Gaussian l.
    let (img, prev, next) = (layer, layer - 1, layer + 1);
    let at = |l: usize, rr: usize, cc: usize| gauss[l + 1].at(cc, rr) - gauss[l].at(cc, rr);
    let v = at(img, r, c);
    let d_d = [
        (at(img, r, c + 1) - at(img, r, c - 1)) * deriv_scale,
        (at(img, r + 1, c) - at(img, r - 1, c)) * deriv_scale,
        (at(next, r, c) - at(prev, r, c)) * deriv_scale,
    ];
    let v2 = v * 2.0;
    let dxx = (at(img, r, c + 1) + at(img, r, c - 1) - v2) * second_deriv_scale;
    let dyy = (at(img, r + 1, c) + at(img, r - 1, c) - v2) * second_deriv_scale;
    let dss = (at(next, r, c) + at(prev, r, c) - v2) * second_deriv_scale;
    let dxy = (at(img, r + 1, c + 1) - at(img, r + 1, c - 1) - at(img, r - 1, c + 1) + at(img, r - 1, c - 1))
        * cross_deriv_scale;
    let dxs = (at(next, r, c + 1) - at(next, r, c - 1) - at(prev, r, c + 1) + at(prev, r, c - 1))
        * cross_deriv_scale;
    let dys = (at(next, r + 1, c) - at(next, r - 1, c) - at(prev, r + 1, c) + at(prev, r - 1, c))
        * cross_deriv_scale;
    (d_d, [[dxx, dxy, dxs], [dxy, dyy, dys], [dxs, dys, dss]], v)
}

/// OpenCV's `adjustLocalExtrema`: up to five Newton steps, then the contrast and edge tests.
/// Returns the keypoint (base-image pixels) and the final layer, row and column.
fn refine(
    gauss: &[Plane],
    octave: usize,
    layer0: usize,
    r0: usize,
    c0: usize,
    p: &DetectParams,
) -> Option<(Keypoint, usize, i32, i32)> {
    let n_layers = p.n_layers as i64;
    let (w, h) = (gauss[0].width as i64, gauss[0].height as i64);
    let border = IMAGE_BORDER_PX as i64;
    let (mut layer, mut r, mut c) = (layer0 as i64, r0 as i64, c0 as i64);
    let (mut xi, mut xr, mut xc) = (0f32, 0f32, 0f32);
    let mut converged = false;
    for _ in 0..MAX_INTERP_STEPS {
        let (d_d, hess, _) = derivatives(gauss, layer as usize, r as usize, c as usize);
        let x = solve3(hess, d_d);
        xi = -x[2];
        xr = -x[1];
        xc = -x[0];
        if xi.abs() < 0.5 && xr.abs() < 0.5 && xc.abs() < 0.5 {
            converged = true;
            break;
        }
        let big = (i32::MAX / 3) as f32;
        if xi.abs() > big || xr.abs() > big || xc.abs() > big {
            return None;
        }
        c += i64::from(round_ties_even_i32(xc));
        r += i64::from(round_ties_even_i32(xr));
        layer += i64::from(round_ties_even_i32(xi));
        if layer < 1 || layer > n_layers || c < border || c >= w - border || r < border || r >= h - border {
            return None;
        }
    }
    if !converged {
        return None;
    }
    let (lu, ru, cu) = (layer as usize, r as usize, c as usize);
    let (d_d, hess, v) = derivatives(gauss, lu, ru, cu);
    let t = d_d[0] * xc + d_d[1] * xr + d_d[2] * xi;
    let contr = v * IMG_SCALE + t * 0.5;
    if contr.abs() * (p.n_layers as f32) < p.contrast_threshold {
        return None;
    }
    let (dxx, dyy, dxy) = (hess[0][0], hess[1][1], hess[0][1]);
    let tr = dxx + dyy;
    let det = dxx * dyy - dxy * dxy;
    let e = p.edge_threshold;
    if det <= 0.0 || tr * tr * e >= (e + 1.0) * (e + 1.0) * det {
        return None;
    }
    let scale = (1u32 << octave) as f32;
    let sub_layer = ((f64::from(xi) + 0.5) * 255.0).round_ties_even() as i32;
    let kpt = Keypoint {
        x_px: (c as f32 + xc) * scale,
        y_px: (r as f32 + xr) * scale,
        size_px: p.sigma * 2f32.powf((layer as f32 + xi) / p.n_layers as f32) * scale * 2.0,
        angle_deg: -1.0,
        response: contr.abs(),
        octave: octave as i32 + ((layer as i32) << 8) + (sub_layer << 16),
    };
    Some((kpt, lu, r as i32, c as i32))
}

/// OpenCV's `calcOrientationHist`: a Gaussian-weighted 36-bin histogram of gradient
/// directions around `(cx, cy)`, smoothed with the (1 4 6 4 1)/16 kernel. Returns its maximum.
fn orientation_hist(
    img: &Plane,
    cx: i32,
    cy: i32,
    radius: i32,
    sigma: f32,
    hist: &mut [f32; ORI_HIST_BINS],
) -> f32 {
    const N: usize = ORI_HIST_BINS;
    let expf_scale = -1.0 / (2.0 * sigma * sigma);
    let mut temp = [0f32; N + 4];
    let (rows, cols) = (img.height as i32, img.width as i32);
    let w = img.width;
    for i in -radius..=radius {
        let y = cy + i;
        if y <= 0 || y >= rows - 1 {
            continue;
        }
        let yu = y as usize;
        for j in -radius..=radius {
            let x = cx + j;
            if x <= 0 || x >= cols - 1 {
                continue;
            }
            let xu = x as usize;
            let dx = img.data[yu * w + xu + 1] - img.data[yu * w + xu - 1];
            let dy = img.data[(yu - 1) * w + xu] - img.data[(yu + 1) * w + xu];
            let weight = (((i * i + j * j) as f32) * expf_scale).exp();
            let ori = fast_atan2_deg(dy, dx);
            let mag = (dx * dx + dy * dy).sqrt();
            let mut bin = round_ties_even_i32((N as f32 / 360.0) * ori);
            if bin >= N as i32 {
                bin -= N as i32;
            }
            if bin < 0 {
                bin += N as i32;
            }
            temp[bin as usize + 2] += weight * mag;
        }
    }
    temp[1] = temp[N + 1];
    temp[0] = temp[N];
    temp[N + 2] = temp[2];
    temp[N + 3] = temp[3];
    let mut maxval = f32::MIN;
    for (i, hv) in hist.iter_mut().enumerate() {
        let t = &temp[i..i + 5];
        *hv = (t[0] + t[4]) * (1.0 / 16.0) + (t[1] + t[3]) * (4.0 / 16.0) + t[2] * (6.0 / 16.0);
        maxval = maxval.max(*hv);
    }
    maxval
}

crate::simd::dispatched!(
    /// [`find_keypoints`] on the best copy for this CPU.
    find_keypoints_best, find_keypoints_avx2, find_keypoints,
    (pyr: &GaussianPyramid, p: &DetectParams, out: &mut Vec<Keypoint>)
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cramer_solves_a_known_system() {
        let a = [[4.0, 1.0, 0.5], [1.0, 3.0, 0.25], [0.5, 0.25, 2.0]];
        let x_true = [0.5f32, -1.0, 2.0];
        let b: Vec<f32> = (0..3).map(|r| (0..3).map(|k| a[r][k] * x_true[k]).sum()).collect();
        let x = solve3(a, [b[0], b[1], b[2]]);
        for k in 0..3 {
            assert!((x[k] - x_true[k]).abs() < 1e-5, "{x:?}");
        }
        assert_eq!(solve3([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 1.0, 1.0]], [1.0, 1.0, 1.0]), [0.0; 3]);
    }

    #[test]
    fn orientation_histogram_peaks_at_the_gradient_direction() {
        // A ramp rising to the right: gradient dx > 0, dy = 0 → 0°; rising downwards: dy < 0
        // in OpenCV's convention (dy = I(y−1) − I(y+1)) → 270°.
        let (w, h) = (31, 31);
        let right = Plane { width: w, height: h, data: (0..w * h).map(|i| (i % w) as f32).collect() };
        let mut hist = [0f32; ORI_HIST_BINS];
        let m = orientation_hist(&right, 15, 15, 6, 2.0, &mut hist);
        assert_eq!(hist.iter().position(|&v| v == m), Some(0));
        let down = Plane { width: w, height: h, data: (0..w * h).map(|i| (i / w) as f32).collect() };
        let m = orientation_hist(&down, 15, 15, 6, 2.0, &mut hist);
        assert_eq!(hist.iter().position(|&v| v == m), Some(27));
    }
}
