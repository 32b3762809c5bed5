//! Every random stream of a run is derived from the run seed and a stream number, never from
//! creation order elsewhere, so adding a vehicle or a plugin instance does not move any other
//! stream (docs/model.md, "Decisions and time").

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// SplitMix64: derives independent seeds from the run seed, so each plugin instance's stream
/// depends only on (run seed, instance index), never on creation order elsewhere.
pub fn derive_seed(seed: u64, stream: u64) -> u64 {
    let mut z = seed ^ stream.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Seed streams: plugin instances use 1.., perception noise PERCEPTION_STREAM + vehicle index.
pub(super) const PERCEPTION_STREAM: u64 = 1 << 32;

/// Seed stream of the traffic spawner (lanes, speeds, who drives).
pub(super) const TRAFFIC_STREAM: u64 = 2 << 32;

/// The perception-noise stream of vehicle `index`.
pub(super) fn perception_rng(run_seed: u64, index: usize) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(derive_seed(run_seed, PERCEPTION_STREAM + index as u64))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngCore;

    /// Streams differ by stream number and by run seed, and depend on nothing else.
    #[test]
    fn every_stream_is_its_own_and_repeatable() {
        let seeds: std::collections::BTreeSet<u64> = (0..3)
            .flat_map(|run| {
                [1, 2, PERCEPTION_STREAM, PERCEPTION_STREAM + 1, TRAFFIC_STREAM].map(|s| derive_seed(run, s))
            })
            .collect();
        assert_eq!(seeds.len(), 15);
        let draw = |run, index| perception_rng(run, index).next_u64();
        assert_eq!(draw(7, 3), draw(7, 3));
        assert_ne!(draw(7, 3), draw(7, 4));
        assert_ne!(draw(7, 3), draw(8, 3));
    }
}
