//! Translational PD with feed-forward (paper eq. 9):
//!
//! ```text
//! Λ = m a_d + m g e3 - K_d ė - K_p e,     e = p - p_d
//! ```
//!
//! the thrust vector that, on the hover-linearised eq. 5, gives the error
//! dynamics `m ë + K_d ė + K_p e = 0`. With admittance on, `p_d, v_d, a_d`
//! are the admittance reference `p_r, ṗ_r, p̈_r`.
//!
//! The gains may be full symmetric positive-definite matrices. The outer loop
//! is sampled: [`PositionPd::check_rate`] refuses gains that make the sampled
//! loop (ZOH double integrator of mass `m` under this PD) unstable at the
//! configured step.
//!
//! # Where the paper is silent: a far setpoint
//!
//! Eq. 9 asks a force proportional to the position error, so a setpoint
//! 10 m away asks for ten times what one 1 m away does, and the vehicle
//! accelerates until the thrust saturates. PX4 bounds what a far setpoint
//! asks in its position loop (`PositionControl::_positionControl`: the
//! velocity setpoint `K_p,pos (p_sp − p)` constrained to the velocity limits,
//! `ControlMath::constrainXY`). Eq. 9 has no velocity setpoint, but its
//! error dynamics `m ë + K_d ė + K_p e = 0` approach at the speed
//! `ė = −K_d⁻¹ K_p e` once the acceleration has died out, so the same bound
//! is a limit on the error. As PX4 limits the horizontal speed by its norm
//! and the vertical apart, with `s = K_d⁻¹ K_p e`:
//!
//! ```text
//! s_xy ← s_xy · min(1, v_max / ‖s_xy‖),   s_z ← clamp(s_z, −v_max, v_max),   e ← (K_d⁻¹ K_p)⁻¹ s
//! ```
//!
//! ([`PositionPdConfig::max_approach_speed_mps`]; `None` leaves eq. 9 as
//! printed). The horizontal direction is kept, the vertical limit does not
//! touch the horizontal error (diagonal gains), and with the error limited
//! the law is eq. 9 about a nearer point on the way.

use crate::scalar::{lit, Real};
use core::fmt;
use nalgebra::{Matrix2, Matrix3, SymmetricEigen, Vector3};

/// Gains of eq. 9 (row-major 3×3). In TOML each gain is the 3×3 matrix
/// (as it is written back) or its diagonal, `kp = [30.0, 30.0, 40.0]`
/// ([`matrix_or_diagonal`]).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
#[serde(bound(deserialize = "T: Real + serde::Deserialize<'de>"))]
pub struct PositionPdConfig<T> {
    /// `K_p`, N/m, symmetric positive definite.
    #[serde(deserialize_with = "matrix_or_diagonal")]
    pub kp: [[T; 3]; 3],
    /// `K_d`, N·s/m, symmetric positive definite.
    #[serde(deserialize_with = "matrix_or_diagonal")]
    pub kd: [[T; 3]; 3],
    /// The largest approach speed a far setpoint may ask, m/s (module doc:
    /// the position error is limited to `‖K_d⁻¹ K_p e‖ <= v_max` before
    /// eq. 9). Positive and finite; `None` (missing from the TOML) leaves
    /// eq. 9 unlimited, as the paper prints it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_approach_speed_mps: Option<T>,
}

/// A gain matrix as three rows of three numbers, or as the three numbers
/// of its diagonal (the off-diagonal zero): one of either, never a mix.
/// Reads through `deserialize_any` without allocating (no_std).
pub fn matrix_or_diagonal<'de, D, T>(d: D) -> Result<[[T; 3]; 3], D::Error>
where
    D: serde::Deserializer<'de>,
    T: Real,
{
    use serde::de::{Error, SeqAccess, Visitor};

    /// One element: a number (a diagonal entry) or a row.
    enum Element<T> {
        Number(T),
        Row([T; 3]),
    }

    struct ElementVisitor<T>(core::marker::PhantomData<T>);

    impl<'de, T: Real> Visitor<'de> for ElementVisitor<T> {
        type Value = Element<T>;
        fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            f.write_str("a number or a row of 3 numbers")
        }
        fn visit_f64<E: Error>(self, v: f64) -> Result<Self::Value, E> {
            Ok(Element::Number(lit(v)))
        }
        fn visit_i64<E: Error>(self, v: i64) -> Result<Self::Value, E> {
            Ok(Element::Number(lit(v as f64)))
        }
        fn visit_u64<E: Error>(self, v: u64) -> Result<Self::Value, E> {
            Ok(Element::Number(lit(v as f64)))
        }
        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
            let mut row = [T::zero(); 3];
            for (i, r) in row.iter_mut().enumerate() {
                let Element::Number(x) = seq
                    .next_element_seed(ElementSeed::<T>(core::marker::PhantomData))?
                    .ok_or_else(|| A::Error::invalid_length(i, &"a row of 3 numbers"))?
                else {
                    return Err(A::Error::custom(
                        "a row of the gain holds numbers, not rows",
                    ));
                };
                *r = x;
            }
            if seq
                .next_element_seed(ElementSeed::<T>(core::marker::PhantomData))?
                .is_some()
            {
                return Err(A::Error::invalid_length(4, &"a row of 3 numbers"));
            }
            Ok(Element::Row(row))
        }
    }

    struct ElementSeed<T>(core::marker::PhantomData<T>);

    impl<'de, T: Real> serde::de::DeserializeSeed<'de> for ElementSeed<T> {
        type Value = Element<T>;
        fn deserialize<D2: serde::Deserializer<'de>>(
            self,
            d: D2,
        ) -> Result<Self::Value, D2::Error> {
            d.deserialize_any(ElementVisitor(core::marker::PhantomData))
        }
    }

    struct GainVisitor<T>(core::marker::PhantomData<T>);

    impl<'de, T: Real> Visitor<'de> for GainVisitor<T> {
        type Value = [[T; 3]; 3];
        fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            f.write_str("a 3×3 matrix or its diagonal of 3 numbers")
        }
        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
            let z = T::zero();
            let mut m = [[z; 3]; 3];
            let mut diagonal = None;
            for i in 0..3 {
                let e = seq
                    .next_element_seed(ElementSeed::<T>(core::marker::PhantomData))?
                    .ok_or_else(|| A::Error::invalid_length(i, &self))?;
                match (e, diagonal) {
                    (Element::Number(x), None | Some(true)) => {
                        diagonal = Some(true);
                        m[i][i] = x;
                    }
                    (Element::Row(r), None | Some(false)) => {
                        diagonal = Some(false);
                        m[i] = r;
                    }
                    _ => {
                        return Err(A::Error::custom(
                            "a gain is 3 rows or 3 diagonal numbers, not a mix",
                        ))
                    }
                }
            }
            if seq
                .next_element_seed(ElementSeed::<T>(core::marker::PhantomData))?
                .is_some()
            {
                return Err(A::Error::invalid_length(4, &self));
            }
            Ok(m)
        }
    }

    d.deserialize_seq(GainVisitor(core::marker::PhantomData))
}

impl<T: Real> PositionPdConfig<T> {
    /// Diagonal gains.
    pub fn diagonal(kp: [T; 3], kd: [T; 3]) -> Self {
        let z = T::zero();
        Self {
            kp: [[kp[0], z, z], [z, kp[1], z], [z, z, kp[2]]],
            kd: [[kd[0], z, z], [z, kd[1], z], [z, z, kd[2]]],
            max_approach_speed_mps: None,
        }
    }

    /// The same gains with the approach speed limited to `v_max` m/s.
    pub fn with_approach_limit(mut self, v_max: T) -> Self {
        self.max_approach_speed_mps = Some(v_max);
        self
    }
}

/// Which gain is invalid, and why.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PdError<T> {
    /// Not symmetric: the largest asymmetry |K_ij - K_ji|.
    NotSymmetric {
        /// "kp" or "kd".
        gain: &'static str,
        /// Largest asymmetry.
        asymmetry: T,
    },
    /// Not positive definite: its smallest eigenvalue.
    NotPositiveDefinite {
        /// "kp" or "kd".
        gain: &'static str,
        /// Smallest eigenvalue.
        min_eigenvalue: T,
    },
    /// The sampled loop is unstable at this step: the spectral radius.
    UnstableAtRate {
        /// The outer-loop step, s.
        dt: T,
        /// Spectral radius of the sampled closed loop (>= 1).
        spectral_radius: T,
    },
    /// Mass not positive.
    Mass(T),
    /// The approach-speed limit is not positive and finite.
    ApproachSpeed(T),
}

impl<T: fmt::Display> fmt::Display for PdError<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PdError::NotSymmetric { gain, asymmetry } => {
                write!(f, "{gain} is not symmetric (asymmetry {asymmetry})")
            }
            PdError::NotPositiveDefinite { gain, min_eigenvalue } => {
                write!(f, "{gain} is not positive definite (smallest eigenvalue {min_eigenvalue})")
            }
            PdError::UnstableAtRate { dt, spectral_radius } => write!(
                f,
                "position gains are unstable at dt = {dt} s (sampled spectral radius {spectral_radius})"
            ),
            PdError::Mass(m) => write!(f, "mass {m} kg must be positive and finite"),
            PdError::ApproachSpeed(v) => {
                write!(f, "max_approach_speed_mps {v} must be positive and finite")
            }
        }
    }
}

/// Eq. 9.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PositionPd<T: Real> {
    kp: Matrix3<T>,
    kd: Matrix3<T>,
    /// Both gains diagonal (every off-diagonal entry exactly zero, as in
    /// the paper's and every preset's): eq. 9 then multiplies per axis, the
    /// same numbers as the full products, which only add exact zeros.
    diagonal: bool,
    /// `(K_d⁻¹ K_p, its inverse, v_max)` of the approach-speed limit, when
    /// configured.
    approach: Option<(Matrix3<T>, Matrix3<T>, T)>,
    mass: T,
    gravity: T,
}

fn spd_check<T: Real>(gain: &'static str, k: &Matrix3<T>) -> Result<(T, T), PdError<T>> {
    let asym = (k - k.transpose()).abs().max();
    if !(asym <= lit::<T>(1e-9) * (T::one() + k.abs().max())) {
        return Err(PdError::NotSymmetric {
            gain,
            asymmetry: asym,
        });
    }
    let eig = SymmetricEigen::new(*k).eigenvalues;
    let (min, max) = (eig.min(), eig.max());
    if !(min > T::zero()) || !max.is_finite() {
        return Err(PdError::NotPositiveDefinite {
            gain,
            min_eigenvalue: min,
        });
    }
    Ok((min, max))
}

impl<T: Real> PositionPd<T> {
    /// Validated gains for a base of `mass` kg under `gravity` m/s².
    pub fn new(config: &PositionPdConfig<T>, mass: T, gravity: T) -> Result<Self, PdError<T>> {
        if !(mass.is_finite() && mass > T::zero()) {
            return Err(PdError::Mass(mass));
        }
        let kp = Matrix3::from_fn(|i, j| config.kp[i][j]);
        let kd = Matrix3::from_fn(|i, j| config.kd[i][j]);
        spd_check("kp", &kp)?;
        spd_check("kd", &kd)?;
        let off_diagonal_zero =
            |k: &Matrix3<T>| (0..3).all(|i| (0..3).all(|j| i == j || k[(i, j)] == T::zero()));
        let approach = match config.max_approach_speed_mps {
            None => None,
            Some(v) if v.is_finite() && v > T::zero() => {
                // K_d is positive definite (checked), so invertible.
                let singular = |gain| PdError::NotPositiveDefinite {
                    gain,
                    min_eigenvalue: T::zero(),
                };
                let kd_inv = kd.try_inverse().ok_or(singular("kd"))?;
                let kp_inv = kp.try_inverse().ok_or(singular("kp"))?;
                Some((kd_inv * kp, kp_inv * kd, v))
            }
            Some(v) => return Err(PdError::ApproachSpeed(v)),
        };
        Ok(Self {
            kp,
            kd,
            diagonal: off_diagonal_zero(&kp) && off_diagonal_zero(&kd),
            approach,
            mass,
            gravity,
        })
    }

    /// Refuses gains whose sampled loop is unstable at step `dt`.
    ///
    /// The check runs on the axes of `K_p` when `K_p` and `K_d` commute
    /// (diagonal or isotropic gains: exact); otherwise on the worst pairing of
    /// their extreme eigenvalues (a sufficient check for the usual
    /// near-diagonal gains). For one axis with gains `(kp, kd)` the ZOH double
    /// integrator under the held PD is
    /// `[[1 - kp h²/2m, h - kd h²/2m], [-kp h/m, 1 - kd h/m]]`.
    pub fn check_rate(&self, dt: T) -> Result<(), PdError<T>> {
        let h = dt;
        let m = self.mass;
        let two = lit::<T>(2.0);
        let radius = |kp: T, kd: T| {
            let a = Matrix2::new(
                T::one() - kp * h * h / (two * m),
                h - kd * h * h / (two * m),
                -kp * h / m,
                T::one() - kd * h / m,
            );
            // Eigenvalues of a real 2×2: tr/2 ± sqrt(tr²/4 - det).
            let tr = a.trace();
            let det = a.determinant();
            let disc = tr * tr / lit(4.0) - det;
            if disc >= T::zero() {
                let s = disc.sqrt();
                ((tr / two) + s).abs().max(((tr / two) - s).abs())
            } else {
                det.abs().sqrt()
            }
        };
        let commute = (self.kp * self.kd - self.kd * self.kp).abs().max()
            <= lit::<T>(1e-9) * (T::one() + self.kp.abs().max() * self.kd.abs().max());
        let mut worst = T::zero();
        if commute {
            let eig = SymmetricEigen::new(self.kp);
            for i in 0..3 {
                let v = eig.eigenvectors.column(i);
                let kd_i = (v.transpose() * self.kd * v)[(0, 0)];
                worst = worst.max(radius(eig.eigenvalues[i], kd_i));
            }
        } else {
            let ep = SymmetricEigen::new(self.kp).eigenvalues;
            let ed = SymmetricEigen::new(self.kd).eigenvalues;
            for &kp in &[ep.min(), ep.max()] {
                for &kd in &[ed.min(), ed.max()] {
                    worst = worst.max(radius(kp, kd));
                }
            }
        }
        if worst < T::one() {
            Ok(())
        } else {
            Err(PdError::UnstableAtRate {
                dt,
                spectral_radius: worst,
            })
        }
    }

    /// `K_p`.
    pub fn kp(&self) -> &Matrix3<T> {
        &self.kp
    }

    /// `K_d`.
    pub fn kd(&self) -> &Matrix3<T> {
        &self.kd
    }

    /// The mass `m`, kg.
    pub fn mass(&self) -> T {
        self.mass
    }

    /// The gravity `g`, m/s².
    pub fn gravity(&self) -> T {
        self.gravity
    }

    /// The approach-speed limit, m/s, if configured.
    pub fn max_approach_speed_mps(&self) -> Option<T> {
        self.approach.map(|(_, _, v)| v)
    }

    /// Eq. 9: `Λ = m a_d + m g e3 - K_d (v - v_d) - K_p (p - p_d)`, world, N
    /// (with the position error limited to the approach speed, when
    /// configured: module doc).
    #[inline(always)]
    pub fn thrust_vector(
        &self,
        position: &Vector3<T>,
        velocity: &Vector3<T>,
        desired_position: &Vector3<T>,
        desired_velocity: &Vector3<T>,
        desired_acceleration: &Vector3<T>,
    ) -> Vector3<T> {
        self.thrust_vector_limited(
            position,
            velocity,
            desired_position,
            desired_velocity,
            desired_acceleration,
        )
        .0
    }

    /// [`Self::thrust_vector`], and whether the approach-speed limit
    /// shortened the position error (the `approach_speed` bit).
    #[inline(always)]
    pub fn thrust_vector_limited(
        &self,
        position: &Vector3<T>,
        velocity: &Vector3<T>,
        desired_position: &Vector3<T>,
        desired_velocity: &Vector3<T>,
        desired_acceleration: &Vector3<T>,
    ) -> (Vector3<T>, bool) {
        let mut e = position - desired_position;
        let mut limited = false;
        if let Some((m, m_inv, v_max)) = &self.approach {
            let v_max = *v_max;
            let mut s = if self.diagonal {
                Vector3::new(m[(0, 0)] * e.x, m[(1, 1)] * e.y, m[(2, 2)] * e.z)
            } else {
                m * e
            };
            // ‖s_xy‖ <= v_max (squared: the root off the common path) and
            // |s_z| <= v_max.
            let h2 = s.x * s.x + s.y * s.y;
            if h2 > v_max * v_max {
                let k = v_max / h2.sqrt();
                s.x *= k;
                s.y *= k;
                limited = true;
            }
            if s.z.abs() > v_max {
                s.z = v_max.copysign(s.z);
                limited = true;
            }
            if limited {
                e = if self.diagonal {
                    Vector3::new(
                        m_inv[(0, 0)] * s.x,
                        m_inv[(1, 1)] * s.y,
                        m_inv[(2, 2)] * s.z,
                    )
                } else {
                    m_inv * s
                };
            }
        }
        let e_dot = velocity - desired_velocity;
        let mut lam = if self.diagonal {
            let (kp, kd) = (&self.kp, &self.kd);
            Vector3::new(
                desired_acceleration.x * self.mass - kd[(0, 0)] * e_dot.x - kp[(0, 0)] * e.x,
                desired_acceleration.y * self.mass - kd[(1, 1)] * e_dot.y - kp[(1, 1)] * e.y,
                desired_acceleration.z * self.mass - kd[(2, 2)] * e_dot.z - kp[(2, 2)] * e.z,
            )
        } else {
            desired_acceleration * self.mass - self.kd * e_dot - self.kp * e
        };
        lam.z += self.mass * self.gravity;
        (lam, limited)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pd() -> PositionPd<f64> {
        PositionPd::new(
            &PositionPdConfig::diagonal([30.0, 30.0, 40.0], [20.0, 20.0, 24.0]),
            3.53,
            9.81,
        )
        .unwrap()
    }

    /// In TOML a gain is its 3×3 matrix or its diagonal; a mix, a short
    /// row or a fourth number is refused, and the output is the matrix.
    #[test]
    fn a_gain_reads_as_a_matrix_or_its_diagonal() {
        let read = |kp: &str| {
            toml::from_str::<PositionPdConfig<f64>>(&format!("kp = {kp}\nkd = [16.0, 16, 20.0]\n"))
        };
        let diagonal = read("[30, 30.0, 40]").unwrap();
        assert_eq!(
            diagonal,
            PositionPdConfig::diagonal([30.0, 30.0, 40.0], [16.0, 16.0, 20.0])
        );
        let full = read("[[30.0, 1.0, 0.0], [1.0, 30.0, 0.0], [0.0, 0.0, 40.0]]").unwrap();
        assert_eq!(full.kp[0], [30.0, 1.0, 0.0]);
        assert_eq!(full.kp[1][0], 1.0);
        let f32s = toml::from_str::<PositionPdConfig<f32>>("kp = [1, 2, 3]\nkd = [4, 5, 6]\n");
        assert_eq!(f32s.unwrap().kd[2][2], 6.0f32);
        for (bad, why) in [
            ("[30.0, 30.0]", "invalid length 2"),
            ("[30.0, 30.0, 40.0, 1.0]", "invalid length 4"),
            ("[30.0, [0.0, 30.0, 0.0], 40.0]", "not a mix"),
            (
                "[[30.0, 0.0], [0.0, 30.0, 0.0], [0.0, 0.0, 40.0]]",
                "invalid length 2",
            ),
            (
                "[[30.0, [0.0, 1.0, 2.0], 0.0], [0.0, 30.0, 0.0], [0.0, 0.0, 40.0]]",
                "not rows",
            ),
            ("[\"stiff\", 30.0, 40.0]", "a number or a row of 3 numbers"),
            ("30.0", "a 3×3 matrix or its diagonal"),
        ] {
            let e = read(bad).unwrap_err().to_string();
            assert!(e.contains(why), "{bad}: {e}");
        }
        // Written back, a diagonal gain is the matrix, which reads again.
        let text = toml::to_string(&diagonal).unwrap();
        assert!(
            text.contains("kp = [[30.0, 0.0, 0.0], [0.0, 30.0, 0.0], [0.0, 0.0, 40.0]]"),
            "{text}"
        );
        assert_eq!(
            toml::from_str::<PositionPdConfig<f64>>(&text).unwrap(),
            diagonal
        );
    }

    #[test]
    fn hover_is_weight() {
        let p = Vector3::new(1.0, 2.0, 3.0);
        let z = Vector3::zeros();
        let lam = pd().thrust_vector(&p, &z, &p, &z, &z);
        assert!((lam - Vector3::new(0.0, 0.0, 3.53 * 9.81)).norm() < 1e-12);
    }

    #[test]
    fn error_and_feed_forward_terms() {
        let z = Vector3::zeros();
        let lam = pd().thrust_vector(
            &Vector3::new(0.1, 0.0, -0.2),
            &Vector3::new(0.0, 0.5, 0.0),
            &z,
            &z,
            &Vector3::new(1.0, 0.0, 0.0),
        );
        assert!((lam.x - (3.53 - 30.0 * 0.1)).abs() < 1e-12);
        assert!((lam.y - (-20.0 * 0.5)).abs() < 1e-12);
        assert!((lam.z - (3.53 * 9.81 + 40.0 * 0.2)).abs() < 1e-12);
    }

    #[test]
    fn diagonal_path_equals_the_full_products() {
        let (p, v, pd_, vd, ad) = (
            Vector3::new(0.3, -1.2, 2.5),
            Vector3::new(-0.4, 0.9, 0.1),
            Vector3::new(0.0, 0.5, 1.0),
            Vector3::new(0.2, 0.0, -0.3),
            Vector3::new(1.5, -0.7, 0.2),
        );
        let diag = pd();
        assert!(diag.diagonal);
        let lam = diag.thrust_vector(&p, &v, &pd_, &vd, &ad);
        let mut full = (ad * diag.mass() - diag.kd() * (v - vd)) - diag.kp() * (p - pd_);
        full.z += diag.mass() * diag.gravity();
        assert_eq!(lam, full);
        // One off-diagonal entry takes the full path, and it matters.
        let mut c = PositionPdConfig::diagonal([30.0, 30.0, 40.0], [20.0, 20.0, 24.0]);
        c.kp[0][1] = 5.0;
        c.kp[1][0] = 5.0;
        let coupled = PositionPd::new(&c, 3.53, 9.81).unwrap();
        assert!(!coupled.diagonal);
        let lam_c = coupled.thrust_vector(&p, &v, &pd_, &vd, &ad);
        assert!((lam_c.x - (lam.x - 5.0 * (p - pd_).y)).abs() < 1e-12);
        assert!((lam_c.y - (lam.y - 5.0 * (p - pd_).x)).abs() < 1e-12);
    }

    #[test]
    fn refuses_indefinite_and_asymmetric_gains() {
        let mut c = PositionPdConfig::diagonal([30.0f64, -1.0, 40.0], [20.0, 20.0, 24.0]);
        match PositionPd::new(&c, 3.53, 9.81) {
            Err(PdError::NotPositiveDefinite {
                gain: "kp",
                min_eigenvalue,
            }) => {
                assert!((min_eigenvalue + 1.0).abs() < 1e-12)
            }
            other => panic!("{other:?}"),
        }
        c = PositionPdConfig::diagonal([30.0, 30.0, 40.0], [20.0, 20.0, 24.0]);
        c.kd[0][1] = 3.0;
        assert!(matches!(
            PositionPd::new(&c, 3.53, 9.81),
            Err(PdError::NotSymmetric { gain: "kd", .. })
        ));
        assert_eq!(
            PositionPd::new(&c, 0.0, 9.81).err(),
            Some(PdError::Mass(0.0))
        );
    }

    #[test]
    fn the_approach_limit_bounds_what_a_far_setpoint_asks() {
        let cfg = PositionPdConfig::diagonal([30.0, 30.0, 40.0], [20.0, 20.0, 24.0]);
        let limited = PositionPd::new(&cfg.with_approach_limit(2.0), 3.53, 9.81).unwrap();
        let free = pd();
        let z = Vector3::zeros();
        // Near: the limit does not bind, eq. 9 bit for bit.
        let p = Vector3::new(0.3, -0.2, 0.1);
        let (a, hit) = limited.thrust_vector_limited(&p, &z, &z, &z, &z);
        assert!(!hit);
        assert_eq!(a, free.thrust_vector(&p, &z, &z, &z, &z));
        // Far: the error is limited so that the approach is at v_max
        // horizontally (its direction kept) and vertically.
        let far = Vector3::new(30.0, 40.0, -40.0);
        let (a, hit) = limited.thrust_vector_limited(&far, &z, &z, &z, &z);
        assert!(hit);
        let speed = Vector3::new(a.x / 20.0, a.y / 20.0, (a.z - 3.53 * 9.81) / 24.0);
        assert!((speed.xy().norm() - 2.0).abs() < 1e-12, "{speed}");
        assert!((speed.xy().normalize() + Vector3::new(0.6, 0.8, 0.0).xy()).norm() < 1e-12);
        assert!((speed.z - 2.0).abs() < 1e-12, "{speed}");
        // The vertical limit leaves the horizontal error alone.
        let (b_up, _) =
            limited.thrust_vector_limited(&(far + Vector3::new(0.0, 0.0, 500.0)), &z, &z, &z, &z);
        assert_eq!(b_up.xy(), a.xy());
        // The steady approach: K_d (v − v_d) balances K_p e at v_max.
        let (b, _) = limited.thrust_vector_limited(&far, &speed, &z, &z, &z);
        assert!(
            (b - Vector3::new(0.0, 0.0, 3.53 * 9.81)).norm() < 1e-9,
            "{b}"
        );
        // 10 km away asks the same as 100 m away.
        let (c, _) = limited.thrust_vector_limited(&(far * 1e3), &z, &z, &z, &z);
        let (d, _) = limited.thrust_vector_limited(&(far * 10.0), &z, &z, &z, &z);
        assert!((c - d).norm() < 1e-9);
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert_eq!(
                PositionPd::new(&cfg.with_approach_limit(bad), 3.53, 9.81)
                    .err()
                    .map(|e| format!("{e}")),
                Some(format!(
                    "max_approach_speed_mps {bad} must be positive and finite"
                ))
            );
        }
    }

    #[test]
    fn sampled_stability_check() {
        let p = pd();
        assert!(p.check_rate(0.01).is_ok());
        // K_d h / m > ~4 destabilises the sampled loop.
        match p.check_rate(0.8) {
            Err(PdError::UnstableAtRate {
                spectral_radius, ..
            }) => assert!(spectral_radius >= 1.0),
            other => panic!("{other:?}"),
        }
        // Full (non-diagonal) SPD gains are accepted.
        let mut c = PositionPdConfig::diagonal([30.0, 30.0, 40.0], [20.0, 20.0, 24.0]);
        c.kp[0][1] = 5.0;
        c.kp[1][0] = 5.0;
        let full = PositionPd::new(&c, 3.53, 9.81).unwrap();
        assert!(full.check_rate(0.01).is_ok());
    }
}
