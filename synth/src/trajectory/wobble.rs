//! Seeded wobbles: the heading wobble of both run kinds, and the height, pitch and roll wobbles
//! in time; each channel a sum of sinusoids.

use std::f64::consts::TAU;

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::validate::{check_at_most, check_non_negative, check_positive};
use crate::error::Result;
use crate::rng::stream_rng;

/// Sinusoids summed in every wobble channel.
const WOBBLE_COMPONENTS: usize = 3;

/// Small seeded wobbles added to a path: a lateral heading wobble, and out-of-plane height,
/// pitch and roll wobbles that the camera model turns into defocus and perspective.
///
/// Every channel is a sum of three sinusoids with seeded phases and periods spread over
/// 0.5–1.5 × the configured period (0.7–1.3 × for the out-of-plane channels), scaled so that
/// the amplitude is the channel's peak.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Wobble {
    /// Peak deviation of the heading from the nominal path direction, radians. Default 0.005
    /// (0.29°). On mapping lanes it is a lateral weave of the path (about ±0.6 mm with the
    /// defaults, fading out at the lane ends); on evaluation paths it adds to the curvature.
    pub heading_amplitude_rad: f64,
    /// Typical period of the heading wobble at cruise speed, seconds. Default 4.0.
    pub heading_period_s: f64,
    /// Peak change of the camera height, metres (positive = further from the floor). Default 0.
    pub height_amplitude_m: f64,
    /// Peak pitch, radians. Default 0.
    pub pitch_amplitude_rad: f64,
    /// Peak roll, radians. Default 0.
    pub roll_amplitude_rad: f64,
    /// Typical period of the height, pitch and roll wobbles, seconds. Default 1.0.
    pub out_of_plane_period_s: f64,
}

impl Default for Wobble {
    fn default() -> Self {
        Self {
            heading_amplitude_rad: 0.005,
            heading_period_s: 4.0,
            height_amplitude_m: 0.0,
            pitch_amplitude_rad: 0.0,
            roll_amplitude_rad: 0.0,
            out_of_plane_period_s: 1.0,
        }
    }
}

/// Largest accepted heading wobble, radians (the wobble is meant to be small).
const MAX_HEADING_WOBBLE_RAD: f64 = 0.2;
/// Largest accepted pitch or roll wobble, radians.
const MAX_TILT_WOBBLE_RAD: f64 = 0.2;
/// Largest accepted height wobble, metres.
const MAX_HEIGHT_WOBBLE_M: f64 = 0.02;

impl Wobble {
    /// No wobble at all.
    pub fn none() -> Self {
        Self { heading_amplitude_rad: 0.0, ..Self::default() }
    }

    /// Checks the ranges; errors name `prefix.field` (the bare field with an empty prefix).
    pub fn validate_at(&self, prefix: &str) -> Result<()> {
        check_non_negative(prefix, "heading_amplitude_rad", self.heading_amplitude_rad)?;
        check_at_most(prefix, "heading_amplitude_rad", self.heading_amplitude_rad, MAX_HEADING_WOBBLE_RAD)?;
        check_positive(prefix, "heading_period_s", self.heading_period_s)?;
        check_non_negative(prefix, "height_amplitude_m", self.height_amplitude_m)?;
        check_at_most(prefix, "height_amplitude_m", self.height_amplitude_m, MAX_HEIGHT_WOBBLE_M)?;
        check_non_negative(prefix, "pitch_amplitude_rad", self.pitch_amplitude_rad)?;
        check_at_most(prefix, "pitch_amplitude_rad", self.pitch_amplitude_rad, MAX_TILT_WOBBLE_RAD)?;
        check_non_negative(prefix, "roll_amplitude_rad", self.roll_amplitude_rad)?;
        check_at_most(prefix, "roll_amplitude_rad", self.roll_amplitude_rad, MAX_TILT_WOBBLE_RAD)?;
        check_positive(prefix, "out_of_plane_period_s", self.out_of_plane_period_s)
    }
}

/// Sum of sinusoids `Σ aᵢ sin(kᵢ s + φᵢ)` with its first two derivatives.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Sines {
    terms: [(f64, f64, f64); WOBBLE_COMPONENTS],
}

impl Sines {
    /// Peak of the value (when `peak_of_derivative` is false) or of the first derivative is
    /// `amplitude`; wavenumbers are `TAU / (wavelength × spread)`, spread uniform in
    /// [1 − `spread`, 1 + `spread`].
    pub(super) fn random(
        rng: &mut impl Rng,
        amplitude: f64,
        wavelength: f64,
        spread: f64,
        peak_of_derivative: bool,
    ) -> Self {
        let mut terms = [(0.0, 0.0, 0.0); WOBBLE_COMPONENTS];
        for term in &mut terms {
            let scale = 1.0 + spread * (2.0 * rng.random::<f64>() - 1.0);
            let k = TAU / (wavelength * scale);
            let phase = TAU * rng.random::<f64>();
            let a = amplitude / WOBBLE_COMPONENTS as f64 / if peak_of_derivative { k } else { 1.0 };
            *term = (a, k, phase);
        }
        Self { terms }
    }

    pub(super) fn is_zero(&self) -> bool {
        self.terms.iter().all(|t| t.0 == 0.0)
    }

    pub(super) fn value(&self, s: f64) -> f64 {
        self.terms.iter().map(|&(a, k, p)| a * (k * s + p).sin()).sum()
    }

    /// Value, first and second derivative.
    pub(super) fn eval(&self, s: f64) -> [f64; 3] {
        let mut out = [0.0; 3];
        for &(a, k, p) in &self.terms {
            let (sin, cos) = (k * s + p).sin_cos();
            out[0] += a * sin;
            out[1] += a * k * cos;
            out[2] -= a * k * k * sin;
        }
        out
    }
}

/// Seeded sinusoidal height, pitch and roll wobbles in time.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct OutOfPlane {
    pub(super) dz: Sines,
    pub(super) pitch: Sines,
    pub(super) roll: Sines,
    pub(super) enabled: bool,
}

impl OutOfPlane {
    pub(super) fn new(wobble: &Wobble, seed: u64) -> Self {
        let mut rng = stream_rng(seed, "trajectory-out-of-plane", &[]);
        let period = wobble.out_of_plane_period_s;
        let dz = Sines::random(&mut rng, wobble.height_amplitude_m, period, 0.3, false);
        let pitch = Sines::random(&mut rng, wobble.pitch_amplitude_rad, period, 0.3, false);
        let roll = Sines::random(&mut rng, wobble.roll_amplitude_rad, period, 0.3, false);
        let enabled = !(dz.is_zero() && pitch.is_zero() && roll.is_zero());
        Self { dz, pitch, roll, enabled }
    }
}
