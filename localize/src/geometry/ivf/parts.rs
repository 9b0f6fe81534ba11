//! The parts of an IVF index that a compact map stores ([`IvfParts`]), and the index rebuilt
//! from them with every check a forged file needs.

use super::{IVF_TILE, IvfIndex, IvfParams, PAD};
use crate::geometry::knn::to_tiles;
use crate::geometry::pq4::Pq4;
use crate::geometry::sq8::{Codes, Sq8};
use crate::mapped::Slab;

impl IvfIndex {
    /// An IVF-SQ8 or IVF-PQ4 index (by `params.codes`) from its parts as a compact map stores
    /// them (see [`IvfParts`]), with no f32 rows: candidates are re-ranked by their decoded i8
    /// codes. Errors (a message for the
    /// caller to attach the file to) when the parts do not fit together: list starts that are
    /// not ascending multiples of the tile or do not end at the slot count, a row index out of
    /// range, a code, codebook or centroid count that does not match, parts of other codes
    /// than `params.codes`, a row in no slot or in two (this reads every id).
    pub(crate) fn from_parts(
        parts: IvfParts,
        dim: usize,
        len: usize,
        params: IvfParams,
    ) -> std::result::Result<Self, String> {
        let IvfParts { centroids, list_starts, ids, inv_scale, codes, pq4 } = parts;
        if pq4.is_some() != (params.codes == Codes::Pq4) || params.codes == Codes::F32 {
            return Err(format!("index: {:?} codes with the parts of another kind", params.codes));
        }
        if dim == 0 || inv_scale.len() != dim {
            return Err(format!("index: {} scales for dimension {dim}", inv_scale.len()));
        }
        let nlist = list_starts.len().checked_sub(1).ok_or("index: no list starts")?;
        if nlist != params.nlist.min(len) || centroids.len() != nlist * dim {
            return Err(format!(
                "index: {nlist} lists and {} centroid values for nlist {} over {len} rows",
                centroids.len(),
                params.nlist
            ));
        }
        if list_starts[0] != 0
            || list_starts.windows(2).any(|w| w[1] < w[0] || !w[1].is_multiple_of(IVF_TILE))
        {
            return Err("index: list starts are not ascending multiples of 32 from 0".into());
        }
        let slots = list_starts[nlist];
        if ids.len() != slots || codes.len() != slots * Sq8::padded_dim(dim) {
            return Err(format!("index: {} ids and {} code bytes for {slots} slots", ids.len(), codes.len()));
        }
        if !inv_scale.iter().all(|v| v.is_finite() && *v > 0.0) || !centroids.iter().all(|v| v.is_finite()) {
            return Err("index: a scale or centroid is not finite".into());
        }
        // One bit a row: 12.5 MB at 10^8 rows.
        let mut seen = vec![0u64; len.div_ceil(64)];
        for &id in ids.iter().filter(|&&id| id != PAD) {
            let (word, bit) = (id as usize / 64, 1u64 << (id % 64));
            match seen.get_mut(word) {
                Some(w) if (id as usize) < len && *w & bit == 0 => *w |= bit,
                Some(_) if (id as usize) < len => return Err(format!("index: row {id} is in two slots")),
                _ => return Err(format!("index: row {id} is out of range ({len} rows)")),
            }
        }
        if let Some(missing) = (0..len).find(|&r| seen[r / 64] & (1u64 << (r % 64)) == 0) {
            return Err(format!("index: row {missing} is in no list"));
        }
        let pq4 = match pq4 {
            Some((codebooks, blocks)) => {
                let ascending = codebooks.chunks(16).all(|b| b.windows(2).all(|w| w[0] <= w[1]));
                if codebooks.len() != Pq4::codebook_len(dim)
                    || !codebooks.iter().all(|v| v.is_finite())
                    || !ascending
                {
                    return Err(format!(
                        "index: {} 4-bit codebook values for dimension {dim}, or one not finite or out of order",
                        codebooks.len()
                    ));
                }
                if blocks.len() != slots / IVF_TILE * Pq4::block_bytes(dim) {
                    return Err(format!("index: {} bytes of 4-bit codes for {slots} slots", blocks.len()));
                }
                Some(Box::new(Pq4 { subs: Pq4::subs_for(dim), codebooks, blocks }))
            }
            None => None,
        };
        let centroid_tiles = to_tiles::<IVF_TILE>(&centroids, dim);
        let sq8 = Sq8 { inv_scale, padded: Sq8::padded_dim(dim), tiles: codes, rows: None };
        Ok(Self {
            dim,
            len,
            nlist,
            params,
            centroids,
            centroid_tiles,
            list_starts,
            ids,
            tiles: Vec::new(),
            sq8: Some(Box::new(sq8)),
            pq4,
        })
    }

    /// The parts a compact map stores: `None` with f32 rows.
    pub(crate) fn parts(&self) -> Option<IvfPartsRef<'_>> {
        let sq8 = self.sq8.as_deref()?;
        Some(IvfPartsRef {
            centroids: &self.centroids,
            list_starts: &self.list_starts,
            ids: &self.ids,
            inv_scale: &sq8.inv_scale,
            codes: &sq8.tiles,
            pq4: self.pq4.as_deref().map(|p| (p.codebooks.as_slice(), &*p.blocks)),
        })
    }
}

/// What a compact map stores of an IVF-SQ8 index, owned or mapped.
pub(crate) struct IvfParts {
    /// Unit centroids, row-major (`nlist × dim`).
    pub(crate) centroids: Vec<f32>,
    /// Slot ranges of the lists (`nlist + 1` ascending multiples of 32).
    pub(crate) list_starts: Vec<usize>,
    /// Row index of every slot (`u32::MAX` in padding).
    pub(crate) ids: Slab<u32>,
    /// `1 / s_d` per dimension.
    pub(crate) inv_scale: Vec<f32>,
    /// The i8 codes by slot: in tiles of 32 slots by pairs of dimensions with i8 codes, a
    /// slot's code contiguous with pq4 codes (see [`Sq8`]).
    pub(crate) codes: Slab<i8>,
    /// With pq4 codes: the codebooks and the 4-bit codes by block (see [`Pq4`]).
    pub(crate) pq4: Option<(Vec<f32>, Slab<u8>)>,
}

/// [`IvfParts`] borrowed from an index, for writing.
pub(crate) struct IvfPartsRef<'a> {
    pub(crate) centroids: &'a [f32],
    pub(crate) list_starts: &'a [usize],
    pub(crate) ids: &'a [u32],
    pub(crate) inv_scale: &'a [f32],
    pub(crate) codes: &'a [i8],
    pub(crate) pq4: Option<(&'a [f32], &'a [u8])>,
}
