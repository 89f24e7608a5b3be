//! Compliance design: a stability certificate for the shared
//! compliance against a surface, and the allocation of a wanted tool-tip
//! stiffness between the base's admittance and the arm's torque caps.
//!
//! - [`model`]: the closed loop about hover in contact, linearised and
//!   sampled at the controller's rate (every matrix entry derived there);
//! - [`certify`]: its eigenvalues by faer, and the stable range of contact
//!   stiffness by bisection (`apm certify`);
//! - [`allocate`]: `K_v` and the servo caps for a tip stiffness and a bound
//!   on the base's excursion, in closed form (`apm allocate`).
//!
//! The model is built from the same configurations the simulator runs: the
//! controller's [`PaperConfig`] (the paper's laws; the QP variants' nominal
//! law is the same) and the plant's [`PlantConfig::paper`].

pub mod allocate;
pub mod certify;
pub mod model;
pub mod region;
pub mod verify;

use crate::registry::{self, BuildOptions};
use crate::scenarios::wall;
use apm_core::kinematics::{ArmPose, Geometry};
use apm_core::paper::PaperConfig;
use apm_plant::PlantConfig;
use model::{ArmSpring, InnerAxis, LoopModel, YawLaw};
use nalgebra::{Matrix3, Vector3};

/// Why a certificate or an allocation could not be made.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ComplianceError {
    /// No such controller in the registry.
    #[error("unknown controller '{0}'")]
    UnknownController(String),
    /// The controller does not run the paper's laws (a baseline).
    #[error("controller '{0}' does not run the paper's admittance laws; the certificate models eqs. 9-12")]
    NotPaperLaw(&'static str),
    /// The controller or its configuration could not be built.
    #[error("{0}")]
    Build(String),
    /// A figure given is not finite and positive.
    #[error("{field} = {value} must be finite and positive")]
    NotPositive {
        /// The figure.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// The arm's Jacobian does not exist at the pose.
    #[error("arm: {0}")]
    Arm(String),
    /// The model holds a non-finite entry (a figure far out of range).
    #[error("the linear model has a non-finite entry ({value})")]
    NonFiniteModel {
        /// The entry.
        value: f64,
    },
    /// faer's eigen-decomposition failed.
    #[error("eigenvalues: {0}")]
    Eigen(String),
    /// The allocation cannot meet the target (see [`allocate::Binding`]).
    #[error("{0}")]
    Infeasible(allocate::Infeasible),
}

/// A positive finite figure, or the error naming it.
pub(crate) fn positive(field: &'static str, value: f64) -> Result<f64, ComplianceError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(ComplianceError::NotPositive { field, value })
    }
}

/// The paper-law configuration a registry controller runs (the QP
/// variants' embedded one).
pub fn paper_config_of(
    name: &str,
    options: &BuildOptions,
) -> Result<PaperConfig<f64>, ComplianceError> {
    let entry =
        registry::find(name).ok_or_else(|| ComplianceError::UnknownController(name.into()))?;
    if entry.family == "baseline" {
        return Err(ComplianceError::NotPaperLaw(entry.name));
    }
    let built = entry
        .build(options)
        .map_err(|e| ComplianceError::Build(e.to_string()))?;
    if entry.family == "qp" {
        let qp: apm_qp_admittance::QpConfig = toml::from_str(&built.config_toml)
            .map_err(|e| ComplianceError::Build(e.to_string()))?;
        Ok(qp.paper)
    } else {
        toml::from_str(&built.config_toml).map_err(|e| ComplianceError::Build(e.to_string()))
    }
}

/// The arm along the contact normal (body x) at a pose: the map from servo
/// angles to the tip, and the servo figures it is seen through.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmAlongNormal {
    /// Tip compliance along body x per unit servo compliance:
    /// `c₁ = e_xᵀ T Tᵀ e_x`, m²/rad², with `T = R_BM J_tip J⁻¹` the map
    /// from servo rates to tip velocity in the body frame (J of
    /// KINEMATICS.md, `J_tip` of [`Geometry::tip_jacobian`]). Identical
    /// servos of stiffness `k_s` give the tip stiffness `k_s / c₁`.
    pub compliance_gain_m2: f64,
    /// The largest servo load per newton of tip force along body x,
    /// `max_i |(Tᵀ e_x)_i|`, N·m/N: the servos hold a push `F` while
    /// `F · this ≤ cap + τ_c`.
    pub torque_per_force_m: f64,
    /// Servo position P, N·m/rad (the plant's [`apm_plant::servo`]).
    pub servo_stiffness_nm_per_rad: f64,
    /// Servo damping while it holds: back-EMF `τ_stall / ω_nl` plus viscous
    /// friction, N·m·s/rad.
    pub servo_damping_holding: f64,
    /// Servo damping while it back-drives at its cap: viscous friction
    /// only (the current limit fixes the motor torque), N·m·s/rad.
    pub servo_damping_yielding: f64,
    /// The gear's Coulomb friction, N·m.
    pub coulomb_nm: f64,
    /// Tool tip relative to the CoM, body frame, m (`d` of eq. 8).
    pub lever_body_m: Vector3<f64>,
}

impl ArmAlongNormal {
    /// At `pose` of `geometry`, seen through the plant's servos.
    pub fn new(
        geometry: &Geometry<f64>,
        pose: &ArmPose<f64>,
        plant: &PlantConfig<f64>,
    ) -> Result<Self, ComplianceError> {
        let jac = geometry
            .jacobian(pose)
            .map_err(|e| ComplianceError::Arm(format!("{e:?}")))?;
        let j_inv: Matrix3<f64> = jac
            .j
            .try_inverse()
            .ok_or_else(|| ComplianceError::Arm("the servo Jacobian is singular".into()))?;
        let t = geometry.mount_rotation_body() * geometry.tip_jacobian(pose) * j_inv;
        let row = t.transpose() * Vector3::x();
        let s = &plant.servo;
        let tip_m = geometry.tip_position_manipulator(pose);
        Ok(Self {
            compliance_gain_m2: row.norm_squared(),
            torque_per_force_m: row.amax(),
            servo_stiffness_nm_per_rad: s.kp,
            servo_damping_holding: s.stall_torque / s.no_load_speed + s.viscous_friction,
            servo_damping_yielding: s.viscous_friction,
            coulomb_nm: s.coulomb_friction,
            lever_body_m: geometry.mount_position_body() + geometry.mount_rotation_body() * tip_m,
        })
    }

    /// The tip force along the normal at which a servo capped at `cap_nm`
    /// starts to back-drive, N.
    pub fn yield_force_n(&self, cap_nm: f64) -> f64 {
        (cap_nm + self.coulomb_nm) / self.torque_per_force_m
    }

    /// The tip stiffness of servos holding with stiffness `k_s`, N/m.
    pub fn tip_stiffness(&self, servo_stiffness: f64) -> f64 {
        servo_stiffness / self.compliance_gain_m2
    }

    /// The arm as a spring at its operating point under a steady push of
    /// `force_n` along the normal with caps `cap_nm`: below the yield
    /// force the servos hold as their position P (stiffness
    /// [`Self::tip_stiffness`], the back-EMF as damping); at or above it
    /// they back-drive at the capped torque, so the arm's incremental
    /// stiffness is zero and only viscous friction damps it.
    pub fn at_operating_point(&self, force_n: f64, cap_nm: f64) -> ArmSpring {
        if force_n.abs() < self.yield_force_n(cap_nm) {
            ArmSpring {
                stiffness_n_per_m: Some(self.tip_stiffness(self.servo_stiffness_nm_per_rad)),
                damping_ns_per_m: self.servo_damping_holding / self.compliance_gain_m2,
            }
        } else {
            ArmSpring {
                stiffness_n_per_m: Some(0.0),
                damping_ns_per_m: self.servo_damping_yielding / self.compliance_gain_m2,
            }
        }
    }
}

/// The paper's inner loop, rotors, sensors and contact, with `config`'s
/// laws, the arm as `arm`, against a surface of the plant's default law
/// scaled to `contact_stiffness` ([`certify::with_contact_stiffness`]).
pub fn loop_model(
    config: &PaperConfig<f64>,
    plant: &PlantConfig<f64>,
    lever_body_m: Vector3<f64>,
    arm: ArmSpring,
    contact_stiffness: f64,
) -> Result<LoopModel, ComplianceError> {
    let k_c = positive("contact_stiffness", contact_stiffness)?;
    let g = &plant.attitude;
    let inertia = plant.body.inertia();
    let axis = |i: usize| InnerAxis {
        attitude_p: g.attitude_p[i],
        rate_p: g.rate_p[i],
        rate_i: g.rate_i[i],
        rate_d: g.rate_d[i],
        inertia: inertia[(i, i)],
    };
    let ta = &config.translational_admittance;
    let yaw = if config.yaw_admittance.enabled {
        YawLaw::Admittance(config.yaw_admittance.params)
    } else if config.yaw_shaping.enabled {
        YawLaw::Shaping(config.yaw_shaping.params)
    } else {
        YawLaw::Off
    };
    let dt = config.nominal_dt_s;
    let latency_steps = (plant.mocap.latency_s / dt).round().max(0.0) as usize;
    // The plant's default surface (Plane::new), scaled to k_c.
    let plane = apm_plant::contact::Plane::new(Vector3::zeros(), -Vector3::x())
        .ok_or_else(|| ComplianceError::Build("default contact plane".into()))?;
    let base = LoopModel {
        dt_s: dt,
        controller_mass_kg: config.mass_kg,
        plant_mass_kg: plant.body.mass(),
        gravity_mps2: plant.body.gravity(),
        kp_n_per_m: [config.position_pd.kp[0][0], config.position_pd.kp[1][1]],
        kd_ns_per_m: [config.position_pd.kd[0][0], config.position_pd.kd[1][1]],
        alpha: config.force_estimator_alpha,
        translational: ta.enabled.then(|| [ta.params.axis(0), ta.params.axis(1)]),
        yaw,
        inner: [axis(0), axis(1), axis(2)],
        rotor_time_constant_s: plant.rotors.rotor_time_constant_s,
        derivative_cutoff_hz: g.derivative_cutoff_hz,
        latency_steps,
        lever_body_m: lever_body_m.into(),
        arm,
        contact_stiffness_n_per_m: plane.stiffness,
        contact_damping_ns_per_m: plane.damping,
        tangential_stiffness_n_per_m: plane.tangential_stiffness,
        tangential_damping_ns_per_m: plane.tangential_damping,
    };
    Ok(certify::with_contact_stiffness(&base, k_c))
}

/// The steady push on the wall of the `wall` scenario: `x_d` lies
/// [`wall::BEHIND_M`] behind the touching point, and the springs in series
/// between the setpoint and the wall are eq. 9's `K_p`, eq. 10's `K_v` (if
/// on), the arm and the surface, N.
pub fn wall_push_n(config: &PaperConfig<f64>, arm_stiffness: Option<f64>, k_c: f64) -> f64 {
    let mut compliance = 1.0 / config.position_pd.kp[0][0] + 1.0 / k_c;
    let ta = &config.translational_admittance;
    if ta.enabled {
        compliance += 1.0 / ta.params.stiffness[0];
    }
    if let Some(k) = arm_stiffness.filter(|k| *k > 0.0) {
        compliance += 1.0 / k;
    }
    wall::BEHIND_M / compliance
}

/// The certificate of `apm certify`.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Certificate {
    /// Controller name.
    pub controller: String,
    /// Contact stiffness certified, N/m.
    pub contact_stiffness_n_per_m: f64,
    /// Every eigenvalue inside the unit circle.
    pub stable: bool,
    /// The largest eigenvalue modulus.
    pub spectral_radius: f64,
    /// The smallest damping ratio of any mode.
    pub min_damping_ratio: f64,
    /// The mode of largest modulus.
    pub dominant_mode: Option<certify::Mode>,
    /// The steady push the arm is linearised at (the wall scenario's), N.
    pub operating_force_n: f64,
    /// The servo caps, N·m.
    pub torque_cap_nm: f64,
    /// Whether the servos hold the push (`false`: they back-drive).
    pub arm_holds: bool,
    /// The arm's tip stiffness along the normal at that point, N/m.
    pub arm_stiffness_n_per_m: f64,
    /// The intervals of k_c in [10, 1e6] N/m where the loop is stable.
    pub stable_contact_stiffness_n_per_m: Vec<[f64; 2]>,
    /// The `wall` scenario's touch through the linear loop
    /// ([`certify::touch_response`]): whether the contact stays closed.
    pub touch: certify::Touch,
}

/// The `wall` scenario's touch (its slow approach, the travel from the
/// hold point behind the wall, the contact window) through the linear loop
/// of `config` against `k_c`. The touch starts unloaded: the servos hold
/// until the push reaches their yield force, so it runs on the holding arm
/// (`cap` the servos' torque cap, N·m).
pub(crate) fn wall_touch(
    config: &PaperConfig<f64>,
    plant: &PlantConfig<f64>,
    arm: &ArmAlongNormal,
    cap: f64,
    k_c: f64,
) -> Result<certify::Touch, ComplianceError> {
    let holding_model = loop_model(
        config,
        plant,
        arm.lever_body_m,
        arm.at_operating_point(0.0, cap),
        k_c,
    )?;
    Ok(certify::touch_response(
        &holding_model,
        wall::SLOW_SPEED_MPS,
        wall::BEHIND_M + wall::PRE_CONTACT_M,
        wall::CONTACT.1 - wall::APPROACH.1,
    ))
}

/// The certificate of `config` against a surface of `k_c`, in the wall
/// scenario's set-up (hover, arm at the workspace centre, the push of
/// [`wall_push_n`]), with the plant `plant`.
pub fn certify_config(
    controller: &str,
    config: &PaperConfig<f64>,
    plant: &PlantConfig<f64>,
    k_c: f64,
) -> Result<Certificate, ComplianceError> {
    let k_c = positive("contact_stiffness", k_c)?;
    let geometry = config
        .manipulator
        .geometry
        .build()
        .map_err(|e| ComplianceError::Arm(format!("{e:?}")))?;
    let arm = ArmAlongNormal::new(&geometry, &config.manipulator.default_pose, plant)?;
    let cap = config.manipulator.torque_cap_nm[0];
    let holding = arm.tip_stiffness(arm.servo_stiffness_nm_per_rad);
    let push = wall_push_n(config, Some(holding), k_c);
    let spring = arm.at_operating_point(push, cap);
    let model = loop_model(config, plant, arm.lever_body_m, spring, k_c)?;
    let spectrum = certify::spectrum(&model)?;
    let range = certify::stable_range(&model)?;
    let touch = wall_touch(config, plant, &arm, cap, k_c)?;
    Ok(Certificate {
        controller: controller.to_string(),
        contact_stiffness_n_per_m: k_c,
        stable: spectrum.stable(),
        spectral_radius: spectrum.spectral_radius(),
        min_damping_ratio: spectrum.min_damping_ratio(),
        dominant_mode: spectrum.dominant().cloned(),
        operating_force_n: push,
        torque_cap_nm: cap,
        arm_holds: spring.stiffness_n_per_m.is_some_and(|k| k > 0.0),
        arm_stiffness_n_per_m: spring.stiffness_n_per_m.unwrap_or(f64::INFINITY),
        stable_contact_stiffness_n_per_m: range,
        touch,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn radius(config: &PaperConfig<f64>, k_c: f64) -> f64 {
        let plant = PlantConfig::paper(1);
        let cert = certify_config("test", config, &plant, k_c).unwrap();
        cert.spectral_radius
    }

    /// Yaw shaping (eq. 12) needs K_ψ > 1 (laws::shaping's module doc: the
    /// shaped loop behaves as M ë + B ė + (K − 1) e = 0); the model finds
    /// the same boundary from the full loop.
    #[test]
    fn shaping_below_one_is_unstable() {
        let mut c = PaperConfig::<f64>::stiff().with_yaw_shaping(1.5);
        assert!(radius(&c, 1000.0) < 1.0);
        c.yaw_shaping.params.stiffness = 0.8;
        assert!(radius(&c, 1000.0) > 1.0);
    }

    /// A light, barely damped admittance is the classical unstable case:
    /// with M_v 0.2, B_v 2 and α 0.5 the loop is stable on a soft surface and
    /// not on the 1000 N/m wall, one boundary in between.
    #[test]
    fn light_admittance_has_one_boundary() {
        let mut c = PaperConfig::<f64>::compliant().with_stiff_arm(true);
        c.translational_admittance.params.mass = [0.2; 3];
        c.translational_admittance.params.damping = [2.0; 3];
        c.force_estimator_alpha = 0.5;
        let plant = PlantConfig::paper(1);
        let cert = certify_config("test", &c, &plant, 1000.0).unwrap();
        assert!(!cert.stable, "{cert:?}");
        let r = &cert.stable_contact_stiffness_n_per_m;
        assert_eq!(r.len(), 1, "{r:?}");
        assert_eq!(r[0][0], certify::K_C_MIN_N_PER_M);
        assert!(r[0][1] > 100.0 && r[0][1] < 500.0, "{r:?}");
        assert!(radius(&c, r[0][1] * 0.9) < 1.0 && radius(&c, r[0][1] * 1.1) > 1.0);
    }

    #[test]
    fn the_arm_yields_above_its_cap() {
        let plant = PlantConfig::paper(1);
        let c = PaperConfig::<f64>::compliant();
        let g = c.manipulator.geometry.build().unwrap();
        let arm = ArmAlongNormal::new(&g, &c.manipulator.default_pose, &plant).unwrap();
        let y = arm.yield_force_n(0.06);
        assert!(
            arm.at_operating_point(0.9 * y, 0.06)
                .stiffness_n_per_m
                .unwrap()
                > 1000.0
        );
        assert_eq!(
            arm.at_operating_point(1.1 * y, 0.06).stiffness_n_per_m,
            Some(0.0)
        );
        // The caps in the ratio of their torques.
        assert!((arm.yield_force_n(0.28) / y - 0.30 / 0.08).abs() < 1e-9);
    }
}
