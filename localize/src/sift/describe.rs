//! The 128-d SIFT descriptor, as OpenCV 4.x `calcSIFTDescriptor` computes it: 4×4 cells of 8
//! orientation bins, trilinear interpolation, clamping at 0.2 of the norm, ×512 and rounding to
//! whole numbers in 0..=255.

use super::detect::round_ties_even_i32;
use super::fast_atan2_deg;
use super::pyramid::Plane;

/// Cells per side (`SIFT_DESCR_WIDTH`).
const DESCR_WIDTH: usize = 4;
/// Orientation bins per cell (`SIFT_DESCR_HIST_BINS`).
const DESCR_HIST_BINS: usize = 8;
/// Cell width in keypoint scales (`SIFT_DESCR_SCL_FCTR`).
const DESCR_SCALE_FACTOR: f32 = 3.0;
/// Clamp on each element, as a fraction of the norm (`SIFT_DESCR_MAG_THR`).
const DESCR_MAG_THRESHOLD: f32 = 0.2;
/// Final scale of the unit vector (`SIFT_INT_DESCR_FCTR`).
const DESCR_INT_FACTOR: f32 = 512.0;
/// Descriptor length.
pub(crate) const DESCR_LEN: usize = DESCR_WIDTH * DESCR_WIDTH * DESCR_HIST_BINS;
/// Lanes of OpenCV's AVX2 sum of squares (its first norm is summed in 8 partial sums).
const NORM_LANES: usize = 8;

const HIST_STRIDE_O: usize = DESCR_HIST_BINS + 2;
const HIST_STRIDE_C: usize = (DESCR_WIDTH + 2) * HIST_STRIDE_O;
const HIST_LEN: usize = (DESCR_WIDTH + 2) * HIST_STRIDE_C;
/// One spare slot before the histogram for OpenCV's o0 = −1 case (see `descriptor`).
const HIST_GUARD: usize = 1;

/// Writes the descriptor of the keypoint at `(x, y)` (octave-image pixels) with orientation
/// `ori_deg` (OpenCV's `360 − angle`) and scale `scl` (half the octave-image size) into `dst`.
///
/// The baseline copy; [`descriptor_best`] runs it compiled for AVX2 where the CPU
/// has it, which gives the same bits (its three floors per sample become one instruction each
/// instead of a libm call).
#[inline(always)]
pub(crate) fn descriptor(img: &Plane, x: f32, y: f32, ori_deg: f32, scl: f32, dst: &mut [f32; DESCR_LEN]) {
    const D: usize = DESCR_WIDTH;
    const N: usize = DESCR_HIST_BINS;
    let (px, py) = (round_ties_even_i32(x), round_ties_even_i32(y));
    let rad = ori_deg * (std::f64::consts::PI / 180.0) as f32;
    let (mut cos_t, mut sin_t) = (rad.cos(), rad.sin());
    let bins_per_deg = N as f32 / 360.0;
    let exp_scale = -1.0 / (D as f32 * D as f32 * 0.5);
    let hist_width = DESCR_SCALE_FACTOR * scl;
    let mut radius = round_ties_even_i32(hist_width * std::f32::consts::SQRT_2 * (D as f32 + 1.0) * 0.5);
    let (cols, rows) = (img.width as i32, img.height as i32);
    let diag = (f64::from(cols) * f64::from(cols) + f64::from(rows) * f64::from(rows)).sqrt() as i32;
    radius = radius.min(diag);
    cos_t /= hist_width;
    sin_t /= hist_width;
    let half = (D / 2) as f32 - 0.5;
    let w = img.width;
    let mut hist = [0f32; HIST_GUARD + HIST_LEN];
    // A row of the window at a time, in four passes: gather the samples inside the grid (in
    // column order), their Gaussian weights (libm's expf, one call each), the per-sample
    // arithmetic (independent lanes, so it vectorises), then the histogram adds in sample order.
    // Every sample does OpenCV's operations in OpenCV's order, so the bins get the bits the
    // one-pass loop gave.
    let mut row = RowSamples::with_capacity((2 * radius + 1).max(0) as usize);
    let mut guess = [0i32; 4];
    for i in -radius..=radius {
        let r = py + i;
        if !(r > 0 && r < rows - 1) {
            continue;
        }
        row.clear();
        // rbin and cbin are monotone in j (each an f32 product by a fixed factor plus fixed
        // terms, and rounding is monotone), so the columns inside the grid and the image are
        // one interval: find its ends, then fill it without a test per sample.
        let Some((j_lo, j_hi)) = inside_columns(i, radius, [cos_t, sin_t], half, px, cols, &mut guess) else {
            continue;
        };
        let n = (j_hi - j_lo + 1) as usize;
        let (ru, c_lo) = (r as usize, (px + j_lo) as usize);
        let at = |y: usize, dc: isize| {
            let start = (y * w + c_lo).wrapping_add_signed(dc);
            &img.data[start..start + n]
        };
        let (left, right, up, down) = (at(ru, -1), at(ru, 1), at(ru - 1, 0), at(ru + 1, 0));
        row.dx.extend(right.iter().zip(left).map(|(&a, &b)| a - b));
        row.dy.extend(up.iter().zip(down).map(|(&a, &b)| a - b));
        row.rbin.resize(n, 0.0);
        row.cbin.resize(n, 0.0);
        row.weight.resize(n, 0.0);
        let fill = row.rbin.iter_mut().zip(row.cbin.iter_mut()).zip(row.weight.iter_mut());
        for (j, ((rbin, cbin), weight)) in (j_lo..=j_hi).zip(fill) {
            let c_rot = j as f32 * cos_t - i as f32 * sin_t;
            let r_rot = j as f32 * sin_t + i as f32 * cos_t;
            *rbin = r_rot + half;
            *cbin = c_rot + half;
            *weight = (c_rot * c_rot + r_rot * r_rot) * exp_scale;
        }
        for v in &mut row.weight {
            *v = v.exp();
        }
        row.values.resize(n, [0.0; 8]);
        row.index.resize(n, 0);
        let lanes = row.rbin.iter().zip(&row.cbin).zip(&row.dx).zip(&row.dy).zip(&row.weight);
        for ((((((&rbin, &cbin), &dx), &dy), &weight), out), index) in
            lanes.zip(row.values.iter_mut()).zip(row.index.iter_mut())
        {
            let ori = fast_atan2_deg(dy, dx);
            let mag = (dx * dx + dy * dy).sqrt() * weight;
            let obin = (ori - ori_deg) * bins_per_deg;
            let (r0, c0, o0) = (rbin.floor(), cbin.floor(), obin.floor());
            let (rf, cf, of) = (rbin - r0, cbin - c0, obin - o0);
            // The bins are small whole numbers (r0, c0 in [−1, 3], o0 in [−9, 8]: the window
            // test and the orientation ranges), so the index arithmetic is exact in f32 and one
            // conversion at the end gives the integer sums.
            let o0 = if o0 < 0.0 { o0 + N as f32 } else { o0 };
            let o0 = if o0 >= N as f32 { o0 - N as f32 } else { o0 };
            let v_r1 = mag * rf;
            let v_r0 = mag - v_r1;
            let v_rc11 = v_r1 * cf;
            let v_rc10 = v_r1 - v_rc11;
            let v_rc01 = v_r0 * cf;
            let v_rc00 = v_r0 - v_rc01;
            let v_rco111 = v_rc11 * of;
            let v_rco101 = v_rc10 * of;
            let v_rco011 = v_rc01 * of;
            let v_rco001 = v_rc00 * of;
            *out = [
                v_rc00 - v_rco001,
                v_rco001,
                v_rc01 - v_rco011,
                v_rco011,
                v_rc10 - v_rco101,
                v_rco101,
                v_rc11 - v_rco111,
                v_rco111,
            ];
            // With an orientation above 360° (keypoints without one have angle −1, so
            // ori = 361°) a single wrap leaves o0 = −1, and OpenCV then adds into the previous
            // cell's spare bin; the signed index and a guard slot reproduce that.
            let cell = (r0 + 1.0) * (D as f32 + 2.0) + c0 + 1.0;
            *index = (cell * (N as f32 + 2.0) + o0 + HIST_GUARD as f32) as i32;
        }
        for (v, &idx) in row.values.iter().zip(&row.index) {
            let idx = idx as usize;
            hist[idx] += v[0];
            hist[idx + 1] += v[1];
            hist[idx + HIST_STRIDE_O] += v[2];
            hist[idx + HIST_STRIDE_O + 1] += v[3];
            hist[idx + HIST_STRIDE_C] += v[4];
            hist[idx + HIST_STRIDE_C + 1] += v[5];
            hist[idx + HIST_STRIDE_C + HIST_STRIDE_O] += v[6];
            hist[idx + HIST_STRIDE_C + HIST_STRIDE_O + 1] += v[7];
        }
    }
    // Wrap the circular orientation bins and copy the inner 4×4 cells.
    for i in 0..D {
        for j in 0..D {
            let idx = HIST_GUARD + ((i + 1) * (D + 2) + (j + 1)) * (N + 2);
            hist[idx] += hist[idx + N];
            hist[idx + 1] += hist[idx + N + 1];
            dst[(i * D + j) * N..(i * D + j + 1) * N].copy_from_slice(&hist[idx..idx + N]);
        }
    }
    let mut lanes = [0f32; NORM_LANES];
    for chunk in dst.chunks_exact(NORM_LANES) {
        for (l, &v) in lanes.iter_mut().zip(chunk) {
            *l += v * v;
        }
    }
    let nrm2: f32 = lanes.iter().sum();
    let thr = nrm2.sqrt() * DESCR_MAG_THRESHOLD;
    let mut nrm2 = 0f32;
    for v in dst.iter_mut() {
        *v = v.min(thr);
        nrm2 += *v * *v;
    }
    let scale = DESCR_INT_FACTOR / nrm2.sqrt().max(f32::EPSILON);
    for v in dst.iter_mut() {
        *v = (*v * scale).round_ties_even().clamp(0.0, 255.0);
    }
}

/// The columns `j` in `-radius..=radius` of window row `i` whose sample is inside the
/// descriptor grid (`−1 < rbin, cbin < 4`, `rbin` and `cbin` computed as the sample loop
/// does) and inside the image (`0 < px + j < cols − 1`), as the interval `(first, last)`;
/// `None` when there are none. `trig` is `(cos θ, sin θ)` over the cell width.
///
/// Each of the four grid bounds is where a predicate monotone in `j` turns true, found by
/// walking from `guess` (the row before's, updated here), so the ends are those a test of
/// every column finds, whatever the guess; from one row to the next they move by about
/// `|tan θ|`, so a window costs a few tests a row instead of its width. Where `trig` is not
/// finite (a keypoint of size 0), every column is tested.
#[inline(always)]
fn inside_columns(
    i: i32,
    radius: i32,
    trig: [f32; 2],
    half: f32,
    px: i32,
    cols: i32,
    guess: &mut [i32; 4],
) -> Option<(i32, i32)> {
    const D: f32 = DESCR_WIDTH as f32;
    let [cos_t, sin_t] = trig;
    let rbin = |j: i32| (j as f32 * sin_t + i as f32 * cos_t) + half;
    let cbin = |j: i32| (j as f32 * cos_t - i as f32 * sin_t) + half;
    let (lo, hi) = (-radius, radius);
    if !(cos_t.is_finite() && sin_t.is_finite()) {
        let inside = |j: i32| {
            let (r, c) = (rbin(j), cbin(j));
            r > -1.0 && r < D && c > -1.0 && c < D && px + j > 0 && px + j < cols - 1
        };
        let first = (lo..=hi).find(|&j| inside(j))?;
        let last = (first..=hi).rev().find(|&j| inside(j))?;
        return Some((first, last));
    }
    // `j·s` rounds monotonically whatever the sign of zero, so `s ≥ 0` (−0 included) rises;
    // the values are finite here, so `≥` is the negation of `<`.
    let (r_up, c_up) = (sin_t >= 0.0, cos_t >= 0.0);
    let r_lo = first_true(lo, hi, &mut guess[0], |j| if r_up { rbin(j) > -1.0 } else { rbin(j) < D });
    let r_end = first_true(lo, hi, &mut guess[1], |j| if r_up { rbin(j) >= D } else { rbin(j) <= -1.0 });
    let c_lo = first_true(lo, hi, &mut guess[2], |j| if c_up { cbin(j) > -1.0 } else { cbin(j) < D });
    let c_end = first_true(lo, hi, &mut guess[3], |j| if c_up { cbin(j) >= D } else { cbin(j) <= -1.0 });
    // Saturating: a keypoint far outside the image has no columns, never an overflow.
    let first = r_lo.max(c_lo).max(1i32.saturating_sub(px)).max(lo);
    let last = (r_end - 1).min(c_end - 1).min((cols - 2).saturating_sub(px)).min(hi);
    (first <= last).then_some((first, last))
}

/// The least `j` in `lo..=hi + 1` where `p` holds (`hi + 1` standing for "nowhere"), for `p`
/// false and then true over `lo..=hi`: walked to from `*guess`, which is set to the answer.
#[inline(always)]
fn first_true(lo: i32, hi: i32, guess: &mut i32, p: impl Fn(i32) -> bool) -> i32 {
    let mut g = (*guess).clamp(lo, hi + 1);
    if g == hi + 1 || p(g) {
        while g > lo && p(g - 1) {
            g -= 1;
        }
    } else {
        while g <= hi && !p(g) {
            g += 1;
        }
    }
    *guess = g;
    g
}

/// One window row's samples inside the descriptor grid, as parallel columns.
struct RowSamples {
    rbin: Vec<f32>,
    cbin: Vec<f32>,
    dx: Vec<f32>,
    dy: Vec<f32>,
    /// The Gaussian's exponent, then (after the expf pass) the weight.
    weight: Vec<f32>,
    /// The eight trilinear shares, in the order of the histogram adds.
    values: Vec<[f32; 8]>,
    /// Histogram index of each sample's lowest bin (signed: see the guard slot).
    index: Vec<i32>,
}

impl RowSamples {
    fn with_capacity(n: usize) -> Self {
        let v = || Vec::with_capacity(n);
        Self {
            rbin: v(),
            cbin: v(),
            dx: v(),
            dy: v(),
            weight: v(),
            values: Vec::with_capacity(n),
            index: Vec::with_capacity(n),
        }
    }

    fn clear(&mut self) {
        for v in [&mut self.rbin, &mut self.cbin, &mut self.dx, &mut self.dy, &mut self.weight] {
            v.clear();
        }
        self.values.clear();
        self.index.clear();
    }
}

crate::simd::dispatched!(
    /// [`descriptor`] on the best copy for this CPU (the AVX2 copy floors with `vroundss` where
    /// the baseline calls libm's `floorf`; same bits).
    descriptor_best, descriptor_avx2, descriptor,
    (img: &Plane, x: f32, y: f32, ori_deg: f32, scl: f32, dst: &mut [f32; DESCR_LEN])
);

#[cfg(test)]
mod tests {
    use super::*;

    /// OpenCV's one-pass `calcSIFTDescriptor` loop, as koala ran it before the row passes: the
    /// reference the four-pass [`descriptor`] must equal bit for bit.
    fn one_pass_descriptor(img: &Plane, x: f32, y: f32, ori_deg: f32, scl: f32, dst: &mut [f32; DESCR_LEN]) {
        const D: usize = DESCR_WIDTH;
        const N: usize = DESCR_HIST_BINS;
        let (px, py) = (round_ties_even_i32(x), round_ties_even_i32(y));
        let rad = ori_deg * (std::f64::consts::PI / 180.0) as f32;
        let (mut cos_t, mut sin_t) = (rad.cos(), rad.sin());
        let bins_per_deg = N as f32 / 360.0;
        let exp_scale = -1.0 / (D as f32 * D as f32 * 0.5);
        let hist_width = DESCR_SCALE_FACTOR * scl;
        let mut radius = round_ties_even_i32(hist_width * std::f32::consts::SQRT_2 * (D as f32 + 1.0) * 0.5);
        let (cols, rows) = (img.width as i32, img.height as i32);
        let diag = (f64::from(cols) * f64::from(cols) + f64::from(rows) * f64::from(rows)).sqrt() as i32;
        radius = radius.min(diag);
        cos_t /= hist_width;
        sin_t /= hist_width;
        let half = (D / 2) as f32 - 0.5;
        let w = img.width;
        let mut hist = [0f32; HIST_GUARD + HIST_LEN];
        for i in -radius..=radius {
            let r = py + i;
            let row_ok = r > 0 && r < rows - 1;
            for j in -radius..=radius {
                let c_rot = j as f32 * cos_t - i as f32 * sin_t;
                let r_rot = j as f32 * sin_t + i as f32 * cos_t;
                let rbin = r_rot + half;
                let cbin = c_rot + half;
                let c = px + j;
                if !(rbin > -1.0
                    && rbin < D as f32
                    && cbin > -1.0
                    && cbin < D as f32
                    && row_ok
                    && c > 0
                    && c < cols - 1)
                {
                    continue;
                }
                let (ru, cu) = (r as usize, c as usize);
                let dx = img.data[ru * w + cu + 1] - img.data[ru * w + cu - 1];
                let dy = img.data[(ru - 1) * w + cu] - img.data[(ru + 1) * w + cu];
                let weight = ((c_rot * c_rot + r_rot * r_rot) * exp_scale).exp();
                let ori = fast_atan2_deg(dy, dx);
                let mag = (dx * dx + dy * dy).sqrt() * weight;
                let obin = (ori - ori_deg) * bins_per_deg;
                let (r0, c0, o0) = (rbin.floor(), cbin.floor(), obin.floor());
                let (rf, cf, of) = (rbin - r0, cbin - c0, obin - o0);
                let mut o0 = o0 as i32;
                if o0 < 0 {
                    o0 += N as i32;
                }
                if o0 >= N as i32 {
                    o0 -= N as i32;
                }
                let v_r1 = mag * rf;
                let v_r0 = mag - v_r1;
                let v_rc11 = v_r1 * cf;
                let v_rc10 = v_r1 - v_rc11;
                let v_rc01 = v_r0 * cf;
                let v_rc00 = v_r0 - v_rc01;
                let v_rco111 = v_rc11 * of;
                let v_rco110 = v_rc11 - v_rco111;
                let v_rco101 = v_rc10 * of;
                let v_rco100 = v_rc10 - v_rco101;
                let v_rco011 = v_rc01 * of;
                let v_rco010 = v_rc01 - v_rco011;
                let v_rco001 = v_rc00 * of;
                let v_rco000 = v_rc00 - v_rco001;
                // With an orientation above 360° (keypoints without one have angle −1, so
                // ori = 361°) a single wrap leaves o0 = −1, and OpenCV then adds into the previous
                // cell's spare bin; the signed index and a guard slot reproduce that.
                let idx = (((r0 as i32 + 1) * (D as i32 + 2) + c0 as i32 + 1) * (N as i32 + 2)
                    + o0
                    + HIST_GUARD as i32) as usize;
                hist[idx] += v_rco000;
                hist[idx + 1] += v_rco001;
                hist[idx + HIST_STRIDE_O] += v_rco010;
                hist[idx + HIST_STRIDE_O + 1] += v_rco011;
                hist[idx + HIST_STRIDE_C] += v_rco100;
                hist[idx + HIST_STRIDE_C + 1] += v_rco101;
                hist[idx + HIST_STRIDE_C + HIST_STRIDE_O] += v_rco110;
                hist[idx + HIST_STRIDE_C + HIST_STRIDE_O + 1] += v_rco111;
            }
        }
        // Wrap the circular orientation bins and copy the inner 4×4 cells.
        for i in 0..D {
            for j in 0..D {
                let idx = HIST_GUARD + ((i + 1) * (D + 2) + (j + 1)) * (N + 2);
                hist[idx] += hist[idx + N];
                hist[idx + 1] += hist[idx + N + 1];
                dst[(i * D + j) * N..(i * D + j + 1) * N].copy_from_slice(&hist[idx..idx + N]);
            }
        }
        let mut lanes = [0f32; NORM_LANES];
        for chunk in dst.chunks_exact(NORM_LANES) {
            for (l, &v) in lanes.iter_mut().zip(chunk) {
                *l += v * v;
            }
        }
        let nrm2: f32 = lanes.iter().sum();
        let thr = nrm2.sqrt() * DESCR_MAG_THRESHOLD;
        let mut nrm2 = 0f32;
        for v in dst.iter_mut() {
            *v = v.min(thr);
            nrm2 += *v * *v;
        }
        let scale = DESCR_INT_FACTOR / nrm2.sqrt().max(f32::EPSILON);
        for v in dst.iter_mut() {
            *v = (*v * scale).round_ties_even().clamp(0.0, 255.0);
        }
    }

    /// The row passes (one interval of columns a row, then lanes) give the one-pass loop's
    /// bits: rotated and unrotated, small and large scales, across the image border, and at
    /// OpenCV's 361° orientation.
    #[test]
    fn the_row_passes_give_the_one_pass_bits() {
        let img = Plane::noise(131, 97, 5);
        for k in 0..120 {
            let (x, y) = ((k * 37 % 150) as f32 - 10.0 + 0.41, (k * 23 % 115) as f32 - 9.0 + 0.77);
            let ori = match k {
                _ if k % 11 == 0 => 361.0,
                // Axis-aligned: cos or sin zero, or a rounding's width from it.
                _ if k % 7 == 0 => (k / 7 % 5) as f32 * 90.0,
                _ => k as f32 * 3.07,
            };
            let scl = 0.8 + (k % 13) as f32 * 1.9;
            let (mut a, mut b) = ([0f32; DESCR_LEN], [0f32; DESCR_LEN]);
            one_pass_descriptor(&img, x, y, ori, scl, &mut a);
            descriptor(&img, x, y, ori, scl, &mut b);
            assert!(a.iter().zip(&b).all(|(p, q)| p.to_bits() == q.to_bits()), "keypoint {k}");
        }
    }

    /// The walked bounds give the interval a test of every column finds, at every
    /// orientation class (axis-aligned, OpenCV's 361°, arbitrary), scale and border case.
    #[test]
    fn inside_columns_are_those_every_column_test_finds() {
        let half = (DESCR_WIDTH / 2) as f32 - 0.5;
        let d = DESCR_WIDTH as f32;
        let mut checked = 0;
        for k in 0..400 {
            let ori = match k % 5 {
                0 => (k / 5 % 5) as f32 * 90.0,
                1 => 361.0,
                _ => k as f32 * 0.917,
            };
            let hist_width = 3.0 * (0.6 + (k % 17) as f32 * 2.3);
            let rad = ori * (std::f64::consts::PI / 180.0) as f32;
            let (cos_t, sin_t) = (rad.cos() / hist_width, rad.sin() / hist_width);
            let radius = round_ties_even_i32(hist_width * std::f32::consts::SQRT_2 * (d + 1.0) * 0.5);
            let (px, cols) = ((k * 13 % 90) - 20, 70);
            let mut guess = [0i32; 4];
            for i in -radius..=radius {
                let inside = |j: i32| {
                    let c_rot = j as f32 * cos_t - i as f32 * sin_t;
                    let r_rot = j as f32 * sin_t + i as f32 * cos_t;
                    let (rbin, cbin, c) = (r_rot + half, c_rot + half, px + j);
                    rbin > -1.0 && rbin < d && cbin > -1.0 && cbin < d && c > 0 && c < cols - 1
                };
                let all: Vec<i32> = (-radius..=radius).filter(|&j| inside(j)).collect();
                let want = all.first().map(|&a| (a, *all.last().unwrap()));
                if let Some((a, b)) = want {
                    assert_eq!(all.len() as i32, b - a + 1, "one interval: keypoint {k} row {i}");
                    checked += 1;
                }
                // From the row before's guesses, as `descriptor` walks, and from stale ones.
                let got = inside_columns(i, radius, [cos_t, sin_t], half, px, cols, &mut guess);
                assert_eq!(got, want, "keypoint {k} row {i}");
                let mut stale = [-radius - 5, radius + 7, (k * 7919 % 61) - 30, i];
                let got = inside_columns(i, radius, [cos_t, sin_t], half, px, cols, &mut stale);
                assert_eq!(got, want, "keypoint {k} row {i}, stale guesses");
            }
        }
        assert!(checked > 10_000, "{checked} rows with samples");
        // Not finite (a keypoint of size 0): every column is tested.
        assert_eq!(inside_columns(0, 0, [f32::INFINITY, 0.0], half, 5, 70, &mut [0; 4]), None);
    }

    /// The dispatched copy (AVX2 where the CPU has it) gives the baseline's bits, at keypoints
    /// inside and across the border, of several scales, and with OpenCV's 361° orientation.
    #[test]
    fn the_dispatched_descriptor_gives_the_baseline_bits() {
        let img = Plane::noise(97, 83, 11);
        for k in 0..60 {
            let (x, y) = ((k * 29 % 110) as f32 - 6.0 + 0.3, (k * 41 % 95) as f32 - 6.0 + 0.7);
            let ori = if k % 9 == 0 { 361.0 } else { k as f32 * 6.1 };
            let scl = 1.0 + (k % 7) as f32 * 1.3;
            let (mut a, mut b) = ([0f32; DESCR_LEN], [0f32; DESCR_LEN]);
            descriptor(&img, x, y, ori, scl, &mut a);
            descriptor_best(&img, x, y, ori, scl, &mut b);
            assert!(a.iter().zip(&b).all(|(p, q)| p.to_bits() == q.to_bits()), "keypoint {k}");
        }
    }

    #[test]
    fn descriptor_is_clamped_and_scaled_like_opencv() {
        let img = Plane::noise(64, 64, 7);
        let mut d = [0f32; DESCR_LEN];
        descriptor(&img, 32.0, 32.0, 30.0, 3.0, &mut d);
        assert!(d.iter().all(|&v| v == v.round() && (0.0..=255.0).contains(&v)));
        let norm = d.iter().map(|v| v * v).sum::<f32>().sqrt();
        // Unit vector × 512, up to rounding.
        assert!((norm - 512.0).abs() < 3.0, "{norm}");
        // No element exceeds the clamp by more than renormalisation allows (0.2·512/‖clamped‖).
        assert!(d.iter().all(|&v| v <= 0.2 * 512.0 * 1.6), "{d:?}");
    }

    #[test]
    fn rotating_the_image_and_the_orientation_together_keeps_the_descriptor() {
        // Rotate by 90° (transpose + flip) and add 90° to the orientation: the sampled grid maps
        // onto itself, so descriptors agree up to float rounding.
        let (n, c) = (65, 32);
        let img = Plane::noise(n, n, 3);
        let mut rot = Plane::zeros(n, n);
        for y in 0..n {
            for x in 0..n {
                // rot(x', y') = img(x, y) with x' = y, y' = n−1−x (counter-clockwise on screen).
                rot.data[(n - 1 - x) * n + y] = img.at(x, y);
            }
        }
        let (mut a, mut b) = ([0f32; DESCR_LEN], [0f32; DESCR_LEN]);
        descriptor(&img, c as f32, c as f32, 10.0, 2.5, &mut a);
        descriptor(&rot, c as f32, c as f32, 100.0, 2.5, &mut b);
        let dist = a.iter().zip(&b).map(|(p, q)| (p - q) * (p - q)).sum::<f32>().sqrt();
        assert!(dist < 10.0, "distance {dist}");
        descriptor(&rot, c as f32, c as f32, 10.0, 2.5, &mut b);
        let wrong = a.iter().zip(&b).map(|(p, q)| (p - q) * (p - q)).sum::<f32>().sqrt();
        assert!(wrong > 100.0, "unrotated distance {wrong}");
    }
}
