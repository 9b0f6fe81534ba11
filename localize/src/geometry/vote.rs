//! Pose voting (beyond the paper, after Micro-GPS, Zhang et al., ICRA 2019): every candidate
//! match votes for the camera poses that explain it, and the matches of the most-voted pose
//! go on to RANSAC, in place of the paper's mode filter ([`super::mode_of_matches`]).
//!
//! A match pairs a frame keypoint at camera-frame position `c` with a map point at world
//! position `w`; a pose (yaw `θ`, position `t`) explains it when `w = t + R(θ) c`. Micro-GPS
//! reads `θ` off the keypoints' orientations, so each match votes once. koala's maps keep no
//! keypoint orientation (SEG's blob axes and CenSure have none to keep), so a match votes once
//! for every yaw bin `θ_k`, at `t = w − R(θ_k) c`: the circle of poses it is consistent with,
//! sampled. The right matches of a frame put their votes for the right yaw bin into one small
//! cell of positions (a keypoint at most 3 cm from the image centre moves by at most 1.3 mm
//! across a 5° bin); wrong matches scatter theirs over the map. The peak is the 2 × 2 block of
//! cells of one yaw bin with the most votes; the matches voting inside 1.5 cells of its votes'
//! mean at that yaw are kept.
//!
//! Where the mode filter keeps every match whose map point lies within a footprint diagonal of
//! the densest map location, voting also asks the matches to agree on where the camera is, so
//! a crowd of wrong matches around one map location (a patch of floor that resembles many
//! others) does not outvote a smaller set of matches that agree on one pose. The runner-up
//! (the best peak of a yaw more than two bins away) measures how clear the winner is.

use serde::{Deserialize, Serialize};

use crate::error::{LocalizeError, Result};

/// Default yaw bins: 5° each.
pub const DEFAULT_YAW_BINS: usize = 72;
/// Default position cell, metres: 2 mm, so the 2 × 2 peak block spans 4 mm.
pub const DEFAULT_VOTE_CELL_M: f64 = 0.002;
/// The most yaw bins accepted (0.1° each).
pub const MAX_YAW_BINS: usize = 3600;

/// Pose-voting settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VoteConfig {
    /// Yaw bins over the full turn, in 1 ..= [`MAX_YAW_BINS`]. Default 72 (5°).
    pub yaw_bins: usize,
    /// Side of a position cell, metres, finite and > 0. Default 0.002.
    pub cell_m: f64,
}

impl Default for VoteConfig {
    fn default() -> Self {
        Self { yaw_bins: DEFAULT_YAW_BINS, cell_m: DEFAULT_VOTE_CELL_M }
    }
}

impl VoteConfig {
    /// Whether these are the default settings.
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// Checks the ranges; errors name `vote.yaw_bins` or `vote.cell_m`.
    pub fn validate(&self) -> Result<()> {
        if self.yaw_bins == 0 || self.yaw_bins > MAX_YAW_BINS {
            return Err(LocalizeError::invalid(
                "vote.yaw_bins",
                format!("{} is not in 1..={MAX_YAW_BINS}", self.yaw_bins),
            ));
        }
        if !(self.cell_m.is_finite() && self.cell_m > 0.0) {
            return Err(LocalizeError::invalid(
                "vote.cell_m",
                format!("{} is not finite and > 0", self.cell_m),
            ));
        }
        Ok(())
    }
}

/// The most-voted pose and the matches that voted for it. The yaw is a bin's (within a bin or
/// so of the truth: neighbouring bins collect nearly the same votes); RANSAC on the kept
/// matches fits the pose.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VoteResult {
    /// The peak's yaw bin centre, radians in [0, 2π).
    pub yaw_rad: f64,
    /// The mean position of the peak block's votes, metres.
    pub position_m: [f64; 2],
    /// Votes in the peak block.
    pub votes: usize,
    /// Votes in the best block of a yaw more than two bins from the peak's (0 when there is
    /// none).
    pub runner_up_votes: usize,
    /// Indices of the matches kept, ascending.
    pub kept: Vec<usize>,
}

/// Vote counts by block key, for one yaw bin at a time: open addressing with a multiplicative
/// hash, cleared between bins by a generation stamp instead of a pass over the table.
struct BlockCounts {
    /// (key, count, generation) of every slot, together so a probe touches one cache line.
    slots: Vec<(u64, u32, u32)>,
    generation: u32,
    mask: usize,
}

impl BlockCounts {
    /// A table for `inserts` keys a bin (kept at most half full).
    fn new(inserts: usize) -> Self {
        let size = (2 * inserts).next_power_of_two().max(16);
        Self { slots: vec![(0, 0, 0); size], generation: 0, mask: size - 1 }
    }

    /// Starts the next bin's counts.
    fn clear(&mut self) {
        self.generation += 1;
    }

    /// Adds a vote to `key`'s block; returns its count.
    #[inline]
    fn add(&mut self, key: u64) -> u32 {
        let mut at = (key.wrapping_mul(0x9e37_79b9_7f4a_7c15) >> 20) as usize & self.mask;
        loop {
            let slot = &mut self.slots[at];
            if slot.2 != self.generation {
                *slot = (key, 1, self.generation);
                return 1;
            }
            if slot.0 == key {
                slot.1 += 1;
                return slot.1;
            }
            at = (at + 1) & self.mask;
        }
    }
}

/// `v.floor() as i64` without a libm call (the baseline x86-64 target has no rounding
/// instruction): a truncation, one lower for negative non-integers. Saturates as `as` does.
#[inline]
fn floor_i64(v: f64) -> i64 {
    let t = v as i64;
    if (t as f64) > v { t - 1 } else { t }
}

/// A cell's key, ordered as `(x, y)`: each coordinate offset into `u32`.
#[inline]
fn key(x: i64, y: i64) -> u64 {
    let u = |v: i64| (v.clamp(i64::from(i32::MIN), i64::from(i32::MAX)) - i64::from(i32::MIN)) as u64;
    (u(x) << 32) | u(y)
}

/// The cell of a key.
fn cell_of(key: u64) -> (i64, i64) {
    ((key >> 32) as i64 + i64::from(i32::MIN), (key & 0xffff_ffff) as i64 + i64::from(i32::MIN))
}

/// The camera position the match `(c, w)` implies at yaw `(cos, sin)`.
#[inline]
fn implied(c: [f64; 2], w: [f64; 2], (cos, sin): (f64, f64)) -> [f64; 2] {
    [w[0] - (cos * c[0] - sin * c[1]), w[1] - (sin * c[0] + cos * c[1])]
}

/// Votes over the candidate matches `in_camera[i] → in_world[i]` (see the module docs).
/// `None` when no match has finite positions. Errors: invalid `cfg`, slices of different
/// lengths.
pub fn vote_matches(
    in_camera: &[[f64; 2]],
    in_world: &[[f64; 2]],
    cfg: &VoteConfig,
) -> Result<Option<VoteResult>> {
    cfg.validate()?;
    if in_camera.len() != in_world.len() {
        return Err(LocalizeError::shape("vote.in_world", in_camera.len(), in_world.len()));
    }
    let finite = |p: &[f64; 2]| p[0].is_finite() && p[1].is_finite();
    let usable: Vec<usize> =
        (0..in_camera.len()).filter(|&i| finite(&in_camera[i]) && finite(&in_world[i])).collect();
    if usable.is_empty() {
        return Ok(None);
    }
    let k = cfg.yaw_bins;
    let yaw = |b: usize| (b as f64 + 0.5) * std::f64::consts::TAU / k as f64;
    let cell = |v: f64| floor_i64(v / cfg.cell_m);
    // Each vote counts in the four 2 × 2 blocks that hold its cell, keyed by their lower-left
    // cells; a bin's best block has the most votes, ties to the lower key.
    let mut counts = BlockCounts::new(4 * usable.len());
    // (votes, lower-left cell) of every yaw bin's best block.
    let mut per_bin: Vec<(usize, (i64, i64))> = Vec::with_capacity(k);
    for b in 0..k {
        let (sin, cos) = yaw(b).sin_cos();
        counts.clear();
        let mut best = (0u32, u64::MAX);
        for &i in &usable {
            let t = implied(in_camera[i], in_world[i], (cos, sin));
            let (x, y) = (cell(t[0]), cell(t[1]));
            for (dx, dy) in [(0, 0), (-1, 0), (0, -1), (-1, -1)] {
                let k = key(x + dx, y + dy);
                let n = counts.add(k);
                if n > best.0 || (n == best.0 && k < best.1) {
                    best = (n, k);
                }
            }
        }
        per_bin.push((best.0 as usize, cell_of(best.1)));
    }
    // The peak: most votes, ties to the lower bin (then the lower cell, within the bin).
    let (peak_bin, &(votes, corner)) = per_bin
        .iter()
        .enumerate()
        .fold((0, &per_bin[0]), |best, (b, v)| if v.0 > best.1.0 { (b, v) } else { best });
    let circular = |a: usize, b: usize| {
        let d = a.abs_diff(b);
        d.min(k - d)
    };
    let runner_up_votes = per_bin
        .iter()
        .enumerate()
        .filter(|&(b, _)| circular(b, peak_bin) > 2)
        .map(|(_, v)| v.0)
        .max()
        .unwrap_or(0);
    let yaw_rad = yaw(peak_bin);
    let rot = yaw_rad.sin_cos();
    let rot = (rot.1, rot.0);
    let in_block = |t: [f64; 2]| {
        let (x, y) = (cell(t[0]), cell(t[1]));
        (x == corner.0 || x == corner.0 + 1) && (y == corner.1 || y == corner.1 + 1)
    };
    let (mut sum, mut n) = ([0.0f64; 2], 0usize);
    for &i in &usable {
        let t = implied(in_camera[i], in_world[i], rot);
        if in_block(t) {
            sum = [sum[0] + t[0], sum[1] + t[1]];
            n += 1;
        }
    }
    let position_m = [sum[0] / n as f64, sum[1] / n as f64];
    let r2 = (1.5 * cfg.cell_m).powi(2);
    let kept = usable
        .iter()
        .copied()
        .filter(|&i| {
            let t = implied(in_camera[i], in_world[i], rot);
            (t[0] - position_m[0]).powi(2) + (t[1] - position_m[1]).powi(2) <= r2
        })
        .collect();
    Ok(Some(VoteResult { yaw_rad, position_m, votes, runner_up_votes, kept }))
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::geometry::{ModeConfig, mode_of_matches};

    /// `right` matches of a camera at `pose` (yaw, x, y) from keypoints over the footprint, with
    /// 0.3 mm of map noise, and `wrong` matches: a crowd of `crowd` of them around one map
    /// location half a metre away (a look-alike patch of floor), the rest over 12 × 12 m.
    fn matches(
        pose: [f64; 3],
        right: usize,
        crowd: usize,
        wrong: usize,
        seed: u64,
    ) -> (Vec<[f64; 2]>, Vec<[f64; 2]>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (s, c) = pose[0].sin_cos();
        let mut cam = Vec::new();
        let mut world = Vec::new();
        for _ in 0..right {
            let p = [(rng.random::<f64>() - 0.5) * 0.0495, (rng.random::<f64>() - 0.5) * 0.028];
            cam.push(p);
            world.push([
                pose[1] + c * p[0] - s * p[1] + (rng.random::<f64>() - 0.5) * 6e-4,
                pose[2] + s * p[0] + c * p[1] + (rng.random::<f64>() - 0.5) * 6e-4,
            ]);
        }
        for i in 0..crowd + wrong {
            cam.push([(rng.random::<f64>() - 0.5) * 0.0495, (rng.random::<f64>() - 0.5) * 0.028]);
            if i < crowd {
                world
                    .push([pose[1] + 0.5 + rng.random::<f64>() * 0.03, pose[2] + rng.random::<f64>() * 0.03]);
            } else {
                world.push([rng.random::<f64>() * 12.0, rng.random::<f64>() * 12.0]);
            }
        }
        (cam, world)
    }

    #[test]
    fn the_right_pose_wins_and_keeps_its_matches() {
        for (seed, pose) in [(1, [0.3, 5.0, 4.0]), (2, [3.0, 0.2, 11.0]), (3, [6.2, 7.7, 0.1])] {
            let (cam, world) = matches(pose, 25, 0, 400, seed);
            let v = vote_matches(&cam, &world, &VoteConfig::default()).unwrap().unwrap();
            let kept_right = v.kept.iter().filter(|&&i| i < 25).count();
            assert!(kept_right >= 23, "seed {seed}: {kept_right} of 25 right matches kept ({v:?})");
            assert!(v.kept.len() <= kept_right + 2, "seed {seed}: {} wrong kept", v.kept.len() - kept_right);
            // Neighbouring bins collect nearly the same votes (a keypoint near the image centre
            // moves little across a bin), so the peak's yaw is within a bin of the truth; RANSAC
            // then fits the pose on the matches kept.
            let dyaw = (v.yaw_rad - pose[0]).rem_euclid(std::f64::consts::TAU);
            assert!(
                dyaw.min(std::f64::consts::TAU - dyaw) <= 7.6f64.to_radians(),
                "seed {seed}: yaw {}",
                v.yaw_rad
            );
            assert!((v.position_m[0] - pose[1]).hypot(v.position_m[1] - pose[2]) < 3e-3, "{v:?}");
            assert!(v.votes >= 23 && v.runner_up_votes < v.votes / 2, "{v:?}");
        }
    }

    #[test]
    fn a_crowd_around_one_map_location_outvotes_the_mode_filter_not_voting() {
        // 40 wrong matches whose map points crowd within 3 cm of one another, against 15 right
        // ones: the mode filter takes the crowd, voting takes the pose the right ones share.
        let pose = [1.0, 6.0, 6.0];
        let (cam, world) = matches(pose, 15, 40, 200, 7);
        let mode = mode_of_matches(&world, &ModeConfig::default()).unwrap().unwrap();
        assert!(mode.kept.iter().filter(|&&i| i < 15).count() == 0, "the mode filter should pick the crowd");
        let v = vote_matches(&cam, &world, &VoteConfig::default()).unwrap().unwrap();
        assert!(v.kept.iter().filter(|&&i| i < 15).count() >= 14, "{v:?}");
        assert!(v.kept.iter().all(|i| !(15..55).contains(i)), "no crowd member kept: {v:?}");
    }

    #[test]
    fn the_cheap_floor_is_floor() {
        for v in [
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            -1.5,
            2.999_999,
            -2.000_001,
            1e15 + 0.5,
            -1e15 - 0.5,
            4e18,
            -4e18,
        ] {
            assert_eq!(floor_i64(v), v.floor() as i64, "{v}");
        }
    }

    #[test]
    fn the_same_votes_in_any_order_and_bad_input_is_named() {
        let (cam, world) = matches([2.0, 3.0, 3.0], 20, 0, 100, 11);
        let a = vote_matches(&cam, &world, &VoteConfig::default()).unwrap().unwrap();
        let mut order: Vec<usize> = (0..cam.len()).collect();
        order.reverse();
        let cam2: Vec<_> = order.iter().map(|&i| cam[i]).collect();
        let world2: Vec<_> = order.iter().map(|&i| world[i]).collect();
        let b = vote_matches(&cam2, &world2, &VoteConfig::default()).unwrap().unwrap();
        let mut back: Vec<usize> = b.kept.iter().map(|&i| order[i]).collect();
        back.sort_unstable();
        assert_eq!((a.kept.clone(), a.votes, a.yaw_rad), (back, b.votes, b.yaw_rad));
        assert_eq!(vote_matches(&[], &[], &VoteConfig::default()).unwrap(), None);
        assert_eq!(vote_matches(&[[f64::NAN, 0.0]], &[[0.0, 0.0]], &VoteConfig::default()).unwrap(), None);
        let e = vote_matches(&cam, &world[1..], &VoteConfig::default()).unwrap_err().to_string();
        assert!(e.contains("vote.in_world"), "{e}");
        for (cfg, field) in [
            (VoteConfig { yaw_bins: 0, ..VoteConfig::default() }, "vote.yaw_bins"),
            (VoteConfig { cell_m: 0.0, ..VoteConfig::default() }, "vote.cell_m"),
            (VoteConfig { cell_m: f64::NAN, ..VoteConfig::default() }, "vote.cell_m"),
        ] {
            let e = cfg.validate().unwrap_err().to_string();
            assert!(e.contains(field), "{e}");
        }
    }
}
