//! Evaluation metrics (paper, Evaluation): PSR, TSR, mean errors over true successes, and error
//! percentiles.

use serde::{Deserialize, Serialize};

use crate::Pose2;
use crate::error::{LocalizeError, Result};

/// The paper's position limit for a true success, metres (inclusive).
pub const PAPER_TSR_MAX_POSITION_ERROR_M: f64 = 0.10;
/// The paper's angle limit for a true success, degrees (inclusive).
pub const PAPER_TSR_MAX_ANGLE_ERROR_DEG: f64 = 20.0;

/// What counts as a true success.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MetricsConfig {
    /// Largest position error of a true success, metres, inclusive, > 0. Default 0.10.
    pub max_position_error_m: f64,
    /// Largest angle error of a true success, degrees, inclusive, in (0, 180]. Default 20.
    pub max_angle_error_deg: f64,
}

impl Default for MetricsConfig {
    fn default() -> Self {
        Self {
            max_position_error_m: PAPER_TSR_MAX_POSITION_ERROR_M,
            max_angle_error_deg: PAPER_TSR_MAX_ANGLE_ERROR_DEG,
        }
    }
}

impl MetricsConfig {
    /// Checks the ranges; errors name `metrics.<field>`.
    pub fn validate(&self) -> Result<()> {
        if !(self.max_position_error_m.is_finite() && self.max_position_error_m > 0.0) {
            return Err(LocalizeError::invalid(
                "metrics.max_position_error_m",
                format!("{} is not finite and > 0", self.max_position_error_m),
            ));
        }
        if !(self.max_angle_error_deg > 0.0 && self.max_angle_error_deg <= 180.0) {
            return Err(LocalizeError::invalid(
                "metrics.max_angle_error_deg",
                format!("{} is outside (0, 180]", self.max_angle_error_deg),
            ));
        }
        Ok(())
    }

    /// Whether `predicted` is a true success against `truth`: both errors within the limits
    /// (inclusive). A non-finite pose never is. The one definition the metrics and the
    /// confidence curve ([`super::ConfidenceCurve`]) share.
    pub fn is_true_success(&self, predicted: &Pose2, truth: &Pose2) -> bool {
        let (dp, da) = pose_errors(predicted, truth);
        dp <= self.max_position_error_m && da <= self.max_angle_error_deg
    }
}

/// Percentiles 50/90/99 (linear interpolation between order statistics, as numpy's default).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Percentiles {
    /// Median.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
    /// 99th percentile.
    pub p99: f64,
}

/// Metrics of one run, or of several runs pooled frame by frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Frames evaluated.
    pub frames: usize,
    /// Frames with a prediction.
    pub predictions: usize,
    /// Frames whose prediction is within both limits.
    pub true_successes: usize,
    /// Prediction success rate: predictions / frames (0 when there are no frames).
    pub psr: f64,
    /// True success rate: true successes / frames (0 when there are no frames).
    pub tsr: f64,
    /// Mean position error over true successes, metres (`None` without any).
    pub mean_position_error_m: Option<f64>,
    /// Mean absolute angle error over true successes, degrees (`None` without any).
    pub mean_angle_error_deg: Option<f64>,
    /// Position error percentiles over true successes, metres.
    pub position_error_percentiles_m: Option<Percentiles>,
    /// Angle error percentiles over true successes, degrees.
    pub angle_error_percentiles_deg: Option<Percentiles>,
}

/// Position error (metres) and absolute, wrapped angle error (degrees, in [0, 180]).
pub fn pose_errors(predicted: &Pose2, truth: &Pose2) -> (f64, f64) {
    let dp = (predicted.translation.vector - truth.translation.vector).norm();
    let mut da = (predicted.rotation.angle() - truth.rotation.angle()).rem_euclid(std::f64::consts::TAU);
    if da > std::f64::consts::PI {
        da = std::f64::consts::TAU - da;
    }
    (dp, da.to_degrees())
}

impl Metrics {
    /// Metrics of `(predicted, truth)` pairs, one per frame. A prediction with a non-finite pose
    /// counts as a prediction but never as a true success.
    pub fn from_results(results: &[(Option<Pose2>, Pose2)], cfg: &MetricsConfig) -> Result<Self> {
        cfg.validate()?;
        let mut predictions = 0;
        let mut pos = Vec::new();
        let mut ang = Vec::new();
        for (pred, truth) in results {
            let Some(pred) = pred else { continue };
            predictions += 1;
            if cfg.is_true_success(pred, truth) {
                let (dp, da) = pose_errors(pred, truth);
                pos.push(dp);
                ang.push(da);
            }
        }
        let frames = results.len();
        let rate = |k: usize| if frames == 0 { 0.0 } else { k as f64 / frames as f64 };
        Ok(Self {
            frames,
            predictions,
            true_successes: pos.len(),
            psr: rate(predictions),
            tsr: rate(pos.len()),
            mean_position_error_m: mean(&pos),
            mean_angle_error_deg: mean(&ang),
            position_error_percentiles_m: percentiles(&mut pos),
            angle_error_percentiles_deg: percentiles(&mut ang),
        })
    }

    /// Metrics of several runs pooled frame by frame (every frame weighs the same).
    pub fn pooled(runs: &[&[(Option<Pose2>, Pose2)]], cfg: &MetricsConfig) -> Result<Self> {
        let all: Vec<(Option<Pose2>, Pose2)> = runs.iter().flat_map(|r| r.iter().copied()).collect();
        Self::from_results(&all, cfg)
    }
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

fn percentiles(v: &mut [f64]) -> Option<Percentiles> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let at = |q: f64| {
        let x = q * (v.len() - 1) as f64;
        let lo = x.floor() as usize;
        let hi = (lo + 1).min(v.len() - 1);
        v[lo] + (v[hi] - v[lo]) * (x - lo as f64)
    };
    Some(Percentiles { p50: at(0.5), p90: at(0.9), p99: at(0.99) })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    fn pose(x: f64, y: f64, deg: f64) -> Pose2 {
        Pose2::new(Vector2::new(x, y), deg.to_radians())
    }

    #[test]
    fn hand_made_run() {
        let cfg = MetricsConfig::default();
        let t = pose(0.0, 0.0, 179.0);
        let results = vec![
            (Some(pose(0.03, 0.04, -179.0)), t), // 5 cm, 2° across the ±180° wrap: success
            (Some(pose(0.1, 0.0, 179.0)), t),    // 10 cm: on the limit, inclusive
            (Some(pose(0.0, 0.0, 170.0)), t),    // 9°: success
            (Some(pose(0.0, 0.2, 179.0)), t),    // 20 cm: false positive
            (Some(pose(0.0, 0.0, 150.0)), t),    // 29°: false positive
            (None, t),
            (None, t),
            (None, t),
        ];
        let m = Metrics::from_results(&results, &cfg).unwrap();
        assert_eq!((m.frames, m.predictions, m.true_successes), (8, 5, 3));
        assert!((m.psr - 5.0 / 8.0).abs() < 1e-12);
        assert!((m.tsr - 3.0 / 8.0).abs() < 1e-12);
        let mp = m.mean_position_error_m.unwrap();
        assert!((mp - (0.05 + 0.1 + 0.0) / 3.0).abs() < 1e-9, "{mp}");
        let ma = m.mean_angle_error_deg.unwrap();
        assert!((ma - (2.0 + 0.0 + 9.0) / 3.0).abs() < 1e-9, "{ma}");
        let p = m.angle_error_percentiles_deg.unwrap();
        assert!((p.p50 - 2.0).abs() < 1e-9 && (p.p90 - (2.0 + 0.8 * 7.0)).abs() < 1e-9);
        let json = serde_json::to_string(&m).unwrap();
        assert!(json.contains("\"tsr\":0.375"));
    }

    #[test]
    fn angle_errors_wrap_and_limits_are_inclusive() {
        let (_, da) = pose_errors(&pose(0.0, 0.0, 350.0), &pose(0.0, 0.0, 10.0));
        assert!((da - 20.0).abs() < 1e-9);
        // −165° vs 180°: 15° across the wrap, a success.
        let m = Metrics::from_results(
            &[(Some(pose(0.0, 0.0, -165.0)), pose(0.0, 0.0, 180.0))],
            &Default::default(),
        )
        .unwrap();
        assert_eq!(m.true_successes, 1);
        assert!((m.mean_angle_error_deg.unwrap() - 15.0).abs() < 1e-9);
        let m =
            Metrics::from_results(&[(Some(pose(0.0, 0.0, 21.0)), pose(0.0, 0.0, 0.0))], &Default::default())
                .unwrap();
        assert_eq!(m.true_successes, 0);
        assert_eq!(m.predictions, 1);
    }

    #[test]
    fn pooled_runs_weigh_frames_and_empty_is_zero() {
        let t = pose(0.0, 0.0, 0.0);
        let a = vec![(Some(t), t)];
        let b = vec![(None, t), (None, t), (None, t)];
        let m = Metrics::pooled(&[&a, &b], &Default::default()).unwrap();
        assert!((m.tsr - 0.25).abs() < 1e-12);
        let e = Metrics::from_results(&[], &Default::default()).unwrap();
        assert_eq!((e.psr, e.tsr, e.mean_position_error_m), (0.0, 0.0, None));
        assert!(
            Metrics::from_results(&[], &MetricsConfig { max_angle_error_deg: 0.0, ..Default::default() })
                .is_err()
        );
    }
}
