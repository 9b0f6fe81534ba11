//! Read-only memory-mapped files and the slices that live in them ([`Slab`]): how a compact map
//! larger than RAM still queries (the kernel pages its sections in and out).
//!
//! This module is one of the few that allow `unsafe`: mapping a file is unsafe because another
//! process could change the file under the mapping. koala never writes a map in place (every
//! map file is written to a temporary beside it and renamed over it, so a live mapping keeps
//! the old file's pages); a map changed in place by another program is outside the contract,
//! and its checksum, checked when it is opened, catches a change made before then.
#![allow(unsafe_code)]

use std::fmt;
use std::ops::Deref;
use std::path::Path;
use std::sync::Arc;

use bytemuck::Pod;
use memmap2::Mmap;

use crate::error::{LocalizeError, Result};

/// A whole file mapped read-only (shared by every [`Slab`] cut from it).
#[derive(Clone)]
pub(crate) struct MappedFile(Arc<Mmap>);

impl MappedFile {
    /// Maps `path` read-only. Errors are [`LocalizeError::MapFile`] naming `path`.
    pub(crate) fn open(path: &Path) -> Result<Self> {
        let file = std::fs::File::open(path)
            .map_err(|e| LocalizeError::map_file(path, format!("cannot open: {e}")))?;
        // SAFETY: see the module docs; the mapping is read-only and koala replaces map files
        // by rename, never in place.
        let map = unsafe { Mmap::map(&file) }
            .map_err(|e| LocalizeError::map_file(path, format!("cannot map: {e}")))?;
        Ok(Self(Arc::new(map)))
    }

    /// The file's bytes.
    pub(crate) fn bytes(&self) -> &[u8] {
        &self.0
    }
}

/// Maps `file` writable (opened read and write, its length already set): how the streamed
/// compact map writer fills its temporary file in place, in any order, without holding it in
/// memory.
pub(crate) fn map_writable(file: &std::fs::File) -> std::io::Result<memmap2::MmapMut> {
    // SAFETY: the file is the writer's own temporary (created by it under a name with its
    // process id, renamed over the map only after the mapping is flushed and dropped); nothing
    // else truncates or writes it while it is mapped.
    unsafe { memmap2::MmapMut::map_mut(file) }
}

/// A slice of `T`, owned or inside a [`MappedFile`].
#[derive(Clone)]
pub(crate) enum Slab<T: Pod> {
    /// In memory.
    Owned(Vec<T>),
    /// `len` values from byte `offset` of the mapped file (bounds and alignment checked).
    Mapped { file: MappedFile, offset: usize, len: usize },
}

impl<T: Pod> Slab<T> {
    /// `len` values of `T` from byte `offset` of `file`. Errors (naming `what`, for the caller
    /// to attach the path): out of bounds, or an offset not aligned for `T`.
    pub(crate) fn mapped(
        file: &MappedFile,
        offset: usize,
        len: usize,
        what: &str,
    ) -> std::result::Result<Self, String> {
        let bytes =
            len.checked_mul(size_of::<T>()).ok_or_else(|| format!("{what}: {len} values overflow"))?;
        let end = offset.checked_add(bytes).ok_or_else(|| format!("{what}: offset {offset} overflows"))?;
        if end > file.bytes().len() {
            return Err(format!("{what}: bytes {offset}..{end} are past the end ({})", file.bytes().len()));
        }
        if !(file.bytes().as_ptr() as usize + offset).is_multiple_of(align_of::<T>()) {
            return Err(format!("{what}: offset {offset} is not aligned to {} bytes", align_of::<T>()));
        }
        Ok(Slab::Mapped { file: file.clone(), offset, len })
    }

    /// Whether the values live in a mapped file.
    pub(crate) fn is_mapped(&self) -> bool {
        matches!(self, Slab::Mapped { .. })
    }
}

impl<T: Pod> Deref for Slab<T> {
    type Target = [T];

    #[inline]
    fn deref(&self) -> &[T] {
        match self {
            Slab::Owned(v) => v,
            // Bounds and alignment were checked in `Slab::mapped`.
            Slab::Mapped { file, offset, len } => {
                bytemuck::cast_slice(&file.bytes()[*offset..*offset + *len * size_of::<T>()])
            }
        }
    }
}

impl<T: Pod> From<Vec<T>> for Slab<T> {
    fn from(v: Vec<T>) -> Self {
        Slab::Owned(v)
    }
}

impl<T: Pod> fmt::Debug for Slab<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let kind = if self.is_mapped() { "mapped" } else { "owned" };
        write!(f, "Slab<{}>({kind}, {} values)", std::any::type_name::<T>(), self.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mapped_slabs_read_the_file_and_refuse_bad_bounds_and_alignment() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f");
        let values: Vec<u32> = (0..100).collect();
        std::fs::write(&path, bytemuck::cast_slice::<u32, u8>(&values)).unwrap();
        let file = MappedFile::open(&path).unwrap();
        let s = Slab::<u32>::mapped(&file, 8, 10, "x").unwrap();
        assert_eq!(&s[..], &values[2..12]);
        assert!(s.is_mapped());
        assert!(Slab::<u32>::mapped(&file, 8, 99, "x").unwrap_err().contains("past the end"));
        assert!(Slab::<u32>::mapped(&file, 2, 1, "x").unwrap_err().contains("aligned"));
        assert!(Slab::<u32>::mapped(&file, usize::MAX - 1, 1, "x").is_err());
        let owned: Slab<u32> = values.clone().into();
        assert_eq!(&owned[..], &values[..]);
        assert!(MappedFile::open(&dir.path().join("missing")).is_err());
    }
}
