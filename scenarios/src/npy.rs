//! NumPy `.npy` files. Writing: format 1.0, little-endian, C order, streamed to a temporary
//! sibling and renamed into place, so that a half-written array is never left under its name.
//! Reading: float32 matrices `[N, D]` ([`read_f32_matrix`]), for descriptor sets.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use koala_synth::SynthError;

use crate::Result;

/// An element type of an `.npy` file.
pub trait Element: Copy {
    /// NumPy's dtype string, e.g. `|u1`, `<i8`, `<f4`.
    const DESCR: &'static str;
    /// Appends the little-endian bytes of `self`.
    fn put(self, out: &mut Vec<u8>);
}

impl Element for u8 {
    const DESCR: &'static str = "|u1";
    fn put(self, out: &mut Vec<u8>) {
        out.push(self);
    }
}

impl Element for i64 {
    const DESCR: &'static str = "<i8";
    fn put(self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_le_bytes());
    }
}

impl Element for f32 {
    const DESCR: &'static str = "<f4";
    fn put(self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_le_bytes());
    }
}

/// The header of an array of `shape`, padded so that the data starts on a 64-byte boundary.
fn header<T: Element>(shape: &[usize]) -> Vec<u8> {
    let dims = match shape {
        [one] => format!("({one},)"),
        _ => format!("({})", shape.iter().map(usize::to_string).collect::<Vec<_>>().join(", ")),
    };
    let mut dict = format!("{{'descr': '{}', 'fortran_order': False, 'shape': {dims}, }}", T::DESCR);
    let unpadded = 10 + dict.len() + 1;
    dict.push_str(&" ".repeat(unpadded.next_multiple_of(64) - unpadded));
    dict.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out
}

/// Streams one array to `path`: push rows with [`NpyWriter::push`], then [`NpyWriter::finish`].
/// The leading dimension is counted as rows arrive; the file is renamed into place only when
/// finished.
pub struct NpyWriter<T: Element> {
    path: PathBuf,
    tmp: PathBuf,
    out: BufWriter<File>,
    row_shape: Vec<usize>,
    rows: usize,
    buf: Vec<u8>,
    _t: std::marker::PhantomData<T>,
}

impl<T: Element> NpyWriter<T> {
    /// Starts `path`, whose rows have `row_shape` (empty for a 1-D array of scalars).
    pub fn create(path: &Path, row_shape: &[usize]) -> Result<Self> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| SynthError::io(dir, e))?;
        }
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let tmp = path.with_file_name(format!(".{name}.partial"));
        let file = File::create(&tmp).map_err(|e| SynthError::io(&tmp, e))?;
        let mut out = BufWriter::with_capacity(1 << 20, file);
        // A placeholder header of the final length: the row count is patched in at the end,
        // and a count of up to 20 digits fits the padding.
        let mut shape = vec![usize::MAX];
        shape.extend_from_slice(row_shape);
        out.write_all(&header::<T>(&shape)).map_err(|e| SynthError::io(&tmp, e))?;
        Ok(Self {
            path: path.to_path_buf(),
            tmp,
            out,
            row_shape: row_shape.to_vec(),
            rows: 0,
            buf: Vec::new(),
            _t: std::marker::PhantomData,
        })
    }

    /// Appends one row of `row_shape.product()` values.
    pub fn push(&mut self, row: &[T]) -> Result<()> {
        let n: usize = self.row_shape.iter().product();
        if row.len() != n {
            return Err(crate::ScenarioError::Write {
                path: self.path.clone(),
                reason: format!("a row of {} values, expected {n}", row.len()),
            });
        }
        self.buf.clear();
        row.iter().for_each(|v| v.put(&mut self.buf));
        self.out.write_all(&self.buf).map_err(|e| SynthError::io(&self.tmp, e))?;
        self.rows += 1;
        Ok(())
    }

    /// Rows written so far.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Writes the final header and renames the file into place.
    pub fn finish(self) -> Result<PathBuf> {
        use std::io::{Seek, SeekFrom};
        let Self { path, tmp, out, row_shape, rows, .. } = self;
        let mut file = out.into_inner().map_err(|e| SynthError::io(&tmp, e.into_error()))?;
        let mut shape = vec![rows];
        shape.extend_from_slice(&row_shape);
        let mut head = header::<T>(&shape);
        let placeholder = {
            let mut s = vec![usize::MAX];
            s.extend_from_slice(&row_shape);
            header::<T>(&s).len()
        };
        // Same padded length: pad the dictionary with spaces before its newline.
        if head.len() < placeholder {
            let extra = placeholder - head.len();
            let nl = head.pop();
            head.extend(std::iter::repeat_n(b' ', extra));
            head.extend(nl);
            let len = (head.len() - 10) as u16;
            head[8..10].copy_from_slice(&len.to_le_bytes());
        }
        file.seek(SeekFrom::Start(0)).map_err(|e| SynthError::io(&tmp, e))?;
        file.write_all(&head).map_err(|e| SynthError::io(&tmp, e))?;
        file.sync_all().map_err(|e| SynthError::io(&tmp, e))?;
        drop(file);
        std::fs::rename(&tmp, &path).map_err(|e| SynthError::io(&path, e))?;
        koala_synth::dataset::sync_parent_dir(&path);
        Ok(path)
    }
}

/// Writes a whole array at once.
pub fn write<T: Element>(path: &Path, shape: &[usize], data: &[T]) -> Result<PathBuf> {
    let (rows, row_shape) = shape.split_first().map(|(r, s)| (*r, s)).unwrap_or((0, &[]));
    let n: usize = row_shape.iter().product();
    let mut w = NpyWriter::<T>::create(path, row_shape)?;
    if data.len() != rows * n {
        return Err(crate::ScenarioError::Write {
            path: path.to_owned(),
            reason: format!("{} values for shape {shape:?}", data.len()),
        });
    }
    for r in 0..rows {
        w.push(&data[r * n..(r + 1) * n])?;
    }
    w.finish()
}

/// Reads a `.npy` file of little-endian float32 `[N, D]` in C order (format 1.0, 2.0 or 3.0):
/// the values row-major, `N` and `D`. Errors name the file and the header field at fault.
pub fn read_f32_matrix(path: &Path) -> Result<(Vec<f32>, usize, usize)> {
    let bytes = std::fs::read(path).map_err(|e| SynthError::io(path, e))?;
    parse_f32_matrix(&bytes).map_err(|(field, reason)| crate::ScenarioError::Invalid {
        path: path.to_path_buf(),
        field: field.to_owned(),
        reason: format!("{reason} (expected a float32 [N, D] .npy file)"),
    })
}

/// A field of the file and why it is refused.
type Fault = (&'static str, String);

fn parse_f32_matrix(bytes: &[u8]) -> std::result::Result<(Vec<f32>, usize, usize), Fault> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(("magic", "no `\\x93NUMPY` magic".into()));
    }
    let (header_len, start): (usize, usize) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => {
            (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12)
        }
        v => return Err(("version", format!("format version {v} is not 1, 2 or 3"))),
    };
    let end = start
        .checked_add(header_len)
        .filter(|&e| e <= bytes.len())
        .ok_or(("header", "truncated".to_owned()))?;
    let header = std::str::from_utf8(&bytes[start..end]).map_err(|_| ("header", "not UTF-8".to_owned()))?;
    let descr = header_value(header, "descr")?;
    if !matches!(descr, "'<f4'" | "\"<f4\"") {
        return Err(("descr", format!("{descr}, expected '<f4' (little-endian float32)")));
    }
    let fortran = header_value(header, "fortran_order")?;
    if fortran != "False" {
        return Err(("fortran_order", format!("{fortran}, expected False (C order)")));
    }
    let shape = header_value(header, "shape")?;
    let dims: Vec<usize> = shape
        .trim_start_matches('(')
        .trim_end_matches(')')
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>().map_err(|_| ("shape", format!("`{s}` is not a size"))))
        .collect::<std::result::Result<_, _>>()?;
    let [n, d] = dims[..] else {
        return Err(("shape", format!("{shape}, expected two dimensions (N, D)")));
    };
    if d == 0 {
        return Err(("shape", format!("{shape}: D must be at least 1")));
    }
    let data = &bytes[end..];
    let expected =
        n.checked_mul(d).and_then(|v| v.checked_mul(4)).ok_or(("shape", format!("{shape} is too large")))?;
    if data.len() != expected {
        return Err((
            "data",
            format!("{} bytes, but `shape` {shape} of float32 needs {expected}", data.len()),
        ));
    }
    let values = data.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
    Ok((values, n, d))
}

/// The text of `key`'s value in a `.npy` header dict (`{'descr': '<f4', 'shape': (3, 2), …}`).
fn header_value<'a>(header: &'a str, key: &'static str) -> std::result::Result<&'a str, Fault> {
    let missing = || (key, "missing from the header".to_owned());
    let at = header
        .find(&format!("'{key}'"))
        .or_else(|| header.find(&format!("\"{key}\"")))
        .ok_or_else(missing)?;
    let rest = header[at + key.len() + 2..].trim_start();
    let rest = rest.strip_prefix(':').ok_or_else(missing)?.trim_start();
    let len = match rest.chars().next() {
        Some('(') => rest.find(')').map(|i| i + 1),
        Some(q @ ('\'' | '"')) => rest[1..].find(q).map(|i| i + 2),
        Some(_) => rest.find([',', '}']),
        None => None,
    }
    .ok_or((key, "unterminated value".to_owned()))?;
    Ok(rest[..len].trim())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn float32_matrices_read_back_and_bad_files_name_the_field() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d.npy");
        write::<f32>(&p, &[2, 3], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]).unwrap();
        assert_eq!(read_f32_matrix(&p).unwrap(), (vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 2, 3));
        let field = |bytes: &[u8]| parse_f32_matrix(bytes).unwrap_err().0;
        let good = std::fs::read(&p).unwrap();
        // The same file with one header text replaced by another of the same length.
        let with = |from: &str, to: &str| {
            let mut b = good.clone();
            let at = b.windows(from.len()).position(|w| w == from.as_bytes()).unwrap();
            b[at..at + to.len()].copy_from_slice(to.as_bytes());
            b
        };
        assert_eq!(field(&with("<f4", "<f8")), "descr");
        assert_eq!(field(&with("(2, 3)", "(6,  )")), "shape");
        assert_eq!(field(&with("(2, 3)", "(2, 4)")), "data");
        assert_eq!(field(&with("False", "True ")), "fortran_order");
        assert_eq!(field(b"PK\x03\x04 not npy"), "magic");
        assert_eq!(field(&good[..40]), "header");
        // The error names the file and the field.
        std::fs::write(&p, with("<f4", "<i8")).unwrap();
        let msg = read_f32_matrix(&p).unwrap_err().to_string();
        assert!(msg.contains("d.npy") && msg.contains("`descr`"), "{msg}");
    }

    #[test]
    fn header_is_aligned_and_parses_back() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.npy");
        write::<i64>(&p, &[3], &[1, -2, 3]).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        assert_eq!(&bytes[..8], b"\x93NUMPY\x01\x00");
        let hl = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
        assert!((10 + hl).is_multiple_of(64));
        let dict = std::str::from_utf8(&bytes[10..10 + hl]).unwrap();
        assert!(dict.contains("'descr': '<i8'") && dict.contains("'shape': (3,)"), "{dict}");
        assert_eq!(&bytes[10 + hl..], [1i64, -2, 3].iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<_>>());

        let p = dir.path().join("b.npy");
        let mut w = NpyWriter::<u8>::create(&p, &[2, 2]).unwrap();
        w.push(&[1, 2, 3, 4]).unwrap();
        w.push(&[5, 6, 7, 8]).unwrap();
        assert!(w.push(&[1]).is_err());
        w.finish().unwrap();
        let bytes = std::fs::read(&p).unwrap();
        let hl = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
        let dict = std::str::from_utf8(&bytes[10..10 + hl]).unwrap();
        assert!(dict.contains("'shape': (2, 2, 2)"), "{dict}");
        assert!(dict.ends_with('\n') && (10 + hl).is_multiple_of(64));
        assert_eq!(&bytes[10 + hl..], &[1, 2, 3, 4, 5, 6, 7, 8]);
        assert!(!dir.path().join(".b.npy.partial").exists());
    }
}
