//! The speed profile: the cruise speed capped by yaw-rate and lateral-acceleration limits, made
//! trapezoidal by forward and backward passes, and the knot times it gives.

use super::GeomKnot;

/// Speeds below this are treated as standing still when integrating time, metres per second.
const MIN_SPEED_M_S: f64 = 1e-9;

/// Limits of the speed profile.
#[derive(Clone, Copy, Debug)]
pub(super) struct SpeedLimits {
    pub(super) cruise_m_s: f64,
    pub(super) accel_m_s2: f64,
    pub(super) max_yaw_rate_rad_s: f64,
    pub(super) max_lateral_accel_m_s2: f64,
}

/// Plans speeds (forward/backward passes, from rest to rest) and knot times.
pub(super) fn plan_speeds(geom: &[GeomKnot], limits: &SpeedLimits) -> (Vec<f64>, Vec<f64>) {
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
