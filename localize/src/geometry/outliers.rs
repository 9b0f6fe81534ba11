//! Outlier removal on motion-capture positions: the paper's sliding-window test (Map Creation)
//! and the local-motion test of [`super::motion_outliers`], chosen by [`OutlierConfig::method`].

use serde::{Deserialize, Serialize};

use super::motion_outliers::{DEFAULT_HALF_WINDOW_S, LocalMotion, TrackSample, Verdict};
use crate::Pose2;
use crate::error::{LocalizeError, Result};

/// The paper's α: a position is dropped when it lies more than α·σ from its window's mean.
pub const PAPER_OUTLIER_ALPHA: f64 = 0.8;

/// Default window length, samples.
pub const DEFAULT_OUTLIER_WINDOW: usize = 15;

/// Which test removes motion-capture outliers.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OutlierMethod {
    /// The paper's: a position more than α·σ from its window's mean is dropped. It drops good
    /// poses wherever the window's mean is off the track (its ends, U-turns), and cannot see a
    /// flipped heading.
    WindowMean,
    /// The default: a position or heading off the local motion of its neighbours is dropped
    /// ([`super::motion_outliers`]).
    #[default]
    LocalMotion,
}

/// Outlier removal settings.
///
/// The paper's window-mean test ([`OutlierMethod::WindowMean`]): for sample `i` the window is
/// the `window` consecutive samples centred on `i`
/// (`i − window/2 ..= i − window/2 + window − 1`), shifted inwards at the ends of the track so
/// that it always holds `window` samples (all samples when the track is shorter). The window
/// includes sample `i` itself. With μ the mean position of the window and
/// σ = sqrt(mean |p − μ|²) (the RMS distance to the mean, i.e. the 2-D standard deviation), the
/// sample is dropped when |p_i − μ| > α·σ (strictly greater: a window of identical positions
/// keeps everything).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OutlierConfig {
    /// The test. Default [`OutlierMethod::LocalMotion`]; [`OutlierMethod::WindowMean`] is the
    /// paper's.
    pub method: OutlierMethod,
    /// Window-mean test: window length, samples; at least 3. Default 15 (75 ms of 200 Hz
    /// mocap, or 15 frames).
    pub window: usize,
    /// Window-mean test: threshold factor α on the window's σ, dimensionless, > 0. Default 0.8
    /// (the paper's).
    pub alpha: f64,
    /// Local-motion test: the neighbours' time window on either side, seconds. Default
    /// [`DEFAULT_HALF_WINDOW_S`].
    pub half_window_s: f64,
}

impl Default for OutlierConfig {
    fn default() -> Self {
        Self::local_motion()
    }
}

impl OutlierConfig {
    /// The paper's window-mean test with its α.
    pub fn paper() -> Self {
        Self {
            method: OutlierMethod::WindowMean,
            window: DEFAULT_OUTLIER_WINDOW,
            alpha: PAPER_OUTLIER_ALPHA,
            half_window_s: DEFAULT_HALF_WINDOW_S,
        }
    }

    /// The local-motion test with its defaults.
    pub fn local_motion() -> Self {
        Self { method: OutlierMethod::LocalMotion, ..Self::paper() }
    }

    /// The verdict on every sample of a recorded track, by [`Self::method`]. The window-mean
    /// test uses the positions only and calls every dropped sample a [`Verdict::Position`]
    /// outlier.
    pub fn verdicts(&self, track: &[TrackSample]) -> Result<Vec<Verdict>> {
        match self.method {
            OutlierMethod::WindowMean => {
                let xy: Vec<[f64; 2]> = track.iter().map(|s| [s.x_m, s.y_m]).collect();
                let keep = remove_outliers_xy(&xy, self)?;
                Ok(keep.into_iter().map(|k| if k { Verdict::Keep } else { Verdict::Position }).collect())
            }
            OutlierMethod::LocalMotion => {
                self.validate()?;
                LocalMotion { half_window_s: self.half_window_s }.verdicts(track)
            }
        }
    }

    /// Checks the ranges; errors name `outliers.<field>`.
    pub fn validate(&self) -> Result<()> {
        LocalMotion { half_window_s: self.half_window_s }.validate()?;
        if self.window < 3 {
            return Err(LocalizeError::invalid("outliers.window", format!("{} < 3 samples", self.window)));
        }
        if !(self.alpha.is_finite() && self.alpha > 0.0) {
            return Err(LocalizeError::invalid(
                "outliers.alpha",
                format!("{} is not finite and > 0", self.alpha),
            ));
        }
        Ok(())
    }
}

/// The paper's window-mean test ([`OutlierMethod::WindowMean`], whatever `cfg.method` says):
/// which positions (x, y in metres, in track order) to keep, `true` = keep.
/// [`OutlierConfig::verdicts`] runs the test `cfg.method` names.
///
/// Non-finite positions are always dropped and are left out of every window's statistics.
pub fn remove_outliers_xy(positions_m: &[[f64; 2]], cfg: &OutlierConfig) -> Result<Vec<bool>> {
    cfg.validate()?;
    let finite: Vec<usize> =
        (0..positions_m.len()).filter(|&i| positions_m[i].iter().all(|v| v.is_finite())).collect();
    let mut keep = vec![false; positions_m.len()];
    let n = finite.len();
    if n == 0 {
        return Ok(keep);
    }
    let w = cfg.window.min(n);
    for (k, &i) in finite.iter().enumerate() {
        let start = k.saturating_sub(cfg.window / 2).min(n - w);
        let window = &finite[start..start + w];
        let (mut mx, mut my) = (0.0, 0.0);
        for &j in window {
            mx += positions_m[j][0];
            my += positions_m[j][1];
        }
        mx /= w as f64;
        my /= w as f64;
        let mut var = 0.0;
        for &j in window {
            let dx = positions_m[j][0] - mx;
            let dy = positions_m[j][1] - my;
            var += dx * dx + dy * dy;
        }
        let sigma = (var / w as f64).sqrt();
        let d = ((positions_m[i][0] - mx).powi(2) + (positions_m[i][1] - my).powi(2)).sqrt();
        keep[i] = d <= cfg.alpha * sigma;
    }
    Ok(keep)
}

/// [`remove_outliers_xy`] (the paper's test) on the translations of `poses` (the yaw is not
/// used).
pub fn remove_outliers(poses: &[Pose2], cfg: &OutlierConfig) -> Result<Vec<bool>> {
    let xy: Vec<[f64; 2]> = poses.iter().map(|p| [p.translation.x, p.translation.y]).collect();
    remove_outliers_xy(&xy, cfg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::test_util::gauss;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A smooth curved track sampled at `rate_hz`, 0.2 m/s, with 0.4 mm noise and 3 cm jumps on
    /// every `every`-th sample. Returns positions and the injected-outlier mask.
    fn track(n: usize, every: usize, rate_hz: f64, seed: u64) -> (Vec<[f64; 2]>, Vec<bool>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let step_m = 0.2 / rate_hz;
        let mut pts = Vec::with_capacity(n);
        let mut bad = vec![false; n];
        for (i, b) in bad.iter_mut().enumerate() {
            let s = i as f64 * step_m;
            // A gentle S-curve (radius ~0.5 m).
            let (x, y) = (s, 0.1 * (s / 0.3).sin());
            let nx: f64 = gauss(&mut rng) * 0.0004;
            let ny: f64 = gauss(&mut rng) * 0.0004;
            let mut p = [x + nx, y + ny];
            if i % every == every / 2 {
                let a: f64 = rng.random::<f64>() * std::f64::consts::TAU;
                p[0] += 0.03 * a.cos();
                p[1] += 0.03 * a.sin();
                *b = true;
            }
            pts.push(p);
        }
        (pts, bad)
    }

    /// Fractions (outliers dropped, good kept).
    fn fractions(pts: &[[f64; 2]], bad: &[bool], cfg: &OutlierConfig) -> (f64, f64) {
        let keep = remove_outliers_xy(pts, cfg).unwrap();
        let n_bad = bad.iter().filter(|b| **b).count();
        let dropped_bad = (0..pts.len()).filter(|&i| bad[i] && !keep[i]).count();
        let kept_good = (0..pts.len()).filter(|&i| !bad[i] && keep[i]).count();
        (dropped_bad as f64 / n_bad as f64, kept_good as f64 / (pts.len() - n_bad) as f64)
    }

    #[test]
    fn drops_injected_outliers_and_keeps_most_of_the_rest() {
        // One 3 cm jump every 20 samples, at the 60 Hz frame rate and at the 200 Hz mocap rate.
        // Measured (seed 7): 60 Hz dropped 100 % of jumps, kept 99.75 % of good samples;
        // 200 Hz dropped 100 %, kept 99.89 %.
        for (rate_hz, min_kept) in [(60.0, 0.98), (200.0, 0.9)] {
            let (pts, bad) = track(3000, 20, rate_hz, 7);
            let (dropped, kept) = fractions(&pts, &bad, &OutlierConfig::default());
            assert!(dropped >= 0.99, "{rate_hz} Hz: dropped only {dropped} of the outliers");
            assert!(kept >= min_kept, "{rate_hz} Hz: kept only {kept} of the good samples");
        }
    }

    #[test]
    fn a_standing_robot_loses_a_fair_share_of_good_samples() {
        // Pure noise around a fixed point: |p−μ| is Rayleigh-like with RMS σ, so α = 0.8 keeps
        // about 1 − exp(−0.64) ≈ 47 % (measured 44.9 %). This documents the paper's α on a
        // still track.
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let pts: Vec<[f64; 2]> =
            (0..4000).map(|_| [gauss(&mut rng) * 4e-4, gauss(&mut rng) * 4e-4]).collect();
        let keep = remove_outliers_xy(&pts, &OutlierConfig::default()).unwrap();
        let kept = keep.iter().filter(|k| **k).count() as f64 / pts.len() as f64;
        assert!((0.4..0.65).contains(&kept), "kept {kept}");
    }

    #[test]
    fn identical_positions_are_all_kept_and_nan_is_dropped() {
        let mut pts = vec![[1.0, 2.0]; 10];
        pts[4] = [f64::NAN, 0.0];
        let keep = remove_outliers_xy(&pts, &OutlierConfig::default()).unwrap();
        assert_eq!(keep.iter().filter(|k| **k).count(), 9);
        assert!(!keep[4]);
    }

    #[test]
    fn validate_names_the_field() {
        let cfg = OutlierConfig { window: 2, ..Default::default() };
        let err = remove_outliers_xy(&[[0.0, 0.0]], &cfg).unwrap_err();
        assert!(
            matches!(err, LocalizeError::InvalidParameter { ref field, .. } if field == "outliers.window")
        );
        let cfg = OutlierConfig { alpha: -1.0, ..Default::default() };
        assert!(cfg.validate().is_err());
    }
}
