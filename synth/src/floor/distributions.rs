//! The floor's random distributions: an exact Poisson draw, the normal CDF and its inverse, and
//! the sieve-truncated log-normal granule diameter.

use rand::Rng;

use crate::rng::ChaCha8Rng;

/// Hard cap on a Poisson draw (far beyond any cell mean allowed above).
const POISSON_MAX_COUNT: u32 = 256;

/// Poisson draw by sequential inversion of one uniform (exact for means ≤ ~700; callers keep
/// the mean ≤ [`MAX_GRANULES_PER_CELL`]).
pub(super) fn poisson(rng: &mut ChaCha8Rng, mean: f64) -> u32 {
    if mean <= 0.0 {
        return 0;
    }
    let u: f64 = rng.random();
    let mut p = (-mean).exp();
    let mut cdf = p;
    let mut k = 0;
    while u > cdf && k < POISSON_MAX_COUNT {
        k += 1;
        p *= mean / k as f64;
        cdf += p;
        if p == 0.0 {
            break;
        }
    }
    k
}

/// Standard normal CDF (erfc by Chebyshev fit, |relative error| < 1.2e-7).
pub(super) fn normal_cdf(x: f64) -> f64 {
    let z = (x / std::f64::consts::SQRT_2).abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98
                                + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let erfc = t * poly.exp();
    if x >= 0.0 { 1.0 - 0.5 * erfc } else { 0.5 * erfc }
}

/// Inverse standard normal CDF (Acklam, |relative error| < 1.2e-9).
pub(super) fn normal_inv_cdf(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] =
        [7.784_695_709_041_462e-3, 3.224_671_290_700_398e-1, 2.445_134_137_142_996, 3.754_408_661_907_416];
    const P_LOW: f64 = 0.024_25;
    let p = p.clamp(1e-300, 1.0 - 1e-16);
    if p < P_LOW {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else if p <= 1.0 - P_LOW {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        let q = (-2.0 * (1.0 - p).ln()).sqrt();
        -(((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    }
}

/// Statistics of the log-normal diameter truncated to the sieve grade.
#[derive(Clone, Copy, Debug)]
pub(super) struct SieveLogNormal {
    pub mu: f64,
    pub sigma: f64,
    pub cdf_lo: f64,
    pub cdf_hi: f64,
    pub min_m: f64,
    pub max_m: f64,
}

impl SieveLogNormal {
    pub fn new(median_m: f64, sigma: f64, min_m: f64, max_m: f64) -> Self {
        let mu = median_m.ln();
        let cdf_lo = normal_cdf((min_m.ln() - mu) / sigma);
        let cdf_hi = normal_cdf((max_m.ln() - mu) / sigma);
        Self { mu, sigma, cdf_lo, cdf_hi, min_m, max_m }
    }

    /// Probability mass of the log-normal inside the sieve grade.
    pub fn mass(&self) -> f64 {
        self.cdf_hi - self.cdf_lo
    }

    /// E[d²] of the truncated distribution, m².
    pub fn mean_d2(&self) -> f64 {
        let s2 = self.sigma * self.sigma;
        let shift = 2.0 * s2;
        let a = normal_cdf((self.min_m.ln() - self.mu - shift) / self.sigma);
        let b = normal_cdf((self.max_m.ln() - self.mu - shift) / self.sigma);
        (2.0 * self.mu + 2.0 * s2).exp() * (b - a) / self.mass()
    }

    /// Inverse-CDF draw from one uniform in [0, 1).
    pub fn draw(&self, u: f64) -> f64 {
        let p = self.cdf_lo + u * (self.cdf_hi - self.cdf_lo);
        (self.mu + self.sigma * normal_inv_cdf(p)).exp().clamp(self.min_m, self.max_m)
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;

    use super::*;

    #[test]
    fn normal_cdf_and_inverse_agree() {
        for &x in &[-3.0, -1.2, -0.3, 0.0, 0.4, 1.7, 2.9] {
            let p = normal_cdf(x);
            assert!((normal_inv_cdf(p) - x).abs() < 2e-6, "x = {x}");
        }
        assert!((normal_cdf(1.0) - 0.841_344_746).abs() < 1e-6);
    }

    #[test]
    fn poisson_mean_is_right() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let n = 20_000;
        let sum: u32 = (0..n).map(|_| poisson(&mut rng, 2.5)).sum();
        let mean = sum as f64 / n as f64;
        assert!((mean - 2.5).abs() < 0.05, "mean {mean}");
    }

    #[test]
    fn truncated_lognormal_stays_in_grade_and_matches_mean_d2() {
        let s = SieveLogNormal::new(2e-3, 0.35, 1e-3, 3e-3);
        let n = 20_000;
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut acc = 0.0;
        for _ in 0..n {
            let d = s.draw(rng.random());
            assert!((1e-3..=3e-3).contains(&d));
            acc += d * d;
        }
        let measured = acc / n as f64;
        assert!((measured / s.mean_d2() - 1.0).abs() < 0.01, "{measured} vs {}", s.mean_d2());
    }
}
