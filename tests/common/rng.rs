//! A small deterministic random generator shared by the tests and benchmarks (no extra crates).

#![allow(dead_code)]

/// Linear congruential generator (Knuth's MMIX constants); the seed is the state.
pub struct Lcg(pub u64);

impl Lcg {
    /// Next value, uniform in `[0, 1)`.
    pub fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Next integer, uniform in `lo..=hi`.
    pub fn range(&mut self, lo: i32, hi: i32) -> i32 {
        lo + (self.next_f64() * (hi - lo + 1) as f64) as i32
    }
}
