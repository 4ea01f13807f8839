//! Seeds: the one rule that derives the seed of a sub-stream (a frame, a view, an epoch) from a
//! run's seed, so that every stage is deterministic given the run's seed and the streams do not
//! repeat one another.

/// The odd 64-bit constant of Fibonacci hashing (2^64 / φ).
pub const GOLDEN_GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// The seed of sub-stream `stream` of a run seeded `seed`: `seed ^ stream · 0x9E3779B97F4A7C15`
/// (wrapping). Distinct streams of one seed give distinct seeds.
pub fn mix(seed: u64, stream: u64) -> u64 {
    seed ^ stream.wrapping_mul(GOLDEN_GAMMA)
}

/// A second odd constant, for a family of streams that must not coincide with [`mix`]'s for
/// the same index (the pools of synthetic views of a frozen-backbone run).
pub const SECOND_GAMMA: u64 = 0xD1B5_4A32_D192_ED03;

/// [`mix`] with [`SECOND_GAMMA`]: `seed ^ stream · 0xD1B54A32D192ED03` (wrapping).
pub fn mix_second(seed: u64, stream: u64) -> u64 {
    seed ^ stream.wrapping_mul(SECOND_GAMMA)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_worked_values() {
        assert_eq!(mix(0, 0), 0);
        assert_eq!(mix(0, 1), 0x9E37_79B9_7F4A_7C15);
        assert_eq!(mix(1, 1), 0x9E37_79B9_7F4A_7C14);
        // 2 · γ wraps: 0x13C6EF372FE94F82A → low 64 bits.
        assert_eq!(mix(0, 2), 0x3C6E_F372_FE94_F82A);
        assert_eq!(mix_second(0, 1), 0xD1B5_4A32_D192_ED03);
        assert_ne!(mix(5, 3), mix_second(5, 3));
    }

    #[test]
    fn streams_differ() {
        let s: std::collections::HashSet<u64> = (0..10_000).map(|i| mix(7, i)).collect();
        assert_eq!(s.len(), 10_000);
    }
}
