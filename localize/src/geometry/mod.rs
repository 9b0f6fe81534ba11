//! The geometric core of KOALA: mocap outlier removal, clustering and merging of world
//! keypoints, k-nearest-neighbour search, the mode of matches, RANSAC for a rigid 2-D
//! transform, and the evaluation metrics.
//!
//! Every step follows the paper (sections Map Creation, Position Estimation, Evaluation) with
//! its values as defaults; each tunable is a plain serde struct with a `validate`.
//!
//! - [`remove_outliers`]: sliding window, drop |p − μ| > α·σ, α = 0.8. On a synthetic curved
//!   track at 0.2 m/s with 0.4 mm noise and a 3 cm jump every 20 samples it dropped 100 % of
//!   the jumps and kept 99.75 % (60 Hz) / 99.89 % (200 Hz) of the good samples (window 15):
//!   the motion along the track dominates σ. On a standing robot it keeps only about 45 %,
//!   as α < 1 implies for pure noise.
//! - [`cluster_keypoints`] / [`merge_clusters`]: candidates within 0.5 cm from other frames,
//!   cosine distance to the seed < 0.1, at least 4 members; no transitive expansion.
//! - [`BruteForceIndex`] ([`KnnIndex`]): exact cosine kNN, k = 20, parallel, thread-count
//!   independent; [`IvfIndex`]: approximate (IVF-Flat), equal to it with every list probed;
//!   [`IndexConfig`] chooses (exact up to [`AUTO_EXACT_MAX_ROWS`] rows by default).
//! - [`mode_of_matches`]: keep the matches within a footprint diagonal of the densest one.
//! - [`ransac_euclidean`]: scikit-image's `measure.ransac(…, EuclideanTransform, 3, 0.002, 100)`.
//! - [`refit_rolling_shutter`] (not in the paper): the pose refitted with the robot's velocity
//!   over the rolling shutter's readout, which the rigid fit takes for a rotation.
//! - [`Metrics`]: PSR, TSR (≤ 10 cm and ≤ 20°), mean errors and percentiles.
//!
//! ```
//! use koala_localize::geometry::{RansacConfig, ransac_euclidean};
//! use rand::SeedableRng;
//!
//! let src = [[0.0, 0.0], [0.01, 0.0], [0.0, 0.01], [0.01, 0.01]];
//! let dst: Vec<[f64; 2]> = src.iter().map(|p| [p[0] + 1.0, p[1] + 2.0]).collect();
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
//! let fit = ransac_euclidean(&src, &dst, &RansacConfig::default(), &mut rng).unwrap().unwrap();
//! assert!((fit.world_from_camera.translation.x - 1.0).abs() < 1e-12);
//! assert_eq!(fit.inlier_count, 4);
//! ```

mod cluster;
mod confidence;
mod grid;
mod index;
pub(crate) mod ivf;
pub(crate) mod knn;
mod metrics;
mod mode;
mod motion_outliers;
mod outliers;
pub(crate) mod pq4;
mod ransac;
mod shutter;
pub(crate) mod sq8;
mod vote;

pub use cluster::{
    Cluster, ClusterConfig, MergedKeypoint, PAPER_CLUSTER_RADIUS_M, PAPER_MAX_COSINE_DISTANCE,
    PAPER_MIN_CLUSTER_MEMBERS, WorldKeypoints, cluster_keypoints, merge_clusters,
};
pub use confidence::{ConfidenceCurve, ConfidencePoint, MAX_WRONG_POINTS};
pub use grid::Grid2;
pub use index::{
    AUTO_EXACT_MAX_ROWS, AUTO_NLIST_PER_SQRT_ROWS, AUTO_NPROBE, IndexConfig, MapIndex, auto_ivf_params,
};
pub(crate) use ivf::IvfParts;
pub use ivf::{DEFAULT_IVF_SEED, IvfIndex, IvfParams, KMEANS_ITERATIONS, MAX_NLIST, TRAIN_ROWS_PER_LIST};
pub use knn::{BruteForceIndex, KnnIndex, Neighbor, PAPER_KNN_K, normalize};
pub use metrics::{
    Metrics, MetricsConfig, PAPER_TSR_MAX_ANGLE_ERROR_DEG, PAPER_TSR_MAX_POSITION_ERROR_M, Percentiles,
    pose_errors,
};
pub use mode::{FOOTPRINT_DIAGONAL_M, ModeConfig, ModeResult, mode_of_matches};
pub use motion_outliers::{
    DEFAULT_HALF_WINDOW_S, LocalMotion, MIN_POSITION_M, MIN_YAW_RAD, NOISE_FACTOR, TrackSample, Verdict,
};
pub use outliers::{
    DEFAULT_OUTLIER_WINDOW, OutlierConfig, OutlierMethod, PAPER_OUTLIER_ALPHA, remove_outliers,
    remove_outliers_xy,
};
pub use pq4::{PQ4_RERANK_MIN, PQ4_RERANK_PER_K, pq4_rerank_candidates};
pub use ransac::{
    PAPER_RANSAC_MAX_TRIALS, PAPER_RANSAC_MIN_SAMPLES, PAPER_RANSAC_RESIDUAL_THRESHOLD_M, RansacConfig,
    RansacResult, fit_euclidean, ransac_euclidean,
};
pub use shutter::{ROLLING_SHUTTER_MAX_SPEED_M_S, ROLLING_SHUTTER_MIN_POINTS, refit_rolling_shutter};
pub use sq8::{Codes, RERANK_MIN, RERANK_PER_K, rerank_candidates};
pub use vote::{DEFAULT_VOTE_CELL_M, DEFAULT_YAW_BINS, MAX_YAW_BINS, VoteConfig, VoteResult, vote_matches};

/// What the geometry tests share.
#[cfg(test)]
pub(crate) mod test_util {
    use rand::Rng;
    use rand_chacha::ChaCha8Rng;

    /// A standard normal draw (Box–Muller, the cosine half), two uniforms from `rng`.
    pub(crate) fn gauss(rng: &mut ChaCha8Rng) -> f64 {
        let u1: f64 = rng.random::<f64>().max(1e-300);
        let u2: f64 = rng.random();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}
