//! The FMU state of `fmi2GetFMUstate` and `fmi2SerializeFMUstate`: plain bytes, no
//! pointers, so a serialized state can be stored, copied and restored into any
//! instance of the same FMU.
//!
//! Layout, in the crate's one state codec (little endian):
//!
//! ```text
//! "ACFMUST" version:u16 (2)
//! phase:u8 start_time:f64 time:f64
//! y: count:u32 [count f64]   r:f64
//! parameters, in table order: a String as count:u32 [count bytes], a Real as f64
//! core: flag:u8 [count:u32 [the controller core's save_state bytes]]
//! ```
//!
//! It holds only what a restore uses: the outputs are not stored, they are the restored
//! controller's own (or the start values before initialization).

use super::calls::Phase;
use super::params::Params;
use crate::codec::{Reader, StateError, Writer};

const MAGIC: &[u8; 7] = b"ACFMUST";
const VERSION: u16 = 2;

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
    /// Parameters.
    pub params: Params,
    /// The controller core's `save_state` bytes, once initialized.
    pub core: Option<Vec<u8>>,
}

impl Snapshot {
    /// The pointer-free bytes of this state.
    #[must_use]
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut w = Writer::with_capacity(512 + self.core.as_ref().map_or(0, Vec::len));
        w.tag(MAGIC, VERSION);
        w.u8(self.phase.to_byte());
        w.f64(self.start_time_s);
        w.f64(self.time_s);
        w.len(self.y.len());
        w.f64s(&self.y);
        w.f64(self.r);
        self.params.write(&mut w);
        w.flag(self.core.is_some());
        if let Some(core) = &self.core {
            w.bytes(core);
        }
        w.0
    }

    /// Reads a state written by [`Snapshot::to_bytes`]; numbers must be finite and
    /// parameters valid.
    ///
    /// # Errors
    ///
    /// [`StateError`] for anything that is not such a state.
    pub fn from_bytes(bytes: &[u8]) -> Result<Snapshot, StateError> {
        let mut r = Reader::new(bytes);
        r.tag(MAGIC, VERSION, "FMU")?;
        let phase = Phase::from_byte(r.u8("phase")?).ok_or(StateError::Invalid("phase"))?;
        let start_time_s = r.f64("start_time")?;
        let time_s = r.f64("time")?;
        let n = r.len("y")?;
        let y = r.f64s(n, "y")?;
        let r_in = r.f64("r")?;
        let params = Params::read(&mut r)?;
        let core = if r.flag("core")? {
            Some(r.bytes("core")?.to_vec())
        } else {
            None
        };
        r.finish()?;
        Ok(Snapshot {
            phase,
            start_time_s,
            time_s,
            y,
            r: r_in,
            params,
            core,
        })
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::super::variables::Param;
    use super::*;

    fn sample(core: Option<Vec<u8>>) -> Snapshot {
        let mut params = Params::defaults();
        params
            .set_str(Param::CloudUrl, "http://127.0.0.1:9")
            .unwrap();
        params.set_real(Param::SetpointLimit, 0.4).unwrap();
        Snapshot {
            phase: Phase::StepComplete,
            start_time_s: 0.0,
            time_s: 1.25,
            y: vec![0.1, -0.02],
            r: 0.52,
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
        assert_eq!(Snapshot::from_bytes(&longer), Err(StateError::Trailing(1)));
        assert_eq!(
            Snapshot::from_bytes(b"garbage!garbage"),
            Err(StateError::Tag("FMU"))
        );
    }

    #[test]
    fn non_finite_inputs_are_refused() {
        let mut s = sample(None);
        s.r = f64::NAN;
        assert_eq!(
            Snapshot::from_bytes(&s.to_bytes()),
            Err(StateError::Invalid("r"))
        );
    }

    proptest! {
        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
            let _ = Snapshot::from_bytes(&bytes);
            let mut framed = MAGIC.to_vec();
            framed.extend_from_slice(&VERSION.to_le_bytes());
            framed.extend_from_slice(&bytes);
            let _ = Snapshot::from_bytes(&framed);
        }

        #[test]
        fn states_round_trip(
            time_s in -1e6f64..1e6,
            y in proptest::collection::vec(-10f64..10.0, 0..4),
            core in proptest::option::of(proptest::collection::vec(any::<u8>(), 0..64)),
        ) {
            let mut s = sample(core);
            s.time_s = time_s;
            s.y = y;
            prop_assert_eq!(Snapshot::from_bytes(&s.to_bytes()), Ok(s));
        }
    }
}
