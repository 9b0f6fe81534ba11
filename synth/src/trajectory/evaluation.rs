//! Evaluation runs: a seeded smooth random curvature process with look-ahead wall avoidance.

use std::f64::consts::{PI, TAU};

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::hermite::Trajectory;
use super::speed::{SpeedLimits, plan_speeds};
use super::validate::{check_at_most, check_non_negative, check_positive, check_rectangle, field_path};
use super::wobble::{OutOfPlane, Sines, Wobble};
use super::{GeomKnot, MAX_SPEED_M_S, PAPER_EVAL_AREA_EDGES_M, PAPER_EVAL_RUNS_PER_AREA, paper_eval_areas};
use crate::error::{Result, SynthError};
use crate::rng::stream_rng;

/// Arc-length spacing of the knots on evaluation paths, metres.
pub(super) const EVAL_KNOT_SPACING_M: f64 = 0.005;
/// Distance over which an evaluation path's curvature may swing from zero to its maximum,
/// metres: this bounds dκ/ds, so that the yaw rate is continuous (clothoid-like transitions).
const EVAL_CURVATURE_RAMP_M: f64 = 0.1;
/// Extra look-ahead of the wall avoidance beyond the turn radius and the curvature ramps, metres.
const EVAL_LOOKAHEAD_EXTRA_M: f64 = 0.05;
/// Evaluation paths that leave their area are regenerated from the next sub-stream; this many
/// tries at most.
const EVAL_MAX_ATTEMPTS: u64 = 32;
/// How often the evaluation path is lengthened when its planned duration falls short.
const EVAL_MAX_EXTENSIONS: usize = 8;

/// An evaluation run: a smooth random path that stays inside an area rectangle.
///
/// The path follows a seeded smooth curvature process (a sum of sinusoids in arc length, peak
/// `wander_curvature_per_m`, wavelengths around `wander_length_m`). A look-ahead point
/// `min_turn_radius_m + 0.25 m` ahead is kept inside the area shrunk by `wall_margin_m`: when
/// it leaves, the robot turns at the tightest curvature until it is back, the way whose
/// tightest half circle keeps further from the walls. Curvature changes at a bounded rate
/// (clothoid-like). The robot starts from rest, cruises at `speed_m_s` (slower only where
/// `max_yaw_rate_rad_s` or `max_lateral_accel_m_s2`
/// demand it), and stops at the end. A path that still leaves the area is regenerated from the
/// next seeded sub-stream.
///
/// Validation errors name the bare field; use [`EvalSpec::validate_at`] to prefix them.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalSpec {
    /// Lower-left corner of the area in the world, metres. Default [0, 0].
    pub min_m: [f64; 2],
    /// Upper-right corner of the area in the world, metres. Default [2, 2] (the paper's 4 m²
    /// area). Each side must be at least `2 × (wall_margin_m + 2 × min_turn_radius_m)`.
    pub max_m: [f64; 2],
    /// Cruise speed, metres per second. Default 0.3 (the paper's evaluation speed).
    pub speed_m_s: f64,
    /// Duration of the run including the start and the stop, seconds. Default 60. Ignored
    /// when `length_m` is set. The actual duration is the first knot time at or past it
    /// (within a few tens of milliseconds).
    pub duration_s: f64,
    /// Path length, metres; when set it replaces `duration_s`. Default none. Rounded up to
    /// whole knot intervals (5 mm).
    pub length_m: Option<f64>,
    /// Acceleration and deceleration limit along the path, m/s². Default 0.5.
    pub accel_m_s2: f64,
    /// Yaw-rate limit, rad/s. Default 2.0.
    pub max_yaw_rate_rad_s: f64,
    /// Lateral (centripetal) acceleration limit, m/s². Default 0.5.
    pub max_lateral_accel_m_s2: f64,
    /// Tightest turn radius of the path, metres. Default 0.25.
    pub min_turn_radius_m: f64,
    /// Distance from the area's edges that the wall avoidance keeps its look-ahead point out
    /// of, metres. Default 0.15. The robot itself may enter this band but not leave the area.
    pub wall_margin_m: f64,
    /// Peak curvature of the random wander, 1/m. Default 1.0; must not exceed
    /// `1 / min_turn_radius_m`.
    pub wander_curvature_per_m: f64,
    /// Typical wavelength of the random wander, metres. Default 2.0.
    pub wander_length_m: f64,
    /// Start position, metres. Default none: a seeded uniform point inside the area shrunk by
    /// `wall_margin_m` plus the wall avoidance's look-ahead (`min_turn_radius_m + 0.25 m`).
    pub start_m: Option<[f64; 2]>,
    /// Start heading, radians. Default none: a seeded uniform heading.
    pub start_yaw_rad: Option<f64>,
    /// Heading and out-of-plane wobbles. Default [`Wobble::default`].
    pub wobble: Wobble,
}

impl Default for EvalSpec {
    fn default() -> Self {
        Self {
            min_m: [0.0, 0.0],
            max_m: [PAPER_EVAL_AREA_EDGES_M[0], PAPER_EVAL_AREA_EDGES_M[0]],
            speed_m_s: 0.3,
            duration_s: 60.0,
            length_m: None,
            accel_m_s2: 0.5,
            max_yaw_rate_rad_s: 2.0,
            max_lateral_accel_m_s2: 0.5,
            min_turn_radius_m: 0.25,
            wall_margin_m: 0.15,
            wander_curvature_per_m: 1.0,
            wander_length_m: 2.0,
            start_m: None,
            start_yaw_rad: None,
            wobble: Wobble::default(),
        }
    }
}

/// Longest accepted evaluation run, seconds (a guard against absurd tables).
const MAX_EVAL_DURATION_S: f64 = 1.0e5;

impl EvalSpec {
    /// Checks every range; errors name the bare field, e.g. `speed_m_s`.
    pub fn validate(&self) -> Result<()> {
        self.validate_at("")
    }

    /// Checks every range; errors name `prefix.field`, e.g. `runs.eval[3].speed_m_s`.
    pub fn validate_at(&self, prefix: &str) -> Result<()> {
        check_rectangle(prefix, self.min_m, self.max_m)?;
        check_positive(prefix, "speed_m_s", self.speed_m_s)?;
        check_at_most(prefix, "speed_m_s", self.speed_m_s, MAX_SPEED_M_S)?;
        match self.length_m {
            Some(length_m) => {
                check_positive(prefix, "length_m", length_m)?;
                check_at_most(prefix, "length_m", length_m, MAX_EVAL_DURATION_S * self.speed_m_s)?;
            }
            None => {
                check_positive(prefix, "duration_s", self.duration_s)?;
                check_at_most(prefix, "duration_s", self.duration_s, MAX_EVAL_DURATION_S)?;
            }
        }
        check_positive(prefix, "accel_m_s2", self.accel_m_s2)?;
        check_positive(prefix, "max_yaw_rate_rad_s", self.max_yaw_rate_rad_s)?;
        check_positive(prefix, "max_lateral_accel_m_s2", self.max_lateral_accel_m_s2)?;
        check_positive(prefix, "min_turn_radius_m", self.min_turn_radius_m)?;
        check_non_negative(prefix, "wall_margin_m", self.wall_margin_m)?;
        check_non_negative(prefix, "wander_curvature_per_m", self.wander_curvature_per_m)?;
        check_at_most(
            prefix,
            "wander_curvature_per_m",
            self.wander_curvature_per_m,
            1.0 / self.min_turn_radius_m,
        )?;
        check_positive(prefix, "wander_length_m", self.wander_length_m)?;
        let min_side_m = 2.0 * (self.wall_margin_m + 2.0 * self.min_turn_radius_m);
        for axis in 0..2 {
            let side_m = self.max_m[axis] - self.min_m[axis];
            if side_m < min_side_m {
                return Err(SynthError::invalid(
                    field_path(prefix, &format!("max_m[{axis}]")),
                    format!(
                        "the area side {side_m} m is smaller than 2 × (wall_margin_m + 2 × min_turn_radius_m) \
                         = {min_side_m} m"
                    ),
                ));
            }
        }
        if let Some(start) = self.start_m {
            for (axis, &value) in start.iter().enumerate() {
                let (lo, hi) = (self.min_m[axis], self.max_m[axis]);
                if !(value.is_finite() && value >= lo && value <= hi) {
                    return Err(SynthError::invalid(
                        field_path(prefix, &format!("start_m[{axis}]")),
                        format!("must lie in [{lo}, {hi}], got {value}"),
                    ));
                }
            }
        }
        if let Some(yaw) = self.start_yaw_rad
            && !yaw.is_finite()
        {
            return Err(SynthError::invalid(field_path(prefix, "start_yaw_rad"), "must be finite"));
        }
        self.wobble.validate_at(&field_path(prefix, "wobble"))
    }

    /// The paper's 12 evaluation runs: [`PAPER_EVAL_RUNS_PER_AREA`] runs in each of the three
    /// nested areas of [`paper_eval_areas`] (2×2, 6×6 and 12×12 m at the origin), area-major,
    /// each a copy of `self` with its area. Give each run its own seed (e.g. derived from the
    /// scenario seed and the run's index in this list).
    ///
    /// The paper's dataset section speaks of "12 evaluation runs in 4 groups" over three areas,
    /// its evaluation section of "four evaluation runs for each of the three areas"; this
    /// follows the latter.
    pub fn paper_runs(&self) -> Vec<EvalSpec> {
        paper_eval_areas()
            .iter()
            .flat_map(|&(min_m, max_m)| {
                std::iter::repeat_n(EvalSpec { min_m, max_m, ..*self }, PAPER_EVAL_RUNS_PER_AREA)
            })
            .collect()
    }

    fn lookahead_m(&self) -> f64 {
        self.min_turn_radius_m + 2.0 * EVAL_CURVATURE_RAMP_M + EVAL_LOOKAHEAD_EXTRA_M
    }
}

/// The evaluation path's random ingredients, drawn once per attempt.
struct EvalDraw {
    start: [f64; 2],
    yaw: f64,
    wander: Sines,
    heading_wobble: Sines,
}

fn eval_draw(spec: &EvalSpec, seed: u64, attempt: u64) -> EvalDraw {
    let mut rng = stream_rng(seed, "trajectory-evaluation", &[attempt]);
    // Start where the wall avoidance is not yet looking at a wall (the centre when the area
    // is too small for that).
    let inset = spec.wall_margin_m + spec.lookahead_m();
    let centre = [0.5 * (spec.min_m[0] + spec.max_m[0]), 0.5 * (spec.min_m[1] + spec.max_m[1])];
    let lo = [(spec.min_m[0] + inset).min(centre[0]), (spec.min_m[1] + inset).min(centre[1])];
    let hi = [(spec.max_m[0] - inset).max(centre[0]), (spec.max_m[1] - inset).max(centre[1])];
    let drawn_start =
        [lo[0] + (hi[0] - lo[0]) * rng.random::<f64>(), lo[1] + (hi[1] - lo[1]) * rng.random::<f64>()];
    let drawn_yaw = TAU * rng.random::<f64>() - PI;
    let wander = Sines::random(&mut rng, spec.wander_curvature_per_m, spec.wander_length_m, 0.5, false);
    let heading_wobble = Sines::random(
        &mut rng,
        spec.wobble.heading_amplitude_rad,
        spec.speed_m_s * spec.wobble.heading_period_s,
        0.5,
        false,
    );
    EvalDraw {
        start: spec.start_m.unwrap_or(drawn_start),
        yaw: spec.start_yaw_rad.unwrap_or(drawn_yaw),
        wander,
        heading_wobble,
    }
}

/// Integrates `intervals` knot intervals of the steered curvature process.
fn eval_geometry(spec: &EvalSpec, draw: &EvalDraw, intervals: usize) -> Vec<GeomKnot> {
    let ds = EVAL_KNOT_SPACING_M;
    let kappa_max = 1.0 / spec.min_turn_radius_m;
    let kappa_step = kappa_max / EVAL_CURVATURE_RAMP_M * ds;
    let lookahead = spec.lookahead_m();
    let safe_lo = [spec.min_m[0] + spec.wall_margin_m, spec.min_m[1] + spec.wall_margin_m];
    let safe_hi = [spec.max_m[0] - spec.wall_margin_m, spec.max_m[1] - spec.wall_margin_m];
    let centre = [0.5 * (spec.min_m[0] + spec.max_m[0]), 0.5 * (spec.min_m[1] + spec.max_m[1])];

    let mut knots = Vec::with_capacity(intervals + 1);
    let [mut x, mut y] = draw.start;
    let mut base_yaw = draw.yaw;
    let mut kappa = 0.0; // steered curvature, without the heading wobble
    let mut avoid_sign = 0.0; // turn direction while avoiding a wall, 0 when not avoiding
    // The wobble starts at zero, so that the start heading is exact.
    let wobble_at_start = draw.heading_wobble.value(0.0);
    let heading_at = |s: f64, base: f64| base + draw.heading_wobble.value(s) - wobble_at_start;
    let total_kappa = |s: f64, k: f64| k + draw.heading_wobble.eval(s)[1];
    knots.push(GeomKnot {
        s: 0.0,
        x,
        y,
        dx_ds: heading_at(0.0, base_yaw).cos(),
        dy_ds: heading_at(0.0, base_yaw).sin(),
        yaw: heading_at(0.0, base_yaw),
        dyaw_ds: total_kappa(0.0, kappa),
    });
    for i in 0..intervals {
        let s = i as f64 * ds;
        let yaw = heading_at(s, base_yaw);
        let ahead = [x + lookahead * yaw.cos(), y + lookahead * yaw.sin()];
        let outside = (0..2).any(|a| ahead[a] < safe_lo[a] || ahead[a] > safe_hi[a]);
        let target = if outside {
            if avoid_sign == 0.0 {
                // Turn the way whose tightest arc keeps further from the walls; on a tie,
                // towards the centre.
                let left = arc_clearance([x, y], yaw, 1.0, spec.min_turn_radius_m, spec.min_m, spec.max_m);
                let right = arc_clearance([x, y], yaw, -1.0, spec.min_turn_radius_m, spec.min_m, spec.max_m);
                let cross = yaw.cos() * (centre[1] - y) - yaw.sin() * (centre[0] - x);
                avoid_sign = if (left - right).abs() > ARC_CLEARANCE_TIE_M {
                    if left > right { 1.0 } else { -1.0 }
                } else if cross >= 0.0 {
                    1.0
                } else {
                    -1.0
                };
            }
            avoid_sign * kappa_max
        } else {
            avoid_sign = 0.0;
            draw.wander.value(s).clamp(-kappa_max, kappa_max)
        };
        let next_kappa = kappa + (target - kappa).clamp(-kappa_step, kappa_step);
        let next_base_yaw = base_yaw + 0.5 * (kappa + next_kappa) * ds;
        let s1 = s + ds;
        let yaw1 = heading_at(s1, next_base_yaw);
        // Chord direction: the mean heading over the step (second-order accurate).
        let mid = 0.5 * (yaw + yaw1);
        x += ds * mid.cos();
        y += ds * mid.sin();
        kappa = next_kappa;
        base_yaw = next_base_yaw;
        knots.push(GeomKnot {
            s: s1,
            x,
            y,
            dx_ds: yaw1.cos(),
            dy_ds: yaw1.sin(),
            yaw: yaw1,
            dyaw_ds: total_kappa(s1, kappa),
        });
    }
    knots
}

/// Steps of the half circle that [`arc_clearance`] checks.
const ARC_CLEARANCE_STEPS: usize = 32;
/// Clearances closer than this count as a tie, metres.
const ARC_CLEARANCE_TIE_M: f64 = 1e-3;

/// Smallest distance to the area's edges (negative outside) along a half circle of `radius`
/// turning left (`sign` = 1) or right (−1) from `start` with heading `yaw`.
fn arc_clearance(start: [f64; 2], yaw: f64, sign: f64, radius: f64, min_m: [f64; 2], max_m: [f64; 2]) -> f64 {
    let clearance =
        |p: [f64; 2]| (p[0] - min_m[0]).min(max_m[0] - p[0]).min(p[1] - min_m[1]).min(max_m[1] - p[1]);
    let step = PI * radius / ARC_CLEARANCE_STEPS as f64;
    let [mut x, mut y] = start;
    let mut worst = clearance(start);
    for j in 0..ARC_CLEARANCE_STEPS {
        let heading = yaw + sign * (j as f64 + 0.5) * step / radius;
        x += step * heading.cos();
        y += step * heading.sin();
        worst = worst.min(clearance([x, y]));
    }
    worst
}

fn inside(knots: &[GeomKnot], min_m: [f64; 2], max_m: [f64; 2]) -> bool {
    knots.iter().all(|k| k.x >= min_m[0] && k.x <= max_m[0] && k.y >= min_m[1] && k.y <= max_m[1])
}

impl Trajectory {
    /// A smooth random evaluation run inside the spec's area (see [`EvalSpec`]).
    ///
    /// Deterministic per `(spec, seed)`. Fails with [`SynthError::InvalidParameter`] on a bad
    /// spec, or when no try of [`EvalSpec`]'s wall avoidance stays inside the area.
    pub fn evaluation(spec: &EvalSpec, seed: u64) -> Result<Self> {
        spec.validate()?;
        let limits = SpeedLimits {
            cruise_m_s: spec.speed_m_s,
            accel_m_s2: spec.accel_m_s2,
            max_yaw_rate_rad_s: spec.max_yaw_rate_rad_s,
            max_lateral_accel_m_s2: spec.max_lateral_accel_m_s2,
        };
        let out_of_plane = OutOfPlane::new(&spec.wobble, seed);
        let ds = EVAL_KNOT_SPACING_M;
        for attempt in 0..EVAL_MAX_ATTEMPTS {
            let draw = eval_draw(spec, seed, attempt);
            let geom = match spec.length_m {
                Some(length_m) => {
                    // Rounded up to whole knot intervals.
                    let intervals = (length_m / ds).ceil().max(1.0) as usize;
                    eval_geometry(spec, &draw, intervals)
                }
                None => {
                    let cruise_length = spec.speed_m_s * spec.duration_s;
                    let ramp_length = spec.speed_m_s * spec.speed_m_s / spec.accel_m_s2;
                    let mut intervals = ((cruise_length + ramp_length) / ds).ceil() as usize + 2;
                    let mut found = None;
                    for _ in 0..EVAL_MAX_EXTENSIONS {
                        let geom = eval_geometry(spec, &draw, intervals);
                        let (_, times) = plan_speeds(&geom, &limits);
                        if times.last().is_some_and(|&t| t >= spec.duration_s) {
                            found = Some(shortest_prefix(geom, &limits, spec.duration_s));
                            break;
                        }
                        intervals *= 2;
                    }
                    match found {
                        Some(geom) => geom,
                        None => {
                            return Err(SynthError::invalid(
                                "duration_s",
                                "the path's speed limits never reach this duration",
                            ));
                        }
                    }
                }
            };
            if inside(&geom, spec.min_m, spec.max_m) {
                return Self::from_geometry(&geom, &limits, out_of_plane);
            }
        }
        Err(SynthError::invalid(
            "max_m",
            format!(
                "no evaluation path stayed inside the area in {EVAL_MAX_ATTEMPTS} tries; \
                 make the area larger or min_turn_radius_m / wall_margin_m smaller"
            ),
        ))
    }
}

/// The shortest prefix of `geom` whose planned time (stopping at its end) reaches `duration_s`.
fn shortest_prefix(mut geom: Vec<GeomKnot>, limits: &SpeedLimits, duration_s: f64) -> Vec<GeomKnot> {
    let reaches = |n: usize, geom: &[GeomKnot]| {
        plan_speeds(&geom[..n], limits).1.last().is_some_and(|&t| t >= duration_s)
    };
    let (mut lo, mut hi) = (2usize, geom.len());
    if reaches(lo, &geom) {
        hi = lo;
    }
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        if reaches(mid, &geom) { hi = mid } else { lo = mid + 1 }
    }
    geom.truncate(hi);
    geom
}
