//! Seeded random draws shared by the fault injectors (the runner's measurement dropouts, the
//! MPC's deliberate solve failures) and the bootstrap of [`stats`](crate::stats). Depends on nothing else of the crate.

/// Seeded Bernoulli draws (splitmix64).
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Draws {
    p: f64,
    state: u64,
}

impl Draws {
    /// Draws with probability `p` (checked by the caller), seeded by `seed`.
    pub(crate) fn new(p: f64, seed: u64) -> Self {
        Draws { p, state: seed }
    }

    /// One draw: true with probability `p`.
    #[cfg_attr(not(feature = "std"), allow(dead_code))]
    pub(crate) fn hit(&mut self) -> bool {
        if self.p <= 0.0 {
            return false;
        }
        self.uniform() < self.p
    }

    /// One uniform draw in `[0, 1)`.
    pub(crate) fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// The next 64 random bits.
    pub(crate) fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
}
