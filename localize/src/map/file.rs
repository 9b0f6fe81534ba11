//! The versioned, checksummed map file (layout in [`Map::save`]).

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::{Map, MapConfig, MapKeypoint, MapStats};
use crate::calibration::PixelCalibration;
use crate::error::{LocalizeError, Result};
use crate::method::{Method, ModelStamp};
use crate::types::{DescriptorKind, DescriptorSet};

/// The first 8 bytes of every map file.
pub const MAP_FILE_MAGIC: &[u8; 8] = b"KOALAMAP";
/// The format version this build writes and the only one it reads.
pub const MAP_FILE_VERSION: u32 = 1;

/// Magic, version, header length.
pub(crate) const PREAMBLE_LEN: usize = 8 + 4 + 8;
/// SHA-256.
pub(crate) const CHECKSUM_LEN: usize = 32;
/// Bytes per keypoint besides its descriptor: position, member count, spread.
const KEYPOINT_RECORD_LEN: usize = 16 + 4 + 8;
/// Headers larger than this are refused before parsing (a real one is about 1 KiB).
const MAX_HEADER_LEN: u64 = 1 << 20;

/// The JSON header (a compact map's header holds it too, as `map`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct Header {
    pub(crate) method: Method,
    pub(crate) descriptor_kind: DescriptorKind,
    pub(crate) dim: usize,
    pub(crate) calibration: PixelCalibration,
    pub(crate) keypoint_count: u64,
    pub(crate) stats: MapStats,
    pub(crate) config: MapConfig,
    /// The models the map's method ran (name and SHA-256): absent for the SIFT methods.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub(crate) models: Vec<ModelStamp>,
}

pub(super) fn encode(map: &Map) -> Result<Vec<u8>> {
    let kind = map.descriptors.kind;
    let dim = kind.dim();
    let n = map.keypoints.len();
    if map.descriptors.data.len() != n * dim {
        return Err(LocalizeError::shape("map.descriptors.data.len", n * dim, map.descriptors.data.len()));
    }
    let header = Header {
        method: map.method,
        descriptor_kind: kind,
        dim,
        calibration: map.calibration.clone(),
        keypoint_count: n as u64,
        stats: map.stats.clone(),
        config: map.config.clone(),
        models: map.models.clone(),
    };
    let header = serde_json::to_vec(&header)
        .map_err(|e| LocalizeError::invalid("map", format!("header does not serialise: {e}")))?;
    let mut out =
        Vec::with_capacity(PREAMBLE_LEN + header.len() + n * (KEYPOINT_RECORD_LEN + 4 * dim) + CHECKSUM_LEN);
    out.extend_from_slice(MAP_FILE_MAGIC);
    out.extend_from_slice(&MAP_FILE_VERSION.to_le_bytes());
    out.extend_from_slice(&(header.len() as u64).to_le_bytes());
    out.extend_from_slice(&header);
    for k in &map.keypoints {
        out.extend_from_slice(&k.position_in_world_m[0].to_le_bytes());
        out.extend_from_slice(&k.position_in_world_m[1].to_le_bytes());
    }
    for k in &map.keypoints {
        out.extend_from_slice(&k.member_count.to_le_bytes());
    }
    for k in &map.keypoints {
        out.extend_from_slice(&k.spread_m.to_le_bytes());
    }
    for v in &map.descriptors.data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    let digest = Sha256::digest(&out);
    out.extend_from_slice(&digest);
    Ok(out)
}

pub(super) fn save(map: &Map, path: &Path) -> Result<()> {
    write_file_atomically(path, &encode(map)?)
}

/// Writes `bytes` to `path` atomically: a temporary file beside it, synced, renamed over it,
/// and the folder synced. Errors are [`LocalizeError::MapFile`] naming `path`.
pub(super) fn write_file_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomically(path, |f| f.write_all(bytes))
}

/// [`write_file_atomically`] with the bytes streamed by `write` into the temporary file.
pub(crate) fn write_atomically(
    path: &Path,
    write: impl FnOnce(&mut std::fs::File) -> std::io::Result<()>,
) -> Result<()> {
    let io = |e: std::io::Error, what: &str| LocalizeError::map_file(path, format!("{what}: {e}"));
    let tmp = temp_path(path);
    remove_stale_temporaries(path);
    let write = || -> Result<()> {
        // Read and write: the streamed compact writer maps its temporary to fill it.
        let mut f = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .open(&tmp)
            .map_err(|e| io(e, "cannot create temporary file"))?;
        write(&mut f).map_err(|e| io(e, "cannot write temporary file"))?;
        f.sync_all().map_err(|e| io(e, "cannot sync temporary file"))?;
        std::fs::rename(&tmp, path).map_err(|e| io(e, "cannot rename temporary file over it"))
    };
    let r = write();
    if r.is_err() {
        // Best effort: the error above is the one to report.
        let _ = std::fs::remove_file(&tmp);
    } else {
        // Flush the rename too (best effort: not every platform syncs a directory).
        let parent = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
        if let Ok(dir) = std::fs::File::open(parent) {
            let _ = dir.sync_all();
        }
    }
    r
}

/// Removes the `.<name>.tmp-<pid>` files beside `path` of processes that no longer run (a
/// writer killed between creating and renaming its temporary): Linux only (`/proc/<pid>`),
/// best effort, since they are never read.
fn remove_stale_temporaries(path: &Path) {
    let (Some(dir), Some(name)) = (path.parent(), path.file_name().and_then(|n| n.to_str())) else { return };
    let dir = if dir.as_os_str().is_empty() { Path::new(".") } else { dir };
    if !Path::new("/proc/self").exists() {
        return;
    }
    let prefix = format!(".{name}.tmp-");
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for entry in entries.flatten() {
        let file = entry.file_name();
        let Some(pid) = file.to_str().and_then(|f| f.strip_prefix(&prefix)) else { continue };
        if pid.parse::<u32>().is_ok() && !Path::new("/proc").join(pid).exists() {
            let _ = std::fs::remove_file(entry.path());
        }
    }
}

/// `.<name>.tmp-<pid>` beside `path`.
fn temp_path(path: &Path) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "map".into());
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

pub(super) fn load(path: &Path) -> Result<Map> {
    let bytes =
        std::fs::read(path).map_err(|e| LocalizeError::map_file(path, format!("cannot read: {e}")))?;
    decode(&bytes, path)
}

/// Checks a koala file's preamble (magic `what`'s `magic`, format `version`, a header length
/// that fits, room for the SHA-256) and returns where its JSON header ends. Errors name `path`.
pub(crate) fn read_preamble(
    bytes: &[u8],
    path: &Path,
    magic: &[u8; 8],
    version: u32,
    what: &str,
) -> Result<usize> {
    let bad = |reason: String| LocalizeError::map_file(path, reason);
    let min_len = PREAMBLE_LEN + CHECKSUM_LEN;
    if bytes.len() < 8 || &bytes[..8] != magic {
        return Err(bad(format!("not a koala {what} file (bad magic)")));
    }
    if bytes.len() < min_len {
        return Err(bad(format!("truncated: {} bytes, at least {min_len} needed", bytes.len())));
    }
    let found = u32::from_le_bytes(take::<4>(bytes, 8));
    if found != version {
        return Err(bad(format!("unknown {what} format version {found} (this build reads {version})")));
    }
    let header_len = u64::from_le_bytes(take::<8>(bytes, 12));
    let room = (bytes.len() - min_len) as u64;
    if header_len > room.min(MAX_HEADER_LEN) {
        return Err(bad(format!(
            "header length {header_len} does not fit (file {} bytes, limit {MAX_HEADER_LEN}): truncated or corrupt",
            bytes.len()
        )));
    }
    Ok(PREAMBLE_LEN + header_len as usize)
}

pub(super) fn decode(bytes: &[u8], path: &Path) -> Result<Map> {
    let bad = |reason: String| LocalizeError::map_file(path, reason);
    let compact = super::COMPACT_MAP_FILE_VERSION.to_le_bytes();
    if bytes.len() >= 12 && &bytes[..8] == MAP_FILE_MAGIC && bytes[8..12] == compact {
        return Err(bad(format!(
            "a compact map (format version {}): it localizes (`koala localize`, `AnyMap::open`) but is not a full map",
            super::COMPACT_MAP_FILE_VERSION
        )));
    }
    let header_end = read_preamble(bytes, path, MAP_FILE_MAGIC, MAP_FILE_VERSION, "map")?;
    let header: std::result::Result<Header, _> = serde_json::from_slice(&bytes[PREAMBLE_LEN..header_end]);
    // With a readable header, a size mismatch says "truncated" more precisely than the checksum.
    if let Ok(h) = &header {
        let expected = data_len(h).and_then(|d| d.checked_add(header_end + CHECKSUM_LEN));
        match expected {
            None => return Err(bad(format!("header counts overflow: {} keypoints", h.keypoint_count))),
            Some(e) if e > bytes.len() => {
                return Err(bad(format!("truncated: {} bytes, the header describes {e}", bytes.len())));
            }
            Some(e) if e < bytes.len() => {
                return Err(bad(format!(
                    "{} trailing bytes after the data the header describes",
                    bytes.len() - e
                )));
            }
            Some(_) => {}
        }
    }
    let body_end = bytes.len() - CHECKSUM_LEN;
    if Sha256::digest(&bytes[..body_end]).as_slice() != &bytes[body_end..] {
        return Err(bad("checksum mismatch: the file is corrupt".into()));
    }
    let h = header.map_err(|e| bad(format!("malformed header: {e}")))?;
    h.check().map_err(|e| bad(format!("header: {e}")))?;
    // The size check above passed, so every count fits in usize and in the file.
    let n = h.keypoint_count as usize;
    let mut at = header_end;
    let mut keypoints = Vec::with_capacity(n);
    for i in 0..n {
        let x = f64::from_le_bytes(take::<8>(bytes, at + 16 * i));
        let y = f64::from_le_bytes(take::<8>(bytes, at + 16 * i + 8));
        keypoints.push(MapKeypoint { position_in_world_m: [x, y], member_count: 0, spread_m: 0.0 });
    }
    at += 16 * n;
    for (i, k) in keypoints.iter_mut().enumerate() {
        k.member_count = u32::from_le_bytes(take::<4>(bytes, at + 4 * i));
    }
    at += 4 * n;
    for (i, k) in keypoints.iter_mut().enumerate() {
        k.spread_m = f64::from_le_bytes(take::<8>(bytes, at + 8 * i));
    }
    at += 8 * n;
    let data: Vec<f32> =
        bytes[at..body_end].chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
    // A checksum only proves the bytes are the ones written; the values must also be usable.
    if let Some(i) = keypoints.iter().position(|k| {
        !(k.position_in_world_m.iter().all(|v| v.is_finite()) && k.spread_m.is_finite() && k.spread_m >= 0.0)
    }) {
        return Err(bad(format!("keypoint {i}: position or spread is not finite")));
    }
    if let Some(i) = data.iter().position(|v| !v.is_finite()) {
        return Err(bad(format!("descriptor {}: a value is not finite", i / h.dim.max(1))));
    }
    Ok(Map {
        method: h.method,
        calibration: h.calibration,
        keypoints,
        descriptors: DescriptorSet { kind: h.descriptor_kind, data },
        stats: h.stats,
        config: h.config,
        models: h.models,
    })
}

impl Header {
    /// The header's own consistency: the descriptor kind and dimension of its method, a stamp
    /// for each model the method runs, a valid calibration and settings, as many clusters as
    /// keypoints. The error is the reason, for the caller to name the file.
    pub(crate) fn check(&self) -> std::result::Result<(), String> {
        let h = self;
        if h.descriptor_kind != h.method.descriptor_kind() {
            return Err(format!(
                "descriptor kind {:?} does not belong to method `{}`",
                h.descriptor_kind, h.method
            ));
        }
        if h.dim != h.descriptor_kind.dim() {
            return Err(format!(
                "dimension {} is not {:?}'s {}",
                h.dim,
                h.descriptor_kind,
                h.descriptor_kind.dim()
            ));
        }
        if h.method.model_files().len() != h.models.len() {
            return Err(format!(
                "method `{}` runs {} models, the header records {}",
                h.method,
                h.method.model_files().len(),
                h.models.len()
            ));
        }
        h.calibration.validate().map_err(|e| e.to_string())?;
        h.config.validate().map_err(|e| e.to_string())?;
        if h.stats.clusters != h.keypoint_count {
            return Err(format!(
                "stats.clusters {} != keypoint_count {}",
                h.stats.clusters, h.keypoint_count
            ));
        }
        Ok(())
    }
}

/// Data bytes for the header's counts, `None` on overflow.
fn data_len(h: &Header) -> Option<usize> {
    let n = usize::try_from(h.keypoint_count).ok()?;
    let per = h.dim.checked_mul(4)?.checked_add(KEYPOINT_RECORD_LEN)?;
    n.checked_mul(per)
}

/// `N` bytes at `at`; callers have checked the bounds.
pub(super) fn take<const N: usize>(bytes: &[u8], at: usize) -> [u8; N] {
    let mut out = [0u8; N];
    out.copy_from_slice(&bytes[at..at + N]);
    out
}
