//! Grey conversion, the doubled base image and the Gaussian scale space, as OpenCV builds
//! them for SIFT: `f32` planes with values on the 0–255 scale.

use crate::RgbImageView;

/// Blur already present in the input image, as OpenCV assumes (`SIFT_INIT_SIGMA`).
const INPUT_SIGMA: f32 = 0.5;

/// Lower bound of the initial blur's variance (OpenCV's `0.01f`).
const MIN_INITIAL_VARIANCE: f32 = 0.01;

/// Kernel half-widths in sigmas for float images (OpenCV's `GaussianBlur` uses 4 for
/// non-8-bit depths).
const KERNEL_SIGMAS: f64 = 4.0;

/// A single-channel `f32` image, row-major. Its buffer goes back to this thread's pool when it
/// is dropped, and [`Plane::scratch`] takes from there: a frame's pyramid (about 40 MB on a
/// 632×480 frame) then reuses the previous frame's pages instead of faulting fresh zeroed
/// ones in (19 % of SIFT's time before).
#[derive(Clone, Debug, Default)]
pub(crate) struct Plane {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

/// Most buffers a thread keeps (a pyramid has 6 layers × up to 8 octaves; the large ones
/// matter).
const POOL_MAX: usize = 40;
/// Buffers smaller than this (values) are not worth keeping.
const POOL_MIN: usize = 1 << 14;

thread_local! {
    static POOL: std::cell::RefCell<Vec<Vec<f32>>> = const { std::cell::RefCell::new(Vec::new()) };
}

impl Drop for Plane {
    fn drop(&mut self) {
        let data = std::mem::take(&mut self.data);
        if data.capacity() >= POOL_MIN {
            // At thread exit the pool may be gone: the buffer is then just freed.
            let _ = POOL.try_with(|p| {
                if let Ok(mut p) = p.try_borrow_mut()
                    && p.len() < POOL_MAX
                {
                    p.push(data);
                }
            });
        }
    }
}

impl Plane {
    /// A `width × height` plane of whole values in 0..256 from a seeded LCG (test images).
    #[cfg(test)]
    pub fn noise(width: usize, height: usize, seed: u64) -> Self {
        let mut s = seed;
        let data = (0..width * height)
            .map(|_| {
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((s >> 40) % 256) as f32
            })
            .collect();
        Self { width, height, data }
    }

    #[cfg(test)]
    pub fn zeros(width: usize, height: usize) -> Self {
        let mut p = Self::scratch(width, height);
        p.data.fill(0.0);
        p
    }

    /// A `width × height` plane whose values are unspecified (a pooled buffer's old ones): the
    /// caller must write every value.
    pub fn scratch(width: usize, height: usize) -> Self {
        let n = width * height;
        let pooled = POOL
            .try_with(|p| {
                let mut p = p.try_borrow_mut().ok()?;
                let i = (0..p.len()).filter(|&i| p[i].capacity() >= n).min_by_key(|&i| p[i].capacity())?;
                Some(p.swap_remove(i))
            })
            .ok()
            .flatten();
        let mut data = pooled.unwrap_or_default();
        data.truncate(n);
        data.resize(n, 0.0);
        Self { width, height, data }
    }

    #[inline]
    pub fn at(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width + x]
    }

    #[inline]
    pub fn row(&self, y: usize) -> &[f32] {
        &self.data[y * self.width..(y + 1) * self.width]
    }
}

/// Grey levels exactly as `cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)` computes them for 8-bit
/// input ([`crate::gray::luma`]), as floats.
pub(crate) fn gray_from_rgb(image: RgbImageView<'_>) -> Plane {
    let (w, h) = (image.width as usize, image.height as usize);
    let n = (image.data.len() / 3).min(w * h);
    let mut plane = Plane::scratch(w, h);
    plane.data.truncate(n);
    for (o, p) in plane.data.iter_mut().zip(image.data.chunks_exact(3)) {
        *o = f32::from(crate::gray::luma(p[0], p[1], p[2]));
    }
    plane
}

/// Doubles the size with bilinear interpolation, as `cv::resize(…, INTER_LINEAR)` does for an
/// exact ×2: half-pixel centres, so outputs take 3/4 of the nearer and 1/4 of the farther
/// source sample, and the outermost output rows and columns copy the border samples.
pub(crate) fn upsample_2x(src: &Plane) -> Plane {
    let (w, h) = (src.width, src.height);
    let (dw, dh) = (2 * w, 2 * h);
    // Horizontal taps per output column: (left index, right index, left weight, right weight).
    let taps = |n: usize, dn: usize| -> Vec<(usize, usize, f32, f32)> {
        (0..dn)
            .map(|d| {
                let f = (d as f64 + 0.5) * 0.5 - 0.5;
                let s = f.floor();
                let frac = (f - s) as f32;
                let s = s as i64;
                if s < 0 {
                    (0, 0, 1.0, 0.0)
                } else if s as usize >= n - 1 {
                    (n - 1, n - 1, 1.0, 0.0)
                } else {
                    (s as usize, s as usize + 1, 1.0 - frac, frac)
                }
            })
            .collect()
    };
    let xt = taps(w, dw);
    let yt = taps(h, dh);
    let mut rows = Plane::scratch(dw, h);
    for y in 0..h {
        let s = src.row(y);
        let d = &mut rows.data[y * dw..(y + 1) * dw];
        for (o, &(x0, x1, a0, a1)) in d.iter_mut().zip(&xt) {
            *o = s[x0] * a0 + s[x1] * a1;
        }
    }
    let mut dst = Plane::scratch(dw, dh);
    for (y, &(y0, y1, b0, b1)) in yt.iter().enumerate() {
        let (r0, r1) = (rows.row(y0), rows.row(y1));
        let d = &mut dst.data[y * dw..(y + 1) * dw];
        for ((o, &p0), &p1) in d.iter_mut().zip(r0).zip(r1) {
            *o = p0 * b0 + p1 * b1;
        }
    }
    dst
}

/// Halves the size by nearest-neighbour sampling (`cv::resize(…, INTER_NEAREST)` to
/// `(w/2, h/2)` picks source pixel `(2x, 2y)`).
pub(crate) fn downsample_nearest(src: &Plane) -> Plane {
    let (dw, dh) = (src.width / 2, src.height / 2);
    let mut dst = Plane::scratch(dw, dh);
    for y in 0..dh {
        let s = src.row(2 * y);
        for (x, o) in dst.data[y * dw..(y + 1) * dw].iter_mut().enumerate() {
            *o = s[2 * x];
        }
    }
    dst
}

/// OpenCV's `borderInterpolate` for `BORDER_REFLECT_101` (`gfedcb|abcdefgh|gfedcba`), including
/// repeated reflection when the offset exceeds the length.
pub(crate) fn reflect101(mut p: i64, len: usize) -> usize {
    let n = len as i64;
    if n == 1 {
        return 0;
    }
    while p < 0 || p >= n {
        if p < 0 {
            p = -p;
        } else {
            p = 2 * n - 2 - p;
        }
    }
    p as usize
}

/// The 1-D kernel OpenCV's `GaussianBlur(src, dst, Size(), sigma, sigma)` uses for float
/// images: `cvRound(sigma·8 + 1) | 1` taps, computed in double and normalised, then rounded to
/// `f32`.
pub(crate) fn gaussian_kernel(sigma: f64) -> Vec<f32> {
    let n = (((sigma * KERNEL_SIGMAS * 2.0 + 1.0).round_ties_even() as i64) | 1).max(1) as usize;
    let scale2 = -0.5 / (sigma * sigma);
    let half = (n as f64 - 1.0) * 0.5;
    let raw: Vec<f64> = (0..n)
        .map(|i| {
            let x = i as f64 - half;
            (scale2 * x * x).exp()
        })
        .collect();
    let sum: f64 = raw.iter().sum();
    let inv = 1.0 / sum;
    raw.iter().map(|&v| (v * inv) as f32).collect()
}

/// Reusable buffers for [`blur`].
#[derive(Default)]
pub(crate) struct BlurScratch {
    padded_row: Vec<f32>,
    rows: Plane,
}

/// Separable Gaussian blur with `BORDER_REFLECT_101`, horizontal pass first. The horizontal
/// pass sums taps left to right, the vertical pass sums the centre tap and then symmetric
/// pairs, as OpenCV's float row and symmetric column filters do. The baseline copy of
/// [`blur_best`].
#[inline(always)]
pub(crate) fn blur(src: &Plane, kernel: &[f32], scratch: &mut BlurScratch) -> Plane {
    let (w, h) = (src.width, src.height);
    let n = kernel.len();
    let r = n / 2;
    // Horizontal pass into scratch.rows.
    let pad = &mut scratch.padded_row;
    pad.clear();
    pad.resize(w + 2 * r, 0.0);
    if scratch.rows.data.capacity() < w * h {
        scratch.rows = Plane::scratch(w, h);
    }
    let rows = &mut scratch.rows;
    rows.width = w;
    rows.height = h;
    rows.data.truncate(w * h);
    rows.data.resize(w * h, 0.0);
    let left: Vec<usize> = (0..r).map(|i| reflect101(i as i64 - r as i64, w)).collect();
    let right: Vec<usize> = (0..r).map(|i| reflect101((w + i) as i64, w)).collect();
    for y in 0..h {
        let s = src.row(y);
        for (p, &ix) in pad[..r].iter_mut().zip(&left) {
            *p = s[ix];
        }
        pad[r..r + w].copy_from_slice(s);
        for (p, &ix) in pad[r + w..].iter_mut().zip(&right) {
            *p = s[ix];
        }
        let out = &mut rows.data[y * w..(y + 1) * w];
        horizontal_taps(out, pad, kernel);
    }
    // Vertical pass, centre tap then symmetric pairs (every value written).
    let mut dst = Plane::scratch(w, h);
    let kc = kernel[r];
    for y in 0..h {
        let out = &mut dst.data[y * w..(y + 1) * w];
        for (o, &p) in out.iter_mut().zip(rows.row(y)) {
            *o = kc * p;
        }
        // Pairs two at a time: one pass over `out` per two taps, same summation order.
        let pair = |j: usize| {
            (
                kernel[r + j],
                rows.row(reflect101((y + j) as i64, h)),
                rows.row(reflect101(y as i64 - j as i64, h)),
            )
        };
        let mut j = 1;
        while j < r {
            let ((k1, b1, a1), (k2, b2, a2)) = (pair(j), pair(j + 1));
            for ((((o, &b1), &a1), &b2), &a2) in out.iter_mut().zip(b1).zip(a1).zip(b2).zip(a2) {
                *o = *o + k1 * (b1 + a1) + k2 * (b2 + a2);
            }
            j += 2;
        }
        if j <= r {
            let (k1, b1, a1) = pair(j);
            for ((o, &b1), &a1) in out.iter_mut().zip(b1).zip(a1) {
                *o += k1 * (b1 + a1);
            }
        }
    }
    dst
}

/// `out[x] = Σₖ kernel[k]·pad[x + k]`, summed left to right; four taps per pass over `out`
/// (the additions stay in the same order as one tap per pass).
#[inline(always)]
fn horizontal_taps(out: &mut [f32], pad: &[f32], kernel: &[f32]) {
    let w = out.len();
    let n = kernel.len();
    let tap = |k: usize| (kernel[k], &pad[k..k + w]);
    let mut k = 0;
    {
        let (k0, p0) = tap(0);
        for (o, &p) in out.iter_mut().zip(p0) {
            *o = k0 * p;
        }
        k += 1;
    }
    while k + 4 <= n {
        let ((k1, p1), (k2, p2), (k3, p3), (k4, p4)) = (tap(k), tap(k + 1), tap(k + 2), tap(k + 3));
        for ((((o, &a), &b), &c), &d) in out.iter_mut().zip(p1).zip(p2).zip(p3).zip(p4) {
            *o = *o + k1 * a + k2 * b + k3 * c + k4 * d;
        }
        k += 4;
    }
    while k < n {
        let (k1, p1) = tap(k);
        for (o, &a) in out.iter_mut().zip(p1) {
            *o += k1 * a;
        }
        k += 1;
    }
}

/// The Gaussian scale space: `n_octaves` octaves of `n_layers + 3` images each (the last one
/// cut short when [`GaussianPyramid::build`] is asked for fewer of its layers).
pub(crate) struct GaussianPyramid {
    /// Octave of the first image (−1 when the base is the doubled image, else 0).
    pub first_octave: i32,
    /// `octaves[o][layer]`.
    pub octaves: Vec<Vec<Plane>>,
}

impl GaussianPyramid {
    /// Builds the pyramid for `gray` as OpenCV's `createInitialImage` and
    /// `buildGaussianPyramid` do. `n_octaves = None` uses OpenCV's count for detection:
    /// `cvRound(log2(min(w, h)) − 2) − first_octave`, from the base image. `last_layers`:
    /// the layers of the last octave to build (at least 1), every one when `None`: a describer
    /// that reads only the first layers leaves out the blurs it never reads, and the layers it
    /// reads are the same bits (each layer is blurred from the one before).
    pub fn build(
        gray: &Plane,
        double_size: bool,
        n_octaves: Option<usize>,
        n_layers: usize,
        sigma: f64,
        last_layers: Option<usize>,
    ) -> Self {
        let sigma_f = sigma as f32;
        let mut scratch = BlurScratch::default();
        let base = if double_size {
            let init = INPUT_SIGMA * INPUT_SIGMA * 4.0;
            let sig_diff = (sigma_f * sigma_f - init).max(MIN_INITIAL_VARIANCE).sqrt();
            blur_best(&upsample_2x(gray), &gaussian_kernel(f64::from(sig_diff)), &mut scratch)
        } else {
            let init = INPUT_SIGMA * INPUT_SIGMA;
            let sig_diff = (sigma_f * sigma_f - init).max(MIN_INITIAL_VARIANCE).sqrt();
            blur_best(gray, &gaussian_kernel(f64::from(sig_diff)), &mut scratch)
        };
        let first_octave = if double_size { -1 } else { 0 };
        let n_octaves = n_octaves.unwrap_or_else(|| detection_octaves(base.width, base.height, first_octave));
        // Incremental sigmas: sig[i]² = (k^i σ)² − (k^(i−1) σ)².
        let k = 2f64.powf(1.0 / n_layers as f64);
        let kernels: Vec<Vec<f32>> = (1..n_layers + 3)
            .map(|i| {
                let sig_prev = k.powf((i - 1) as f64) * sigma;
                let sig_total = sig_prev * k;
                gaussian_kernel((sig_total * sig_total - sig_prev * sig_prev).sqrt())
            })
            .collect();
        let mut octaves: Vec<Vec<Plane>> = Vec::with_capacity(n_octaves);
        let mut next_base = Some(base);
        for o in 0..n_octaves {
            let Some(b) = next_base.take() else { break };
            if b.width == 0 || b.height == 0 {
                break;
            }
            let last = o + 1 == n_octaves;
            let blurs = match last_layers {
                Some(n) if last => n.clamp(1, n_layers + 3) - 1,
                _ => kernels.len(),
            };
            let mut layers = Vec::with_capacity(blurs + 1);
            layers.push(b);
            for kernel in &kernels[..blurs] {
                let img = blur_best(&layers[layers.len() - 1], kernel, &mut scratch);
                layers.push(img);
            }
            if !last {
                next_base = Some(downsample_nearest(&layers[n_layers]));
            }
            octaves.push(layers);
        }
        Self { first_octave, octaves }
    }
}

/// OpenCV's octave count for detection, from the base image size.
pub(crate) fn detection_octaves(base_width: usize, base_height: usize, first_octave: i32) -> usize {
    let m = base_width.min(base_height);
    if m == 0 {
        return 0;
    }
    let n = ((m as f64).ln() / 2f64.ln() - 2.0).round_ties_even() as i64 - i64::from(first_octave);
    n.max(0) as usize
}

crate::simd::dispatched!(
    /// [`blur`] on the best copy for this CPU (eight lanes where the baseline compiles to four).
    blur_best, blur_avx2, blur,
    (src: &Plane, kernel: &[f32], scratch: &mut BlurScratch) -> Plane
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gray_uses_opencv_fixed_point_weights() {
        let data = [255, 0, 0, 0, 255, 0, 0, 0, 255, 10, 200, 30];
        let g = gray_from_rgb(RgbImageView::new(4, 1, &data).unwrap());
        // cv2.cvtColor(np.uint8([[[255,0,0],[0,255,0],[0,0,255],[10,200,30]]]), COLOR_RGB2GRAY)
        assert_eq!(g.data, vec![76.0, 150.0, 29.0, 124.0]);
    }

    #[test]
    fn kernel_sizes_and_sums_follow_opencv() {
        // ksize = cvRound(sigma*8 + 1) | 1.
        assert_eq!(gaussian_kernel(1.2263).len(), 11);
        assert_eq!(gaussian_kernel(1.5450).len(), 13);
        assert_eq!(gaussian_kernel(2.4525).len(), 21);
        assert_eq!(gaussian_kernel(3.0900).len(), 27);
        let k = gaussian_kernel(1.6);
        let s: f32 = k.iter().sum();
        assert!((s - 1.0).abs() < 1e-6);
        assert!(k.windows(2).take(k.len() / 2).all(|w| w[0] < w[1]));
        assert_eq!(k[0], k[k.len() - 1]);
    }

    #[test]
    fn reflect101_repeats_for_short_rows() {
        assert_eq!(reflect101(-1, 5), 1);
        assert_eq!(reflect101(5, 5), 3);
        assert_eq!(reflect101(-6, 3), 2); // -6 → 6 → -2 → 2
        assert_eq!(reflect101(7, 1), 0);
        assert_eq!(reflect101(3, 4), 3);
    }

    #[test]
    fn upsample_weights_are_three_quarters_and_one_quarter() {
        let src = Plane { width: 3, height: 1, data: vec![0.0, 4.0, 8.0] };
        let d = upsample_2x(&src);
        assert_eq!(d.width, 6);
        assert_eq!(d.height, 2);
        assert_eq!(d.row(0), &[0.0, 1.0, 3.0, 5.0, 7.0, 8.0]);
        assert_eq!(d.row(1), d.row(0));
    }

    /// The dispatched blur (AVX2 where the CPU has it) gives the baseline's bits, for kernels
    /// of several widths on a plane narrower than some of them.
    #[test]
    fn the_dispatched_blur_gives_the_baseline_bits() {
        let src = Plane::noise(61, 37, 9);
        for sigma in [0.7, 1.6, 2.3, 3.2, 6.0] {
            let k = gaussian_kernel(sigma);
            let (mut s1, mut s2) = (BlurScratch::default(), BlurScratch::default());
            let (a, b) = (blur(&src, &k, &mut s1), blur_best(&src, &k, &mut s2));
            assert!(a.data.iter().zip(&b.data).all(|(p, q)| p.to_bits() == q.to_bits()), "sigma {sigma}");
        }
    }

    /// A pyramid whose last octave is cut short holds the full pyramid's layers, bit for bit,
    /// as far as it goes.
    #[test]
    fn a_short_last_octave_keeps_the_full_pyramids_bits() {
        let gray = Plane::noise(97, 71, 3);
        for (double, octaves) in [(false, 1), (true, 3), (false, 2)] {
            let full = GaussianPyramid::build(&gray, double, Some(octaves), 3, 1.6, None);
            assert!(full.octaves.iter().all(|o| o.len() == 6));
            for layers in [1, 2, 6, 9] {
                let short = GaussianPyramid::build(&gray, double, Some(octaves), 3, 1.6, Some(layers));
                assert_eq!(short.first_octave, full.first_octave);
                assert_eq!(short.octaves.len(), octaves);
                assert_eq!(short.octaves[octaves - 1].len(), layers.min(6), "{layers} layers");
                for (a, b) in short.octaves.iter().zip(&full.octaves) {
                    assert!(a.len() == 6 || std::ptr::eq(a, &short.octaves[octaves - 1]));
                    for (p, q) in a.iter().zip(b) {
                        assert!(p.data.iter().zip(&q.data).all(|(x, y)| x.to_bits() == y.to_bits()));
                    }
                }
            }
        }
    }

    #[test]
    fn blur_preserves_constant_and_spreads_impulse_symmetrically() {
        let mut s = BlurScratch::default();
        let k = gaussian_kernel(1.6);
        let flat = Plane { width: 7, height: 5, data: vec![3.0; 35] };
        let b = blur(&flat, &k, &mut s);
        assert!(b.data.iter().all(|&v| (v - 3.0).abs() < 1e-5));
        let mut imp = Plane::zeros(21, 21);
        imp.data[10 * 21 + 10] = 1.0;
        let b = blur(&imp, &k, &mut s);
        assert!((b.at(10, 10) - k[k.len() / 2] * k[k.len() / 2]).abs() < 1e-7);
        assert!((b.at(8, 10) - b.at(12, 10)).abs() < 1e-9);
        assert!((b.at(10, 7) - b.at(7, 10)).abs() < 1e-9);
    }

    #[test]
    fn octave_count_matches_opencv_for_the_paper_frame() {
        // 632×480 doubled is 1264×960: cvRound(log2(960) − 2) + 1 = 9.
        assert_eq!(detection_octaves(1264, 960, -1), 9);
        assert_eq!(detection_octaves(632, 480, 0), 7);
    }
}
