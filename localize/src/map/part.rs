//! A map part: the keypoints of some mapping frames, placed in the world but not yet clustered.
//!
//! A [`MapBuilder`](super::MapBuilder) turns into one ([`MapBuilder::into_part`]) and takes
//! one in ([`MapBuilder::add_part`]); parts added in order give the builder exactly the state
//! it would have had from the frames themselves, so the finished map has the same bytes. That
//! makes a part the unit of resumable and sharded map building: `koala run` keeps one per
//! finished mapping run as its checkpoint.
//!
//! [`MapBuilder::into_part`]: super::MapBuilder::into_part
//! [`MapBuilder::add_part`]: super::MapBuilder::add_part

use std::path::Path;

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use std::collections::HashSet;

use super::file::{CHECKSUM_LEN, PREAMBLE_LEN, read_preamble, take, write_file_atomically};
use super::{Map, MapConfig, MapKeypoint, MapSource, MapStats};
use crate::calibration::PixelCalibration;
use crate::error::{LocalizeError, Result};
use crate::geometry::{WorldKeypoints, cluster_keypoints, merge_clusters};
use crate::method::{Method, ModelStamp};
use crate::types::DescriptorKind;
use crate::types::DescriptorSet;

/// The first 8 bytes of every map part file.
pub const MAP_PART_MAGIC: &[u8; 8] = b"KOALAPRT";
/// The part format version this build writes and the only one it reads.
pub const MAP_PART_VERSION: u32 = 1;

/// Placed, unclustered keypoints of a run of mapping frames, for one method.
#[derive(Clone, Debug, PartialEq)]
pub struct MapPart {
    /// The method that extracted them.
    pub method: Method,
    /// Calibration of the mapping images.
    pub calibration: PixelCalibration,
    /// The models the method ran (empty for the SIFT methods).
    pub models: Vec<ModelStamp>,
    /// Free text for whoever keeps the part, checked by them, not here: `koala run` stores
    /// its checkpoint key and the run's name in it.
    pub provenance: String,
    /// The frames' ids, in the order they were added (a frame without keypoints is listed too).
    pub frame_ids: Vec<u64>,
    /// Each keypoint's frame: a position in `frame_ids`.
    pub keypoint_frames: Vec<u32>,
    /// Each keypoint's world position, metres.
    pub positions_in_world_m: Vec<[f64; 2]>,
    /// Each keypoint's L2-normalised descriptor, `len × dim`, row-major.
    pub descriptors: Vec<f32>,
}

/// The JSON header.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Header {
    method: Method,
    descriptor_kind: DescriptorKind,
    dim: usize,
    calibration: PixelCalibration,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    models: Vec<ModelStamp>,
    provenance: String,
    frame_count: u64,
    keypoint_count: u64,
}

impl MapPart {
    /// Checks that the lengths agree, every keypoint's frame exists and every value is finite;
    /// errors name `part.<field>`.
    pub fn validate(&self) -> Result<()> {
        let dim = self.method.descriptor_kind().dim();
        let n = self.keypoint_frames.len();
        if self.positions_in_world_m.len() != n {
            return Err(LocalizeError::shape(
                "part.positions_in_world_m.len",
                n,
                self.positions_in_world_m.len(),
            ));
        }
        if self.descriptors.len() != n * dim {
            return Err(LocalizeError::shape("part.descriptors.len", n * dim, self.descriptors.len()));
        }
        if let Some(i) = self.keypoint_frames.iter().position(|&f| f as usize >= self.frame_ids.len()) {
            return Err(LocalizeError::invalid(
                "part.keypoint_frames",
                format!(
                    "keypoint {i} names frame {}, the part has {}",
                    self.keypoint_frames[i],
                    self.frame_ids.len()
                ),
            ));
        }
        if let Some(i) = self.positions_in_world_m.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
            return Err(LocalizeError::invalid(
                "part.positions_in_world_m",
                format!("keypoint {i}: not finite"),
            ));
        }
        if let Some(i) = self.descriptors.iter().position(|v| !v.is_finite()) {
            return Err(LocalizeError::invalid(
                "part.descriptors",
                format!("descriptor {}: a value is not finite", i / dim),
            ));
        }
        if self.method.model_files().len() != self.models.len() {
            return Err(LocalizeError::invalid(
                "part.models",
                format!(
                    "method `{}` runs {} models, the part records {}",
                    self.method,
                    self.method.model_files().len(),
                    self.models.len()
                ),
            ));
        }
        self.calibration.validate()
    }

    /// Appends `other`'s frames and keypoints after this part's, as if they had been added
    /// to the builder that made it. Errors (and then nothing is appended): another method
    /// (`part.method`), calibration (`part.calibration`) or models (`part.models`), a frame id
    /// in both (`frames.frame_id`), or a part that fails [`MapPart::validate`].
    pub fn append(&mut self, other: MapPart) -> Result<()> {
        let seen: HashSet<u64> = self.frame_ids.iter().copied().collect();
        other.check_joins(self.method, &self.calibration, &self.models, self.frame_ids.len(), |id| {
            seen.contains(&id)
        })?;
        let offset = self.frame_ids.len() as u32;
        self.frame_ids.extend(other.frame_ids);
        self.keypoint_frames.extend(other.keypoint_frames.into_iter().map(|f| offset + f));
        self.positions_in_world_m.extend(other.positions_in_world_m);
        self.descriptors.extend(other.descriptors);
        Ok(())
    }

    /// Checks that this part can join keypoints of `method`, `calibration` and `models` from
    /// `frames` frames, `known` telling which frame ids those are: errors `part.method`,
    /// `part.calibration`, `part.models`, `frames.frame_id` (a frame id already there or twice
    /// in the part), `frames` (more than 2^32), or [`MapPart::validate`]'s.
    pub(super) fn check_joins(
        &self,
        method: Method,
        calibration: &PixelCalibration,
        models: &[ModelStamp],
        frames: usize,
        known: impl Fn(u64) -> bool,
    ) -> Result<()> {
        self.validate()?;
        if self.method != method {
            return Err(LocalizeError::invalid(
                "part.method",
                format!("a `{}` part cannot join a `{method}` map", self.method),
            ));
        }
        if self.calibration != *calibration {
            return Err(LocalizeError::invalid("part.calibration", "differs from the map's calibration"));
        }
        if self.models != models {
            return Err(LocalizeError::invalid("part.models", "made with other model files than the map's"));
        }
        let mut seen = HashSet::with_capacity(self.frame_ids.len());
        if let Some(id) = self.frame_ids.iter().find(|&&id| known(id) || !seen.insert(id)) {
            return Err(LocalizeError::invalid(
                "frames.frame_id",
                format!("frame id {id} is not unique in the map"),
            ));
        }
        if u32::try_from(frames + self.frame_ids.len()).is_err() {
            return Err(LocalizeError::invalid("frames", "more than 2^32 frames in one map"));
        }
        Ok(())
    }

    /// Clusters and merges the part's keypoints into a [`Map`] (the paper's clustering, as
    /// [`MapBuilder::finish`](super::MapBuilder::finish) does); the map's keypoints come in
    /// cluster seed order.
    pub fn cluster(self, config: &MapConfig) -> Result<Map> {
        self.validate()?;
        self.cluster_checked(config)
    }

    /// [`MapPart::cluster`] without [`MapPart::validate`]'s pass over every value, for a
    /// builder's own state (its frames and parts were checked as they were added).
    pub(super) fn cluster_checked(self, config: &MapConfig) -> Result<Map> {
        config.validate()?;
        let kind = self.method.descriptor_kind();
        let kps = WorldKeypoints {
            positions_in_world_m: &self.positions_in_world_m,
            frame_ids: &self.keypoint_frames,
            descriptors: &self.descriptors,
            dim: kind.dim(),
        };
        let clusters = cluster_keypoints(&kps, &config.cluster)?;
        let merged = merge_clusters(&kps, &clusters)?;
        let mut keypoints = Vec::with_capacity(merged.len());
        let mut data = Vec::with_capacity(merged.len() * kind.dim());
        for m in merged {
            keypoints.push(MapKeypoint {
                position_in_world_m: m.position_in_world_m,
                member_count: m.member_count,
                spread_m: m.spread_m,
            });
            data.extend_from_slice(&m.descriptor);
        }
        let stats = MapStats {
            frames: self.frame_ids.len() as u64,
            keypoints: self.keypoint_frames.len() as u64,
            clusters: keypoints.len() as u64,
            source: MapSource::Frames,
        };
        Ok(Map {
            method: self.method,
            calibration: self.calibration,
            keypoints,
            descriptors: DescriptorSet { kind, data },
            stats,
            config: config.clone(),
            models: self.models,
        })
    }

    /// Saves atomically (a temporary file beside it, synced, renamed over `path`, the folder
    /// synced). Format version 1, little-endian: magic `KOALAPRT`, version u32, header length
    /// H u64, H bytes of JSON header (method, descriptor kind, dimension, calibration, models,
    /// provenance, frame count F, keypoint count n), F frame ids u64, n keypoint frames u32,
    /// 16 n positions (f64 x, y), 4 n·dim descriptors f32, and the SHA-256 of every byte
    /// before it.
    pub fn save(&self, path: &Path) -> Result<()> {
        self.validate()?;
        write_file_atomically(path, &self.encode()?)
    }

    /// Loads and verifies a part file. Refuses, naming the file and the fault: a bad magic, an
    /// unknown version, a malformed header, a size that does not match the header's counts, a
    /// checksum mismatch, values that are not finite. Never panics, whatever the bytes.
    pub fn load(path: &Path) -> Result<Self> {
        let bytes =
            std::fs::read(path).map_err(|e| LocalizeError::map_file(path, format!("cannot read: {e}")))?;
        Self::decode(&bytes, path)
    }

    fn encode(&self) -> Result<Vec<u8>> {
        let kind = self.method.descriptor_kind();
        let header = Header {
            method: self.method,
            descriptor_kind: kind,
            dim: kind.dim(),
            calibration: self.calibration.clone(),
            models: self.models.clone(),
            provenance: self.provenance.clone(),
            frame_count: self.frame_ids.len() as u64,
            keypoint_count: self.keypoint_frames.len() as u64,
        };
        let header = serde_json::to_vec(&header)
            .map_err(|e| LocalizeError::invalid("part", format!("header does not serialise: {e}")))?;
        let n = self.keypoint_frames.len();
        let mut out = Vec::with_capacity(
            PREAMBLE_LEN + header.len() + 8 * self.frame_ids.len() + n * (20 + 4 * kind.dim()) + CHECKSUM_LEN,
        );
        out.extend_from_slice(MAP_PART_MAGIC);
        out.extend_from_slice(&MAP_PART_VERSION.to_le_bytes());
        out.extend_from_slice(&(header.len() as u64).to_le_bytes());
        out.extend_from_slice(&header);
        self.frame_ids.iter().for_each(|v| out.extend_from_slice(&v.to_le_bytes()));
        self.keypoint_frames.iter().for_each(|v| out.extend_from_slice(&v.to_le_bytes()));
        for p in &self.positions_in_world_m {
            out.extend_from_slice(&p[0].to_le_bytes());
            out.extend_from_slice(&p[1].to_le_bytes());
        }
        self.descriptors.iter().for_each(|v| out.extend_from_slice(&v.to_le_bytes()));
        let digest = Sha256::digest(&out);
        out.extend_from_slice(&digest);
        Ok(out)
    }

    fn decode(bytes: &[u8], path: &Path) -> Result<Self> {
        let bad = |reason: String| LocalizeError::map_file(path, reason);
        let header_end = read_preamble(bytes, path, MAP_PART_MAGIC, MAP_PART_VERSION, "map part")?;
        let body_end = bytes.len() - CHECKSUM_LEN;
        if Sha256::digest(&bytes[..body_end]).as_slice() != &bytes[body_end..] {
            return Err(bad("checksum mismatch: the file is corrupt or truncated".into()));
        }
        let h: Header = serde_json::from_slice(&bytes[PREAMBLE_LEN..header_end])
            .map_err(|e| bad(format!("malformed header: {e}")))?;
        if h.descriptor_kind != h.method.descriptor_kind() || h.dim != h.descriptor_kind.dim() {
            return Err(bad(format!(
                "header: {:?} descriptors of {} values do not belong to method `{}`",
                h.descriptor_kind, h.dim, h.method
            )));
        }
        let expected = usize::try_from(h.frame_count)
            .ok()
            .zip(usize::try_from(h.keypoint_count).ok())
            .and_then(|(f, n)| f.checked_mul(8)?.checked_add(n.checked_mul(20 + 4 * h.dim)?))
            .and_then(|d| d.checked_add(header_end));
        if expected != Some(body_end) {
            return Err(bad(format!(
                "{} data bytes, but the header describes {} frames and {} keypoints",
                body_end - header_end,
                h.frame_count,
                h.keypoint_count
            )));
        }
        let (f, n) = (h.frame_count as usize, h.keypoint_count as usize);
        let mut at = header_end;
        let frame_ids = (0..f).map(|i| u64::from_le_bytes(take::<8>(bytes, at + 8 * i))).collect();
        at += 8 * f;
        let keypoint_frames = (0..n).map(|i| u32::from_le_bytes(take::<4>(bytes, at + 4 * i))).collect();
        at += 4 * n;
        let positions_in_world_m = (0..n)
            .map(|i| {
                let x = f64::from_le_bytes(take::<8>(bytes, at + 16 * i));
                [x, f64::from_le_bytes(take::<8>(bytes, at + 16 * i + 8))]
            })
            .collect();
        at += 16 * n;
        let descriptors = bytes[at..body_end]
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        let part = Self {
            method: h.method,
            calibration: h.calibration,
            models: h.models,
            provenance: h.provenance,
            frame_ids,
            keypoint_frames,
            positions_in_world_m,
            descriptors,
        };
        part.validate().map_err(|e| bad(e.to_string()))?;
        Ok(part)
    }
}
