//! The trajectory table: knots `(t, position, velocity, heading, yaw rate)` with a bucketed time
//! index, and the cubic Hermite interpolants between them that are the trajectory.

use super::GeomKnot;
use super::speed::{SpeedLimits, plan_speeds};
use super::wobble::OutOfPlane;
use crate::error::{Result, SynthError};
use crate::pose::{Motion, RobotPose};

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

/// A time-parameterised, smooth robot path (see the [module docs](super)).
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
    pub(super) fn from_geometry(
        geom: &[GeomKnot],
        limits: &SpeedLimits,
        out_of_plane: OutOfPlane,
    ) -> Result<Self> {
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
