//! Random streams: one ChaCha generator per (run seed, scenario, purpose).
//!
//! Each draw site has its own stream, keyed by names rather than by order of creation,
//! so that adding a scenario, a node or a new kind of draw never shifts the numbers
//! another one sees. ChaCha is specified bit for bit, so a seed gives the same numbers
//! on every platform.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// FNV-1a over the bytes, then SplitMix64 finalization: a stable 64-bit hash (the
/// standard library's hasher is not guaranteed stable across Rust releases).
fn stable_hash(parts: &[&[u8]]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for part in parts {
        for &b in *part {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
        // Separator, so ("ab", "c") and ("a", "bc") differ.
        h ^= 0xff;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    splitmix(h)
}

fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The stream for `purpose` (e.g. `"cloud/latency"`) of `scenario` under `seed`.
pub fn stream(seed: u64, scenario: &str, purpose: &str) -> ChaCha8Rng {
    let key = stable_hash(&[&seed.to_le_bytes(), scenario.as_bytes(), purpose.as_bytes()]);
    let mut bytes = [0u8; 32];
    let mut z = key;
    for chunk in bytes.chunks_mut(8) {
        z = splitmix(z);
        chunk.copy_from_slice(&z.to_le_bytes());
    }
    ChaCha8Rng::from_seed(bytes)
}

/// A 64-bit seed for a component that seeds itself (the plant's noise).
pub fn seed_for(seed: u64, scenario: &str, purpose: &str) -> u64 {
    stable_hash(&[&seed.to_le_bytes(), scenario.as_bytes(), purpose.as_bytes()])
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: u64 = stream(1, "s", "cloud/latency").random();
        let b: u64 = stream(1, "s", "cloud/latency").random();
        let c: u64 = stream(1, "s", "cloud/loss").random();
        let d: u64 = stream(2, "s", "cloud/latency").random();
        let e: u64 = stream(1, "t", "cloud/latency").random();
        assert_eq!(a, b);
        assert!(a != c && a != d && a != e);
        // Pinned: a change of the derivation (or of ChaCha) would silently change every
        // published result; this makes it loud.
        assert_eq!(
            seed_for(1, "assisted-badnet-b", "plant"),
            12_731_322_641_006_583_497
        );
        let first: u64 = stream(1, "assisted-badnet-b", "cloud/latency").random();
        assert_eq!(first, 11_760_526_541_612_166_635);
        assert_ne!(stable_hash(&[b"ab", b"c"]), stable_hash(&[b"a", b"bc"]));
    }
}
