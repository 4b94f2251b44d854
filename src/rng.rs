//! Seeded random draws shared by the fault injectors (the runner's measurement dropouts, the
//! MPC's deliberate solve failures) and the crate's own tests. Depends on nothing else of the
//! crate.

/// The splitmix64 stream: uniform draws in `[0, 1)` from a seed.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct SplitMix64(u64);

impl SplitMix64 {
    /// The stream seeded by `seed`.
    pub(crate) fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }

    /// The next draw, uniform in `[0, 1)` (53 bits).
    pub(crate) fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Seeded Bernoulli draws (splitmix64).
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Draws {
    p: f64,
    stream: SplitMix64,
}

impl Draws {
    /// Draws with probability `p` (checked by the caller), seeded by `seed`.
    pub(crate) fn new(p: f64, seed: u64) -> Self {
        Draws {
            p,
            stream: SplitMix64::new(seed),
        }
    }

    /// One draw: true with probability `p`.
    pub(crate) fn hit(&mut self) -> bool {
        if self.p <= 0.0 {
            return false;
        }
        self.stream.uniform() < self.p
    }
}
