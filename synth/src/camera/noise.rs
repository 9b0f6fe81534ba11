//! Stage 6 of a frame: photo-electrons to digital numbers, with Poisson shot noise, full-well
//! clipping, Gaussian read noise, analog gain and the ADC.
//!
//! The noise is drawn a block of photosites at a time: ChaCha8 blocks give two 32-bit uniforms
//! a photosite, and a branch-free Box–Muller transform in single precision
//! ([`gaussian_pairs`]) turns them into that photosite's two standard normals, one for shot
//! noise and one for read noise. The transform is plain slice code that the compiler
//! vectorises (eight lanes in [`crate::simd`]'s AVX2 copy, four on the baseline), with the same
//! IEEE operations in the same order on every CPU, so a frame's bytes do not depend on the
//! machine. Shot noise below [`POISSON_EXACT_MAX_MEAN`] electrons is drawn exactly, from a
//! second stream, as Poisson(n) + Poisson(f) of the mean's whole part n (a tabulated CDF) and
//! its fraction f (inverse transform).

use std::sync::LazyLock;

use rand::Rng;

use super::CameraConfig;
use crate::rng::{ChaCha8Rng, fill_words, stream_core, stream_rng};

/// Below this mean (electrons) shot noise is drawn exactly from the Poisson law (inverse
/// transform); above it, from the normal approximation N(λ, λ), whose error in the variance is
/// nil and in the skewness below 1/√30.
const POISSON_EXACT_MAX_MEAN: f64 = 30.0;
/// Photosites whose normals come from one fill of the generator.
const NOISE_BLOCK: usize = 1024;
/// 2⁻²⁴: a 24-bit integer to a uniform in [0, 1).
const INV_2_24: f32 = 1.0 / 16_777_216.0;

/// Two standard normals per pair of 32-bit uniforms (Box–Muller): `radius = √(−2 ln u₁)` with
/// u₁ in (0, 1] from the top 24 bits of `radii[i]`, and the angle 2π·u₂ from `angles[i]`.
/// `first[i] = radius · cos`, `second[i] = radius · sin`. Tails are cut at
/// √(48 ln 2) ≈ 5.77 σ (u₁ ≥ 2⁻²⁴), a probability of 8·10⁻⁹ a draw. Branch-free, with its own
/// logarithm and sine (no libm calls), so the loop vectorises; relative error below 10⁻⁶.
#[inline(always)]
pub(crate) fn gaussian_pairs(radii: &[u32], angles: &[u32], first: &mut [f32], second: &mut [f32]) {
    for (((&r, &t), a), b) in radii.iter().zip(angles).zip(first.iter_mut()).zip(second.iter_mut()) {
        // Wrapping integer arithmetic (it cannot wrap here) keeps the dev profile's overflow checks,
        // and their branches, out of the loop.
        let u1 = (r >> 8).wrapping_add(1) as i32 as f32 * INV_2_24;
        let radius = (-2.0 * ln_unit(u1)).sqrt();
        let (sin, cos) = sin_cos_turn(t);
        *a = radius * cos;
        *b = radius * sin;
    }
}

/// ln(u) for u in (0, 1], branch-free: u = 2ᵉ·m with m in [√½, √2), ln m = 2 atanh((m − 1)/(m + 1)).
#[inline(always)]
fn ln_unit(u: f32) -> f32 {
    const LN_2: f32 = std::f32::consts::LN_2;
    let bits = u.to_bits() as i32;
    // Shift the mantissa's range from [1, 2) to [√½, √2): 0x3f3504f3 is √½'s bits.
    let exponent = bits.wrapping_sub(0x3f35_04f3) >> 23;
    let m = f32::from_bits(bits.wrapping_sub(exponent.wrapping_shl(23)) as u32);
    let s = (m - 1.0) / (m + 1.0);
    let s2 = s * s;
    // 2 atanh(s) = 2 (s + s³/3 + s⁵/5 + s⁷/7 + s⁹/9), |s| ≤ 0.1716: the next term is below 10⁻¹⁰.
    let series = 2.0 * s * (1.0 + s2 * (1.0 / 3.0 + s2 * (1.0 / 5.0 + s2 * (1.0 / 7.0 + s2 * (1.0 / 9.0)))));
    exponent as f32 * LN_2 + series
}

/// (sin, cos) of 2π·b/2³², branch-free: the top two bits pick the quadrant, the next 24 the
/// angle x in [−π/4, π/4) about the quadrant's middle, and the quadrant's middle (an odd
/// multiple of π/4) rotates (sin x, cos x) by sign changes.
#[inline(always)]
fn sin_cos_turn(b: u32) -> (f32, f32) {
    const HALF_PI: f32 = std::f32::consts::FRAC_PI_2;
    const SQRT_HALF: f32 = std::f32::consts::FRAC_1_SQRT_2;
    let quadrant = b >> 30;
    let x = (((b >> 6) & 0x00ff_ffff) as i32 as f32 * INV_2_24 - 0.5) * HALF_PI;
    let x2 = x * x;
    // Taylor series to x⁹ and x⁸ on |x| ≤ π/4: errors below 4·10⁻⁸.
    let sin_x =
        x * (1.0 + x2 * (-1.0 / 6.0 + x2 * (1.0 / 120.0 + x2 * (-1.0 / 5040.0 + x2 * (1.0 / 362_880.0)))));
    let cos_x = 1.0
        + x2 * (-0.5
            + x2 * (1.0 / 24.0 + x2 * (-1.0 / 720.0 + x2 * (1.0 / 40_320.0 + x2 * (-1.0 / 3_628_800.0)))));
    // The quadrant's middle θ = (2q + 1)·π/4: cos θ is +, −, −, + and sin θ +, +, −, − (times
    // √½), as sign bits so that the loop stays branch-free.
    let cos_theta = f32::from_bits(SQRT_HALF.to_bits() ^ (((quadrant ^ (quadrant >> 1)) & 1) << 31));
    let sin_theta = f32::from_bits(SQRT_HALF.to_bits() ^ ((quadrant >> 1) << 31));
    // sin(θ + x) and cos(θ + x).
    (sin_theta * cos_x + cos_theta * sin_x, cos_theta * cos_x - sin_theta * sin_x)
}

/// The Poisson law of every whole mean from 1 to [`POISSON_EXACT_MAX_MEAN`]: its CDF up to
/// where the tail falls below 10⁻²⁰, and a guide table over it.
struct WholeMeans {
    /// `cdf[n - 1][k] = P(X ≤ k)` for X ~ Poisson(n).
    cdf: Vec<Vec<f64>>,
    /// `guide[n - 1][j]`: the first k with `cdf[n - 1][k] ≥ j / GUIDE`.
    guide: Vec<Vec<u16>>,
}

/// Guide-table entries a law: a draw then starts within a step or two of its value.
const GUIDE: usize = 64;

static WHOLE_MEANS: LazyLock<WholeMeans> = LazyLock::new(|| {
    let laws = (1..=POISSON_EXACT_MAX_MEAN as usize).map(|n| {
        let mean = n as f64;
        let mut p = (-mean).exp();
        let mut cdf = vec![p];
        let mut k = 0.0;
        while p > 1e-20 || k < mean {
            k += 1.0;
            p *= mean / k;
            cdf.push(cdf[cdf.len() - 1] + p);
        }
        let guide =
            (0..GUIDE).map(|j| cdf.partition_point(|&c| c < j as f64 / GUIDE as f64) as u16).collect();
        (cdf, guide)
    });
    let (cdf, guide) = laws.unzip();
    WholeMeans { cdf, guide }
});

/// The inverse transform from the first `k` on: the smallest k with `u ≤ P(X ≤ k)`, where
/// `p` and `cdf` are P(X = k) and P(X ≤ k) of Poisson(`mean`).
fn inverse_transform(mean: f64, u: f64, (mut k, mut p, mut cdf): (f64, f64, f64)) -> f64 {
    while u > cdf && p > 0.0 {
        k += 1.0;
        p *= mean / k;
        cdf += p;
    }
    k
}

/// One exact Poisson draw, for means up to [`POISSON_EXACT_MAX_MEAN`]: Poisson(n + f) is
/// Poisson(n) + Poisson(f) for the whole part n and the fraction f, the first by a guided search
/// of its tabulated CDF, the second by inverse transform (a step or two: f < 1).
fn poisson_small(rng: &mut ChaCha8Rng, mean: f64) -> f64 {
    if mean <= 0.0 {
        return 0.0;
    }
    let whole = mean.floor().min(POISSON_EXACT_MAX_MEAN);
    let fraction = mean - whole;
    let mut k = 0.0;
    if whole >= 1.0 {
        let n = whole as usize - 1;
        let (cdf, guide) = (&WHOLE_MEANS.cdf[n], &WHOLE_MEANS.guide[n]);
        let u: f64 = rng.random();
        let mut i = guide[((u * GUIDE as f64) as usize).min(GUIDE - 1)] as usize;
        while i < cdf.len() && u > cdf[i] {
            i += 1;
        }
        k = if i < cdf.len() {
            i as f64
        } else {
            // Beyond the table (a tail below 10⁻²⁰): go on from its last entry.
            let last = cdf.len() - 1;
            let p = cdf[last] - cdf[last - 1];
            inverse_transform(whole, u, (last as f64, p, cdf[last]))
        };
    }
    if fraction > 0.0 {
        let u: f64 = rng.random();
        let p = (-fraction).exp();
        k += inverse_transform(fraction, u, (0.0, p, p));
    }
    k
}

/// `x.round()` (half away from zero), bit for bit, without the libm call the baseline x86-64
/// target makes for it and branch-free, so that [`convert`] vectorises: below 2⁵²,
/// `(|x| + 2⁵²) − 2⁵²` is |x| rounded to the nearest integer (ties to even), exactly, from which
/// the truncation and the fraction follow exactly.
#[inline(always)]
fn round_half_away(x: f64) -> f64 {
    const EXACT: f64 = 4_503_599_627_370_496.0; // 2⁵²: from here on every f64 is an integer
    let a = x.abs();
    let nearest = (a + EXACT) - EXACT;
    let t = if nearest > a { nearest - 1.0 } else { nearest };
    let rounded = if a - t >= 0.5 { t + 1.0 } else { t };
    // The sign of a zero result follows x, as with `round`; NaN, infinities and values from 2⁵²
    // on are their own rounding.
    if a < EXACT { rounded.copysign(x) } else { x }
}

/// The loop-invariant part of [`convert`]: the effects that are off become neutral values.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Adc {
    /// Shot noise is on.
    shot: bool,
    /// Full well, electrons (infinite with saturation off).
    full_well_e: f64,
    /// Read noise σ, electrons (0 with read noise off).
    read_noise_e: f64,
    /// Digital numbers per electron.
    gain: f64,
    /// Black level, DN.
    black_dn: f64,
    /// The ADC rounds to whole numbers.
    quantise: bool,
    /// The ADC's range, DN (unbounded with saturation off).
    range_dn: [f64; 2],
}

impl Adc {
    /// The ADC of this camera.
    pub(crate) fn new(config: &CameraConfig) -> Self {
        let (s, e) = (&config.sensor, &config.effects);
        Self {
            shot: e.shot_noise,
            full_well_e: if e.saturation { s.full_well_e } else { f64::INFINITY },
            read_noise_e: if e.read_noise { s.read_noise_e } else { 0.0 },
            gain: s.analog_gain / s.e_per_dn,
            black_dn: s.black_level_dn,
            quantise: e.quantisation,
            range_dn: if e.saturation { [0.0, s.white_level_dn] } else { [f64::NEG_INFINITY, f64::INFINITY] },
        }
    }

    /// One photosite: the electrons after shot noise to DN (a NaN goes to the range's bottom).
    #[inline(always)]
    fn finish<const QUANTISE: bool>(&self, shot_e: f64, z_read: f32) -> f32 {
        let electrons = shot_e.min(self.full_well_e) + self.read_noise_e * f64::from(z_read);
        let mut dn = electrons * self.gain + self.black_dn;
        if QUANTISE {
            dn = round_half_away(dn);
        }
        dn.max(self.range_dn[0]).min(self.range_dn[1]) as f32
    }

    /// [`Adc::finish`] with the quantisation switch read at run time.
    fn finish_any(&self, shot_e: f64, z_read: f32) -> f32 {
        if self.quantise { self.finish::<true>(shot_e, z_read) } else { self.finish::<false>(shot_e, z_read) }
    }
}

/// Means (electrons, never negative) to DN, shot noise from its normal approximation
/// everywhere: branch-free, so the compiler vectorises it ([`crate::simd`]'s AVX2 copy).
/// [`digitise`] then redraws the photosites whose mean is below [`POISSON_EXACT_MAX_MEAN`]
/// exactly.
#[inline(always)]
pub(crate) fn convert(adc: &Adc, means: &[f32], z_shot: &[f32], z_read: &[f32], out: &mut [f32]) {
    if adc.quantise {
        convert_with::<true>(adc, means, z_shot, z_read, out);
    } else {
        convert_with::<false>(adc, means, z_shot, z_read, out);
    }
}

#[inline(always)]
fn convert_with<const QUANTISE: bool>(
    adc: &Adc,
    means: &[f32],
    z_shot: &[f32],
    z_read: &[f32],
    out: &mut [f32],
) {
    let n = out.len().min(means.len()).min(z_shot.len()).min(z_read.len());
    let (means, z_shot, z_read, out) = (&means[..n], &z_shot[..n], &z_read[..n], &mut out[..n]);
    // Shot noise off: a factor of 0 leaves the mean (never negative) as it is.
    let shot = if adc.shot { 1.0 } else { 0.0 };
    for i in 0..n {
        let mean = f64::from(means[i]);
        let shot_e = (mean + shot * mean.sqrt() * f64::from(z_shot[i])).max(0.0);
        out[i] = adc.finish::<QUANTISE>(shot_e, z_read[i]);
    }
}

/// Electrons to digital numbers: shot noise, full well, read noise, analog gain, ADC.
pub(crate) fn digitise(config: &CameraConfig, signal: &[f32], noise_seed: u64) -> Vec<f32> {
    let e = &config.effects;
    let adc = Adc::new(config);
    let noisy = e.shot_noise || e.read_noise;
    let mut core = stream_core(noise_seed, "camera-noise", &[]);
    let mut exact_rng = stream_rng(noise_seed, "camera-shot-noise-exact", &[]);
    let (mut radii, mut angles) = (vec![0_u32; NOISE_BLOCK], vec![0_u32; NOISE_BLOCK]);
    let (mut z_shot, mut z_read) = (vec![0.0_f32; NOISE_BLOCK], vec![0.0_f32; NOISE_BLOCK]);
    let mut out = vec![0.0_f32; signal.len()];
    for (block, out) in signal.chunks(NOISE_BLOCK).zip(out.chunks_mut(NOISE_BLOCK)) {
        let n = block.len();
        if noisy {
            fill_words(&mut core, &mut radii[..n]);
            fill_words(&mut core, &mut angles[..n]);
            gaussian_pairs_best(&radii[..n], &angles[..n], &mut z_shot[..n], &mut z_read[..n]);
        }
        convert_best(&adc, block, &z_shot[..n], &z_read[..n], out);
        if adc.shot {
            // The dim photosites, in order (the exact stream's draws follow the frame's layout).
            for (i, &mean) in block.iter().enumerate() {
                let mean = f64::from(mean);
                if mean <= POISSON_EXACT_MAX_MEAN {
                    out[i] = adc.finish_any(poisson_small(&mut exact_rng, mean), z_read[i]);
                }
            }
        }
    }
    out
}

crate::simd::dispatched!(
    /// [`gaussian_pairs`] on the best copy for this CPU (eight f32 lanes in the AVX2 copy).
    gaussian_pairs_best, gaussian_pairs_avx2, gaussian_pairs,
    (radii: &[u32], angles: &[u32], first: &mut [f32], second: &mut [f32])
);

crate::simd::dispatched!(
    /// [`convert`] on the best copy for this CPU (four f64 lanes in the AVX2 copy).
    convert_best, convert_avx2, convert,
    (adc: &Adc, means: &[f32], z_shot: &[f32], z_read: &[f32], out: &mut [f32])
);

#[cfg(test)]
mod tests {
    use super::*;

    /// The AVX2 copy of the noise's Box–Muller transform gives the baseline loop's bits.
    #[test]
    fn the_dispatched_gaussians_give_the_baseline_bits() {
        let mut rng = crate::rng::stream_rng(6, "simd-test", &[]);
        let n = 4099;
        let (mut radii, mut angles) = (vec![0_u32; n], vec![0_u32; n]);
        rng.fill(&mut radii[..]);
        rng.fill(&mut angles[..]);
        radii[..4].copy_from_slice(&[0, u32::MAX, 255, 256]);
        angles[..4].copy_from_slice(&[0, u32::MAX, 1 << 30, 3 << 30]);
        let (mut a0, mut b0, mut a1, mut b1) = (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        gaussian_pairs(&radii, &angles, &mut a0, &mut b0);
        gaussian_pairs_best(&radii, &angles, &mut a1, &mut b1);
        let same = |x: &[f32], y: &[f32]| x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits());
        assert!(same(&a0, &a1) && same(&b0, &b1), "on {}", crate::simd::isa());
        assert!(a0.iter().chain(&b0).all(|z| z.is_finite() && z.abs() < 5.8));
    }

    /// The AVX2 copy of the ADC loop gives the baseline loop's bits, for every switch of the
    /// effects it folds in, on means from 0 to past the full well.
    #[test]
    fn the_dispatched_adc_gives_the_baseline_bits() {
        let mut rng = crate::rng::stream_rng(7, "simd-test", &[]);
        let n = 2053;
        let means: Vec<f32> =
            (0..n).map(|k| if k % 9 == 0 { 0.0 } else { rng.random::<f32>() * 6000.0 }).collect();
        let z_shot: Vec<f32> = (0..n).map(|_| (rng.random::<f32>() - 0.5) * 11.0).collect();
        let z_read: Vec<f32> = (0..n).map(|_| (rng.random::<f32>() - 0.5) * 11.0).collect();
        for bits in 0..16_u32 {
            let mut config = crate::camera::CameraConfig::default();
            let e = &mut config.effects;
            (e.shot_noise, e.read_noise, e.saturation, e.quantisation) =
                (bits & 1 != 0, bits & 2 != 0, bits & 4 != 0, bits & 8 != 0);
            let adc = Adc::new(&config);
            let (mut base, mut best) = (vec![0.0; n], vec![0.0; n]);
            convert(&adc, &means, &z_shot, &z_read, &mut base);
            convert_best(&adc, &means, &z_shot, &z_read, &mut best);
            assert!(
                base.iter().zip(&best).all(|(a, b)| a.to_bits() == b.to_bits()),
                "effects {bits:04b} on {}",
                crate::simd::isa()
            );
        }
    }

    #[test]
    fn round_half_away_is_f64_round() {
        let mut rng = stream_rng(9, "test", &[]);
        let special =
            [0.5, -0.5, 1.5, -1.5, 2.5, 0.49999999999999994, -0.49999999999999994, 0.0, -0.0, 1e300];
        let random = (0..100_000).map(|_| (rng.random::<f64>() - 0.3) * 2500.0);
        for x in special.into_iter().chain(random).chain([f64::NAN, f64::INFINITY, 4503599627370497.0]) {
            let (got, want) = (round_half_away(x), x.round());
            assert!(
                got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()),
                "{x}: {got} vs {want}"
            );
        }
    }

    #[test]
    fn poisson_small_means_have_poisson_moments() {
        let mut rng = stream_rng(3, "test", &[]);
        for &mean in &[0.5, 1.0, 4.0, 7.3, 25.0, 29.9, 30.0] {
            let n = 40_000;
            let xs: Vec<f64> = (0..n).map(|_| poisson_small(&mut rng, mean)).collect();
            let m = xs.iter().sum::<f64>() / n as f64;
            let v = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1) as f64;
            assert!((m - mean).abs() < 0.05 * mean + 0.02, "mean {m} vs {mean}");
            assert!((v / mean - 1.0).abs() < 0.06, "var {v} vs {mean}");
        }
    }

    #[test]
    fn the_logarithm_and_sine_match_libm() {
        let mut worst_ln = 0.0_f64;
        for k in (0..=(1_u32 << 24)).step_by(97).chain([1, 2, 3, 1 << 23, (1 << 24) - 1, 1 << 24]) {
            let u = k.max(1) as f32 * INV_2_24;
            let want = f64::from(u).ln();
            let got = f64::from(ln_unit(u));
            worst_ln = worst_ln.max((got - want).abs() / want.abs().max(1e-3));
        }
        assert!(worst_ln < 1e-6, "ln: worst relative error {worst_ln}");
        let mut worst_trig = 0.0_f64;
        for b in (0..u32::MAX).step_by(40_009).chain([0, 1 << 30, 1 << 31, 3 << 30, u32::MAX]) {
            // The angle the function means: the quadrant plus the 24-bit fraction within it.
            let t = (f64::from(b >> 30) + f64::from((b >> 6) & 0x00ff_ffff) / 16_777_216.0) / 4.0;
            let (sin, cos) = sin_cos_turn(b);
            let theta = std::f64::consts::TAU * t;
            worst_trig = worst_trig
                .max((f64::from(sin) - theta.sin()).abs())
                .max((f64::from(cos) - theta.cos()).abs());
        }
        assert!(worst_trig < 4e-7, "sin/cos: worst absolute error {worst_trig}");
    }

    /// The normals have the standard normal's moments and tails, and the two of a pair are
    /// uncorrelated.
    #[test]
    fn gaussian_pairs_are_standard_normal() {
        let n = 1 << 20;
        let (mut radii, mut angles) = (vec![0_u32; n], vec![0_u32; n]);
        let mut rng = stream_rng(4, "test", &[]);
        rng.fill(&mut radii[..]);
        rng.fill(&mut angles[..]);
        let (mut a, mut b) = (vec![0.0_f32; n], vec![0.0_f32; n]);
        gaussian_pairs(&radii, &angles, &mut a, &mut b);
        for z in [&a, &b] {
            let m = z.iter().map(|&x| f64::from(x)).sum::<f64>() / n as f64;
            let v = z.iter().map(|&x| (f64::from(x) - m).powi(2)).sum::<f64>() / n as f64;
            let k4 = z.iter().map(|&x| (f64::from(x) - m).powi(4)).sum::<f64>() / n as f64 / (v * v);
            let beyond_2 = z.iter().filter(|x| x.abs() > 2.0).count() as f64 / n as f64;
            assert!(m.abs() < 0.005, "mean {m}");
            assert!((v - 1.0).abs() < 0.005, "variance {v}");
            assert!((k4 - 3.0).abs() < 0.03, "kurtosis {k4}");
            assert!((beyond_2 - 0.0455).abs() < 0.001, "P(|z| > 2) {beyond_2}");
        }
        let c = a.iter().zip(&b).map(|(&x, &y)| f64::from(x) * f64::from(y)).sum::<f64>() / n as f64;
        assert!(c.abs() < 0.005, "correlation {c}");
    }
}
