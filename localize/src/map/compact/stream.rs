//! A compact map written straight from keypoints read in batches ([`KeypointBatches`]),
//! never holding the whole map's f32 descriptors: how a map larger than RAM is built (a
//! 10 000 m² floor is about 300 M SEG-SIM keypoints, 36 GB of f32 descriptors).
//!
//! The source is read in passes, each in the same order: the count and origin; the IVF
//! training sample (the rows [`CompactMap::from_map`]'s index would sample); every row's list
//! and each dimension's largest magnitude (the i8 scale); then the keypoints and codes, written
//! into the file through a writable mapping. What stays in memory is 4 bytes a keypoint (its
//! list), 4 a slot (its row), the training sample and one batch. The file's bytes are those of
//! [`CompactMap::from_map`] then [`CompactMap::save`] on the same map: the same sample, the same
//! k-means, the same assignment and the same quantisation, in the same order.

use std::path::Path;

use sha2::{Digest, Sha256};

use super::COMPACT_CODES;
use super::file::{Header, Layout, encode_header, little_endian_only};
use crate::calibration::PixelCalibration;
use crate::error::{LocalizeError, Result};
use crate::geometry::ivf::{IVF_TILE, assign, lists_of, sample_indices, train_on_sample};
use crate::geometry::knn::{normalize, to_tiles};
use crate::geometry::sq8::{Sq8, code_offset};
use crate::geometry::{Codes, IvfParams};
use crate::map::file::{CHECKSUM_LEN, Header as MapHeader, PREAMBLE_LEN, write_atomically};
use crate::map::{MAP_FILE_MAGIC, MapConfig, MapKeypoint, MapStats};
use crate::mapped::map_writable;
use crate::method::{Method, ModelStamp};

use super::file::COMPACT_MAP_FILE_VERSION;

/// Everything a map says about itself but its keypoints and descriptors.
#[derive(Clone, Debug, PartialEq)]
pub struct MapInfo {
    /// The method that built it.
    pub method: Method,
    /// Calibration of the mapping images.
    pub calibration: PixelCalibration,
    /// Build statistics.
    pub stats: MapStats,
    /// The settings it was built with.
    pub config: MapConfig,
    /// The models its method ran.
    pub models: Vec<ModelStamp>,
}

/// What [`KeypointBatches::for_each_batch`] calls with each batch: its keypoints and their
/// descriptors, row-major.
pub type BatchFn<'a> = dyn FnMut(&[MapKeypoint], &[f32]) -> Result<()> + 'a;

/// A map's keypoints and their descriptors, in batches.
pub trait KeypointBatches {
    /// Calls `each(keypoints, descriptors)` for every batch in order (descriptors row-major,
    /// one row of the method's dimension a keypoint): the same batches in the same order on
    /// every call. An error from `each` or from reading ends the pass with it.
    fn for_each_batch(&self, each: &mut BatchFn<'_>) -> Result<()>;
}

/// What [`write_streamed`] wrote.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StreamedMap {
    /// Keypoints.
    pub keypoints: u64,
    /// IVF lists.
    pub lists: u64,
    /// File bytes.
    pub bytes: u64,
}

/// Writes the compact map of `source`'s keypoints, described by `info`, its index built with
/// `params` (`codes` i8; f32 becomes i8), atomically to `path` (see the module docs). Errors:
/// invalid `params`, pq4 codes, a batch whose descriptors do not match its keypoints, a
/// position that is not finite, more than 2³² − 2 keypoints, the source's own errors, and I/O
/// errors naming `path`.
pub fn write_streamed(
    info: &MapInfo,
    source: &dyn KeypointBatches,
    params: IvfParams,
    path: &Path,
) -> Result<StreamedMap> {
    little_endian_only(path)?;
    params.validate()?;
    let codes = if params.codes == Codes::F32 { COMPACT_CODES } else { params.codes };
    if codes != Codes::I8 {
        return Err(LocalizeError::invalid("index.codes", "a streamed compact map takes i8 codes"));
    }
    let params = params.with_codes(codes);
    let dim = info.method.descriptor_kind().dim();

    // 1. The count and the origin.
    let (mut n, mut origin_m) = (0usize, [f64::INFINITY; 2]);
    source.for_each_batch(&mut |kps, desc| {
        if desc.len() != kps.len() * dim {
            return Err(LocalizeError::shape("map.descriptors.data.len", kps.len() * dim, desc.len()));
        }
        for k in kps {
            origin_m = [origin_m[0].min(k.position_in_world_m[0]), origin_m[1].min(k.position_in_world_m[1])];
        }
        n += kps.len();
        Ok(())
    })?;
    if u32::try_from(n).map_or(true, |n| n == u32::MAX) {
        return Err(LocalizeError::invalid("knn.data", format!("{n} rows: at most 2^32 - 2")));
    }
    if n == 0 {
        origin_m = [0.0, 0.0];
    }
    if !origin_m.iter().all(|v| v.is_finite()) {
        return Err(LocalizeError::invalid("map.keypoints", "a position is not finite"));
    }

    // 2. The training sample, in sample order, normalised; then the centroids.
    let nlist = params.nlist.min(n);
    let picks = sample_indices(n, nlist, params.seed);
    let mut wanted: Vec<(u32, u32)> = picks.iter().enumerate().map(|(k, &i)| (i, k as u32)).collect();
    drop(picks);
    wanted.sort_unstable();
    let mut sample = vec![0.0f32; wanted.len() * dim];
    let (mut row0, mut next) = (0usize, 0usize);
    source.for_each_batch(&mut |kps, desc| {
        let end = row0 + kps.len();
        while next < wanted.len() && (wanted[next].0 as usize) < end {
            let (i, k) = (wanted[next].0 as usize - row0, wanted[next].1 as usize);
            let to = &mut sample[k * dim..(k + 1) * dim];
            to.copy_from_slice(&desc[i * dim..(i + 1) * dim]);
            normalize(to);
            next += 1;
        }
        row0 = end;
        Ok(())
    })?;
    drop(wanted);
    let centroids = train_on_sample(&sample, dim, nlist);
    drop(sample);
    let centroid_tiles = to_tiles::<IVF_TILE>(&centroids, dim);

    // 3. Every row's list, and each dimension's largest magnitude.
    let mut labels: Vec<u32> = Vec::with_capacity(n);
    let mut max_abs = vec![0.0f32; dim];
    source.for_each_batch(&mut |_, desc| {
        let rows = normalised(desc, dim);
        Sq8::fold_max_abs(&mut max_abs, &rows);
        labels.extend(assign(&rows, dim, &centroid_tiles, nlist));
        Ok(())
    })?;
    if labels.len() != n {
        return Err(LocalizeError::shape("keypoint batches (the same on every pass)", n, labels.len()));
    }
    let (list_starts, ids) = lists_of(&labels, nlist)?;
    let scale = Sq8::scales(&max_abs);
    let inv_scale: Vec<f32> = scale.iter().map(|s| 1.0 / s).collect();

    // 4. The file: preamble, header, the keypoint sections and codes from one more pass.
    let header = Header {
        map: MapHeader {
            method: info.method,
            descriptor_kind: info.method.descriptor_kind(),
            dim,
            calibration: info.calibration.clone(),
            keypoint_count: n as u64,
            stats: info.stats.clone(),
            config: info.config.clone(),
            models: info.models.clone(),
        },
        origin_m,
        index: params,
        lists: nlist as u64,
        slots: ids.len() as u64,
    };
    let (header_bytes, layout) = encode_header(&header)?;
    let total = layout.end + CHECKSUM_LEN;
    let mut failure = None;
    let written = write_atomically(path, |f| {
        f.set_len(total as u64)?;
        let mut out = map_writable(f)?;
        out[..8].copy_from_slice(MAP_FILE_MAGIC);
        out[8..12].copy_from_slice(&COMPACT_MAP_FILE_VERSION.to_le_bytes());
        out[12..PREAMBLE_LEN].copy_from_slice(&(header_bytes.len() as u64).to_le_bytes());
        out[PREAMBLE_LEN..PREAMBLE_LEN + header_bytes.len()].copy_from_slice(&header_bytes);
        let starts: Vec<u64> = list_starts.iter().map(|&s| s as u64).collect();
        let fixed: [(usize, &[u8]); 4] = [
            (3, bytemuck::cast_slice(&centroids)),
            (4, bytemuck::cast_slice(&starts)),
            (5, bytemuck::cast_slice(&inv_scale)),
            (6, bytemuck::cast_slice(&ids)),
        ];
        for (section, bytes) in fixed {
            let (start, len) = layout.sections[section];
            out[start..start + len].copy_from_slice(bytes);
        }
        let keypoints = KeypointSections { layout: &layout, origin_m, dim, scale: &scale };
        if let Err(e) = keypoints.fill(&mut out, source, &labels, &list_starts) {
            failure = Some(e);
            return Err(std::io::Error::other("a keypoint batch failed"));
        }
        let digest = Sha256::digest(&out[..layout.end]);
        out[layout.end..].copy_from_slice(&digest);
        out.flush()
    });
    match (written, failure) {
        (Err(_), Some(e)) | (Ok(()), Some(e)) => Err(e),
        (Err(e), None) => Err(e),
        (Ok(()), None) => Ok(StreamedMap { keypoints: n as u64, lists: nlist as u64, bytes: total as u64 }),
    }
}

/// The rows of `desc`, L2-normalised, as the index normalises them.
fn normalised(desc: &[f32], dim: usize) -> Vec<f32> {
    let mut rows = desc.to_vec();
    rows.chunks_exact_mut(dim).for_each(normalize);
    rows
}

/// Where the keypoint sections and the codes go.
struct KeypointSections<'a> {
    layout: &'a Layout,
    origin_m: [f64; 2],
    dim: usize,
    scale: &'a [f32],
}

impl KeypointSections<'_> {
    /// Positions, member counts, spreads and i8 codes of every keypoint, from one more pass;
    /// a row's slot is its list's next, in ascending row order, as [`lists_of`] deals them.
    fn fill(
        &self,
        out: &mut [u8],
        source: &dyn KeypointBatches,
        labels: &[u32],
        list_starts: &[usize],
    ) -> Result<()> {
        let [(positions, _), (members, _), (spreads, _), ..] = self.layout.sections;
        let codes = self.layout.sections[7].0;
        let padded = Sq8::padded_dim(self.dim);
        let mut fill: Vec<usize> = list_starts[..list_starts.len().saturating_sub(1)].to_vec();
        let mut i = 0usize;
        source.for_each_batch(&mut |kps, desc| {
            if i + kps.len() > labels.len() || desc.len() != kps.len() * self.dim {
                return Err(LocalizeError::invalid(
                    "keypoint batches",
                    "not the same on every pass: a batch changed between the passes",
                ));
            }
            let rows = normalised(desc, self.dim);
            for (k, row) in kps.iter().zip(rows.chunks_exact(self.dim)) {
                let x = (k.position_in_world_m[0] - self.origin_m[0]) as f32;
                let y = (k.position_in_world_m[1] - self.origin_m[1]) as f32;
                if !(x.is_finite() && y.is_finite()) {
                    return Err(LocalizeError::invalid("map.keypoints", "a position is not finite"));
                }
                out[positions + 8 * i..][..4].copy_from_slice(&x.to_le_bytes());
                out[positions + 8 * i + 4..][..4].copy_from_slice(&y.to_le_bytes());
                out[members + 4 * i..][..4].copy_from_slice(&k.member_count.to_le_bytes());
                out[spreads + 4 * i..][..4].copy_from_slice(&(k.spread_m as f32).to_le_bytes());
                let list = labels[i] as usize;
                let slot = fill[list];
                fill[list] += 1;
                let tile = codes + (slot / IVF_TILE) * IVF_TILE * padded;
                for (d, (&v, &s)) in row.iter().zip(self.scale).enumerate() {
                    out[tile + code_offset::<IVF_TILE>(d, slot % IVF_TILE)] = Sq8::code(v, s) as u8;
                }
                i += 1;
            }
            Ok(())
        })?;
        if i != labels.len() {
            return Err(LocalizeError::shape("keypoint batches (the same on every pass)", labels.len(), i));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use std::cell::Cell;

    use super::*;
    use crate::map::Map;
    use crate::map::compact::tests::sim_map;
    use crate::map::compact::{CompactMap, compact_ivf_params};

    /// A map's keypoints in batches of `batch`; after `break_after` passes its batches lose a
    /// keypoint (a source that is not the same on every pass).
    struct Batches<'a> {
        map: &'a Map,
        batch: usize,
        passes: Cell<usize>,
        break_after: usize,
    }

    impl<'a> Batches<'a> {
        fn new(map: &'a Map, batch: usize) -> Self {
            Self { map, batch, passes: Cell::new(0), break_after: usize::MAX }
        }
    }

    impl KeypointBatches for Batches<'_> {
        fn for_each_batch(&self, each: &mut BatchFn<'_>) -> Result<()> {
            let dim = self.map.descriptors.kind.dim();
            let pass = self.passes.get();
            self.passes.set(pass + 1);
            let n = if pass >= self.break_after { self.map.len() - 1 } else { self.map.len() };
            for start in (0..n).step_by(self.batch) {
                let end = (start + self.batch).min(n);
                each(&self.map.keypoints[start..end], &self.map.descriptors.data[start * dim..end * dim])?;
            }
            Ok(())
        }
    }

    fn info(map: &Map) -> MapInfo {
        MapInfo {
            method: map.method,
            calibration: map.calibration.clone(),
            stats: map.stats.clone(),
            config: map.config.clone(),
            models: map.models.clone(),
        }
    }

    #[test]
    fn streamed_maps_are_the_bytes_of_a_compact_map_made_in_memory() {
        let dir = tempfile::tempdir().unwrap();
        for (n, params) in [
            (6000, compact_ivf_params(6000)),
            (300, IvfParams::new(7, 3)),
            (5, IvfParams::new(16, 16)),
            (0, compact_ivf_params(0)),
        ] {
            let map = sim_map(n, n as u64 + 1);
            let in_memory = dir.path().join(format!("memory-{n}.koalamap"));
            CompactMap::from_map(&map, params).unwrap().save(&in_memory).unwrap();
            let expected = std::fs::read(&in_memory).unwrap();
            for batch in [1, 97, 4096, n.max(1)] {
                let path = dir.path().join(format!("streamed-{n}-{batch}.koalamap"));
                let written = write_streamed(&info(&map), &Batches::new(&map, batch), params, &path).unwrap();
                let got = std::fs::read(&path).unwrap();
                assert!(got == expected, "{n} keypoints in batches of {batch}: the bytes differ");
                assert_eq!(written.bytes, got.len() as u64);
                assert_eq!(written.keypoints, n as u64);
            }
            let opened = CompactMap::open(&dir.path().join(format!("streamed-{n}-97.koalamap"))).unwrap();
            assert_eq!(opened.len(), n);
        }
    }

    #[test]
    fn bad_sources_and_settings_are_refused_and_leave_no_file() {
        let dir = tempfile::tempdir().unwrap();
        let map = sim_map(500, 3);
        let path = dir.path().join("m.koalamap");
        let pq4 = compact_ivf_params(500).with_codes(Codes::Pq4);
        let e = write_streamed(&info(&map), &Batches::new(&map, 64), pq4, &path).unwrap_err().to_string();
        assert!(e.contains("index.codes"), "{e}");
        let e = write_streamed(&info(&map), &Batches::new(&map, 64), IvfParams::new(4, 9), &path)
            .unwrap_err()
            .to_string();
        assert!(e.contains("index.nprobe"), "{e}");
        // Descriptors of another dimension than the method's.
        let mut sift = map.clone();
        sift.method = Method::SiftSift;
        let e = write_streamed(&info(&sift), &Batches::new(&map, 64), compact_ivf_params(500), &path)
            .unwrap_err()
            .to_string();
        assert!(e.contains("map.descriptors.data.len"), "{e}");
        // Batches that change between the passes, at each pass.
        for pass in 1..4 {
            let source = Batches { break_after: pass, ..Batches::new(&map, 64) };
            let e =
                write_streamed(&info(&map), &source, compact_ivf_params(500), &path).unwrap_err().to_string();
            assert!(e.contains("every pass") || e.contains("a batch changed"), "pass {pass}: {e}");
        }
        // A position that is not finite.
        let mut far = map.clone();
        far.keypoints[7].position_in_world_m[1] = f64::NAN;
        let e = write_streamed(&info(&far), &Batches::new(&far, 64), compact_ivf_params(500), &path)
            .unwrap_err()
            .to_string();
        assert!(e.contains("map.keypoints") && e.contains("not finite"), "{e}");
        assert!(!path.exists());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0, "no temporary left behind");
    }
}
