//! Independent random streams derived from one seed.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// What a random stream is used for (each robot has one stream per purpose).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    /// Noise of the robot's RSSI readings.
    Rssi,
    /// Loss decisions for datagrams the robot receives.
    Inbound,
    /// Loss decisions for datagrams the robot sends.
    Outbound,
}

/// SplitMix64 finaliser: a bijective mix so nearby inputs give unrelated seeds.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The generator of `stream` for robot `robot` under `seed`.
pub fn rng_for(seed: u64, robot: usize, stream: Stream) -> ChaCha8Rng {
    let tag = match stream {
        Stream::Rssi => 1u64,
        Stream::Inbound => 2,
        Stream::Outbound => 3,
    };
    let robot = u64::try_from(robot).unwrap_or(u64::MAX);
    ChaCha8Rng::seed_from_u64(mix(mix(seed ^ mix(robot)) ^ tag))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn streams_differ_and_repeat() {
        let draw = |s, r, k| rng_for(s, r, k).random::<u64>();
        assert_eq!(draw(1, 0, Stream::Rssi), draw(1, 0, Stream::Rssi));
        let all = [
            draw(1, 0, Stream::Rssi),
            draw(1, 0, Stream::Inbound),
            draw(1, 0, Stream::Outbound),
            draw(1, 1, Stream::Rssi),
            draw(2, 0, Stream::Rssi),
        ];
        for i in 0..all.len() {
            for j in i + 1..all.len() {
                assert_ne!(all[i], all[j]);
            }
        }
    }
}
