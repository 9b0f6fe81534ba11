//! Mapping runs: the boustrophedon zigzag over a rectangle, its U-turns and lane weave.

use std::f64::consts::PI;

use serde::{Deserialize, Serialize};

use super::hermite::Trajectory;
use super::speed::SpeedLimits;
use super::validate::{check_at_most, check_positive, check_rectangle, field_path};
use super::wobble::{OutOfPlane, Sines, Wobble};
use super::{
    GeomKnot, MAX_SPEED_M_S, PAPER_AREA_EDGE_M, PAPER_BORDER_ACROSS_M, PAPER_FOOTPRINT_ACROSS_M,
    PAPER_MAPPING_CELL_M, default_lane_spacing_m,
};
use crate::error::{Result, SynthError};
use crate::rng::stream_rng;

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

/// Most path knots one mapping run may have (lanes × lane length / the 5 mm knot spacing),
/// about 3 GB of path: a larger area is mapped in cells (`cell_m`), which are runs of their
/// own. A 100 × 100 m hall in one run, at the paper's 18 mm lanes, has 1.1·10⁸.
pub const MAX_MAPPING_KNOTS: f64 = 5.0e7;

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
}
