//! Every baseline's config *derived* from a physical vehicle description
//! ([`VehicleDescription`]) and design choices that do not depend on the
//! airframe, as core derives the paper's own law (`apm_core::design`):
//! `XConfig::for_vehicle(&vehicle, &XDesign::paper())`.
//!
//! # What every baseline takes from the vehicle
//!
//! The same as `PaperConfig::for_vehicle` (a test holds the two equal on
//! every preset vehicle, so each baseline still flies the paper
//! controller's vehicle):
//!
//! | field | from |
//! | --- | --- |
//! | `mass_kg` | the vehicle's `mass_kg` (the hover thrust is `m g`) |
//! | `gravity_mps2` | [`GRAVITY_MPS2`] (9.81) |
//! | `nominal_dt_s` | `1 / outer_loop_hz` |
//! | `max_dt_s` | [`MAX_DT_S`] = 0.04 s (PX4's position-loop clamp; fixed, as in core) |
//! | `input_limits` | [`InputLimits::px4_class`](apm_core::safety::InputLimits::px4_class) with the accelerometer's and gyro's full scales |
//! | `monitor`, `envelope` | their defaults (kinematic thresholds: m/s, m/s², steps, Hz) |
//! | `thrust.max_tilt_rad` | the vehicle's `max_tilt_rad` |
//! | `manipulator` | the default arm geometry at the workspace centre, the design's torque caps |
//!
//! # [`Px4CascadeDesign`] → [`Px4CascadeConfig`]
//!
//! PX4's gains are accelerations already (`MPC_*_VEL_P_ACC` is (m/s²) per
//! (m/s), PX4 scales by the hover thrust), so they are per unit mass and
//! stay as they are on every vehicle; only the thrust needs the vehicle.
//! PX4 gives its thrust limits as fractions of full thrust (normalised
//! thrust 1 is every rotor at full), here `T_max = rotor_count ·
//! max_thrust_per_rotor_n` ([`VehicleDescription::max_total_thrust_n`]):
//!
//! | config field | design | formula |
//! | --- | --- | --- |
//! | `position_p`, `velocity_p`, `velocity_i`, `velocity_d` | themselves (1/s, 1/s, 1/s², 1) | |
//! | `max_velocity_*` | themselves (m/s) | |
//! | `thrust.max_thrust_n` | `max_thrust_fraction` (`MPC_THR_MAX`) | `λ_max = f_max T_max` |
//! | `thrust.min_thrust_n` | `min_thrust_fraction` (`MPC_THR_MIN`) | `λ_min = (f_min / f_max) λ_max` (= `f_min T_max`) |
//! | `horizontal_margin_n` | `horizontal_margin_fraction` (`MPC_THR_XY_MARG`) | `f_xy T_max` |
//! | `manipulator.torque_cap_nm` | `torque_cap_nm` | |
//!
//! # [`LeeSe3Design`] → [`LeeSe3Config`]
//!
//! [`LeeSe3Config`] stores Lee et al.'s gains as they enter the law, in
//! absolute units (`k_x` N/m, `k_v` N·s/m, `k_R` N·m/rad, `k_Ω` N·m·s/rad),
//! *not* divided by the mass or the inertia; the design gives each loop's
//! natural frequency and damping ratio, and the vehicle's mass and
//! principal inertia turn them into gains:
//!
//! | config field | design | formula |
//! | --- | --- | --- |
//! | `position_pd.kp`, `.kd` (`k_x`, `k_v`) | `position`: ω_n, ζ per world axis (rad/s, 1) | `k_x = m ω_n²`, `k_v = 2 ζ m ω_n` |
//! | `position_pd.max_approach_speed_mps` | `position.max_approach_speed_mps` | |
//! | `attitude_gain` (`k_R`) | `attitude_natural_frequency_radps` ω_R per body axis | `k_R = J ω_R²` |
//! | `rate_gain` (`k_Ω`) | `attitude_damping_ratio` ζ_R per body axis | `k_Ω = 2 ζ_R J ω_R` |
//! | `inertia_kg_m2` (`J`) | the vehicle's `inertia_kg_m2` | |
//! | `thrust` | `thrust`: `f_max` of `T_max`, `f_min` of that | `λ_max = f_max T_max`, `λ_min = f_min λ_max` |
//! | `manipulator.torque_cap_nm` | `torque_cap_nm` | |
//!
//! Per axis, `J θ̈ = −k_R θ − k_Ω θ̇` is then `θ̈ + 2 ζ_R ω_R θ̇ + ω_R² θ =
//! 0`, the same attitude response on every airframe.
//!
//! # [`ForcePiDesign`] → [`ForcePiConfig`]
//!
//! The PD part is eq. 9 as the paper's law derives it. The force loop's
//! gains need no vehicle already: `k_p` is N/N, and `k_i` (1/s) enters the
//! sampled loop `ForcePi::new` checks, `[[1 − α(1 + k_p), α], [−k_i dt,
//! 1]]`, with the step and α only. Its forces
//! (the set force, the contact thresholds and the integral bound) are
//! fractions of the vehicle's weight `W = m g`: an absolute 3 N is more than
//! a Crazyflie lifts (0.575 N), while a fixed share of the weight is what
//! the thrust range leaves room for on any airframe, and the estimator's
//! noise floor (`m` times the accelerometer's) scales the same way.
//!
//! | config field | design | formula |
//! | --- | --- | --- |
//! | `position_pd` | `position`: ω_n, ζ, approach speed | `K_p = m ω_n²`, `K_d = 2 ζ m ω_n` |
//! | `thrust` | `thrust` | as Lee's |
//! | `set_force_n` | `set_force_fraction_of_weight` | `F_d = φ_F W s` |
//! | `contact_on_n`, `contact_off_n` | `contact_on_fraction_of_weight`, `contact_off_fraction_of_weight` | `φ W s` |
//! | `force_integral_limit_n` | `force_integral_limit_fraction_of_weight` | `I_max = φ_I W s` |
//! | `force_kp`, `force_ki`, `force_estimator_alpha` | themselves (1, 1/s, per step) | |
//! | `contact_normal_world`, `contact_max_speed_mps` | themselves | |
//! | `manipulator.torque_cap_nm` | `torque_cap_nm` | |
//!
//! ## The force floor `s`
//!
//! A share of the weight is not enough where the force estimate is
//! noisier, or the air drags harder, than the weight suggests. On PX4's
//! SIH (1 kg) the paper's shares gave contact at 0.28 N, while SIH's
//! accelerometer noise put 0.14-0.18 N (1σ) on the estimate and its drag
//! (`SIH_KDV` = 1 N per m/s) read 0.5 N at the 0.5 m/s contact speed
//! gate: force-pi took both for contact in free flight. Pressing its
//! 0.85 N set force into air, it drifted at about 0.4 m/s, under the gate
//! and with the drag holding `f_c` above the leave threshold: 5.5 m off
//! its goal in one CI flight, 0.45 m of step overshoot in another. So the
//! enter threshold must stay above what free flight reads below the gate:
//!
//! ```text
//! F_floor = c_d v_max + k σ_a m √(α / (2 − α))
//! s       = max(1, F_floor / (φ_on W))
//! ```
//!
//! `c_d` is the vehicle's [`drag_n_s_per_m`](VehicleDescription::drag_n_s_per_m),
//! `v_max` the speed gate `contact_max_speed_mps`, `σ_a` the vehicle's
//! [`accel_noise_mps2`](VehicleDescription::accel_noise_mps2) (1σ of one
//! step's reading), `m σ_a √(α/(2−α))` the 1σ of the estimate after the
//! estimator's low-pass `y ← y + α (x − y)` (white input), and `k` the
//! design's [`contact_noise_sigmas`](ForcePiDesign::contact_noise_sigmas)
//! (4). All four forces scale by the same `s`, so their ratios (and the
//! hysteresis `off < on < F_d`) stay the paper's. Since `F_d = 3 F_on >
//! c_d v_max`, a contact taken in error also ends: pressing `F_d` into air
//! settles where the drag balances it, at `F_d / c_d`, past the gate. A
//! vehicle that gives neither figure gets `s = 1`, as before (the paper
//! gives none; its plant's drag and noise are lab-realism assumptions, not
//! the vehicle's). On `px4-sih` (`σ_a` 0.6 m/s², `c_d` 1 N·s/m): `F_floor
//! = 1.05 N`, `s = 3.71`, contact at 1.05 / 0.53 N, `F_d = 3.15 N`.
//!
//! # The paper's vehicle is a fixed point
//!
//! Each design's `paper()` (its `Default`) holds the f64 values for which the
//! derivation on [`Vehicle::Paper`] gives today's `XConfig::default()` (and
//! its `with_stiff_arm` variant) bit for bit. Where a design choice is
//! shared with the paper's law (eq. 9's ω_n, ζ and approach speed, the
//! paper-style thrust fractions, α), it is read from
//! [`PaperDesign::stiff`], whose constants were chosen for that; the
//! others are the nearest f64 to their closed form (`f_xy = 0.3 λ_max /
//! T_max`, `φ_F = 3 N / W`, ...), except PX4's `f_min`: no f64 `x` gives
//! `x T_max = 0.1 m g` exactly, so the formula takes the form `(f_min /
//! f_max) λ_max` and `f_min` is the neighbour of `0.1 m g / T_max` for
//! which it rounds back.

use crate::common::arm_caps;
use crate::force_pi::ForcePiConfig;
use crate::lee_se3::LeeSe3Config;
use crate::px4_cascade::Px4CascadeConfig;
use apm_core::design::{default_arm, input_limits, position_pd_gains, thrust_limits, PaperDesign};
use apm_core::envelope::FlightEnvelope;
use apm_core::laws::decomposition::ThrustLimits;
use apm_core::laws::position_pd::PositionPdConfig;
use apm_core::monitor::MonitorConfig;
use apm_core::scalar::{lit, Real};
use apm_core::vehicle::{Vehicle, VehicleDescription, GRAVITY_MPS2};

pub use apm_core::design::MAX_DT_S;

/// Eq. 9's PD as a natural frequency and a damping ratio per world axis
/// (Lee's `k_x`, `k_v`; force-pi's approach and tangential PD).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PositionPdDesign<T> {
    /// ω_n per world axis, rad/s.
    pub natural_frequency_radps: [T; 3],
    /// ζ per world axis.
    pub damping_ratio: [T; 3],
    /// The approach-speed limit, m/s (`PositionPdConfig::max_approach_speed_mps`).
    pub max_approach_speed_mps: T,
}

impl<T: Real> PositionPdDesign<T> {
    /// The paper's (from [`PaperDesign::stiff`]): `K_p = diag(25, 25, 35)`
    /// N/m, `K_d = diag(16, 16, 20)` N·s/m on 3.53 kg, 2 m/s.
    pub fn paper() -> Self {
        let p = PaperDesign::<T>::stiff();
        Self {
            natural_frequency_radps: p.natural_frequency_radps,
            damping_ratio: p.damping_ratio,
            max_approach_speed_mps: p.max_approach_speed_mps,
        }
    }

    /// The gains on a vehicle of `mass_kg`: `K_p = m ω_n²` (N/m), `K_d =
    /// 2 ζ m ω_n` (N·s/m), diagonal, with the approach limit.
    pub fn gains(&self, mass_kg: T) -> PositionPdConfig<T> {
        position_pd_gains(
            mass_kg,
            self.natural_frequency_radps,
            self.damping_ratio,
            self.max_approach_speed_mps,
        )
    }
}

/// The thrust range as the paper's law derives it: an upper limit as a
/// fraction of the vehicle's maximum total thrust, a lower one as a
/// fraction of the upper.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ThrustDesign<T> {
    /// `f_max`: `λ_max = f_max T_max`.
    pub max_thrust_fraction: T,
    /// `f_min`: `λ_min = f_min λ_max`.
    pub min_thrust_fraction_of_max: T,
}

impl<T: Real> ThrustDesign<T> {
    /// The paper's (from [`PaperDesign::stiff`]): `[0.1, 2.2] m g` on the
    /// paper's vehicle.
    pub fn paper() -> Self {
        let p = PaperDesign::<T>::stiff();
        Self {
            max_thrust_fraction: p.max_thrust_fraction,
            min_thrust_fraction_of_max: p.min_thrust_fraction_of_max,
        }
    }

    /// The limits on `vehicle`, with its tilt limit.
    pub fn limits(&self, vehicle: &VehicleDescription<T>) -> ThrustLimits<T> {
        thrust_limits(
            vehicle,
            self.max_thrust_fraction,
            self.min_thrust_fraction_of_max,
        )
    }
}

/// [`Px4CascadeConfig`]'s design choices ([module docs](self)).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Px4CascadeDesign<T> {
    /// Position P per axis, 1/s (`MPC_XY_P`, `MPC_Z_P`).
    pub position_p: [T; 3],
    /// Velocity P per axis, (m/s²)/(m/s) (`MPC_*_VEL_P_ACC`).
    pub velocity_p: [T; 3],
    /// Velocity I per axis, (m/s²)/m (`MPC_*_VEL_I_ACC`).
    pub velocity_i: [T; 3],
    /// Velocity D per axis, dimensionless (`MPC_*_VEL_D_ACC`).
    pub velocity_d: [T; 3],
    /// Horizontal speed limit, m/s (`MPC_XY_VEL_MAX`).
    pub max_velocity_horizontal_mps: T,
    /// Climb-rate limit, m/s (`MPC_Z_VEL_MAX_UP`).
    pub max_velocity_up_mps: T,
    /// Descent-rate limit, m/s (`MPC_Z_VEL_MAX_DN`).
    pub max_velocity_down_mps: T,
    /// `MPC_THR_MAX`: the upper thrust limit over the vehicle's maximum
    /// total thrust.
    pub max_thrust_fraction: T,
    /// `MPC_THR_MIN`: the lower thrust limit over the vehicle's maximum
    /// total thrust (below `max_thrust_fraction`).
    pub min_thrust_fraction: T,
    /// `MPC_THR_XY_MARG`: the horizontal thrust kept under vertical
    /// saturation, over the vehicle's maximum total thrust.
    pub horizontal_margin_fraction: T,
    /// The arm's servo torque caps, N·m.
    pub torque_cap_nm: [T; 3],
}

impl<T: Real> Px4CascadeDesign<T> {
    /// The design of [`Px4CascadeConfig::default`]: its gains and velocity
    /// limits as they are; on [`Vehicle::Paper`] (80.04 N of rotors) the
    /// thrust in `[0.1, 2.2] m g` (`f_max` ≈ 0.952, `f_min` ≈ 0.0433) and
    /// a margin of `0.3 λ_max` (`f_xy` ≈ 0.286); compliant arm.
    pub fn paper() -> Self {
        let l = lit::<T>;
        Self {
            position_p: [l(1.5), l(1.5), l(1.75)],
            velocity_p: [l(4.5), l(4.5), l(5.7)],
            velocity_i: [l(1.0), l(1.0), l(2.0)],
            velocity_d: [l(0.2), l(0.2), l(0.0)],
            max_velocity_horizontal_mps: l(2.0),
            max_velocity_up_mps: l(1.5),
            max_velocity_down_mps: l(1.0),
            max_thrust_fraction: PaperDesign::<T>::stiff().max_thrust_fraction,
            // 0.1 m g / T_max rounds to 0.043_264_181_705_740_146, one ulp
            // below the value for which (f_min / f_max) λ_max = 0.1 m g.
            min_thrust_fraction: l(0.043_264_181_705_740_15),
            horizontal_margin_fraction: l(0.285_543_599_257_885),
            torque_cap_nm: arm_caps(false),
        }
    }

    /// The arm's caps: stiff 0.28 N·m or compliant 0.06 N·m.
    pub fn with_stiff_arm(mut self, stiff: bool) -> Self {
        self.torque_cap_nm = arm_caps(stiff);
        self
    }
}

impl<T: Real> Default for Px4CascadeDesign<T> {
    fn default() -> Self {
        Self::paper()
    }
}

impl<T: Real> Px4CascadeConfig<T> {
    /// The config `design` gives on `vehicle` ([module docs](crate::design)
    /// for every formula). Validate it with
    /// [`Px4Cascade::new`](crate::Px4Cascade::new).
    pub fn for_vehicle(vehicle: &VehicleDescription<T>, design: &Px4CascadeDesign<T>) -> Self {
        let full = vehicle.max_total_thrust_n();
        let max_thrust_n = design.max_thrust_fraction * full;
        Self {
            mass_kg: vehicle.mass_kg,
            gravity_mps2: lit(GRAVITY_MPS2),
            nominal_dt_s: vehicle.outer_step_s(),
            max_dt_s: lit(MAX_DT_S),
            input_limits: input_limits(vehicle),
            monitor: MonitorConfig::default(),
            envelope: FlightEnvelope::default(),
            position_p: design.position_p,
            velocity_p: design.velocity_p,
            velocity_i: design.velocity_i,
            velocity_d: design.velocity_d,
            max_velocity_horizontal_mps: design.max_velocity_horizontal_mps,
            max_velocity_up_mps: design.max_velocity_up_mps,
            max_velocity_down_mps: design.max_velocity_down_mps,
            thrust: ThrustLimits {
                min_thrust_n: (design.min_thrust_fraction / design.max_thrust_fraction)
                    * max_thrust_n,
                max_thrust_n,
                max_tilt_rad: vehicle.max_tilt_rad,
            },
            horizontal_margin_n: design.horizontal_margin_fraction * full,
            manipulator: default_arm(design.torque_cap_nm),
        }
    }

    /// [`Px4CascadeConfig::for_vehicle`] on a preset vehicle.
    pub fn for_preset(vehicle: Vehicle, design: &Px4CascadeDesign<T>) -> Self {
        Self::for_vehicle(&vehicle.description(), design)
    }
}

/// [`LeeSe3Config`]'s design choices ([module docs](self)).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LeeSe3Design<T> {
    /// `k_x`, `k_v` as eq. 9's ω_n and ζ.
    pub position: PositionPdDesign<T>,
    /// The attitude loop's natural frequency ω_R per body axis, rad/s.
    pub attitude_natural_frequency_radps: [T; 3],
    /// The attitude loop's damping ratio ζ_R per body axis.
    pub attitude_damping_ratio: [T; 3],
    /// The thrust range.
    pub thrust: ThrustDesign<T>,
    /// The arm's servo torque caps, N·m.
    pub torque_cap_nm: [T; 3],
}

impl<T: Real> LeeSe3Design<T> {
    /// The design of [`LeeSe3Config::default`]: the paper's eq. 9 and
    /// thrust range, ω_R = 10 rad/s critically damped (ζ_R = 1: `k_R =
    /// 100 J`, `k_Ω = 20 J`) on every axis, compliant arm.
    pub fn paper() -> Self {
        let l = lit::<T>;
        Self {
            position: PositionPdDesign::paper(),
            attitude_natural_frequency_radps: [l(10.0); 3],
            attitude_damping_ratio: [l(1.0); 3],
            thrust: ThrustDesign::paper(),
            torque_cap_nm: arm_caps(false),
        }
    }

    /// The arm's caps: stiff 0.28 N·m or compliant 0.06 N·m.
    pub fn with_stiff_arm(mut self, stiff: bool) -> Self {
        self.torque_cap_nm = arm_caps(stiff);
        self
    }
}

impl<T: Real> Default for LeeSe3Design<T> {
    fn default() -> Self {
        Self::paper()
    }
}

impl<T: Real> LeeSe3Config<T> {
    /// The config `design` gives on `vehicle` ([module docs](crate::design)
    /// for every formula). Validate it with [`LeeSe3::new`](crate::LeeSe3::new).
    pub fn for_vehicle(vehicle: &VehicleDescription<T>, design: &LeeSe3Design<T>) -> Self {
        let j = vehicle.inertia_kg_m2;
        let w = design.attitude_natural_frequency_radps;
        let z = design.attitude_damping_ratio;
        Self {
            mass_kg: vehicle.mass_kg,
            gravity_mps2: lit(GRAVITY_MPS2),
            nominal_dt_s: vehicle.outer_step_s(),
            max_dt_s: lit(MAX_DT_S),
            input_limits: input_limits(vehicle),
            monitor: MonitorConfig::default(),
            envelope: FlightEnvelope::default(),
            position_pd: design.position.gains(vehicle.mass_kg),
            attitude_gain: core::array::from_fn(|i| j[i] * (w[i] * w[i])),
            rate_gain: core::array::from_fn(|i| lit::<T>(2.0) * z[i] * j[i] * w[i]),
            inertia_kg_m2: j,
            thrust: design.thrust.limits(vehicle),
            manipulator: default_arm(design.torque_cap_nm),
        }
    }

    /// [`LeeSe3Config::for_vehicle`] on a preset vehicle.
    pub fn for_preset(vehicle: Vehicle, design: &LeeSe3Design<T>) -> Self {
        Self::for_vehicle(&vehicle.description(), design)
    }
}

/// [`ForcePiConfig`]'s design choices ([module docs](self)).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForcePiDesign<T> {
    /// Eq. 9's PD (approach, and tangential in contact) as ω_n and ζ.
    pub position: PositionPdDesign<T>,
    /// The thrust range.
    pub thrust: ThrustDesign<T>,
    /// The force estimate's low-pass factor α per outer step, in `(0, 1]`.
    pub force_estimator_alpha: T,
    /// Contact normal `n`, world frame, from the vehicle into the surface.
    pub contact_normal_world: [T; 3],
    /// The set force over the vehicle's weight, `F_d / (m g)`.
    pub set_force_fraction_of_weight: T,
    /// The enter-contact threshold over the weight.
    pub contact_on_fraction_of_weight: T,
    /// The leave-contact threshold over the weight.
    pub contact_off_fraction_of_weight: T,
    /// The largest speed along `n` that still counts as contact, m/s.
    pub contact_max_speed_mps: T,
    /// How many standard deviations of the force estimate's noise the
    /// enter threshold keeps above it ([module docs](self), "The force
    /// floor"); 4 when missing.
    #[serde(
        default = "default_contact_noise_sigmas",
        bound(deserialize = "T: Real + serde::Deserialize<'de>")
    )]
    pub contact_noise_sigmas: T,
    /// Proportional gain on the force error, N/N.
    pub force_kp: T,
    /// Integral gain on the force error, 1/s.
    pub force_ki: T,
    /// The force integral's bound over the weight, `I_max / (m g)`.
    pub force_integral_limit_fraction_of_weight: T,
    /// The arm's servo torque caps, N·m.
    pub torque_cap_nm: [T; 3],
}

impl<T: Real> ForcePiDesign<T> {
    /// The design of [`ForcePiConfig::default`]: the paper's eq. 9, thrust
    /// range and α = 0.1; normal `+x`; on [`Vehicle::Paper`] (`m g` =
    /// 34.63 N) set force 3 N, contact at 1.0 / 0.5 N and `I_max = 5 N`
    /// (φ ≈ 0.0866, 0.0289, 0.0144, 0.144); `k_p = 0.5`, `k_i = 2 /s`,
    /// 0.5 m/s; compliant arm.
    pub fn paper() -> Self {
        let l = lit::<T>;
        Self {
            position: PositionPdDesign::paper(),
            thrust: ThrustDesign::paper(),
            force_estimator_alpha: PaperDesign::<T>::stiff().force_estimator_alpha,
            contact_normal_world: [l(1.0), l(0.0), l(0.0)],
            set_force_fraction_of_weight: l(0.086_631_840_666_718_64),
            contact_on_fraction_of_weight: l(0.028_877_280_222_239_548),
            contact_off_fraction_of_weight: l(0.014_438_640_111_119_774),
            contact_max_speed_mps: l(0.5),
            contact_noise_sigmas: default_contact_noise_sigmas(),
            force_kp: l(0.5),
            force_ki: l(2.0),
            force_integral_limit_fraction_of_weight: l(0.144_386_401_111_197_74),
            torque_cap_nm: arm_caps(false),
        }
    }

    /// The arm's caps: stiff 0.28 N·m or compliant 0.06 N·m.
    pub fn with_stiff_arm(mut self, stiff: bool) -> Self {
        self.torque_cap_nm = arm_caps(stiff);
        self
    }
}

impl<T: Real> Default for ForcePiDesign<T> {
    fn default() -> Self {
        Self::paper()
    }
}

/// [`ForcePiDesign::contact_noise_sigmas`]'s default, 4.
fn default_contact_noise_sigmas<T: Real>() -> T {
    lit(4.0)
}

impl<T: Real> ForcePiDesign<T> {
    /// The smallest enter threshold free flight on `vehicle` stays below,
    /// `F_floor = c_d v_max + k σ_a m √(α/(2−α))`, N; 0 when the vehicle
    /// gives neither its drag nor its accelerometer noise ([module
    /// docs](self), "The force floor").
    pub fn contact_floor_n(&self, vehicle: &VehicleDescription<T>) -> T {
        let a = self.force_estimator_alpha;
        let drag = vehicle.drag_n_s_per_m.unwrap_or_else(T::zero) * self.contact_max_speed_mps;
        let estimate_sigma = vehicle.accel_noise_mps2.unwrap_or_else(T::zero)
            * vehicle.mass_kg
            * (a / (lit::<T>(2.0) - a)).sqrt();
        drag + self.contact_noise_sigmas * estimate_sigma
    }

    /// The force scale `s = max(1, F_floor / (φ_on W))` that lifts the
    /// weight-share forces above [`Self::contact_floor_n`]; exactly 1 where
    /// the shares clear the floor already.
    pub fn force_scale(&self, vehicle: &VehicleDescription<T>) -> T {
        let on = self.contact_on_fraction_of_weight * vehicle.weight_n();
        let floor = self.contact_floor_n(vehicle);
        if floor > on {
            floor / on
        } else {
            T::one()
        }
    }
}

impl<T: Real> ForcePiConfig<T> {
    /// The config `design` gives on `vehicle` ([module docs](crate::design)
    /// for every formula). Validate it with [`ForcePi::new`](crate::ForcePi::new).
    pub fn for_vehicle(vehicle: &VehicleDescription<T>, design: &ForcePiDesign<T>) -> Self {
        // Forces are shares of the weight, lifted above the floor.
        let force_unit = vehicle.weight_n() * design.force_scale(vehicle);
        Self {
            mass_kg: vehicle.mass_kg,
            gravity_mps2: lit(GRAVITY_MPS2),
            nominal_dt_s: vehicle.outer_step_s(),
            max_dt_s: lit(MAX_DT_S),
            input_limits: input_limits(vehicle),
            monitor: MonitorConfig::default(),
            envelope: FlightEnvelope::default(),
            position_pd: design.position.gains(vehicle.mass_kg),
            thrust: design.thrust.limits(vehicle),
            force_estimator_alpha: design.force_estimator_alpha,
            contact_normal_world: design.contact_normal_world,
            set_force_n: design.set_force_fraction_of_weight * force_unit,
            contact_on_n: design.contact_on_fraction_of_weight * force_unit,
            contact_off_n: design.contact_off_fraction_of_weight * force_unit,
            contact_max_speed_mps: design.contact_max_speed_mps,
            force_kp: design.force_kp,
            force_ki: design.force_ki,
            force_integral_limit_n: design.force_integral_limit_fraction_of_weight * force_unit,
            manipulator: default_arm(design.torque_cap_nm),
        }
    }

    /// [`ForcePiConfig::for_vehicle`] on a preset vehicle.
    pub fn for_preset(vehicle: Vehicle, design: &ForcePiDesign<T>) -> Self {
        Self::for_vehicle(&vehicle.description(), design)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_plant::{PointMass, RigidBody, Wall};
    use crate::{ForcePi, LeeSe3, Px4Cascade};
    use apm_core::paper::PaperConfig;
    use apm_core::{Controller, Setpoint};
    use nalgebra::{Matrix3, Vector3};

    /// Every float of a config as (path, bits), walked through serde (so no
    /// field is left out, nested ones included).
    fn float_bits<C: serde::Serialize>(c: &C) -> Vec<(String, u64)> {
        fn walk(path: &str, v: &toml::Value, out: &mut Vec<(String, u64)>) {
            match v {
                toml::Value::Float(x) => out.push((path.to_owned(), x.to_bits())),
                toml::Value::Array(a) => {
                    for (i, x) in a.iter().enumerate() {
                        walk(&format!("{path}[{i}]"), x, out);
                    }
                }
                toml::Value::Table(t) => {
                    for (k, x) in t {
                        walk(&format!("{path}.{k}"), x, out);
                    }
                }
                _ => {}
            }
        }
        let mut out = Vec::new();
        walk("", &toml::Value::try_from(c).unwrap(), &mut out);
        out
    }

    /// TOML text, `==` and the bits of every float field (f64 `==` would
    /// let 0.0 equal -0.0).
    fn assert_bit_identical<C>(a: &C, b: &C, what: &str)
    where
        C: serde::Serialize + PartialEq + core::fmt::Debug,
    {
        assert_eq!(
            toml::to_string(a).unwrap(),
            toml::to_string(b).unwrap(),
            "{what}"
        );
        assert_eq!(a, b, "{what}");
        let (fa, fb) = (float_bits(a), float_bits(b));
        assert!(fa.len() > 20, "{what}: only {} floats", fa.len());
        assert_eq!(fa, fb, "{what}");
    }

    fn presets() -> impl Iterator<Item = (Vehicle, VehicleDescription<f64>)> {
        Vehicle::ALL.into_iter().map(|v| (v, v.description()))
    }

    fn rel(a: f64, b: f64) -> f64 {
        ((a - b) / b).abs()
    }

    #[test]
    fn the_paper_vehicle_gives_todays_presets_bit_for_bit() {
        let paper = Vehicle::Paper;
        for stiff in [None, Some(false), Some(true)] {
            let arm = |d: Px4CascadeDesign<f64>| stiff.map_or(d, |s| d.with_stiff_arm(s));
            let today = Px4CascadeConfig::<f64>::default();
            let today = stiff.map_or(today, |s| today.with_stiff_arm(s));
            let derived = Px4CascadeConfig::for_preset(paper, &arm(Px4CascadeDesign::paper()));
            assert_bit_identical(
                &derived,
                &today,
                &format!("px4-cascade, stiff arm {stiff:?}"),
            );

            let arm = |d: LeeSe3Design<f64>| stiff.map_or(d, |s| d.with_stiff_arm(s));
            let today = LeeSe3Config::<f64>::default();
            let today = stiff.map_or(today, |s| today.with_stiff_arm(s));
            let derived = LeeSe3Config::for_preset(paper, &arm(LeeSe3Design::paper()));
            assert_bit_identical(&derived, &today, &format!("lee-se3, stiff arm {stiff:?}"));

            let arm = |d: ForcePiDesign<f64>| stiff.map_or(d, |s| d.with_stiff_arm(s));
            let today = ForcePiConfig::<f64>::default();
            let today = stiff.map_or(today, |s| today.with_stiff_arm(s));
            let derived = ForcePiConfig::for_preset(paper, &arm(ForcePiDesign::paper()));
            assert_bit_identical(&derived, &today, &format!("force-pi, stiff arm {stiff:?}"));
        }
        // Default is paper().
        assert_eq!(
            Px4CascadeDesign::<f64>::default(),
            Px4CascadeDesign::paper()
        );
        assert_eq!(LeeSe3Design::<f64>::default(), LeeSe3Design::paper());
        assert_eq!(ForcePiDesign::<f64>::default(), ForcePiDesign::paper());
        // And in f32 the derivation still builds today's controllers.
        let v = Vehicle::Paper.description::<f32>();
        Px4Cascade::new(Px4CascadeConfig::for_vehicle(
            &v,
            &Px4CascadeDesign::paper(),
        ))
        .unwrap();
        LeeSe3::new(LeeSe3Config::for_vehicle(&v, &LeeSe3Design::paper())).unwrap();
        ForcePi::new(ForcePiConfig::for_vehicle(&v, &ForcePiDesign::paper())).unwrap();
    }

    #[test]
    fn every_baseline_flies_the_paper_controllers_vehicle_on_every_preset() {
        for (v, d) in presets() {
            let paper = PaperConfig::for_vehicle(&d, &PaperDesign::stiff());
            let px4 = Px4CascadeConfig::for_vehicle(&d, &Px4CascadeDesign::paper());
            let lee = LeeSe3Config::for_vehicle(&d, &LeeSe3Design::paper());
            let fpi = ForcePiConfig::for_vehicle(&d, &ForcePiDesign::paper());
            let shared = |mass, g, dt, max_dt, input, monitor, envelope, arm| {
                assert_eq!(mass, paper.mass_kg, "{v}");
                assert_eq!(g, paper.gravity_mps2, "{v}");
                assert_eq!(dt, paper.nominal_dt_s, "{v}");
                assert_eq!(max_dt, paper.max_dt_s, "{v}");
                assert_eq!(input, paper.input_limits, "{v}");
                assert_eq!(monitor, paper.monitor, "{v}");
                assert_eq!(envelope, paper.envelope, "{v}");
                assert_eq!(arm, paper.manipulator, "{v}");
            };
            shared(
                px4.mass_kg,
                px4.gravity_mps2,
                px4.nominal_dt_s,
                px4.max_dt_s,
                px4.input_limits,
                px4.monitor,
                px4.envelope,
                px4.manipulator,
            );
            shared(
                lee.mass_kg,
                lee.gravity_mps2,
                lee.nominal_dt_s,
                lee.max_dt_s,
                lee.input_limits,
                lee.monitor,
                lee.envelope,
                lee.manipulator,
            );
            shared(
                fpi.mass_kg,
                fpi.gravity_mps2,
                fpi.nominal_dt_s,
                fpi.max_dt_s,
                fpi.input_limits,
                fpi.monitor,
                fpi.envelope,
                fpi.manipulator,
            );
            // eq. 9 and the thrust range as the paper's law derives them.
            for (pd, thrust) in [(lee.position_pd, lee.thrust), (fpi.position_pd, fpi.thrust)] {
                assert_eq!(pd, paper.position_pd, "{v}");
                assert_eq!(thrust, paper.thrust, "{v}");
            }
            assert_eq!(fpi.force_estimator_alpha, paper.force_estimator_alpha);
            // PX4's upper limit is the paper's; its lower one the same
            // share of the rotors (to rounding).
            assert_eq!(px4.thrust.max_thrust_n, paper.thrust.max_thrust_n, "{v}");
            assert!(rel(px4.thrust.min_thrust_n, paper.thrust.min_thrust_n) < 1e-15);
            assert_eq!(px4.thrust.max_tilt_rad, d.max_tilt_rad);
        }
    }

    #[test]
    fn px4_cascade_scales_as_its_formulas_say() {
        let design = Px4CascadeDesign::<f64>::paper();
        for (v, d) in presets() {
            let c = Px4CascadeConfig::for_vehicle(&d, &design);
            let full = d.max_total_thrust_n();
            // Per-unit-mass gains and speeds: the same on every vehicle.
            assert_eq!(c.position_p, design.position_p);
            assert_eq!(c.velocity_p, design.velocity_p);
            assert_eq!(c.velocity_i, design.velocity_i);
            assert_eq!(c.velocity_d, design.velocity_d);
            assert_eq!(c.max_velocity_horizontal_mps, 2.0);
            assert_eq!((c.max_velocity_up_mps, c.max_velocity_down_mps), (1.5, 1.0));
            // Thrust: PX4's fractions of full thrust.
            assert!(rel(c.thrust.max_thrust_n / full, design.max_thrust_fraction) < 1e-15);
            assert!(rel(c.thrust.min_thrust_n / full, design.min_thrust_fraction) < 1e-15);
            assert!(
                rel(
                    c.horizontal_margin_n / full,
                    design.horizontal_margin_fraction
                ) < 1e-15
            );
            // The vehicle's own figures.
            assert_eq!(c.mass_kg, d.mass_kg);
            assert_eq!(c.nominal_dt_s, 1.0 / d.outer_loop_hz);
            assert_eq!(c.thrust.max_tilt_rad, d.max_tilt_rad);
            assert_eq!(
                c.input_limits.max_specific_force_mps2,
                d.accel_full_scale_mps2
            );
            // The range lies inside what the rotors give, hover inside it.
            let hover = d.weight_n();
            assert!(c.thrust.max_thrust_n < full, "{v}");
            assert!(
                c.thrust.min_thrust_n < hover && hover < c.thrust.max_thrust_n,
                "{v}: hover {hover} N outside {:?}",
                c.thrust
            );
            Px4Cascade::new(c).unwrap_or_else(|e| panic!("{v}: {e}"));
        }
        // The Crazyflie: 0.575 N of rotors, 0.294 N of weight. Today's
        // absolute preset asks at least 3.46 N, six times what it lifts.
        let today = Px4CascadeConfig::<f64>::default();
        let cf = Vehicle::Crazyflie.description::<f64>();
        assert!(today.thrust.min_thrust_n > 6.0 * cf.max_total_thrust_n());
        let c = Px4CascadeConfig::for_vehicle(&cf, &design);
        assert!(c.thrust.min_thrust_n < cf.max_total_thrust_n());
        assert!(c.thrust.min_thrust_n < 0.9 * cf.weight_n());
        assert!(c.thrust.max_thrust_n > 1.1 * cf.weight_n() && c.thrust.max_thrust_n < 0.575);
        assert!((c.thrust.min_thrust_n - 0.043_264 * 0.575).abs() < 1e-6);
    }

    #[test]
    fn lee_se3_scales_as_its_formulas_say() {
        let design = LeeSe3Design::<f64>::paper();
        let paper = LeeSe3Config::<f64>::default();
        for (v, d) in presets() {
            let c = LeeSe3Config::for_vehicle(&d, &design);
            let r = d.mass_kg / 3.53;
            for i in 0..3 {
                // k_x, k_v scale with the mass: ω_n and ζ are the paper's.
                assert!(rel(c.position_pd.kp[i][i], paper.position_pd.kp[i][i] * r) < 1e-14);
                assert!(rel(c.position_pd.kd[i][i], paper.position_pd.kd[i][i] * r) < 1e-14);
                // k_R = J ω_R², k_Ω = 2 ζ_R J ω_R with ω_R = 10, ζ_R = 1.
                let j = d.inertia_kg_m2[i];
                assert!(rel(c.attitude_gain[i], 100.0 * j) < 1e-15, "{v}");
                assert!(rel(c.rate_gain[i], 20.0 * j) < 1e-15, "{v}");
                let (w, z) = (
                    (c.attitude_gain[i] / j).sqrt(),
                    c.rate_gain[i] / (2.0 * (c.attitude_gain[i] * j).sqrt()),
                );
                assert!((w - 10.0).abs() < 1e-12 && (z - 1.0).abs() < 1e-12, "{v}");
            }
            assert_eq!(c.inertia_kg_m2, d.inertia_kg_m2);
            assert_eq!(c.position_pd.max_approach_speed_mps, Some(2.0));
            let full = d.max_total_thrust_n();
            assert!(rel(c.thrust.max_thrust_n / full, 0.951_811_997_526_283_3) < 1e-15);
            let hover = d.weight_n();
            assert!(
                c.thrust.min_thrust_n < hover && hover < c.thrust.max_thrust_n,
                "{v}"
            );
            LeeSe3::new(c).unwrap_or_else(|e| panic!("{v}: {e}"));
        }
    }

    #[test]
    fn force_pi_scales_as_its_formulas_say() {
        let design = ForcePiDesign::<f64>::paper();
        let paper = ForcePiConfig::<f64>::default();
        for (v, d) in presets() {
            let c = ForcePiConfig::for_vehicle(&d, &design);
            let r = d.mass_kg / 3.53;
            for i in 0..3 {
                assert!(rel(c.position_pd.kp[i][i], paper.position_pd.kp[i][i] * r) < 1e-14);
                assert!(rel(c.position_pd.kd[i][i], paper.position_pd.kd[i][i] * r) < 1e-14);
            }
            // Forces as shares of the weight (3, 1, 0.5 and 5 N on 34.63 N),
            // times the floor's scale: 1 but on px4-sih.
            let scale = design.force_scale(&d);
            assert_eq!(scale == 1.0, v != Vehicle::Px4Sih, "{v}: {scale}");
            let w = d.weight_n() * scale;
            for (got, today) in [
                (c.set_force_n, paper.set_force_n),
                (c.contact_on_n, paper.contact_on_n),
                (c.contact_off_n, paper.contact_off_n),
                (c.force_integral_limit_n, paper.force_integral_limit_n),
            ] {
                assert!(rel(got / w, today / (3.53 * 9.81)) < 1e-14, "{v}");
            }
            // Dimensionless already: the same on every vehicle.
            assert_eq!((c.force_kp, c.force_ki), (0.5, 2.0));
            assert_eq!(c.force_estimator_alpha, 0.1);
            assert_eq!(c.contact_max_speed_mps, 0.5);
            assert_eq!(c.contact_normal_world, [1.0, 0.0, 0.0]);
            // The set force is one the vehicle can press with: the thrust
            // range holds hover and the tilt the press needs.
            let hover = d.weight_n();
            assert!(
                c.thrust.min_thrust_n < hover && hover < c.thrust.max_thrust_n,
                "{v}"
            );
            assert!(c.set_force_n / hover < c.thrust.max_tilt_rad.tan(), "{v}");
            assert!(c.set_force_n.hypot(hover) < c.thrust.max_thrust_n, "{v}");
            ForcePi::new(c).unwrap_or_else(|e| panic!("{v}: {e}"));
        }
        // Today's absolute 3 N on a Crazyflie: more than its rotors give.
        let cf = Vehicle::Crazyflie.description::<f64>();
        assert!(paper.set_force_n > cf.max_total_thrust_n());
        let c = ForcePiConfig::for_vehicle(&cf, &design);
        assert!(c.set_force_n < 0.03 && c.contact_off_n > 0.0);
    }

    /// The tilt of a rotation's body z from world z, rad.
    fn tilt(r: &Matrix3<f64>) -> f64 {
        r[(2, 2)].clamp(-1.0, 1.0).acos()
    }

    /// What a flight gave: the position error after hovering, at the end,
    /// and the largest tilt.
    #[derive(Debug)]
    struct Flight {
        hover_error_m: f64,
        final_error_m: f64,
        peak_tilt_rad: f64,
    }

    const START: Vector3<f64> = Vector3::new(0.0, 0.0, 1.0);
    const GOAL: Vector3<f64> = Vector3::new(1.0, 0.0, 1.0);

    /// Hover 5 s at 1 m, then 10 s after a 1 m step in x; `step` advances
    /// the loop by one outer step towards its setpoint and returns the
    /// plant's position and rotation.
    fn fly(
        d: &VehicleDescription<f64>,
        mut step: impl FnMut(&Setpoint<f64>, f64) -> (Vector3<f64>, Matrix3<f64>),
    ) -> Flight {
        let dt = d.outer_step_s();
        let n = |s: f64| (s / dt).round() as usize;
        let mut peak = 0.0f64;
        let mut p = START;
        let hover = Setpoint::hover(START, 0.0);
        for _ in 0..n(5.0) {
            let r;
            (p, r) = step(&hover, dt);
            peak = peak.max(tilt(&r));
        }
        let hover_error_m = (p - START).norm();
        let goal = Setpoint::hover(GOAL, 0.0);
        for _ in 0..n(10.0) {
            let r;
            (p, r) = step(&goal, dt);
            peak = peak.max(tilt(&r));
        }
        Flight {
            hover_error_m,
            final_error_m: (p - GOAL).norm(),
            peak_tilt_rad: peak,
        }
    }

    /// Through the ideal inner loop ([`PointMass`] of the vehicle's mass).
    fn fly_point_mass(c: &mut dyn Controller<f64>, d: &VehicleDescription<f64>) -> Flight {
        let mut plant = PointMass::with_mass(START, d.mass_kg);
        fly(d, |sp, dt| {
            let cmd = c.step(&plant.measurements(), sp, dt).unwrap();
            plant.apply(&cmd, dt);
            (plant.position, plant.rotation)
        })
    }

    fn check(what: &str, v: Vehicle, f: &Flight, max_tilt: f64) {
        assert!(f.hover_error_m < 1e-3, "{what} on {v}: {f:?}");
        assert!(f.final_error_m < 0.1, "{what} on {v}: {f:?}");
        assert!(f.peak_tilt_rad <= max_tilt, "{what} on {v}: {f:?}");
        // It did tilt towards the goal: the step was flown, not ignored.
        assert!(f.peak_tilt_rad > 0.05, "{what} on {v}: {f:?}");
    }

    #[test]
    fn every_derived_baseline_hovers_and_steps_on_every_preset_vehicle() {
        for (v, d) in presets() {
            // The commanded tilt never exceeds the vehicle's limit.
            let limit = d.max_tilt_rad + 1e-9;

            let mut px4 = Px4Cascade::new(Px4CascadeConfig::for_vehicle(
                &d,
                &Px4CascadeDesign::paper(),
            ))
            .unwrap();
            let f = fly_point_mass(&mut px4, &d);
            check("px4-cascade", v, &f, limit);

            let lee_config = LeeSe3Config::for_vehicle(&d, &LeeSe3Design::paper());
            let mut lee = LeeSe3::new(lee_config).unwrap();
            let f = fly_point_mass(&mut lee, &d);
            check("lee-se3 (ideal inner loop)", v, &f, limit);

            // Lee's own attitude law on a rigid body of the vehicle's
            // inertia: the body lags its setpoint, so its tilt may pass
            // the limit by a little.
            let mut lee = LeeSe3::new(lee_config).unwrap();
            let mut body = RigidBody::with_mass(START, d.mass_kg, d.inertia_kg_m2);
            let f = fly(&d, |sp, dt| {
                let cmd = lee.step(&body.measurements(), sp, dt).unwrap();
                let moment = lee.attitude().unwrap().moment_body;
                body.apply(cmd.thrust_n, &moment, dt);
                (body.position, body.rotation)
            });
            check("lee-se3 (rigid body)", v, &f, d.max_tilt_rad + 0.1);

            let mut fpi =
                ForcePi::new(ForcePiConfig::for_vehicle(&d, &ForcePiDesign::paper())).unwrap();
            let f = fly_point_mass(&mut fpi, &d);
            assert!(!fpi.in_contact(), "force-pi on {v}: contact in free flight");
            check("force-pi", v, &f, limit);
        }
    }

    #[test]
    fn force_pi_presses_its_share_of_the_weight_on_every_preset_vehicle() {
        for (v, d) in presets() {
            let c = ForcePiConfig::for_vehicle(&d, &ForcePiDesign::paper());
            let mut fpi = ForcePi::new(c).unwrap();
            // The force-pi tests' wall (3000 N/m, 20 N·s/m on 3.53 kg)
            // scaled with the mass, so its dynamics are the same.
            let r = d.mass_kg / 3.53;
            let mut plant = PointMass::with_mass(START, d.mass_kg);
            plant.wall = Some(Wall {
                normal: Vector3::x(),
                offset_m: 0.5,
                stiffness_n_per_m: 3000.0 * r,
                damping_n_s_per_m: 20.0 * r,
            });
            let sp = Setpoint::hover(Vector3::new(0.8, 0.0, 1.0), 0.0);
            let dt = d.outer_step_s();
            for _ in 0..1500 {
                let cmd = fpi.step(&plant.measurements(), &sp, dt).unwrap();
                plant.apply(&cmd, dt);
            }
            assert!(fpi.in_contact(), "{v}");
            let pressed = -plant.wall_force().x;
            assert!(
                rel(pressed, c.set_force_n) < 0.01,
                "{v}: pressing {pressed} N for {} N",
                c.set_force_n
            );
        }
    }

    #[test]
    fn force_pi_keeps_contact_above_the_floor_on_px4_sih() {
        let design = ForcePiDesign::<f64>::paper();
        let d = Vehicle::Px4Sih.description::<f64>();
        // 1 N·s/m × 0.5 m/s + 4 × 0.6 m/s² × 1 kg × √(0.1 / 1.9).
        let floor = design.contact_floor_n(&d);
        assert!((floor - 1.050_598).abs() < 1e-6, "{floor}");
        let c = ForcePiConfig::for_vehicle(&d, &design);
        assert!(rel(c.contact_on_n, floor) < 1e-15, "{}", c.contact_on_n);
        assert!(
            (c.set_force_n - 3.151_794).abs() < 1e-6,
            "{}",
            c.set_force_n
        );
        assert!(
            (c.contact_off_n - 0.525_299).abs() < 1e-6,
            "{}",
            c.contact_off_n
        );
        // Without the two figures, the paper's shares: 0.28 N, as before.
        let bare = VehicleDescription {
            accel_noise_mps2: None,
            drag_n_s_per_m: None,
            ..d
        };
        assert_eq!(design.force_scale(&bare), 1.0);
        let c = ForcePiConfig::for_vehicle(&bare, &design);
        assert!((c.contact_on_n - 0.283_286).abs() < 1e-6);
        // On every preset a contact taken in error ends: pressing F_d into
        // air settles at F_d / c_d, past the speed gate.
        for (v, d) in presets() {
            let c = ForcePiConfig::for_vehicle(&d, &design);
            if let Some(drag) = d.drag_n_s_per_m {
                assert!(c.set_force_n / drag > 2.0 * c.contact_max_speed_mps, "{v}");
            }
            assert!(c.contact_on_n >= design.contact_floor_n(&d), "{v}");
        }
    }

    /// 20 s of hover at [`START`], then a 1 m step in x (along the contact
    /// normal) held 10 s, on a 1 kg point mass with linear drag `drag` and
    /// white accelerometer noise `noise` (1σ per axis per step), with an
    /// external force `gust(t)` on top; gives the steps in contact, the
    /// step's overshoot and the final error, m.
    fn fly_with_air(
        c: ForcePiConfig<f64>,
        drag: f64,
        noise: f64,
        seed: u64,
        gust: impl Fn(f64) -> Vector3<f64>,
    ) -> (usize, f64, f64) {
        let mut fpi = ForcePi::new(c).unwrap();
        let mut plant = PointMass::with_mass(START, c.mass_kg);
        let mut rng = apm_core::rng::Rng::new(seed);
        let dt = c.nominal_dt_s;
        let (mut in_contact, mut overshoot) = (0, 0.0f64);
        for k in 0..3000 {
            let t = k as f64 * dt;
            let goal = if t < 20.0 { START } else { GOAL };
            let v = plant.velocity;
            plant.external_force = Vector3::new(-drag * v.x, -drag * v.y, 0.0) + gust(t);
            let mut m = plant.measurements();
            m.specific_force_body += Vector3::from_fn(|_, _| rng.gaussian(noise));
            let cmd = fpi.step(&m, &Setpoint::hover(goal, 0.0), dt).unwrap();
            plant.apply(&cmd, dt);
            in_contact += usize::from(fpi.in_contact());
            if t >= 20.0 {
                overshoot = overshoot.max(plant.position.x - GOAL.x);
            }
        }
        (in_contact, overshoot, (plant.position - GOAL).norm())
    }

    /// SIH's air on the 1 kg point mass: the paper's shares (0.28 N) take
    /// the drag and the noise for contact; the floor's 1.05 N does not.
    #[test]
    fn force_pi_takes_neither_drag_nor_noise_for_contact_on_px4_sih() {
        let design = ForcePiDesign::<f64>::paper();
        let d = Vehicle::Px4Sih.description::<f64>();
        let (drag, noise) = (d.drag_n_s_per_m.unwrap(), d.accel_noise_mps2.unwrap());
        let calm = |_| Vector3::zeros();
        let bare = VehicleDescription {
            accel_noise_mps2: None,
            drag_n_s_per_m: None,
            ..d
        };
        let (steps, _, _) = fly_with_air(
            ForcePiConfig::for_vehicle(&bare, &design),
            drag,
            noise,
            1,
            calm,
        );
        assert!(steps > 0, "the paper's shares held out of contact");
        for seed in 1..=5 {
            let c = ForcePiConfig::for_vehicle(&d, &design);
            let (steps, overshoot, error) = fly_with_air(c, drag, noise, seed, calm);
            assert_eq!(steps, 0, "seed {seed}: {steps} steps in contact");
            assert!(
                overshoot < 0.2 && error < 0.1,
                "seed {seed}: {overshoot} {error}"
            );
        }
    }

    /// A push against the normal (2 N, 0.5 s, as a surface would) while
    /// hovering enters contact; once it ends, force-pi presses its set
    /// force into air, passes the speed gate and leaves, and the PD brings
    /// it back: no drift.
    #[test]
    fn a_contact_taken_in_error_ends_on_px4_sih() {
        let d = Vehicle::Px4Sih.description::<f64>();
        let c = ForcePiConfig::for_vehicle(&d, &ForcePiDesign::paper());
        let push = |t: f64| {
            if (10.0..10.5).contains(&t) {
                Vector3::new(-2.0, 0.0, 0.0)
            } else {
                Vector3::zeros()
            }
        };
        let (steps, overshoot, error) = fly_with_air(c, d.drag_n_s_per_m.unwrap(), 0.0, 1, push);
        // In contact from the push's first steps to at most 1 s after it.
        assert!((20..=150).contains(&steps), "{steps} steps in contact");
        assert!(overshoot < 0.2 && error < 0.1, "{overshoot} {error}");
    }

    #[test]
    fn the_designs_round_trip_and_refuse_unknown_keys() {
        fn round_trip<D>(d: &D, key: &str)
        where
            D: serde::Serialize + serde::de::DeserializeOwned + PartialEq + core::fmt::Debug,
        {
            let text = toml::to_string(d).unwrap();
            assert_eq!(&toml::from_str::<D>(&text).unwrap(), d);
            assert!(text.contains(key), "{text}");
            let bad = text.replace(key, &format!("{key}s"));
            let e = toml::from_str::<D>(&bad).unwrap_err();
            assert!(e.to_string().contains(&format!("{key}s")), "{e}");
        }
        round_trip(
            &Px4CascadeDesign::<f64>::paper(),
            "horizontal_margin_fraction",
        );
        // A nested table refuses too.
        round_trip(&LeeSe3Design::<f64>::paper(), "max_approach_speed_mps");
        round_trip(&LeeSe3Design::<f64>::paper(), "attitude_damping_ratio");
        round_trip(&ForcePiDesign::<f64>::paper(), "min_thrust_fraction_of_max");
        round_trip(
            &ForcePiDesign::<f64>::paper(),
            "set_force_fraction_of_weight",
        );
    }
}
