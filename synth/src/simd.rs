//! Run-time CPU dispatch for koala-synth's hot loops: [`force_baseline`], the AVX2 check and
//! the [`dispatched!`] macro that the loops' owners (`floor::matrix`, `camera::noise`,
//! `camera::develop`) instantiate next to their safe loops. The hand-written AVX2 gathers of
//! the exposure live with the loop they copy, in `floor::view::gather`, and those of the matrix
//! texture's fine noise in `floor::noise_row`. Those three files hold koala-synth's only
//! `unsafe`.
//!
//! A dispatched loop is compiled twice: for the baseline target, and inside a function with
//! AVX2 enabled, which the compiler vectorises wider. Both copies do the same IEEE
//! single-precision operations in the same order (no FMA: Rust never fuses on its own) and give
//! the same bits on any x86-64 CPU (each owner's tests compare them; the matrix runs are
//! compared with the point query, `floor::matrix::tests`). [`force_baseline`] (the
//! CLI's `KOALA_NATIVE_SIMD=off`) forces the baseline copies, as it does for koala-localize's
//! loops.
//!
//! This module imports nothing from the rest of the crate: the owners depend on it, never the
//! reverse.

use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, Ordering};

static BASELINE_ONLY: AtomicBool = AtomicBool::new(false);

/// From now on, run every loop on its baseline copy (`true`) or on the best copy for this CPU
/// (`false`, the default). The results are the same either way; it is for measuring what AVX2
/// gives. The CLI and the benches call it for `KOALA_NATIVE_SIMD=off`: the library never reads
/// the environment.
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

/// The instruction set the camera's inner loops run with on this CPU: `avx2` or `baseline`.
pub fn isa() -> &'static str {
    if avx2() { "avx2" } else { "baseline" }
}

/// Defines `$name`, which runs the safe `$kernel` on its AVX2 copy `$avx2` (the same code,
/// compiled with AVX2 enabled, which the compiler vectorises wider) when [`avx2`] says so, else
/// on the baseline one. The same macro as koala-localize's `simd.rs` (the crates share no code).
/// Invoked by the module that owns `$kernel`.
macro_rules! dispatched {
    ($(#[$doc:meta])* $name:ident, $avx2:ident, $kernel:path, ($($arg:ident: $ty:ty),*)) => {
        $(#[$doc])*
        pub(crate) fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            if $crate::simd::avx2() {
                #[allow(unsafe_code)]
                // SAFETY: `avx2()` is true only when the running CPU reports AVX2, the only
                // feature the AVX2 copy enables; the copy is safe code.
                unsafe {
                    return $avx2($($arg),*);
                }
            }
            $kernel($($arg),*)
        }

        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2")]
        fn $avx2($($arg: $ty),*) {
            $kernel($($arg),*)
        }
    };
}
pub(crate) use dispatched;
