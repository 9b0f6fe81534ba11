//! Mapping (boustrophedon) and evaluation (smooth random) trajectories.
//!
//! A [`Trajectory`] is a time-parameterised planar robot path with continuous position,
//! heading, velocity and yaw rate. It is built once from a spec and a seed, as a table of knots
//! `(t, position, velocity, heading, yaw rate)`; between knots, position and heading are cubic
//! Hermite interpolants in time. That interpolant *is* the trajectory: [`Motion::pose_at`] is
//! exact by definition (the camera asks it once per image row and exposure sample, so the exact
//! camera pose is known for every row's mid-exposure), and it costs one bucketed binary search
//! plus a cubic, independent of the run's length.
//!
//! How a trajectory is made, for both kinds:
//! 1. a geometric path is sampled in arc length (knots every few millimetres, finer in turns),
//!    with its tangent and curvature;
//! 2. a speed profile is planned on it: the cruise speed, capped where the path curves by a
//!    yaw-rate limit and a lateral-acceleration limit, then made trapezoidal by a forward and a
//!    backward pass with the acceleration limit, from rest at the start to rest at the end;
//! 3. time is integrated along the path (exactly, for constant acceleration between knots).
//!
//! * **Mapping runs** ([`MappingSpec`], [`Trajectory::mapping`]): a boustrophedon zigzag over a
//!   rectangle with lanes along world x, which is the robot's forward axis and the camera's
//!   image columns. U-turns at the lane ends are semicircles of radius `lane spacing / 2` with
//!   short curvature ramps, so that the yaw rate is continuous.
//! * **Evaluation runs** ([`EvalSpec`], [`Trajectory::evaluation`]): a seeded smooth random
//!   curvature process with look-ahead wall avoidance that keeps the robot inside an area.
//!   [`EvalSpec::paper_runs`] reproduces the paper's 12 evaluation runs over 4, 36 and 144 m².
//!
//! Both kinds take the same optional [`Wobble`]: a small seeded heading wobble (on by default)
//! and height, pitch and roll wobbles (off by default).
//!
//! Outside `[0, duration_s]` the robot stands still at its first or last pose.

use std::f64::consts::{PI, TAU};

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::error::{Result, SynthError};
use crate::pose::{Motion, RobotPose};
use crate::rng::stream_rng;

/// Floor footprint of the paper's images along the image columns (the robot's forward axis), metres.
pub const PAPER_FOOTPRINT_ALONG_M: f64 = 0.0495;
/// Floor footprint of the paper's images along the image rows (across the robot), metres.
pub const PAPER_FOOTPRINT_ACROSS_M: f64 = 0.0280;
/// Image width of the paper's corrected frames (along the robot's forward axis), pixels.
pub const PAPER_IMAGE_WIDTH_PX: u32 = 632;
/// Image height of the paper's corrected frames (across the robot), pixels.
pub const PAPER_IMAGE_HEIGHT_PX: u32 = 480;
/// Border the paper's detector leaves free on every image side, pixels.
pub const PAPER_DETECTOR_BORDER_PX: u32 = 64;
/// The detector border across the robot in floor metres: 64 px × 2.80 cm / 480 px ≈ 3.73 mm.
pub const PAPER_BORDER_ACROSS_M: f64 =
    PAPER_DETECTOR_BORDER_PX as f64 * PAPER_FOOTPRINT_ACROSS_M / PAPER_IMAGE_HEIGHT_PX as f64;
/// The detector border along the robot in floor metres: 64 px × 4.95 cm / 632 px ≈ 5.01 mm.
pub const PAPER_BORDER_ALONG_M: f64 =
    PAPER_DETECTOR_BORDER_PX as f64 * PAPER_FOOTPRINT_ALONG_M / PAPER_IMAGE_WIDTH_PX as f64;

/// Fraction of the usable (border-free) image width across the robot that
/// [`default_lane_spacing_m`] keeps as overlap between neighbouring lanes. It absorbs the
/// lateral heading wobble and the footprint's rotation by the heading wobble.
pub const LANE_MARGIN_FRACTION: f64 = 0.125;

/// Arc-length spacing of the knots on mapping lanes, metres.
const LANE_KNOT_SPACING_M: f64 = 0.005;
/// Knot intervals per mapping U-turn (≈ 0.5 mm apart with the default spacing).
const TURN_KNOT_INTERVALS: usize = 64;
/// Simpson sub-steps per knot interval when integrating the unit U-turn.
const TURN_SUBSTEPS: usize = 16;
/// Fraction of a U-turn's length over which its curvature ramps up (and, at the end, down).
const TURN_RAMP_FRACTION: f64 = 0.1;
/// Length over which the lateral heading wobble of a mapping lane fades in and out, metres
/// (shorter lanes use a third of their length).
const LANE_WOBBLE_TAPER_M: f64 = 0.2;
/// Sinusoids summed in every wobble channel.
const WOBBLE_COMPONENTS: usize = 3;
/// Arc-length spacing of the knots on evaluation paths, metres.
const EVAL_KNOT_SPACING_M: f64 = 0.005;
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
/// Speeds below this are treated as standing still when integrating time, metres per second.
const MIN_SPEED_M_S: f64 = 1e-9;

/// The paper's mapping cell edge, metres (36 cells of 2×2 m cover 12×12 m).
pub const PAPER_MAPPING_CELL_M: f64 = 2.0;
/// Edge of the paper's full mapped area, metres (144 m²).
pub const PAPER_AREA_EDGE_M: f64 = 12.0;
/// Edges of the paper's three nested evaluation areas, metres (4, 36 and 144 m²).
pub const PAPER_EVAL_AREA_EDGES_M: [f64; 3] = [2.0, 6.0, 12.0];
/// Evaluation runs per area in the paper.
pub const PAPER_EVAL_RUNS_PER_AREA: usize = 4;

/// Lane spacing that puts every floor point inside the detector's border-free region in at
/// least one lane, with [`LANE_MARGIN_FRACTION`] of overlap to spare.
///
/// `footprint_across_m` is the image footprint across the robot (along image rows) and
/// `border_across_m` the detector border on each side in floor metres. The usable width is
/// `footprint − 2·border`, and the spacing is `(1 − LANE_MARGIN_FRACTION)` of it.
///
/// With the paper's camera (2.80 cm across the 480 rows, 64 px ≈ 3.73 mm border on each side:
/// [`PAPER_FOOTPRINT_ACROSS_M`], [`PAPER_BORDER_ACROSS_M`]) this gives ≈ 18.0 mm (20.5 mm usable,
/// 1.3 mm spare per side). Along the track the usable length is 4.95 cm − 2 × 5.0 mm ≈ 39.5 mm,
/// so at 60 Hz and 0.2 m/s (3.3 mm per frame) every point is seen in at least 4 frames (about
/// 11) of one lane pass.
///
/// The result is not clamped: a border wider than half the footprint gives a non-positive
/// spacing, which [`MappingSpec::validate`] refuses.
pub fn default_lane_spacing_m(footprint_across_m: f64, border_across_m: f64) -> f64 {
    (footprint_across_m - 2.0 * border_across_m) * (1.0 - LANE_MARGIN_FRACTION)
}

/// The paper's nested evaluation areas as `(min_m, max_m)` rectangles starting at the world
/// origin: 2×2 m (4 m²), 6×6 m (36 m²) and 12×12 m (144 m²). They lie inside the 12×12 m area
/// that [`MappingSpec::paper_cells`] maps.
pub fn paper_eval_areas() -> [([f64; 2], [f64; 2]); 3] {
    PAPER_EVAL_AREA_EDGES_M.map(|edge| ([0.0, 0.0], [edge, edge]))
}

// ---------------------------------------------------------------------------------------------
// Validation helpers: errors name `prefix.field` (or the bare field when the prefix is empty).

fn field_path(prefix: &str, name: &str) -> String {
    if prefix.is_empty() { name.to_owned() } else { format!("{prefix}.{name}") }
}

fn check_positive(prefix: &str, name: &str, value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(SynthError::invalid(field_path(prefix, name), format!("must be finite and > 0, got {value}")))
    }
}

fn check_non_negative(prefix: &str, name: &str, value: f64) -> Result<()> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(SynthError::invalid(field_path(prefix, name), format!("must be finite and >= 0, got {value}")))
    }
}

fn check_at_most(prefix: &str, name: &str, value: f64, max: f64) -> Result<()> {
    if value <= max {
        Ok(())
    } else {
        Err(SynthError::invalid(field_path(prefix, name), format!("must be <= {max}, got {value}")))
    }
}

fn check_rectangle(prefix: &str, min_m: [f64; 2], max_m: [f64; 2]) -> Result<()> {
    for axis in 0..2 {
        for (name, v) in [("min_m", min_m[axis]), ("max_m", max_m[axis])] {
            if v.abs() > crate::MAX_FLOOR_COORD_M {
                return Err(SynthError::invalid(
                    field_path(prefix, &format!("{name}[{axis}]")),
                    format!("{v} m lies beyond the floor's ±{:.0e} m", crate::MAX_FLOOR_COORD_M),
                ));
            }
        }
        if !min_m[axis].is_finite() {
            return Err(SynthError::invalid(
                field_path(prefix, &format!("min_m[{axis}]")),
                format!("must be finite, got {}", min_m[axis]),
            ));
        }
        if !(max_m[axis].is_finite() && max_m[axis] > min_m[axis]) {
            return Err(SynthError::invalid(
                field_path(prefix, &format!("max_m[{axis}]")),
                format!("must be finite and > min_m[{axis}] = {}, got {}", min_m[axis], max_m[axis]),
            ));
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Specs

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

/// A mapping run: a boustrophedon zigzag over a rectangle.
///
/// Lanes run along world x (the robot's forward axis, which is the camera's image columns),
/// starting at `min_m` heading +x, and step by at most `lane_spacing_m` in +y; the spacing is
/// shrunk slightly so that the first lane lies on `min_m[1]` and the last on `max_m[1]` (see
/// [`MappingSpec::lane_ys_m`]). The U-turns lie outside the rectangle in x, by at most
/// [`MappingSpec::turn_overshoot_m`] (≈ 0.59 × the spacing).
///
/// Validation errors name the bare field (`speed_m_s`, `wobble.heading_period_s`); use
/// [`MappingSpec::validate_at`] to prefix them (`runs.mapping[0].speed_m_s`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MappingSpec {
    /// Lower-left corner of the mapped rectangle in the world, metres. Default [0, 0].
    pub min_m: [f64; 2],
    /// Upper-right corner of the mapped rectangle in the world, metres. Default [2, 2] (the
    /// paper's 2×2 m cell).
    pub max_m: [f64; 2],
    /// Cruise speed on the lanes, metres per second. Default 0.2 (the paper's mapping speed).
    pub speed_m_s: f64,
    /// Largest distance between neighbouring lanes, metres. Default ≈ 0.018:
    /// [`default_lane_spacing_m`] with the paper's camera. Scenarios with another camera should
    /// compute it from their footprint.
    pub lane_spacing_m: f64,
    /// Acceleration and deceleration limit along the path, m/s². Default 0.5.
    pub accel_m_s2: f64,
    /// Yaw-rate limit that slows the robot in the U-turns, rad/s. Default 2.0 (the turns are
    /// then driven at ≈ 18 mm/s with the default spacing).
    pub max_yaw_rate_rad_s: f64,
    /// Lateral (centripetal) acceleration limit in the turns, m/s². Default 0.5.
    pub max_lateral_accel_m_s2: f64,
    /// Heading and out-of-plane wobbles. Default [`Wobble::default`].
    pub wobble: Wobble,
}

impl Default for MappingSpec {
    fn default() -> Self {
        Self {
            min_m: [0.0, 0.0],
            max_m: [PAPER_MAPPING_CELL_M, PAPER_MAPPING_CELL_M],
            speed_m_s: 0.2,
            lane_spacing_m: default_lane_spacing_m(PAPER_FOOTPRINT_ACROSS_M, PAPER_BORDER_ACROSS_M),
            accel_m_s2: 0.5,
            max_yaw_rate_rad_s: 2.0,
            max_lateral_accel_m_s2: 0.5,
            wobble: Wobble::default(),
        }
    }
}

/// Largest accepted number of mapping lanes (a guard against absurd spacings).
const MAX_MAPPING_LANES: f64 = 1.0e6;

/// Most path knots one mapping run may have (lanes × lane length / [`LANE_KNOT_SPACING_M`]),
/// about 3 GB of path: a larger area is mapped in cells (`cell_m`), which are runs of their
/// own. A 100 × 100 m hall in one run, at the paper's 18 mm lanes, has 1.1·10⁸.
pub const MAX_MAPPING_KNOTS: f64 = 5.0e7;

/// Fastest speed a run may ask for, m/s (the paper drives at 0.2 and 0.3): bounds the time
/// steps a path is sampled with.
pub const MAX_SPEED_M_S: f64 = 50.0;

impl MappingSpec {
    /// Checks every range and the size of the run ([`MappingSpec::check_size_at`]); errors
    /// name the bare field, e.g. `speed_m_s`.
    pub fn validate(&self) -> Result<()> {
        self.validate_at("")?;
        self.check_size_at("")
    }

    /// Refuses a zigzag too large for one run (more than [`MAX_MAPPING_KNOTS`] path knots)
    /// before anything is allocated; the error names `prefix.max_m` and the way out, cells.
    pub fn check_size_at(&self, prefix: &str) -> Result<()> {
        let lanes = ((self.max_m[1] - self.min_m[1]) / self.lane_spacing_m).ceil() + 1.0;
        let knots = lanes * ((self.max_m[0] - self.min_m[0]) / LANE_KNOT_SPACING_M).ceil().max(1.0);
        if knots > MAX_MAPPING_KNOTS {
            return Err(SynthError::invalid(
                field_path(prefix, "max_m"),
                format!(
                    "a {:.0} × {:.0} m zigzag is {knots:.2e} path knots in one run, more than {MAX_MAPPING_KNOTS:.0e}: \
                     map a large area in cells (`cell_m`), each a run of its own",
                    self.max_m[0] - self.min_m[0],
                    self.max_m[1] - self.min_m[1]
                ),
            ));
        }
        Ok(())
    }

    /// Checks every range; errors name `prefix.field`, e.g. `runs.mapping[0].speed_m_s`.
    pub fn validate_at(&self, prefix: &str) -> Result<()> {
        check_rectangle(prefix, self.min_m, self.max_m)?;
        check_positive(prefix, "speed_m_s", self.speed_m_s)?;
        check_at_most(prefix, "speed_m_s", self.speed_m_s, MAX_SPEED_M_S)?;
        check_positive(prefix, "lane_spacing_m", self.lane_spacing_m)?;
        let lanes = (self.max_m[1] - self.min_m[1]) / self.lane_spacing_m;
        if lanes > MAX_MAPPING_LANES {
            return Err(SynthError::invalid(
                field_path(prefix, "lane_spacing_m"),
                format!("gives {lanes:.0} lanes, more than {MAX_MAPPING_LANES}"),
            ));
        }

        check_positive(prefix, "accel_m_s2", self.accel_m_s2)?;
        check_positive(prefix, "max_yaw_rate_rad_s", self.max_yaw_rate_rad_s)?;
        check_positive(prefix, "max_lateral_accel_m_s2", self.max_lateral_accel_m_s2)?;
        self.wobble.validate_at(&field_path(prefix, "wobble"))
    }

    /// The lane spacing actually used: `lane_spacing_m` shrunk so that a whole number of lane
    /// intervals spans the rectangle's height exactly.
    pub fn effective_lane_spacing_m(&self) -> f64 {
        let height_m = self.max_m[1] - self.min_m[1];
        height_m / self.lane_intervals() as f64
    }

    fn lane_intervals(&self) -> usize {
        let height_m = self.max_m[1] - self.min_m[1];
        // A hair of tolerance, so that an exact multiple does not get one lane too many.
        ((height_m / self.lane_spacing_m) * (1.0 - 1e-12)).ceil().max(1.0) as usize
    }

    /// World y of every lane, in driving order (lane 0 drives +x, lane 1 −x, …).
    pub fn lane_ys_m(&self) -> Vec<f64> {
        let n = self.lane_intervals();
        let spacing = self.effective_lane_spacing_m();
        (0..=n).map(|k| if k == n { self.max_m[1] } else { self.min_m[1] + k as f64 * spacing }).collect()
    }

    /// How far the U-turns reach beyond the rectangle in x, metres: ≈ 0.586 × the effective
    /// spacing, i.e. 1.17 × the turn radius (a plain semicircle would reach 1.0 × the radius;
    /// the curvature ramps make the turn slightly longer).
    pub fn turn_overshoot_m(&self) -> f64 {
        UnitTurn::new().forward_extent * self.effective_lane_spacing_m()
    }

    /// Tiles `[min_m, max_m]` into cells of `cell_m` × `cell_m` (the last row and column are
    /// clipped when the size is not a multiple), each a copy of `self` with its own rectangle.
    /// Cells are ordered row by row: x fastest, then y.
    pub fn cells(&self, min_m: [f64; 2], max_m: [f64; 2], cell_m: f64) -> Result<Vec<MappingSpec>> {
        check_rectangle("", min_m, max_m)?;
        check_positive("", "cell_m", cell_m)?;
        let count = |axis: usize| ((max_m[axis] - min_m[axis]) / cell_m * (1.0 - 1e-12)).ceil().max(1.0);
        let (nx, ny) = (count(0), count(1));
        if nx * ny > MAX_MAPPING_LANES {
            return Err(SynthError::invalid("cell_m", format!("gives {} cells, too many", nx * ny)));
        }
        let (nx, ny) = (nx as usize, ny as usize);
        let mut cells = Vec::with_capacity(nx * ny);
        for iy in 0..ny {
            for ix in 0..nx {
                let lo = [min_m[0] + ix as f64 * cell_m, min_m[1] + iy as f64 * cell_m];
                let hi = [(lo[0] + cell_m).min(max_m[0]), (lo[1] + cell_m).min(max_m[1])];
                cells.push(MappingSpec { min_m: lo, max_m: hi, ..*self });
            }
        }
        Ok(cells)
    }

    /// The paper's 36 mapping cells of 2×2 m over the 12×12 m area at the origin.
    pub fn paper_cells(&self) -> Vec<MappingSpec> {
        // The arguments are constants that `cells` accepts.
        self.cells([0.0, 0.0], [PAPER_AREA_EDGE_M, PAPER_AREA_EDGE_M], PAPER_MAPPING_CELL_M)
            .unwrap_or_default()
    }
}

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

// ---------------------------------------------------------------------------------------------
// Geometry

/// A sample of a geometric path: position, derivative by the path parameter `s` (unit or very
/// nearly so), unwrapped heading and its derivative by `s`.
#[derive(Clone, Copy, Debug)]
struct GeomKnot {
    s: f64,
    x: f64,
    y: f64,
    dx_ds: f64,
    dy_ds: f64,
    yaw: f64,
    dyaw_ds: f64,
}

impl GeomKnot {
    /// True curvature magnitude, 1/m.
    fn curvature(&self) -> f64 {
        self.dyaw_ds.abs() / self.dx_ds.hypot(self.dy_ds)
    }
}

/// The unit U-turn: length 1, starting at the origin heading +x, turning left by π with a
/// plateau of curvature between raised-cosine ramps; it ends heading −x at (≈0, `lateral`).
struct UnitTurn {
    /// Knots at u = j / TURN_KNOT_INTERVALS: (x, y, heading, curvature).
    knots: Vec<[f64; 4]>,
    /// Lateral displacement per unit length.
    lateral: f64,
    /// Largest x reached, per unit of lateral displacement.
    forward_extent: f64,
}

impl UnitTurn {
    fn plateau_curvature() -> f64 {
        PI / (1.0 - TURN_RAMP_FRACTION)
    }

    fn curvature(u: f64) -> f64 {
        let f = TURN_RAMP_FRACTION;
        let kp = Self::plateau_curvature();
        let w = u.min(1.0 - u);
        if w < f { 0.5 * kp * (1.0 - (PI * w / f).cos()) } else { kp }
    }

    fn heading(u: f64) -> f64 {
        let f = TURN_RAMP_FRACTION;
        let kp = Self::plateau_curvature();
        let ramp = |w: f64| 0.5 * kp * (w - f / PI * (PI * w / f).sin());
        if u < f {
            ramp(u)
        } else if u > 1.0 - f {
            PI - ramp(1.0 - u)
        } else {
            ramp(f) + kp * (u - f)
        }
    }

    fn new() -> Self {
        let n = TURN_KNOT_INTERVALS;
        let h = 1.0 / (n * TURN_SUBSTEPS) as f64;
        let mut knots = Vec::with_capacity(n + 1);
        let (mut x, mut y) = (0.0, 0.0);
        let mut x_max: f64 = 0.0;
        knots.push([0.0, 0.0, 0.0, 0.0]);
        for j in 0..n {
            for k in 0..TURN_SUBSTEPS {
                // Composite Simpson on each sub-step.
                let u0 = (j * TURN_SUBSTEPS + k) as f64 * h;
                let (a, m, b) = (Self::heading(u0), Self::heading(u0 + 0.5 * h), Self::heading(u0 + h));
                x += h / 6.0 * (a.cos() + 4.0 * m.cos() + b.cos());
                y += h / 6.0 * (a.sin() + 4.0 * m.sin() + b.sin());
                x_max = x_max.max(x);
            }
            let u = (j + 1) as f64 / n as f64;
            knots.push([x, y, Self::heading(u), Self::curvature(u)]);
        }
        Self { knots, lateral: y, forward_extent: x_max / y }
    }
}

/// Sum of sinusoids `Σ aᵢ sin(kᵢ s + φᵢ)` with its first two derivatives.
#[derive(Clone, Copy, Debug, Default)]
struct Sines {
    terms: [(f64, f64, f64); WOBBLE_COMPONENTS],
}

impl Sines {
    /// Peak of the value (when `peak_of_derivative` is false) or of the first derivative is
    /// `amplitude`; wavenumbers are `TAU / (wavelength × spread)`, spread uniform in
    /// [1 − `spread`, 1 + `spread`].
    fn random(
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

    fn is_zero(&self) -> bool {
        self.terms.iter().all(|t| t.0 == 0.0)
    }

    fn value(&self, s: f64) -> f64 {
        self.terms.iter().map(|&(a, k, p)| a * (k * s + p).sin()).sum()
    }

    /// Value, first and second derivative.
    fn eval(&self, s: f64) -> [f64; 3] {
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

/// Quintic smoothstep on [0, 1] with its first two derivatives (C² at both ends).
fn smoothstep5(u: f64) -> [f64; 3] {
    if u <= 0.0 {
        [0.0; 3]
    } else if u >= 1.0 {
        [1.0, 0.0, 0.0]
    } else {
        let u2 = u * u;
        [
            u2 * u * (10.0 - 15.0 * u + 6.0 * u2),
            30.0 * u2 * (1.0 - u) * (1.0 - u),
            60.0 * u * (1.0 - u) * (1.0 - 2.0 * u),
        ]
    }
}

fn mapping_geometry(spec: &MappingSpec, seed: u64) -> Vec<GeomKnot> {
    let lanes = spec.lane_ys_m();
    let spacing = spec.effective_lane_spacing_m();
    let turn = UnitTurn::new();
    let turn_length = spacing / turn.lateral;
    let width = spec.max_m[0] - spec.min_m[0];
    let intervals = (width / LANE_KNOT_SPACING_M).ceil().max(1.0) as usize;
    let taper = LANE_WOBBLE_TAPER_M.min(width / 3.0);
    let wavelength = spec.speed_m_s * spec.wobble.heading_period_s;

    let mut knots = Vec::with_capacity(lanes.len() * (intervals + TURN_KNOT_INTERVALS));
    let mut s0 = 0.0;
    for (k, &lane_y) in lanes.iter().enumerate() {
        let dir = if k.is_multiple_of(2) { 1.0 } else { -1.0 };
        let x0 = if dir > 0.0 { spec.min_m[0] } else { spec.max_m[0] };
        let yaw0 = if dir > 0.0 { 0.0 } else { PI };
        let mut rng = stream_rng(seed, "trajectory-mapping-wobble", &[k as u64]);
        let weave = Sines::random(&mut rng, spec.wobble.heading_amplitude_rad, wavelength, 0.5, true);
        let first = if k == 0 { 0 } else { 1 };
        for i in first..=intervals {
            let sigma = if i == intervals { width } else { width * i as f64 / intervals as f64 };
            let [e, e1, e2] = if weave.is_zero() {
                [0.0; 3]
            } else {
                let [f, f1, f2] = weave.eval(sigma);
                let (wa, wb) = (smoothstep5(sigma / taper), smoothstep5((width - sigma) / taper));
                // Window w = wa · wb, fading in and out; derivatives by σ.
                let w = wa[0] * wb[0];
                let w1 = wa[1] / taper * wb[0] - wa[0] * wb[1] / taper;
                let w2 = wa[2] / (taper * taper) * wb[0] - 2.0 * wa[1] * wb[1] / (taper * taper)
                    + wa[0] * wb[2] / (taper * taper);
                [w * f, w1 * f + w * f1, w2 * f + 2.0 * w1 * f1 + w * f2]
            };
            knots.push(GeomKnot {
                s: s0 + sigma,
                x: x0 + dir * sigma,
                y: lane_y + e,
                dx_ds: dir,
                dy_ds: e1,
                yaw: yaw0 + dir * e1.atan(),
                dyaw_ds: dir * e2 / (1.0 + e1 * e1),
            });
        }
        s0 += width;
        if k + 1 < lanes.len() {
            let x1 = x0 + dir * width;
            for (j, &[ux, uy, theta, kappa]) in
                turn.knots.iter().enumerate().take(TURN_KNOT_INTERVALS).skip(1)
            {
                let yaw = if dir > 0.0 { theta } else { PI - theta };
                knots.push(GeomKnot {
                    s: s0 + turn_length * j as f64 / TURN_KNOT_INTERVALS as f64,
                    x: x1 + dir * turn_length * ux,
                    y: lane_y + turn_length * uy,
                    dx_ds: yaw.cos(),
                    dy_ds: yaw.sin(),
                    yaw,
                    dyaw_ds: dir * kappa / turn_length,
                });
            }
            s0 += turn_length;
        }
    }
    knots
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

// ---------------------------------------------------------------------------------------------
// Speed profile and the trajectory table

/// Limits of the speed profile.
#[derive(Clone, Copy, Debug)]
struct SpeedLimits {
    cruise_m_s: f64,
    accel_m_s2: f64,
    max_yaw_rate_rad_s: f64,
    max_lateral_accel_m_s2: f64,
}

/// Plans speeds (forward/backward passes, from rest to rest) and knot times.
fn plan_speeds(geom: &[GeomKnot], limits: &SpeedLimits) -> (Vec<f64>, Vec<f64>) {
    let n = geom.len();
    // Each knot's cap uses the largest curvature of its two intervals, so that the yaw rate
    // stays within its limit between knots too.
    let curvature: Vec<f64> = geom.iter().map(GeomKnot::curvature).collect();
    let mut v: Vec<f64> = (0..n)
        .map(|i| {
            let kappa = curvature[i.saturating_sub(1)..(i + 2).min(n)].iter().copied().fold(0.0, f64::max);
            let mut cap = limits.cruise_m_s;
            if kappa > 0.0 {
                cap = cap
                    .min(limits.max_yaw_rate_rad_s / kappa)
                    .min((limits.max_lateral_accel_m_s2 / kappa).sqrt());
            }
            cap
        })
        .collect();
    if let Some(first) = v.first_mut() {
        *first = 0.0;
    }
    if let Some(last) = v.last_mut() {
        *last = 0.0;
    }
    for i in 1..n {
        let ds = geom[i].s - geom[i - 1].s;
        v[i] = v[i].min((v[i - 1] * v[i - 1] + 2.0 * limits.accel_m_s2 * ds).sqrt());
    }
    for i in (0..n.saturating_sub(1)).rev() {
        let ds = geom[i + 1].s - geom[i].s;
        v[i] = v[i].min((v[i + 1] * v[i + 1] + 2.0 * limits.accel_m_s2 * ds).sqrt());
    }
    let mut t = Vec::with_capacity(n);
    let mut now = 0.0;
    t.push(now);
    for i in 1..n {
        let ds = geom[i].s - geom[i - 1].s;
        // Exact for constant acceleration between the knots; an interval from rest to rest
        // (a two-knot path) takes the accelerate-then-brake time instead.
        let rest_to_rest_s = 2.0 * (ds / limits.accel_m_s2).sqrt();
        now += (2.0 * ds / (v[i - 1] + v[i]).max(MIN_SPEED_M_S)).min(rest_to_rest_s);
        t.push(now);
    }
    (v, t)
}

/// One knot of the trajectory table; a cache line of f64s.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Knot {
    t_s: f64,
    x_m: f64,
    y_m: f64,
    vx_m_s: f64,
    vy_m_s: f64,
    yaw_rad: f64,
    yaw_rate_rad_s: f64,
    /// Path length travelled, metres.
    s_m: f64,
}

/// Seeded sinusoidal height, pitch and roll wobbles in time.
#[derive(Clone, Copy, Debug, Default)]
struct OutOfPlane {
    dz: Sines,
    pitch: Sines,
    roll: Sines,
    enabled: bool,
}

impl OutOfPlane {
    fn new(wobble: &Wobble, seed: u64) -> Self {
        let mut rng = stream_rng(seed, "trajectory-out-of-plane", &[]);
        let period = wobble.out_of_plane_period_s;
        let dz = Sines::random(&mut rng, wobble.height_amplitude_m, period, 0.3, false);
        let pitch = Sines::random(&mut rng, wobble.pitch_amplitude_rad, period, 0.3, false);
        let roll = Sines::random(&mut rng, wobble.roll_amplitude_rad, period, 0.3, false);
        let enabled = !(dz.is_zero() && pitch.is_zero() && roll.is_zero());
        Self { dz, pitch, roll, enabled }
    }
}

/// A time-parameterised, smooth robot path (see the [module docs](self)).
///
/// Cheap to query from many threads: [`Motion::pose_at`] and [`Trajectory::velocity_at`] are
/// pure functions of time over an immutable table. The heading is continuous (unwrapped), so
/// it may leave (−π, π] on evaluation runs; wrap it where a wrapped angle is needed.
#[derive(Clone, Debug)]
pub struct Trajectory {
    knots: Vec<Knot>,
    /// `buckets[b]` = index of the last knot with `t_s <= b · bucket_s`.
    buckets: Vec<u32>,
    bucket_s: f64,
    out_of_plane: OutOfPlane,
}

impl Trajectory {
    /// A boustrophedon mapping run (see [`MappingSpec`]); `seed` drives the wobbles.
    pub fn mapping(spec: &MappingSpec, seed: u64) -> Result<Self> {
        spec.validate()?;
        let geom = mapping_geometry(spec, seed);
        let limits = SpeedLimits {
            cruise_m_s: spec.speed_m_s,
            accel_m_s2: spec.accel_m_s2,
            max_yaw_rate_rad_s: spec.max_yaw_rate_rad_s,
            max_lateral_accel_m_s2: spec.max_lateral_accel_m_s2,
        };
        Self::from_geometry(&geom, &limits, OutOfPlane::new(&spec.wobble, seed))
    }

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

    fn from_geometry(geom: &[GeomKnot], limits: &SpeedLimits, out_of_plane: OutOfPlane) -> Result<Self> {
        if geom.len() < 2 {
            return Err(SynthError::invalid("length_m", "the path needs at least two knots"));
        }
        if geom.len() > u32::MAX as usize {
            return Err(SynthError::invalid("length_m", "the path has too many knots"));
        }
        let (v, t) = plan_speeds(geom, limits);
        let knots: Vec<Knot> = geom
            .iter()
            .zip(v.iter().zip(&t))
            .map(|(g, (&v, &t_s))| Knot {
                t_s,
                x_m: g.x,
                y_m: g.y,
                vx_m_s: v * g.dx_ds,
                vy_m_s: v * g.dy_ds,
                yaw_rad: g.yaw,
                yaw_rate_rad_s: v * g.dyaw_ds,
                s_m: g.s,
            })
            .collect();
        let duration_s = knots[knots.len() - 1].t_s;
        let bucket_count = knots.len();
        let bucket_s = duration_s / bucket_count as f64;
        let mut buckets = Vec::with_capacity(bucket_count + 1);
        let mut i = 0usize;
        for b in 0..=bucket_count {
            let t_b = b as f64 * bucket_s;
            while i + 2 < knots.len() && knots[i + 1].t_s <= t_b {
                i += 1;
            }
            buckets.push(i as u32);
        }
        Ok(Self { knots, buckets, bucket_s, out_of_plane })
    }

    /// Index `i` of the knot interval `[t_i, t_{i+1}]` holding `t_s` (already clamped).
    #[inline]
    fn interval(&self, t_s: f64) -> usize {
        let last_interval = self.knots.len() - 2;
        let b = ((t_s / self.bucket_s) as usize).min(self.buckets.len() - 2);
        let lo = self.buckets[b] as usize;
        let hi = (self.buckets[b + 1] as usize + 1).min(last_interval);
        let i = lo + self.knots[lo..=hi].partition_point(|k| k.t_s <= t_s).saturating_sub(1);
        let i = i.min(last_interval);
        if self.knots[i].t_s <= t_s && t_s <= self.knots[i + 1].t_s {
            i
        } else {
            // Rounding put the bucket bounds off: search the whole table.
            self.knots.partition_point(|k| k.t_s <= t_s).saturating_sub(1).min(last_interval)
        }
    }

    fn clamp_time(&self, t_s: f64) -> f64 {
        let end = self.duration_s();
        if t_s.is_nan() || t_s <= 0.0 {
            0.0
        } else if t_s > end {
            end
        } else {
            t_s
        }
    }

    /// Hermite basis at `t_s`: (interval, h, [h00, h10·h, h01, h11·h], derivatives / h).
    #[inline]
    fn basis(&self, t_s: f64) -> (usize, [f64; 4], [f64; 4]) {
        let t_s = self.clamp_time(t_s);
        let i = self.interval(t_s);
        let (k0, k1) = (&self.knots[i], &self.knots[i + 1]);
        let h = k1.t_s - k0.t_s;
        let u = if h > 0.0 { ((t_s - k0.t_s) / h).clamp(0.0, 1.0) } else { 0.0 };
        let (u2, u3) = (u * u, u * u * u);
        let value = [2.0 * u3 - 3.0 * u2 + 1.0, (u3 - 2.0 * u2 + u) * h, -2.0 * u3 + 3.0 * u2, (u3 - u2) * h];
        let derivative = if h > 0.0 {
            [
                (6.0 * u2 - 6.0 * u) / h,
                3.0 * u2 - 4.0 * u + 1.0,
                (-6.0 * u2 + 6.0 * u) / h,
                3.0 * u2 - 2.0 * u,
            ]
        } else {
            [0.0; 4]
        };
        (i, value, derivative)
    }

    /// Velocity in the world frame ([vx, vy], m/s) and yaw rate (rad/s) at `t_s`; zero outside
    /// `[0, duration_s]`. Continuous in time.
    pub fn velocity_at(&self, t_s: f64) -> ([f64; 2], f64) {
        if !(t_s > 0.0 && t_s < self.duration_s()) {
            return ([0.0, 0.0], 0.0);
        }
        let (i, _, d) = self.basis(t_s);
        let (a, b) = (&self.knots[i], &self.knots[i + 1]);
        let mix = |p0: f64, m0: f64, p1: f64, m1: f64| d[0] * p0 + d[1] * m0 + d[2] * p1 + d[3] * m1;
        (
            [mix(a.x_m, a.vx_m_s, b.x_m, b.vx_m_s), mix(a.y_m, a.vy_m_s, b.y_m, b.vy_m_s)],
            mix(a.yaw_rad, a.yaw_rate_rad_s, b.yaw_rad, b.yaw_rate_rad_s),
        )
    }

    /// Speed at `t_s`, m/s.
    pub fn speed_at(&self, t_s: f64) -> f64 {
        let ([vx, vy], _) = self.velocity_at(t_s);
        vx.hypot(vy)
    }

    /// Path length travelled by `t_s`, metres (the planned arc length, interpolated).
    pub fn distance_at(&self, t_s: f64) -> f64 {
        let t_s = self.clamp_time(t_s);
        let i = self.interval(t_s);
        let (a, b) = (&self.knots[i], &self.knots[i + 1]);
        let h = b.t_s - a.t_s;
        if h <= 0.0 {
            return a.s_m;
        }
        // Speed varies linearly between knots under constant acceleration.
        let va = a.vx_m_s.hypot(a.vy_m_s);
        let vb = b.vx_m_s.hypot(b.vy_m_s);
        let dt = t_s - a.t_s;
        let s = a.s_m + va * dt + 0.5 * (vb - va) / h * dt * dt;
        s.clamp(a.s_m, b.s_m)
    }

    /// Total path length, metres.
    pub fn path_length_m(&self) -> f64 {
        self.knots.last().map_or(0.0, |k| k.s_m)
    }

    /// Number of knots of the table (a measure of its memory: 64 bytes each, plus 4 for the
    /// time index).
    pub fn knot_count(&self) -> usize {
        self.knots.len()
    }

    /// Nominal frame start times `k · stride / fps` for k = 0, 1, … while ≤ `duration_s`. An
    /// empty list when `fps` or `stride` is not positive.
    pub fn frame_times(&self, fps: f64, stride: u32) -> Vec<f64> {
        if !(fps.is_finite() && fps > 0.0) || stride == 0 {
            return Vec::new();
        }
        let count = self.frame_count(fps, stride);
        (0..count).map(|k| (k * u64::from(stride)) as f64 / fps).collect()
    }

    /// Number of entries [`Trajectory::frame_times`] returns.
    pub fn frame_count(&self, fps: f64, stride: u32) -> u64 {
        if !(fps.is_finite() && fps > 0.0) || stride == 0 {
            return 0;
        }
        (self.duration_s() * fps / f64::from(stride) * (1.0 + 1e-12)).floor() as u64 + 1
    }

    /// Bounding box of the path's positions `(min_m, max_m)` (at the knots; between knots the
    /// path deviates by far less than a micrometre).
    pub fn bounds_m(&self) -> ([f64; 2], [f64; 2]) {
        self.knots.iter().fold(([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]), |(lo, hi), k| {
            ([lo[0].min(k.x_m), lo[1].min(k.y_m)], [hi[0].max(k.x_m), hi[1].max(k.y_m)])
        })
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

impl Motion for Trajectory {
    fn pose_at(&self, t_s: f64) -> RobotPose {
        let t_s = self.clamp_time(t_s);
        let (i, w, _) = self.basis(t_s);
        let (a, b) = (&self.knots[i], &self.knots[i + 1]);
        let mix = |p0: f64, m0: f64, p1: f64, m1: f64| w[0] * p0 + w[1] * m0 + w[2] * p1 + w[3] * m1;
        let mut pose = RobotPose::planar(
            mix(a.x_m, a.vx_m_s, b.x_m, b.vx_m_s),
            mix(a.y_m, a.vy_m_s, b.y_m, b.vy_m_s),
            mix(a.yaw_rad, a.yaw_rate_rad_s, b.yaw_rad, b.yaw_rate_rad_s),
        );
        if self.out_of_plane.enabled {
            pose.dz_m = self.out_of_plane.dz.value(t_s);
            pose.pitch_rad = self.out_of_plane.pitch.value(t_s);
            pose.roll_rad = self.out_of_plane.roll.value(t_s);
        }
        pose
    }

    fn duration_s(&self) -> f64 {
        self.knots.last().map_or(0.0, |k| k.t_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Poses every `dt_s` over the whole run, both ends included.
    fn sample(traj: &Trajectory, dt_s: f64) -> Vec<(f64, RobotPose)> {
        let n = (traj.duration_s() / dt_s).ceil() as usize;
        (0..=n).map(|i| (i as f64 * dt_s).min(traj.duration_s())).map(|t| (t, traj.pose_at(t))).collect()
    }

    fn small_mapping() -> MappingSpec {
        MappingSpec { min_m: [1.0, -0.5], max_m: [1.3, -0.35], ..MappingSpec::default() }
    }

    #[test]
    fn default_lane_spacing_is_about_18_mm() {
        let spacing = default_lane_spacing_m(PAPER_FOOTPRINT_ACROSS_M, PAPER_BORDER_ACROSS_M);
        assert!((spacing - 0.018).abs() < 0.0005, "{spacing}");
        assert!((PAPER_BORDER_ACROSS_M - 0.00373).abs() < 1e-5);
        assert_eq!(MappingSpec::default().lane_spacing_m, spacing);
        // Usable length along track over the frame advance at 60 Hz and 0.2 m/s.
        let frames = (PAPER_FOOTPRINT_ALONG_M - 2.0 * PAPER_BORDER_ALONG_M) / (0.2 / 60.0);
        assert!(frames >= 4.0, "{frames}");
    }

    #[test]
    fn mapping_speed_is_cruise_on_straight_lanes() {
        let spec = MappingSpec::default();
        let traj = Trajectory::mapping(&spec, 3).unwrap();
        let mut on_lane = 0;
        for (t, pose) in sample(&traj, 0.01) {
            let speed = traj.speed_at(t);
            assert!(speed <= spec.speed_m_s * (1.0 + 1e-4), "t {t}: {speed}");
            if pose.x_m > spec.min_m[0] + 0.1 && pose.x_m < spec.max_m[0] - 0.1 {
                assert!((speed - spec.speed_m_s).abs() < 1e-4, "t {t}: speed {speed}");
                on_lane += 1;
            }
        }
        assert!(on_lane > 100_000, "{on_lane}");
        // Lanes of 2 m at 0.2 m/s plus slow turns.
        let lanes = spec.lane_ys_m().len() as f64;
        assert!(
            traj.duration_s() > lanes * 10.0 && traj.duration_s() < lanes * 14.0,
            "{}",
            traj.duration_s()
        );
    }

    #[test]
    fn mapping_lanes_cover_the_rectangle_with_the_spacing() {
        let spec = MappingSpec::default();
        let ys = spec.lane_ys_m();
        assert_eq!(ys[0], spec.min_m[1]);
        assert_eq!(*ys.last().unwrap(), spec.max_m[1]);
        let n = (ys.len() - 1) as f64;
        for pair in ys.windows(2) {
            let gap = pair[1] - pair[0];
            assert!(gap <= spec.lane_spacing_m * (1.0 + 1e-9), "{gap}");
            assert!(gap >= spec.lane_spacing_m * (n - 1.0) / n, "{gap}");
        }
        // The robot drives every lane, alternating direction, and stays on it.
        let traj = Trajectory::mapping(&spec, 5).unwrap();
        let mut visits = vec![0usize; ys.len()];
        for (t, pose) in sample(&traj, 0.02) {
            if (pose.x_m - 1.0).abs() > 0.9 {
                continue;
            }
            let k = ((pose.y_m - spec.min_m[1]) / spec.effective_lane_spacing_m()).round() as usize;
            assert!((pose.y_m - ys[k]).abs() < 0.001, "t {t}: y {} far from lane {k}", pose.y_m);
            let ([vx, _], _) = traj.velocity_at(t);
            assert_eq!(vx > 0.0, k.is_multiple_of(2), "lane {k} driven the wrong way");
            visits[k] += 1;
        }
        assert!(visits.iter().all(|&v| v > 100), "{visits:?}");
    }

    #[test]
    fn mapping_stays_inside_the_rectangle_grown_by_the_turn() {
        let spec = small_mapping();
        let overshoot = spec.turn_overshoot_m();
        let radius = spec.effective_lane_spacing_m() / 2.0;
        assert!(overshoot > radius && overshoot < 1.25 * radius, "{overshoot} vs radius {radius}");
        let traj = Trajectory::mapping(&spec, 1).unwrap();
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for (_, p) in sample(&traj, 0.001) {
            lo = [lo[0].min(p.x_m), lo[1].min(p.y_m)];
            hi = [hi[0].max(p.x_m), hi[1].max(p.y_m)];
        }
        let tol = 1e-7;
        assert!(lo[0] >= spec.min_m[0] - overshoot - tol && hi[0] <= spec.max_m[0] + overshoot + tol);
        // The wobble fades out at the lane ends, so across the lanes it stays within ±1 mm.
        assert!(lo[1] >= spec.min_m[1] - 0.001 && hi[1] <= spec.max_m[1] + 0.001, "{lo:?} {hi:?}");
        // The turns do reach out that far.
        assert!(hi[0] > spec.max_m[0] + 0.95 * overshoot && lo[0] < spec.min_m[0] - 0.95 * overshoot);
        assert!((traj.bounds_m().1[1] - spec.max_m[1]).abs() < 0.001);
    }

    #[test]
    fn mapping_is_continuous() {
        let spec = small_mapping();
        let traj = Trajectory::mapping(&spec, 9).unwrap();
        let dt = 0.001;
        let samples = sample(&traj, dt);
        let max_accel = spec.accel_m_s2.hypot(spec.max_lateral_accel_m_s2);
        for w in samples.windows(2) {
            let ((t0, a), (t1, b)) = (w[0], w[1]);
            let h = t1 - t0;
            if h <= 0.0 {
                continue;
            }
            let step = (b.x_m - a.x_m).hypot(b.y_m - a.y_m);
            assert!(step <= spec.speed_m_s * h * (1.0 + 1e-3) + 1e-9, "t {t0}: jump {step}");
            let turn = (b.yaw_rad - a.yaw_rad).abs();
            assert!(turn <= spec.max_yaw_rate_rad_s * h * 1.02 + 1e-9, "t {t0}: yaw jump {turn}");
            let (v0, w0) = traj.velocity_at(t0);
            let (v1, w1) = traj.velocity_at(t1);
            let dv = (v1[0] - v0[0]).hypot(v1[1] - v0[1]);
            assert!(dv <= max_accel * h * 1.1 + 1e-9, "t {t0}: velocity jump {dv}");
            assert!(w0.abs() <= spec.max_yaw_rate_rad_s * 1.02, "t {t0}: yaw rate {w0}");
            assert!((w1 - w0).abs() < 0.2, "t {t0}: yaw rate jump {}", w1 - w0);
            // Velocity is the derivative of position.
            let mid = 0.5 * (t0 + t1);
            let (vm, wm) = traj.velocity_at(mid);
            assert!(((b.x_m - a.x_m) / h - vm[0]).abs() < 1e-3, "t {t0}");
            assert!(((b.y_m - a.y_m) / h - vm[1]).abs() < 1e-3, "t {t0}");
            assert!(((b.yaw_rad - a.yaw_rad) / h - wm).abs() < 2e-2, "t {t0}");
        }
    }

    /// Counts, for every point of a grid over the rectangle, the 60 Hz frames whose
    /// border-free region (paper footprint minus 64 px per side) contains it.
    fn frames_per_point(spec: &MappingSpec, seed: u64) -> Vec<usize> {
        let traj = Trajectory::mapping(spec, seed).unwrap();
        let half_along = 0.5 * PAPER_FOOTPRINT_ALONG_M - PAPER_BORDER_ALONG_M;
        let half_across = 0.5 * PAPER_FOOTPRINT_ACROSS_M - PAPER_BORDER_ACROSS_M;
        let poses: Vec<RobotPose> = traj.frame_times(60.0, 1).iter().map(|&t| traj.pose_at(t)).collect();
        let (nx, ny) = (31, 47);
        let mut counts = Vec::new();
        for ix in 0..nx {
            for iy in 0..ny {
                let px = spec.min_m[0] + (spec.max_m[0] - spec.min_m[0]) * ix as f64 / (nx - 1) as f64;
                let py = spec.min_m[1] + (spec.max_m[1] - spec.min_m[1]) * iy as f64 / (ny - 1) as f64;
                let seen = poses
                    .iter()
                    .filter(|p| {
                        let (s, c) = p.yaw_rad.sin_cos();
                        let (dx, dy) = (px - p.x_m, py - p.y_m);
                        // Camera columns along the robot's forward axis.
                        let along = c * dx + s * dy;
                        let across = -s * dx + c * dy;
                        along.abs() <= half_along && across.abs() <= half_across
                    })
                    .count();
                counts.push(seen);
            }
        }
        counts
    }

    #[test]
    fn mapping_sees_every_point_in_at_least_four_frames() {
        let spec = small_mapping();
        let counts = frames_per_point(&spec, 2);
        let min = counts.iter().copied().min().unwrap();
        assert!(min >= 4, "a point is seen in only {min} frames");
        // Negative control: lanes wider than the usable image leave gaps.
        let sparse = MappingSpec { lane_spacing_m: 0.03, ..spec };
        assert_eq!(frames_per_point(&sparse, 2).iter().copied().min(), Some(0));
    }

    #[test]
    fn evaluation_stays_inside_its_area() {
        for (area, (min_m, max_m)) in paper_eval_areas().into_iter().enumerate() {
            for seed in 0..4 {
                let spec = EvalSpec { min_m, max_m, duration_s: 120.0, ..EvalSpec::default() };
                let traj = Trajectory::evaluation(&spec, seed).unwrap();
                // The wall avoidance keeps well clear of the edges, not just inside.
                let clearance = spec.wall_margin_m / 3.0;
                for (t, p) in sample(&traj, 0.01) {
                    assert!(
                        p.x_m >= min_m[0] + clearance
                            && p.x_m <= max_m[0] - clearance
                            && p.y_m >= min_m[1] + clearance
                            && p.y_m <= max_m[1] - clearance,
                        "area {area} seed {seed} t {t}: {p:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn evaluation_cruises_at_its_speed_after_accelerating_from_rest() {
        let spec = EvalSpec { min_m: [0.0, 0.0], max_m: [6.0, 6.0], ..EvalSpec::default() };
        let traj = Trajectory::evaluation(&spec, 11).unwrap();
        assert!((traj.duration_s() - spec.duration_s).abs() < 0.05, "{}", traj.duration_s());
        assert_eq!(traj.speed_at(0.0), 0.0);
        assert!(traj.speed_at(0.1) < 0.06);
        let ramp_s = spec.speed_m_s / spec.accel_m_s2;
        let end = traj.duration_s();
        for (t, _) in sample(&traj, 0.01) {
            let speed = traj.speed_at(t);
            // Between knots the cubic bends the speed on curves by ~1e-5 relative.
            assert!(speed <= spec.speed_m_s * (1.0 + 1e-4), "t {t}: {speed}");
            if t > ramp_s + 0.01 && t < end - ramp_s - 0.01 {
                assert!((speed - spec.speed_m_s).abs() < 1e-3, "t {t}: {speed}");
            }
        }
        assert!(traj.speed_at(end) == 0.0 && traj.speed_at(end - 0.05) < 0.03);
        // It does turn: the heading covers a wide range.
        let yaws: Vec<f64> = sample(&traj, 0.5).iter().map(|(_, p)| p.yaw_rad).collect();
        let spread = yaws.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
            - yaws.iter().cloned().fold(f64::INFINITY, f64::min);
        assert!(spread > PI, "{spread}");
    }

    #[test]
    fn evaluation_is_deterministic_per_seed() {
        let spec = EvalSpec::default();
        let a = Trajectory::evaluation(&spec, 21).unwrap();
        let b = Trajectory::evaluation(&spec, 21).unwrap();
        let c = Trajectory::evaluation(&spec, 22).unwrap();
        let mut differs = 0;
        for i in 0..600 {
            let t = i as f64 * 0.1;
            let (pa, pb, pc) = (a.pose_at(t), b.pose_at(t), c.pose_at(t));
            assert_eq!(pa.x_m.to_bits(), pb.x_m.to_bits());
            assert_eq!(pa.y_m.to_bits(), pb.y_m.to_bits());
            assert_eq!(pa.yaw_rad.to_bits(), pb.yaw_rad.to_bits());
            if (pa.x_m - pc.x_m).hypot(pa.y_m - pc.y_m) > 0.01 {
                differs += 1;
            }
        }
        assert!(differs > 500, "{differs}");
    }

    #[test]
    fn evaluation_by_length_and_velocity_consistency() {
        let spec = EvalSpec {
            length_m: Some(5.0),
            start_m: Some([1.0, 1.0]),
            start_yaw_rad: Some(0.5),
            ..EvalSpec::default()
        };
        let traj = Trajectory::evaluation(&spec, 4).unwrap();
        assert!((traj.path_length_m() - 5.0).abs() <= EVAL_KNOT_SPACING_M, "{}", traj.path_length_m());
        assert!((traj.distance_at(traj.duration_s()) - traj.path_length_m()).abs() < 1e-12);
        let start = traj.pose_at(0.0);
        assert_eq!((start.x_m, start.y_m, start.yaw_rad), (1.0, 1.0, 0.5));
        let h = 1e-5;
        for i in 1..100 {
            let t = traj.duration_s() * i as f64 / 100.0;
            let (p0, p1) = (traj.pose_at(t - h), traj.pose_at(t + h));
            let (v, w) = traj.velocity_at(t);
            assert!(((p1.x_m - p0.x_m) / (2.0 * h) - v[0]).abs() < 1e-6, "t {t}");
            assert!(((p1.y_m - p0.y_m) / (2.0 * h) - v[1]).abs() < 1e-6, "t {t}");
            assert!(((p1.yaw_rad - p0.yaw_rad) / (2.0 * h) - w).abs() < 1e-5, "t {t}");
            // The heading follows the direction of travel.
            assert!(
                (v[1].atan2(v[0]) - wrap(p1.yaw_rad))
                    .abs()
                    .min(TAU - (v[1].atan2(v[0]) - wrap(p1.yaw_rad)).abs())
                    < 1e-3
            );
        }
    }

    fn wrap(a: f64) -> f64 {
        a - TAU * (a / TAU).round()
    }

    #[test]
    fn pose_outside_the_run_is_clamped() {
        let traj = Trajectory::evaluation(&EvalSpec { duration_s: 5.0, ..EvalSpec::default() }, 1).unwrap();
        assert_eq!(traj.pose_at(-3.0), traj.pose_at(0.0));
        assert_eq!(traj.pose_at(f64::NAN), traj.pose_at(0.0));
        assert_eq!(traj.pose_at(1e9), traj.pose_at(traj.duration_s()));
        assert_eq!(traj.velocity_at(-1.0), ([0.0, 0.0], 0.0));
        assert_ne!(traj.pose_at(1.0), traj.pose_at(0.0));
    }

    #[test]
    fn out_of_plane_wobble_is_bounded_and_off_by_default() {
        let base = EvalSpec { duration_s: 10.0, ..EvalSpec::default() };
        let flat = Trajectory::evaluation(&base, 1).unwrap();
        assert!((0..100).all(|i| {
            let p = flat.pose_at(i as f64 * 0.1);
            p.dz_m == 0.0 && p.pitch_rad == 0.0 && p.roll_rad == 0.0
        }));
        let wobble = Wobble {
            height_amplitude_m: 0.001,
            pitch_amplitude_rad: 0.01,
            roll_amplitude_rad: 0.02,
            ..Wobble::default()
        };
        let traj = Trajectory::evaluation(&EvalSpec { wobble, ..base }, 1).unwrap();
        let poses: Vec<RobotPose> = (0..1000).map(|i| traj.pose_at(i as f64 * 0.01)).collect();
        let peak = |f: fn(&RobotPose) -> f64| poses.iter().map(|p| f(p).abs()).fold(0.0, f64::max);
        assert!(peak(|p| p.dz_m) <= 0.001 && peak(|p| p.dz_m) > 0.0003);
        assert!(peak(|p| p.pitch_rad) <= 0.01 && peak(|p| p.pitch_rad) > 0.003);
        assert!(peak(|p| p.roll_rad) <= 0.02 && peak(|p| p.roll_rad) > 0.006);
        // The planar path does not depend on the out-of-plane wobble.
        assert_eq!(traj.pose_at(3.0).x_m, flat.pose_at(3.0).x_m);
    }

    #[test]
    fn cells_and_paper_runs() {
        let cells = MappingSpec::default().paper_cells();
        assert_eq!(cells.len(), 36);
        let area: f64 = cells.iter().map(|c| (c.max_m[0] - c.min_m[0]) * (c.max_m[1] - c.min_m[1])).sum();
        assert!((area - 144.0).abs() < 1e-9);
        assert_eq!((cells[1].min_m, cells[6].min_m), ([2.0, 0.0], [0.0, 2.0]));
        let clipped = MappingSpec::default().cells([0.0, 0.0], [3.0, 2.0], 2.0).unwrap();
        assert_eq!(clipped.len(), 2);
        assert_eq!(clipped[1].max_m, [3.0, 2.0]);
        let runs = EvalSpec::default().paper_runs();
        assert_eq!(runs.len(), 12);
        let areas: Vec<f64> =
            runs.iter().map(|r| (r.max_m[0] - r.min_m[0]) * (r.max_m[1] - r.min_m[1])).collect();
        assert_eq!(areas[..4], [4.0; 4]);
        assert_eq!(areas[4..8], [36.0; 4]);
        assert_eq!(areas[8..], [144.0; 4]);
    }

    #[test]
    fn frame_times_follow_fps_and_stride() {
        let traj = Trajectory::evaluation(&EvalSpec { duration_s: 2.0, ..EvalSpec::default() }, 1).unwrap();
        let times = traj.frame_times(60.0, 2);
        assert_eq!(times.len() as u64, traj.frame_count(60.0, 2));
        assert!((times[1] - 2.0 / 60.0).abs() < 1e-15);
        assert!(*times.last().unwrap() <= traj.duration_s());
        assert!(*times.last().unwrap() + 2.0 / 60.0 > traj.duration_s());
        assert!(traj.frame_times(0.0, 1).is_empty() && traj.frame_times(60.0, 0).is_empty());
    }

    fn field_of(err: SynthError) -> String {
        match err {
            SynthError::InvalidParameter { field, .. } => field,
            other => panic!("unexpected error {other}"),
        }
    }

    #[test]
    fn validate_names_the_field() {
        let bad = MappingSpec { speed_m_s: -1.0, ..MappingSpec::default() };
        assert_eq!(field_of(bad.validate().unwrap_err()), "speed_m_s");
        assert_eq!(field_of(bad.validate_at("runs.mapping[0]").unwrap_err()), "runs.mapping[0].speed_m_s");
        assert_eq!(field_of(Trajectory::mapping(&bad, 0).unwrap_err()), "speed_m_s");
        let bad = MappingSpec { lane_spacing_m: 0.0, ..MappingSpec::default() };
        assert_eq!(field_of(bad.validate().unwrap_err()), "lane_spacing_m");
        let bad = MappingSpec { max_m: [0.0, 2.0], ..MappingSpec::default() };
        assert_eq!(field_of(bad.validate().unwrap_err()), "max_m[0]");
        let bad = MappingSpec {
            wobble: Wobble { heading_period_s: f64::NAN, ..Wobble::default() },
            ..MappingSpec::default()
        };
        assert_eq!(field_of(bad.validate_at("m").unwrap_err()), "m.wobble.heading_period_s");
        assert!(MappingSpec::default().validate().is_ok() && EvalSpec::default().validate().is_ok());

        let bad = EvalSpec { max_m: [1.0, 2.0], ..EvalSpec::default() };
        assert_eq!(field_of(bad.validate().unwrap_err()), "max_m[0]");
        let bad = EvalSpec { duration_s: 0.0, ..EvalSpec::default() };
        assert_eq!(field_of(bad.validate_at("runs.eval[2]").unwrap_err()), "runs.eval[2].duration_s");
        let bad = EvalSpec { length_m: Some(-1.0), ..EvalSpec::default() };
        assert_eq!(field_of(bad.validate().unwrap_err()), "length_m");
        let bad = EvalSpec { start_m: Some([5.0, 1.0]), ..EvalSpec::default() };
        assert_eq!(field_of(bad.validate().unwrap_err()), "start_m[0]");
        let bad = EvalSpec { wander_curvature_per_m: 10.0, ..EvalSpec::default() };
        assert_eq!(field_of(bad.validate().unwrap_err()), "wander_curvature_per_m");
        assert!(MappingSpec::default().cells([0.0, 0.0], [1.0, 1.0], 0.0).is_err());

        // Sizes that would abort on allocation, or take for ever, are refused before anything is
        // allocated (issue 14, items 5 to 7).
        let huge = MappingSpec { min_m: [0.0, 0.0], max_m: [1000.0, 1000.0], ..MappingSpec::default() };
        assert!(huge.validate_at("runs.mapping[0]").is_ok(), "ranges alone are fine");
        let e = huge.check_size_at("runs.mapping[0]").unwrap_err();
        let text = e.to_string();
        assert_eq!(field_of(e), "runs.mapping[0].max_m");
        assert!(text.contains("map a large area in cells (`cell_m`)"), "{text}");
        let fast = MappingSpec { speed_m_s: 1e6, ..MappingSpec::default() };
        assert_eq!(field_of(fast.validate().unwrap_err()), "speed_m_s");
        let fast = EvalSpec { speed_m_s: 1e300, ..EvalSpec::default() };
        assert_eq!(field_of(Trajectory::evaluation(&fast, 0).unwrap_err()), "speed_m_s");
        // The largest built-in runs stay well inside the bounds.
        let hall_cell = MappingSpec { min_m: [0.0, 0.0], max_m: [10.0, 10.0], ..MappingSpec::default() };
        assert!(hall_cell.validate().is_ok());
        let far = MappingSpec { min_m: [1e17, 0.0], max_m: [1e17 + 1e3, 1.0], ..MappingSpec::default() };
        assert_eq!(field_of(far.validate().unwrap_err()), "min_m[0]");
        assert_eq!(field_of(Trajectory::mapping(&huge, 0).unwrap_err()), "max_m");
    }

    #[test]
    fn specs_round_trip_through_serde_and_refuse_unknown_fields() {
        let spec = EvalSpec { length_m: Some(3.0), ..EvalSpec::default() };
        let json = serde_json::to_string(&spec).unwrap();
        assert_eq!(serde_json::from_str::<EvalSpec>(&json).unwrap(), spec);
        let partial: MappingSpec = serde_json::from_str(r#"{"speed_m_s": 0.1}"#).unwrap();
        assert_eq!(partial, MappingSpec { speed_m_s: 0.1, ..MappingSpec::default() });
        assert!(serde_json::from_str::<MappingSpec>(r#"{"speed": 0.1}"#).is_err());
    }
}
