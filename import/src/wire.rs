//! The two wire formats ROS messages come in: ROS1's serialisation (little-endian,
//! packed, `u32` lengths) and ROS2's CDR (an encapsulation header, then every primitive
//! aligned to its size, strings with a NUL). One reader serves both, so each message is
//! decoded once, field by field, in `messages`.

/// How a message's bytes are laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Encoding {
    /// ROS1 (`rosbag` files and MCAP's `ros1` message encoding).
    Ros1,
    /// ROS2's CDR (MCAP's `cdr` message encoding), little- or big-endian.
    Cdr,
}

/// A message that does not decode: what was being read and where.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WireError(pub String);

impl std::fmt::Display for WireError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

pub type WireResult<T> = Result<T, WireError>;

/// A cursor over one message's bytes.
#[derive(Debug)]
pub struct WireReader<'a> {
    encoding: Encoding,
    bytes: &'a [u8],
    position: usize,
    /// CDR aligns relative to the end of the 4-byte encapsulation header.
    origin: usize,
    big_endian: bool,
}

impl<'a> WireReader<'a> {
    /// A reader over `bytes`; for CDR, checks and skips the encapsulation header.
    pub fn new(encoding: Encoding, bytes: &'a [u8]) -> WireResult<Self> {
        let mut reader = Self { encoding, bytes, position: 0, origin: 0, big_endian: false };
        if encoding == Encoding::Cdr {
            let header = reader.take(4, "the CDR encapsulation header")?;
            reader.big_endian = match [header[0], header[1]] {
                [0, 0] | [0, 2] => true,
                [0, 1] | [0, 3] => false,
                other => return Err(WireError(format!("unknown CDR encapsulation {other:?}"))),
            };
            reader.origin = 4;
        }
        Ok(reader)
    }

    pub fn encoding(&self) -> Encoding {
        self.encoding
    }

    fn take(&mut self, n: usize, what: &str) -> WireResult<&'a [u8]> {
        let end = self.position.checked_add(n).filter(|&end| end <= self.bytes.len()).ok_or_else(|| {
            WireError(format!(
                "message ends inside {what}: {n} bytes wanted at offset {}, {} in the message",
                self.position,
                self.bytes.len()
            ))
        })?;
        let slice = &self.bytes[self.position..end];
        self.position = end;
        Ok(slice)
    }

    fn align(&mut self, size: usize) -> WireResult<()> {
        if self.encoding == Encoding::Cdr {
            let offset = (self.position - self.origin) % size;
            if offset != 0 {
                self.take(size - offset, "alignment padding")?;
            }
        }
        Ok(())
    }

    fn fixed<const N: usize>(&mut self, what: &str) -> WireResult<[u8; N]> {
        self.align(N)?;
        let mut out = [0u8; N];
        out.copy_from_slice(self.take(N, what)?);
        if self.big_endian {
            out.reverse();
        }
        Ok(out)
    }

    pub fn u8(&mut self, what: &str) -> WireResult<u8> {
        Ok(self.take(1, what)?[0])
    }

    pub fn u32(&mut self, what: &str) -> WireResult<u32> {
        self.fixed::<4>(what).map(u32::from_le_bytes)
    }

    pub fn i32(&mut self, what: &str) -> WireResult<i32> {
        self.fixed::<4>(what).map(i32::from_le_bytes)
    }

    pub fn f64(&mut self, what: &str) -> WireResult<f64> {
        self.fixed::<8>(what).map(f64::from_le_bytes)
    }

    /// A sequence's element count, refused when the rest of the message cannot hold
    /// that many elements of `element_bytes` each (a corrupt length must not allocate).
    pub fn count(&mut self, what: &str, element_bytes: usize) -> WireResult<usize> {
        let n = self.u32(what)? as usize;
        let left = self.bytes.len() - self.position;
        if n.saturating_mul(element_bytes.max(1)) > left {
            return Err(WireError(format!("{what} claims {n} elements, but only {left} bytes follow")));
        }
        Ok(n)
    }

    pub fn string(&mut self, what: &str) -> WireResult<String> {
        let n = self.count(what, 1)?;
        let mut bytes = self.take(n, what)?;
        if self.encoding == Encoding::Cdr {
            // CDR counts the terminating NUL.
            bytes = bytes.strip_suffix(&[0]).unwrap_or(bytes);
        }
        String::from_utf8(bytes.to_vec()).map_err(|_| WireError(format!("{what} is not UTF-8")))
    }

    /// A `uint8[]` field, borrowed.
    pub fn bytes(&mut self, what: &str) -> WireResult<&'a [u8]> {
        let n = self.count(what, 1)?;
        self.take(n, what)
    }

    pub fn f64_sequence(&mut self, what: &str) -> WireResult<Vec<f64>> {
        let n = self.count(what, 8)?;
        (0..n).map(|_| self.f64(what)).collect()
    }

    pub fn f64_array<const N: usize>(&mut self, what: &str) -> WireResult<[f64; N]> {
        let mut out = [0.0; N];
        for value in &mut out {
            *value = self.f64(what)?;
        }
        Ok(out)
    }

    pub fn skip_bytes(&mut self, n: usize, what: &str) -> WireResult<()> {
        self.take(n, what).map(|_| ())
    }
}

/// Writes messages in either format; the tests and fixtures build recordings with it.
#[derive(Debug)]
pub struct WireWriter {
    encoding: Encoding,
    bytes: Vec<u8>,
}

impl WireWriter {
    pub fn new(encoding: Encoding) -> Self {
        let bytes = match encoding {
            Encoding::Ros1 => Vec::new(),
            Encoding::Cdr => vec![0, 1, 0, 0],
        };
        Self { encoding, bytes }
    }

    pub fn encoding(&self) -> Encoding {
        self.encoding
    }

    fn align(&mut self, size: usize) {
        if self.encoding == Encoding::Cdr {
            while !(self.bytes.len() - 4).is_multiple_of(size) {
                self.bytes.push(0);
            }
        }
    }

    pub fn u8(&mut self, value: u8) {
        self.bytes.push(value);
    }

    pub fn u32(&mut self, value: u32) {
        self.align(4);
        self.bytes.extend_from_slice(&value.to_le_bytes());
    }

    pub fn i32(&mut self, value: i32) {
        self.align(4);
        self.bytes.extend_from_slice(&value.to_le_bytes());
    }

    pub fn f64(&mut self, value: f64) {
        self.align(8);
        self.bytes.extend_from_slice(&value.to_le_bytes());
    }

    pub fn string(&mut self, value: &str) {
        match self.encoding {
            Encoding::Ros1 => {
                self.u32(value.len() as u32);
                self.bytes.extend_from_slice(value.as_bytes());
            }
            Encoding::Cdr => {
                self.u32(value.len() as u32 + 1);
                self.bytes.extend_from_slice(value.as_bytes());
                self.bytes.push(0);
            }
        }
    }

    pub fn bytes(&mut self, value: &[u8]) {
        self.u32(value.len() as u32);
        self.bytes.extend_from_slice(value);
    }

    pub fn f64_sequence(&mut self, values: &[f64]) {
        self.u32(values.len() as u32);
        for &v in values {
            self.f64(v);
        }
    }

    pub fn f64_array(&mut self, values: &[f64]) {
        for &v in values {
            self.f64(v);
        }
    }

    pub fn finish(self) -> Vec<u8> {
        self.bytes
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cdr_aligns_each_primitive_to_its_size_after_the_header() {
        let mut w = WireWriter::new(Encoding::Cdr);
        w.u8(7);
        w.f64(1.5);
        w.string("ab");
        w.u32(9);
        let bytes = w.finish();
        // header 4 | u8 1 | pad 7 | f64 8 | len 4 | "ab\0" 3 | pad 1 | u32 4
        assert_eq!(bytes.len(), 4 + 1 + 7 + 8 + 4 + 3 + 1 + 4);
        let mut r = WireReader::new(Encoding::Cdr, &bytes).unwrap();
        assert_eq!(r.u8("a").unwrap(), 7);
        assert_eq!(r.f64("b").unwrap(), 1.5);
        assert_eq!(r.string("c").unwrap(), "ab");
        assert_eq!(r.u32("d").unwrap(), 9);
    }

    #[test]
    fn ros1_is_packed_and_big_endian_cdr_is_read() {
        let mut w = WireWriter::new(Encoding::Ros1);
        w.u8(7);
        w.f64(1.5);
        w.string("ab");
        assert_eq!(w.finish().len(), 1 + 8 + 4 + 2);
        // A big-endian CDR u32 after its header.
        let bytes = [0, 0, 0, 0, 0, 0, 1, 2];
        assert_eq!(WireReader::new(Encoding::Cdr, &bytes).unwrap().u32("x").unwrap(), 258);
    }

    #[test]
    fn truncated_and_lying_lengths_are_errors_not_allocations() {
        let mut w = WireWriter::new(Encoding::Ros1);
        w.u32(u32::MAX);
        let bytes = w.finish();
        let error = WireReader::new(Encoding::Ros1, &bytes).unwrap().bytes("data").unwrap_err();
        assert!(error.0.contains("claims 4294967295 elements"), "{error}");
        let error = WireReader::new(Encoding::Ros1, &[1, 2]).unwrap().f64("x").unwrap_err();
        assert!(error.0.contains("message ends inside x"), "{error}");
        assert!(WireReader::new(Encoding::Cdr, &[9, 9, 0, 0]).is_err());
    }
}
