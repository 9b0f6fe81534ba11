//! Clustering and merging of world keypoints (paper, Map Creation).

use serde::{Deserialize, Serialize};

use super::grid::{Grid2, dist2};
use crate::error::{LocalizeError, Result};

/// The paper's candidate radius around a keypoint: 0.5 cm.
pub const PAPER_CLUSTER_RADIUS_M: f64 = 0.005;
/// The paper's cosine-distance limit between a candidate and the seed keypoint.
pub const PAPER_MAX_COSINE_DISTANCE: f64 = 0.1;
/// The paper's minimum cluster size (seed included).
pub const PAPER_MIN_CLUSTER_MEMBERS: usize = 4;

/// Clustering settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClusterConfig {
    /// Candidate radius around the seed keypoint, metres, > 0 (inclusive). Default 0.005.
    pub radius_m: f64,
    /// A candidate joins when its cosine distance to the seed is below this (exclusive),
    /// in [0, 2]. Default 0.1.
    pub max_cosine_distance: f64,
    /// Smallest cluster, keypoints including the seed, ≥ 2. Default 4.
    pub min_members: usize,
}

impl Default for ClusterConfig {
    fn default() -> Self {
        Self {
            radius_m: PAPER_CLUSTER_RADIUS_M,
            max_cosine_distance: PAPER_MAX_COSINE_DISTANCE,
            min_members: PAPER_MIN_CLUSTER_MEMBERS,
        }
    }
}

impl ClusterConfig {
    /// Checks the ranges; errors name `cluster.<field>`.
    pub fn validate(&self) -> Result<()> {
        if !(self.radius_m.is_finite() && self.radius_m > 0.0) {
            return Err(LocalizeError::invalid(
                "cluster.radius_m",
                format!("{} is not finite and > 0", self.radius_m),
            ));
        }
        if !(0.0..=2.0).contains(&self.max_cosine_distance) {
            return Err(LocalizeError::invalid(
                "cluster.max_cosine_distance",
                format!("{} is outside [0, 2]", self.max_cosine_distance),
            ));
        }
        if self.min_members < 2 {
            return Err(LocalizeError::invalid("cluster.min_members", format!("{} < 2", self.min_members)));
        }
        Ok(())
    }
}

/// World keypoints to cluster: parallel arrays, one entry per keypoint.
#[derive(Clone, Copy, Debug)]
pub struct WorldKeypoints<'a> {
    /// Keypoint positions in the world frame, metres.
    pub positions_in_world_m: &'a [[f64; 2]],
    /// The frame (image) each keypoint comes from.
    pub frame_ids: &'a [u32],
    /// Descriptors, `len × dim` floats, row-major (any scale: cosine distance ignores it).
    pub descriptors: &'a [f32],
    /// Descriptor dimension.
    pub dim: usize,
}

impl WorldKeypoints<'_> {
    fn len(&self) -> usize {
        self.positions_in_world_m.len()
    }

    fn check(&self) -> Result<()> {
        let n = self.len();
        if self.frame_ids.len() != n {
            return Err(LocalizeError::shape("frame_ids.len", n, self.frame_ids.len()));
        }
        if self.dim == 0 {
            return Err(LocalizeError::invalid("descriptors.dim", "0 is not a dimension"));
        }
        if self.descriptors.len() != n * self.dim {
            return Err(LocalizeError::shape("descriptors.len", n * self.dim, self.descriptors.len()));
        }
        Ok(())
    }

    fn row(&self, i: usize) -> &[f32] {
        &self.descriptors[i * self.dim..(i + 1) * self.dim]
    }
}

/// One cluster: member keypoint indices, the seed first, then the others in ascending order.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Cluster {
    /// Indices into the input keypoints; `members[0]` is the seed.
    pub members: Vec<u32>,
}

/// A merged cluster: one map keypoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MergedKeypoint {
    /// Mean member position in the world frame, metres.
    pub position_in_world_m: [f64; 2],
    /// Mean of the L2-normalised member descriptors, L2-normalised again.
    pub descriptor: Vec<f32>,
    /// Number of members.
    pub member_count: u32,
    /// RMS distance of the members to the mean position, metres.
    pub spread_m: f64,
}

/// Clusters world keypoints as the paper does (a simplified DBSCAN without transitive expansion).
///
/// Keypoints are visited in input order. An unlabelled keypoint `i` becomes a seed: its
/// candidates are the unlabelled keypoints within `radius_m` (inclusive) that come from another
/// frame. A candidate is accepted when its cosine distance *to the seed* is below
/// `max_cosine_distance`; among accepted candidates from the same frame only the one closest to
/// the seed in descriptor space is kept (ties: lower index), so a cluster holds at most one
/// keypoint per frame. If the seed plus the kept candidates number at least `min_members`, they
/// form a cluster and are labelled; otherwise nothing is labelled and the seed may still join a
/// later seed's cluster. Keypoints with a non-finite position or a zero descriptor never join.
///
/// The output is deterministic: clusters in seed order.
pub fn cluster_keypoints(kps: &WorldKeypoints<'_>, cfg: &ClusterConfig) -> Result<Vec<Cluster>> {
    cfg.validate()?;
    kps.check()?;
    let n = kps.len();
    let norms: Vec<f32> = (0..n).map(|i| kps.row(i).iter().map(|v| v * v).sum::<f32>().sqrt()).collect();
    let usable: Vec<bool> = (0..n)
        .map(|i| {
            let p = kps.positions_in_world_m[i];
            p[0].is_finite() && p[1].is_finite() && norms[i].is_finite() && norms[i] > 0.0
        })
        .collect();
    let grid = Grid2::new(kps.positions_in_world_m, cfg.radius_m);
    let r2 = cfg.radius_m * cfg.radius_m;
    let mut labelled = vec![false; n];
    let mut clusters = Vec::new();
    // (frame, cosine distance, index) of accepted candidates.
    let mut accepted: Vec<(u32, f64, u32)> = Vec::new();
    for seed in 0..n {
        if labelled[seed] || !usable[seed] {
            continue;
        }
        let p = kps.positions_in_world_m[seed];
        let frame = kps.frame_ids[seed];
        let seed_row = kps.row(seed);
        accepted.clear();
        grid.for_each_candidate(p, |j| {
            let ju = j as usize;
            if ju == seed || labelled[ju] || !usable[ju] || kps.frame_ids[ju] == frame {
                return;
            }
            if dist2(kps.positions_in_world_m[ju], p) > r2 {
                return;
            }
            let d = cosine_distance(seed_row, kps.row(ju), norms[seed], norms[ju]);
            if d < cfg.max_cosine_distance {
                accepted.push((kps.frame_ids[ju], d, j));
            }
        });
        accepted.sort_unstable_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)).then(a.2.cmp(&b.2)));
        accepted.dedup_by_key(|a| a.0);
        if accepted.len() + 1 < cfg.min_members {
            continue;
        }
        let mut members: Vec<u32> = accepted.iter().map(|a| a.2).collect();
        members.sort_unstable();
        members.insert(0, seed as u32);
        for &m in &members {
            labelled[m as usize] = true;
        }
        clusters.push(Cluster { members });
    }
    Ok(clusters)
}

/// Merges each cluster into one map keypoint (mean position, re-normalised mean descriptor,
/// member count, RMS spread). Sums run in member order, so the result is deterministic.
pub fn merge_clusters(kps: &WorldKeypoints<'_>, clusters: &[Cluster]) -> Result<Vec<MergedKeypoint>> {
    kps.check()?;
    let n = kps.len();
    clusters
        .iter()
        .map(|c| {
            if c.members.is_empty() {
                return Err(LocalizeError::invalid("clusters.members", "empty cluster"));
            }
            if let Some(&bad) = c.members.iter().find(|&&m| m as usize >= n) {
                return Err(LocalizeError::shape("clusters.members index bound", n, bad as usize));
            }
            let m = c.members.len() as f64;
            let (mut mx, mut my) = (0.0, 0.0);
            let mut desc = vec![0.0f64; kps.dim];
            for &i in &c.members {
                let p = kps.positions_in_world_m[i as usize];
                mx += p[0];
                my += p[1];
                let row = kps.row(i as usize);
                let norm = row.iter().map(|v| (*v as f64) * (*v as f64)).sum::<f64>().sqrt();
                if norm > 0.0 {
                    for (d, v) in desc.iter_mut().zip(row) {
                        *d += *v as f64 / norm;
                    }
                }
            }
            mx /= m;
            my /= m;
            let var =
                c.members.iter().map(|&i| dist2(kps.positions_in_world_m[i as usize], [mx, my])).sum::<f64>()
                    / m;
            let norm = desc.iter().map(|v| v * v).sum::<f64>().sqrt();
            let descriptor = desc.iter().map(|v| if norm > 0.0 { (v / norm) as f32 } else { 0.0 }).collect();
            Ok(MergedKeypoint {
                position_in_world_m: [mx, my],
                descriptor,
                member_count: c.members.len() as u32,
                spread_m: var.sqrt(),
            })
        })
        .collect()
}

/// Cosine distance 1 − a·b / (|a| |b|), computed in f64 from f32 rows.
fn cosine_distance(a: &[f32], b: &[f32], norm_a: f32, norm_b: f32) -> f64 {
    let dot: f64 = a.iter().zip(b).map(|(x, y)| *x as f64 * *y as f64).sum();
    1.0 - dot / (norm_a as f64 * norm_b as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::test_util::gauss;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    const DIM: usize = 30;

    fn unit(v: Vec<f64>) -> Vec<f64> {
        let n = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        v.into_iter().map(|x| x / n).collect()
    }

    struct Scene {
        pos: Vec<[f64; 2]>,
        frames: Vec<u32>,
        desc: Vec<f32>,
        /// Granule id per keypoint, or None for clutter.
        truth: Vec<Option<usize>>,
        /// Observations per granule.
        counts: Vec<usize>,
    }

    /// 200 granules on a 1×1 m square, each seen in 3–8 frames with 0.5 mm position noise and
    /// descriptor noise (cosine distance ~0.02 to the true one), plus 600 clutter keypoints.
    fn scene(seed: u64) -> Scene {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut s = Scene { pos: vec![], frames: vec![], desc: vec![], truth: vec![], counts: vec![] };
        let mut obs = Vec::new();
        for g in 0..200 {
            // Granules on a jittered 14×14 lattice 7 cm apart, so they do not overlap.
            let c = [(g % 15) as f64 * 0.07, (g / 15) as f64 * 0.07];
            let d0 = unit((0..DIM).map(|_| gauss(&mut rng)).collect());
            let k = rng.random_range(3..=8usize);
            s.counts.push(k);
            let mut frames: Vec<u32> = Vec::new();
            while frames.len() < k {
                let f = rng.random_range(0..10_000u32);
                if !frames.contains(&f) {
                    frames.push(f);
                }
            }
            for f in frames {
                let p = [c[0] + gauss(&mut rng) * 5e-4, c[1] + gauss(&mut rng) * 5e-4];
                let d: Vec<f64> = d0.iter().map(|x| x + gauss(&mut rng) * 0.035).collect();
                obs.push((p, f, unit(d), Some(g)));
            }
        }
        for _ in 0..600 {
            let p = [rng.random::<f64>() * 1.0, rng.random::<f64>() * 1.0];
            let d = unit((0..DIM).map(|_| gauss(&mut rng)).collect());
            obs.push((p, rng.random_range(0..10_000u32), d, None));
        }
        // Shuffle deterministically so seeds are not always granule members.
        for i in (1..obs.len()).rev() {
            let j = rng.random_range(0..=i);
            obs.swap(i, j);
        }
        for (p, f, d, t) in obs {
            s.pos.push(p);
            s.frames.push(f);
            s.desc.extend(d.iter().map(|x| *x as f32));
            s.truth.push(t);
        }
        s
    }

    fn kps(s: &Scene) -> WorldKeypoints<'_> {
        WorldKeypoints { positions_in_world_m: &s.pos, frame_ids: &s.frames, descriptors: &s.desc, dim: DIM }
    }

    #[test]
    fn recovers_the_granules_that_were_seen_often_enough() {
        let s = scene(11);
        let clusters = cluster_keypoints(&kps(&s), &ClusterConfig::default()).unwrap();
        let expected = s.counts.iter().filter(|&&c| c >= 4).count();
        // Every cluster is pure (one granule, no clutter).
        let mut found = vec![0usize; s.counts.len()];
        for c in &clusters {
            let g = s.truth[c.members[0] as usize].expect("a clutter seed made a cluster");
            for &m in &c.members {
                assert_eq!(s.truth[m as usize], Some(g), "impure cluster");
            }
            found[g] += 1;
            assert!(c.members.len() >= 4);
        }
        assert!(found.iter().all(|&f| f <= 1), "a granule split into two clusters");
        assert_eq!(clusters.len(), expected, "expected one cluster per granule seen ≥ 4 times");
        // Members: each granule's cluster holds all of its observations.
        let total: usize = clusters.iter().map(|c| c.members.len()).sum();
        let want: usize = s.counts.iter().filter(|&&c| c >= 4).sum();
        assert_eq!(total, want);
        let merged = merge_clusters(&kps(&s), &clusters).unwrap();
        for m in &merged {
            assert!(m.spread_m < 1.5e-3, "spread {}", m.spread_m);
            let norm: f32 = m.descriptor.iter().map(|v| v * v).sum::<f32>().sqrt();
            assert!((norm - 1.0).abs() < 1e-5);
        }
    }

    #[test]
    fn keypoints_from_the_seed_frame_are_excluded_and_same_frame_keeps_closest() {
        // Four near-identical keypoints, all from frame 0: no cluster.
        let pos = vec![[0.0, 0.0], [0.001, 0.0], [0.0, 0.001], [0.001, 0.001]];
        let desc: Vec<f32> = (0..4).flat_map(|_| [1.0f32, 0.0, 0.0]).collect();
        let same = [0u32; 4];
        let k = WorldKeypoints { positions_in_world_m: &pos, frame_ids: &same, descriptors: &desc, dim: 3 };
        assert!(cluster_keypoints(&k, &ClusterConfig::default()).unwrap().is_empty());
        // Frames 0,1,1,2: frame 1 counts once, so 3 members < 4: no cluster.
        let frames = [0u32, 1, 1, 2];
        let k = WorldKeypoints { positions_in_world_m: &pos, frame_ids: &frames, descriptors: &desc, dim: 3 };
        assert!(cluster_keypoints(&k, &ClusterConfig::default()).unwrap().is_empty());
        // With min 3 the closer (in descriptor) of the frame-1 pair is taken.
        let mut desc2 = desc.clone();
        desc2[3..6].copy_from_slice(&[0.99, 0.1, 0.0]);
        let k =
            WorldKeypoints { positions_in_world_m: &pos, frame_ids: &frames, descriptors: &desc2, dim: 3 };
        let cfg = ClusterConfig { min_members: 3, ..Default::default() };
        let c = cluster_keypoints(&k, &cfg).unwrap();
        assert_eq!(c, vec![Cluster { members: vec![0, 2, 3] }]);
    }

    #[test]
    fn fewer_than_four_or_far_or_dissimilar_gives_no_cluster() {
        let pos = vec![[0.0, 0.0], [0.001, 0.0], [0.0, 0.001], [0.001, 0.001]];
        let frames = [0u32, 1, 2, 3];
        let desc: Vec<f32> = (0..4).flat_map(|_| [1.0f32, 0.0, 0.0]).collect();
        let k = WorldKeypoints { positions_in_world_m: &pos, frame_ids: &frames, descriptors: &desc, dim: 3 };
        assert_eq!(cluster_keypoints(&k, &ClusterConfig::default()).unwrap().len(), 1);
        // Three keypoints only.
        let k3 = WorldKeypoints {
            positions_in_world_m: &pos[..3],
            frame_ids: &frames[..3],
            descriptors: &desc[..9],
            dim: 3,
        };
        assert!(cluster_keypoints(&k3, &ClusterConfig::default()).unwrap().is_empty());
        // One member 2 cm away.
        let mut far = pos.clone();
        far[3] = [0.02, 0.0];
        let k = WorldKeypoints { positions_in_world_m: &far, frame_ids: &frames, descriptors: &desc, dim: 3 };
        assert!(cluster_keypoints(&k, &ClusterConfig::default()).unwrap().is_empty());
        // One member at cosine distance 0.2.
        let mut dis = desc.clone();
        dis[9..12].copy_from_slice(&[0.8, 0.6, 0.0]);
        let k = WorldKeypoints { positions_in_world_m: &pos, frame_ids: &frames, descriptors: &dis, dim: 3 };
        assert!(cluster_keypoints(&k, &ClusterConfig::default()).unwrap().is_empty());
    }

    #[test]
    fn merge_means_and_spread() {
        let pos = vec![[0.0, 0.0], [0.002, 0.0], [0.0, 0.002], [0.002, 0.002]];
        let frames = [0u32, 1, 2, 3];
        let desc: Vec<f32> = vec![2.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0];
        let k = WorldKeypoints { positions_in_world_m: &pos, frame_ids: &frames, descriptors: &desc, dim: 2 };
        let m = merge_clusters(&k, &[Cluster { members: vec![0, 1, 2, 3] }]).unwrap();
        assert!((m[0].position_in_world_m[0] - 0.001).abs() < 1e-15);
        assert!((m[0].spread_m - 2f64.sqrt() * 0.001).abs() < 1e-12);
        assert_eq!(m[0].descriptor, vec![1.0, 0.0]);
        assert_eq!(m[0].member_count, 4);
        assert!(merge_clusters(&k, &[Cluster { members: vec![9] }]).is_err());
    }

    #[test]
    fn shape_errors_are_reported() {
        let pos = vec![[0.0, 0.0]];
        let k = WorldKeypoints { positions_in_world_m: &pos, frame_ids: &[], descriptors: &[1.0], dim: 1 };
        assert!(matches!(
            cluster_keypoints(&k, &ClusterConfig::default()),
            Err(LocalizeError::ShapeMismatch { .. })
        ));
    }
}
