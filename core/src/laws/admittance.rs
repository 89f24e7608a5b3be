//! Admittance on the translational and attitude layers (paper eq. 10):
//!
//! ```text
//! M_v ë + B_v ė + K_v e = F_e
//! ```
//!
//! # Sign of the error (the paper is inconsistent here)
//!
//! The paper prints `e = p_d - p_r` for the translational case. With that sign
//! a constant force `F` gives `p_r = p_d - K_v⁻¹ F`: the reference moves
//! *against* the force and the base pushes back harder. The experiments show
//! the opposite: in fig. 6 the base is displaced along the string's pull, and
//! in fig. 9 the compliant base is "pushed back" by the wall. Both need
//!
//! ```text
//! e = p_r - p_d,   so   p_r = p_d + e,   e → K_v⁻¹ F   in steady state,
//! ```
//!
//! which is what this module implements (and what the tests assert: a force
//! in +y moves the reference in +y). The same holds on the attitude layer:
//! `e = ψ_r - ψ_d` driven by the external torque estimate.
//!
//! `M_v`, `B_v`, `K_v` are taken diagonal (the paper uses `c·I₃` throughout);
//! each axis is then one exact-ZOH [`SecondOrder`].

use super::second_order::{SecondOrder, SecondOrderError, SecondOrderOutput, SecondOrderParams};
use crate::scalar::Real;
use nalgebra::Vector3;

/// Diagonal `M_v`, `B_v`, `K_v` of the translational admittance.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TranslationalConfig<T> {
    /// Diagonal of `M_v`, kg.
    pub mass: [T; 3],
    /// Diagonal of `B_v`, N·s/m.
    pub damping: [T; 3],
    /// Diagonal of `K_v`, N/m.
    pub stiffness: [T; 3],
}

impl<T: Real> TranslationalConfig<T> {
    /// `M_v = m I`, `B_v = b I`, `K_v = k I`.
    pub fn isotropic(m: T, b: T, k: T) -> Self {
        Self {
            mass: [m; 3],
            damping: [b; 3],
            stiffness: [k; 3],
        }
    }

    /// The parameters of axis `i`.
    pub fn axis(&self, i: usize) -> SecondOrderParams<T> {
        SecondOrderParams::new(self.mass[i], self.damping[i], self.stiffness[i])
    }

    /// Each axis positive definite; the error names the axis.
    pub fn validate(&self) -> Result<(), (usize, SecondOrderError<T>)> {
        for i in 0..3 {
            self.axis(i).validate().map_err(|e| (i, e))?;
        }
        Ok(())
    }
}

/// The reference that the position PD tracks: `p_r`, `ṗ_r`, `p̈_r`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reference<T: Real> {
    /// `p_r`, world, m.
    pub position_world: Vector3<T>,
    /// `ṗ_r`, world, m/s.
    pub velocity_world: Vector3<T>,
    /// `p̈_r`, world, m/s².
    pub acceleration_world: Vector3<T>,
}

/// Translational admittance, eq. 10 with `e = p_r - p_d` (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Translational<T> {
    axes: [SecondOrder<T>; 3],
}

impl<T: Real> Translational<T> {
    /// At rest, validated, cached for `nominal_dt`.
    pub fn new(
        config: &TranslationalConfig<T>,
        nominal_dt: T,
    ) -> Result<Self, (usize, SecondOrderError<T>)> {
        config.validate()?;
        let mk = |i: usize| SecondOrder::new(config.axis(i), nominal_dt).map_err(|e| (i, e));
        Ok(Self {
            axes: [mk(0)?, mk(1)?, mk(2)?],
        })
    }

    /// The present deviation `e = p_r - p_d`.
    pub fn deviation(&self) -> Vector3<T> {
        Vector3::new(
            self.axes[0].value(),
            self.axes[1].value(),
            self.axes[2].value(),
        )
    }

    /// Total virtual energy.
    pub fn energy(&self) -> T {
        self.axes[0].energy() + self.axes[1].energy() + self.axes[2].energy()
    }

    /// Back to rest (`p_r = p_d`).
    pub fn reset(&mut self) {
        self.axes.iter_mut().for_each(SecondOrder::reset);
    }

    /// What [`Translational::step`] would return and the per-axis outputs to
    /// [`commit`](Translational::commit), without advancing. Always
    /// inlined, as [`crate::paper::PaperController::plan`] is.
    #[inline(always)]
    pub fn advance(
        &self,
        force_world: &Vector3<T>,
        desired_position: &Vector3<T>,
        desired_velocity: &Vector3<T>,
        desired_acceleration: &Vector3<T>,
        dt: T,
    ) -> (Reference<T>, [SecondOrderOutput<T>; 3]) {
        // Written out: `[0, 1, 2].map(..)` compiles to an out-of-line
        // `try_map` call that costs more than the three filters.
        let o = [
            self.axes[0].advance(force_world.x, dt),
            self.axes[1].advance(force_world.y, dt),
            self.axes[2].advance(force_world.z, dt),
        ];
        let r = Reference {
            position_world: desired_position + Vector3::new(o[0].value, o[1].value, o[2].value),
            velocity_world: desired_velocity + Vector3::new(o[0].rate, o[1].rate, o[2].rate),
            acceleration_world: desired_acceleration
                + Vector3::new(o[0].acceleration, o[1].acceleration, o[2].acceleration),
        };
        (r, o)
    }

    /// Takes the outputs of an [`advance`](Translational::advance) over `dt`.
    #[inline]
    pub fn commit(&mut self, outputs: &[SecondOrderOutput<T>; 3], dt: T) {
        for (axis, out) in self.axes.iter_mut().zip(outputs) {
            axis.commit(out, dt);
        }
    }

    /// Advances by `dt` under the force estimate `f̃_e` (world) and returns the
    /// reference around the desired `p_d, v_d, a_d`.
    #[inline]
    pub fn step(
        &mut self,
        force_world: &Vector3<T>,
        desired_position: &Vector3<T>,
        desired_velocity: &Vector3<T>,
        desired_acceleration: &Vector3<T>,
        dt: T,
    ) -> Reference<T> {
        let o = [
            self.axes[0].step(force_world.x, dt),
            self.axes[1].step(force_world.y, dt),
            self.axes[2].step(force_world.z, dt),
        ];
        Reference {
            position_world: desired_position + Vector3::new(o[0].value, o[1].value, o[2].value),
            velocity_world: desired_velocity + Vector3::new(o[0].rate, o[1].rate, o[2].rate),
            acceleration_world: desired_acceleration
                + Vector3::new(o[0].acceleration, o[1].acceleration, o[2].acceleration),
        }
    }
}

/// Attitude admittance on one Euler angle (the paper uses yaw), eq. 10 with
/// `e = q_r - q_d` and `F_e` the external torque estimate about that axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Attitude<T> {
    filter: SecondOrder<T>,
}

impl<T: Real> Attitude<T> {
    /// At rest, validated.
    pub fn new(params: SecondOrderParams<T>, nominal_dt: T) -> Result<Self, SecondOrderError<T>> {
        Ok(Self {
            filter: SecondOrder::new(params, nominal_dt)?,
        })
    }

    /// The present deviation `q_r - q_d`, rad.
    pub fn deviation(&self) -> T {
        self.filter.value()
    }

    /// Back to rest.
    pub fn reset(&mut self) {
        self.filter.reset();
    }

    /// Advances by `dt` under the torque `τ̃_e` about the axis (N·m) and returns
    /// the reference angle `q_d + e` and its rate.
    #[inline]
    pub fn step(&mut self, torque: T, desired: T, dt: T) -> (T, T) {
        let o = self.filter.step(torque, dt);
        (desired + o.value, o.rate)
    }

    /// The filter output of one step, without advancing (see
    /// [`SecondOrder::advance`]); the reference angle is `desired + value`.
    #[inline]
    pub fn advance(&self, torque: T, dt: T) -> SecondOrderOutput<T> {
        self.filter.advance(torque, dt)
    }

    /// Takes an [`advance`](Attitude::advance)'s output.
    #[inline]
    pub fn commit(&mut self, out: &SecondOrderOutput<T>, dt: T) {
        self.filter.commit(out, dt);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reference_yields_along_the_force() {
        // The sign the paper's experiments need (module doc): +y force, +y reference.
        let cfg = TranslationalConfig::isotropic(1.0f64, 10.0, 25.0);
        let mut a = Translational::new(&cfg, 0.01).unwrap();
        let f = Vector3::new(0.0, 5.0, 0.0);
        let pd = Vector3::new(1.0, 2.0, 3.0);
        let z = Vector3::zeros();
        let mut r = a.step(&f, &pd, &z, &z, 0.01);
        assert!(r.position_world.y > pd.y);
        for _ in 0..2000 {
            r = a.step(&f, &pd, &z, &z, 0.01);
        }
        // Steady state e = K_v⁻¹ F.
        assert!((r.position_world.y - pd.y - 5.0 / 25.0).abs() < 1e-9);
        assert!((r.position_world.x - pd.x).abs() < 1e-15);
        assert!(r.velocity_world.norm() < 1e-9);
    }

    #[test]
    fn anisotropic_steady_state_is_inverse_stiffness() {
        let cfg = TranslationalConfig {
            mass: [1.0f64, 2.0, 0.5],
            damping: [10.0, 8.0, 6.0],
            stiffness: [25.0, 5.0, 40.0],
        };
        let mut a = Translational::new(&cfg, 0.005).unwrap();
        let f = Vector3::new(-3.0, 2.0, 8.0);
        let z = Vector3::zeros();
        for _ in 0..10_000 {
            a.step(&f, &z, &z, &z, 0.005);
        }
        let e = a.deviation();
        for i in 0..3 {
            assert!(
                (e[i] - f[i] / cfg.stiffness[i]).abs() < 1e-9,
                "axis {i}: {}",
                e[i]
            );
        }
    }

    #[test]
    fn smaller_yaw_stiffness_deflects_more() {
        let mut stiff = Attitude::new(SecondOrderParams::new(1.0f64, 10.0, 50.0), 0.01).unwrap();
        let mut soft = Attitude::new(SecondOrderParams::new(1.0f64, 10.0, 25.0), 0.01).unwrap();
        for _ in 0..3000 {
            stiff.step(2.0, 0.1, 0.01);
            soft.step(2.0, 0.1, 0.01);
        }
        assert!((stiff.deviation() - 2.0 / 50.0).abs() < 1e-9);
        assert!((soft.deviation() - 2.0 / 25.0).abs() < 1e-9);
    }

    #[test]
    fn invalid_axis_is_named() {
        let mut cfg = TranslationalConfig::isotropic(1.0f64, 10.0, 25.0);
        cfg.stiffness[2] = -1.0;
        assert_eq!(
            Translational::new(&cfg, 0.01).err(),
            Some((2, SecondOrderError::Stiffness(-1.0)))
        );
    }
}
