//! RANSAC for a 2-D Euclidean (rigid) transform, with scikit-image's semantics
//! (paper, Position Estimation).

use rand::seq::index;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::Pose2;
use crate::error::{LocalizeError, Result};

/// The paper's minimal sample size.
pub const PAPER_RANSAC_MIN_SAMPLES: usize = 3;
/// The paper's residual threshold, metres.
pub const PAPER_RANSAC_RESIDUAL_THRESHOLD_M: f64 = 0.002;
/// The paper's number of trials.
pub const PAPER_RANSAC_MAX_TRIALS: usize = 100;

/// RANSAC settings; the defaults are the paper's and scikit-image's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RansacConfig {
    /// Correspondences per random sample, ≥ 2. Default 3.
    pub min_samples: usize,
    /// A correspondence is an inlier when its residual is below this (exclusive), metres, > 0.
    /// Default 0.002.
    pub residual_threshold_m: f64,
    /// Upper bound on trials, ≥ 1. Default 100.
    pub max_trials: usize,
    /// scikit-image's `stop_probability`, in [0, 1]: after each new best model the trial bound
    /// drops to ⌈log(1 − p) / log(1 − w^m)⌉ (w the inlier ratio, both terms clipped to
    /// [ε, 1 − ε]). Default 1.0 (scikit-image's default; with it, 100 trials still end early
    /// when more than about 70 % of matches are inliers).
    pub stop_probability: f64,
}

impl Default for RansacConfig {
    fn default() -> Self {
        Self {
            min_samples: PAPER_RANSAC_MIN_SAMPLES,
            residual_threshold_m: PAPER_RANSAC_RESIDUAL_THRESHOLD_M,
            max_trials: PAPER_RANSAC_MAX_TRIALS,
            stop_probability: 1.0,
        }
    }
}

impl RansacConfig {
    /// Checks the ranges; errors name `ransac.<field>`.
    pub fn validate(&self) -> Result<()> {
        if self.min_samples < 2 {
            return Err(LocalizeError::invalid("ransac.min_samples", format!("{} < 2", self.min_samples)));
        }
        if !(self.residual_threshold_m.is_finite() && self.residual_threshold_m > 0.0) {
            return Err(LocalizeError::invalid(
                "ransac.residual_threshold_m",
                format!("{} is not finite and > 0", self.residual_threshold_m),
            ));
        }
        if self.max_trials == 0 {
            return Err(LocalizeError::invalid("ransac.max_trials", "0 < 1"));
        }
        if !(0.0..=1.0).contains(&self.stop_probability) {
            return Err(LocalizeError::invalid(
                "ransac.stop_probability",
                format!("{} is outside [0, 1]", self.stop_probability),
            ));
        }
        Ok(())
    }
}

/// A RANSAC model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RansacResult {
    /// The least-squares fit on the inliers: maps camera-frame points to world points.
    pub world_from_camera: Pose2,
    /// Inlier mask of the best sample model (as scikit-image returns it), one per match.
    pub inliers: Vec<bool>,
    /// Number of `true` in `inliers`.
    pub inlier_count: usize,
    /// Trials run (including those whose sample gave no model).
    pub trials: usize,
    /// RMS residual of the final fit over the inliers, metres.
    pub rms_residual_m: f64,
}

/// Least-squares rigid fit (Umeyama without scale) of `dst ≈ R·src + t`.
///
/// In 2-D the optimal proper rotation has the closed form θ = atan2(A₁₀ − A₀₁, A₀₀ + A₁₁), with
/// A the cross-covariance of the centred points; this is what scikit-image's `_umeyama` yields.
/// `None` when the lengths differ, there are no points, a value is not finite, or A vanishes
/// (e.g. all points coincide), where the rotation is undetermined.
pub fn fit_euclidean(src: &[[f64; 2]], dst: &[[f64; 2]]) -> Option<Pose2> {
    if src.len() != dst.len() || src.is_empty() {
        return None;
    }
    let n = src.len() as f64;
    let mean = |p: &[[f64; 2]]| {
        let (sx, sy) = p.iter().fold((0.0, 0.0), |a, q| (a.0 + q[0], a.1 + q[1]));
        [sx / n, sy / n]
    };
    let (ms, md) = (mean(src), mean(dst));
    let (mut a00, mut a01, mut a10, mut a11) = (0.0, 0.0, 0.0, 0.0);
    for (s, d) in src.iter().zip(dst) {
        let (sx, sy) = (s[0] - ms[0], s[1] - ms[1]);
        let (dx, dy) = (d[0] - md[0], d[1] - md[1]);
        a00 += dx * sx;
        a01 += dx * sy;
        a10 += dy * sx;
        a11 += dy * sy;
    }
    let (sin_num, cos_num) = (a10 - a01, a00 + a11);
    if !(sin_num.is_finite() && cos_num.is_finite()) || (sin_num == 0.0 && cos_num == 0.0) {
        return None;
    }
    let theta = sin_num.atan2(cos_num);
    let (s, c) = theta.sin_cos();
    let t = [md[0] - (c * ms[0] - s * ms[1]), md[1] - (s * ms[0] + c * ms[1])];
    (t[0].is_finite() && t[1].is_finite()).then(|| Pose2::new(nalgebra::Vector2::new(t[0], t[1]), theta))
}

/// Residual |pose·src − dst|, metres.
fn residual(pose: &Pose2, src: [f64; 2], dst: [f64; 2]) -> f64 {
    let p = pose * nalgebra::Point2::new(src[0], src[1]);
    ((p.x - dst[0]).powi(2) + (p.y - dst[1]).powi(2)).sqrt()
}

/// scikit-image's `_dynamic_max_trials`.
fn dynamic_max_trials(n_inliers: usize, n_samples: usize, min_samples: usize, probability: f64) -> f64 {
    if probability == 0.0 {
        return 0.0;
    }
    if n_inliers == 0 {
        return f64::INFINITY;
    }
    let ratio = n_inliers as f64 / n_samples as f64;
    let eps = f64::EPSILON;
    let nom = (1.0 - probability).clamp(eps, 1.0 - eps);
    let denom = (1.0 - ratio.powi(min_samples as i32)).clamp(eps, 1.0 - eps);
    (nom.ln() / denom.ln()).ceil()
}

/// Robustly fits `world_from_camera` to correspondences `points_in_camera_m[i] ↔
/// points_in_world_m[i]`, as `skimage.measure.ransac(data, EuclideanTransform, min_samples,
/// residual_threshold, max_trials)` does:
///
/// - each trial draws `min_samples` distinct indices uniformly from `rng` and fits them by
///   least squares ([`fit_euclidean`]); a sample that gives no model still counts as a trial;
/// - inliers are the matches with residual < threshold; a model is better with more inliers, or
///   as many and a lower sum of squared residuals over *all* matches;
/// - after a new best the trial bound may drop (see [`RansacConfig::stop_probability`]), and the
///   loop stops when the residual sum is 0;
/// - the result is the least-squares fit on the best model's inliers, with that best model's
///   inlier mask.
///
/// Errors: [`LocalizeError::TooFewMatches`] when there are fewer matches than `min_samples`,
/// [`LocalizeError::ShapeMismatch`] when the two lists differ in length. `Ok(None)` when no trial
/// found an inlier or the final fit failed ("RANSAC fails": no prediction).
pub fn ransac_euclidean(
    points_in_camera_m: &[[f64; 2]],
    points_in_world_m: &[[f64; 2]],
    cfg: &RansacConfig,
    rng: &mut ChaCha8Rng,
) -> Result<Option<RansacResult>> {
    cfg.validate()?;
    let n = points_in_camera_m.len();
    if points_in_world_m.len() != n {
        return Err(LocalizeError::shape("ransac.points_in_world_m.len", n, points_in_world_m.len()));
    }
    if n < cfg.min_samples {
        return Err(LocalizeError::TooFewMatches { required: cfg.min_samples, actual: n });
    }
    let thr = cfg.residual_threshold_m;
    let mut best_count = 0usize;
    let mut best_sum = f64::INFINITY;
    let mut best_inliers: Vec<bool> = Vec::new();
    let mut inliers = vec![false; n];
    let mut max_trials = cfg.max_trials as f64;
    let mut trials = 0usize;
    let mut src = Vec::with_capacity(cfg.min_samples);
    let mut dst = Vec::with_capacity(cfg.min_samples);
    while (trials as f64) < max_trials {
        trials += 1;
        src.clear();
        dst.clear();
        for i in index::sample(rng, n, cfg.min_samples) {
            src.push(points_in_camera_m[i]);
            dst.push(points_in_world_m[i]);
        }
        let Some(model) = fit_euclidean(&src, &dst) else { continue };
        let mut count = 0usize;
        let mut sum = 0.0;
        for (i, inl) in inliers.iter_mut().enumerate() {
            let r = residual(&model, points_in_camera_m[i], points_in_world_m[i]);
            *inl = r < thr;
            count += *inl as usize;
            sum += r * r;
        }
        if count > best_count || (count == best_count && sum < best_sum) {
            best_count = count;
            best_sum = sum;
            best_inliers.clone_from(&inliers);
            max_trials =
                max_trials.min(dynamic_max_trials(best_count, n, cfg.min_samples, cfg.stop_probability));
            if best_sum <= 0.0 {
                break;
            }
        }
    }
    if best_count == 0 {
        return Ok(None);
    }
    let (src, dst): (Vec<[f64; 2]>, Vec<[f64; 2]>) =
        (0..n).filter(|&i| best_inliers[i]).map(|i| (points_in_camera_m[i], points_in_world_m[i])).unzip();
    let Some(world_from_camera) = fit_euclidean(&src, &dst) else { return Ok(None) };
    let ss: f64 = src.iter().zip(&dst).map(|(s, d)| residual(&world_from_camera, *s, *d).powi(2)).sum();
    Ok(Some(RansacResult {
        world_from_camera,
        inliers: best_inliers,
        inlier_count: best_count,
        trials,
        rms_residual_m: (ss / best_count as f64).sqrt(),
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::test_util::gauss;
    use rand::{Rng, SeedableRng};

    type Problem = (Pose2, Vec<[f64; 2]>, Vec<[f64; 2]>, Vec<bool>);

    /// Matches in one footprint: `n` of them, `outlier_frac` scattered within 6 cm.
    fn problem(n: usize, outlier_frac: f64, seed: u64) -> Problem {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let truth = Pose2::new(nalgebra::Vector2::new(3.2, -7.5), 2.1);
        let mut src = Vec::new();
        let mut dst = Vec::new();
        let mut good = Vec::new();
        for i in 0..n {
            let s = [(rng.random::<f64>() - 0.5) * 0.0495, (rng.random::<f64>() - 0.5) * 0.028];
            let p = truth * nalgebra::Point2::new(s[0], s[1]);
            let is_out = (i as f64) < outlier_frac * n as f64;
            let d = if is_out {
                let a = rng.random::<f64>() * std::f64::consts::TAU;
                let r = 0.005 + rng.random::<f64>() * 0.055;
                [p.x + r * a.cos(), p.y + r * a.sin()]
            } else {
                [p.x + gauss(&mut rng) * 3e-4, p.y + gauss(&mut rng) * 3e-4]
            };
            src.push(s);
            dst.push(d);
            good.push(!is_out);
        }
        (truth, src, dst, good)
    }

    #[test]
    fn exact_fit_recovers_a_known_transform() {
        let truth = Pose2::new(nalgebra::Vector2::new(1.0, 2.0), -2.9);
        let src = [[0.0, 0.0], [0.01, 0.0], [0.0, 0.02], [-0.01, 0.005]];
        let dst: Vec<[f64; 2]> = src
            .iter()
            .map(|s| {
                let p = truth * nalgebra::Point2::new(s[0], s[1]);
                [p.x, p.y]
            })
            .collect();
        let fit = fit_euclidean(&src, &dst).unwrap();
        assert!((fit.translation.vector - truth.translation.vector).norm() < 1e-12);
        assert!((fit.rotation.angle() - truth.rotation.angle()).abs() < 1e-12);
        assert!(fit_euclidean(&[[1.0, 1.0]; 3], &[[2.0, 2.0]; 3]).is_none());
        assert!(fit_euclidean(&src, &dst[..3]).is_none());
    }

    #[test]
    fn finds_the_inliers_with_half_outliers() {
        let (truth, src, dst, good) = problem(60, 0.5, 21);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let r = ransac_euclidean(&src, &dst, &RansacConfig::default(), &mut rng).unwrap().unwrap();
        assert!((r.world_from_camera.translation.vector - truth.translation.vector).norm() < 3e-4);
        assert!((r.world_from_camera.rotation.angle() - truth.rotation.angle()).abs() < 0.5f64.to_radians());
        let agree = r.inliers.iter().zip(&good).filter(|(a, b)| a == b).count();
        assert!(agree >= 58, "agree {agree}/60");
        assert_eq!(r.inlier_count, r.inliers.iter().filter(|b| **b).count());
        assert!(r.trials <= 100 && r.trials > 0);
    }

    #[test]
    fn same_seed_same_result() {
        let (_, src, dst, _) = problem(40, 0.4, 5);
        let run =
            |s| ransac_euclidean(&src, &dst, &RansacConfig::default(), &mut ChaCha8Rng::seed_from_u64(s));
        assert_eq!(run(9).unwrap(), run(9).unwrap());
    }

    #[test]
    fn too_few_or_mismatched_matches_are_errors() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let cfg = RansacConfig::default();
        let e = ransac_euclidean(&[[0.0, 0.0]; 2], &[[0.0, 0.0]; 2], &cfg, &mut rng).unwrap_err();
        assert_eq!(e, LocalizeError::TooFewMatches { required: 3, actual: 2 });
        assert!(ransac_euclidean(&[[0.0, 0.0]; 3], &[[0.0, 0.0]; 4], &cfg, &mut rng).is_err());
        // All points identical: no model in any trial.
        assert_eq!(ransac_euclidean(&[[0.0, 0.0]; 5], &[[1.0, 1.0]; 5], &cfg, &mut rng).unwrap(), None);
    }

    #[test]
    fn dynamic_trial_bound_matches_skimage() {
        // Values from skimage.measure.fit._dynamic_max_trials.
        assert_eq!(dynamic_max_trials(50, 100, 3, 1.0), 270.0);
        assert_eq!(dynamic_max_trials(90, 100, 3, 1.0), 28.0);
        assert_eq!(dynamic_max_trials(100, 100, 3, 1.0), 1.0);
        assert_eq!(dynamic_max_trials(0, 100, 3, 0.99), f64::INFINITY);
        assert_eq!(dynamic_max_trials(30, 100, 3, 0.0), 0.0);
    }

    #[derive(serde::Deserialize)]
    struct SkimageCase {
        name: String,
        src_m: Vec<[f64; 2]>,
        dst_m: Vec<[f64; 2]>,
        skimage_yaw_rad: f64,
        skimage_translation_m: [f64; 2],
        skimage_inliers: Vec<bool>,
    }

    #[derive(serde::Deserialize)]
    struct SkimageFile {
        cases: Vec<SkimageCase>,
    }

    fn skimage_cases() -> Vec<SkimageCase> {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/ransac-skimage.json");
        let text = std::fs::read_to_string(path).unwrap();
        serde_json::from_str::<SkimageFile>(&text).unwrap().cases
    }

    fn angle_diff_rad(a: f64, b: f64) -> f64 {
        let d = (a - b).rem_euclid(std::f64::consts::TAU);
        d.min(std::f64::consts::TAU - d)
    }

    #[test]
    fn least_squares_fit_equals_skimage_umeyama_on_its_inliers() {
        for c in skimage_cases() {
            let (src, dst): (Vec<_>, Vec<_>) = (0..c.src_m.len())
                .filter(|&i| c.skimage_inliers[i])
                .map(|i| (c.src_m[i], c.dst_m[i]))
                .unzip();
            let fit = fit_euclidean(&src, &dst).unwrap();
            assert!(angle_diff_rad(fit.rotation.angle(), c.skimage_yaw_rad) < 1e-9, "{}", c.name);
            let dt = [
                fit.translation.x - c.skimage_translation_m[0],
                fit.translation.y - c.skimage_translation_m[1],
            ];
            assert!(dt[0].hypot(dt[1]) < 1e-9, "{}: {dt:?}", c.name);
        }
    }

    #[test]
    fn agrees_with_skimage_ransac() {
        // Tolerances of the cross-check: 0.5 mm, 0.1°, 98 % of the inlier mask.
        const MAX_TRANSLATION_DIFF_M: f64 = 5e-4;
        const MAX_YAW_DIFF_DEG: f64 = 0.1;
        const MIN_MASK_AGREEMENT: f64 = 0.98;
        let cases = skimage_cases();
        assert!(cases.len() >= 6);
        for c in &cases {
            for seed in 0..5u64 {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                let r = ransac_euclidean(&c.src_m, &c.dst_m, &RansacConfig::default(), &mut rng)
                    .unwrap()
                    .unwrap();
                let yaw =
                    angle_diff_rad(r.world_from_camera.rotation.angle(), c.skimage_yaw_rad).to_degrees();
                let dt = (r.world_from_camera.translation.x - c.skimage_translation_m[0])
                    .hypot(r.world_from_camera.translation.y - c.skimage_translation_m[1]);
                let agree = r.inliers.iter().zip(&c.skimage_inliers).filter(|(a, b)| a == b).count() as f64
                    / r.inliers.len() as f64;
                assert!(dt < MAX_TRANSLATION_DIFF_M, "{} seed {seed}: translation differs by {dt} m", c.name);
                assert!(yaw < MAX_YAW_DIFF_DEG, "{} seed {seed}: yaw differs by {yaw}°", c.name);
                assert!(agree >= MIN_MASK_AGREEMENT, "{} seed {seed}: masks agree on {agree}", c.name);
            }
        }
    }
}
