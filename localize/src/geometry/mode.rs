//! The mode of candidate matches: keep the matches around the densest map location
//! (paper, Position Estimation).

use serde::{Deserialize, Serialize};

use super::grid::{Grid2, dist2};
use crate::error::{LocalizeError, Result};

/// Default mode radius: the diagonal of the paper's 4.95 × 2.80 cm footprint, metres. All true
/// matches of one frame lie within one footprint, so each lies within a diagonal of any other.
pub const FOOTPRINT_DIAGONAL_M: f64 = 0.056_870_47;

/// Mode-filter settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModeConfig {
    /// Neighbourhood radius in the world, metres, > 0 (inclusive). Default 0.05687047 (the
    /// footprint diagonal).
    pub radius_m: f64,
}

impl Default for ModeConfig {
    fn default() -> Self {
        Self { radius_m: FOOTPRINT_DIAGONAL_M }
    }
}

impl ModeConfig {
    /// Checks the range; errors name `mode.radius_m`.
    pub fn validate(&self) -> Result<()> {
        if !(self.radius_m.is_finite() && self.radius_m > 0.0) {
            return Err(LocalizeError::invalid(
                "mode.radius_m",
                format!("{} is not finite and > 0", self.radius_m),
            ));
        }
        Ok(())
    }
}

/// The densest match and the matches around it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModeResult {
    /// Index of the match whose map position has the most matches within the radius.
    pub center: usize,
    /// Indices of the matches within the radius of the centre (centre included), ascending.
    pub kept: Vec<usize>,
}

/// Finds the map position (among `points_in_world_m`, the map side of each candidate match)
/// with the most matches within `radius_m` (itself included; ties: the lower index) and returns
/// it with the matches within that radius. `None` when there is no finite point.
pub fn mode_of_matches(points_in_world_m: &[[f64; 2]], cfg: &ModeConfig) -> Result<Option<ModeResult>> {
    cfg.validate()?;
    let grid = Grid2::new(points_in_world_m, cfg.radius_m);
    let r2 = cfg.radius_m * cfg.radius_m;
    let mut best: Option<(usize, usize)> = None;
    for (i, p) in points_in_world_m.iter().enumerate() {
        if !(p[0].is_finite() && p[1].is_finite()) {
            continue;
        }
        let mut count = 0usize;
        grid.for_each_candidate(*p, |j| {
            if dist2(points_in_world_m[j as usize], *p) <= r2 {
                count += 1;
            }
        });
        if best.is_none_or(|(_, c)| count > c) {
            best = Some((i, count));
        }
    }
    Ok(best.map(|(center, _)| {
        let c = points_in_world_m[center];
        let mut kept = Vec::new();
        grid.for_each_candidate(c, |j| {
            if dist2(points_in_world_m[j as usize], c) <= r2 {
                kept.push(j as usize);
            }
        });
        kept.sort_unstable();
        ModeResult { center, kept }
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn finds_the_true_footprint_among_spread_out_spurious_matches() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut pts = Vec::new();
        // 300 spurious matches spread over 12 × 12 m.
        for _ in 0..300 {
            pts.push([rng.random::<f64>() * 12.0, rng.random::<f64>() * 12.0]);
        }
        // 25 true matches in one footprint around (5, 5).
        let first_true = pts.len();
        for _ in 0..25 {
            pts.push([5.0 + (rng.random::<f64>() - 0.5) * 0.0495, 5.0 + (rng.random::<f64>() - 0.5) * 0.028]);
        }
        let r = mode_of_matches(&pts, &ModeConfig::default()).unwrap().unwrap();
        assert!(r.center >= first_true);
        let true_kept = r.kept.iter().filter(|&&i| i >= first_true).count();
        assert_eq!(true_kept, 25, "every true match lies within a diagonal of any other");
        assert!(r.kept.len() <= 27, "kept {} matches", r.kept.len());
    }

    #[test]
    fn ties_pick_the_lower_index_and_empty_gives_none() {
        let pts = [[0.0, 0.0], [1.0, 0.0], [f64::NAN, 0.0]];
        let r = mode_of_matches(&pts, &ModeConfig::default()).unwrap().unwrap();
        assert_eq!(r, ModeResult { center: 0, kept: vec![0] });
        assert!(mode_of_matches(&[], &ModeConfig::default()).unwrap().is_none());
        assert!(mode_of_matches(&pts, &ModeConfig { radius_m: 0.0 }).is_err());
    }
}
