//! Map creation (the paper's list): detect and describe every mapping frame, place keypoints in
//! the world from the frame pose and the calibration, cluster and merge them, and save a
//! versioned, checksummed map file.
//!
//! CONTRACT (lead's skeleton; the map engineer fills in the bodies and may add items).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::calibration::{PixelCalibration, Pose2};
use crate::error::Result;
use crate::geometry::ClusterConfig;
use crate::method::Method;
use crate::types::{DescriptorSet, RgbImageView};

/// Map-building tunables.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MapConfig {
    /// Clustering (the paper's 0.5 cm, cosine < 0.1, ≥ 4 members).
    pub cluster: ClusterConfig,
}

impl Default for MapConfig {
    fn default() -> Self {
        Self { cluster: ClusterConfig::default() }
    }
}

/// One mapping frame: a corrected image and its (outlier-filtered) ground-truth pose.
#[derive(Clone, Copy, Debug)]
pub struct MapFrame<'a> {
    /// The corrected image.
    pub image: RgbImageView<'a>,
    /// `world_from_camera` of the frame.
    pub world_from_camera: Pose2,
    /// A unique id of the frame in the map (clustering excludes keypoints of the same frame).
    pub frame_id: u64,
}

/// A merged map keypoint.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MapKeypoint {
    /// Mean world position of the cluster, metres.
    pub position_in_world_m: [f64; 2],
    /// Number of observations merged.
    pub member_count: u32,
    /// RMS distance of the members to the mean, metres.
    pub spread_m: f64,
}

/// Statistics of a built map.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MapStats {
    /// Frames added.
    pub frames: u64,
    /// Keypoints detected over all frames (before clustering).
    pub keypoints: u64,
    /// Clusters kept (= map keypoints).
    pub clusters: u64,
}

/// Accumulates mapping frames.
pub struct MapBuilder {}

impl MapBuilder {
    /// A builder for `method` with the calibration of the mapping images.
    pub fn new(_method: Method, _calibration: PixelCalibration, _config: MapConfig) -> Result<Self> {
        unimplemented!()
    }

    /// Detects, describes and places the keypoints of a batch of frames (in parallel; the
    /// result does not depend on the thread count or on how frames are batched).
    pub fn add_frames(&mut self, _frames: &[MapFrame<'_>]) -> Result<()> {
        unimplemented!()
    }

    /// Clusters, merges and indexes.
    pub fn finish(self) -> Result<Map> {
        unimplemented!()
    }
}

/// A built map: merged keypoints and their descriptors.
#[derive(Clone, Debug, PartialEq)]
pub struct Map {
    /// The method that built it.
    pub method: Method,
    /// Calibration of the mapping images.
    pub calibration: PixelCalibration,
    /// Merged keypoints.
    pub keypoints: Vec<MapKeypoint>,
    /// Their descriptors (L2-normalised), in the same order.
    pub descriptors: DescriptorSet,
    /// Build statistics.
    pub stats: MapStats,
}

impl Map {
    /// Saves atomically (temporary file, then rename): magic, version, method, descriptor kind,
    /// calibration, counts, data and a checksum.
    pub fn save(&self, _path: &Path) -> Result<()> {
        unimplemented!()
    }

    /// Loads and verifies a map file.
    pub fn load(_path: &Path) -> Result<Self> {
        unimplemented!()
    }

    /// Bytes of the map's data in memory.
    pub fn bytes(&self) -> usize {
        unimplemented!()
    }
}
