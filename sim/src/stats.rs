//! Mean and 95 % confidence interval over repeated trials: the
//! Student t interval `mean ± t₀.₉₇₅(n−1) s/√n` of the trials that gave a
//! finite value.

/// Two-sided 97.5 % quantiles of Student's t for 1..=30 degrees of
/// freedom (standard tables, e.g. NIST/SEMATECH e-Handbook of Statistical
/// Methods, table 1.3.6.7.2).
const T_975: [f64; 30] = [
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
    2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
    2.052, 2.048, 2.045, 2.042,
];

/// The 97.5 % quantile of Student's t with `dof` degrees of freedom (the
/// normal's 1.960 past 30; NaN for 0).
pub fn t_975(dof: usize) -> f64 {
    match dof {
        0 => f64::NAN,
        d if d <= T_975.len() => T_975[d - 1],
        _ => 1.960,
    }
}

/// Mean and the half-width of its 95 % confidence interval.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeanCi {
    /// Mean of the finite values (NaN if none).
    pub mean: f64,
    /// `t₀.₉₇₅(n−1) s/√n` (NaN for fewer than two finite values).
    pub half_width: f64,
    /// How many finite values.
    pub n: usize,
}

impl MeanCi {
    /// Over the finite entries of `values`.
    pub fn of(values: &[f64]) -> Self {
        let v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
        let n = v.len();
        if n == 0 {
            return Self {
                mean: f64::NAN,
                half_width: f64::NAN,
                n,
            };
        }
        let mean = v.iter().sum::<f64>() / n as f64;
        if n < 2 {
            return Self {
                mean,
                half_width: f64::NAN,
                n,
            };
        }
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        Self {
            mean,
            half_width: t_975(n - 1) * (var / n as f64).sqrt(),
            n,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interval_of_a_known_sample() {
        // 1..=16: mean 8.5, s = sqrt(22.667) = 4.761, t(15) = 2.131.
        let v: Vec<f64> = (1..=16).map(f64::from).collect();
        let c = MeanCi::of(&v);
        assert_eq!(c.n, 16);
        assert!((c.mean - 8.5).abs() < 1e-12);
        let expect = 2.131 * (22.666_666_666_666_668f64 / 16.0).sqrt();
        assert!((c.half_width - expect).abs() < 1e-12, "{}", c.half_width);
        // Non-finite entries are left out; one value has no interval.
        let c = MeanCi::of(&[2.0, f64::NAN]);
        assert_eq!((c.mean, c.n), (2.0, 1));
        assert!(c.half_width.is_nan());
        assert!(MeanCi::of(&[]).mean.is_nan());
        assert_eq!(t_975(40), 1.960);
        assert!(t_975(0).is_nan());
    }
}
