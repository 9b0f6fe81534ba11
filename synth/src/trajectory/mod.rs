//! Mapping (boustrophedon) and evaluation (smooth random) trajectories.
//!
//! A [`Trajectory`] is a time-parameterised planar robot path with continuous position,
//! heading, velocity and yaw rate. It is built once from a spec and a seed, as a table of knots
//! `(t, position, velocity, heading, yaw rate)`; between knots, position and heading are cubic
//! Hermite interpolants in time. That interpolant *is* the trajectory: [`Motion::pose_at`](crate::pose::Motion::pose_at) is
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

mod evaluation;
mod hermite;
mod mapping;
mod speed;
mod validate;
mod wobble;

#[cfg(test)]
mod tests;

pub use evaluation::EvalSpec;
pub use hermite::Trajectory;
pub use mapping::{MAX_MAPPING_KNOTS, MappingSpec};
pub use wobble::Wobble;

/// Fastest speed a run may ask for, m/s (the paper drives at 0.2 and 0.3): bounds the time
/// steps a path is sampled with.
pub const MAX_SPEED_M_S: f64 = 50.0;

/// Floor footprint of the paper's images along the image columns (the robot's forward axis), metres.
pub const PAPER_FOOTPRINT_ALONG_M: f64 = 0.0495;
/// Floor footprint of the paper's images along the image rows (across the robot), metres.
pub const PAPER_FOOTPRINT_ACROSS_M: f64 = 0.0280;
/// Image width of the paper's corrected frames (along the robot's forward axis), pixels.
pub const PAPER_IMAGE_WIDTH_PX: u32 = 632;
/// Image height of the paper's corrected frames (across the robot), pixels.
pub const PAPER_IMAGE_HEIGHT_PX: u32 = 480;
/// Border the paper's detector leaves free on every image side, pixels: the SEG detector's rule 1
/// (`koala_localize::seg::PAPER_BORDER_MARGIN_PX`, its one definition), mirrored here because
/// synth does not depend on the localizer; a koala-scenarios test checks that the two agree. It
/// sets [`MappingSpec`]'s default lane spacing.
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
