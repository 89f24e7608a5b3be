//! The seeded generator every bench and registry-wide test draws its varied
//! inputs from: core's [`SplitMix64`] (tiny, fast, and the same stream on
//! every machine, so runs compare input for input) with ranged draws.

use apm_core::rng::SplitMix64;
use nalgebra::Vector3;

/// [`SplitMix64`] (Steele, Lea, Flood, 2014) over a 64-bit state,
/// `Rng(seed)`, with ranged uniforms.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rng(pub u64);

impl Rng {
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        let mut g = SplitMix64::new(self.0);
        let x = g.next_u64();
        self.0 = g.state();
        x
    }

    /// The next uniform number in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        let mut g = SplitMix64::new(self.0);
        let x = g.uniform();
        self.0 = g.state();
        x
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Uniform in [-a, a).
    pub fn sym(&mut self, a: f64) -> f64 {
        self.range(-a, a)
    }

    /// Each component uniform in [-a, a).
    pub fn vec(&mut self, a: f64) -> Vector3<f64> {
        Vector3::new(self.sym(a), self.sym(a), self.sym(a))
    }
}

#[cfg(test)]
mod tests {
    use super::Rng;

    #[test]
    fn reproducible_and_in_range() {
        let (mut a, mut b) = (Rng(7), Rng(7));
        let mut sum = 0.0;
        for _ in 0..10_000 {
            let x = a.uniform();
            assert_eq!(x.to_bits(), b.uniform().to_bits());
            assert!((0.0..1.0).contains(&x));
            sum += x;
        }
        // Mean of 10^4 uniforms: 0.5 ± 4.6σ (σ = 0.0029).
        assert!((sum / 1e4 - 0.5).abs() < 0.0133, "{}", sum / 1e4);
        assert_ne!(Rng(7).uniform(), Rng(8).uniform());
    }
}
