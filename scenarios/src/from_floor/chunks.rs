//! A floor map's finished chunks of views, kept in a folder so that a long build goes on where
//! it stopped, and so that shards (`--shard I/N`, every N-th chunk) build in separate
//! processes and one more run assembles them.
//!
//! The folder holds `key.json`: everything the views' keypoints depend on (koala's version,
//! the resolved scenario, the method, its models and backends, the grid, the chunk size). A
//! folder with another key is refused, naming what differs. Each chunk file names the key's
//! digest and its chunk, and ends with the SHA-256 of all its bytes; it is written atomically,
//! so a kill leaves a whole chunk or none.

use std::path::{Path, PathBuf};

use koala_localize::ModelStamp;
use koala_localize::model::Backend;
use koala_synth::SynthError;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::error::{Result, ScenarioError};
use crate::localization::checkpoint::open_keyed;
use crate::outputs::write_atomic;
use crate::scenario::Scenario;

/// Bumped whenever what a chunk holds, or how koala computes it, changes.
const CHUNK_FORMAT: u32 = 1;
const MAGIC: &[u8; 8] = b"KOALAFVC";

/// What a floor map's views depend on.
#[derive(Debug, Serialize)]
pub(crate) struct ChunkKey<'a> {
    pub format: u32,
    pub koala: &'static str,
    pub scenario: &'a Scenario,
    pub method: &'static str,
    pub models: Vec<ModelStamp>,
    pub backends: Vec<Backend>,
    pub region_m: [f64; 4],
    pub view_step_m: [f64; 2],
    pub heading_rad: f64,
    pub speed_m_s: f64,
    pub views_per_chunk: u64,
}

impl ChunkKey<'_> {
    pub(crate) fn format() -> u32 {
        CHUNK_FORMAT
    }
}

/// One chunk's keypoints: those kept, in view order, and how many were found.
#[derive(Clone, Debug, Default, PartialEq)]
pub(crate) struct Chunk {
    /// Keypoints found in the chunk's views, kept or not.
    pub detected: u64,
    /// World positions of the kept keypoints.
    pub positions: Vec<[f64; 2]>,
    /// Their L2-normalised descriptors, row-major.
    pub descriptors: Vec<f32>,
}

#[derive(Debug, Serialize, Deserialize, PartialEq)]
struct Header {
    key: String,
    chunk: u64,
    detected: u64,
    kept: u64,
    dim: u64,
}

/// An open chunk folder whose key matches this build.
#[derive(Debug)]
pub(crate) struct ChunkStore {
    dir: PathBuf,
    digest: String,
    dim: usize,
}

impl ChunkStore {
    /// Opens `dir` for a build with `key`, creating it and its key when new.
    pub(crate) fn open(dir: &Path, key: &ChunkKey<'_>, dim: usize) -> Result<Self> {
        let value = serde_json::to_value(key).map_err(|e| write_error(dir, &e.to_string()))?;
        let digest = open_keyed(
            dir,
            &value,
            "these views were rendered for another floor map",
            "They are never reused: choose another folder, or remove this one",
        )?;
        Ok(Self { dir: dir.to_owned(), digest, dim })
    }

    /// The folder.
    pub(crate) fn dir(&self) -> &Path {
        &self.dir
    }

    /// The file of chunk `chunk`.
    pub(crate) fn file(&self, chunk: u64) -> PathBuf {
        self.dir.join(format!("views.{chunk:08}.koalachunk"))
    }

    /// Whether chunk `chunk`'s file is here (whole or not: [`Self::load`] checks it).
    pub(crate) fn has(&self, chunk: u64) -> bool {
        self.file(chunk).is_file()
    }

    /// Chunk `chunk`, when it is kept here.
    pub(crate) fn load(&self, chunk: u64) -> Result<Option<Chunk>> {
        let path = self.file(chunk);
        let bytes = match std::fs::read(&path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(SynthError::io(&path, e).into()),
        };
        let bad =
            |why: &str| ScenarioError::input(path.display().to_string(), format!("not a whole chunk: {why}"));
        if bytes.len() < 8 + 8 + 32 || &bytes[..8] != MAGIC {
            return Err(bad("no chunk magic"));
        }
        let (body, sum) = bytes.split_at(bytes.len() - 32);
        if Sha256::digest(body).as_slice() != sum {
            return Err(bad("its checksum does not match"));
        }
        let header_len = u64::from_le_bytes(body[8..16].try_into().expect("8 bytes")) as usize;
        let header: Header = body
            .get(16..16 + header_len)
            .and_then(|h| serde_json::from_slice(h).ok())
            .ok_or_else(|| bad("its header does not read"))?;
        if header.key != self.digest || header.chunk != chunk || header.dim != self.dim as u64 {
            return Err(ScenarioError::input(
                path.display().to_string(),
                "was made for another floor map or chunk: never reused",
            ));
        }
        let n = header.kept as usize;
        let data = &body[16 + header_len..];
        if data.len() != n * 16 + n * self.dim * 4 {
            return Err(bad("its sizes do not match its header"));
        }
        let (pos, desc) = data.split_at(n * 16);
        let f64s: Vec<f64> =
            pos.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().expect("8"))).collect();
        Ok(Some(Chunk {
            detected: header.detected,
            positions: f64s.chunks_exact(2).map(|p| [p[0], p[1]]).collect(),
            descriptors: desc.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().expect("4"))).collect(),
        }))
    }

    /// Keeps chunk `chunk`, atomically.
    pub(crate) fn save(&self, chunk: u64, c: &Chunk) -> Result<()> {
        let header = Header {
            key: self.digest.clone(),
            chunk,
            detected: c.detected,
            kept: c.positions.len() as u64,
            dim: self.dim as u64,
        };
        let header = serde_json::to_vec(&header).map_err(|e| write_error(&self.dir, &e.to_string()))?;
        let mut out =
            Vec::with_capacity(16 + header.len() + c.positions.len() * 16 + c.descriptors.len() * 4 + 32);
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&(header.len() as u64).to_le_bytes());
        out.extend_from_slice(&header);
        for p in &c.positions {
            out.extend_from_slice(&p[0].to_le_bytes());
            out.extend_from_slice(&p[1].to_le_bytes());
        }
        for v in &c.descriptors {
            out.extend_from_slice(&v.to_le_bytes());
        }
        let sum = Sha256::digest(&out);
        out.extend_from_slice(&sum);
        write_atomic(&self.file(chunk), &out)
    }
}

fn write_error(dir: &Path, why: &str) -> ScenarioError {
    ScenarioError::Output { path: dir.to_owned(), reason: why.to_owned() }
}
