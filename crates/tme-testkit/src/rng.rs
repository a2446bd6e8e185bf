//! The random numbers of tests, benchmarks and seed files: deterministic, no dependency.

/// Marsaglia's xorshift64 (shifts 13, 7, 17), values uniform in [-1, 1).
///
/// Good enough for test data and reproducible everywhere: the same seed gives the same
/// numbers on every platform and run.
#[derive(Debug, Clone)]
pub struct Rng {
    state: u64,
}

impl Rng {
    /// A generator for `seed` (any value, 0 included): the seed is mixed by one
    /// splitmix64 step, so that nearby seeds give unrelated streams.
    pub fn new(seed: u64) -> Rng {
        let mut z = seed.wrapping_add(0x9e37_79b9_7f4a_7c15);
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        // xorshift never leaves 0; any other state is on its one full-period cycle.
        Rng::from_state((z ^ (z >> 31)) | 1)
    }

    /// A generator starting from this raw xorshift state (not mixed), to reproduce a
    /// stream written down elsewhere (the fuzz seed files, the latency example).
    ///
    /// # Panics
    ///
    /// If `state` is 0, which xorshift never leaves.
    pub fn from_state(state: u64) -> Rng {
        assert_ne!(state, 0, "xorshift64 needs a nonzero state");
        Rng { state }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state ^= self.state << 13;
        self.state ^= self.state >> 7;
        self.state ^= self.state << 17;
        self.state
    }

    /// Uniform in [-1, 1), from the top 53 bits.
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }

    /// `n` values uniform in [-1, 1).
    pub fn vec(&mut self, n: usize) -> Vec<f64> {
        (0..n).map(|_| self.uniform()).collect()
    }

    /// `n` values uniform in [-scale, scale).
    pub fn scaled_vec(&mut self, n: usize, scale: f64) -> Vec<f64> {
        (0..n).map(|_| scale * self.uniform()).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::Rng;

    #[test]
    fn streams_are_reproducible_and_in_range() {
        let (a, b) = (Rng::new(3).vec(1000), Rng::new(3).vec(1000));
        assert_eq!(a, b);
        assert!(a.iter().all(|v| (-1.0..1.0).contains(v)));
        assert_ne!(Rng::new(0).vec(4), Rng::new(1).vec(4));
        let mean = a.iter().sum::<f64>() / a.len() as f64;
        assert!(mean.abs() < 0.1, "{mean}");
    }

    #[test]
    fn a_raw_state_is_the_plain_xorshift_stream() {
        let mut r = Rng::from_state(1);
        assert_eq!(r.next_u64(), 0x4082_2041);
        assert_eq!(
            Rng::from_state(7).scaled_vec(3, 1.0),
            Rng::from_state(7).vec(3)
        );
    }
}
