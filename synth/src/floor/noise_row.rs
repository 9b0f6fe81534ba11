//! The matrix texture's fine noise along a texel row with AVX2: a copy of the safe loop
//! [`apply_noise_row`], four texels at a time.
//!
//! Every texel of every floor tile goes through that loop (about 6.6 · 10⁴ a tile), and it was
//! most of the granule raster's own time: a floor, a conversion and three bounds checks a texel
//! kept the compiler from vectorising it. This copy takes the floor with `vroundpd`, which gives
//! the same integer as the safe loop's for every coordinate of a floor (|x| < 2⁵³ noise cells),
//! reads each texel's two pairs of lattice values with two 64-bit loads, and does the rest in
//! four f32 lanes: the same IEEE operations in the same order, so the same bits (tested below)
//! wherever the safe loop's own indices are in bounds (the row's contract). Its lattice indices
//! are clamped to the row, so each read is in bounds whatever its inputs.
//! With `crate::simd` and `floor::view::gather`, the only `unsafe` of koala-synth.

use super::matrix::{MatrixRun, NoiseRow, apply_noise_row};

/// [`apply_noise_row`] on the best copy for this CPU.
#[inline]
pub(crate) fn apply_noise_row_best(run: &MatrixRun, row: &NoiseRow<'_>, xs: &[f64], out: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if crate::simd::avx2()
        && row.lo.len() == row.hi.len()
        && row.lo.len() >= 2
        && row.lo.len() <= i32::MAX as usize
    {
        #[allow(unsafe_code)]
        // SAFETY: `avx2()` is true only when the running CPU reports AVX2, the only feature the
        // copy enables; the copy's own reads are justified where it makes them.
        unsafe {
            return x86::apply_noise_row_avx2(run, row, xs, out);
        }
    }
    apply_noise_row(run, row, xs, out)
}

#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod x86 {
    use std::arch::x86_64::*;

    use super::super::matrix::{MatrixRun, NoiseRow, apply_noise_row};

    /// Four texels at a time, then the safe loop for the last 0–3.
    ///
    /// # Safety
    /// The CPU must support AVX2, and `row.lo` and `row.hi` must have the same length, at least
    /// 2 and at most `i32::MAX`.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn apply_noise_row_avx2(
        run: &MatrixRun,
        row: &NoiseRow<'_>,
        xs: &[f64],
        out: &mut [f32],
    ) {
        let n = xs.len().min(out.len());
        let last = (row.lo.len() - 2) as i32;
        let inv = _mm256_set1_pd(run.inv_noise_m);
        let k0 = _mm256_set1_pd(row.k0 as f64);
        let (zero_i, last_i) = (_mm_setzero_si128(), _mm_set1_epi32(last));
        let (one, two, three) = (_mm_set1_ps(1.0), _mm_set1_ps(2.0), _mm_set1_ps(3.0));
        let (sy, factor, zero) = (_mm_set1_ps(run.sy), _mm_set1_ps(run.noise_factor), _mm_setzero_ps());
        let (lo, hi) = (row.lo.as_ptr(), row.hi.as_ptr());
        let mut j = 0;
        while j + 4 <= n {
            // SAFETY: j + 4 ≤ n ≤ xs.len() and out.len().
            let (x, value) =
                unsafe { (_mm256_loadu_pd(xs.as_ptr().add(j)), _mm_loadu_ps(out.as_ptr().add(j))) };
            let gx = _mm256_mul_pd(x, inv);
            let k = _mm256_floor_pd(gx);
            let tx = _mm256_cvtpd_ps(_mm256_sub_pd(gx, k));
            let sx = _mm_mul_ps(_mm_mul_ps(tx, tx), _mm_sub_ps(three, _mm_mul_ps(two, tx)));
            let i = _mm_min_epi32(_mm_max_epi32(_mm256_cvtpd_epi32(_mm256_sub_pd(k, k0)), zero_i), last_i);
            let at = [
                _mm_cvtsi128_si32(i) as usize,
                _mm_extract_epi32::<1>(i) as usize,
                _mm_extract_epi32::<2>(i) as usize,
                _mm_extract_epi32::<3>(i) as usize,
            ];
            // SAFETY: every index is clamped to [0, len - 2], so i + 1 < len in both rows.
            let ((n00, n10), (n01, n11)) = unsafe { (pairs(lo, &at), pairs(hi, &at)) };
            let n0 = _mm_add_ps(n00, _mm_mul_ps(_mm_sub_ps(n10, n00), sx));
            let n1 = _mm_add_ps(n01, _mm_mul_ps(_mm_sub_ps(n11, n01), sx));
            let noise = _mm_add_ps(n0, _mm_mul_ps(_mm_sub_ps(n1, n0), sy));
            let value = _mm_mul_ps(value, _mm_add_ps(one, _mm_mul_ps(factor, noise)));
            // `maxps value, 0`: value where it is above 0, else +0 (NaN and -0 included), as
            // the safe loop's `clamp_at_zero`.
            let value = _mm_max_ps(value, zero);
            // SAFETY: as the load above.
            unsafe { _mm_storeu_ps(out.as_mut_ptr().add(j), value) };
            j += 4;
        }
        apply_noise_row(run, row, &xs[j..n], &mut out[j..n]);
    }

    /// Each texel's `(v[i], v[i + 1])` of one lattice row as one 64-bit load, two texels a
    /// register (`[a0, b0, a1, b1]`, `[a2, b2, a3, b3]`), split into the a and the b lanes.
    ///
    /// # Safety
    /// The CPU must support AVX2, and `v.add(i + 1)` must be readable for each `i` of `at`.
    #[target_feature(enable = "avx2")]
    #[inline]
    unsafe fn pairs(v: *const f32, at: &[usize; 4]) -> (__m128, __m128) {
        // SAFETY: the caller's condition; `_mm_loadu_si64` reads 8 bytes at any alignment
        // (the pairs of a `[f32]` start at 4-byte boundaries).
        let pair = |t: usize| unsafe { _mm_loadu_si64(v.add(at[t]).cast::<u8>()) };
        let l = _mm_castsi128_ps(_mm_unpacklo_epi64(pair(0), pair(1)));
        let h = _mm_castsi128_ps(_mm_unpacklo_epi64(pair(2), pair(3)));
        (_mm_shuffle_ps::<0b10_00_10_00>(l, h), _mm_shuffle_ps::<0b11_01_11_01>(l, h))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::floor::FloorRecipe;
    use crate::floor::matrix::testing::noise_lattice;
    use crate::floor::model::Model;

    /// The best copy gives the safe loop's bits on rows of a real floor: every length up to
    /// a few lanes (the tail), both signs of x, and values that the clamp at 0 meets.
    #[test]
    fn the_best_copy_gives_the_safe_loops_bits() {
        let model = Model::new(13, FloorRecipe::default());
        let m = 2.9e-5;
        let mut checked = 0;
        for row in 0..60 {
            let y = -2.0 + row as f64 * 6.1 * m;
            let x0 = if row % 2 == 0 { -0.0071 } else { 3.2 };
            let len = if row < 20 { row } else { 257 };
            let xs: Vec<f64> = (0..len).map(|i| x0 + i as f64 * m).collect();
            let Some(&first) = xs.first() else { continue };
            let c = model.matrix_cell([first, y]);
            let run = MatrixRun::new(&model, y, model.features_around(c, |a, b| model.feature(a, b)));
            let start: Vec<f32> =
                (0..len).map(|i| 0.6 + (i % 17) as f32 * 0.05 - (i % 29 == 3) as u8 as f32).collect();
            let (k0, lo, hi) = noise_lattice(&model, &xs, y);
            let noise_row = NoiseRow { k0, lo: &lo, hi: &hi };
            let (mut safe, mut best) = (start.clone(), start.clone());
            apply_noise_row(&run, &noise_row, &xs, &mut safe);
            apply_noise_row_best(&run, &noise_row, &xs, &mut best);
            for (i, (a, b)) in safe.iter().zip(&best).enumerate() {
                assert_eq!(a.to_bits(), b.to_bits(), "row {row}, texel {i}: {a} against {b}");
            }
            checked += len;
        }
        assert!(checked > 10_000);
    }
}
