//! Helpers of the library's unit tests.

/// A deterministic xorshift generator of uniform numbers, for Ruckig-style randomized tests
/// that are the same on every run.
pub(crate) struct Uniform(pub u64);

impl Uniform {
    /// A number uniform in `[lo, hi)`.
    pub fn next(&mut self, lo: f64, hi: f64) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        lo + (hi - lo) * (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}
