//! Seeded random number generators: every random draw in a run comes from one of these.

use bevy_ecs::resource::Resource;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The seed of the run, from which every generator's stream derives ([`stream`]): a resource of
/// the fleet app, which each plugin that draws random numbers reads for its own stream.
#[derive(Resource, Clone, Copy, Debug, PartialEq, Eq)]
pub struct FleetSeed(pub u64);

/// The generator used throughout: fast, portable and reproducible across platforms.
pub type FleetRng = ChaCha8Rng;

/// A generator for one named purpose ("environment", "priority", …) of a run with `seed`.
///
/// Each purpose gets its own stream, so adding draws in one part of the program never changes the
/// numbers another part sees.
pub fn stream(seed: u64, purpose: &str) -> FleetRng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(fnv1a(purpose.as_bytes()));
    rng
}

fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: Vec<u32> = (0..4).map(|_| 0).scan(stream(7, "env"), |r, _: u32| Some(r.random())).collect();
        let b: Vec<u32> = (0..4).map(|_| 0).scan(stream(7, "env"), |r, _: u32| Some(r.random())).collect();
        let c: Vec<u32> =
            (0..4).map(|_| 0).scan(stream(7, "priority"), |r, _: u32| Some(r.random())).collect();
        let d: Vec<u32> = (0..4).map(|_| 0).scan(stream(8, "env"), |r, _: u32| Some(r.random())).collect();
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_ne!(a, d);
    }
}
