//! The compact map file (format version 2; layout in [`CompactMap::save`]).

use std::io::{Read, Write};
use std::path::Path;

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::CompactMap;
use crate::error::{LocalizeError, Result};
use crate::geometry::pq4::BLOCK;
use crate::geometry::{Codes, IvfIndex, IvfParams, IvfParts, KnnIndex};
use crate::map::MAP_FILE_MAGIC;
use crate::map::file::{CHECKSUM_LEN, Header as MapHeader, PREAMBLE_LEN, read_preamble, write_atomically};
use crate::mapped::{MappedFile, Slab};

/// The format version of a compact map file (a full map is version 1).
pub const COMPACT_MAP_FILE_VERSION: u32 = 2;
/// Every section starts at a multiple of this.
const ALIGN: usize = 64;

/// The JSON header: the full map's, and the compact layout's counts.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct Header {
    pub(super) map: MapHeader,
    pub(super) origin_m: [f64; 2],
    pub(super) index: IvfParams,
    pub(super) lists: u64,
    pub(super) slots: u64,
}

impl Header {
    /// Whether the index has pq4 codes (and the file their two sections).
    fn is_pq4(&self) -> bool {
        self.index.codes == Codes::Pq4
    }
}

/// Sections of the layout (the last two only with pq4 codes).
pub(super) const SECTIONS: usize = 10;

/// Byte ranges of the sections, in file order.
pub(super) struct Layout {
    /// (start, length) of positions, members, spreads, centroids, list starts, scales, ids,
    /// i8 codes, then with pq4 codes the 4-bit codebooks and codes (empty, and not padded to,
    /// with i8 codes: such a file is laid out as before they existed).
    pub(super) sections: [(usize, usize); SECTIONS],
    /// Where the checksum starts.
    pub(super) end: usize,
}

impl Layout {
    /// The layout for a header of `header_len` bytes and these counts; `None` on overflow.
    pub(super) fn new(
        header_len: usize,
        n: u64,
        dim: usize,
        lists: u64,
        slots: u64,
        pq4: bool,
    ) -> Option<Self> {
        let (n, lists, slots) =
            (usize::try_from(n).ok()?, usize::try_from(lists).ok()?, usize::try_from(slots).ok()?);
        let padded = dim.checked_next_multiple_of(2)?;
        let lengths = [
            n.checked_mul(8)?,
            n.checked_mul(4)?,
            n.checked_mul(4)?,
            lists.checked_mul(dim)?.checked_mul(4)?,
            lists.checked_add(1)?.checked_mul(8)?,
            dim.checked_mul(4)?,
            slots.checked_mul(4)?,
            slots.checked_mul(padded)?,
            // Pq4's sizes are `padded · 16` (codebook values, block bytes), checked here first.
            if pq4 { padded.checked_mul(16)?.checked_mul(4)? } else { 0 },
            if pq4 { (slots / BLOCK).checked_mul(padded.checked_mul(16)?)? } else { 0 },
        ];
        let mut at = PREAMBLE_LEN.checked_add(header_len)?;
        let mut sections = [(0, 0); SECTIONS];
        for (i, (s, len)) in sections.iter_mut().zip(lengths).enumerate() {
            let start = if i >= 8 && len == 0 { at } else { at.checked_next_multiple_of(ALIGN)? };
            *s = (start, len);
            at = start.checked_add(len)?;
        }
        Some(Self { sections, end: at })
    }
}

fn header_of(map: &CompactMap) -> Header {
    Header {
        map: MapHeader {
            method: map.method,
            descriptor_kind: map.method.descriptor_kind(),
            dim: map.index.dim(),
            calibration: map.calibration.clone(),
            keypoint_count: map.len() as u64,
            stats: map.stats.clone(),
            config: map.config.clone(),
            models: map.models.clone(),
        },
        origin_m: map.origin_m,
        index: map.index.params(),
        lists: map.index.nlist() as u64,
        slots: map.index.slots() as u64,
    }
}

/// The header's bytes and the layout they give the sections.
fn encoded_header(map: &CompactMap) -> Result<(Vec<u8>, Layout)> {
    encode_header(&header_of(map))
}

/// `h`'s bytes and the layout they give the sections (also the streamed writer's).
pub(super) fn encode_header(h: &Header) -> Result<(Vec<u8>, Layout)> {
    let bytes = serde_json::to_vec(h)
        .map_err(|e| LocalizeError::invalid("map", format!("header does not serialise: {e}")))?;
    let layout = Layout::new(bytes.len(), h.map.keypoint_count, h.map.dim, h.lists, h.slots, h.is_pq4())
        .ok_or_else(|| LocalizeError::invalid("map", "sizes overflow"))?;
    Ok((bytes, layout))
}

pub(super) fn little_endian_only(path: &Path) -> Result<()> {
    if cfg!(target_endian = "big") {
        return Err(LocalizeError::map_file(
            path,
            "compact maps are little-endian and read in place: not on this host",
        ));
    }
    Ok(())
}

pub(super) fn file_len(map: &CompactMap) -> Result<u64> {
    Ok((encoded_header(map)?.1.end + CHECKSUM_LEN) as u64)
}

/// Hashes everything written through it.
struct Hashing<W: Write> {
    inner: W,
    hasher: Sha256,
    at: usize,
}

impl<W: Write> Hashing<W> {
    fn put(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        self.hasher.update(bytes);
        self.at += bytes.len();
        self.inner.write_all(bytes)
    }

    fn pad_to(&mut self, at: usize) -> std::io::Result<()> {
        let zeros = [0u8; ALIGN];
        while self.at < at {
            let n = (at - self.at).min(ALIGN);
            self.put(&zeros[..n])?;
        }
        Ok(())
    }
}

pub(super) fn save(map: &CompactMap, path: &Path) -> Result<()> {
    little_endian_only(path)?;
    let (header, layout) = encoded_header(map)?;
    let parts =
        map.index.parts().ok_or_else(|| LocalizeError::invalid("map.index", "f32 rows, not codes"))?;
    let starts: Vec<u64> = parts.list_starts.iter().map(|&s| s as u64).collect();
    let (codebooks, blocks) = parts.pq4.unwrap_or((&[], &[]));
    let sections: [&[u8]; SECTIONS] = [
        bytemuck::cast_slice(&map.positions),
        bytemuck::cast_slice(&map.member_count),
        bytemuck::cast_slice(&map.spread_m),
        bytemuck::cast_slice(parts.centroids),
        bytemuck::cast_slice(&starts),
        bytemuck::cast_slice(parts.inv_scale),
        bytemuck::cast_slice(parts.ids),
        bytemuck::cast_slice(parts.codes),
        bytemuck::cast_slice(codebooks),
        blocks,
    ];
    write_atomically(path, |f| {
        let mut w =
            Hashing { inner: std::io::BufWriter::with_capacity(1 << 20, f), hasher: Sha256::new(), at: 0 };
        w.put(MAP_FILE_MAGIC)?;
        w.put(&COMPACT_MAP_FILE_VERSION.to_le_bytes())?;
        w.put(&(header.len() as u64).to_le_bytes())?;
        w.put(&header)?;
        for (&(start, len), bytes) in layout.sections.iter().zip(sections) {
            debug_assert_eq!(len, bytes.len());
            w.pad_to(start)?;
            w.put(bytes)?;
        }
        let digest = w.hasher.finalize();
        w.inner.write_all(&digest)?;
        w.inner.flush()
    })
}

/// Whether `path` starts as a compact map file (magic and version 2); any read error is the
/// caller's to report through its own loader, except a missing or unreadable file.
pub(super) fn is_compact(path: &Path) -> Result<bool> {
    let mut head = [0u8; 12];
    let mut f =
        std::fs::File::open(path).map_err(|e| LocalizeError::map_file(path, format!("cannot read: {e}")))?;
    let mut got = 0;
    while got < head.len() {
        match f.read(&mut head[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) => return Err(LocalizeError::map_file(path, format!("cannot read: {e}"))),
        }
    }
    Ok(got == 12 && &head[..8] == MAP_FILE_MAGIC && head[8..12] == COMPACT_MAP_FILE_VERSION.to_le_bytes())
}

pub(super) fn open(path: &Path) -> Result<CompactMap> {
    little_endian_only(path)?;
    let file = MappedFile::open(path)?;
    decode(&file, path)
}

fn decode(file: &MappedFile, path: &Path) -> Result<CompactMap> {
    let bad = |reason: String| LocalizeError::map_file(path, reason);
    let bytes = file.bytes();
    let header_end = read_preamble(bytes, path, MAP_FILE_MAGIC, COMPACT_MAP_FILE_VERSION, "map")?;
    let header: std::result::Result<Header, _> = serde_json::from_slice(&bytes[PREAMBLE_LEN..header_end]);
    let layout = match &header {
        Ok(h) => {
            let layout = Layout::new(
                header_end - PREAMBLE_LEN,
                h.map.keypoint_count,
                h.map.dim,
                h.lists,
                h.slots,
                h.is_pq4(),
            )
            .ok_or_else(|| bad(format!("header counts overflow: {} keypoints", h.map.keypoint_count)))?;
            let expected =
                layout.end.checked_add(CHECKSUM_LEN).ok_or_else(|| bad("header counts overflow".into()))?;
            if expected > bytes.len() {
                return Err(bad(format!(
                    "truncated: {} bytes, the header describes {expected}",
                    bytes.len()
                )));
            }
            if expected < bytes.len() {
                return Err(bad(format!(
                    "{} trailing bytes after the data the header describes",
                    bytes.len() - expected
                )));
            }
            Some(layout)
        }
        Err(_) => None,
    };
    let body_end = bytes.len() - CHECKSUM_LEN;
    if Sha256::digest(&bytes[..body_end]).as_slice() != &bytes[body_end..] {
        return Err(bad("checksum mismatch: the file is corrupt".into()));
    }
    let h = header.map_err(|e| bad(format!("malformed header: {e}")))?;
    let layout = layout.expect("a parsed header has a layout");
    check_compact_header(&h).map_err(|e| bad(format!("header: {e}")))?;
    let n = h.map.keypoint_count as usize;
    let positions = section::<f32>(file, &layout, 0, "positions").map_err(bad)?;
    let member_count = section::<u32>(file, &layout, 1, "member counts").map_err(bad)?;
    let spread_m = section::<f32>(file, &layout, 2, "spreads").map_err(bad)?;
    let centroids = section::<f32>(file, &layout, 3, "centroids").map_err(bad)?.to_vec();
    let list_starts: Vec<usize> = section::<u64>(file, &layout, 4, "list starts")
        .map_err(bad)?
        .iter()
        .map(|&v| usize::try_from(v).unwrap_or(usize::MAX))
        .collect();
    let inv_scale = section::<f32>(file, &layout, 5, "scales").map_err(bad)?.to_vec();
    let ids = section::<u32>(file, &layout, 6, "slot rows").map_err(bad)?;
    let codes = section::<i8>(file, &layout, 7, "codes").map_err(bad)?;
    let pq4 = if h.is_pq4() {
        let codebooks = section::<f32>(file, &layout, 8, "4-bit codebooks").map_err(bad)?.to_vec();
        Some((codebooks, section::<u8>(file, &layout, 9, "4-bit codes").map_err(bad)?))
    } else {
        None
    };
    if let Some(i) = positions.iter().position(|v| !v.is_finite()) {
        return Err(bad(format!("keypoint {}: position is not finite", i / 2)));
    }
    if let Some(i) = spread_m.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
        return Err(bad(format!("keypoint {i}: spread is not finite and non-negative")));
    }
    let parts = IvfParts { centroids, list_starts, ids, inv_scale, codes, pq4 };
    let index = IvfIndex::from_parts(parts, h.map.dim, n, h.index).map_err(bad)?;
    Ok(CompactMap {
        method: h.map.method,
        calibration: h.map.calibration,
        stats: h.map.stats,
        config: h.map.config,
        models: h.map.models,
        origin_m: h.origin_m,
        positions,
        member_count,
        spread_m,
        index,
    })
}

/// Section `i` of the layout as a slice of `T` (its byte length is a whole number of them).
fn section<T: bytemuck::Pod>(
    file: &MappedFile,
    layout: &Layout,
    i: usize,
    what: &str,
) -> std::result::Result<Slab<T>, String> {
    let (start, len) = layout.sections[i];
    Slab::mapped(file, start, len / size_of::<T>(), what)
}

/// The header's own consistency: what a full map's must hold ([`MapHeader::check`]), a valid index
/// setting, a finite origin, and the lists an index over these rows has.
fn check_compact_header(h: &Header) -> std::result::Result<(), String> {
    h.map.check()?;
    h.index.validate().map_err(|e| e.to_string())?;
    if h.index.codes == Codes::F32 {
        return Err("index.codes: f32, but a compact map stores i8 or pq4 codes".into());
    }
    if !h.origin_m.iter().all(|v| v.is_finite()) {
        return Err("origin_m is not finite".into());
    }
    if h.lists != (h.index.nlist as u64).min(h.map.keypoint_count) {
        return Err(format!(
            "lists {} for nlist {} over {} keypoints",
            h.lists, h.index.nlist, h.map.keypoint_count
        ));
    }
    Ok(())
}

/// (positions, slot rows) section starts for these counts, for the tests' forgeries.
#[cfg(test)]
pub(super) fn test_layout(header_len: usize, n: u64, dim: usize, lists: u64, slots: u64) -> (usize, usize) {
    let l = Layout::new(header_len, n, dim, lists, slots, false).expect("layout");
    (l.sections[0].0, l.sections[6].0)
}

/// The pq4 codebooks' section start for these counts, for the tests' forgeries.
#[cfg(test)]
pub(super) fn test_pq4_codebooks(header_len: usize, n: u64, dim: usize, lists: u64, slots: u64) -> usize {
    Layout::new(header_len, n, dim, lists, slots, true).expect("layout").sections[8].0
}
