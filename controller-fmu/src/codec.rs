//! The one binary codec of saved state: the controller core's
//! [`save_state`](crate::core::Controller::save_state) and the FMU's
//! `fmi2GetFMUstate`/`fmi2SerializeFMUstate` bytes are both written and read with it.
//!
//! Little-endian fixed-width numbers, `u32` lengths before variable-length data, flags
//! as one byte `0`/`1`. The reader checks every length against what is left before it
//! allocates, so garbage gives a [`StateError`], never a panic or a huge allocation.

/// Why bytes are not a saved state this code can restore.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum StateError {
    /// Does not start with the expected tag.
    #[error("not a saved state of this {0} (bad tag)")]
    Tag(&'static str),
    /// A state of another format version.
    #[error("state format version {got}, this build reads version {want}")]
    Version {
        /// In the bytes.
        got: u16,
        /// What this build writes.
        want: u16,
    },
    /// A state of a problem with other dimensions.
    #[error("state is for a problem with {field} = {got}, this one has {want}")]
    Dimension {
        /// `states`, `inputs` or `outputs`.
        field: &'static str,
        /// In the state.
        got: u32,
        /// In this controller's problem.
        want: u32,
    },
    /// The bytes end early.
    #[error("state is truncated (reading {0})")]
    Truncated(&'static str),
    /// A value is out of its range.
    #[error("state field {0} is invalid")]
    Invalid(&'static str),
    /// Bytes remain after the state.
    #[error("{0} unexpected bytes after the state")]
    Trailing(usize),
}

/// Appends values to a byte vector.
#[derive(Debug, Default)]
pub(crate) struct Writer(pub(crate) Vec<u8>);

impl Writer {
    pub(crate) fn with_capacity(n: usize) -> Writer {
        Writer(Vec::with_capacity(n))
    }
    pub(crate) fn tag(&mut self, tag: &[u8], version: u16) {
        self.0.extend_from_slice(tag);
        self.u16(version);
    }
    pub(crate) fn u8(&mut self, v: u8) {
        self.0.push(v);
    }
    pub(crate) fn flag(&mut self, v: bool) {
        self.0.push(u8::from(v));
    }
    pub(crate) fn u16(&mut self, v: u16) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    pub(crate) fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    pub(crate) fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    pub(crate) fn f64(&mut self, v: f64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    /// A length: the vectors and states here are far below 4 GiB.
    pub(crate) fn len(&mut self, n: usize) {
        self.u32(u32::try_from(n).unwrap_or(u32::MAX));
    }
    /// Numbers of a length both sides know (no length written).
    pub(crate) fn f64s(&mut self, v: &[f64]) {
        for &x in v {
            self.f64(x);
        }
    }
    /// Length-prefixed bytes.
    pub(crate) fn bytes(&mut self, b: &[u8]) {
        self.len(b.len());
        self.0.extend_from_slice(b);
    }
}

/// Reads values back, each named for the error message.
#[derive(Debug)]
pub(crate) struct Reader<'a>(&'a [u8]);

impl<'a> Reader<'a> {
    pub(crate) fn new(bytes: &'a [u8]) -> Reader<'a> {
        Reader(bytes)
    }
    fn take(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], StateError> {
        if self.0.len() < n {
            return Err(StateError::Truncated(what));
        }
        let (head, rest) = self.0.split_at(n);
        self.0 = rest;
        Ok(head)
    }
    fn array<const N: usize>(&mut self, what: &'static str) -> Result<[u8; N], StateError> {
        let mut out = [0; N];
        out.copy_from_slice(self.take(N, what)?);
        Ok(out)
    }
    /// The tag and version written by [`Writer::tag`]; `kind` names what the bytes
    /// should be in the error.
    pub(crate) fn tag(
        &mut self,
        tag: &[u8],
        version: u16,
        kind: &'static str,
    ) -> Result<(), StateError> {
        if self
            .take(tag.len(), "tag")
            .map_err(|_| StateError::Tag(kind))?
            != tag
        {
            return Err(StateError::Tag(kind));
        }
        let got = self.u16("version")?;
        if got != version {
            return Err(StateError::Version { got, want: version });
        }
        Ok(())
    }
    pub(crate) fn u8(&mut self, what: &'static str) -> Result<u8, StateError> {
        Ok(self.array::<1>(what)?[0])
    }
    pub(crate) fn flag(&mut self, what: &'static str) -> Result<bool, StateError> {
        match self.u8(what)? {
            0 => Ok(false),
            1 => Ok(true),
            _ => Err(StateError::Invalid(what)),
        }
    }
    pub(crate) fn u16(&mut self, what: &'static str) -> Result<u16, StateError> {
        Ok(u16::from_le_bytes(self.array(what)?))
    }
    pub(crate) fn u32(&mut self, what: &'static str) -> Result<u32, StateError> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }
    pub(crate) fn u64(&mut self, what: &'static str) -> Result<u64, StateError> {
        Ok(u64::from_le_bytes(self.array(what)?))
    }
    /// A finite number (a saved state never holds NaN or infinity).
    pub(crate) fn f64(&mut self, what: &'static str) -> Result<f64, StateError> {
        let v = f64::from_le_bytes(self.array(what)?);
        if v.is_finite() {
            Ok(v)
        } else {
            Err(StateError::Invalid(what))
        }
    }
    pub(crate) fn len(&mut self, what: &'static str) -> Result<usize, StateError> {
        usize::try_from(self.u32(what)?).map_err(|_| StateError::Invalid(what))
    }
    /// `len` finite numbers.
    pub(crate) fn f64s(&mut self, len: usize, what: &'static str) -> Result<Vec<f64>, StateError> {
        // Check the length first so that a corrupt count cannot make us allocate much.
        if self.0.len() / 8 < len {
            return Err(StateError::Truncated(what));
        }
        (0..len).map(|_| self.f64(what)).collect()
    }
    /// Length-prefixed bytes.
    pub(crate) fn bytes(&mut self, what: &'static str) -> Result<&'a [u8], StateError> {
        let n = self.len(what)?;
        self.take(n, what)
    }
    /// Length-prefixed UTF-8 text without NUL.
    pub(crate) fn text(&mut self, what: &'static str) -> Result<&'a str, StateError> {
        let s = std::str::from_utf8(self.bytes(what)?).map_err(|_| StateError::Invalid(what))?;
        if s.contains('\0') {
            return Err(StateError::Invalid(what));
        }
        Ok(s)
    }
    /// Fails unless every byte was read.
    pub(crate) fn finish(self) -> Result<(), StateError> {
        if self.0.is_empty() {
            Ok(())
        } else {
            Err(StateError::Trailing(self.0.len()))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_round_trip_and_garbage_is_an_error() {
        let mut w = Writer::default();
        w.tag(b"TEST", 3);
        w.flag(true);
        w.u32(7);
        w.u64(u64::MAX);
        w.f64s(&[1.5, -2.0]);
        w.bytes(b"hi");
        let bytes = w.0;
        let mut r = Reader::new(&bytes);
        r.tag(b"TEST", 3, "test").unwrap();
        assert!(r.flag("flag").unwrap());
        assert_eq!(r.u32("u32").unwrap(), 7);
        assert_eq!(r.u64("u64").unwrap(), u64::MAX);
        assert_eq!(r.f64s(2, "f64s").unwrap(), vec![1.5, -2.0]);
        assert_eq!(r.text("text").unwrap(), "hi");
        r.finish().unwrap();
        for n in 0..bytes.len() {
            let mut r = Reader::new(&bytes[..n]);
            let all = (|| {
                r.tag(b"TEST", 3, "test")?;
                r.flag("flag")?;
                r.u32("u32")?;
                r.u64("u64")?;
                r.f64s(2, "f64s")?;
                r.text("text")?;
                Ok::<(), StateError>(())
            })();
            assert!(all.is_err(), "prefix of {n} bytes");
        }
        assert_eq!(
            Reader::new(b"TEST\x04\x00").tag(b"TEST", 3, "test"),
            Err(StateError::Version { got: 4, want: 3 })
        );
        let mut nan = Writer::default();
        nan.f64(f64::NAN);
        assert_eq!(Reader::new(&nan.0).f64("x"), Err(StateError::Invalid("x")));
    }
}
