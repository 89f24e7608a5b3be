//! Compliance allocation (`apm allocate`), in closed form.
//!
//! Along the contact normal the tool tip sits behind three springs in
//! series: eq. 9's `K_p` (the base tracking its reference), eq. 10's `K_v`
//! (the reference yielding to the force estimate) and the arm holding with
//! its servos' position P seen through the Jacobian (`k_arm`,
//! [`super::ArmAlongNormal::tip_stiffness`]). A steady push `F` gives
//!
//! ```text
//! 1/K_tip = 1/K_p + 1/K_v + 1/k_arm          base excursion  x_b = F (1/K_p + 1/K_v)
//! ```
//!
//! so the wanted `K_tip` fixes `K_v = (1/K_tip − 1/K_p − 1/k_arm)⁻¹` and the
//! excursion `x_b = F (1/K_tip − 1/k_arm)`. A capped servo that
//! back-drives is a force limit, not a spring (its incremental stiffness
//! is zero, [`super::ArmAlongNormal::at_operating_point`]), so the caps are
//! sized to *hold* `F`: the smallest cap that holds `F` with the margin
//! [`CAP_MARGIN`] against the touch's overshoot, and no less than the
//! paper's compliant 0.06 N·m. The compliance then lies in the base, and
//! the caps bound the force the arm can pass on beyond it.
//!
//! Limits checked, each an [`Infeasible`] naming it: `K_v > 0` (the target
//! is softer than `K_p` and the arm in series), the excursion bound, the
//! servo's stall torque (the cap cannot exceed it), the thrust's tilt and
//! magnitude limits (holding `F` tilts the thrust by `atan(F / m g)`), and
//! the certificate of the result (its loop stable at the given surface).

use super::ComplianceError;
use super::{certify_config, paper_config_of, positive, ArmAlongNormal, Certificate};
use crate::registry::BuildOptions;
use apm_core::laws::manipulator::COMPLIANT_TORQUE_CAP_NM;
use apm_core::paper::PaperConfig;
use apm_plant::PlantConfig;
use std::fmt;

/// Margin of the cap over the static load of the push: the touch's peak
/// push overshoots the steady one by up to ≈ 35 % in the paper's
/// configurations ([`super::certify::touch_response`]: 3.28 N against
/// 2.46 N for paper-compliant at 1000 N/m).
pub const CAP_MARGIN: f64 = 1.5;

/// The limit that makes a target infeasible.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum Binding {
    /// The target is at least as stiff as `K_p` and the arm in series: no
    /// positive `K_v` gives it.
    PositionGain,
    /// The base would move further than the bound.
    BaseExcursion,
    /// Holding the push needs more than the servo's stall torque.
    ServoStall,
    /// Holding the push tilts the thrust past its limit.
    ThrustTilt,
    /// Holding the push needs more thrust than the limit.
    ThrustMagnitude,
    /// The allocated loop is not stable at the surface (its certificate).
    Stability,
}

impl Binding {
    /// The limit's name.
    pub fn as_str(self) -> &'static str {
        match self {
            Binding::PositionGain => "position gain K_p (eq. 9) in series with the holding arm",
            Binding::BaseExcursion => "base excursion bound",
            Binding::ServoStall => "servo stall torque",
            Binding::ThrustTilt => "thrust tilt limit",
            Binding::ThrustMagnitude => "thrust magnitude limit",
            Binding::Stability => "stability certificate",
        }
    }
}

/// An infeasible target: the binding limit, what the target needs of it
/// and what the limit allows (in the limit's unit).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Infeasible {
    /// The binding limit.
    pub binding: Binding,
    /// What the target needs.
    pub needed: f64,
    /// What the limit allows.
    pub limit: f64,
}

impl fmt::Display for Infeasible {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "infeasible: {} binds (the target needs {}, the limit is {})",
            self.binding.as_str(),
            self.needed,
            self.limit
        )
    }
}

impl std::error::Error for Infeasible {}

/// What `apm allocate` is asked for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Target {
    /// Tool-tip stiffness along the contact normal, N/m.
    pub tip_stiffness_n_per_m: f64,
    /// Largest base excursion under the push, m.
    pub max_base_excursion_m: f64,
    /// The push, N; `None`: the `wall` scenario's, `K_tip` ×
    /// [`crate::scenarios::wall::BEHIND_M`].
    pub force_n: Option<f64>,
    /// The surface the result is certified against, N/m.
    pub contact_stiffness_n_per_m: f64,
}

/// The allocation and its certificate.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Allocation {
    /// `"closed form"`.
    pub method: &'static str,
    /// The push designed for, N.
    pub force_n: f64,
    /// `K_v` of eq. 10, N/m (x, y, z alike).
    pub admittance_stiffness_n_per_m: f64,
    /// The servo torque caps, N·m (all three).
    pub torque_cap_nm: f64,
    /// The arm's holding tip stiffness, N/m.
    pub arm_stiffness_n_per_m: f64,
    /// The tip stiffness the allocation gives, N/m.
    pub tip_stiffness_n_per_m: f64,
    /// The base's excursion under the push, m.
    pub base_excursion_m: f64,
    /// The push at which the servos would back-drive, N.
    pub arm_yield_force_n: f64,
    /// The allocated controller's configuration (paper-compliant's with
    /// `K_v` and the caps set), for `--config`.
    #[serde(skip)]
    pub config: PaperConfig<f64>,
    /// Its certificate.
    pub certificate: Certificate,
}

/// Allocates `target` on paper-compliant's configuration (its `K_p`,
/// `M_v`, `B_v`, thrust limits) and the plant `plant`.
pub fn allocate(target: &Target, plant: &PlantConfig<f64>) -> Result<Allocation, ComplianceError> {
    let k_tip = positive("tip_stiffness", target.tip_stiffness_n_per_m)?;
    let x_max = positive("max_base_excursion", target.max_base_excursion_m)?;
    let k_c = positive("contact_stiffness", target.contact_stiffness_n_per_m)?;
    let force = match target.force_n {
        Some(f) => positive("force", f)?,
        None => k_tip * crate::scenarios::wall::BEHIND_M,
    };
    let infeasible = |binding, needed, limit| {
        Err(ComplianceError::Infeasible(Infeasible {
            binding,
            needed,
            limit,
        }))
    };
    let mut config = paper_config_of("paper-compliant", &BuildOptions::default())?;
    let geometry = config
        .manipulator
        .geometry
        .build()
        .map_err(|e| ComplianceError::Arm(format!("{e:?}")))?;
    let arm = ArmAlongNormal::new(&geometry, &config.manipulator.default_pose, plant)?;
    let k_arm = arm.tip_stiffness(arm.servo_stiffness_nm_per_rad);
    let kp = config.position_pd.kp[0][0];
    let stiffest = 1.0 / (1.0 / kp + 1.0 / k_arm);
    let inv_kv = 1.0 / k_tip - 1.0 / kp - 1.0 / k_arm;
    if !(inv_kv > 0.0) {
        return infeasible(Binding::PositionGain, k_tip, stiffest);
    }
    let k_v = 1.0 / inv_kv;
    let excursion = force * (1.0 / kp + inv_kv);
    if excursion > x_max {
        return infeasible(Binding::BaseExcursion, excursion, x_max);
    }
    let hold = force * arm.torque_per_force_m * CAP_MARGIN - arm.coulomb_nm;
    let cap = hold.max(COMPLIANT_TORQUE_CAP_NM);
    let stall = plant.servo.stall_torque;
    if cap > stall {
        return infeasible(Binding::ServoStall, cap, stall);
    }
    let weight = config.mass_kg * config.gravity_mps2;
    let tilt = (force / weight).atan();
    if tilt > config.thrust.max_tilt_rad {
        return infeasible(Binding::ThrustTilt, tilt, config.thrust.max_tilt_rad);
    }
    let thrust = weight.hypot(force);
    if thrust > config.thrust.max_thrust_n {
        return infeasible(Binding::ThrustMagnitude, thrust, config.thrust.max_thrust_n);
    }
    config.translational_admittance.enabled = true;
    config.translational_admittance.params.stiffness = [k_v; 3];
    config.manipulator.torque_cap_nm = [cap; 3];
    let certificate = certify_config("allocated", &config, plant, k_c)?;
    if !certificate.stable {
        return infeasible(Binding::Stability, certificate.spectral_radius, 1.0);
    }
    Ok(Allocation {
        method: "closed form",
        force_n: force,
        admittance_stiffness_n_per_m: k_v,
        torque_cap_nm: cap,
        arm_stiffness_n_per_m: k_arm,
        tip_stiffness_n_per_m: 1.0 / (1.0 / kp + inv_kv + 1.0 / k_arm),
        base_excursion_m: excursion,
        arm_yield_force_n: arm.yield_force_n(cap),
        config,
        certificate,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn target(k: f64, x: f64) -> Target {
        Target {
            tip_stiffness_n_per_m: k,
            max_base_excursion_m: x,
            force_n: None,
            contact_stiffness_n_per_m: 1000.0,
        }
    }

    #[test]
    fn series_springs_give_the_target() {
        let a = allocate(&target(12.0, 0.3), &PlantConfig::paper(1)).unwrap();
        assert!((a.tip_stiffness_n_per_m - 12.0).abs() < 1e-9);
        // 1/K_v = 1/12 − 1/25 − 1/k_arm.
        let expect = 1.0 / (1.0 / 12.0 - 1.0 / 25.0 - 1.0 / a.arm_stiffness_n_per_m);
        assert!((a.admittance_stiffness_n_per_m - expect).abs() < 1e-9);
        // The wall's push, 12 N/m × 0.2 m, is held with margin.
        assert!((a.force_n - 2.4).abs() < 1e-12);
        assert!(a.arm_yield_force_n >= a.force_n * CAP_MARGIN - 1e-9);
        assert!(a.certificate.stable);
    }

    #[test]
    fn too_stiff_names_the_position_gain() {
        let e = allocate(&target(30.0, 1.0), &PlantConfig::paper(1)).unwrap_err();
        match e {
            ComplianceError::Infeasible(i) => {
                assert_eq!(i.binding, Binding::PositionGain);
                assert!((i.needed - 30.0).abs() < 1e-12 && i.limit < 25.0 && i.limit > 24.8);
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn tight_excursion_names_the_bound() {
        let e = allocate(&target(10.0, 0.05), &PlantConfig::paper(1)).unwrap_err();
        match e {
            ComplianceError::Infeasible(i) => {
                assert_eq!(i.binding, Binding::BaseExcursion);
                // 2 N over 10 N/m less the arm's share.
                assert!((i.needed - 0.2).abs() < 2e-3, "{}", i.needed);
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_push_past_the_stall_torque_names_it() {
        let mut t = target(10.0, 100.0);
        t.force_n = Some(400.0);
        let e = allocate(&t, &PlantConfig::paper(1)).unwrap_err();
        assert!(
            matches!(
                e,
                ComplianceError::Infeasible(Infeasible {
                    binding: Binding::ServoStall,
                    ..
                })
            ),
            "{e:?}"
        );
    }

    #[test]
    fn bad_input_is_named() {
        let e = allocate(&target(f64::NAN, 0.3), &PlantConfig::paper(1)).unwrap_err();
        assert!(matches!(
            e,
            ComplianceError::NotPositive {
                field: "tip_stiffness",
                ..
            }
        ));
    }
}
