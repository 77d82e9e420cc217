//! Random streams of dataset jobs: xoshiro256** seeded by SplitMix64, from `rand_xoshiro`.
//!
//! Sample `i` of stream `k` of a job seeded with `s` draws from its own generator, keyed
//! `mix(mix(mix(s) ^ k) ^ i)` ([`Rng::for_sample`]), so results do not depend on the thread
//! count, the chunking or the sharding. The stream is the one published files were made
//! with: the key derivation, SplitMix64 seeding of the four state words, xoshiro256** and
//! the 53-bit uniform are fixed by `docs/dataset-schema.md` (Random streams), and the
//! known-value test below guards them bit for bit.

use rand_xoshiro::rand_core::{Rng as _, SeedableRng};
use rand_xoshiro::{SplitMix64, Xoshiro256StarStar};

/// Random streams: one per kind of draw, so adding one kind never shifts another.
pub mod stream {
    pub const REST_LENGTHS: u64 = 1;
    pub const OPENINGS: u64 = 2;
    /// The candidates of the authors' distribution of openings.
    pub const AUTHORS_OPENINGS: u64 = 3;
}

/// The SplitMix64 finaliser of `v`: the first SplitMix64 output from state `v`, a
/// bijection of `u64`.
fn mix(v: u64) -> u64 {
    SplitMix64::seed_from_u64(v).next_u64()
}

/// The generator of one sample: xoshiro256**, its state four SplitMix64 outputs.
#[derive(Clone, Debug)]
pub struct Rng(Xoshiro256StarStar);

impl Rng {
    /// A generator whose state is four SplitMix64 outputs from `seed`.
    pub fn from_seed(seed: u64) -> Self {
        Self(Xoshiro256StarStar::seed_from_u64(seed))
    }

    /// The generator of sample `index` in `stream` of a job seeded with `seed`.
    ///
    /// The key is `mix(mix(mix(seed) ^ stream) ^ index)`, a bijection at each step:
    /// different indices of one stream never share a key.
    pub fn for_sample(seed: u64, stream: u64, index: u64) -> Self {
        Self::from_seed(mix(mix(mix(seed) ^ stream) ^ index))
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0.next_u64()
    }

    /// Uniform in [0, 1) with 53 random bits: the top 53 bits of the next output.
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform on the unit sphere (Archimedes: z uniform in [-1, 1], azimuth uniform).
    pub fn unit_vector(&mut self) -> [f64; 3] {
        let z = 2.0 * self.uniform() - 1.0;
        let phi = 2.0 * std::f64::consts::PI * self.uniform();
        let r = (1.0 - z * z).max(0.0).sqrt();
        [r * phi.cos(), r * phi.sin(), z]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_match_the_published_generator_bit_for_bit() {
        // Computed independently (a few lines of Python integer arithmetic following the
        // reference C of SplitMix64 and xoshiro256**); these are the outputs the schema 1
        // and 2 files were made with, so they must never change.
        assert_eq!(mix(0), 0xE220_A839_7B1D_CDAF); // Vigna's splitmix64.c from state 0
        let mut r = Rng::from_seed(0);
        assert_eq!(
            [r.next_u64(), r.next_u64()],
            [0x99EC_5F36_CB75_F2B4, 0xBF6E_1F78_4956_452A]
        );
        let mut r = Rng::for_sample(7, stream::REST_LENGTHS, 3);
        assert_eq!(
            [r.next_u64(), r.next_u64(), r.next_u64()],
            [
                0x2FDC_EE4C_0556_A683,
                0x0FFD_256C_4FCC_5D4D,
                0x55F6_1903_AE46_C763
            ]
        );
        let mut r = Rng::for_sample(0, stream::OPENINGS, 0);
        assert_eq!(r.next_u64(), 0x0017_007D_A918_5A2B);
        assert_eq!(
            r.uniform(),
            (0xF874_A906_4BB8_960B_u64 >> 11) as f64 / 2f64.powi(53)
        );
    }

    #[test]
    fn uniforms_and_directions_have_the_right_moments() {
        let n = 200_000;
        let mut rng = Rng::from_seed(7);
        let u: Vec<f64> = (0..n).map(|_| rng.uniform()).collect();
        let mean = u.iter().sum::<f64>() / n as f64;
        let var = u.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(u.iter().all(|&x| (0.0..1.0).contains(&x)));
        assert!((mean - 0.5).abs() < 3e-3, "mean {mean}");
        assert!((var - 1.0 / 12.0).abs() < 2e-3, "var {var}");
        // On the unit sphere E[a] = 0 and E[a a^T] = I/3.
        let mut first = [0.0; 3];
        let mut second = [[0.0; 3]; 3];
        for _ in 0..n {
            let a = rng.unit_vector();
            let norm: f64 = a.iter().map(|x| x * x).sum();
            assert!((norm - 1.0).abs() < 1e-12);
            for (i, row) in second.iter_mut().enumerate() {
                first[i] += a[i] / n as f64;
                for (j, v) in row.iter_mut().enumerate() {
                    *v += a[i] * a[j] / n as f64;
                }
            }
        }
        for (i, row) in second.iter().enumerate() {
            assert!(first[i].abs() < 5e-3);
            for (j, v) in row.iter().enumerate() {
                let expected = if i == j { 1.0 / 3.0 } else { 0.0 };
                assert!((v - expected).abs() < 5e-3);
            }
        }
    }
}
