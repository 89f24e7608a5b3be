//! The paper controller's design choices, dimensionless where the physics
//! allows, and the [`PaperConfig`] they give on a [`VehicleDescription`].
//!
//! | design choice | gives | formula |
//! | --- | --- | --- |
//! | natural frequency ω_n, damping ratio ζ (eq. 9, per axis) | `K_p`, `K_d` | `K_p = m ω_n²`, `K_d = 2 ζ m ω_n` |
//! | mass ratio μ_v, damping ratio ζ_v, stiffness K_v (eq. 10) | `M_v`, `B_v`, `K_v` | `M_v = μ_v m`, `B_v = 2 ζ_v √(K_v M_v)` |
//! | inertia ratio μ_ψ, damping ratio ζ_ψ, stiffness K_ψ (yaw, eq. 10) | `M_ψ`, `B_ψ`, `K_ψ` | `M_ψ = μ_ψ I_zz`, `B_ψ = 2 ζ_ψ √(K_ψ M_ψ)` |
//! | thrust fraction f_max of the vehicle's maximum, f_min of that | thrust range | `T_hi = f_max T_max`, `T_lo = f_min T_hi` |
//! | α per outer step, eq. 12's filter, approach speed, torque caps | themselves | |
//!
//! and from the vehicle alone: the mass, the tilt limit, the outer step
//! `1 / outer_loop_hz`, and the input envelope's specific-force and
//! angular-rate bounds (the accelerometer's and gyro's full scales).
//!
//! The stiffnesses stay absolute: they are the interaction the task asks
//! for (N/m against a surface, N·m/rad in yaw), not a property of the
//! airframe. The paper's variants that change a stiffness only (fig. 6's
//! soft `K_v = 5`, fig. 7's yaw `K = 25` or 50) are the config's own
//! modifiers, applied after the derivation ([`PaperConfig::with_yaw_admittance`]),
//! as the paper does: the damping stays, the damping ratio moves.
//!
//! **The paper's vehicle is a fixed point.** [`PaperDesign::stiff`] holds
//! the f64 values for which the derivation on [`Vehicle::Paper`] gives
//! today's presets bit for bit (`K_p = diag(25, 25, 35)`, `K_d = diag(16,
//! 16, 20)`, `M_v = 1`, `B_v = 10`, thrust in [0.1, 2.2] m g, ...): each is
//! the nearest f64 to its closed form (ω_n = √(K_p / m), ...) or, where that
//! does not round back, the next one that does. The paper itself gives no
//! gains; they remain this workspace's assumptions (see
//! [`PaperConfig::stiff`]).

use crate::envelope::FlightEnvelope;
use crate::kinematics::{ArmPose, GeometryConfig, Preset};
use crate::laws::admittance::TranslationalConfig;
use crate::laws::decomposition::ThrustLimits;
use crate::laws::manipulator::{ManipulatorConfig, COMPLIANT_TORQUE_CAP_NM, STIFF_TORQUE_CAP_NM};
use crate::laws::position_pd::PositionPdConfig;
use crate::laws::second_order::SecondOrderParams;
use crate::monitor::MonitorConfig;
use crate::paper::{PaperConfig, Switched, DEFAULT_APPROACH_SPEED_MPS};
use crate::safety::InputLimits;
use crate::scalar::{lit, Real};
use crate::vehicle::{Vehicle, VehicleDescription, GRAVITY_MPS2};
use core::fmt;

/// eq. 10's second-order admittance as design ratios: a virtual mass as a
/// ratio of the vehicle's (mass or yaw inertia), a damping ratio and an
/// absolute stiffness.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdmittanceDesign<T> {
    /// Virtual mass over the vehicle's (translational: m; yaw: I_zz).
    pub mass_ratio: T,
    /// Damping ratio ζ = B / (2 √(K M)).
    pub damping_ratio: T,
    /// Stiffness K (N/m, or N·m/rad in yaw).
    pub stiffness: T,
}

impl<T: Real> AdmittanceDesign<T> {
    /// `(M, B, K)` on a vehicle whose mass (or inertia) is `reference`.
    pub fn params(&self, reference: T) -> SecondOrderParams<T> {
        let mass = self.mass_ratio * reference;
        let damping = lit::<T>(2.0) * self.damping_ratio * (self.stiffness * mass).sqrt();
        SecondOrderParams::new(mass, damping, self.stiffness)
    }
}

/// The paper controller's design choices ([module docs](self)).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PaperDesign<T: Real> {
    /// eq. 9's natural frequency per world axis, rad/s.
    pub natural_frequency_radps: [T; 3],
    /// eq. 9's damping ratio per world axis.
    pub damping_ratio: [T; 3],
    /// The approach-speed limit of eq. 9, m/s.
    pub max_approach_speed_mps: T,
    /// The upper thrust limit as a fraction of the vehicle's maximum.
    pub max_thrust_fraction: T,
    /// The lower thrust limit as a fraction of the upper one.
    pub min_thrust_fraction_of_max: T,
    /// The force estimate's low-pass factor α per outer step.
    pub force_estimator_alpha: T,
    /// eq. 10 on position.
    pub translational_admittance: Switched<AdmittanceDesign<T>>,
    /// eq. 10 on yaw, driven by τ̃_e,z.
    pub yaw_admittance: Switched<AdmittanceDesign<T>>,
    /// eq. 12's yaw state shaping (a filter on ψ: no vehicle quantity).
    pub yaw_shaping: Switched<SecondOrderParams<T>>,
    /// The arm's servo torque caps, N·m.
    pub torque_cap_nm: [T; 3],
}

impl<T: Real> PaperDesign<T> {
    /// The design of [`PaperConfig::stiff`]: admittance off, compliant
    /// arm. On [`Vehicle::Paper`], ω_n = √(25 / 3.53) and √(35 / 3.53)
    /// rad/s, ζ ≈ 0.852 and 0.900, thrust up to 2.2 m g (0.952 of the
    /// rotors' 80.04 N) and down to 1/22 of that (0.1 m g), `M_v = 1 kg`
    /// (μ_v = 1/3.53) with ζ_v = 1 at `K_v = 25` N/m, the yaw's
    /// `M_ψ = 1 kg·m²` (μ_ψ = 1/0.085) with ζ_ψ = 1/√2 at 50 N·m/rad.
    pub fn stiff() -> Self {
        let l = lit::<T>;
        let (w_xy, w_z) = (l(2.661_231_477_061_747_3), l(3.148_811_547_918_666_7));
        let (z_xy, z_z) = (l(0.851_594_072_659_759_2), l(0.899_660_442_262_476_2));
        Self {
            natural_frequency_radps: [w_xy, w_xy, w_z],
            damping_ratio: [z_xy, z_xy, z_z],
            max_approach_speed_mps: l(DEFAULT_APPROACH_SPEED_MPS),
            max_thrust_fraction: l(0.951_811_997_526_283_3),
            min_thrust_fraction_of_max: l(0.045_454_545_454_545_456),
            force_estimator_alpha: l(0.1),
            translational_admittance: Switched {
                enabled: false,
                params: AdmittanceDesign {
                    mass_ratio: l(0.283_286_118_980_17),
                    damping_ratio: l(1.0),
                    stiffness: l(25.0),
                },
            },
            yaw_admittance: Switched {
                enabled: false,
                params: AdmittanceDesign {
                    mass_ratio: l(11.764_705_882_352_94),
                    damping_ratio: l(0.707_106_781_186_547_5),
                    stiffness: l(50.0),
                },
            },
            yaw_shaping: Switched {
                enabled: false,
                params: SecondOrderParams::new(l(1.0), l(4.0), l(1.5)),
            },
            torque_cap_nm: [l(COMPLIANT_TORQUE_CAP_NM); 3],
        }
    }

    /// The design of [`PaperConfig::compliant`]: the translational
    /// admittance on.
    pub fn compliant() -> Self {
        let mut d = Self::stiff();
        d.translational_admittance.enabled = true;
        d
    }

    /// The arm's caps: stiff 0.28 N·m or compliant 0.06 N·m.
    pub fn with_stiff_arm(mut self, stiff: bool) -> Self {
        let cap = if stiff {
            STIFF_TORQUE_CAP_NM
        } else {
            COMPLIANT_TORQUE_CAP_NM
        };
        self.torque_cap_nm = [lit(cap); 3];
        self
    }
}

impl<T: Real> Default for PaperDesign<T> {
    fn default() -> Self {
        Self::stiff()
    }
}

/// The largest step a derived config accepts, s: PX4's position loop's
/// clamp, fixed, so an outer loop slower than 25 Hz needs its config's
/// `max_dt_s` raised.
pub const MAX_DT_S: f64 = 0.04;

/// eq. 9's gains from a natural frequency and a damping ratio per world
/// axis: `K_p = m ω_n²`, `K_d = 2 ζ m ω_n`, the approach speed limited to
/// `v_max` (every controller with an eq. 9 PD derives it so).
pub fn position_pd_gains<T: Real>(
    mass_kg: T,
    natural_frequency_radps: [T; 3],
    damping_ratio: [T; 3],
    max_approach_speed_mps: T,
) -> PositionPdConfig<T> {
    let (m, w, z) = (mass_kg, natural_frequency_radps, damping_ratio);
    let kp = core::array::from_fn(|i| m * (w[i] * w[i]));
    let kd = core::array::from_fn(|i| lit::<T>(2.0) * z[i] * m * w[i]);
    PositionPdConfig::diagonal(kp, kd).with_approach_limit(max_approach_speed_mps)
}

/// One horizontal axis of a position loop as the second-order system it
/// makes with an ideal attitude loop: `ë = −ω_n² e − 2 ζ ω_n ė`.
///
/// **Whether the attitude loop can follow it.** The horizontal axes act
/// through the tilt, which follows its setpoint with a lag: take it as
/// first order at the tilt bandwidth ω_a
/// ([`VehicleDescription::tilt_bandwidth_radps`]), `θ̇ = ω_a (θ_d − θ)`.
/// The loop's characteristic polynomial is then
/// `s³ + ω_a s² + 2 ζ ω_n ω_a s + ω_n² ω_a`, stable (Routh–Hurwitz) if
/// and only if `ω_n < 2 ζ ω_a`, that is `K_p / K_d < ω_a`: the attitude
/// loop must be faster than the PD's zero. [`Self::check`] asks for a gain
/// margin of 2 on the attitude loop's speed, `ω_n <= ζ ω_a` (the loop stays
/// stable on an attitude loop half as fast). On the paper's vehicle,
/// eq. 9's `ω_n = 2.66` rad/s at `ζ = 0.85` is well inside
/// `0.85 · 6.5 = 5.5` rad/s. The paper says nothing of this: its gains are
/// not given, and PX4 flies its base.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LateralLoop<T> {
    /// ω_n, rad/s.
    pub natural_frequency_radps: T,
    /// ζ.
    pub damping_ratio: T,
}

impl<T: Real> LateralLoop<T> {
    /// eq. 9's PD on one axis, `K_p` N/m and `K_d` N·s/m on `mass_kg`:
    /// `ω_n = √(K_p / m)`, `ζ = K_d / (2 √(K_p m))`.
    pub fn of_pd(kp: T, kd: T, mass_kg: T) -> Self {
        let w = (kp / mass_kg).sqrt();
        Self {
            natural_frequency_radps: w,
            damping_ratio: kd / (lit::<T>(2.0) * mass_kg * w),
        }
    }

    /// A P position loop over a P velocity loop (PX4's cascade): position
    /// P `k_p` 1/s and velocity P `k_v` (m/s²)/(m/s) make
    /// `ë = −k_v k_p e − k_v ė`, so `ω_n = √(k_p k_v)`, `ζ = k_v / (2 ω_n)`.
    pub fn of_cascade(position_p: T, velocity_p: T) -> Self {
        let w = (position_p * velocity_p).sqrt();
        Self {
            natural_frequency_radps: w,
            damping_ratio: velocity_p / (lit::<T>(2.0) * w),
        }
    }

    /// The largest ω_n an attitude loop of tilt bandwidth `tilt_bandwidth_radps`
    /// follows with a gain margin of 2: `ζ ω_a` ([type docs](Self)).
    pub fn followable_radps(&self, tilt_bandwidth_radps: T) -> T {
        self.damping_ratio * tilt_bandwidth_radps
    }

    /// Whether the attitude loop of `vehicle` can follow this loop on
    /// `axis` (`'x'` or `'y'`): a warning with the numbers when not.
    pub fn check(
        &self,
        axis: char,
        vehicle: &VehicleDescription<T>,
    ) -> Result<(), AttitudeCannotFollow<T>> {
        let tilt_bandwidth_radps = vehicle.tilt_bandwidth_radps();
        let limit = self.followable_radps(tilt_bandwidth_radps);
        // NaN gains are refused by the controllers' own checks.
        if self.natural_frequency_radps > limit {
            return Err(AttitudeCannotFollow {
                axis,
                lateral: *self,
                tilt_bandwidth_radps,
                followable_radps: limit,
            });
        }
        Ok(())
    }
}

/// A horizontal position loop faster than the vehicle's attitude loop can
/// follow ([`LateralLoop::check`]): a warning, not a refusal (the loop may
/// still be stable, with little margin).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AttitudeCannotFollow<T> {
    /// The world axis, `'x'` or `'y'`.
    pub axis: char,
    /// The loop on that axis.
    pub lateral: LateralLoop<T>,
    /// The vehicle's tilt bandwidth ω_a, rad/s.
    pub tilt_bandwidth_radps: T,
    /// `ζ ω_a`, rad/s.
    pub followable_radps: T,
}

impl<T: Real + fmt::Display> fmt::Display for AttitudeCannotFollow<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let two: T = lit(2.0);
        write!(
            f,
            "the {} position loop's natural frequency {:.3} rad/s (damping ratio {:.3}) is above \
             the {:.3} rad/s the attitude loop can follow: ζ ω_a with tilt bandwidth ω_a = {:.3} rad/s \
             (vehicle tilt_bandwidth_radps), half the stability bound 2 ζ ω_a = {:.3} rad/s; \
             lower the natural frequency or raise the damping",
            self.axis,
            self.lateral.natural_frequency_radps,
            self.lateral.damping_ratio,
            self.followable_radps,
            self.tilt_bandwidth_radps,
            two * self.followable_radps,
        )
    }
}

/// The thrust range `[f_min f_max T_max, f_max T_max]` and the vehicle's
/// tilt limit.
pub fn thrust_limits<T: Real>(
    vehicle: &VehicleDescription<T>,
    max_thrust_fraction: T,
    min_thrust_fraction_of_max: T,
) -> ThrustLimits<T> {
    let max_thrust_n = max_thrust_fraction * vehicle.max_total_thrust_n();
    ThrustLimits {
        min_thrust_n: min_thrust_fraction_of_max * max_thrust_n,
        max_thrust_n,
        max_tilt_rad: vehicle.max_tilt_rad,
    }
}

/// [`InputLimits::px4_class`] with the vehicle's accelerometer and gyro
/// full scales.
pub fn input_limits<T: Real>(vehicle: &VehicleDescription<T>) -> InputLimits<T> {
    InputLimits {
        max_specific_force_mps2: vehicle.accel_full_scale_mps2,
        max_angular_rate_radps: vehicle.gyro_full_scale_radps,
        ..InputLimits::px4_class()
    }
}

/// The default arm geometry at the workspace centre with `torque_cap_nm`.
pub fn default_arm<T: Real>(torque_cap_nm: [T; 3]) -> ManipulatorConfig<T> {
    ManipulatorConfig {
        geometry: GeometryConfig::preset(Preset::Default),
        torque_cap_nm,
        default_pose: ArmPose::workspace_centre(),
    }
}

impl<T: Real> PaperConfig<T> {
    /// The config `design` gives on `vehicle` ([module docs](crate::design)
    /// for every formula). The arm is the default geometry preset at the
    /// workspace centre; the input envelope is [`InputLimits::px4_class`]
    /// with the vehicle's sensor ranges. Validate the result with
    /// [`crate::paper::PaperController::new`] (and the vehicle with
    /// [`VehicleDescription::validate`]).
    pub fn for_vehicle(vehicle: &VehicleDescription<T>, design: &PaperDesign<T>) -> Self {
        let m = vehicle.mass_kg;
        let translational = |a: &AdmittanceDesign<T>| {
            let p = a.params(m);
            TranslationalConfig::isotropic(p.mass, p.damping, p.stiffness)
        };
        Self {
            mass_kg: m,
            gravity_mps2: lit(GRAVITY_MPS2),
            nominal_dt_s: vehicle.outer_step_s(),
            max_dt_s: lit(MAX_DT_S),
            input_limits: input_limits(vehicle),
            monitor: MonitorConfig::default(),
            envelope: FlightEnvelope::default(),
            position_pd: position_pd_gains(
                m,
                design.natural_frequency_radps,
                design.damping_ratio,
                design.max_approach_speed_mps,
            ),
            thrust: thrust_limits(
                vehicle,
                design.max_thrust_fraction,
                design.min_thrust_fraction_of_max,
            ),
            force_estimator_alpha: design.force_estimator_alpha,
            translational_admittance: Switched {
                enabled: design.translational_admittance.enabled,
                params: translational(&design.translational_admittance.params),
            },
            yaw_admittance: Switched {
                enabled: design.yaw_admittance.enabled,
                params: design
                    .yaw_admittance
                    .params
                    .params(vehicle.inertia_kg_m2[2]),
            },
            yaw_shaping: design.yaw_shaping,
            manipulator: default_arm(design.torque_cap_nm),
        }
    }

    /// [`PaperConfig::for_vehicle`] on a preset vehicle.
    pub fn for_preset(vehicle: Vehicle, design: &PaperDesign<T>) -> Self {
        Self::for_vehicle(&vehicle.description(), design)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::paper::PaperController;
    use crate::vehicle::DEFAULT_TILT_BANDWIDTH_RADPS;

    /// Every field, bit for bit (f64 `==` would let 0.0 equal -0.0).
    fn assert_bit_identical(a: &PaperConfig<f64>, b: &PaperConfig<f64>, what: &str) {
        let (ta, tb) = (toml::to_string(a).unwrap(), toml::to_string(b).unwrap());
        assert_eq!(ta, tb, "{what}");
        assert_eq!(a, b, "{what}");
        let bits = |c: &PaperConfig<f64>| {
            let mut v = vec![
                c.mass_kg,
                c.gravity_mps2,
                c.nominal_dt_s,
                c.max_dt_s,
                c.thrust.min_thrust_n,
                c.thrust.max_thrust_n,
                c.thrust.max_tilt_rad,
                c.force_estimator_alpha,
                c.yaw_admittance.params.mass,
                c.yaw_admittance.params.damping,
                c.yaw_admittance.params.stiffness,
            ];
            v.extend(c.position_pd.kp.iter().flatten());
            v.extend(c.position_pd.kd.iter().flatten());
            v.extend(c.translational_admittance.params.mass);
            v.extend(c.translational_admittance.params.damping);
            v.extend(c.translational_admittance.params.stiffness);
            v.into_iter().map(f64::to_bits).collect::<Vec<_>>()
        };
        assert_eq!(bits(a), bits(b), "{what}");
    }

    #[test]
    fn the_paper_vehicle_gives_todays_presets_bit_for_bit() {
        let derive = |d: &PaperDesign<f64>| PaperConfig::for_preset(Vehicle::Paper, d);
        let stiff = derive(&PaperDesign::stiff());
        let compliant = derive(&PaperDesign::compliant());
        assert_bit_identical(&stiff, &PaperConfig::stiff(), "stiff");
        assert_bit_identical(&compliant, &PaperConfig::compliant(), "compliant");
        // The variants are the config's modifiers on the derived config.
        let mut soft = compliant;
        soft.translational_admittance.params.stiffness = [5.0; 3];
        assert_bit_identical(&soft, &PaperConfig::soft(), "soft");
        for k in [25.0, 50.0] {
            assert_bit_identical(
                &compliant.with_yaw_admittance(k),
                &PaperConfig::compliant().with_yaw_admittance(k),
                "yaw admittance",
            );
            assert_bit_identical(
                &stiff.with_yaw_admittance(k),
                &PaperConfig::stiff().with_yaw_admittance(k),
                "yaw admittance, stiff base",
            );
        }
        assert_bit_identical(
            &derive(&PaperDesign::compliant().with_stiff_arm(true)),
            &PaperConfig::compliant().with_stiff_arm(true),
            "stiff arm",
        );
        assert_bit_identical(
            &stiff.with_yaw_shaping(1.5),
            &PaperConfig::stiff().with_yaw_shaping(1.5),
            "yaw shaping",
        );
    }

    #[test]
    fn the_gains_scale_with_the_vehicle_as_the_formulas_say() {
        let d = PaperDesign::<f64>::compliant();
        let paper = PaperConfig::for_preset(Vehicle::Paper, &d);
        for v in Vehicle::ALL {
            let desc = VehicleDescription::<f64>::preset(v);
            let c = PaperConfig::for_vehicle(&desc, &d);
            let r = desc.mass_kg / 3.53;
            for i in 0..3 {
                let rel = |a: f64, b: f64| ((a - b) / b).abs();
                assert!(
                    rel(c.position_pd.kp[i][i], paper.position_pd.kp[i][i] * r) < 1e-14,
                    "{v}"
                );
                assert!(
                    rel(c.position_pd.kd[i][i], paper.position_pd.kd[i][i] * r) < 1e-14,
                    "{v}"
                );
                assert!(
                    rel(c.translational_admittance.params.mass[i], r) < 1e-14,
                    "{v}: M_v = μ m"
                );
                // ζ_v = 1 at K_v = 25: B_v = 2 √(25 M_v).
                let b = 2.0 * (25.0 * c.translational_admittance.params.mass[i]).sqrt();
                assert!(
                    rel(c.translational_admittance.params.damping[i], b) < 1e-14,
                    "{v}"
                );
            }
            // Thrust: a fixed share of what the rotors give, hover inside.
            let t_max = desc.max_total_thrust_n();
            assert!(c.thrust.max_thrust_n < t_max, "{v}");
            assert!(c.thrust.min_thrust_n < desc.weight_n(), "{v}");
            assert!(c.thrust.max_thrust_n > 1.4 * desc.weight_n(), "{v}");
            assert_eq!(c.nominal_dt_s, 0.01, "{v}");
            let m_yaw = c.yaw_admittance.params.mass;
            assert!(
                (m_yaw - desc.inertia_kg_m2[2] / 0.085).abs() < 1e-12 * m_yaw,
                "{v}"
            );
            // Every derived config builds a controller.
            PaperController::new(c).unwrap_or_else(|e| panic!("{v}: {e:?}"));
        }
        // The Crazyflie: 30 g, 0.575 N of rotors; the config's thrust range
        // stays inside it (the absolute preset asks 0.35-7.6 N).
        let cf = PaperConfig::for_preset(Vehicle::Crazyflie, &d);
        assert!(cf.thrust.max_thrust_n < 0.575 && cf.thrust.min_thrust_n > 0.0);
    }

    #[test]
    fn the_design_round_trips_and_refuses_unknown_keys() {
        let d = PaperDesign::<f64>::compliant();
        let text = toml::to_string(&d).unwrap();
        assert_eq!(toml::from_str::<PaperDesign<f64>>(&text).unwrap(), d);
        let bad = text.replace("mass_ratio", "mass_ration");
        let e = toml::from_str::<PaperDesign<f64>>(&bad).unwrap_err();
        assert!(e.to_string().contains("mass_ration"), "{e}");
    }

    /// eq. 9's x/y loop, and the cascade's, as second-order systems: the
    /// design's own ω_n and ζ back, and PX4's cascade at the paper's
    /// bandwidth.
    #[test]
    fn lateral_loops_read_back_the_design() {
        let d = PaperDesign::<f64>::stiff();
        let l = LateralLoop::of_pd(25.0, 16.0, 3.53);
        assert!((l.natural_frequency_radps - d.natural_frequency_radps[0]).abs() < 1e-15);
        assert!((l.damping_ratio - d.damping_ratio[0]).abs() < 1e-15);
        let c = LateralLoop::of_cascade(1.5, 4.5);
        assert!((c.natural_frequency_radps - 6.75f64.sqrt()).abs() < 1e-15);
        assert!((c.damping_ratio - 4.5 / (2.0 * 6.75f64.sqrt())).abs() < 1e-15);
        assert!((l.followable_radps(6.5) - 0.851_594_072_659_759_2 * 6.5).abs() < 1e-15);
    }

    /// The stability bound `ω_n < 2 ζ ω_a` is that of the third-order loop
    /// `ë = g θ`, `θ̇ = ω_a (θ_d − θ)`, `g θ_d = −ω_n² e − 2 ζ ω_n ė`,
    /// integrated (RK4) 5 % either side of it: decaying inside, growing
    /// outside; and [`LateralLoop::check`] warns from half of it on.
    #[test]
    fn the_warning_is_half_the_third_order_loops_stability_bound() {
        let peak_late = |w_n: f64, zeta: f64, w_a: f64| {
            // State (e, ė, a = g θ): ë = a, ȧ = ω_a (−ω_n² e − 2ζω_n ė − a).
            let f = |x: [f64; 3]| {
                [
                    x[1],
                    x[2],
                    w_a * (-w_n * w_n * x[0] - 2.0 * zeta * w_n * x[1] - x[2]),
                ]
            };
            let (h, mut x) = (1e-3, [1.0, 0.0, 0.0]);
            let mut late: f64 = 0.0;
            for k in 0..200_000 {
                let add =
                    |a: [f64; 3], b: [f64; 3], s: f64| core::array::from_fn(|i| a[i] + s * b[i]);
                let k1 = f(x);
                let k2 = f(add(x, k1, h / 2.0));
                let k3 = f(add(x, k2, h / 2.0));
                let k4 = f(add(x, k3, h));
                x = core::array::from_fn(|i| {
                    x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
                });
                if k >= 150_000 {
                    late = late.max(x[0].abs());
                }
            }
            late
        };
        let mut vehicle = VehicleDescription::<f64>::preset(Vehicle::Paper);
        for (zeta, w_a) in [(0.852, 6.5), (0.5, 2.0), (1.0, 10.0)] {
            let bound = 2.0 * zeta * w_a;
            assert!(
                peak_late(0.95 * bound, zeta, w_a) < 1.0,
                "ζ {zeta} ω_a {w_a}: inside"
            );
            assert!(
                peak_late(1.05 * bound, zeta, w_a) > 1.0,
                "ζ {zeta} ω_a {w_a}: outside"
            );
            vehicle.tilt_bandwidth_radps = Some(w_a);
            let at = |w_n: f64| LateralLoop {
                natural_frequency_radps: w_n,
                damping_ratio: zeta,
            };
            assert!(at(0.99 * bound / 2.0).check('x', &vehicle).is_ok());
            let e = at(1.01 * bound / 2.0).check('y', &vehicle).unwrap_err();
            assert_eq!(e.axis, 'y');
            assert!((e.followable_radps - bound / 2.0).abs() < 1e-12);
        }
        // Without a tilt bandwidth: PX4's default 6.5 /s.
        vehicle.tilt_bandwidth_radps = None;
        let e = LateralLoop::of_pd(100.0, 20.0, 3.53)
            .check('x', &vehicle)
            .unwrap_err();
        assert_eq!(e.tilt_bandwidth_radps, DEFAULT_TILT_BANDWIDTH_RADPS);
    }
}
