//! Seeded, portable random streams.
//!
//! Every random number in koala comes from a [`ChaCha8Rng`] (or, for bulk draws, its block
//! generator [`ChaCha8Core`]) whose seed is derived from the
//! scenario seed, a stream name and a list of indices (cell coordinates, frame index, …) by
//! [`derive_seed`]. Adding a new stream never shifts the others, and any cell or frame can be
//! reproduced alone.

use rand::SeedableRng;
use rand_chacha::rand_core::block::BlockRngCore;
pub use rand_chacha::{ChaCha8Core, ChaCha8Rng};

/// SplitMix64 finaliser: a fast, well-mixed 64-bit bijection.
#[inline]
pub const fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Stable 64-bit hash of a stream name (FNV-1a, then mixed). Never changes between versions.
pub const fn stream_id(name: &str) -> u64 {
    let bytes = name.as_bytes();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut i = 0;
    while i < bytes.len() {
        h ^= bytes[i] as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
        i += 1;
    }
    mix64(h)
}

/// Derives the seed of a named sub-stream: `hash(seed, stream, indices…)`.
///
/// Signed indices (cell coordinates) are passed as `i64 as u64`.
pub fn derive_seed(seed: u64, stream: &str, indices: &[u64]) -> u64 {
    let mut h = mix64(seed ^ stream_id(stream));
    for (k, &i) in indices.iter().enumerate() {
        h = mix64(h ^ mix64(i.wrapping_add((k as u64 + 1).wrapping_mul(0x9e37_79b9_7f4a_7c15))));
    }
    h
}

/// A ChaCha8 generator for the named sub-stream.
pub fn stream_rng(seed: u64, stream: &str, indices: &[u64]) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(derive_seed(seed, stream, indices))
}

/// The block generator behind [`stream_rng`] for the named sub-stream, for bulk draws: a
/// different stream from [`stream_rng`]'s of the same name.
pub fn stream_core(seed: u64, stream: &str, indices: &[u64]) -> ChaCha8Core {
    ChaCha8Core::seed_from_u64(derive_seed(seed, stream, indices))
}

/// Fills `out` with the core's next 32-bit outputs, a 64-word batch at a time (the last batch
/// is cut to fit): straight block copies, without a buffered generator's per-word steps.
pub fn fill_words(core: &mut ChaCha8Core, out: &mut [u32]) {
    let mut batch = <ChaCha8Core as BlockRngCore>::Results::default();
    for chunk in out.chunks_mut(64) {
        core.generate(&mut batch);
        chunk.copy_from_slice(&batch.as_ref()[..chunk.len()]);
    }
}

/// Uniform value in [0, 1) from a hash, for counter-based noise where a generator is too heavy.
#[inline]
pub fn hash_unit(h: u64) -> f64 {
    (h >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn streams_are_independent_and_stable() {
        assert_ne!(derive_seed(1, "floor", &[0, 0]), derive_seed(1, "floor", &[0, 1]));
        assert_ne!(derive_seed(1, "floor", &[0, 1]), derive_seed(1, "floor", &[1, 0]));
        assert_ne!(derive_seed(1, "floor", &[]), derive_seed(1, "noise", &[]));
        assert_ne!(derive_seed(1, "floor", &[]), derive_seed(2, "floor", &[]));
        // Pinned value: a change here shifts every dataset koala has ever written.
        assert_eq!(derive_seed(42, "floor", &[3, 7]), 0x2fd1_176d_ec01_e08a);
        let a: u64 = stream_rng(7, "x", &[1]).random();
        let b: u64 = stream_rng(7, "x", &[1]).random();
        assert_eq!(a, b);
    }

    #[test]
    fn hash_unit_in_range() {
        for i in 0..1000 {
            let u = hash_unit(mix64(i));
            assert!((0.0..1.0).contains(&u));
        }
    }
}
