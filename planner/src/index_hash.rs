//! Maps keyed by the planner's own indices (robots, zones, regions) with a fast hash.
//!
//! When to use: maps over every zone of a fleet (a 1000-robot aisle grid has a million), keyed
//! by indices the planner made itself, where SipHash's resistance to chosen keys buys nothing
//! and its cost shows in the profile. Never for keys from outside (ids in documents). Nothing
//! may depend on the iteration order of these maps, as with any `HashMap`.

use std::collections::{HashMap, HashSet};
use std::hash::{BuildHasherDefault, Hasher};

/// A [`HashMap`] hashed by [`IndexHasher`].
pub type IndexMap<K, V> = HashMap<K, V, BuildHasherDefault<IndexHasher>>;

/// A [`HashSet`] hashed by [`IndexHasher`].
pub type IndexSet<K> = HashSet<K, BuildHasherDefault<IndexHasher>>;

/// FxHash (rustc's): each word rotated into the state, then multiplied by a large odd constant.
#[derive(Debug, Clone, Copy, Default)]
pub struct IndexHasher(u64);

/// FxHash's multiplier.
const MULTIPLIER: u64 = 0x51_7c_c1_b7_27_22_0a_95;

impl IndexHasher {
    /// Takes in one word.
    fn add(&mut self, word: u64) {
        self.0 = (self.0.rotate_left(5) ^ word).wrapping_mul(MULTIPLIER);
    }
}

impl Hasher for IndexHasher {
    fn finish(&self) -> u64 {
        self.0
    }

    fn write(&mut self, bytes: &[u8]) {
        for chunk in bytes.chunks(8) {
            let mut word = [0u8; 8];
            word[..chunk.len()].copy_from_slice(chunk);
            self.add(u64::from_le_bytes(word));
        }
    }

    fn write_u8(&mut self, n: u8) {
        self.add(u64::from(n));
    }

    fn write_u32(&mut self, n: u32) {
        self.add(u64::from(n));
    }

    fn write_u64(&mut self, n: u64) {
        self.add(n);
    }

    fn write_usize(&mut self, n: usize) {
        // usize is at most 64 bits on every target the planner builds for.
        self.add(n as u64);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::hash::BuildHasher;

    /// A map of a million index pairs finds each value again, and swapped pairs hash apart.
    #[test]
    fn a_million_index_pairs_map_to_their_values() {
        let mut map: IndexMap<(usize, usize), usize> = IndexMap::default();
        for a in 0..1000 {
            for b in 0..1000 {
                map.insert((a, b), a * 1000 + b);
            }
        }
        assert_eq!(map.len(), 1_000_000);
        for a in (0..1000).step_by(7) {
            for b in (0..1000).step_by(13) {
                assert_eq!(map.get(&(a, b)), Some(&(a * 1000 + b)));
            }
        }
        assert_eq!(map.get(&(1000, 0)), None);
        let build = BuildHasherDefault::<IndexHasher>::default();
        assert_ne!(
            build.hash_one((3usize, 5usize)),
            build.hash_one((5usize, 3usize))
        );
    }
}
