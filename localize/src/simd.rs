//! Run-time CPU dispatch for koala's hot loops (the native backend's convolutions, pooling and
//! dense layer; SIFT's blur, extrema and descriptor; CenSure's filters; SEG's patch sampler; the
//! kNN dot products; the IVF-SQ8 integer kernel): koala-localize's only `unsafe` source text.
//!
//! The loops are plain safe Rust in the modules that own them. Each owner instantiates
//! [`dispatched!`] next to its loop, which compiles the loop twice: for the baseline target
//! (SSE2 on x86-64), and inside a function with AVX2 enabled, where the compiler vectorises the
//! same loops eight lanes wide. The AVX2 copy is called only after the CPU has been seen to
//! support AVX2, which is the one condition that makes calling a `#[target_feature]` function
//! sound. FMA is deliberately not enabled: Rust never fuses a product and a sum on its own, so
//! both copies do the same IEEE operations in the same order and give the same bits, on any
//! x86-64 CPU (the owners' tests compare the two copies; SIFT's keypoint search and CenSure's
//! filters are checked instead against committed OpenCV output, on whichever copy runs).
//!
//! The IVF-SQ8 and 4-bit fast-scan kernels are the exception: they are written here with AVX2
//! intrinsics ([`tile_scores_i8_avx2`], [`pq4_block_sums_avx2`]); their loads rely on the
//! slice lengths they check on entry.
//!
//! This module imports nothing from the rest of the crate: the owners depend on it, never the
//! reverse.
//!
//! [`force_baseline`] (the CLI's `KOALA_NATIVE_SIMD=off`) forces the baseline copies (for
//! measuring what AVX2 gives).

use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, Ordering};

static BASELINE_ONLY: AtomicBool = AtomicBool::new(false);

/// From now on, run every AVX2 loop on its baseline copy (`true`) or on the best copy for this
/// CPU (`false`, the default). The results are the same either way; it is for measuring what
/// AVX2 gives. The CLI and the benches call it for `KOALA_NATIVE_SIMD=off`: the library never
/// reads the environment.
pub fn force_baseline(on: bool) {
    BASELINE_ONLY.store(on, Ordering::Relaxed);
}

/// The environment variable through which a front end (the CLI, the Python module, the
/// benches) asks for [`force_baseline`]: `KOALA_NATIVE_SIMD=off`.
pub const BASELINE_ENV: &str = "KOALA_NATIVE_SIMD";

/// Whether a value of [`BASELINE_ENV`] asks for the baseline copies: `off`, in any case, spaces
/// around it ignored. The library never reads the environment: the front end passes the value
/// it read (`None` when the variable is unset), so every front end keeps the one rule.
pub fn baseline_requested(value: Option<&str>) -> bool {
    value.is_some_and(|v| v.trim().eq_ignore_ascii_case("off"))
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
/// on the baseline one. Invoked by the module that owns `$kernel`.
macro_rules! dispatched {
    ($(#[$doc:meta])* $name:ident, $avx2:ident, $kernel:path, ($($arg:ident: $ty:ty),*) $(-> $ret:ty)?) => {
        $(#[$doc])*
        pub(crate) fn $name($($arg: $ty),*) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            if $crate::simd::avx2() {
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
pub(crate) use dispatched;

/// The IVF-SQ8 tile kernel on AVX2 with `vpmaddwd` (two dimensions of eight rows a
/// multiply-add): the scores of the 32 codes of `tile` (pair layout, see
/// `geometry::sq8::tile_scores_i8`) against the weights `w`. Returns `false`, leaving `scores`
/// alone, where it cannot run (no AVX2, baseline forced, an odd `w` or a short `tile`); the
/// caller then runs its plain loop, which gives the same exact integer sums.
pub(crate) fn tile_scores_i8_avx2(tile: &[i8], w: &[i16], scores: &mut [i32; 32]) -> bool {
    #[cfg(target_arch = "x86_64")]
    if avx2() && w.len().is_multiple_of(2) && tile.len() >= w.len() / 2 * 64 {
        #[allow(unsafe_code)]
        // SAFETY: `avx2()` is true only when the running CPU reports AVX2, and the kernel
        // reads `w.len() / 2 * 64` bytes of `tile`, checked just above.
        unsafe {
            x86::tile_scores_i8_avx2(tile, w, scores);
        }
        return true;
    }
    let _ = (tile, w, scores);
    false
}

/// The 4-bit fast-scan block kernel on AVX2 with `vpshufb` (two sub-quantisers of 16 slots a
/// lookup): the 32 sums of a block's codes over a quantised table (layout in
/// `geometry::pq4`), and the mask of the slots whose sum is at least `least` (bit `i` for slot
/// `i`). Returns `None`, leaving `out` alone, where it cannot run (no AVX2, baseline forced, a
/// table that is not a whole number of 32-byte pairs, a short `block`); the caller then runs
/// its plain loop, which gives the same exact integer sums and mask.
pub(crate) fn pq4_block_sums_avx2(block: &[u8], lut: &[u8], least: u16, out: &mut [u16; 32]) -> Option<u32> {
    #[cfg(target_arch = "x86_64")]
    if avx2() && lut.len().is_multiple_of(32) && block.len() >= lut.len() {
        #[allow(unsafe_code)]
        // SAFETY: `avx2()` is true only when the running CPU reports AVX2, and the kernel
        // reads `lut.len()` bytes of `lut` and of `block`, checked just above.
        return Some(unsafe { x86::pq4_block_sums_avx2(block, lut, least, out) });
    }
    let _ = (block, lut, least, out);
    None
}

/// Asks the CPU to bring the cache line holding the start of `data` closer (a hint: it reads
/// nothing and cannot fault). For re-ranking, whose candidates lie at random in a large map.
#[inline(always)]
pub(crate) fn prefetch<T>(data: &[T]) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        #[allow(unsafe_code)]
        // SAFETY: a prefetch is only a hint; it never faults and does not read the memory
        // architecturally, and SSE (which has it) is part of the x86-64 baseline.
        unsafe {
            _mm_prefetch::<_MM_HINT_T0>(data.as_ptr().cast());
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = data;
}

#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod x86 {
    use std::arch::x86_64::{
        __m128i, __m256i, _mm_add_epi16, _mm_cmpeq_epi16, _mm_loadu_si128, _mm_max_epu16, _mm_movemask_epi8,
        _mm_packs_epi16, _mm_set1_epi16, _mm_storeu_si128, _mm_unpackhi_epi16, _mm_unpacklo_epi16,
        _mm256_add_epi16, _mm256_add_epi32, _mm256_and_si256, _mm256_castsi256_si128, _mm256_cvtepi8_epi16,
        _mm256_extracti128_si256, _mm256_loadu_si256, _mm256_madd_epi16, _mm256_set1_epi8, _mm256_set1_epi16,
        _mm256_set1_epi32, _mm256_setzero_si256, _mm256_shuffle_epi8, _mm256_srli_epi16, _mm256_storeu_si256,
    };

    /// The AVX2 copy of the 4-bit block kernel. Safety: AVX2 present; `lut.len()` a multiple
    /// of 32 and `block.len() >= lut.len()`.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn pq4_block_sums_avx2(
        block: &[u8],
        lut: &[u8],
        least: u16,
        out: &mut [u16; 32],
    ) -> u32 {
        let nibble = _mm256_set1_epi8(0x0f);
        let low_byte = _mm256_set1_epi16(0x00ff);
        // u16 lanes: lane j of the low half is sub-quantiser 2p's slot 2j (`even`) or 2j + 1
        // (`odd`), of the high half sub-quantiser 2p + 1's; `lo` for slots 0..16, `hi` 16..32.
        let (mut lo_even, mut lo_odd) = (_mm256_setzero_si256(), _mm256_setzero_si256());
        let (mut hi_even, mut hi_odd) = (_mm256_setzero_si256(), _mm256_setzero_si256());
        for p in 0..lut.len() / 32 {
            // SAFETY: bytes 32p .. 32p + 32 lie within `lut` and `block` (the caller's bound).
            let (codes, table) = unsafe {
                (
                    _mm256_loadu_si256(block.as_ptr().wrapping_add(32 * p).cast::<__m256i>()),
                    _mm256_loadu_si256(lut.as_ptr().wrapping_add(32 * p).cast::<__m256i>()),
                )
            };
            let lo = _mm256_shuffle_epi8(table, _mm256_and_si256(codes, nibble));
            let hi = _mm256_shuffle_epi8(table, _mm256_and_si256(_mm256_srli_epi16::<4>(codes), nibble));
            lo_even = _mm256_add_epi16(lo_even, _mm256_and_si256(lo, low_byte));
            lo_odd = _mm256_add_epi16(lo_odd, _mm256_srli_epi16::<8>(lo));
            hi_even = _mm256_add_epi16(hi_even, _mm256_and_si256(hi, low_byte));
            hi_odd = _mm256_add_epi16(hi_odd, _mm256_srli_epi16::<8>(hi));
        }
        // Both halves (the two sub-quantisers of every pair) added, then even and odd slots
        // interleaved back into slot order.
        let lo_even = _mm_add_epi16(_mm256_castsi256_si128(lo_even), _mm256_extracti128_si256::<1>(lo_even));
        let lo_odd = _mm_add_epi16(_mm256_castsi256_si128(lo_odd), _mm256_extracti128_si256::<1>(lo_odd));
        let hi_even = _mm_add_epi16(_mm256_castsi256_si128(hi_even), _mm256_extracti128_si256::<1>(hi_even));
        let hi_odd = _mm_add_epi16(_mm256_castsi256_si128(hi_odd), _mm256_extracti128_si256::<1>(hi_odd));
        let q = [
            _mm_unpacklo_epi16(lo_even, lo_odd),
            _mm_unpackhi_epi16(lo_even, lo_odd),
            _mm_unpacklo_epi16(hi_even, hi_odd),
            _mm_unpackhi_epi16(hi_even, hi_odd),
        ];
        // sum >= least  <=>  max(sum, least) == sum (unsigned).
        let t = _mm_set1_epi16(least as i16);
        let ge = |v: __m128i| _mm_cmpeq_epi16(_mm_max_epu16(v, t), v);
        let low = _mm_movemask_epi8(_mm_packs_epi16(ge(q[0]), ge(q[1]))) as u32;
        let high = _mm_movemask_epi8(_mm_packs_epi16(ge(q[2]), ge(q[3]))) as u32;
        for (j, v) in q.iter().enumerate() {
            // SAFETY: `out` holds 32 u16, so lanes 8j .. 8j + 8 are in bounds.
            unsafe { _mm_storeu_si128(out.as_mut_ptr().wrapping_add(8 * j).cast::<__m128i>(), *v) };
        }
        low | (high << 16)
    }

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
mod env_tests {
    use super::baseline_requested;

    #[test]
    fn only_off_in_any_case_asks_for_the_baseline() {
        assert!(!baseline_requested(None));
        assert!(baseline_requested(Some("off")));
        assert!(baseline_requested(Some(" OFF\n")));
        for other in ["", "on", "0", "false", "of"] {
            assert!(!baseline_requested(Some(other)), "{other:?}");
        }
    }
}
