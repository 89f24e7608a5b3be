//! How late a real-time loop ran: a bounded histogram (0.1 ms bins up to
//! 100 ms, one overflow bin, the exact maximum) with its median, p99 and
//! maximum, for the summaries of `apm fly` and `apm vehicle`.

use std::time::Duration;

/// Bin width, s.
const BIN_S: f64 = 1e-4;
/// Bins below the overflow bin.
const BINS: usize = 1000;

/// Lateness histogram.
#[derive(Clone, Debug)]
pub struct Lateness {
    bins: Vec<u64>,
    count: u64,
    max_s: f64,
}

impl Default for Lateness {
    fn default() -> Self {
        Self {
            bins: vec![0; BINS + 1],
            count: 0,
            max_s: 0.0,
        }
    }
}

impl Lateness {
    /// Records one lateness.
    pub fn record(&mut self, late: Duration) {
        let s = late.as_secs_f64();
        let k = ((s / BIN_S) as usize).min(BINS);
        self.bins[k] += 1;
        self.count += 1;
        self.max_s = self.max_s.max(s);
    }

    /// Samples recorded.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Upper edge of the bin holding quantile `q` in [0, 1], s (the exact
    /// maximum for the overflow bin); 0 when empty.
    pub fn quantile_s(&self, q: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (k, n) in self.bins.iter().enumerate() {
            seen += n;
            if seen >= rank {
                return if k == BINS {
                    self.max_s
                } else {
                    ((k + 1) as f64 * BIN_S).min(self.max_s)
                };
            }
        }
        self.max_s
    }

    /// Largest lateness, s.
    pub fn max_s(&self) -> f64 {
        self.max_s
    }

    /// `median a ms, p99 b ms, max c ms`.
    pub fn summary(&self) -> String {
        format!(
            "median {:.2} ms, p99 {:.2} ms, max {:.2} ms",
            1e3 * self.quantile_s(0.5),
            1e3 * self.quantile_s(0.99),
            1e3 * self.max_s
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_to_the_bin() {
        let mut l = Lateness::default();
        for us in 0..100u64 {
            l.record(Duration::from_micros(us * 10)); // 0 .. 0.99 ms
        }
        l.record(Duration::from_millis(250)); // overflow
        assert_eq!(l.count(), 101);
        // The 51st of 101 samples is 0.5 ms, in the bin (0.5, 0.6] ms.
        assert!(
            (l.quantile_s(0.5) - 0.6e-3).abs() < 1e-12,
            "{}",
            l.quantile_s(0.5)
        );
        assert_eq!(l.quantile_s(1.0), 0.25);
        assert_eq!(l.max_s(), 0.25);
        assert_eq!(Lateness::default().quantile_s(0.99), 0.0);
    }
}
