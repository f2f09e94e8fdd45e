//! OMG CDR (XCDR1, "plain CDR"), the serialisation of every ROS 2 message
//! on the wire: a 4-byte encapsulation header, then the fields in order,
//! each primitive aligned to its own size (at most 8) counted from the end
//! of that header. Strings are a `u32` length that includes the closing NUL,
//! the bytes and the NUL; sequences are a `u32` count and the elements.
//!
//! The reader borrows from the payload (a `uint8[]` is a slice, never a
//! copy), checks every length against the bytes that are left before it
//! allocates anything, and fails with a [`Ros2Error`] — it never panics.

use super::Ros2Error;

/// Encapsulation identifiers (first two bytes, big-endian) this reader
/// accepts: CDR big-endian and CDR little-endian.
const CDR_BE: [u8; 2] = [0x00, 0x00];
const CDR_LE: [u8; 2] = [0x00, 0x01];
const ENCAPSULATION_LEN: usize = 4;
/// Writers may pad the end of a message to a 4-byte boundary.
const MAX_END_PADDING: usize = 3;

/// Reads one CDR message field by field.
#[derive(Debug, Clone)]
pub struct CdrReader<'a> {
    body: &'a [u8],
    at: usize,
    big_endian: bool,
}

macro_rules! primitive {
    ($name:ident, $t:ty, $n:expr) => {
        #[doc = concat!("Reads an aligned `", stringify!($t), "`.")]
        pub fn $name(&mut self) -> Result<$t, Ros2Error> {
            self.align($n)?;
            let mut bytes = [0u8; $n];
            bytes.copy_from_slice(self.take($n)?);
            Ok(if self.big_endian {
                <$t>::from_be_bytes(bytes)
            } else {
                <$t>::from_le_bytes(bytes)
            })
        }
    };
}

impl<'a> CdrReader<'a> {
    /// Checks the encapsulation header and starts after it.
    pub fn new(payload: &'a [u8]) -> Result<Self, Ros2Error> {
        let header = payload
            .get(..ENCAPSULATION_LEN)
            .ok_or(Ros2Error::Truncated {
                len: payload.len(),
                need: ENCAPSULATION_LEN,
            })?;
        let big_endian = match [header[0], header[1]] {
            CDR_BE => true,
            CDR_LE => false,
            other => return Err(Ros2Error::Encapsulation(u16::from_be_bytes(other))),
        };
        Ok(CdrReader {
            body: &payload[ENCAPSULATION_LEN..],
            at: 0,
            big_endian,
        })
    }

    /// Whether the message is big-endian.
    pub fn big_endian(&self) -> bool {
        self.big_endian
    }

    fn truncated(&self, need: usize) -> Ros2Error {
        Ros2Error::Truncated {
            len: self.body.len() + ENCAPSULATION_LEN,
            need: need.saturating_add(ENCAPSULATION_LEN),
        }
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], Ros2Error> {
        let end = self
            .at
            .checked_add(n)
            .ok_or_else(|| self.truncated(usize::MAX))?;
        let slice = self
            .body
            .get(self.at..end)
            .ok_or_else(|| self.truncated(end))?;
        self.at = end;
        Ok(slice)
    }

    fn align(&mut self, n: usize) -> Result<(), Ros2Error> {
        let pad = (n - self.at % n) % n;
        self.take(pad).map(|_| ())
    }

    primitive!(u8, u8, 1);
    primitive!(u32, u32, 4);
    primitive!(i32, i32, 4);
    primitive!(f32, f32, 4);
    primitive!(f64, f64, 8);

    /// Reads a `bool` (one byte, 0 or 1).
    pub fn bool(&mut self, field: &'static str) -> Result<bool, Ros2Error> {
        match self.u8()? {
            0 => Ok(false),
            1 => Ok(true),
            other => Err(Ros2Error::invalid(field, format!("bool byte {other}"))),
        }
    }

    /// Reads a sequence length and checks that `count` elements of at least
    /// `min_element_bytes` each fit in what is left.
    pub fn sequence_len(&mut self, min_element_bytes: usize) -> Result<usize, Ros2Error> {
        let count = self.u32()? as usize;
        let need = count
            .checked_mul(min_element_bytes)
            .and_then(|n| n.checked_add(self.at))
            .ok_or_else(|| self.truncated(usize::MAX))?;
        if need > self.body.len() {
            return Err(self.truncated(need));
        }
        Ok(count)
    }

    /// Reads a `string` (UTF-8; a zero length is taken as empty).
    pub fn string(&mut self, field: &'static str) -> Result<&'a str, Ros2Error> {
        let len = self.sequence_len(1)?;
        if len == 0 {
            return Ok("");
        }
        let bytes = self.take(len)?;
        let (text, nul) = bytes.split_at(len - 1);
        if nul != [0] {
            return Err(Ros2Error::invalid(field, "string without its closing NUL"));
        }
        std::str::from_utf8(text).map_err(|_| Ros2Error::invalid(field, "string is not UTF-8"))
    }

    /// Reads a `uint8[]` as a slice of the payload.
    pub fn bytes(&mut self) -> Result<&'a [u8], Ros2Error> {
        let len = self.sequence_len(1)?;
        self.take(len)
    }

    /// Reads a fixed `float64[N]`.
    pub fn f64_array<const N: usize>(&mut self) -> Result<[f64; N], Ros2Error> {
        let mut out = [0.0; N];
        for slot in &mut out {
            *slot = self.f64()?;
        }
        Ok(out)
    }

    /// Reads a `float64[]`.
    pub fn f64_sequence(&mut self) -> Result<Vec<f64>, Ros2Error> {
        let count = self.sequence_len(8)?;
        (0..count).map(|_| self.f64()).collect()
    }

    /// Ends the message: only end padding may be left.
    pub fn finish(self) -> Result<(), Ros2Error> {
        match self.body.len() - self.at {
            n if n <= MAX_END_PADDING => Ok(()),
            n => Err(Ros2Error::Trailing(n)),
        }
    }
}

/// Writes one little-endian CDR message.
#[derive(Debug, Clone)]
pub struct CdrWriter {
    out: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::with_capacity(64)
    }
}

impl CdrWriter {
    /// A writer with room for `bytes` of body.
    pub fn with_capacity(bytes: usize) -> Self {
        let mut out = Vec::with_capacity(bytes + ENCAPSULATION_LEN);
        out.extend_from_slice(&[CDR_LE[0], CDR_LE[1], 0, 0]);
        CdrWriter { out }
    }

    fn align(&mut self, n: usize) {
        let at = self.out.len() - ENCAPSULATION_LEN;
        let pad = (n - at % n) % n;
        self.out.resize(self.out.len() + pad, 0);
    }

    /// Writes a `uint8`.
    pub fn u8(&mut self, v: u8) {
        self.out.push(v);
    }

    /// Writes a `bool`.
    pub fn bool(&mut self, v: bool) {
        self.out.push(u8::from(v));
    }

    /// Writes an aligned `uint32`.
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.out.extend_from_slice(&v.to_le_bytes());
    }

    /// Writes an aligned `int32`.
    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.out.extend_from_slice(&v.to_le_bytes());
    }

    /// Writes an aligned `float32`.
    pub fn f32(&mut self, v: f32) {
        self.align(4);
        self.out.extend_from_slice(&v.to_le_bytes());
    }

    /// Writes an aligned `float64`.
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.out.extend_from_slice(&v.to_le_bytes());
    }

    /// Writes a sequence length.
    ///
    /// # Panics
    /// On more than `u32::MAX` elements, which no Fly0 message has.
    pub fn sequence_len(&mut self, count: usize) {
        self.u32(u32::try_from(count).expect("a CDR sequence holds at most u32::MAX elements"));
    }

    /// Writes a `string`.
    pub fn string(&mut self, s: &str) {
        self.sequence_len(s.len() + 1);
        self.out.extend_from_slice(s.as_bytes());
        self.out.push(0);
    }

    /// Writes a `uint8[]`.
    pub fn bytes(&mut self, b: &[u8]) {
        self.sequence_len(b.len());
        self.out.extend_from_slice(b);
    }

    /// Writes a fixed `float64[N]` or the elements of a `float64[]` (write
    /// its length first).
    pub fn f64s(&mut self, values: &[f64]) {
        for &v in values {
            self.f64(v);
        }
    }

    /// The message.
    pub fn finish(self) -> Vec<u8> {
        self.out
    }
}
