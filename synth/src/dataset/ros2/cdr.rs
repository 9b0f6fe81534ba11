//! ROS 2's CDR encoding (OMG XCDR1, little endian, the `rmw` default): a 4-byte encapsulation
//! header, then the fields in order, each primitive aligned to its own size counted from the end
//! of that header. Strings are a `u32` length that counts a trailing NUL, the bytes, the NUL;
//! sequences a `u32` count, then the elements; fixed arrays only the elements.

/// `CDR_LE`, no options.
const HEADER_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
/// `CDR_BE`, no options (read, never written).
const HEADER_BE: [u8; 4] = [0x00, 0x00, 0x00, 0x00];

/// Writes one CDR message.
pub(crate) struct CdrWriter {
    buf: Vec<u8>,
}

impl CdrWriter {
    pub fn new() -> Self {
        let mut buf = Vec::with_capacity(256);
        buf.extend_from_slice(&HEADER_LE);
        Self { buf }
    }

    fn align(&mut self, n: usize) {
        let at = self.buf.len() - HEADER_LE.len();
        self.buf.resize(self.buf.len() + (n - at % n) % n, 0);
    }

    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }

    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// A sequence's or string's length prefix.
    pub fn len(&mut self, n: usize) {
        self.u32(u32::try_from(n).expect("a ROS 2 sequence holds fewer than 2^32 elements"));
    }

    pub fn string(&mut self, s: &str) {
        self.len(s.len() + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }

    /// `uint8[]`.
    pub fn bytes(&mut self, b: &[u8]) {
        self.len(b.len());
        self.buf.extend_from_slice(b);
    }

    /// `float64[]` (with `count`) or `float64[N]` (without).
    pub fn f64s(&mut self, v: &[f64], count: bool) {
        if count {
            self.len(v.len());
        }
        for &x in v {
            self.f64(x);
        }
    }

    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}

/// Reads one CDR message; every read names what it was reading when the message ends early.
pub(crate) struct CdrReader<'a> {
    data: &'a [u8],
    at: usize,
    big_endian: bool,
}

/// Why a CDR message did not decode.
pub(crate) type CdrError = String;

impl<'a> CdrReader<'a> {
    pub fn new(data: &'a [u8]) -> Result<Self, CdrError> {
        let header: [u8; 4] = data
            .get(..4)
            .and_then(|h| h.try_into().ok())
            .ok_or_else(|| format!("{} bytes, shorter than the CDR header", data.len()))?;
        let big_endian = match header {
            HEADER_LE => false,
            HEADER_BE => true,
            other => return Err(format!("encapsulation {other:02x?} is not plain CDR (XCDR2 is not read)")),
        };
        Ok(Self { data: &data[4..], at: 0, big_endian })
    }

    fn take(&mut self, n: usize, align: usize, what: &str) -> Result<&'a [u8], CdrError> {
        let start = self.at + (align - self.at % align) % align;
        let end = start
            .checked_add(n)
            .filter(|&e| e <= self.data.len())
            .ok_or_else(|| format!("message ends at byte {} while reading `{what}`", self.data.len() + 4))?;
        self.at = end;
        Ok(&self.data[start..end])
    }

    pub fn u8(&mut self, what: &str) -> Result<u8, CdrError> {
        Ok(self.take(1, 1, what)?[0])
    }

    pub fn u32(&mut self, what: &str) -> Result<u32, CdrError> {
        let b: [u8; 4] = self.take(4, 4, what)?.try_into().expect("4 bytes");
        Ok(if self.big_endian { u32::from_be_bytes(b) } else { u32::from_le_bytes(b) })
    }

    pub fn i32(&mut self, what: &str) -> Result<i32, CdrError> {
        Ok(self.u32(what)? as i32)
    }

    pub fn f64(&mut self, what: &str) -> Result<f64, CdrError> {
        let b: [u8; 8] = self.take(8, 8, what)?.try_into().expect("8 bytes");
        Ok(if self.big_endian { f64::from_be_bytes(b) } else { f64::from_le_bytes(b) })
    }

    /// A length prefix, refused when it claims more bytes than the message has left.
    fn len(&mut self, element: usize, what: &str) -> Result<usize, CdrError> {
        let n = self.u32(what)? as usize;
        if n.saturating_mul(element) > self.data.len() - self.at {
            return Err(format!("`{what}` claims {n} elements, more than the message holds"));
        }
        Ok(n)
    }

    pub fn string(&mut self, what: &str) -> Result<String, CdrError> {
        let n = self.len(1, what)?;
        let b = self.take(n, 1, what)?;
        // The length counts the NUL; some writers leave it out of an empty string.
        let b = b.strip_suffix(&[0]).unwrap_or(b);
        String::from_utf8(b.to_vec()).map_err(|_| format!("`{what}` is not UTF-8"))
    }

    pub fn bytes(&mut self, what: &str) -> Result<Vec<u8>, CdrError> {
        let n = self.len(1, what)?;
        Ok(self.take(n, 1, what)?.to_vec())
    }

    /// `float64[]` (`count == None`) or `float64[N]`.
    pub fn f64s(&mut self, count: Option<usize>, what: &str) -> Result<Vec<f64>, CdrError> {
        let n = match count {
            Some(n) => n,
            None => self.len(8, what)?,
        };
        (0..n).map(|_| self.f64(what)).collect()
    }

    /// A sequence's element count.
    #[cfg(test)]
    pub fn count(&mut self, min_element_bytes: usize, what: &str) -> Result<usize, CdrError> {
        self.len(min_element_bytes.max(1), what)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fields_align_from_the_end_of_the_header() {
        let mut w = CdrWriter::new();
        w.u8(7);
        w.f64(1.5);
        w.string("ab");
        w.u8(1);
        w.u32(9);
        let b = w.finish();
        // header, u8, 7 pad, f64 (8..16), u32 len = 3 at 16, "ab\0" at 20..23, u8 at 23, u32 at 24.
        assert_eq!(&b[..5], &[0, 1, 0, 0, 7]);
        assert_eq!(b.len(), 4 + 28);
        let mut r = CdrReader::new(&b).unwrap();
        assert_eq!(r.u8("a").unwrap(), 7);
        assert_eq!(r.f64("b").unwrap(), 1.5);
        assert_eq!(r.string("c").unwrap(), "ab");
        assert_eq!(r.u8("d").unwrap(), 1);
        assert_eq!(r.u32("e").unwrap(), 9);
        let err = r.u32("f").unwrap_err();
        assert!(err.contains("`f`"), "{err}");
    }

    #[test]
    fn a_length_past_the_end_is_refused_not_allocated() {
        let mut w = CdrWriter::new();
        w.u32(u32::MAX);
        let b = w.finish();
        let err = CdrReader::new(&b).unwrap().bytes("data").unwrap_err();
        assert!(err.contains("`data`"), "{err}");
        assert!(CdrReader::new(&[0, 7, 0, 0]).is_err());
        assert!(CdrReader::new(&[0, 1]).is_err());
    }
}
