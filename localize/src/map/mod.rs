//! Map creation (the paper's list): detect and describe every mapping frame, place keypoints in
//! the world from the frame pose and the calibration, cluster and merge them, and save a
//! versioned, checksummed map file.
//!
//! [`MapBuilder::add_frames`] extracts each frame's keypoints in parallel and places each one
//! at `world_from_camera · pixel_to_camera(keypoint)`; [`MapBuilder::finish`] clusters them as
//! the paper does (0.5 cm, cosine distance < 0.1, at least 4 keypoints from different frames,
//! no transitive expansion; see [`cluster_keypoints`](crate::geometry::cluster_keypoints)) and merges each cluster into one
//! [`MapKeypoint`]. Keypoints that join no cluster are dropped, as in the paper, so a map of
//! too few or non-overlapping frames can be empty; an empty map is valid (it saves and loads)
//! and a [`crate::Localizer`] over it reports a failure for every frame, never panics.
//!
//! The file format is described in [`Map::save`].

mod compact;
mod file;
mod part;
#[cfg(test)]
pub(crate) mod test_floor;

use std::collections::HashMap;
use std::path::Path;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::calibration::{PixelCalibration, Pose2};
use crate::error::{LocalizeError, Result};
use crate::geometry::{ClusterConfig, normalize};
use crate::method::{Extractor, Method, ModelStamp};
use crate::types::{DescriptorSet, Keypoint, RgbImageView};

pub use compact::{
    AnyMap, BatchFn, COMPACT_MAP_FILE_VERSION, COMPACT_MIN_NPROBE, COMPACT_NPROBE_DIVISOR, CompactMap,
    KeypointBatches, MapInfo, StreamedMap, compact_ivf_params, compact_nprobe, write_streamed,
};
pub use file::{MAP_FILE_MAGIC, MAP_FILE_VERSION};
pub use part::MapPart;

/// Map-building tunables.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MapConfig {
    /// Clustering (the paper's 0.5 cm, cosine < 0.1, ≥ 4 members). Default
    /// [`ClusterConfig::default`].
    pub cluster: ClusterConfig,
}

impl MapConfig {
    /// Checks the ranges; errors name `cluster.<field>`.
    pub fn validate(&self) -> Result<()> {
        self.cluster.validate()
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
    /// Where the keypoints came from: mapping frames (the default, left out of the file) or a
    /// floor model. Reports name it, so that a map from the floor model is never used silently.
    #[serde(default, skip_serializing_if = "MapSource::is_frames")]
    pub source: MapSource,
}

/// How a map's keypoints were found.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind", deny_unknown_fields)]
pub enum MapSource {
    /// Clustered from mapping frames with their poses (a robot's, or frames rendered along its
    /// paths): the paper's map.
    #[default]
    Frames,
    /// Straight from a floor model (a test bed's map, built without driving): a grid of views
    /// rendered where the floor is, each keypoint the method found kept once, from the view
    /// whose cell holds it, as a map point of one member. `frames` in [`MapStats`] counts the
    /// views.
    Floor {
        /// The region mapped, world metres: `[x_min, y_min, x_max, y_max]`.
        region_m: [f64; 4],
        /// The grid's step between view centres, metres (x, y).
        view_step_m: [f64; 2],
        /// Heading of every view, radians.
        heading_rad: f64,
        /// Speed the views were rendered at along their heading (their motion blur), m/s.
        speed_m_s: f64,
    },
}

impl MapSource {
    /// Whether this is the default, mapping frames (for serde's `skip_serializing_if`).
    pub fn is_frames(&self) -> bool {
        *self == MapSource::Frames
    }

    /// How reports name it: `frames` or `floor model`.
    pub fn name(&self) -> &'static str {
        match self {
            MapSource::Frames => "frames",
            MapSource::Floor { .. } => "floor model",
        }
    }
}

/// Accumulates mapping frames.
pub struct MapBuilder {
    method: Method,
    calibration: PixelCalibration,
    config: MapConfig,
    extractor: Extractor,
    /// Frame id → dense index (in order of first appearance), for clustering.
    frame_index: HashMap<u64, u32>,
    positions_in_world_m: Vec<[f64; 2]>,
    frame_ids: Vec<u32>,
    /// L2-normalised descriptors, `len × dim`.
    descriptors: Vec<f32>,
}

impl MapBuilder {
    /// A builder for `method` with the calibration of the mapping images. Errors: an invalid
    /// `config` ([`MapConfig::validate`]) or a calibration with a zero size or a non-finite or
    /// non-positive scale (`calibration.<field>`).
    pub fn new(method: Method, calibration: PixelCalibration, config: MapConfig) -> Result<Self> {
        calibration.validate()?;
        let extractor = method.extractor(&calibration)?;
        Self::with_extractor(extractor, calibration, config)
    }

    /// A builder for the extractor's method (with its models already loaded). Errors as
    /// [`MapBuilder::new`].
    pub fn with_extractor(
        extractor: Extractor,
        calibration: PixelCalibration,
        config: MapConfig,
    ) -> Result<Self> {
        config.validate()?;
        calibration.validate()?;
        Ok(Self {
            method: extractor.method(),
            calibration,
            config,
            extractor,
            frame_index: HashMap::new(),
            positions_in_world_m: Vec::new(),
            frame_ids: Vec::new(),
            descriptors: Vec::new(),
        })
    }

    /// The method.
    pub fn method(&self) -> Method {
        self.method
    }

    /// Frames added so far.
    pub fn frames(&self) -> usize {
        self.frame_index.len()
    }

    /// Keypoints placed so far (before clustering).
    pub fn keypoints(&self) -> usize {
        self.frame_ids.len()
    }

    /// Detects, describes and places the keypoints of a batch of frames (in parallel; the
    /// result does not depend on the thread count or on how frames are batched).
    ///
    /// Keypoints are stored frame by frame in input order, each frame's in the detector's
    /// order, with L2-normalised descriptors. Errors (and then nothing of the batch is added):
    /// a frame id seen before ([`LocalizeError::InvalidParameter`] `frames.frame_id`), an image
    /// whose size differs from the calibration's or whose data does not match its size
    /// ([`LocalizeError::ShapeMismatch`]), a pose that is not finite.
    pub fn add_frames(&mut self, frames: &[MapFrame<'_>]) -> Result<()> {
        self.check_frames(frames)?;
        let extractor = &self.extractor;
        let features: Vec<(Vec<Keypoint>, DescriptorSet)> =
            frames.par_iter().map(|f| extractor.extract(f.image)).collect::<Result<_>>()?;
        self.place(frames, features)
    }

    /// [`MapBuilder::add_frames`] with each frame's keypoints and descriptors already
    /// extracted, in the same order, by this builder's method and models (e.g. by
    /// [`Extractor::extract_many`], which builds several maps from one pass over the frames).
    /// The map records this builder's models, so features from other models make a map that
    /// lies about them. Errors as [`MapBuilder::add_frames`], and: a count that differs from
    /// the frames' (`features.len`), or descriptors of another kind or length
    /// (`features.descriptors`).
    pub fn add_extracted(
        &mut self,
        frames: &[MapFrame<'_>],
        features: Vec<(Vec<Keypoint>, DescriptorSet)>,
    ) -> Result<()> {
        self.check_frames(frames)?;
        if features.len() != frames.len() {
            return Err(LocalizeError::shape("features.len", frames.len(), features.len()));
        }
        let kind = self.method.descriptor_kind();
        for (f, (kps, desc)) in frames.iter().zip(&features) {
            if desc.kind != kind || desc.data.len() != kps.len() * kind.dim() {
                return Err(LocalizeError::invalid(
                    "features.descriptors",
                    format!(
                        "frame {}: {} {:?} values for {} keypoints, method `{}` needs {}-d {:?}",
                        f.frame_id,
                        desc.data.len(),
                        desc.kind,
                        kps.len(),
                        self.method,
                        kind.dim(),
                        kind
                    ),
                ));
            }
        }
        self.place(frames, features)
    }

    /// Frame ids unique, sizes and poses valid, room for the frames.
    fn check_frames(&self, frames: &[MapFrame<'_>]) -> Result<()> {
        let mut batch_ids = HashMap::with_capacity(frames.len());
        for (i, f) in frames.iter().enumerate() {
            if self.frame_index.contains_key(&f.frame_id) || batch_ids.insert(f.frame_id, i).is_some() {
                return Err(LocalizeError::invalid(
                    "frames.frame_id",
                    format!("frame id {} is not unique in the map", f.frame_id),
                ));
            }
            self.check_frame(f)?;
        }
        if u32::try_from(self.frame_index.len() + frames.len()).is_err() {
            return Err(LocalizeError::invalid("frames", "more than 2^32 frames in one map"));
        }
        Ok(())
    }

    /// World positions and normalised descriptors of checked frames' features.
    fn place(
        &mut self,
        frames: &[MapFrame<'_>],
        features: Vec<(Vec<Keypoint>, DescriptorSet)>,
    ) -> Result<()> {
        let dim = self.method.descriptor_kind().dim();
        let cal = &self.calibration;
        let placed: Vec<(Vec<[f64; 2]>, Vec<f32>)> = frames
            .par_iter()
            .zip(features)
            .map(|(f, (kps, desc))| {
                let positions = kps
                    .iter()
                    .map(|k| {
                        let c = cal.pixel_to_camera([k.x_px as f64, k.y_px as f64]);
                        let p = f.world_from_camera * nalgebra::Point2::new(c[0], c[1]);
                        [p.x, p.y]
                    })
                    .collect();
                let mut data = desc.data;
                data.chunks_exact_mut(dim).for_each(normalize);
                (positions, data)
            })
            .collect();
        for (f, (positions, data)) in frames.iter().zip(placed) {
            let id = self.frame_index.len() as u32;
            self.frame_index.insert(f.frame_id, id);
            self.frame_ids.extend(std::iter::repeat_n(id, positions.len()));
            self.positions_in_world_m.extend(positions);
            self.descriptors.extend(data);
        }
        Ok(())
    }

    fn check_frame(&self, f: &MapFrame<'_>) -> Result<()> {
        let cal = &self.calibration;
        if f.image.width != cal.width_px {
            return Err(LocalizeError::shape(
                "frames.image.width",
                cal.width_px as usize,
                f.image.width as usize,
            ));
        }
        if f.image.height != cal.height_px {
            return Err(LocalizeError::shape(
                "frames.image.height",
                cal.height_px as usize,
                f.image.height as usize,
            ));
        }
        let expected = 3 * f.image.width as usize * f.image.height as usize;
        if f.image.data.len() != expected {
            return Err(LocalizeError::shape("frames.image.data.len", expected, f.image.data.len()));
        }
        let t = f.world_from_camera.translation.vector;
        if !(t.x.is_finite() && t.y.is_finite() && f.world_from_camera.rotation.angle().is_finite()) {
            return Err(LocalizeError::invalid(
                "frames.world_from_camera",
                format!("frame {}: pose is not finite", f.frame_id),
            ));
        }
        Ok(())
    }

    /// The frames added so far as a [`MapPart`]: their placed keypoints, not clustered.
    /// Adding the part to a builder of the same method, calibration and models
    /// ([`MapBuilder::add_part`]) gives that builder the state these frames would have.
    pub fn into_part(self) -> MapPart {
        let mut frame_ids = vec![0u64; self.frame_index.len()];
        for (&id, &dense) in &self.frame_index {
            frame_ids[dense as usize] = id;
        }
        MapPart {
            method: self.method,
            calibration: self.calibration,
            models: self.extractor.models(),
            provenance: String::new(),
            frame_ids,
            keypoint_frames: self.frame_ids,
            positions_in_world_m: self.positions_in_world_m,
            descriptors: self.descriptors,
        }
    }

    /// Adds a part's frames and keypoints after those already added, as if its frames had
    /// been added here. Errors (and then nothing is added): a part of another method
    /// (`part.method`), calibration (`part.calibration`) or models (`part.models`), a frame id
    /// already in the map (`frames.frame_id`), or a part that fails [`MapPart::validate`].
    pub fn add_part(&mut self, part: MapPart) -> Result<()> {
        let models = self.extractor.models();
        part.check_joins(self.method, &self.calibration, &models, self.frame_index.len(), |id| {
            self.frame_index.contains_key(&id)
        })?;
        let offset = self.frame_index.len() as u32;
        for (i, id) in part.frame_ids.into_iter().enumerate() {
            self.frame_index.insert(id, offset + i as u32);
        }
        self.frame_ids.extend(part.keypoint_frames.into_iter().map(|f| offset + f));
        self.positions_in_world_m.extend(part.positions_in_world_m);
        self.descriptors.extend(part.descriptors);
        Ok(())
    }

    /// A new, empty builder for the same method, models, calibration and settings (the
    /// extractor's models are shared, not loaded again): for building a part alongside.
    pub fn empty_like(&self) -> Self {
        Self {
            method: self.method,
            calibration: self.calibration.clone(),
            config: self.config.clone(),
            extractor: self.extractor.clone(),
            frame_index: HashMap::new(),
            positions_in_world_m: Vec::new(),
            frame_ids: Vec::new(),
            descriptors: Vec::new(),
        }
    }

    /// Clusters and merges; the [`Map`]'s keypoints come in cluster seed order.
    pub fn finish(self) -> Result<Map> {
        let config = self.config.clone();
        // The builder's own state: frames were checked as they were added, parts validated.
        self.into_part().cluster_checked(&config)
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
    /// The settings it was built with.
    pub config: MapConfig,
    /// The models its method ran, SEG first (empty for the SIFT methods): a map is only
    /// queried with the same model files.
    pub models: Vec<ModelStamp>,
}

impl Map {
    /// Saves atomically (a temporary file in the same folder, synced, then renamed over
    /// `path`). Format version 1, all numbers little-endian:
    ///
    /// | bytes | content |
    /// |---|---|
    /// | 8 | magic `KOALAMAP` |
    /// | 4 | format version, u32 (1) |
    /// | 8 | header length H, u64 |
    /// | H | JSON header: method, descriptor kind, dimension, calibration, keypoint count n, stats, map config |
    /// | 16 n | positions, f64 x then y per keypoint |
    /// | 4 n | member counts, u32 |
    /// | 8 n | spreads, f64 metres |
    /// | 4 n·dim | descriptors, f32, row-major |
    /// | 32 | SHA-256 of every byte before it |
    pub fn save(&self, path: &Path) -> Result<()> {
        file::save(self, path)
    }

    /// Loads and verifies a map file. Refuses, with [`LocalizeError::MapFile`] naming the file
    /// and the fault: a bad magic, an unknown version, a malformed header, a size that does not
    /// match the header's counts (truncated or trailing bytes), a checksum mismatch. Never
    /// panics, whatever the bytes.
    pub fn load(path: &Path) -> Result<Self> {
        file::load(path)
    }

    /// [`Map::load`], then refuses a map built with another method than `method`
    /// ([`LocalizeError::MethodMismatch`]).
    pub fn load_for(path: &Path, method: Method) -> Result<Self> {
        let map = file::load(path)?;
        if map.method != method {
            return Err(LocalizeError::MethodMismatch {
                path: path.to_path_buf(),
                expected: method.name().to_owned(),
                found: map.method.name().to_owned(),
            });
        }
        Ok(map)
    }

    /// The map encoded as the file's bytes ([`Map::save`] writes exactly these).
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        file::encode(self)
    }

    /// Decodes and verifies a map file's bytes; `path` only names the source in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self> {
        file::decode(bytes, path)
    }

    /// Number of map keypoints.
    pub fn len(&self) -> usize {
        self.keypoints.len()
    }

    /// True when the map holds no keypoint.
    pub fn is_empty(&self) -> bool {
        self.keypoints.is_empty()
    }

    /// Bytes of the map's data in memory (keypoints and descriptors; not the kNN index).
    pub fn bytes(&self) -> usize {
        self.keypoints.len() * std::mem::size_of::<MapKeypoint>()
            + self.descriptors.data.len() * std::mem::size_of::<f32>()
    }
}

#[cfg(test)]
mod tests;
