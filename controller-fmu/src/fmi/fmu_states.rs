//! The FMU states of one instance (`fmi2GetFMUstate`, `fmi2DeSerializeFMUstate`):
//! pointer-free bytes under ids that only this instance hands out.

use std::collections::BTreeMap;

/// The states of one instance by id.
#[derive(Debug)]
pub struct StateStore {
    states: BTreeMap<u64, Vec<u8>>,
    next_id: u64,
}

impl Default for StateStore {
    fn default() -> Self {
        StateStore::new()
    }
}

/// The message for an id this instance does not hold.
fn unknown(id: u64) -> String {
    format!("FMUstate {id:#x} was not made by this instance or was freed")
}

impl StateStore {
    /// An empty store whose first id has random high bits, so that a handle of one
    /// instance is (with overwhelming probability) unknown to every other; never 0.
    #[must_use]
    pub fn new() -> StateStore {
        use std::hash::BuildHasher;
        // std's RandomState is seeded randomly per process and varies per instance.
        let salt = std::collections::hash_map::RandomState::new().hash_one(0x5eed_u32);
        StateStore {
            states: BTreeMap::new(),
            next_id: (salt & 0xffff_ffff_0000_0000) | 1,
        }
    }

    /// Stores `bytes` under a new id, or in place of `reuse`.
    ///
    /// # Errors
    ///
    /// The message for a `reuse` this instance does not hold (nothing stored).
    pub fn put(&mut self, bytes: Vec<u8>, reuse: Option<u64>) -> Result<u64, String> {
        let id = match reuse {
            Some(id) if self.states.contains_key(&id) => id,
            Some(id) => return Err(unknown(id)),
            None => {
                let id = self.next_id;
                self.next_id = self.next_id.wrapping_add(1).max(1);
                id
            }
        };
        self.states.insert(id, bytes);
        Ok(id)
    }

    /// The bytes of state `id`.
    ///
    /// # Errors
    ///
    /// The message for an id this instance does not hold.
    pub fn get(&self, id: u64) -> Result<&[u8], String> {
        self.states
            .get(&id)
            .map(Vec::as_slice)
            .ok_or_else(|| unknown(id))
    }

    /// Frees state `id`.
    ///
    /// # Errors
    ///
    /// The message for an id this instance does not hold.
    pub fn free(&mut self, id: u64) -> Result<(), String> {
        self.states
            .remove(&id)
            .map(|_| ())
            .ok_or_else(|| unknown(id))
    }

    /// How many states are held.
    #[must_use]
    pub fn len(&self) -> usize {
        self.states.len()
    }

    /// Whether no state is held.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_are_this_stores_only() {
        let mut a = StateStore::new();
        let b = StateStore::new();
        let id = a.put(vec![1], None).unwrap();
        assert_ne!(id, 0);
        assert_eq!(a.get(id).unwrap(), &[1]);
        assert!(b.get(id).unwrap_err().contains("not made by this instance"));
        assert_eq!(a.put(vec![2], Some(id)).unwrap(), id);
        assert_eq!(a.get(id).unwrap(), &[2]);
        assert!(a.put(vec![3], Some(id + 1000)).is_err());
        assert_eq!(a.len(), 1);
        a.free(id).unwrap();
        assert!(a.free(id).is_err() && a.is_empty());
    }
}
