//! Reproducible random streams.
//!
//! Every random draw of the project comes from a stream addressed by a [`StreamKey`]:
//! the family (train or test), the run seed, the episode index, the UAV id and the
//! purpose. Each stream is a ChaCha8 generator whose 256-bit seed is derived from
//! (family, seed, episode) with SplitMix64 and whose 64-bit ChaCha stream number is
//! (uav << 8 | purpose). So an episode can be replayed in isolation, and adding a
//! follower, or changing what a policy does, leaves every other stream untouched.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Which family of seeds a stream belongs to; test seeds never collide with training.
/// Also `--family` of every command line that asks (`flock rollout`, `flock fly`, the
/// simulator process).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[repr(u8)]
pub enum Family {
    /// Training seeds: episode e of run seed S.
    Train = 1,
    /// Test seeds: episode e uses test seed S + e (S = 0 and 100 episodes is the Table 2 protocol).
    Test = 2,
}

/// What a stream is used for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Purpose {
    /// Airspeed, eta_x, eta_y, eta_psi, omega_n, zeta of one UAV, drawn per control period.
    Disturbance = 1,
    /// The leader's random roll commands a_l.
    LeaderCommand = 2,
    /// The UAV's episode start state.
    InitialState = 3,
    /// A follower's exploration noise (and the draws of the `random` policy).
    Exploration = 4,
    /// The learner's network initialisation (episode 0, UAV 0 of the run's train family).
    NetworkInit = 5,
    /// The learner's mini-batch sampling from the actor's buffer (or the only buffer).
    ActorReplay = 6,
    /// The learner's mini-batch sampling from the critic's buffer.
    CriticReplay = 7,
    /// The roll-rate disturbance eta_phi of one UAV (a reading of Table 1; off by default),
    /// apart from `Disturbance` so that turning it on shifts no other draw.
    RollDisturbance = 8,
}

/// The address of one random stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct StreamKey {
    pub family: Family,
    pub seed: u64,
    pub episode: u64,
    pub uav: u32,
    pub purpose: Purpose,
}

/// SplitMix64's output function: a bijective 64-bit mixer.
fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl StreamKey {
    /// The generator for this stream, at its start.
    pub fn rng(&self) -> ChaCha8Rng {
        let mut h = splitmix64(0x666c_6f63_6b00_0000 ^ self.family as u64);
        h = splitmix64(h ^ self.seed);
        h = splitmix64(h ^ self.episode);
        let mut seed = [0u8; 32];
        for chunk in seed.chunks_exact_mut(8) {
            h = splitmix64(h);
            chunk.copy_from_slice(&h.to_le_bytes());
        }
        let mut rng = ChaCha8Rng::from_seed(seed);
        rng.set_stream(((self.uav as u64) << 8) | self.purpose as u64);
        rng
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    fn key(uav: u32, purpose: Purpose) -> StreamKey {
        StreamKey { family: Family::Train, seed: 7, episode: 3, uav, purpose }
    }

    #[test]
    fn same_key_same_stream() {
        let draws = |k: StreamKey| {
            let mut r = k.rng();
            (0..8).map(|_| r.random::<u64>()).collect::<Vec<_>>()
        };
        assert_eq!(draws(key(1, Purpose::Disturbance)), draws(key(1, Purpose::Disturbance)));
    }

    #[test]
    fn every_component_of_the_key_separates_streams() {
        let base = key(1, Purpose::Disturbance);
        let variants = [
            StreamKey { family: Family::Test, ..base },
            StreamKey { seed: 8, ..base },
            StreamKey { episode: 4, ..base },
            StreamKey { uav: 2, ..base },
            StreamKey { purpose: Purpose::Exploration, ..base },
        ];
        let first: u64 = base.rng().random();
        for v in variants {
            let x: u64 = v.rng().random();
            assert_ne!(first, x, "{v:?} collides with {base:?}");
        }
    }
}
