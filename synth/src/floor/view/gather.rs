//! The exposure's bilinear texture samples with AVX2 gathers: a copy of the safe loop
//! [`add_samples`], eight photosites at a time.
//!
//! The exposure adds about 1.6 M bilinear texture samples a frame. Their four texel reads are
//! scattered (a raw row crosses the texel grid at the robot's heading), so the compiler cannot
//! vectorise the safe loop. This copy runs only after the CPU has been seen to support AVX2
//! ([`crate::simd::avx2`]), and it clamps every index it reads at exactly as the safe loop does,
//! so each read is in bounds whatever its inputs. It gives the safe loop's bits (tested below).
//! With `crate::simd`, the only `unsafe` of koala-synth.

use super::{TexelAffine, ViewGeom, add_samples, sample_limits};

/// Whether the AVX2 gather copies run for this view: the CPU has AVX2, and the slices meet the
/// copies' safety conditions (a tile, a tile list and a plane whose indices fit an i32).
#[inline]
fn gathers_fit(g: &ViewGeom, bases: &[u32], plane: &[f32]) -> bool {
    crate::simd::avx2()
        && !bases.is_empty()
        && bases.len() <= i32::MAX as usize
        && plane.len() >= g.stride as usize + 2
        && plane.len() <= i32::MAX as usize
}

/// [`add_samples`] on the best copy for this CPU.
#[inline]
pub(crate) fn add_samples_best(
    rays: [&[f32]; 2],
    acc: &mut [f32],
    map: &TexelAffine,
    span: [f32; 2],
    g: &ViewGeom,
    bases: &[u32],
    plane: &[f32],
) {
    #[cfg(target_arch = "x86_64")]
    if gathers_fit(g, bases, plane) {
        #[allow(unsafe_code)]
        // SAFETY: `avx2()` is true only when the running CPU reports AVX2, the only feature the
        // copy enables; the copy's own reads are justified where it makes them.
        unsafe {
            return x86::add_samples_avx2(rays, acc, map, span, g, bases, plane);
        }
    }
    add_samples(rays, acc, map, span, g, bases, plane)
}

/// Asks the CPU to start loading the texels that [`add_samples_best`] will read for these rays
/// (the lower-left neighbour's line and the one below it). A hint only: it changes no result,
/// and does nothing on the baseline copy.
#[inline]
pub(crate) fn prefetch_samples(
    rays: [&[f32]; 2],
    map: &TexelAffine,
    span: [f32; 2],
    g: &ViewGeom,
    bases: &[u32],
    plane: &[f32],
) {
    #[cfg(target_arch = "x86_64")]
    if gathers_fit(g, bases, plane) {
        #[allow(unsafe_code)]
        // SAFETY: as in `add_samples_best`.
        unsafe {
            x86::prefetch_samples_avx2(rays, map, span, g, bases, plane);
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (rays, map, span, g, bases, plane);
}

#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod x86 {
    use std::arch::x86_64::*;

    use super::{TexelAffine, ViewGeom, sample_limits};

    /// The clamped texel index (lower-left neighbour) and the fractions of eight rays: the
    /// safe loop's arithmetic, lane for lane.
    ///
    /// # Safety
    /// AVX2 present; `last` is `sample_limits(g, bases, plane)`, so that `last.0 < bases.len()`
    /// (the tile gather's bound), with `bases.len() <= i32::MAX` (its signed index).
    #[target_feature(enable = "avx2")]
    #[inline]
    #[allow(clippy::too_many_arguments)]
    unsafe fn indices(
        x: __m256,
        y: __m256,
        map: &TexelAffine,
        span: [f32; 2],
        g: &ViewGeom,
        bases: &[u32],
        last: (u32, u32),
    ) -> (__m256i, __m256, __m256) {
        let a = map.a.map(|v| _mm256_set1_ps(v));
        let zero = _mm256_setzero_ps();
        let u = _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(a[0], x), _mm256_mul_ps(a[1], y)), a[2]);
        let v = _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(a[3], x), _mm256_mul_ps(a[4], y)), a[5]);
        let u = _mm256_min_ps(_mm256_max_ps(u, zero), _mm256_set1_ps(span[0]));
        let v = _mm256_min_ps(_mm256_max_ps(v, zero), _mm256_set1_ps(span[1]));
        // u, v ∈ [0, span] with span < 2³¹ (the view's tiles are all in the arena, whose
        // length exceeds the span and fits an i32), so the truncation equals `as u32` and
        // the conversion back rounds as `as f32` does.
        let (ku, kv) = (_mm256_cvttps_epi32(u), _mm256_cvttps_epi32(v));
        let fx = _mm256_sub_ps(u, _mm256_cvtepi32_ps(ku));
        let fy = _mm256_sub_ps(v, _mm256_cvtepi32_ps(kv));
        let shift = _mm_cvtsi32_si128(g.shift as i32);
        let mask = _mm256_set1_epi32(g.mask as i32);
        let cell = _mm256_add_epi32(
            _mm256_mullo_epi32(_mm256_srl_epi32(kv, shift), _mm256_set1_epi32(g.gw as i32)),
            _mm256_srl_epi32(ku, shift),
        );
        let cell = _mm256_min_epu32(cell, _mm256_set1_epi32(last.0 as i32));
        // SAFETY: every lane of `cell` is ≤ last.0 < bases.len() ≤ i32::MAX (the caller's
        // contract), so each gathered u32 lies in `bases`.
        let base = unsafe { _mm256_i32gather_epi32::<4>(bases.as_ptr().cast::<i32>(), cell) };
        let offset = _mm256_add_epi32(
            _mm256_mullo_epi32(_mm256_and_si256(kv, mask), _mm256_set1_epi32(g.stride as i32)),
            _mm256_and_si256(ku, mask),
        );
        (_mm256_min_epu32(_mm256_add_epi32(base, offset), _mm256_set1_epi32(last.1 as i32)), fx, fy)
    }

    /// Prefetches the lines `add_samples_avx2` would read first for each ray.
    ///
    /// # Safety
    /// As [`add_samples_avx2`].
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn prefetch_samples_avx2(
        rays: [&[f32]; 2],
        map: &TexelAffine,
        span: [f32; 2],
        g: &ViewGeom,
        bases: &[u32],
        plane: &[f32],
    ) {
        let n = rays[0].len().min(rays[1].len());
        let last = sample_limits(g, bases, plane);
        let stride = g.stride as usize;
        let mut lanes = [0_u32; 8];
        let mut i = 0;
        while i + 8 <= n {
            // SAFETY: i + 8 ≤ n ≤ the length of both ray slices.
            let (x, y) = unsafe {
                (_mm256_loadu_ps(rays[0].as_ptr().add(i)), _mm256_loadu_ps(rays[1].as_ptr().add(i)))
            };
            // SAFETY: AVX2 and the slices' bounds are this function's contract, and `last` comes
            // from `sample_limits` on these slices.
            let (index, _, _) = unsafe { indices(x, y, map, span, g, bases, last) };
            // SAFETY: `lanes` holds exactly eight u32.
            unsafe { _mm256_storeu_si256(lanes.as_mut_ptr().cast(), index) };
            for &k in &lanes {
                // SAFETY: k ≤ last.1 = plane.len() − stride − 2, so both addresses lie inside
                // `plane`; a prefetch reads nothing architecturally.
                unsafe {
                    let p = plane.as_ptr().add(k as usize);
                    _mm_prefetch::<_MM_HINT_T0>(p.cast());
                    _mm_prefetch::<_MM_HINT_T0>(p.add(stride).cast());
                }
            }
            i += 8;
        }
    }

    /// Eight photosites at a time with gathers, then the tail as the safe loop does it.
    ///
    /// # Safety
    /// The CPU must support AVX2. `bases` must not be empty and hold at most `i32::MAX`
    /// entries, and `plane.len()` must lie in `[stride + 2, i32::MAX]` ([`super::gathers_fit`]).
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn add_samples_avx2(
        rays: [&[f32]; 2],
        acc: &mut [f32],
        map: &TexelAffine,
        span: [f32; 2],
        g: &ViewGeom,
        bases: &[u32],
        plane: &[f32],
    ) {
        let n = acc.len().min(rays[0].len()).min(rays[1].len());
        let last = sample_limits(g, bases, plane);
        let stride = _mm256_set1_epi32(g.stride as i32);
        let one = _mm256_set1_epi32(1);
        let (xs, ys) = (rays[0].as_ptr(), rays[1].as_ptr());
        let plane_p = plane.as_ptr();
        let mut i = 0;
        while i + 8 <= n {
            // SAFETY: i + 8 ≤ n ≤ the length of `xs`, `ys` and `acc`.
            let (x, y) = unsafe { (_mm256_loadu_ps(xs.add(i)), _mm256_loadu_ps(ys.add(i))) };
            // SAFETY: as in `prefetch_samples_avx2`.
            let (index, fx, fy) = unsafe { indices(x, y, map, span, g, bases, last) };
            let right = _mm256_add_epi32(index, one);
            let below = _mm256_add_epi32(index, stride);
            let below_right = _mm256_add_epi32(below, one);
            // SAFETY: every lane of `index` is ≤ last.1 = plane.len() − stride − 2 (≤ i32::MAX,
            // so the lanes are non-negative as i32), so index + stride + 1 < plane.len().
            let (v00, v10, v01, v11) = unsafe {
                (
                    _mm256_i32gather_ps::<4>(plane_p, index),
                    _mm256_i32gather_ps::<4>(plane_p, right),
                    _mm256_i32gather_ps::<4>(plane_p, below),
                    _mm256_i32gather_ps::<4>(plane_p, below_right),
                )
            };
            let top = _mm256_add_ps(v00, _mm256_mul_ps(_mm256_sub_ps(v10, v00), fx));
            let bottom = _mm256_add_ps(v01, _mm256_mul_ps(_mm256_sub_ps(v11, v01), fx));
            let sample = _mm256_add_ps(top, _mm256_mul_ps(_mm256_sub_ps(bottom, top), fy));
            // SAFETY: i + 8 ≤ acc.len().
            unsafe {
                let p = acc.as_mut_ptr().add(i);
                _mm256_storeu_ps(p, _mm256_add_ps(_mm256_loadu_ps(p), sample));
            }
            i += 8;
        }
        // The tail: the safe loop itself.
        super::add_samples([&rays[0][i..n], &rays[1][i..n]], &mut acc[i..n], map, span, g, bases, plane);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::stream_rng;
    use rand::Rng;

    /// Random rays through a random map over a random block of tiles, some far outside it (so
    /// the clamps bind): the dispatched copy gives the safe loop's bits.
    #[test]
    fn the_dispatched_copy_gives_the_baseline_bits() {
        let mut rng = stream_rng(5, "simd-test", &[]);
        let g = ViewGeom { shift: 5, mask: 31, stride: 33, gw: 3 };
        let tiles = 6;
        let plane: Vec<f32> = (0..tiles * 33 * 33 + 7).map(|_| rng.random::<f32>()).collect();
        let bases: Vec<u32> = (0..tiles as u32).rev().map(|s| s * 33 * 33).collect();
        let span = [3.0 * 32.0 - 1.0, 2.0 * 32.0 - 1.0];
        for trial in 0..50 {
            let n = 1 + trial * 7;
            let angle: f32 = rng.random::<f32>() * 6.3;
            let scale = 2.0 + rng.random::<f32>() * 3.0;
            let (s, c) = angle.sin_cos();
            let map = TexelAffine { a: [c * scale, -s * scale, 48.0, s * scale, c * scale, 32.0] };
            let spread = if trial % 5 == 0 { 100.0 } else { 10.0 };
            let xs: Vec<f32> = (0..n).map(|_| (rng.random::<f32>() - 0.5) * spread).collect();
            let ys: Vec<f32> = (0..n).map(|_| (rng.random::<f32>() - 0.5) * spread).collect();
            let start: Vec<f32> = (0..n).map(|_| rng.random::<f32>()).collect();
            let (mut base, mut best) = (start.clone(), start);
            add_samples([&xs, &ys], &mut base, &map, span, &g, &bases, &plane);
            add_samples_best([&xs, &ys], &mut best, &map, span, &g, &bases, &plane);
            assert!(
                base.iter().zip(&best).all(|(a, b)| a.to_bits() == b.to_bits()),
                "trial {trial} on {}",
                crate::simd::isa()
            );
        }
    }
}
