//! The FMU state of `fmi2GetFMUstate` and `fmi2SerializeFMUstate`: plain bytes, no
//! pointers, so a serialized state can be stored, copied and restored into any
//! instance of the same FMU.
//!
//! Layout (little endian): the magic `ACFMUST1`, then the call-state phase, the
//! times, the inputs, the outputs, the parameters and the controller core's own
//! `save_state` bytes (absent before initialization). Every length is checked on
//! reading, so garbage bytes give an error, never a panic.

use std::ffi::CString;

use super::calls::Phase;
use super::variables::Param;

const MAGIC: &[u8; 8] = b"ACFMUST1";

/// The outputs of the FMU as the master reads them.
#[derive(Debug, Clone, PartialEq)]
pub struct Outputs {
    /// `u[j]`.
    pub u: Vec<f64>,
    /// `mode`.
    pub mode: i32,
    /// `horizon`.
    pub horizon: i32,
    /// `beta`.
    pub beta: f64,
    /// `x_hat[i]`.
    pub x_hat: Vec<f64>,
}

/// The parameter values, as set by the master (strings are valid UTF-8 without NUL).
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    strings: [CString; Param::ALL.len()],
    reals: [f64; Param::ALL.len()],
}

impl Params {
    /// The start values of every parameter.
    #[must_use]
    pub fn defaults() -> Params {
        let mut params = Params {
            strings: Default::default(),
            reals: [0.0; Param::ALL.len()],
        };
        for p in Param::ALL {
            match p.start() {
                super::variables::Start::String(s) => {
                    // Start strings are literals without NUL.
                    params.strings[p as usize] = CString::new(s).unwrap_or_default();
                }
                super::variables::Start::Real(x) => params.reals[p as usize] = x,
                super::variables::Start::Integer(i) => params.reals[p as usize] = f64::from(i),
            }
        }
        params
    }

    /// A String parameter as a C string (the storage `fmi2GetString` points into).
    #[must_use]
    pub fn c_str(&self, p: Param) -> &std::ffi::CStr {
        &self.strings[p as usize]
    }

    /// A String parameter.
    #[must_use]
    pub fn str(&self, p: Param) -> &str {
        // Only valid UTF-8 is ever stored (checked by the setter and the reader).
        self.strings[p as usize].to_str().unwrap_or_default()
    }

    /// A Real parameter.
    #[must_use]
    pub fn real(&self, p: Param) -> f64 {
        self.reals[p as usize]
    }

    /// Stores a String parameter (the caller validated it).
    pub fn set_str(&mut self, p: Param, value: CString) {
        self.strings[p as usize] = value;
    }

    /// Stores a Real parameter (the caller validated it).
    pub fn set_real(&mut self, p: Param, value: f64) {
        self.reals[p as usize] = value;
    }
}

/// Everything an FMU state holds.
#[derive(Debug, Clone, PartialEq)]
pub struct Snapshot {
    /// Call-state phase.
    pub phase: Phase,
    /// Start time of the experiment, seconds.
    pub start_time_s: f64,
    /// Time of the last successful step end (or the start time), seconds.
    pub time_s: f64,
    /// Inputs `y[i]`.
    pub y: Vec<f64>,
    /// Input `r`.
    pub r: f64,
    /// Outputs.
    pub outputs: Outputs,
    /// Parameters.
    pub params: Params,
    /// The controller core's `save_state` bytes, once initialized.
    pub core: Option<Vec<u8>>,
}

/// Why bytes are not an FMU state of this FMU.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SnapshotError {
    /// Does not start with the magic.
    #[error("not a serialized state of this FMU (bad magic or version)")]
    Magic,
    /// Ends before a field.
    #[error("serialized state is truncated at byte {0}")]
    Truncated(usize),
    /// A field has an impossible value.
    #[error("serialized state is corrupt: {0}")]
    Corrupt(String),
}

impl Snapshot {
    /// The pointer-free bytes of this state.
    #[must_use]
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut w = Vec::with_capacity(512);
        w.extend_from_slice(MAGIC);
        w.push(self.phase.to_byte());
        put_f64(&mut w, self.start_time_s);
        put_f64(&mut w, self.time_s);
        put_f64s(&mut w, &self.y);
        put_f64(&mut w, self.r);
        put_f64s(&mut w, &self.outputs.u);
        w.extend_from_slice(&self.outputs.mode.to_le_bytes());
        w.extend_from_slice(&self.outputs.horizon.to_le_bytes());
        put_f64(&mut w, self.outputs.beta);
        put_f64s(&mut w, &self.outputs.x_hat);
        for p in Param::ALL {
            put_bytes(&mut w, self.params.strings[p as usize].as_bytes());
            put_f64(&mut w, self.params.reals[p as usize]);
        }
        match &self.core {
            None => w.push(0),
            Some(core) => {
                w.push(1);
                put_bytes(&mut w, core);
            }
        }
        w
    }

    /// Reads a state written by [`Snapshot::to_bytes`].
    ///
    /// # Errors
    ///
    /// [`SnapshotError`] for anything that is not such a state.
    pub fn from_bytes(bytes: &[u8]) -> Result<Snapshot, SnapshotError> {
        let mut r = Reader { bytes, pos: 0 };
        if r.take(MAGIC.len()).map_err(|_| SnapshotError::Magic)? != MAGIC {
            return Err(SnapshotError::Magic);
        }
        let phase_byte = r.u8()?;
        let phase = Phase::from_byte(phase_byte)
            .ok_or_else(|| SnapshotError::Corrupt(format!("unknown phase {phase_byte}")))?;
        let start_time_s = r.f64()?;
        let time_s = r.f64()?;
        let y = r.f64s()?;
        let r_in = r.f64()?;
        let u = r.f64s()?;
        let mode = r.i32()?;
        let horizon = r.i32()?;
        let beta = r.f64()?;
        let x_hat = r.f64s()?;
        let mut params = Params::defaults();
        for p in Param::ALL {
            let s = r.bytes()?.to_vec();
            if std::str::from_utf8(&s).is_err() {
                return Err(SnapshotError::Corrupt(format!(
                    "parameter {} is not UTF-8",
                    p.name()
                )));
            }
            params.strings[p as usize] = CString::new(s).map_err(|_| {
                SnapshotError::Corrupt(format!("parameter {} contains NUL", p.name()))
            })?;
            params.reals[p as usize] = r.f64()?;
        }
        let core = match r.u8()? {
            0 => None,
            1 => Some(r.bytes()?.to_vec()),
            other => {
                return Err(SnapshotError::Corrupt(format!(
                    "unknown controller marker {other}"
                )));
            }
        };
        if r.pos != bytes.len() {
            return Err(SnapshotError::Corrupt(format!(
                "{} bytes after the end",
                bytes.len() - r.pos
            )));
        }
        Ok(Snapshot {
            phase,
            start_time_s,
            time_s,
            y,
            r: r_in,
            outputs: Outputs {
                u,
                mode,
                horizon,
                beta,
                x_hat,
            },
            params,
            core,
        })
    }
}

fn put_f64(w: &mut Vec<u8>, x: f64) {
    w.extend_from_slice(&x.to_le_bytes());
}

fn put_len(w: &mut Vec<u8>, n: usize) {
    // Lengths here are of small vectors and states far below 4 GiB.
    w.extend_from_slice(&u32::try_from(n).unwrap_or(u32::MAX).to_le_bytes());
}

fn put_f64s(w: &mut Vec<u8>, xs: &[f64]) {
    put_len(w, xs.len());
    for &x in xs {
        put_f64(w, x);
    }
}

fn put_bytes(w: &mut Vec<u8>, b: &[u8]) {
    put_len(w, b.len());
    w.extend_from_slice(b);
}

struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], SnapshotError> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&e| e <= self.bytes.len())
            .ok_or(SnapshotError::Truncated(self.pos))?;
        let out = &self.bytes[self.pos..end];
        self.pos = end;
        Ok(out)
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], SnapshotError> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N)?);
        Ok(a)
    }

    fn u8(&mut self) -> Result<u8, SnapshotError> {
        Ok(self.array::<1>()?[0])
    }

    fn i32(&mut self) -> Result<i32, SnapshotError> {
        Ok(i32::from_le_bytes(self.array()?))
    }

    fn len(&mut self) -> Result<usize, SnapshotError> {
        let n = u32::from_le_bytes(self.array()?);
        usize::try_from(n).map_err(|_| SnapshotError::Truncated(self.pos))
    }

    fn f64(&mut self) -> Result<f64, SnapshotError> {
        Ok(f64::from_le_bytes(self.array()?))
    }

    fn f64s(&mut self) -> Result<Vec<f64>, SnapshotError> {
        let n = self.len()?;
        // Check the length against what is left before allocating.
        if n.saturating_mul(8) > self.bytes.len() - self.pos {
            return Err(SnapshotError::Truncated(self.pos));
        }
        (0..n).map(|_| self.f64()).collect()
    }

    fn bytes(&mut self) -> Result<&'a [u8], SnapshotError> {
        let n = self.len()?;
        self.take(n)
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    fn sample(core: Option<Vec<u8>>) -> Snapshot {
        let mut params = Params::defaults();
        params.set_str(Param::CloudUrl, CString::new("http://127.0.0.1:9").unwrap());
        params.set_real(Param::SetpointLimit, 0.4);
        Snapshot {
            phase: Phase::StepComplete,
            start_time_s: 0.0,
            time_s: 1.25,
            y: vec![0.1, -0.02],
            r: 0.52,
            outputs: Outputs {
                u: vec![-3.5],
                mode: 2,
                horizon: 7,
                beta: 0.4,
                x_hat: vec![0.1, 0.3, -0.02],
            },
            params,
            core,
        }
    }

    #[test]
    fn round_trip() {
        for core in [None, Some(vec![1, 2, 3]), Some(Vec::new())] {
            let s = sample(core);
            assert_eq!(Snapshot::from_bytes(&s.to_bytes()), Ok(s));
        }
    }

    #[test]
    fn defaults_are_the_table_start_values() {
        let p = Params::defaults();
        assert_eq!(p.str(Param::Problem), "ball-and-beam");
        assert_eq!(p.str(Param::Horizons), "6-22");
        assert_eq!(p.str(Param::Fanout), "per-horizon");
        assert_eq!(p.real(Param::DeadlineMs), 45.0);
        assert_eq!(p.str(Param::CloudUrl), "");
    }

    #[test]
    fn every_truncation_is_an_error() {
        let bytes = sample(Some(vec![9; 40])).to_bytes();
        for n in 0..bytes.len() {
            assert!(
                Snapshot::from_bytes(&bytes[..n]).is_err(),
                "prefix of {n} bytes"
            );
        }
        let mut longer = bytes.clone();
        longer.push(0);
        assert!(matches!(
            Snapshot::from_bytes(&longer),
            Err(SnapshotError::Corrupt(_))
        ));
        assert_eq!(
            Snapshot::from_bytes(b"garbage!garbage"),
            Err(SnapshotError::Magic)
        );
    }

    proptest! {
        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
            let _ = Snapshot::from_bytes(&bytes);
            let mut framed = MAGIC.to_vec();
            framed.extend_from_slice(&bytes);
            let _ = Snapshot::from_bytes(&framed);
        }

        #[test]
        fn states_round_trip(
            time_s in -1e6f64..1e6,
            y in proptest::collection::vec(-10f64..10.0, 0..4),
            mode in 0i32..3,
            core in proptest::option::of(proptest::collection::vec(any::<u8>(), 0..64)),
        ) {
            let mut s = sample(core);
            s.time_s = time_s;
            s.y = y;
            s.outputs.mode = mode;
            prop_assert_eq!(Snapshot::from_bytes(&s.to_bytes()), Ok(s));
        }
    }
}
