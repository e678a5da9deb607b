//! Seeded random streams: one independent stream per (seed, purpose, episode), so that episodes can be
//! generated in any order, on any number of threads, and still come out byte for byte the same.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The random stream of one episode: `label` names what it is for (task, configuration, split), so that
/// the same seed gives unrelated episodes for the training and the test split.
pub fn stream(seed: u64, label: &str, index: u64) -> ChaCha8Rng {
    // FNV-1a over the label: stable across platforms and compiler versions (unlike std's hasher).
    let mut hash = 0xcbf2_9ce4_8422_2325u64;
    for b in label.bytes() {
        hash ^= u64::from(b);
        hash = hash.wrapping_mul(0x0000_0100_0000_01b3);
    }
    let mut key = [0u8; 32];
    key[..8].copy_from_slice(&seed.to_le_bytes());
    key[8..16].copy_from_slice(&hash.to_le_bytes());
    key[16..24].copy_from_slice(&index.to_le_bytes());
    ChaCha8Rng::from_seed(key)
}

/// Rounds to a multiple of `quantum` (the simulator's sensor resolution), so that values survive a JSON
/// round trip unchanged and files stay small.
pub fn quantize(x: f64, quantum: f64) -> f64 {
    // Dividing the integer count by the exact power of ten gives the double nearest the short decimal.
    let per_unit = (1.0 / quantum).round();
    (x * per_unit).round() / per_unit
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: u64 = stream(1, "household/A/test", 0).random();
        assert_eq!(a, stream(1, "household/A/test", 0).random::<u64>());
        assert_ne!(a, stream(1, "household/A/train", 0).random::<u64>());
        assert_ne!(a, stream(1, "household/A/test", 1).random::<u64>());
        assert_ne!(a, stream(2, "household/A/test", 0).random::<u64>());
    }
}
