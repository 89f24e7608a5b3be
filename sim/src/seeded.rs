//! The seeded generator every bench and registry-wide test draws its varied
//! inputs from (SplitMix64: tiny, fast, and the same stream on every
//! machine, so runs compare input for input).

use nalgebra::Vector3;

/// SplitMix64 (Steele, Lea, Flood, 2014) over a 64-bit state; `Rng(seed)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rng(pub u64);

impl Rng {
    /// The next uniform number in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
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
