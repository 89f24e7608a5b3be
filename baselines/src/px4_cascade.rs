//! PX4's multicopter position controller, as a baseline.
//!
//! Source: PX4-Autopilot (v1.16), `src/modules/mc_pos_control/PositionControl/`
//! (`PositionControl.cpp`: `_positionControl`, `_velocityControl`,
//! `_accelerationControl`, `_inputValid`; `ControlMath.cpp`: `limitTilt`,
//! `constrainXY`, `thrustToAttitude`, `bodyzToAttitude`), and the PX4 user
//! guide, "Controller Diagrams: Multicopter Position Controller". Written
//! here from that description in this crate's conventions: world z **up**
//! (PX4 is NED), SI thrust in newtons (PX4 normalises by the hover thrust;
//! here the hover thrust is `m g`, so PX4's `acc · T_hover / g` is `m · acc`).
//!
//! # The cascade, per step
//!
//! ```text
//! v_sp = v_ff + K_p,pos ∘ (p_sp − p)                       (P on position)
//!        horizontal: ‖v_sp,xy‖ <= v_max,xy, the P part first (constrainXY)
//!        vertical:   −v_max,down <= v_sp,z <= v_max,up
//! a_sp = a_ff + K_p,vel ∘ (v_sp − v) + ∫ − K_d,vel ∘ a       (PID on velocity;
//!        a = R a_B − g e3 from the accelerometer)
//! b_z  = (a_sp,x, a_sp,y, g)/‖·‖, tilted at most α_max        (tilt limit)
//! Λ    = b_z · max(m (a_sp,z + g)/b_z,z, λ_min)               (thrust)
//! Λ_z <= sqrt(λ_max² − min(‖Λ_xy‖, margin)²)                  (vertical priority)
//! ‖Λ_xy‖ <= sqrt(λ_max² − Λ_z²)                               (horizontal gets the rest)
//! ```
//!
//! Anti-windup: vertically, the integrator stops while `Λ_z` sits at a
//! thrust limit and the error pushes further into it; horizontally, the
//! *tracking* scheme (Rundqwist 1990, as PX4): the velocity error fed to the
//! integrator is reduced by `(2 / K_p,vel) (a_sp − a_produced)` whenever the
//! produced horizontal acceleration `Λ_xy / m` is smaller than the request,
//! so the integral settles instead of winding up. `|∫_z| <= g` as in PX4.
//!
//! Attitude: PX4 builds the setpoint from the body z axis and the yaw
//! setpoint ([`body_z_to_attitude`]: `x_B = y_C × z_B`, `y_C = (−sin ψ,
//! cos ψ, 0)`), which is exactly the Z-Y-X attitude `R_z(ψ) R_y(θ) R_x(φ)` of
//! the paper's decomposition (both keep `x_B ⟂ y_C`); the command therefore
//! goes through the decomposition's angles, the same inner-loop interface as
//! every other controller, and a test holds the equivalence.
//!
//! # Saturation: PX4's own
//!
//! Every other controller saturates by the workspace's one rule,
//! `ThrustLimits::saturate` (vertical priority, `apm_core::laws::decomposition`).
//! This baseline keeps PX4's stages instead, because it is PX4's controller
//! and PX4's own unit tests pin their numbers (`PositionControlTest`:
//! `PositionControlMaxThrustLimit`, the horizontal margin below full thrust;
//! `PositionControlMinThrustLimit`, the minimum on the collective along the
//! tilted axis; ported below). Both are vertical priority too: a downward
//! request gives at most `λ_min` of vertical thrust, and the vertical never
//! decreases as the vertical request grows. Its output lies in the norm set
//! F and is decomposed as it is
//! (`apm_core::laws::decomposition::decompose_own_saturation`).
//!
//! # NaN means "not controlled"
//!
//! As in PX4, a NaN in the setpoint removes that term:
//!
//! | position | velocity | acceleration | axis is |
//! | --- | --- | --- | --- |
//! | set | any | any | position-controlled (velocity, acceleration as feed-forward where set) |
//! | NaN | set | any | velocity-controlled |
//! | NaN | NaN | set | acceleration only (no feedback) |
//! | NaN | NaN | NaN | refused: [`StepError::NonFinite`] |
//!
//! x and y must be set or NaN together (per quantity), a NaN yaw holds the
//! measured yaw, and ±∞ is never a setpoint (refused). NaN in the
//! *measurements* is an error, as for every controller. Where an axis has no
//! position (or velocity) setpoint, the command's reference reports the
//! measured value, so the command stays finite.
//!
//! # Defaults
//!
//! The vehicle (3.53 kg, 100 Hz, thrust `[0.1, 2.2] m g`, tilt ≤ 0.6 rad, arm)
//! is the paper controller's. PX4's stock gains (v1.14: `MPC_XY_P` 0.95,
//! `MPC_XY_VEL_P_ACC` 1.8, `_I_ACC` 0.4, `_D_ACC` 0.2; `MPC_Z_P` 1.0,
//! `MPC_Z_VEL_P_ACC` 4.0, `_I_ACC` 2.0, `_D_ACC` 0) are raised here to the
//! bandwidth of the paper's eq. 9 PD (`K_p/m`, `K_d/m` of `PaperConfig::stiff`):
//! `K_p,pos K_p,vel = K_p/m` and `K_p,vel = K_d/m`, i.e. position P (1.5,
//! 1.5, 1.75) /s and velocity P (4.5, 4.5, 5.7) /s, with velocity I (1.0,
//! 1.0, 2.0) /s² and D (0.2, 0.2, 0), so the comparison is of structure, not
//! of tuning. Velocity limits (2.0 horizontal, 1.5 up, 1.0 down) m/s are
//! indoor values (PX4: 12, 3, 1). The horizontal margin is PX4's
//! `MPC_THR_XY_MARG` = 0.3 of full thrust, `0.3 λ_max`.

use crate::common::{
    arm, arm_caps, check_arm_setpoint, command, command_limits, in_range, monitor, positive,
    validate_vehicle, ConfigError, Reference,
};
use apm_core::envelope::FlightEnvelope;
use apm_core::interface::ActiveSet;
use apm_core::interface::Faults;
use apm_core::laws::decomposition::{decompose_own_saturation, Decomposed, ThrustLimits};
use apm_core::laws::manipulator::{ManipulatorCommand, ManipulatorConfig};
use apm_core::monitor::{FaultMonitor, MonitorConfig};
use apm_core::paper::PaperConfig;
use apm_core::rotation::yaw_of;
use apm_core::safety::{CommandLimits, InputLimits};
use apm_core::scalar::{lit, Real};
use apm_core::{Command, Controller, Measurements, Setpoint, StepError};
use nalgebra::{Matrix3, UnitQuaternion, Vector2, Vector3};

/// Configuration of [`Px4Cascade`]; TOML through serde, validated by
/// [`Px4Cascade::new`]. Defaults: [`Px4CascadeConfig::default`].
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Px4CascadeConfig<T: Real> {
    /// Take-off mass `m`, kg (defines the hover thrust `m g`).
    pub mass_kg: T,
    /// Gravity `g`, m/s².
    pub gravity_mps2: T,
    /// The outer-loop step the gains are checked at, s.
    pub nominal_dt_s: T,
    /// The largest step accepted, s (the smallest is
    /// `input_limits.min_dt_s`).
    pub max_dt_s: T,
    /// The envelope of accepted input (`apm_core::safety`), the paper
    /// controller's by default; defaults when missing from a config.
    #[serde(default)]
    pub input_limits: InputLimits<T>,
    /// Sensor-fault thresholds (`apm_core::monitor`); defaults when
    /// missing.
    #[serde(default)]
    pub monitor: MonitorConfig<T>,
    /// What the vehicle must fly beyond its thrust limits, checked at
    /// start (`apm_core::envelope`); defaults when missing.
    #[serde(default)]
    pub envelope: FlightEnvelope<T>,
    /// Position P gain per axis (x, y, z), 1/s (`MPC_XY_P`, `MPC_Z_P`);
    /// positive, and `position_p · nominal_dt_s <= 1`.
    pub position_p: [T; 3],
    /// Velocity P gain per axis, (m/s²)/(m/s) (`MPC_*_VEL_P_ACC`); positive,
    /// and `velocity_p · nominal_dt_s <= 1`.
    pub velocity_p: [T; 3],
    /// Velocity I gain per axis, (m/s²)/m (`MPC_*_VEL_I_ACC`); `>= 0`.
    pub velocity_i: [T; 3],
    /// Velocity D gain per axis on the measured acceleration, dimensionless
    /// (`MPC_*_VEL_D_ACC`); in `[0, 0.9]`.
    pub velocity_d: [T; 3],
    /// Horizontal speed limit, m/s (`MPC_XY_VEL_MAX`).
    pub max_velocity_horizontal_mps: T,
    /// Climb-rate limit, m/s (`MPC_Z_VEL_MAX_UP`).
    pub max_velocity_up_mps: T,
    /// Descent-rate limit, m/s (`MPC_Z_VEL_MAX_DN`).
    pub max_velocity_down_mps: T,
    /// Thrust magnitude and tilt limits (`MPC_THR_MIN`, `MPC_THR_MAX`,
    /// `MPC_TILTMAX_AIR`), in newtons and radians.
    pub thrust: ThrustLimits<T>,
    /// Horizontal thrust kept when vertical thrust saturates, N
    /// (`MPC_THR_XY_MARG` times full thrust); in `[0, λ_max sin α_max)`, so
    /// the priority stage never breaks the tilt limit.
    pub horizontal_margin_n: T,
    /// The arm (geometry, torque caps, default pose).
    pub manipulator: ManipulatorConfig<T>,
}

impl<T: Real> Default for Px4CascadeConfig<T> {
    /// The defaults of the module doc: the paper controller's vehicle and
    /// arm (`PaperConfig::stiff`), PX4's structure at the paper's bandwidth.
    fn default() -> Self {
        let l = lit::<T>;
        let paper = PaperConfig::<T>::stiff();
        Self {
            mass_kg: paper.mass_kg,
            gravity_mps2: paper.gravity_mps2,
            nominal_dt_s: paper.nominal_dt_s,
            max_dt_s: paper.max_dt_s,
            input_limits: paper.input_limits,
            monitor: paper.monitor,
            envelope: paper.envelope,
            position_p: [l(1.5), l(1.5), l(1.75)],
            velocity_p: [l(4.5), l(4.5), l(5.7)],
            velocity_i: [l(1.0), l(1.0), l(2.0)],
            velocity_d: [l(0.2), l(0.2), l(0.0)],
            max_velocity_horizontal_mps: l(2.0),
            max_velocity_up_mps: l(1.5),
            max_velocity_down_mps: l(1.0),
            thrust: paper.thrust,
            horizontal_margin_n: l(0.3) * paper.thrust.max_thrust_n,
            manipulator: paper.manipulator,
        }
    }
}

impl<T: Real> Px4CascadeConfig<T> {
    /// The arm's torque caps: stiff 0.28 N·m or compliant 0.06 N·m.
    pub fn with_stiff_arm(mut self, stiff: bool) -> Self {
        self.manipulator.torque_cap_nm = arm_caps(stiff);
        self
    }

    /// Checks every field against its documented range.
    pub fn validate(&self) -> Result<(), ConfigError<T>> {
        validate_vehicle(
            self.mass_kg,
            self.gravity_mps2,
            self.nominal_dt_s,
            self.max_dt_s,
            &self.thrust,
            &self.input_limits,
            &self.envelope,
        )?;
        let max_gain = T::one() / self.nominal_dt_s;
        for i in 0..3 {
            positive("position_p", self.position_p[i])?;
            in_range("position_p", self.position_p[i], T::zero(), max_gain)?;
            positive("velocity_p", self.velocity_p[i])?;
            in_range("velocity_p", self.velocity_p[i], T::zero(), max_gain)?;
            if !(self.velocity_i[i].is_finite() && self.velocity_i[i] >= T::zero()) {
                return Err(ConfigError::OutOfRange {
                    field: "velocity_i",
                    value: self.velocity_i[i],
                    min: T::zero(),
                    max: T::max_value().unwrap_or(T::one()),
                });
            }
            in_range("velocity_d", self.velocity_d[i], T::zero(), lit(0.9))?;
        }
        positive(
            "max_velocity_horizontal_mps",
            self.max_velocity_horizontal_mps,
        )?;
        positive("max_velocity_up_mps", self.max_velocity_up_mps)?;
        positive("max_velocity_down_mps", self.max_velocity_down_mps)?;
        let margin_max = self.thrust.max_thrust_n * self.thrust.max_tilt_rad.sin();
        if !(self.horizontal_margin_n >= T::zero() && self.horizontal_margin_n < margin_max) {
            return Err(ConfigError::OutOfRange {
                field: "horizontal_margin_n",
                value: self.horizontal_margin_n,
                min: T::zero(),
                max: margin_max,
            });
        }
        Ok(())
    }
}

/// Everything a step advances; `Copy`, committed only when a step succeeds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Px4State<T: Real> {
    /// The velocity integrator `∫`, m/s².
    pub integral_mps2: Vector3<T>,
    /// The last acceleration setpoint, m/s² (for logging).
    pub acceleration_setpoint_mps2: Vector3<T>,
    arm: ManipulatorCommand<T>,
    monitor: FaultMonitor<T>,
}

/// PX4's position controller cascade behind [`Controller`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Px4Cascade<T: Real> {
    config: Px4CascadeConfig<T>,
    limits: CommandLimits<T>,
    initial: Px4State<T>,
    state: Px4State<T>,
}

impl<T: Real> Px4Cascade<T> {
    /// Validates `config` and builds the controller at rest (zero integral).
    pub fn new(config: Px4CascadeConfig<T>) -> Result<Self, ConfigError<T>> {
        config.validate()?;
        let state = Px4State {
            integral_mps2: Vector3::zeros(),
            acceleration_setpoint_mps2: Vector3::zeros(),
            arm: arm(&config.manipulator)?,
            monitor: monitor(&config.monitor, &config.thrust)?,
        };
        Ok(Self {
            config,
            limits: command_limits(&config.thrust, &state.arm),
            initial: state,
            state,
        })
    }

    /// The validated configuration.
    pub fn config(&self) -> &Px4CascadeConfig<T> {
        &self.config
    }

    /// The present internal state.
    pub fn state(&self) -> &Px4State<T> {
        &self.state
    }
}

#[inline]
fn is_nan<T: Real>(x: T) -> bool {
    x.partial_cmp(&x).is_none()
}

/// `Some(x)` unless `x` is NaN ("not controlled").
#[inline]
fn set<T: Real>(x: T) -> Option<T> {
    if is_nan(x) {
        None
    } else {
        Some(x)
    }
}

/// PX4's `addIfNotNan`: the sum where both are set, whichever is set
/// otherwise.
#[inline]
fn add_if_set<T: Real>(a: Option<T>, b: Option<T>) -> Option<T> {
    match (a, b) {
        (Some(a), Some(b)) => Some(a + b),
        (Some(a), None) => Some(a),
        (None, b) => b,
    }
}

const UNSET_AXIS: [&str; 3] = [
    "setpoint x (position, velocity and acceleration all NaN)",
    "setpoint y (position, velocity and acceleration all NaN)",
    "setpoint z (position, velocity and acceleration all NaN)",
];

/// PX4's `_inputValid`, plus: ±∞ is never a setpoint.
fn check_setpoint<T: Real>(sp: &Setpoint<T>) -> Result<(), StepError<T>> {
    let quantities = [
        (
            "setpoint.position_world",
            &sp.position_world,
            "setpoint.position_world (x and y must be set or NaN together)",
        ),
        (
            "setpoint.velocity_world",
            &sp.velocity_world,
            "setpoint.velocity_world (x and y must be set or NaN together)",
        ),
        (
            "setpoint.acceleration_world",
            &sp.acceleration_world,
            "setpoint.acceleration_world (x and y must be set or NaN together)",
        ),
    ];
    for (field, v, pair_field) in quantities {
        for &x in v.iter() {
            if !x.is_finite() && !is_nan(x) {
                return Err(StepError::NonFinite { field, value: x });
            }
        }
        if is_nan(v.x) != is_nan(v.y) {
            let value = if is_nan(v.x) { v.x } else { v.y };
            return Err(StepError::NonFinite {
                field: pair_field,
                value,
            });
        }
    }
    if !sp.yaw.is_finite() && !is_nan(sp.yaw) {
        return Err(StepError::NonFinite {
            field: "setpoint.yaw",
            value: sp.yaw,
        });
    }
    for i in 0..3 {
        if is_nan(sp.position_world[i])
            && is_nan(sp.velocity_world[i])
            && is_nan(sp.acceleration_world[i])
        {
            return Err(StepError::NonFinite {
                field: UNSET_AXIS[i],
                value: sp.acceleration_world[i],
            });
        }
    }
    check_arm_setpoint(sp)
}

/// PX4's `constrainXY`: `v0 + v1` limited to `max`, giving `v0` priority
/// (`v0` in full if it fits, then as much of `v1`'s direction as fits).
pub fn constrain_xy<T: Real>(v0: &Vector2<T>, v1: &Vector2<T>, max: T) -> Vector2<T> {
    let sum = v0 + v1;
    let n0 = v0.norm();
    if sum.norm() <= max {
        sum
    } else if n0 >= max {
        v0 * (max / n0)
    } else {
        let n1 = v1.norm();
        if n1 <= T::zero() {
            // Unreachable (sum would fit), kept for total safety.
            *v0
        } else {
            // Largest s >= 0 with ‖v0 + s u1‖ = max:
            // s² + 2 s (u1·v0) + ‖v0‖² − max² = 0.
            let u1 = v1 / n1;
            let m = u1.dot(v0);
            let c = n0 * n0 - max * max;
            let s = -m + (m * m - c).max(T::zero()).sqrt();
            v0 + u1 * s
        }
    }
}

/// PX4's `limitTilt`: the unit vector `body_z` turned towards `e3`, in its
/// vertical plane, until its tilt is at most `max_tilt`; whether it was.
pub fn limit_tilt<T: Real>(body_z: &Vector3<T>, max_tilt: T) -> (Vector3<T>, bool) {
    let (s, c) = max_tilt.sin_cos();
    if body_z.z >= c {
        return (*body_z, false);
    }
    let h = body_z.xy().norm();
    if h > T::zero() {
        (Vector3::new(body_z.x / h * s, body_z.y / h * s, c), true)
    } else {
        // Straight down: any horizontal direction; PX4 picks x.
        (Vector3::new(s, T::zero(), c), true)
    }
}

/// PX4 v1.16 `PositionControl::_accelerationControl`, in newtons: the body
/// z axis along `(a_x, a_y, g)` (gravity assumed for the attitude),
/// tilt-limited ([`limit_tilt`]), and the vertical thrust `m (a_z + g)`
/// projected on it, at least `λ_min` (the minimum on the collective).
/// Returns Λ and the limits hit (tilt, minimum thrust).
pub fn acceleration_control<T: Real>(
    acceleration_world: &Vector3<T>,
    mass_kg: T,
    gravity_mps2: T,
    limits: &ThrustLimits<T>,
) -> (Vector3<T>, ActiveSet) {
    let mut active = ActiveSet::default();
    let raw = Vector3::new(acceleration_world.x, acceleration_world.y, gravity_mps2);
    // Scaled first so that huge requests do not overflow the norm.
    let scaled = raw / raw.amax();
    let body_z = scaled / scaled.norm();
    let (body_z, tilted) = limit_tilt(&body_z, limits.max_tilt_rad);
    if tilted {
        active.insert(ActiveSet::THRUST_TILT);
    }
    let mut collective = mass_kg * (acceleration_world.z + gravity_mps2) / body_z.z;
    if collective < limits.min_thrust_n || !collective.is_finite() {
        collective = limits.min_thrust_n;
        active.insert(ActiveSet::THRUST_MIN);
    }
    (body_z * collective, active)
}

/// PX4's saturation in `_velocityControl`: vertical thrust first, up to
/// `sqrt(λ_max² − min(‖Λ_xy‖, margin)²)`, then the horizontal part gets what
/// is left of `λ_max`. Returns the vector and whether it changed.
pub fn prioritize_vertical<T: Real>(
    lam: &Vector3<T>,
    max_thrust_n: T,
    margin_n: T,
) -> (Vector3<T>, bool) {
    let mut out = *lam;
    let mut saturated = false;
    let h = lam.xy().norm();
    let allocated = h.min(margin_n);
    let z_max = (max_thrust_n * max_thrust_n - allocated * allocated)
        .max(T::zero())
        .sqrt();
    if out.z > z_max {
        out.z = z_max;
        saturated = true;
    }
    let xy_sq = max_thrust_n * max_thrust_n - out.z * out.z;
    let xy_max = if xy_sq > T::zero() {
        xy_sq.sqrt()
    } else {
        T::zero()
    };
    if h > xy_max {
        let k = xy_max / h;
        out.x *= k;
        out.y *= k;
        saturated = true;
    }
    (out, saturated)
}

/// PX4's `bodyzToAttitude` (z up): `z_B = Λ/‖Λ‖` (level if Λ ≈ 0),
/// `x_B = y_C × z_B` with `y_C = (−sin ψ, cos ψ, 0)` (negated when upside
/// down), `y_B = z_B × x_B`. Equal to `R_z(ψ) R_y(θ) R_x(φ)` of the
/// decomposition wherever `z_B,z > 0`.
pub fn body_z_to_attitude<T: Real>(body_z: &Vector3<T>, yaw: T) -> Matrix3<T> {
    let n = body_z.norm();
    let z = if n > lit(1e-9) {
        body_z / n
    } else {
        Vector3::z()
    };
    let (s, c) = yaw.sin_cos();
    let y_c = Vector3::new(-s, c, T::zero());
    let mut x = y_c.cross(&z);
    if z.z < T::zero() {
        x = -x;
    }
    if z.z.abs() < lit(1e-6) {
        // Thrust in the horizontal plane: nose down, yaw unused (as PX4).
        x = -Vector3::z();
    }
    let x = x.normalize();
    let y = z.cross(&x);
    Matrix3::from_columns(&[x, y, z])
}

/// The velocity setpoint of PX4's `_positionControl`, per axis; `None` where
/// the axis is not velocity-controlled (no position and no velocity set).
type VelocitySetpoint<T> = [Option<T>; 3];

/// What PX4's `_velocityControl` leaves for the rest of the step.
#[derive(Clone, Copy, Debug)]
struct VelocityControl<T: Real> {
    /// The thrust vector Λ after vertical priority, world, N.
    thrust_world: Vector3<T>,
    /// The limits hit: tilt and minimum collective (`_accelerationControl`),
    /// magnitude (vertical priority).
    active: ActiveSet,
    /// The acceleration setpoint `a_sp`, m/s².
    acceleration_setpoint: Vector3<T>,
    /// The velocity integrator after this step, m/s².
    integral: Vector3<T>,
}

impl<T: Real> Px4Cascade<T> {
    /// The input check: the shared envelope (`apm_core::safety`) with the
    /// setpoint's finiteness PX4's own (NaN means "not controlled",
    /// [`check_setpoint`]), then a finite setpoint outside the envelope
    /// clamped (NaN stays "not controlled"), as PX4 constrains its own
    /// setpoints. Returns the attitude, the setpoint to fly and the bits of
    /// its clamped fields.
    fn check_input(
        &self,
        m: &Measurements<T>,
        sp: &Setpoint<T>,
        dt: T,
    ) -> Result<(UnitQuaternion<T>, Setpoint<T>, ActiveSet), StepError<T>> {
        let c = &self.config;
        c.input_limits.check_dt(dt, c.max_dt_s)?;
        let q = m.validate()?;
        c.input_limits.check_measurements(m)?;
        check_setpoint(sp)?;
        let (sp, input_active) = c.input_limits.clamp_setpoint(sp);
        Ok((q, sp, input_active))
    }

    /// PX4 v1.16 `PositionControl::_positionControl`: P on position,
    /// `v_sp = v_ff + K_p,pos ∘ (p_sp − p)` with NaN terms dropped
    /// (`addIfNotNanVector3f`), then its limits: horizontally
    /// `‖v_sp,xy‖ <= v_max,xy` with the position part first
    /// ([`constrain_xy`]), vertically `−v_max,down <= v_sp,z <= v_max,up`.
    fn position_control(&self, sp: &Setpoint<T>, p: &Vector3<T>) -> VelocitySetpoint<T> {
        let c = &self.config;
        let mut vel_from_position = Vector3::zeros();
        let mut vel_sp: VelocitySetpoint<T> = [None; 3];
        for i in 0..3 {
            let from_position = set(sp.position_world[i]).map(|pd| c.position_p[i] * (pd - p[i]));
            if let Some(x) = from_position {
                vel_from_position[i] = x;
            }
            vel_sp[i] = add_if_set(set(sp.velocity_world[i]), from_position);
        }
        if let (Some(vx), Some(vy)) = (vel_sp[0], vel_sp[1]) {
            let v0 = Vector2::new(vel_from_position.x, vel_from_position.y);
            let v1 = Vector2::new(vx, vy) - v0;
            let limited = constrain_xy(&v0, &v1, c.max_velocity_horizontal_mps);
            vel_sp[0] = Some(limited.x);
            vel_sp[1] = Some(limited.y);
        }
        if let Some(vz) = vel_sp[2] {
            vel_sp[2] = Some(vz.max(-c.max_velocity_down_mps).min(c.max_velocity_up_mps));
        }
        vel_sp
    }

    /// PX4 v1.16 `PositionControl::_velocityControl`: PID on velocity,
    /// `a_sp = a_ff + K_p,vel ∘ e_v + ∫ − K_d,vel ∘ a` (NaN terms dropped;
    /// `accel` is the measured `W v̇`), the thrust from
    /// [`acceleration_control`] (called here, as PX4 calls
    /// `_accelerationControl`), the vertical anti-windup on that thrust,
    /// vertical priority with the horizontal margin
    /// ([`prioritize_vertical`]), the horizontal tracking anti-windup, and
    /// the integrator's update from `integral` (`|∫_z| <= g`).
    fn velocity_control(
        &self,
        sp: &Setpoint<T>,
        vel_sp: &VelocitySetpoint<T>,
        v: &Vector3<T>,
        accel: &Vector3<T>,
        integral: &Vector3<T>,
        dt: T,
    ) -> VelocityControl<T> {
        let c = &self.config;
        let g = c.gravity_mps2;
        let mut vel_err = Vector3::zeros();
        let mut acc_sp = Vector3::zeros();
        for i in 0..3 {
            let pid = vel_sp[i].map(|vs| {
                let e = vs - v[i];
                c.velocity_p[i] * e + integral[i] - c.velocity_d[i] * accel[i]
            });
            if let Some(vs) = vel_sp[i] {
                vel_err[i] = vs - v[i];
            }
            // check_setpoint guarantees one of the two is set.
            acc_sp[i] = add_if_set(set(sp.acceleration_world[i]), pid).unwrap_or(T::zero());
        }

        let (lam, mut active) = acceleration_control(&acc_sp, c.mass_kg, g, &c.thrust);

        // Vertical anti-windup, on the thrust before prioritisation (as PX4).
        if (lam.z <= c.thrust.min_thrust_n && vel_err.z <= T::zero())
            || (lam.z >= c.thrust.max_thrust_n && vel_err.z >= T::zero())
        {
            vel_err.z = T::zero();
        }

        // Vertical priority with the horizontal margin.
        let (lam, saturated) =
            prioritize_vertical(&lam, c.thrust.max_thrust_n, c.horizontal_margin_n);
        if saturated {
            active.insert(ActiveSet::THRUST_MAGNITUDE);
        }

        // Tracking anti-windup, horizontal: feed back what was not produced.
        let produced = lam.xy() / c.mass_kg;
        let requested = acc_sp.xy();
        let limited = if requested.norm_squared() > produced.norm_squared() {
            produced
        } else {
            requested
        };
        for i in 0..2 {
            if vel_sp[i].is_some() {
                vel_err[i] -= lit::<T>(2.0) / c.velocity_p[i] * (requested[i] - limited[i]);
            }
        }
        let mut integral = *integral;
        for i in 0..3 {
            integral[i] += c.velocity_i[i] * vel_err[i] * dt;
        }
        integral.z = integral.z.max(-g).min(g);
        VelocityControl {
            thrust_world: lam,
            active,
            acceleration_setpoint: acc_sp,
            integral,
        }
    }

    /// PX4 v1.16 `ControlMath::thrustToAttitude` (through
    /// `bodyzToAttitude`, [`body_z_to_attitude`]): the attitude setpoint
    /// from the body z axis along Λ and the yaw setpoint, and the collective
    /// `‖Λ‖`. PX4's own saturation stays (module doc): its output, in F, is
    /// decomposed as it is (`decompose_own_saturation`), whose Z-Y-X angles
    /// are `bodyzToAttitude`'s rotation.
    fn thrust_to_attitude(
        &self,
        thrust_world: &Vector3<T>,
        yaw: T,
    ) -> Result<Decomposed<T>, StepError<T>> {
        decompose_own_saturation(thrust_world, yaw, &self.config.thrust).ok_or(
            StepError::NonFiniteOutput {
                field: "thrust_vector",
            },
        )
    }
}

/// What the command reports as tracked, as PX4's
/// `PositionControl::getLocalPositionSetpoint` does: the position setpoint,
/// `_positionControl`'s velocity setpoint and the yaw flown, the measured
/// value on an axis that has none (so the command stays finite).
fn local_position_setpoint<T: Real>(
    sp: &Setpoint<T>,
    vel_sp: &VelocitySetpoint<T>,
    p: &Vector3<T>,
    v: &Vector3<T>,
    yaw: T,
) -> Reference<T> {
    let mut reference = Reference {
        position_world: *p,
        velocity_world: *v,
        yaw,
    };
    for i in 0..3 {
        if let Some(x) = set(sp.position_world[i]) {
            reference.position_world[i] = x;
        }
        if let Some(x) = vel_sp[i] {
            reference.velocity_world[i] = x;
        }
    }
    reference
}

impl<T: Real> Controller<T> for Px4Cascade<T> {
    /// Input check, then PX4's stages in its order (`PositionControl::update`
    /// and `getAttitudeSetpoint`): `position_control`, `velocity_control`
    /// (which runs [`acceleration_control`]), `thrust_to_attitude`; then the
    /// command, and the state committed last.
    fn step(
        &mut self,
        m: &Measurements<T>,
        sp: &Setpoint<T>,
        dt: T,
    ) -> Result<Command<T>, StepError<T>> {
        let (q, sp, input_active) = self.check_input(m, sp, dt)?;
        let sp = &sp;
        let c = &self.config;
        let mut next = self.state;
        let rotation = q.to_rotation_matrix().into_inner();
        // PX4's cascade reads no force: the monitor flags stale sensors only.
        let faults: Faults;
        (faults, next.monitor) =
            next.monitor
                .assess(m, &rotation, &Vector3::zeros(), c.gravity_mps2);
        let p = m.state.position_world;
        let v = m.state.velocity_world;
        // W v̇ = R a_B − g e3 (the acceleration PX4's D term reads).
        let mut accel = rotation * m.specific_force_body;
        accel.z -= c.gravity_mps2;

        let vel_sp = self.position_control(sp, &p);
        let vel = self.velocity_control(sp, &vel_sp, &v, &accel, &next.integral_mps2, dt);
        // A NaN yaw holds the measured yaw (as PX4's `update`).
        let yaw = if is_nan(sp.yaw) { yaw_of(&q) } else { sp.yaw };
        let d = self.thrust_to_attitude(&vel.thrust_world, yaw)?;

        let cmd = command(
            &self.limits,
            &mut next.arm,
            sp,
            &d,
            vel.active.union(input_active),
            local_position_setpoint(sp, &vel_sp, &p, &v, yaw),
            [Vector3::zeros(); 2],
            faults,
        )?;
        if !vel.integral.iter().all(|x| x.is_finite()) {
            return Err(StepError::NonFiniteOutput {
                field: "velocity integral",
            });
        }
        next.integral_mps2 = vel.integral;
        next.acceleration_setpoint_mps2 = vel.acceleration_setpoint;
        self.state = next;
        Ok(cmd)
    }

    fn reset(&mut self) {
        self.state = self.initial;
    }

    fn command_limits(&self) -> CommandLimits<T> {
        self.limits
    }

    fn hover_thrust_n(&self) -> T {
        self.config.mass_kg * self.config.gravity_mps2
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_plant::{uniform, PointMass};
    use apm_core::laws::decomposition::decompose;
    use apm_core::rng::Rng;
    use apm_core::rotation::from_rpy;
    use apm_core::Status;
    use nalgebra::{Quaternion, UnitQuaternion};

    fn ctrl() -> Px4Cascade<f64> {
        Px4Cascade::new(Px4CascadeConfig::default()).unwrap()
    }

    fn tilt_of(v: &Vector3<f64>) -> f64 {
        v.xy().norm().atan2(v.z)
    }

    const NAN3: Vector3<f64> = Vector3::new(f64::NAN, f64::NAN, f64::NAN);

    fn accel_only(a: Vector3<f64>) -> Setpoint<f64> {
        Setpoint {
            position_world: NAN3,
            velocity_world: NAN3,
            acceleration_world: a,
            yaw: 0.0,
            ee_desired: None,
        }
    }

    #[test]
    fn hover_at_the_setpoint_is_weight_and_level() {
        let mut c = ctrl();
        let m = Measurements::at_rest(Vector3::new(0.0, 0.0, 1.0), 9.81);
        let cmd = c
            .step(&m, &Setpoint::hover(Vector3::new(0.0, 0.0, 1.0), 0.3), 0.01)
            .unwrap();
        assert!((cmd.thrust_n - 3.53 * 9.81).abs() < 1e-9);
        assert!(cmd.attitude_rpy[0].abs() < 1e-12 && cmd.attitude_rpy[1].abs() < 1e-12);
        assert_eq!(cmd.attitude_rpy[2], 0.3);
        assert_eq!(cmd.status, Status::Nominal);
        assert_eq!(cmd.force_estimate_world, Vector3::zeros());
    }

    #[test]
    fn tilt_limit_holds_for_any_acceleration_request() {
        let cfg = Px4CascadeConfig::<f64>::default();
        let alpha = cfg.thrust.max_tilt_rad;
        let mut rng = Rng::new(7);
        let m = Measurements::at_rest(Vector3::zeros(), 9.81);
        for k in 0..20_000 {
            let scale = 10f64.powf(uniform(&mut rng, -2.0, 6.0));
            let a = Vector3::new(rng.normal(), rng.normal(), rng.normal()) * scale;
            let (lam, _) = acceleration_control(&a, cfg.mass_kg, cfg.gravity_mps2, &cfg.thrust);
            assert!(
                tilt_of(&lam) <= alpha + 1e-9,
                "request {a:?}: tilt {}",
                tilt_of(&lam)
            );
            let mut c = ctrl();
            let limit = cfg.input_limits.max_acceleration_mps2;
            let cmd = c.step(&m, &accel_only(a), 0.01).unwrap();
            // Beyond the envelope the request is clamped into it (PX4's
            // PositionControlTest asks −100 m/s²) and the bit says so.
            assert_eq!(
                cmd.active.contains(ActiveSet::SETPOINT_ACCELERATION),
                a.amax() > limit,
                "{a:?}"
            );
            let lam = cmd.thrust_vector_world;
            assert!(
                tilt_of(&lam) <= alpha + 1e-9,
                "#{k} request {a:?}: commanded tilt {}",
                tilt_of(&lam)
            );
            let body_z = from_rpy(
                cmd.attitude_rpy[0],
                cmd.attitude_rpy[1],
                cmd.attitude_rpy[2],
            ) * Vector3::z();
            assert!(
                body_z.z >= alpha.cos() - 1e-9,
                "attitude setpoint tilts {}",
                body_z.z.acos()
            );
            assert!(
                cmd.thrust_n >= cfg.thrust.min_thrust_n - 1e-9
                    && cmd.thrust_n <= cfg.thrust.max_thrust_n + 1e-9
            );
        }
    }

    #[test]
    fn vertical_thrust_wins_under_saturation() {
        let cfg = Px4CascadeConfig::<f64>::default();
        let (max, margin) = (cfg.thrust.max_thrust_n, cfg.horizontal_margin_n);
        let m = Measurements::at_rest(Vector3::zeros(), 9.81);
        // Large horizontal and vertical request: vertical gets all but the margin.
        let mut c = ctrl();
        let cmd = c
            .step(&m, &accel_only(Vector3::new(30.0, -20.0, 40.0)), 0.01)
            .unwrap();
        let lam = cmd.thrust_vector_world;
        assert!(
            (lam.z - (max * max - margin * margin).sqrt()).abs() < 1e-9,
            "{lam:?}"
        );
        assert!((lam.xy().norm() - margin).abs() < 1e-9, "{lam:?}");
        assert!(cmd.active.contains(ActiveSet::THRUST_MAGNITUDE));
        assert_eq!(cmd.status, Status::Saturated);
        // The horizontal direction is kept.
        assert!((lam.y / lam.x + 20.0 / 30.0).abs() < 1e-9);
        // Plain scaling of the vector would have given less vertical thrust.
        let (raw, _) = acceleration_control(
            &Vector3::new(30.0, -20.0, 40.0),
            cfg.mass_kg,
            9.81,
            &cfg.thrust,
        );
        assert!(lam.z > raw.z * max / raw.norm() + 1.0);

        // Small horizontal request (below the margin): it is kept whole and
        // vertical takes the rest of λ_max.
        let a = Vector3::new(0.4, 0.0, 45.0);
        let (raw, _) = acceleration_control(&a, cfg.mass_kg, 9.81, &cfg.thrust);
        assert!(raw.xy().norm() < margin && raw.norm() > max);
        let mut c = ctrl();
        let lam = c
            .step(&m, &accel_only(a), 0.01)
            .unwrap()
            .thrust_vector_world;
        assert!((lam.x - raw.x).abs() < 1e-9);
        assert!((lam.norm() - max).abs() < 1e-9);

        // A vertical request alone saturates at λ_max, straight up.
        let (lam, sat) = prioritize_vertical(&Vector3::new(0.0, 0.0, 500.0), max, margin);
        assert!(sat && lam == Vector3::new(0.0, 0.0, max));
    }

    #[test]
    fn constrain_xy_gives_the_first_vector_priority() {
        let v0 = Vector2::new(1.0f64, 0.0);
        let v1 = Vector2::new(0.0, 5.0);
        let out = constrain_xy(&v0, &v1, 2.0);
        assert!((out.norm() - 2.0).abs() < 1e-12 && (out.x - 1.0).abs() < 1e-12);
        let out = constrain_xy(&Vector2::new(3.0, 4.0), &v1, 2.0);
        assert!((out - Vector2::new(1.2, 1.6)).norm() < 1e-12);
        assert_eq!(
            constrain_xy(&v0, &Vector2::new(0.5, 0.0), 2.0),
            Vector2::new(1.5, 0.0)
        );
    }

    #[test]
    fn body_z_to_attitude_is_the_decompositions_attitude() {
        let cfg = Px4CascadeConfig::<f64>::default();
        let mut rng = Rng::new(3);
        for _ in 0..2000 {
            let lam = Vector3::new(
                uniform(&mut rng, -15.0, 15.0),
                uniform(&mut rng, -15.0, 15.0),
                uniform(&mut rng, 20.0, 60.0),
            );
            let yaw = uniform(&mut rng, -3.1, 3.1);
            let d = decompose(&lam, yaw, &cfg.thrust).unwrap();
            let r_euler = from_rpy(d.attitude_rpy[0], d.attitude_rpy[1], d.attitude_rpy[2]);
            let r_px4 = body_z_to_attitude(&d.thrust_vector_world, yaw);
            assert!((r_euler - r_px4).amax() < 1e-12, "{r_euler} vs {r_px4}");
        }
        // Degenerate input stays a rotation.
        let r = body_z_to_attitude(&Vector3::<f64>::zeros(), 0.5);
        assert!((r.transpose() * r - Matrix3::identity()).amax() < 1e-12);
        let r = body_z_to_attitude(&Vector3::new(1.0f64, 0.0, 0.0), 0.5);
        assert!(
            (r.transpose() * r - Matrix3::identity()).amax() < 1e-12
                && (r.determinant() - 1.0).abs() < 1e-12
        );
    }

    #[test]
    fn nan_position_means_velocity_control() {
        let cfg = Px4CascadeConfig::<f64>::default();
        let sp = Setpoint {
            position_world: Vector3::new(f64::NAN, f64::NAN, 1.0),
            velocity_world: Vector3::new(0.5, -0.2, 0.0),
            acceleration_world: Vector3::zeros(),
            yaw: 0.0,
            ee_desired: None,
        };
        let mut m = Measurements::at_rest(Vector3::new(3.0, -7.0, 1.0), 9.81);
        m.state.velocity_world = Vector3::new(0.1, 0.1, 0.0);
        let mut c = ctrl();
        let cmd = c.step(&m, &sp, 0.01).unwrap();
        // a_sp,xy = K_p,vel (v_sp − v) (zero integral, level and unaccelerated).
        let a = Vector3::new(4.5 * 0.4, 4.5 * -0.3, 0.0);
        let (lam, _) = acceleration_control(&a, cfg.mass_kg, 9.81, &cfg.thrust);
        assert!((cmd.thrust_vector_world - lam).norm() < 1e-9);
        // The position does not matter on x, y; the reference reports it measured.
        let mut far = m;
        far.state.position_world = Vector3::new(-50.0, 80.0, 1.0);
        let cmd2 = ctrl().step(&far, &sp, 0.01).unwrap();
        assert_eq!(cmd.thrust_vector_world, cmd2.thrust_vector_world);
        assert_eq!(cmd2.reference_position_world, far.state.position_world);
        assert!((cmd.reference_velocity_world - Vector3::new(0.5, -0.2, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn nan_position_and_velocity_mean_acceleration_only() {
        let cfg = Px4CascadeConfig::<f64>::default();
        let a = Vector3::new(1.0, -0.5, 0.3);
        let mut m = Measurements::at_rest(Vector3::new(5.0, 5.0, 5.0), 9.81);
        m.state.velocity_world = Vector3::new(2.0, -1.0, 0.5);
        let mut c = ctrl();
        for _ in 0..50 {
            let cmd = c.step(&m, &accel_only(a), 0.01).unwrap();
            let (lam, _) = acceleration_control(&a, cfg.mass_kg, 9.81, &cfg.thrust);
            assert!((cmd.thrust_vector_world - lam).norm() < 1e-9);
        }
        // Nothing was integrated on uncontrolled axes.
        assert_eq!(c.state().integral_mps2, Vector3::zeros());
        // Mixed: z position-controlled, x/y acceleration only.
        let mut sp = accel_only(a);
        sp.position_world.z = 6.0;
        let cmd = c.step(&m, &sp, 0.01).unwrap();
        let v_sp = (1.75f64 * 1.0).min(1.5);
        assert!((cmd.reference_velocity_world.z - v_sp).abs() < 1e-12);
        assert!(
            c.state().integral_mps2.z > 0.0 && c.state().integral_mps2.xy() == Vector2::zeros()
        );
    }

    /// PX4's `PositionControlBasicTest` set-up in this crate's units: hover
    /// thrust 0.5 of full thrust, so PX4's normalised thrust `u` is
    /// `2 m g u` newtons (limits 0.1 and 0.9, margin 0.3), tilt 1 rad,
    /// position gain 1, velocity limits 1 m/s; its velocity gains of 20 at
    /// PX4's 0.1 s step would fail this crate's `K dt <= 1`, so the step is
    /// 0.04 s (the first step's outputs below do not depend on it).
    fn px4_test_controller() -> Px4Cascade<f64> {
        let mut c = Px4CascadeConfig::<f64>::default();
        let full = 2.0 * c.mass_kg * c.gravity_mps2;
        c.nominal_dt_s = 0.04;
        c.position_p = [1.0; 3];
        c.velocity_p = [20.0; 3];
        c.velocity_i = [20.0; 3];
        c.velocity_d = [0.0; 3];
        c.max_velocity_horizontal_mps = 1.0;
        c.max_velocity_up_mps = 1.0;
        c.max_velocity_down_mps = 1.0;
        c.thrust = ThrustLimits {
            min_thrust_n: 0.1 * full,
            max_thrust_n: 0.9 * full,
            max_tilt_rad: 1.0,
        };
        c.horizontal_margin_n = 0.3 * full;
        // A 25 Hz outer loop under a 250 Hz attitude loop.
        Px4Cascade::new(c).unwrap()
    }

    /// PX4-Autopilot `PositionControlTest.cpp`, `IdleThrustInput`: a
    /// downward acceleration setpoint of 100 m/s² (now clamped into the
    /// envelope's 50) gives the minimum thrust, level.
    #[test]
    fn px4_idle_thrust_input() {
        let mut c = px4_test_controller();
        let full = 2.0 * 3.53 * 9.81;
        let m = Measurements::at_rest(Vector3::zeros(), 9.81);
        let cmd = c
            .step(&m, &accel_only(Vector3::new(0.0, 0.0, -100.0)), 0.04)
            .unwrap();
        let v = cmd.thrust_vector_world;
        assert_eq!((v.x, v.y), (0.0, 0.0));
        assert!((v.z - 0.1 * full).abs() < 1e-12, "{v}");
        assert!(cmd.active.contains(ActiveSet::SETPOINT_ACCELERATION));
    }

    /// `PositionControlMinThrustLimit`: 10 m ahead and 10 m below (NED
    /// z = +10): the collective is the minimum, along the axis tilted by
    /// the full 1 rad towards +x.
    #[test]
    fn px4_position_control_min_thrust_limit() {
        let mut c = px4_test_controller();
        let full = 2.0 * 3.53 * 9.81;
        let m = Measurements::at_rest(Vector3::zeros(), 9.81);
        let sp = Setpoint::hover(Vector3::new(10.0, 0.0, -10.0), 0.0);
        let cmd = c.step(&m, &sp, 0.04).unwrap();
        assert!((cmd.thrust_n - 0.1 * full).abs() < 1e-12, "{cmd:?}");
        assert!((cmd.thrust_vector_world.norm() - 0.1 * full).abs() < 1e-12);
        assert!(cmd.attitude_rpy[0].abs() < 1e-12);
        // PX4's pitch of −1 rad in FRD is +1 rad here (FLU): nose down, +x.
        assert!(
            (cmd.attitude_rpy[1] - 1.0).abs() < 1e-9,
            "{:?}",
            cmd.attitude_rpy
        );
    }

    /// `PositionControlMaxThrustLimit`: 10 m ahead, 10 m to the side and
    /// 10 m up: full thrust, of which the horizontal margin, split evenly.
    #[test]
    fn px4_position_control_max_thrust_limit() {
        let mut c = px4_test_controller();
        let full = 2.0 * 3.53 * 9.81;
        let m = Measurements::at_rest(Vector3::zeros(), 9.81);
        let sp = Setpoint::hover(Vector3::new(10.0, 10.0, 10.0), 0.0);
        let cmd = c.step(&m, &sp, 0.04).unwrap();
        let v = cmd.thrust_vector_world;
        let (max, margin) = (0.9 * full, 0.3 * full);
        assert!((v.norm() - max).abs() < 1e-9, "{v}");
        assert!((v.x - margin / 2f64.sqrt()).abs() < 1e-9, "{v}");
        assert!((v.y - margin / 2f64.sqrt()).abs() < 1e-9, "{v}");
        assert!(
            (v.z - (max * max - margin * margin).sqrt()).abs() < 1e-9,
            "{v}"
        );
        assert!((cmd.thrust_n - max).abs() < 1e-9);
    }

    /// `SetpointValidityAllCombinations`: every combination of set and
    /// unset (NaN) position, velocity and acceleration per axis, set
    /// values `combination / (j + 1)` (up to 511 m/s and m/s², far outside
    /// the envelope: PX4 accepts them, and so does this baseline now, the
    /// finite ones clamped): accepted exactly when every axis has a
    /// setpoint and x, y come in pairs.
    #[test]
    fn px4_setpoint_validity_all_combinations() {
        let m = Measurements::at_rest(Vector3::zeros(), 9.81);
        for combination in 0u32..512 {
            let mut sp = Setpoint {
                position_world: NAN3,
                velocity_world: NAN3,
                acceleration_world: NAN3,
                yaw: f64::NAN,
                ee_desired: None,
            };
            for j in 0..9 {
                if combination & (1 << j) != 0 {
                    let value = combination as f64 / (j + 1) as f64;
                    let (axis, quantity) = (j / 3, j % 3);
                    match quantity {
                        0 => sp.position_world[axis] = value,
                        1 => sp.velocity_world[axis] = value,
                        _ => sp.acceleration_world[axis] = value,
                    }
                }
            }
            let has = |bits: u32| bits & 7 != 0;
            let expected = has(combination)
                && has(combination >> 3)
                && has(combination >> 6)
                && (combination & 7) == ((combination >> 3) & 7);
            let mut c = px4_test_controller();
            let got = c.step(&m, &sp, 0.04);
            assert_eq!(got.is_ok(), expected, "combination {combination}: {got:?}");
            if let Ok(cmd) = got {
                c.command_limits().check(&cmd).unwrap();
            }
        }
    }

    #[test]
    fn unset_axes_and_unpaired_x_y_are_refused() {
        let mut c = ctrl();
        let m = Measurements::at_rest(Vector3::zeros(), 9.81);
        c.step(&m, &Setpoint::hover(Vector3::new(0.5, 0.0, 0.0), 0.0), 0.01)
            .unwrap();
        let before = c;
        let mut sp = Setpoint::hover(Vector3::zeros(), 0.0);
        sp.position_world.z = f64::NAN;
        sp.velocity_world.z = f64::NAN;
        sp.acceleration_world.z = f64::NAN;
        assert!(
            matches!(c.step(&m, &sp, 0.01), Err(StepError::NonFinite { field, .. }) if field == UNSET_AXIS[2])
        );
        let mut sp = Setpoint::hover(Vector3::zeros(), 0.0);
        sp.position_world.x = f64::NAN;
        assert!(matches!(
            c.step(&m, &sp, 0.01),
            Err(StepError::NonFinite { .. })
        ));
        let mut sp = Setpoint::hover(Vector3::zeros(), 0.0);
        sp.velocity_world.y = f64::INFINITY;
        assert!(matches!(
            c.step(&m, &sp, 0.01),
            Err(StepError::NonFinite {
                field: "setpoint.velocity_world",
                ..
            })
        ));
        let mut sp = Setpoint::hover(Vector3::zeros(), 0.0);
        sp.yaw = f64::NEG_INFINITY;
        assert!(c.step(&m, &sp, 0.01).is_err());
        assert_eq!(c, before);
    }

    #[test]
    fn nan_yaw_holds_the_measured_yaw() {
        let mut m = Measurements::at_rest(Vector3::zeros(), 9.81);
        m.state.attitude = *UnitQuaternion::from_euler_angles(0.0, 0.0, 0.7).quaternion();
        let mut sp = Setpoint::hover(Vector3::zeros(), 0.0);
        sp.yaw = f64::NAN;
        let cmd = ctrl().step(&m, &sp, 0.01).unwrap();
        assert!(
            (cmd.attitude_rpy[2] - 0.7).abs() < 1e-12 && (cmd.reference_yaw - 0.7).abs() < 1e-12
        );
    }

    #[test]
    fn vertical_integrator_stops_at_the_thrust_limit() {
        // Held still far below the setpoint: the climb saturates λ_max and the
        // vertical integral stops where it reaches it, well inside |∫| <= g.
        let cfg = Px4CascadeConfig::<f64>::default();
        let mut c = ctrl();
        let m = Measurements::at_rest(Vector3::zeros(), 9.81);
        let sp = Setpoint::hover(Vector3::new(0.0, 0.0, 100.0), 0.0);
        for _ in 0..20_000 {
            c.step(&m, &sp, 0.01).unwrap();
        }
        let i_z = c.state().integral_mps2.z;
        // λ_max = m (K_p,vel v_max,up + ∫ + g)  ⇒  ∫ = λ_max/m − g − 5.7·1.5.
        let at_limit = cfg.thrust.max_thrust_n / cfg.mass_kg - 9.81 - 5.7 * 1.5;
        assert!(
            i_z >= at_limit - 1e-9 && i_z < at_limit + 0.03,
            "∫_z = {i_z}, limit at {at_limit}"
        );
    }

    #[test]
    fn tracking_anti_windup_bounds_the_horizontal_integral() {
        // Held still far from the setpoint in x: the tilt limit caps the
        // produced acceleration, and the integral settles instead of growing.
        let mut c = ctrl();
        let m = Measurements::at_rest(Vector3::zeros(), 9.81);
        let sp = Setpoint::hover(Vector3::new(100.0, 0.0, 0.0), 0.0);
        let mut history = [0.0; 2];
        for k in 0..20_000 {
            c.step(&m, &sp, 0.01).unwrap();
            if k == 18_999 {
                history[0] = c.state().integral_mps2.x;
            }
        }
        history[1] = c.state().integral_mps2.x;
        // Without anti-windup: 1.0 · 2.0 m/s · 200 s = 400 m/s².
        assert!(history[1] > 0.0 && history[1] < 5.0, "∫_x = {}", history[1]);
        assert!(
            (history[1] - history[0]).abs() < 1e-6,
            "still winding: {history:?}"
        );
    }

    #[test]
    fn integral_action_removes_the_offset_under_a_constant_force() {
        let mut c = ctrl();
        let mut plant = PointMass::new(Vector3::new(0.0, 0.0, 1.0));
        plant.external_force = Vector3::new(2.0, -1.0, -3.0);
        let sp = Setpoint::hover(Vector3::new(0.0, 0.0, 1.0), 0.0);
        for _ in 0..6000 {
            let cmd = c.step(&plant.measurements(), &sp, 0.01).unwrap();
            plant.apply(&cmd, 0.01);
        }
        let err = plant.position - sp.position_world;
        assert!(err.norm() < 1e-3, "steady-state error {err:?}");
    }

    #[test]
    fn bad_input_leaves_the_state_untouched() {
        let mut c = ctrl();
        let mut plant = PointMass::new(Vector3::new(0.3, 0.0, 1.0));
        let sp = Setpoint::hover(Vector3::new(0.0, 0.0, 1.0), 0.0);
        for _ in 0..30 {
            let cmd = c.step(&plant.measurements(), &sp, 0.01).unwrap();
            plant.apply(&cmd, 0.01);
        }
        let before = c;
        let good = plant.measurements();
        let mut bad = good;
        bad.state.velocity_world.y = f64::NAN;
        assert!(matches!(
            c.step(&bad, &sp, 0.01),
            Err(StepError::NonFinite { .. })
        ));
        let mut bad = good;
        bad.state.attitude = Quaternion::new(0.5, 0.0, 0.0, 0.0);
        assert!(matches!(
            c.step(&bad, &sp, 0.01),
            Err(StepError::NonUnitQuaternion { .. })
        ));
        for dt in [0.0, -0.01, 1.0, f64::NAN] {
            assert!(matches!(
                c.step(&good, &sp, dt),
                Err(StepError::TimeStep { .. })
            ));
        }
        assert_eq!(c, before);
        c.step(&good, &sp, 0.01).unwrap();
        assert_ne!(c, before);
        c.reset();
        assert_eq!(c, ctrl());
    }

    #[test]
    fn config_round_trips_through_toml_and_errors_carry_the_value() {
        let cfg = Px4CascadeConfig::<f64>::default().with_stiff_arm(true);
        let text = toml::to_string(&cfg).unwrap();
        let back: Px4CascadeConfig<f64> = toml::from_str(&text).unwrap();
        assert_eq!(back, cfg);
        assert!(toml::from_str::<Px4CascadeConfig<f64>>(&format!("bogus = 1\n{text}")).is_err());
        assert_eq!(back.manipulator.torque_cap_nm, [0.28; 3]);

        let mut bad = cfg;
        bad.velocity_d[1] = 1.5;
        assert_eq!(
            Px4Cascade::new(bad).err(),
            Some(ConfigError::OutOfRange {
                field: "velocity_d",
                value: 1.5,
                min: 0.0,
                max: 0.9
            })
        );
        let mut bad = cfg;
        bad.position_p[2] = -1.0;
        assert_eq!(
            Px4Cascade::new(bad).err(),
            Some(ConfigError::NotPositive {
                field: "position_p",
                value: -1.0
            })
        );
        let mut bad = cfg;
        bad.horizontal_margin_n = 60.0;
        assert!(matches!(
            Px4Cascade::new(bad).err(),
            Some(ConfigError::OutOfRange { field: "horizontal_margin_n", value, .. }) if value == 60.0
        ));
        let mut bad = cfg;
        bad.velocity_p[0] = 150.0;
        assert!(matches!(
            Px4Cascade::new(bad).err(),
            Some(ConfigError::OutOfRange {
                field: "velocity_p",
                ..
            })
        ));
    }

    #[test]
    fn runs_in_f32() {
        let mut c = Px4Cascade::<f32>::new(Px4CascadeConfig::default()).unwrap();
        let m = Measurements::at_rest(Vector3::new(0.0f32, 0.0, 1.0), 9.81);
        let cmd = c
            .step(
                &m,
                &Setpoint::hover(Vector3::new(0.0f32, 0.0, 1.0), 0.0),
                0.01,
            )
            .unwrap();
        assert!((cmd.thrust_n - 3.53 * 9.81).abs() < 1e-3);
    }
}
