//! Run-time CPU dispatch for koala's hot loops (the native backend's convolutions, pooling and
//! dense layer; the kNN dot products; the IVF-SQ8 integer kernel): koala-localize's only
//! `unsafe`.
//!
//! The loops (in `model/native/kernels.rs` and `geometry/knn.rs`) are plain safe Rust. Each is
//! compiled here twice (the IVF-SQ8 kernel is the exception: it is written with AVX2
//! intrinsics, and its loads also rely on the slice lengths checked on entry, see below): for the baseline target (SSE2 on x86-64), and inside a function with
//! AVX2 enabled, where the compiler vectorises the same loops eight lanes wide (`dispatched!`).
//! The AVX2 copy is called only after the CPU has been seen to support AVX2, which is the one
//! condition that makes calling a `#[target_feature]` function sound. FMA is deliberately not enabled: Rust never fuses a
//! product and a sum on its own, so both copies do the same IEEE operations in the same order
//! and give the same bits, on any x86-64 CPU (tested in `tests` below).
//!
//! [`force_baseline`] (the CLI's `KOALA_NATIVE_SIMD=off`) forces the baseline copies (for
//! measuring what AVX2 gives).

use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, Ordering};

use crate::Keypoint;
use crate::censure::response::{FilterPlan, ResponseMaps};
use crate::geometry::knn;
use crate::model::native::kernels::{self, ConvGeom};
use crate::seg::patch::PatchFrame;
use crate::sift::describe::DESCR_LEN;
use crate::sift::detect::DetectParams;
use crate::sift::pyramid::{BlurScratch, GaussianPyramid, Plane};

static BASELINE_ONLY: AtomicBool = AtomicBool::new(false);

/// From now on, run every AVX2 loop on its baseline copy (`true`) or on the best copy for this
/// CPU (`false`, the default). The results are the same either way; it is for measuring what
/// AVX2 gives. The CLI and the benches call it for `KOALA_NATIVE_SIMD=off`: the library never
/// reads the environment.
pub fn force_baseline(on: bool) {
    BASELINE_ONLY.store(on, Ordering::Relaxed);
}

/// Whether the AVX2 copies run: the CPU has AVX2 and [`force_baseline`] is off.
pub(crate) fn avx2() -> bool {
    static AVX2: OnceLock<bool> = OnceLock::new();
    !BASELINE_ONLY.load(Ordering::Relaxed) && *AVX2.get_or_init(detected)
}

#[cfg(target_arch = "x86_64")]
fn detected() -> bool {
    std::arch::is_x86_feature_detected!("avx2")
}

#[cfg(not(target_arch = "x86_64"))]
fn detected() -> bool {
    false
}

/// The instruction set koala's hot loops run with on this CPU, for reports: `avx2` or
/// `baseline`.
pub fn isa() -> &'static str {
    if avx2() { "avx2" } else { "baseline" }
}

/// Defines `$name`, which runs `$kernel` on its AVX2 copy `$avx2` when [`avx2`] says so, else
/// on the baseline one.
macro_rules! dispatched {
    ($(#[$doc:meta])* $name:ident, $avx2:ident, $kernel:path, ($($arg:ident: $ty:ty),*) $(-> $ret:ty)?) => {
        $(#[$doc])*
        pub(crate) fn $name($($arg: $ty),*) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            if avx2() {
                #[allow(unsafe_code)]
                // SAFETY: `avx2()` is true only when the running CPU reports AVX2, the only
                // feature the AVX2 copy enables.
                unsafe {
                    return $avx2($($arg),*);
                }
            }
            $kernel($($arg),*)
        }

        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2")]
        fn $avx2($($arg: $ty),*) $(-> $ret)? {
            $kernel($($arg),*)
        }
    };
}

dispatched!(
    /// [`kernels::conv`] on the best copy for this CPU.
    conv, conv_avx2, kernels::conv,
    (g: &ConvGeom, input: &[f32], packed: &[f32], bias: &[f32], out: &mut [f32], padded: &mut Vec<f32>)
);

dispatched!(
    /// [`kernels::depthwise`] on the best copy for this CPU.
    depthwise, depthwise_avx2, kernels::depthwise,
    (g: &ConvGeom, input: &[f32], weights: &[f32], bias: &[f32], out: &mut [f32], padded: &mut Vec<f32>)
);

dispatched!(
    /// [`kernels::max_pool`] on the best copy for this CPU.
    max_pool, max_pool_avx2, kernels::max_pool,
    (g: &ConvGeom, input: &[f32], out: &mut [f32], padded: &mut Vec<f32>)
);

dispatched!(
    /// [`kernels::dense`] on the best copy for this CPU.
    dense, dense_avx2, kernels::dense,
    (x: &[f32], w: &[f32], bias: &[f32], out: &mut [f32])
);

dispatched!(
    /// [`crate::sift::describe::descriptor`] on the best copy for this CPU (the AVX2 copy floors
    /// with `vroundss` where the baseline calls libm's `floorf`; same bits).
    sift_descriptor, sift_descriptor_avx2, crate::sift::describe::descriptor,
    (img: &Plane, x: f32, y: f32, ori_deg: f32, scl: f32, dst: &mut [f32; DESCR_LEN])
);

dispatched!(
    /// [`crate::sift::pyramid::blur`] on the best copy for this CPU (eight lanes where the
    /// baseline compiles to four).
    sift_blur, sift_blur_avx2, crate::sift::pyramid::blur,
    (src: &Plane, kernel: &[f32], scratch: &mut BlurScratch) -> Plane
);

dispatched!(
    /// [`crate::sift::detect::find_keypoints`] on the best copy for this CPU.
    sift_find_keypoints, sift_find_keypoints_avx2, crate::sift::detect::find_keypoints,
    (pyr: &GaussianPyramid, p: &DetectParams, out: &mut Vec<Keypoint>)
);

dispatched!(
    /// [`ResponseMaps::new`] (CenSure's star filters over the integral images) on the best
    /// copy for this CPU.
    censure_response, censure_response_avx2, ResponseMaps::new,
    (plan: &FilterPlan, width: usize, height: usize, gray: &[u8]) -> ResponseMaps
);

dispatched!(
    /// [`crate::seg::patch::cut_mask_patch`] on the best copy for this CPU (as
    /// [`sift_descriptor`], for the bilinear sampler's floors).
    cut_mask_patch, cut_mask_patch_avx2, crate::seg::patch::cut_mask_patch,
    (frame: &PatchFrame, columns: &[(usize, usize)], channels: usize, out: &mut [f32], classes: &[u8], size: (usize, usize))
);

dispatched!(
    /// [`crate::seg::patch::cut_rgb_patch`] on the best copy for this CPU (as [`cut_mask_patch`]).
    cut_rgb_patch, cut_rgb_patch_avx2, crate::seg::patch::cut_rgb_patch,
    (frame: &PatchFrame, columns: &[(usize, usize)], channels: usize, out: &mut [f32], rgb: &[u8], size: (usize, usize))
);

dispatched!(
    /// [`knn::tile_scores`] for tiles of 32 rows on the best copy for this CPU.
    tile_scores, tile_scores_avx2, knn::tile_scores::<32>,
    (tile: &[f32], q: &[f32], scores: &mut [f32; 32])
);

/// [`sq8::tile_scores_i8`](crate::geometry::sq8::tile_scores_i8) for tiles of 32 codes: on
/// AVX2 with `vpmaddwd` (two dimensions of eight rows a multiply-add), else the plain loop.
/// Both are exact integer sums, so they give the same scores.
pub(crate) fn tile_scores_i8(tile: &[i8], w: &[i16], scores: &mut [i32; 32]) {
    #[cfg(target_arch = "x86_64")]
    if avx2() && w.len().is_multiple_of(2) && tile.len() >= w.len() / 2 * 64 {
        #[allow(unsafe_code)]
        // SAFETY: `avx2()` is true only when the running CPU reports AVX2, and the kernel
        // reads `w.len() / 2 * 64` bytes of `tile`, checked just above.
        unsafe {
            return x86::tile_scores_i8_avx2(tile, w, scores);
        }
    }
    crate::geometry::sq8::tile_scores_i8::<32>(tile, w, scores)
}

#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod x86 {
    use std::arch::x86_64::{
        __m128i, __m256i, _mm_loadu_si128, _mm256_add_epi32, _mm256_cvtepi8_epi16, _mm256_madd_epi16,
        _mm256_set1_epi32, _mm256_setzero_si256, _mm256_storeu_si256,
    };

    /// The AVX2 copy of the i8 tile kernel. Safety: AVX2 present; `w.len()` even and
    /// `tile.len() >= w.len() / 2 * 64`.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn tile_scores_i8_avx2(tile: &[i8], w: &[i16], scores: &mut [i32; 32]) {
        let mut acc: [__m256i; 4] = [_mm256_setzero_si256(); 4];
        for (p, wp) in w.chunks_exact(2).enumerate() {
            // (w0, w1) in every 32-bit lane: the pair each row's two codes multiply.
            let pair = _mm256_set1_epi32(i32::from(wp[0] as u16) | (i32::from(wp[1]) << 16));
            let base = tile.as_ptr().wrapping_add(p * 64);
            for (j, a) in acc.iter_mut().enumerate() {
                // SAFETY: bytes p·64 + 16j .. + 16 lie within `tile` (the caller's bound).
                let bytes = unsafe { _mm_loadu_si128(base.wrapping_add(16 * j).cast::<__m128i>()) };
                // 16 bytes = 8 rows × (code of 2p, code of 2p + 1), widened to i16.
                let codes = _mm256_cvtepi8_epi16(bytes);
                *a = _mm256_add_epi32(*a, _mm256_madd_epi16(codes, pair));
            }
        }
        for (j, a) in acc.iter().enumerate() {
            // SAFETY: `scores` holds 32 i32, so lanes 8j .. 8j + 8 are in bounds.
            unsafe { _mm256_storeu_si256(scores.as_mut_ptr().wrapping_add(8 * j).cast::<__m256i>(), *a) };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::model::native::kernels::tests::values;

    #[test]
    fn the_dispatched_copies_give_the_baseline_bits() {
        let g = ConvGeom { cin: 8, h: 32, w: 40, cout: 12, kh: 3, kw: 3, stride: [1, 1], pads: [1, 1, 1, 1] };
        let input = values(g.cin * g.h * g.w, 4);
        let packed = kernels::pack_conv_weights(&g, &values(g.cout * g.cin * 9, 5));
        let bias = values(g.cout, 6);
        let n = g.cout * g.ho() * g.wo();
        let (mut base, mut best) = (vec![0.0f32; n], vec![0.0f32; n]);
        kernels::conv(&g, &input, &packed, &bias, &mut base, &mut Vec::new());
        conv(&g, &input, &packed, &bias, &mut best, &mut Vec::new());
        assert!(base.iter().zip(&best).all(|(a, b)| a.to_bits() == b.to_bits()), "conv on {}", isa());

        let dw = ConvGeom { cout: 8, stride: [2, 2], ..g };
        let weights = values(8 * 9, 10);
        let n = 8 * dw.ho() * dw.wo();
        let (mut base, mut best) = (vec![0.0f32; n], vec![0.0f32; n]);
        kernels::depthwise(&dw, &input, &weights, &bias, &mut base, &mut Vec::new());
        depthwise(&dw, &input, &weights, &bias, &mut best, &mut Vec::new());
        assert!(base.iter().zip(&best).all(|(a, b)| a.to_bits() == b.to_bits()), "depthwise on {}", isa());
        kernels::max_pool(&dw, &input, &mut base, &mut Vec::new());
        max_pool(&dw, &input, &mut best, &mut Vec::new());
        assert!(base.iter().zip(&best).all(|(a, b)| a.to_bits() == b.to_bits()), "max pool on {}", isa());

        let (x, w, b) = (values(300, 7), values(300 * 30, 8), values(30, 9));
        let (mut base, mut best) = ([0.0f32; 30], [0.0f32; 30]);
        kernels::dense(&x, &w, &b, &mut base);
        dense(&x, &w, &b, &mut best);
        assert!(base.iter().zip(&best).all(|(a, b)| a.to_bits() == b.to_bits()), "dense on {}", isa());

        let (tile, q) = (values(32 * 30, 11), values(30, 12));
        let (mut base, mut best) = ([0.0f32; 32], [0.0f32; 32]);
        knn::tile_scores(&tile, &q, &mut base);
        tile_scores(&tile, &q, &mut best);
        assert!(base.iter().zip(&best).all(|(a, b)| a.to_bits() == b.to_bits()), "tile scores on {}", isa());

        let codes: Vec<i8> = values(32 * 30, 13).iter().map(|v| (v * 127.0) as i8).collect();
        let w: Vec<i16> = values(30, 14).iter().map(|v| (v * 32767.0) as i16).collect();
        let (mut base, mut best) = ([0i32; 32], [0i32; 32]);
        crate::geometry::sq8::tile_scores_i8(&codes, &w, &mut base);
        tile_scores_i8(&codes, &w, &mut best);
        assert_eq!(base, best, "i8 tile scores on {}", isa());
        // Against a plain sum over the pair layout.
        for (r, &got) in base.iter().enumerate() {
            let want: i32 =
                (0..30).map(|d| i32::from(codes[(d / 2) * 64 + 2 * r + d % 2]) * i32::from(w[d])).sum();
            assert_eq!(got, want, "row {r}");
        }
    }
}
