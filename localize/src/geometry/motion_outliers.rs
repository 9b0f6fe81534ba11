//! Motion-capture outlier removal against the local motion (not in the paper, which compares
//! each position with its window's mean; see [`super::outliers`]).
//!
//! A window mean lies behind or ahead of the sample wherever the robot moves: at the track's
//! ends the window is one-sided, and in a U-turn the mean is inside the curve. So the paper's
//! test drops good poses there (on a folder dataset with exact poses, 84 of 878 mapping frames).
//! Here each sample is compared with where its neighbours say the robot was: a least-squares
//! quadratic in time through the samples within [`LocalMotion::half_window_s`] on either side
//! (at least two a side where the track has them), evaluated at the sample's time. The same for
//! the heading, unwrapped. A sample whose position or heading misses its prediction by more
//! than [`NOISE_FACTOR`] times the track's median miss (and by at least [`MIN_POSITION_M`] or
//! [`MIN_YAW_RAD`]) is an outlier. The worst outliers are taken out and the rest refitted
//! without them, round by round, so that a good sample next to a jump is not condemned by it.
//! A neighbour more than four half windows away is not used (a dropout ends the track there).
//!
//! It finds outliers shorter than about its window: jumps and flips of a few samples, as the
//! simulated motion capture makes them. Inside a sustained fault (a marker set swapped for
//! seconds) the samples agree with each other and are kept; only its edges are flagged.

use serde::{Deserialize, Serialize};

use crate::error::{LocalizeError, Result};

/// A miss larger than this many times the track's median miss is an outlier.
pub const NOISE_FACTOR: f64 = 8.0;
/// The smallest position miss that is an outlier, metres (2 mm: 5× the simulated mocap's noise,
/// and under a tenth of its 3 cm jumps). Keeps a noise-free track whole.
pub const MIN_POSITION_M: f64 = 0.002;
/// The smallest heading miss that is an outlier, radians (about 17°; a flipped marker set is
/// off by π, and a quadratic through a turn's onset misses by up to about 0.1 rad).
pub const MIN_YAW_RAD: f64 = 0.3;
/// Default [`LocalMotion::half_window_s`]: 35 ms, seven samples of 200 Hz motion capture.
pub const DEFAULT_HALF_WINDOW_S: f64 = 0.035;
/// Rounds of removing the worst outliers and refitting the rest.
const MAX_ROUNDS: usize = 16;
/// The farthest a neighbour may be, in half windows, however few the nearer ones.
const MAX_REACH_WINDOWS: f64 = 4.0;
/// Neighbours a side used at least, whatever the time window (two frames of a 60 Hz track).
const MIN_NEIGHBOURS_A_SIDE: usize = 2;

/// One sample of a recorded track: motion capture, or the frames' recorded poses.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackSample {
    /// Time, seconds (increasing along the track).
    pub t_s: f64,
    /// World x, metres.
    pub x_m: f64,
    /// World y, metres.
    pub y_m: f64,
    /// Heading, radians.
    pub yaw_rad: f64,
}

/// What outlier removal decided for one sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Verdict {
    /// Kept.
    Keep,
    /// Its position is off the local motion (or far from its window's mean, for the paper's
    /// test), or not finite.
    Position,
    /// Its heading is off the local motion (a flipped marker set).
    Heading,
}

impl Verdict {
    /// Whether the sample is kept.
    pub fn kept(self) -> bool {
        self == Verdict::Keep
    }
}

/// Settings of the local-motion test.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LocalMotion {
    /// The neighbours a sample is predicted from lie within this time on either side, seconds,
    /// > 0 (at least two a side are used). Default [`DEFAULT_HALF_WINDOW_S`].
    pub half_window_s: f64,
}

impl Default for LocalMotion {
    fn default() -> Self {
        Self { half_window_s: DEFAULT_HALF_WINDOW_S }
    }
}

impl LocalMotion {
    /// Checks the range; errors name `outliers.half_window_s`.
    pub fn validate(&self) -> Result<()> {
        if !(self.half_window_s.is_finite() && self.half_window_s > 0.0 && self.half_window_s <= 60.0) {
            return Err(LocalizeError::invalid(
                "outliers.half_window_s",
                format!("{} is not in (0, 60] seconds", self.half_window_s),
            ));
        }
        Ok(())
    }

    /// The verdict on every sample of `track` (in order). Non-finite samples are position
    /// outliers and are nobody's neighbours. Errors: invalid settings, or times that do not
    /// increase (`outliers.t_s`).
    pub fn verdicts(&self, track: &[TrackSample]) -> Result<Vec<Verdict>> {
        self.validate()?;
        let finite: Vec<usize> = (0..track.len())
            .filter(|&i| {
                [track[i].t_s, track[i].x_m, track[i].y_m, track[i].yaw_rad].iter().all(|v| v.is_finite())
            })
            .collect();
        if let Some(w) = finite.windows(2).find(|w| track[w[1]].t_s <= track[w[0]].t_s) {
            return Err(LocalizeError::invalid(
                "outliers.t_s",
                format!(
                    "sample {} at {} s does not follow sample {} at {} s",
                    w[1], track[w[1]].t_s, w[0], track[w[0]].t_s
                ),
            ));
        }
        let mut verdicts = vec![Verdict::Position; track.len()];
        let samples: Vec<TrackSample> = finite.iter().map(|&i| track[i]).collect();
        // The limits come from every sample's miss; then, round by round, the worst miss of
        // its neighbourhood that is over a limit stops being anyone's neighbour, and the
        // misses are refitted without it, so one jump does not condemn the samples beside it.
        let mut usable = vec![true; samples.len()];
        let mut misses = self.misses(&samples, &usable);
        let limits = limits(&misses);
        for _ in 0..MAX_ROUNDS {
            let worst: Vec<usize> = (0..samples.len())
                .filter(|&i| usable[i] && !judge(misses[i], limits).kept())
                .filter(|&i| {
                    let own = severity(misses[i], limits);
                    self.neighbours(&samples, &usable, i).iter().all(|&j| severity(misses[j], limits) <= own)
                })
                .collect();
            if worst.is_empty() {
                break;
            }
            for i in worst {
                usable[i] = false;
            }
            misses = self.misses(&samples, &usable);
        }
        for (k, &i) in finite.iter().enumerate() {
            verdicts[i] = judge(misses[k], limits);
        }
        Ok(verdicts)
    }

    /// Each sample's (position miss, heading miss) against the fit through its usable
    /// neighbours; `None` where it has none.
    fn misses(&self, s: &[TrackSample], usable: &[bool]) -> Vec<Option<(f64, f64)>> {
        (0..s.len())
            .map(|i| {
                let near = self.neighbours(s, usable, i);
                (!near.is_empty()).then(|| miss(s, i, &near))
            })
            .collect()
    }

    /// The usable samples within the half window of sample `i` (not `i`), at least
    /// [`MIN_NEIGHBOURS_A_SIDE`] a side where the track has them.
    fn neighbours(&self, s: &[TrackSample], usable: &[bool], i: usize) -> Vec<usize> {
        let mut near = Vec::new();
        let t = s[i].t_s;
        let mut take = |range: &mut dyn Iterator<Item = usize>| {
            let mut n = 0;
            for j in range {
                if !usable[j] {
                    continue;
                }
                let dt = (s[j].t_s - t).abs();
                // Past a gap (a dropout) the track is taken to end: a fit through far samples
                // would condemn good ones.
                if dt > MAX_REACH_WINDOWS * self.half_window_s
                    || (n >= MIN_NEIGHBOURS_A_SIDE && dt > self.half_window_s)
                {
                    break;
                }
                near.push(j);
                n += 1;
            }
        };
        take(&mut (0..i).rev());
        take(&mut (i + 1..s.len()));
        near
    }
}

/// The position and heading misses of sample `i` against the quadratic (or, with fewer
/// neighbours, linear or constant) least-squares fit in time through `near`.
fn miss(s: &[TrackSample], i: usize, near: &[usize]) -> (f64, f64) {
    let t0 = s[i].t_s;
    let scale = near.iter().map(|&j| (s[j].t_s - t0).abs()).fold(0.0, f64::max).max(1e-12);
    let taus: Vec<f64> = near.iter().map(|&j| (s[j].t_s - t0) / scale).collect();
    // Headings are measured from the neighbours' circular mean, so that one flipped neighbour
    // (off by π) is one bad point of the fit, not the reference of all (a window must turn by
    // less than π).
    let (sin, cos) = near.iter().fold((0.0, 0.0), |(s0, c0), &j| {
        let (sj, cj) = s[j].yaw_rad.sin_cos();
        (s0 + sj, c0 + cj)
    });
    let yaw0 = if sin == 0.0 && cos == 0.0 { s[near[0]].yaw_rad } else { sin.atan2(cos) };
    let x: Vec<f64> = near.iter().map(|&j| s[j].x_m).collect();
    let y: Vec<f64> = near.iter().map(|&j| s[j].y_m).collect();
    let yaw: Vec<f64> = near.iter().map(|&j| wrap(s[j].yaw_rad - yaw0)).collect();
    let dx = s[i].x_m - fit_at_zero(&taus, &x);
    let dy = s[i].y_m - fit_at_zero(&taus, &y);
    let dyaw = wrap(s[i].yaw_rad - yaw0 - fit_at_zero(&taus, &yaw));
    (dx.hypot(dy), dyaw.abs())
}

/// The value at τ = 0 of the least-squares polynomial through (τ, v), of degree 2 with three
/// or more points (1 with two, 0 with one), by the normal equations.
fn fit_at_zero(taus: &[f64], v: &[f64]) -> f64 {
    let degree = taus.len().saturating_sub(1).min(2);
    let n = degree + 1;
    let mut a = [[0.0f64; 4]; 3];
    for (&t, &y) in taus.iter().zip(v) {
        let p = [1.0, t, t * t];
        for r in 0..n {
            for c in 0..n {
                a[r][c] += p[r] * p[c];
            }
            a[r][3] += p[r] * y;
        }
    }
    // Gaussian elimination with partial pivoting on the n × n system.
    for col in 0..n {
        let pivot = (col..n).max_by(|&p, &q| a[p][col].abs().total_cmp(&a[q][col].abs())).unwrap_or(col);
        a.swap(col, pivot);
        if a[col][col].abs() < 1e-300 {
            // Degenerate (repeated times): fall back to the mean.
            return v.iter().sum::<f64>() / v.len().max(1) as f64;
        }
        let pivot_row = a[col];
        for (r, row) in a.iter_mut().enumerate().take(n) {
            if r != col {
                let f = row[col] / pivot_row[col];
                for (x, p) in row.iter_mut().zip(&pivot_row).skip(col) {
                    *x -= f * p;
                }
            }
        }
    }
    a[0][3] / a[0][0]
}

/// (position, heading) limits: [`NOISE_FACTOR`] times the median misses, at least the minima.
fn limits(misses: &[Option<(f64, f64)>]) -> (f64, f64) {
    let median = |mut v: Vec<f64>| {
        if v.is_empty() {
            return 0.0;
        }
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let p = median(misses.iter().flatten().map(|m| m.0).collect());
    let y = median(misses.iter().flatten().map(|m| m.1).collect());
    ((NOISE_FACTOR * p).max(MIN_POSITION_M), (NOISE_FACTOR * y).max(MIN_YAW_RAD))
}

/// How far a miss is over its limits (the larger of the two ratios; above 1 is an outlier).
fn severity(miss: Option<(f64, f64)>, (max_p, max_y): (f64, f64)) -> f64 {
    miss.map_or(0.0, |(p, y)| (p / max_p).max(y / max_y))
}

fn judge(miss: Option<(f64, f64)>, (max_p, max_y): (f64, f64)) -> Verdict {
    match miss {
        // A lone sample has nothing to be compared with: kept.
        None => Verdict::Keep,
        Some((p, _)) if p > max_p => Verdict::Position,
        Some((_, y)) if y > max_y => Verdict::Heading,
        Some(_) => Verdict::Keep,
    }
}

/// An angle wrapped to (−π, π].
fn wrap(a: f64) -> f64 {
    let w = a.rem_euclid(std::f64::consts::TAU);
    if w > std::f64::consts::PI { w - std::f64::consts::TAU } else { w }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::test_util::gauss;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Lanes 18 mm apart joined by U-turns of 9 mm radius, driven at 0.2 m/s, sampled at
    /// `rate_hz`, with `noise_m` of position noise, 3 cm jumps on every 97th sample and a
    /// flipped heading on every 211th. Returns the track and which samples were spoilt.
    fn lanes(rate_hz: f64, noise_m: f64, seed: u64) -> (Vec<TrackSample>, Vec<bool>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (lane_m, r) = (0.1, 0.009);
        let turn = std::f64::consts::PI * r;
        let period = 2.0 * (lane_m + turn);
        let n = (4.0 * period / 0.2 * rate_hz) as usize;
        let mut track = Vec::with_capacity(n);
        let mut bad = vec![false; n];
        for (i, b) in bad.iter_mut().enumerate() {
            let t = i as f64 / rate_hz;
            let s = (0.2 * t) % period;
            let lap = ((0.2 * t) / period).floor();
            let y0 = lap * 4.0 * r;
            let (x, y, yaw) = if s < lane_m {
                (s, y0, 0.0)
            } else if s < lane_m + turn {
                let a = (s - lane_m) / r;
                (lane_m + r * a.sin(), y0 + r - r * a.cos(), a)
            } else if s < 2.0 * lane_m + turn {
                (lane_m - (s - lane_m - turn), y0 + 2.0 * r, std::f64::consts::PI)
            } else {
                let a = (s - 2.0 * lane_m - turn) / r;
                (-r * a.sin(), y0 + 3.0 * r - r * a.cos(), std::f64::consts::PI - a)
            };
            let mut p = TrackSample {
                t_s: t,
                x_m: x + noise_m * gauss(&mut rng),
                y_m: y + noise_m * gauss(&mut rng),
                yaw_rad: wrap(yaw + 0.002 * gauss(&mut rng)),
            };
            if i % 97 == 50 {
                let a = rng.random::<f64>() * std::f64::consts::TAU;
                (p.x_m, p.y_m) = (p.x_m + 0.03 * a.cos(), p.y_m + 0.03 * a.sin());
                *b = true;
            } else if i % 211 == 100 {
                p.yaw_rad = wrap(p.yaw_rad + std::f64::consts::PI);
                *b = true;
            }
            track.push(p);
        }
        (track, bad)
    }

    #[test]
    fn finds_the_jumps_and_flips_and_keeps_the_u_turns() {
        // At the mocap rate and at the frame rate, noisy and exact: every spoilt sample found,
        // every good one kept (U-turns and the track's ends included).
        for (rate_hz, noise_m) in [(200.0, 4e-4), (60.0, 4e-4), (200.0, 0.0), (60.0, 0.0)] {
            let (track, bad) = lanes(rate_hz, noise_m, 11);
            let v = LocalMotion::default().verdicts(&track).unwrap();
            let wrong: Vec<usize> = (0..track.len()).filter(|&i| v[i].kept() == bad[i]).collect();
            assert!(wrong.is_empty(), "{rate_hz} Hz, noise {noise_m}: wrong verdicts at {wrong:?}");
            let flips = (0..track.len()).filter(|&i| i % 97 != 50 && i % 211 == 100).count();
            assert_eq!(v.iter().filter(|v| **v == Verdict::Heading).count(), flips);
        }
    }

    #[test]
    fn the_papers_window_mean_drops_good_poses_where_this_keeps_them() {
        // The same exact 60 Hz track through the paper's test: it drops good samples at the
        // ends and in the U-turns, which the local-motion test keeps (above).
        let (track, bad) = lanes(60.0, 0.0, 11);
        let xy: Vec<[f64; 2]> = track.iter().map(|s| [s.x_m, s.y_m]).collect();
        let keep = super::super::remove_outliers_xy(&xy, &super::super::OutlierConfig::paper()).unwrap();
        let good_dropped = (0..track.len()).filter(|&i| !bad[i] && !keep[i]).count();
        assert!(good_dropped > 10, "the window mean dropped only {good_dropped} good samples");
    }

    #[test]
    fn a_dropout_ends_the_track_and_a_flip_beside_a_flip_is_still_found() {
        // The lane track at 200 Hz, exact, with a 0.5 s dropout: the samples at
        // its edges are not fitted through the far side. Two adjacent flipped headings are both
        // found (each is the other's neighbour).
        let (track, _) = lanes(200.0, 0.0, 3);
        let mut cut: Vec<TrackSample> =
            track.iter().copied().filter(|s| !(0.4..0.9).contains(&s.t_s)).collect();
        let v = LocalMotion::default().verdicts(&cut).unwrap();
        let spoilt = |i: usize| {
            let k = track.iter().position(|s| s.t_s == cut[i].t_s).unwrap();
            k % 97 == 50 || k % 211 == 100
        };
        let wrong: Vec<usize> = (0..cut.len()).filter(|&i| v[i].kept() == spoilt(i)).collect();
        assert!(wrong.is_empty(), "wrong verdicts at {wrong:?}");
        for i in [300, 301] {
            cut[i].yaw_rad = wrap(cut[i].yaw_rad + std::f64::consts::PI);
        }
        let v = LocalMotion::default().verdicts(&cut).unwrap();
        assert_eq!((v[300], v[301]), (Verdict::Heading, Verdict::Heading));
        assert!(v[299].kept() && v[302].kept());
    }

    #[test]
    fn bad_input_is_named_and_non_finite_samples_are_dropped() {
        let s = |t_s: f64, x_m: f64| TrackSample { t_s, x_m, y_m: 0.0, yaw_rad: 0.0 };
        let e = LocalMotion::default().verdicts(&[s(0.0, 0.0), s(0.0, 0.0)]).unwrap_err();
        assert!(
            matches!(e, LocalizeError::InvalidParameter { ref field, .. } if field == "outliers.t_s"),
            "{e}"
        );
        let e = LocalMotion { half_window_s: 0.0 }.verdicts(&[]).unwrap_err();
        assert!(
            matches!(e, LocalizeError::InvalidParameter { ref field, .. } if field == "outliers.half_window_s")
        );
        let track: Vec<TrackSample> = (0..20).map(|i| s(f64::from(i) / 60.0, f64::from(i) * 0.003)).collect();
        let mut spoilt = track.clone();
        spoilt[7].x_m = f64::NAN;
        let v = LocalMotion::default().verdicts(&spoilt).unwrap();
        assert_eq!(v.iter().filter(|v| !v.kept()).count(), 1);
        assert_eq!(v[7], Verdict::Position);
        assert_eq!(LocalMotion::default().verdicts(&track[..1]).unwrap(), vec![Verdict::Keep]);
        assert!(LocalMotion::default().verdicts(&[]).unwrap().is_empty());
    }
}
