//! Simulated motion capture: the recorded ground truth of a run, as a real dataset has it.
//!
//! The paper's ground truth is a Vicon system at 200 Hz, synchronised to the frames with about
//! 0.5 cm precision. [`simulate_mocap`] samples a [`Motion`] the same way: at a fixed rate on the
//! mocap's own clock, with Gaussian position and yaw noise, occasional outliers (position jumps
//! and flipped markers, yaw off by π), a clock offset to the camera with per-sample timestamp
//! jitter, and optional dropouts. [`interpolate_pose`] then gives the per-frame *recorded*
//! ground truth exactly as a dataset tool would compute it (linear in position, shortest arc in
//! yaw), so it inherits the noise, the offset and the outliers, while the exact truth stays
//! available from the [`Motion`] itself.
//!
//! Timing model: the mocap samples the robot at camera times `τᵢ = −lead_s + i / rate_hz` and
//! stamps each sample `t_s = τᵢ + time_offset_s + jitterᵢ`. A sample stamped `t_s` therefore
//! holds the pose of camera time `t_s − time_offset_s − jitterᵢ`, and the recorded pose at a
//! frame time `t` lags the exact one by about `velocity · time_offset_s`.

use std::f64::consts::{PI, TAU};

use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::error::{Result, SynthError};
use crate::pose::{Motion, RobotPose};
use crate::rng::stream_rng;
use crate::validate::{check_range_above, field_path};

/// Timestamp jitter is clamped to ± this fraction of the sample period, so that stamps stay
/// strictly increasing.
const JITTER_CLAMP_PERIODS: f64 = 0.4;
/// Largest accepted sample rate, Hz.
const MAX_RATE_HZ: f64 = 1.0e5;
/// Largest accepted clock offset and lead, seconds.
const MAX_OFFSET_S: f64 = 10.0;
/// Largest accepted number of samples in one run.
const MAX_SAMPLES: f64 = 1.0e9;

/// Motion-capture simulation settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MocapConfig {
    /// Sample rate, Hz. Default 200 (the paper's Vicon).
    pub rate_hz: f64,
    /// Standard deviation of the position noise on each axis, metres. Default 0.0004 (0.4 mm).
    pub position_noise_m: f64,
    /// Standard deviation of the yaw noise, radians. Default 0.002 (0.11°).
    pub yaw_noise_rad: f64,
    /// Probability per sample of a position jump outlier. Default 0.0005.
    pub jump_probability: f64,
    /// Standard deviation of a jump on each axis, metres. Default 0.03.
    pub jump_sigma_m: f64,
    /// Probability per sample of a flipped marker: yaw off by π. Default 0.0002.
    pub flip_probability: f64,
    /// Offset of the mocap clock to the camera clock, seconds: a sample of the pose at camera
    /// time τ is stamped τ + offset. Default 0.002.
    pub time_offset_s: f64,
    /// Standard deviation of each sample's timestamp jitter, seconds, clamped to ±0.4 sample
    /// periods. Default 0.0002.
    pub time_jitter_s: f64,
    /// Probability per sample that a dropout (no samples) starts there. Default 0 (off).
    pub dropout_probability: f64,
    /// Mean length of a dropout, seconds (exponentially distributed). Default 0.05.
    pub dropout_mean_s: f64,
    /// The recording starts this long before the run's t = 0 and ends this long after its end
    /// (the robot stands still there), seconds. Default 0.1. Keep it above
    /// `|time_offset_s|` plus the jitter, so that every frame has recorded ground truth.
    pub lead_s: f64,
}

impl Default for MocapConfig {
    fn default() -> Self {
        Self {
            rate_hz: 200.0,
            position_noise_m: 0.0004,
            yaw_noise_rad: 0.002,
            jump_probability: 0.0005,
            jump_sigma_m: 0.03,
            flip_probability: 0.0002,
            time_offset_s: 0.002,
            time_jitter_s: 0.0002,
            dropout_probability: 0.0,
            dropout_mean_s: 0.05,
            lead_s: 0.1,
        }
    }
}

fn check_range(prefix: &str, name: &str, value: f64, lo: f64, hi: f64, lo_open: bool) -> Result<()> {
    let field = field_path(prefix, name);
    if lo_open {
        check_range_above(&field, value, lo, hi)
    } else {
        crate::validate::check_range(&field, value, lo, hi)
    }
}

impl MocapConfig {
    /// An ideal recorder: the same rate and lead, no noise, outliers, offset, jitter or
    /// dropouts.
    pub fn ideal(&self) -> Self {
        Self {
            position_noise_m: 0.0,
            yaw_noise_rad: 0.0,
            jump_probability: 0.0,
            flip_probability: 0.0,
            time_offset_s: 0.0,
            time_jitter_s: 0.0,
            dropout_probability: 0.0,
            ..*self
        }
    }

    /// Checks every range; errors name the bare field, e.g. `rate_hz`.
    pub fn validate(&self) -> Result<()> {
        self.validate_at("")
    }

    /// Checks every range; errors name `prefix.field`, e.g. `mocap.rate_hz`.
    pub fn validate_at(&self, p: &str) -> Result<()> {
        check_range(p, "rate_hz", self.rate_hz, 0.0, MAX_RATE_HZ, true)?;
        check_range(p, "position_noise_m", self.position_noise_m, 0.0, 1.0, false)?;
        check_range(p, "yaw_noise_rad", self.yaw_noise_rad, 0.0, PI, false)?;
        check_range(p, "jump_probability", self.jump_probability, 0.0, 1.0, false)?;
        check_range(p, "jump_sigma_m", self.jump_sigma_m, 0.0, 100.0, false)?;
        check_range(p, "flip_probability", self.flip_probability, 0.0, 1.0, false)?;
        check_range(p, "time_offset_s", self.time_offset_s, -MAX_OFFSET_S, MAX_OFFSET_S, false)?;
        check_range(p, "time_jitter_s", self.time_jitter_s, 0.0, 1.0, false)?;
        check_range(p, "dropout_probability", self.dropout_probability, 0.0, 1.0, false)?;
        check_range(p, "dropout_mean_s", self.dropout_mean_s, 0.0, 3600.0, true)?;
        check_range(p, "lead_s", self.lead_s, 0.0, MAX_OFFSET_S, false)
    }
}

/// One recorded motion-capture sample.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MocapSample {
    /// Timestamp on the camera's time axis (offset and jitter included), seconds.
    pub t_s: f64,
    /// Recorded world x, metres.
    pub x_m: f64,
    /// Recorded world y, metres.
    pub y_m: f64,
    /// Recorded yaw, radians, wrapped to (−π, π].
    pub yaw_rad: f64,
    /// Ground truth for tests: this sample is an injected outlier (jump or flip).
    pub outlier: bool,
}

/// Wraps an angle to (−π, π].
pub fn wrap_angle_rad(angle_rad: f64) -> f64 {
    let wrapped = angle_rad - TAU * (angle_rad / TAU).round();
    if wrapped <= -PI { wrapped + TAU } else { wrapped }
}

/// Records `motion` with the simulated motion-capture system.
///
/// Deterministic per `(motion, config, seed)` (stream `"mocap"`); every sample draws the same
/// number of random values whatever the configuration, so switching one effect on or off does
/// not reshuffle the others. Timestamps are strictly increasing.
pub fn simulate_mocap(motion: &dyn Motion, config: &MocapConfig, seed: u64) -> Result<Vec<MocapSample>> {
    config.validate()?;
    let duration_s = motion.duration_s();
    if !(duration_s.is_finite() && duration_s >= 0.0) {
        return Err(SynthError::invalid(
            "duration_s",
            format!("the motion's duration must be >= 0, got {duration_s}"),
        ));
    }
    let period_s = 1.0 / config.rate_hz;
    let span_s = duration_s + 2.0 * config.lead_s;
    let count = (span_s * config.rate_hz * (1.0 + 1e-12)).floor() + 1.0;
    if count > MAX_SAMPLES {
        return Err(SynthError::invalid(
            "rate_hz",
            format!("gives {count:.0} samples, more than {MAX_SAMPLES}"),
        ));
    }
    let count = count as u64;
    let jitter_max_s = JITTER_CLAMP_PERIODS * period_s;
    let mut rng = stream_rng(seed, "mocap", &[]);
    let mut samples = Vec::with_capacity(count as usize);
    let mut dropout_until_s = f64::NEG_INFINITY;
    for i in 0..count {
        // Fixed draw order and count per sample.
        let nx: f64 = rng.sample(StandardNormal);
        let ny: f64 = rng.sample(StandardNormal);
        let nyaw: f64 = rng.sample(StandardNormal);
        let njitter: f64 = rng.sample(StandardNormal);
        let u_jump: f64 = rng.random();
        let jx: f64 = rng.sample(StandardNormal);
        let jy: f64 = rng.sample(StandardNormal);
        let u_flip: f64 = rng.random();
        let u_drop: f64 = rng.random();
        let u_drop_len: f64 = rng.random();

        let tau_s = -config.lead_s + i as f64 * period_s;
        if u_drop < config.dropout_probability && tau_s >= dropout_until_s {
            dropout_until_s = tau_s - config.dropout_mean_s * (1.0 - u_drop_len).ln();
        }
        if tau_s < dropout_until_s {
            continue;
        }
        let pose = motion.pose_at(tau_s);
        let jitter_s = (config.time_jitter_s * njitter).clamp(-jitter_max_s, jitter_max_s);
        let mut sample = MocapSample {
            t_s: tau_s + config.time_offset_s + jitter_s,
            x_m: pose.x_m + config.position_noise_m * nx,
            y_m: pose.y_m + config.position_noise_m * ny,
            yaw_rad: pose.yaw_rad + config.yaw_noise_rad * nyaw,
            outlier: false,
        };
        if u_jump < config.jump_probability {
            sample.x_m += config.jump_sigma_m * jx;
            sample.y_m += config.jump_sigma_m * jy;
            sample.outlier = true;
        }
        if u_flip < config.flip_probability {
            sample.yaw_rad += PI;
            sample.outlier = true;
        }
        sample.yaw_rad = wrap_angle_rad(sample.yaw_rad);
        samples.push(sample);
    }
    Ok(samples)
}

/// The recorded pose at `t_s`, interpolated from the stream: linear in position, along the
/// shorter arc in yaw (result wrapped to (−π, π]); the out-of-plane terms are zero. `None`
/// outside the stream's span `[first.t_s, last.t_s]` or for an empty stream. `samples` must be
/// sorted by time, as [`simulate_mocap`] returns them.
pub fn interpolate_pose(samples: &[MocapSample], t_s: f64) -> Option<RobotPose> {
    interpolate_pose_within(samples, t_s, f64::INFINITY)
}

/// Like [`interpolate_pose`], but also `None` when the two samples around `t_s` are more than
/// `max_gap_s` apart (a dropout), as careful dataset tools do.
pub fn interpolate_pose_within(samples: &[MocapSample], t_s: f64, max_gap_s: f64) -> Option<RobotPose> {
    let (first, last) = (samples.first()?, samples.last()?);
    if !(t_s >= first.t_s && t_s <= last.t_s) {
        return None;
    }
    let i = samples.partition_point(|s| s.t_s <= t_s).saturating_sub(1).min(samples.len().saturating_sub(2));
    let a = &samples[i];
    let Some(b) = samples.get(i + 1) else {
        // A single sample: its own time is the only one inside the span.
        return Some(RobotPose::planar(a.x_m, a.y_m, a.yaw_rad));
    };
    let gap_s = b.t_s - a.t_s;
    if gap_s > max_gap_s {
        return None;
    }
    let u = if gap_s > 0.0 { ((t_s - a.t_s) / gap_s).clamp(0.0, 1.0) } else { 0.0 };
    let dyaw = wrap_angle_rad(b.yaw_rad - a.yaw_rad);
    Some(RobotPose::planar(
        a.x_m + u * (b.x_m - a.x_m),
        a.y_m + u * (b.y_m - a.y_m),
        wrap_angle_rad(a.yaw_rad + u * dyaw),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::ConstantVelocity;
    use crate::trajectory::{EvalSpec, Trajectory};

    fn straight(duration_s: f64) -> ConstantVelocity {
        ConstantVelocity {
            start: RobotPose::planar(1.0, 2.0, 0.3),
            velocity_m_s: [0.3, 0.0],
            yaw_rate_rad_s: 0.2,
            duration_s,
        }
    }

    fn mean_std(values: &[f64]) -> (f64, f64) {
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let var = values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / (n - 1.0);
        (mean, var.sqrt())
    }

    #[test]
    fn samples_at_the_rate_strictly_increasing() {
        let config = MocapConfig::default();
        let samples = simulate_mocap(&straight(10.0), &config, 1).unwrap();
        let expected = ((10.0 + 2.0 * config.lead_s) * config.rate_hz).round() as usize + 1;
        assert_eq!(samples.len(), expected);
        let gaps: Vec<f64> = samples.windows(2).map(|w| w[1].t_s - w[0].t_s).collect();
        assert!(gaps.iter().all(|&g| g > 0.0));
        let (mean, _) = mean_std(&gaps);
        assert!((mean - 1.0 / 200.0).abs() < 1e-6, "{mean}");
        let span = samples.last().unwrap().t_s - samples[0].t_s;
        assert!((span - 10.2).abs() < 0.002, "{span}");
        // Huge jitter is clamped and never reorders the stream.
        let wild = MocapConfig { time_jitter_s: 0.05, ..config };
        let samples = simulate_mocap(&straight(10.0), &wild, 1).unwrap();
        assert!(samples.windows(2).all(|w| w[1].t_s > w[0].t_s));
    }

    #[test]
    fn noise_statistics_match_sigma() {
        let config = MocapConfig {
            jump_probability: 0.0,
            flip_probability: 0.0,
            time_offset_s: 0.0,
            time_jitter_s: 0.0,
            ..MocapConfig::default()
        };
        let motion = straight(100.0);
        let samples = simulate_mocap(&motion, &config, 7).unwrap();
        let mut dx = Vec::new();
        let mut dy = Vec::new();
        let mut dyaw = Vec::new();
        for s in &samples {
            let truth = motion.pose_at(s.t_s);
            dx.push(s.x_m - truth.x_m);
            dy.push(s.y_m - truth.y_m);
            dyaw.push(wrap_angle_rad(s.yaw_rad - truth.yaw_rad));
            assert!(!s.outlier);
        }
        for (values, sigma) in
            [(&dx, config.position_noise_m), (&dy, config.position_noise_m), (&dyaw, config.yaw_noise_rad)]
        {
            let (mean, std) = mean_std(values);
            assert!(mean.abs() < 4.0 * sigma / (values.len() as f64).sqrt(), "mean {mean}");
            assert!((std / sigma - 1.0).abs() < 0.03, "std {std} vs {sigma}");
        }
    }

    #[test]
    fn injected_outlier_rates_match() {
        let config = MocapConfig {
            jump_probability: 0.01,
            flip_probability: 0.005,
            time_offset_s: 0.0,
            time_jitter_s: 0.0,
            ..MocapConfig::default()
        };
        let motion = straight(200.0);
        let samples = simulate_mocap(&motion, &config, 3).unwrap();
        let n = samples.len() as f64;
        let (mut jumps, mut flips) = (0.0, 0.0);
        for s in samples.iter().filter(|s| s.outlier) {
            let truth = motion.pose_at(s.t_s);
            if wrap_angle_rad(s.yaw_rad - truth.yaw_rad).abs() > 3.0 {
                flips += 1.0;
            }
            if (s.x_m - truth.x_m).hypot(s.y_m - truth.y_m) > 0.003 {
                jumps += 1.0;
            }
        }
        // Flagged flips really are off by π; jumps really moved (all but the ~1 % of tiny jumps).
        for (count, p, tol) in [(flips, config.flip_probability, 0.0), (jumps, config.jump_probability, 0.02)]
        {
            let expected = n * p * (1.0 - tol);
            let sd = (n * p * (1.0 - p)).sqrt();
            assert!((count - expected).abs() < 4.0 * sd, "{count} vs {expected} ± {sd}");
        }
        let flagged = samples.iter().filter(|s| s.outlier).count() as f64;
        let p_any = 1.0 - (1.0 - config.jump_probability) * (1.0 - config.flip_probability);
        assert!((flagged - n * p_any).abs() < 4.0 * (n * p_any).sqrt(), "{flagged}");
        // Unflagged samples are within noise.
        for s in samples.iter().filter(|s| !s.outlier) {
            let truth = motion.pose_at(s.t_s);
            assert!((s.x_m - truth.x_m).hypot(s.y_m - truth.y_m) < 8.0 * config.position_noise_m);
        }
    }

    #[test]
    fn noise_free_interpolation_is_exact() {
        let ideal = MocapConfig::default().ideal();
        // Linear motion: exact everywhere between samples.
        let motion = straight(5.0);
        let samples = simulate_mocap(&motion, &ideal, 1).unwrap();
        for i in 0..1000 {
            let t = 0.0049 * i as f64 + 0.0007;
            let got = interpolate_pose(&samples, t).unwrap();
            let want = motion.pose_at(t);
            assert!((got.x_m - want.x_m).abs() < 1e-12 && (got.y_m - want.y_m).abs() < 1e-12, "t {t}");
            assert!(wrap_angle_rad(got.yaw_rad - want.yaw_rad).abs() < 1e-12, "t {t}");
        }
        // A curved trajectory: exact at the sample times.
        let traj = Trajectory::evaluation(&EvalSpec { duration_s: 10.0, ..EvalSpec::default() }, 5).unwrap();
        let samples = simulate_mocap(&traj, &ideal, 1).unwrap();
        for s in samples.iter().step_by(7) {
            let got = interpolate_pose(&samples, s.t_s).unwrap();
            let want = traj.pose_at(s.t_s);
            assert!((got.x_m - want.x_m).abs() < 1e-12 && (got.y_m - want.y_m).abs() < 1e-12);
            assert!(wrap_angle_rad(got.yaw_rad - want.yaw_rad).abs() < 1e-12);
        }
        // Every frame time of the run has recorded truth; outside the span there is none.
        assert!(
            interpolate_pose(&samples, 0.0).is_some()
                && interpolate_pose(&samples, traj.duration_s()).is_some()
        );
        assert!(interpolate_pose(&samples, -0.2).is_none() && interpolate_pose(&samples, 10.5).is_none());
        assert!(interpolate_pose(&[], 0.0).is_none());
    }

    #[test]
    fn time_offset_shifts_the_recorded_pose_by_velocity_times_offset() {
        let motion = straight(5.0);
        for (offset, jitter) in [(0.002, 0.0), (-0.004, 0.0), (0.002, 0.0002)] {
            let config = MocapConfig {
                time_offset_s: offset,
                time_jitter_s: jitter,
                ..MocapConfig::default().ideal()
            };
            let samples = simulate_mocap(&motion, &config, 2).unwrap();
            let shifts: Vec<f64> = (0..2000)
                .map(|i| {
                    let t = 0.1 + i as f64 * 0.0023;
                    interpolate_pose(&samples, t).unwrap().x_m - motion.pose_at(t).x_m
                })
                .collect();
            let (mean, _) = mean_std(&shifts);
            let expected = -motion.velocity_m_s[0] * offset;
            // Jitter adds zero-mean noise of ≈ v·σ_jitter / √samples to the mean shift.
            let tol = if jitter > 0.0 { 1.5e-5 } else { 1e-9 };
            assert!((mean - expected).abs() < tol, "offset {offset}: {mean} vs {expected}");
        }
    }

    #[test]
    fn dropouts_leave_gaps() {
        let config =
            MocapConfig { dropout_probability: 0.01, dropout_mean_s: 0.05, ..MocapConfig::default() };
        let full = simulate_mocap(&straight(30.0), &MocapConfig::default(), 4).unwrap();
        let holey = simulate_mocap(&straight(30.0), &config, 4).unwrap();
        let missing = 1.0 - holey.len() as f64 / full.len() as f64;
        // Each dropout hides ≈ 10 samples after ≈ 100 present ones.
        assert!(missing > 0.04 && missing < 0.15, "{missing}");
        let gap = holey.windows(2).find(|w| w[1].t_s - w[0].t_s > 0.02).unwrap();
        let mid = 0.5 * (gap[0].t_s + gap[1].t_s);
        assert!(interpolate_pose(&holey, mid).is_some());
        assert!(interpolate_pose_within(&holey, mid, 0.02).is_none());
        assert!(interpolate_pose_within(&holey, holey[0].t_s + 0.001, 0.02).is_some());
    }

    #[test]
    fn deterministic_per_seed() {
        let config = MocapConfig::default();
        let a = simulate_mocap(&straight(5.0), &config, 9).unwrap();
        let b = simulate_mocap(&straight(5.0), &config, 9).unwrap();
        let c = simulate_mocap(&straight(5.0), &config, 10).unwrap();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn shortest_arc_yaw_interpolation() {
        let s = |t_s: f64, yaw_rad: f64| MocapSample { t_s, x_m: 0.0, y_m: 0.0, yaw_rad, outlier: false };
        let samples = [s(0.0, PI - 0.1), s(1.0, -PI + 0.1)];
        let mid = interpolate_pose(&samples, 0.5).unwrap().yaw_rad;
        assert!((mid.abs() - PI).abs() < 1e-12, "{mid}");
        assert!((wrap_angle_rad(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle_rad(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle_rad(0.5 - TAU) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn validate_names_the_field() {
        let field = |c: MocapConfig, prefix: &str| match c.validate_at(prefix) {
            Err(SynthError::InvalidParameter { field, .. }) => field,
            other => panic!("{other:?}"),
        };
        assert_eq!(field(MocapConfig { rate_hz: 0.0, ..MocapConfig::default() }, ""), "rate_hz");
        assert_eq!(
            field(MocapConfig { jump_probability: 1.5, ..MocapConfig::default() }, "mocap"),
            "mocap.jump_probability"
        );
        assert_eq!(
            field(MocapConfig { position_noise_m: -1e-3, ..MocapConfig::default() }, ""),
            "position_noise_m"
        );
        assert_eq!(
            field(MocapConfig { time_offset_s: f64::NAN, ..MocapConfig::default() }, ""),
            "time_offset_s"
        );
        assert!(MocapConfig::default().validate().is_ok());
        assert!(
            simulate_mocap(&straight(1.0), &MocapConfig { dropout_mean_s: 0.0, ..MocapConfig::default() }, 0)
                .is_err()
        );
    }
}
