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

fn field_path(prefix: &str, name: &str) -> String {
    if prefix.is_empty() { name.to_owned() } else { format!("{prefix}.{name}") }
}

fn check_range(prefix: &str, name: &str, value: f64, lo: f64, hi: f64, lo_open: bool) -> Result<()> {
    let above = if lo_open { value > lo } else { value >= lo };
    if value.is_finite() && above && value <= hi {
        Ok(())
    } else {
        let open = if lo_open { "(" } else { "[" };
        Err(SynthError::invalid(
            field_path(prefix, name),
            format!("must lie in {open}{lo}, {hi}], got {value}"),
        ))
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
