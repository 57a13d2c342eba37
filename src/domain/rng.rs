//! Seeded random streams. Every random draw of a run comes from one of these, so a run is a pure
//! function of its inputs and seed, and each consumer has its own stream: adding draws to one
//! (more particles, a new noise source) never shifts the numbers another one sees.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The generator used everywhere (ChaCha8: portable, reproducible across platforms).
pub type Rng = ChaCha8Rng;

/// The consumers of randomness, each on its own stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    /// Spray particle directions.
    Spray,
    /// The simulated participant's traits (by the participant's index): the same person in
    /// every trial of a study.
    Participant(u32),
    /// The simulated participant's motion noise in one trial (by the participant's index).
    ParticipantMotion(u32),
    /// Simulated motion-capture noise and drop-outs of one tracked body.
    Mocap(u32),
    /// The simulated headset's drift, jumps and noise.
    Headset,
    /// The simulated placement check's person, targets and walk (by repeat): the same at every
    /// walk length.
    Placement(u32),
    /// That person's hand at each placement (by repeat).
    PlacementHand(u32),
    /// The targets of a placement check run in a trial (`live --placement`, the mirror's).
    PlacementTargets,
}

impl Stream {
    fn id(self) -> u64 {
        match self {
            Stream::Spray => 1,
            Stream::Participant(i) => (2 << 32) | i as u64,
            Stream::Mocap(i) => (3 << 32) | i as u64,
            Stream::Headset => 4 << 32,
            Stream::ParticipantMotion(i) => (5 << 32) | i as u64,
            Stream::Placement(i) => (6 << 32) | i as u64,
            Stream::PlacementHand(i) => (7 << 32) | i as u64,
            Stream::PlacementTargets => 8 << 32,
        }
    }
}

/// The generator of `stream` for run `seed`.
pub fn stream(seed: u64, stream: Stream) -> Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream.id());
    rng
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng as _;

    #[test]
    fn streams_are_reproducible_and_independent() {
        let a: Vec<u32> = (0..4).map(|_| stream(7, Stream::Spray).random()).collect();
        assert!(a.windows(2).all(|w| w[0] == w[1]));
        let x: u64 = stream(7, Stream::Spray).random();
        let y: u64 = stream(7, Stream::Mocap(0)).random();
        let z: u64 = stream(8, Stream::Spray).random();
        assert_ne!(x, y);
        assert_ne!(x, z);
    }
}
