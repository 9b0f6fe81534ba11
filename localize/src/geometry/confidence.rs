//! Knowing when not to answer (not in the paper): a wrong pose is worse than none for a robot,
//! so each prediction carries a confidence, its RANSAC inlier count, and a threshold on it
//! ([`crate::EstimateConfig::min_inliers`]) turns the least confident predictions into
//! failures. [`ConfidenceCurve`] measures what each threshold does on evaluated frames: the TSR
//! it keeps against the wrong answers it still gives (PSR − TSR), and the smallest threshold
//! that brings PSR − TSR within [`MAX_WRONG_POINTS`].
//!
//! Wrong answers come from a handful of chance inliers (2–5 measured on an independent floor),
//! right ones from about 30: the gap is what the threshold uses.

use serde::{Deserialize, Serialize};

use super::metrics::MetricsConfig;
use crate::Pose2;
use crate::error::Result;

/// The largest PSR − TSR, percentage points, [`ConfidenceCurve::threshold`] aims at.
pub const MAX_WRONG_POINTS: f64 = 1.0;

/// One threshold's outcome: predictions with fewer than `min_inliers` inliers refused.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConfidencePoint {
    /// The threshold: the fewest RANSAC inliers a prediction keeps.
    pub min_inliers: usize,
    /// True success rate with it, a fraction of the frames.
    pub tsr: f64,
    /// Prediction success rate with it, a fraction of the frames.
    pub psr: f64,
}

impl ConfidencePoint {
    /// Wrong answers, percentage points of the frames: 100 · (PSR − TSR).
    pub fn wrong_points(&self) -> f64 {
        100.0 * (self.psr - self.tsr)
    }
}

/// TSR against PSR − TSR for every threshold on the inlier count that changes the outcome.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ConfidenceCurve {
    /// Frames evaluated.
    pub frames: usize,
    /// One point per distinct threshold, by rising `min_inliers`: 0 (no threshold, the run's own
    /// metrics when it ran without one), then each inlier count a prediction has, each point
    /// refusing the predictions below it; and, where even the most confident predictions leave
    /// PSR − TSR above [`MAX_WRONG_POINTS`], one past the most inliers, refusing every answer.
    pub points: Vec<ConfidencePoint>,
    /// The first point with PSR − TSR ≤ [`MAX_WRONG_POINTS`] (the cheapest threshold that
    /// reaches it, chosen on the same frames it is scored on); `None` only when no frames were
    /// evaluated.
    pub threshold: Option<ConfidencePoint>,
}

impl ConfidenceCurve {
    /// The curve of frames given as (prediction, truth, RANSAC inliers); a frame without a
    /// prediction has none whatever the threshold. Errors: an invalid `cfg`.
    pub fn from_results(results: &[(Option<Pose2>, Pose2, usize)], cfg: &MetricsConfig) -> Result<Self> {
        cfg.validate()?;
        let frames = results.len();
        // (inliers, true success) of every prediction, most inliers first.
        let mut predicted: Vec<(usize, bool)> = results
            .iter()
            .filter_map(|(p, truth, inliers)| p.map(|p| (*inliers, cfg.is_true_success(&p, truth))))
            .collect();
        predicted.sort_by_key(|p| std::cmp::Reverse(p.0));
        let rate = |k: usize| if frames == 0 { 0.0 } else { k as f64 / frames as f64 };
        let mut thresholds: Vec<usize> = predicted.iter().map(|p| p.0).filter(|&v| v > 0).collect();
        thresholds.push(0);
        thresholds.dedup();
        // Sweep from the strictest threshold down: each admits the predictions at its count.
        let (mut kept, mut right, mut next) = (0usize, 0usize, 0usize);
        let mut points = Vec::with_capacity(thresholds.len());
        for &t in &thresholds {
            while next < predicted.len() && predicted[next].0 >= t {
                kept += 1;
                right += usize::from(predicted[next].1);
                next += 1;
            }
            points.push(ConfidencePoint { min_inliers: t, tsr: rate(right), psr: rate(kept) });
        }
        points.reverse();
        // Where even the most confident answers are wrong, only refusing every answer gets
        // there: one more point, past the most inliers any prediction has.
        let reached = |p: &ConfidencePoint| p.wrong_points() <= MAX_WRONG_POINTS + 1e-9;
        if frames > 0 && !points.iter().any(reached) {
            let most = predicted.first().map_or(0, |p| p.0);
            points.push(ConfidencePoint { min_inliers: most + 1, tsr: 0.0, psr: 0.0 });
        }
        let threshold = points.iter().copied().find(reached).filter(|_| frames > 0);
        Ok(Self { frames, points, threshold })
    }

    /// The point with no threshold (`min_inliers` = 0).
    pub fn unthresholded(&self) -> Option<ConfidencePoint> {
        self.points.first().copied()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    fn pose(x: f64) -> Pose2 {
        Pose2::new(Vector2::new(x, 0.0), 0.0)
    }

    #[test]
    fn each_threshold_refuses_the_predictions_below_it() {
        let truth = pose(0.0);
        // Right answers with 30 and 40 inliers, wrong ones with 3 and 5, one failure.
        let results = vec![
            (Some(pose(0.001)), truth, 30),
            (Some(pose(0.002)), truth, 40),
            (Some(pose(1.0)), truth, 3),
            (Some(pose(2.0)), truth, 5),
            (None, truth, 0),
        ];
        let c = ConfidenceCurve::from_results(&results, &MetricsConfig::default()).unwrap();
        assert_eq!(c.frames, 5);
        let got: Vec<(usize, f64, f64)> = c.points.iter().map(|p| (p.min_inliers, p.tsr, p.psr)).collect();
        assert_eq!(got, vec![(0, 0.4, 0.8), (3, 0.4, 0.8), (5, 0.4, 0.6), (30, 0.4, 0.4), (40, 0.2, 0.2)]);
        let t = c.threshold.unwrap();
        assert_eq!((t.min_inliers, t.tsr, t.psr), (30, 0.4, 0.4));
        assert_eq!(c.unthresholded().unwrap().wrong_points(), 40.0);
    }

    #[test]
    fn the_unthresholded_point_is_the_metrics_of_the_run() {
        let truth = pose(0.0);
        let results: Vec<_> =
            (0..50).map(|i| (Some(pose(if i % 3 == 0 { 5.0 } else { 0.0 })), truth, i % 7)).collect();
        let cfg = MetricsConfig::default();
        let c = ConfidenceCurve::from_results(&results, &cfg).unwrap();
        let pairs: Vec<_> = results.iter().map(|(p, t, _)| (*p, *t)).collect();
        let m = super::super::Metrics::from_results(&pairs, &cfg).unwrap();
        let p0 = c.unthresholded().unwrap();
        assert_eq!((p0.tsr, p0.psr), (m.tsr, m.psr));
        // TSR and PSR never rise with the threshold.
        for w in c.points.windows(2) {
            assert!(w[1].min_inliers > w[0].min_inliers);
            assert!(w[1].tsr <= w[0].tsr && w[1].psr <= w[0].psr);
        }
    }

    #[test]
    fn where_the_most_confident_answer_is_wrong_only_refusing_all_gets_there() {
        let truth = pose(0.0);
        let results = vec![(Some(pose(1.0)), truth, 50), (Some(pose(0.0)), truth, 10), (None, truth, 0)];
        let c = ConfidenceCurve::from_results(&results, &MetricsConfig::default()).unwrap();
        let t = c.threshold.unwrap();
        assert_eq!((t.min_inliers, t.tsr, t.psr), (51, 0.0, 0.0));
        assert_eq!(c.points.last(), Some(&t));
    }

    #[test]
    fn no_frames_no_threshold() {
        let c = ConfidenceCurve::from_results(&[], &MetricsConfig::default()).unwrap();
        assert_eq!(c.frames, 0);
        assert_eq!(c.threshold, None);
        assert_eq!(c.points.len(), 1);
    }
}
