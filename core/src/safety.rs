//! Flight-grade safety of one control step: the envelope of input every
//! controller accepts, and the invariant every accepted command satisfies.
//!
//! A flight stack links a controller only if nothing it can be fed turns into
//! a bad actuator command. The paper is silent on this (its controllers ran
//! on clean motion-capture data); this module is the project's answer, and
//! every registered controller (the paper's, the QP variants, the baselines)
//! goes through the same two checks:
//!
//! 1. **Input** ([`InputLimits`]): besides finiteness and a unit quaternion
//!    ([`Measurements::validate`]), every measured quantity must lie inside a
//!    physical envelope (sensor full scales, the vehicle's speed class, the
//!    local frame's extent) and `dt` inside `[min_dt, max_dt]`. A
//!    measurement outside is a typed [`StepError`] (`rejected` in `apm step`)
//!    that names the field and carries the value and the bound; the
//!    controller's state is untouched. A *setpoint* is a wish, not a
//!    measurement: a finite one outside the envelope is clamped into it, as
//!    PX4's position controller constrains its setpoints
//!    ([`InputLimits::clamp_setpoint`]); the step runs, with status
//!    `saturated` and the `setpoint_*` bit of each clamped field.
//! 2. **Output** ([`CommandLimits::check`]): before a step commits anything,
//!    its command must have every field finite, thrust in `[λ_min, λ_max]`,
//!    the tilt of the thrust vector and of the attitude setpoint at most
//!    `α_max`, servo angles inside the servo range and torque caps positive.
//!    A command that fails is never returned: the step is a
//!    [`StepError::UnsafeOutput`] (or [`StepError::NonFiniteOutput`]) and
//!    commits nothing.
//!
//! # Overflow and unrepresentable intermediates, case by case
//!
//! | case | outcome |
//! | --- | --- |
//! | a non-finite input field | [`StepError::NonFinite`], rejected |
//! | a finite measurement outside the envelope (e.g. `state.v = 1e300`) | [`StepError::OutOfRange`], rejected |
//! | a finite setpoint outside the envelope (e.g. `reference.v = 1e300`, a position 1e6 m away, a −100 m/s² feed-forward) | clamped per axis into it (a yaw beyond `max_yaw_rad` wrapped into (−π, π], the same heading), status `saturated`, the field's `setpoint_*` bit |
//! | `dt` subnormal, tiny, zero, negative, above `max_dt` or non-finite | [`StepError::TimeStep`], rejected |
//! | input inside the envelope | no intermediate can overflow (bound below), the law runs |
//! | eq. 9's thrust vector outside the thrust limits | the decomposition's documented safe output ([`crate::laws::decomposition`]), status `saturated` |
//! | a thrust vector so large that its norm overflows (only a constraint layer or a future law could produce one; eq. 9 cannot inside the envelope) | scaled before its norm is taken, then the same safe output: finite, `saturated` |
//! | any output non-finite or out of range anyway (a defect) | [`StepError::NonFiniteOutput`] / [`StepError::UnsafeOutput`], rejected, nothing committed |
//!
//! **Why the envelope rules out overflow.** With every input inside it, the
//! position error is below `2·max_position` (2·10⁴ m), the velocity error
//! below `2·max_speed`, the feed-forward below `max_acceleration`, and the
//! force estimate below `m·√3·max_specific_force + λ_max` (the accelerometer
//! full scale on three axes plus the previous thrust). Every gain is
//! validated finite, and the admittance and shaping filters are stable
//! second-order filters driven by that bounded force or yaw, so every
//! intermediate of eqs. 8-12 is a finite sum of finite products of numbers
//! below about 10¹⁰: far from `f32::MAX` (3.4·10³⁸), let alone `f64::MAX`.
//!
//! **Defaults, with their sources** ([`InputLimits::px4_class`]):
//!
//! | limit | default | source |
//! | --- | --- | --- |
//! | `min_dt_s` | 2 ms | PX4's multicopter position loop clamps its dt to [2 ms, 40 ms] (`mc_pos_control`, `math::constrain(dt, 0.002f, 0.04f)`) |
//! | `max_position_m` | 10 km per axis | the extent of a local frame in which f32 still resolves 1 mm (ulp(10⁴) ≈ 0.98 mm) |
//! | `max_speed_mps` | 50 m/s per axis | above any multirotor of this 3.5 kg class (PX4's `MPC_XY_VEL_MAX` ceiling is 20 m/s) |
//! | `max_angular_rate_radps` | 35 rad/s per axis | the gyro full scale of the Pixhawk 4's ICM-20689 / BMI055, ±2000 °/s = 34.9 rad/s |
//! | `max_specific_force_mps2` | 160 m/s² per axis | their accelerometer full scale, ±16 g = 156.9 m/s² |
//! | `max_acceleration_mps2` | 50 m/s² per axis | a feed-forward of 5 g, twice what the thrust limits (2.2 m g) can follow |
//! | `max_yaw_rad` | 1000 rad | keeps ψ's wrap exact in f32 (ulp(10³) ≈ 6·10⁻⁵ rad) |
//! | `max_servo_torque_nm` | 5 N·m | the XH430's present-current full scale (its 3.2 A current limit through the authors' fit, ≈ 4.7 N·m) |
//! | `max_arm_extension_m` | 1 m | ten times the arm's own reach; an unreachable pose inside it holds the arm (status `arm-held`) |
//! | `max_arm_angle_rad` | π | a rotation; inside it, unreachable poses hold the arm |

use crate::interface::{ActiveSet, Command, Measurements, Setpoint, StepError};
use crate::laws::decomposition::ThrustLimits;
use crate::scalar::{finite_probe, lit, Real};
use core::fmt;
use nalgebra::Vector3;

/// The physical envelope of accepted input (module doc: sources of the
/// defaults). Every bound is per axis on `|x|`, and must be finite and
/// positive ([`InputLimits::validate`]).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputLimits<T> {
    /// Smallest accepted time step, s (the largest is each controller's
    /// `max_dt_s`).
    pub min_dt_s: T,
    /// Position, measured and desired, world frame, m.
    pub max_position_m: T,
    /// Velocity, measured and desired, world frame, m/s.
    pub max_speed_mps: T,
    /// Body angular rate, rad/s (gyro full scale).
    pub max_angular_rate_radps: T,
    /// Accelerometer specific force, body frame, m/s² (full scale).
    pub max_specific_force_mps2: T,
    /// Desired acceleration (eq. 9's feed-forward), m/s².
    pub max_acceleration_mps2: T,
    /// Desired yaw, rad.
    pub max_yaw_rad: T,
    /// Reported servo load torques, N·m.
    pub max_servo_torque_nm: T,
    /// Desired arm extension `z_e`, m.
    pub max_arm_extension_m: T,
    /// Desired arm angles `θ_e`, `ψ_e`, rad.
    pub max_arm_angle_rad: T,
}

impl<T: Real> Default for InputLimits<T> {
    fn default() -> Self {
        Self::px4_class()
    }
}

/// An [`InputLimits`] bound that is not finite and positive, or a `min_dt`
/// above the controller's nominal step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InputLimitsError<T> {
    /// Which bound.
    pub field: &'static str,
    /// Its value.
    pub value: T,
}

impl<T: fmt::Display> fmt::Display for InputLimitsError<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "input_limits.{} = {} must be finite, positive and (for min_dt_s) at most the nominal step",
            self.field, self.value
        )
    }
}

impl<T: Real> InputLimits<T> {
    /// The defaults of the module doc: a Pixhawk 4 class vehicle under a
    /// PX4-rate outer loop.
    pub fn px4_class() -> Self {
        let l = lit::<T>;
        Self {
            min_dt_s: l(0.002),
            max_position_m: l(1.0e4),
            max_speed_mps: l(50.0),
            max_angular_rate_radps: l(35.0),
            max_specific_force_mps2: l(160.0),
            max_acceleration_mps2: l(50.0),
            max_yaw_rad: l(1.0e3),
            max_servo_torque_nm: l(5.0),
            max_arm_extension_m: l(1.0),
            max_arm_angle_rad: T::pi(),
        }
    }

    fn fields(&self) -> [(&'static str, T); 10] {
        [
            ("min_dt_s", self.min_dt_s),
            ("max_position_m", self.max_position_m),
            ("max_speed_mps", self.max_speed_mps),
            ("max_angular_rate_radps", self.max_angular_rate_radps),
            ("max_specific_force_mps2", self.max_specific_force_mps2),
            ("max_acceleration_mps2", self.max_acceleration_mps2),
            ("max_yaw_rad", self.max_yaw_rad),
            ("max_servo_torque_nm", self.max_servo_torque_nm),
            ("max_arm_extension_m", self.max_arm_extension_m),
            ("max_arm_angle_rad", self.max_arm_angle_rad),
        ]
    }

    /// Every bound finite and positive, and `min_dt_s <= nominal_dt_s`.
    pub fn validate(&self, nominal_dt_s: T) -> Result<(), InputLimitsError<T>> {
        for (field, value) in self.fields() {
            if !(value.is_finite() && value > T::zero()) {
                return Err(InputLimitsError { field, value });
            }
        }
        if !(self.min_dt_s <= nominal_dt_s) {
            return Err(InputLimitsError {
                field: "min_dt_s",
                value: self.min_dt_s,
            });
        }
        Ok(())
    }

    /// `min_dt <= dt <= max_dt` (so a subnormal, zero, negative or
    /// non-finite `dt` is refused).
    #[inline]
    pub fn check_dt(&self, dt: T, max_dt: T) -> Result<(), StepError<T>> {
        crate::interface::check_dt(dt, self.min_dt_s, max_dt)
    }

    /// The measurements inside the envelope. Finiteness is
    /// [`Measurements::validate`]'s (call it first); a NaN passes here.
    #[inline]
    pub fn check_measurements(&self, m: &Measurements<T>) -> Result<(), StepError<T>> {
        let st = &m.state;
        let mut ok = within(&st.position_world, self.max_position_m)
            & within(&st.velocity_world, self.max_speed_mps)
            & within(&st.angular_velocity_body, self.max_angular_rate_radps)
            & within(&m.specific_force_body, self.max_specific_force_mps2);
        if let Some(t) = &m.servo_torques_nm {
            ok &= within_slice(t, self.max_servo_torque_nm);
        }
        if ok {
            Ok(())
        } else {
            Err(self.first_measurement_out_of_range(m))
        }
    }

    #[cold]
    #[inline(never)]
    fn first_measurement_out_of_range(&self, m: &Measurements<T>) -> StepError<T> {
        let st = &m.state;
        let groups: [(&'static str, &[T], T); 4] = [
            (
                "state.position_world",
                st.position_world.as_slice(),
                self.max_position_m,
            ),
            (
                "state.velocity_world",
                st.velocity_world.as_slice(),
                self.max_speed_mps,
            ),
            (
                "state.angular_velocity_body",
                st.angular_velocity_body.as_slice(),
                self.max_angular_rate_radps,
            ),
            (
                "specific_force_body",
                m.specific_force_body.as_slice(),
                self.max_specific_force_mps2,
            ),
        ];
        for (field, values, limit) in groups {
            if let Some(e) = first_outside(field, values, limit) {
                return e;
            }
        }
        if let Some(t) = &m.servo_torques_nm {
            if let Some(e) = first_outside("servo_torques_nm", t, self.max_servo_torque_nm) {
                return e;
            }
        }
        // Unreachable when the fast check failed; reported, not panicked.
        StepError::NonFiniteOutput {
            field: "input_limits",
        }
    }

    /// Whether the setpoint lies inside the envelope (a NaN passes: PX4's
    /// "not controlled", which px4-cascade honours; the other controllers
    /// refuse it in [`Setpoint::check_finite`]).
    #[inline(always)]
    fn setpoint_within(&self, sp: &Setpoint<T>) -> bool {
        let mut ok = within(&sp.position_world, self.max_position_m)
            & within(&sp.velocity_world, self.max_speed_mps)
            & within(&sp.acceleration_world, self.max_acceleration_mps2)
            & !(sp.yaw.abs() > self.max_yaw_rad);
        if let Some(ee) = &sp.ee_desired {
            ok &= !(ee.z_e.abs() > self.max_arm_extension_m)
                & !(ee.theta_e.abs() > self.max_arm_angle_rad)
                & !(ee.psi_e.abs() > self.max_arm_angle_rad);
        }
        ok
    }

    /// The setpoint clamped into the envelope, and the bits of the fields
    /// that were (module doc). Inside it, the setpoint itself, bit for bit.
    /// Each axis is clamped to `±limit` on its own (the envelope is per
    /// axis); a yaw beyond `±max_yaw_rad` is wrapped into (−π, π], which
    /// keeps its heading (clamping it would not). A NaN stays NaN (PX4's
    /// "not controlled").
    #[inline]
    pub fn clamp_setpoint(&self, sp: &Setpoint<T>) -> (Setpoint<T>, ActiveSet) {
        if self.setpoint_within(sp) {
            (*sp, ActiveSet::default())
        } else {
            self.clamp_setpoint_outside(sp)
        }
    }

    #[cold]
    #[inline(never)]
    fn clamp_setpoint_outside(&self, sp: &Setpoint<T>) -> (Setpoint<T>, ActiveSet) {
        let mut active = ActiveSet::default();
        let mut out = *sp;
        let groups: [(&mut Vector3<T>, T, u16); 3] = [
            (
                &mut out.position_world,
                self.max_position_m,
                ActiveSet::SETPOINT_POSITION,
            ),
            (
                &mut out.velocity_world,
                self.max_speed_mps,
                ActiveSet::SETPOINT_VELOCITY,
            ),
            (
                &mut out.acceleration_world,
                self.max_acceleration_mps2,
                ActiveSet::SETPOINT_ACCELERATION,
            ),
        ];
        for (v, limit, bit) in groups {
            for x in v.iter_mut() {
                if clamp_into(x, limit) {
                    active.insert(bit);
                }
            }
        }
        if out.yaw.abs() > self.max_yaw_rad {
            // `%` is the exact remainder (fmod), so even a yaw of 1e300
            // lands in (−2π, 2π) before the wrap.
            out.yaw = crate::rotation::wrap_pi(out.yaw % T::two_pi());
            active.insert(ActiveSet::SETPOINT_YAW);
        }
        if let Some(ee) = &mut out.ee_desired {
            let mut arm = clamp_into(&mut ee.z_e, self.max_arm_extension_m);
            arm |= clamp_into(&mut ee.theta_e, self.max_arm_angle_rad);
            arm |= clamp_into(&mut ee.psi_e, self.max_arm_angle_rad);
            if arm {
                active.insert(ActiveSet::SETPOINT_ARM);
            }
        }
        (out, active)
    }

    /// The whole input check of a controller that gives NaN no meaning:
    /// `dt`, finiteness and unit quaternion, the measurement envelope, a
    /// finite setpoint, clamped into the envelope. Returns the attitude, the
    /// setpoint to fly and the bits of its clamped fields.
    #[inline(always)]
    pub fn check_input(
        &self,
        m: &Measurements<T>,
        sp: &Setpoint<T>,
        dt: T,
        max_dt: T,
    ) -> Result<(nalgebra::UnitQuaternion<T>, Setpoint<T>, ActiveSet), StepError<T>> {
        self.check_dt(dt, max_dt)?;
        let q = m.validate()?;
        self.check_measurements(m)?;
        sp.check_finite()?;
        let (sp, active) = self.clamp_setpoint(sp);
        Ok((q, sp, active))
    }
}

/// Clamps `x` into `[−limit, limit]` (NaN stays NaN); whether it moved.
#[inline]
fn clamp_into<T: Real>(x: &mut T, limit: T) -> bool {
    if *x > limit {
        *x = limit;
        true
    } else if *x < -limit {
        *x = -limit;
        true
    } else {
        false
    }
}

/// `!(|x| > limit)` for every entry (NaN passes: finiteness is checked
/// elsewhere), without a branch per entry.
#[inline(always)]
fn within<T: Real>(v: &Vector3<T>, limit: T) -> bool {
    within_slice(v.as_slice(), limit)
}

#[inline(always)]
fn within_slice<T: Real>(v: &[T], limit: T) -> bool {
    let mut ok = true;
    for &x in v {
        ok &= !(x.abs() > limit);
    }
    ok
}

fn first_outside<T: Real>(field: &'static str, values: &[T], limit: T) -> Option<StepError<T>> {
    values
        .iter()
        .find(|x| x.abs() > limit)
        .map(|&value| StepError::OutOfRange {
            field,
            value,
            limit,
        })
}

/// The physical range of a controller's commands: what
/// [`CommandLimits::check`] holds every accepted command to.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CommandLimits<T> {
    /// Thrust magnitude and tilt.
    pub thrust: ThrustLimits<T>,
    /// Servo angle range `[min, max]`, rad.
    pub servo_range_rad: (T, T),
    /// `(sin α_max, cos α_max)`, computed once.
    tilt_sin_cos: (T, T),
}

impl<T: Real> CommandLimits<T> {
    /// The limits of a controller with these thrust limits and servo range.
    pub fn new(thrust: ThrustLimits<T>, servo_range_rad: (T, T)) -> Self {
        Self {
            thrust,
            servo_range_rad,
            tilt_sin_cos: thrust.tilt_sin_cos(),
        }
    }

    /// `(sin α_max, cos α_max)`.
    #[inline]
    pub fn tilt_sin_cos(&self) -> (T, T) {
        self.tilt_sin_cos
    }

    /// The rounding a limit may be exceeded by: relative, a few thousand
    /// ulps of the float type (1e-12 in f64, 5e-4 in f32), far below any
    /// physical meaning and far above the few ulps the safe output's
    /// rescaling leaves.
    #[inline]
    pub fn tolerance() -> T {
        crate::scalar::limit_tolerance()
    }

    /// Holds `cmd` to the invariant of the module doc: every field finite,
    /// `λ_min <= λ <= λ_max` (and the thrust vector's norm equal to λ), the
    /// thrust vector's tilt and the attitude setpoint's roll and pitch at
    /// most `α_max`, servo angles in range, torque caps positive. Returns
    /// the first violation, naming the field and carrying its value.
    #[inline]
    pub fn check(&self, cmd: &Command<T>) -> Result<(), StepError<T>> {
        let probe = finite_probe(&[cmd.thrust_n, cmd.reference_yaw])
            + finite_probe(&cmd.attitude_rpy)
            + finite_probe(cmd.thrust_vector_world.as_slice())
            + finite_probe(cmd.reference_position_world.as_slice())
            + finite_probe(cmd.reference_velocity_world.as_slice())
            + finite_probe(cmd.force_estimate_world.as_slice())
            + finite_probe(cmd.torque_estimate_world.as_slice())
            + finite_probe(&[cmd.arm_pose.z_e, cmd.arm_pose.theta_e, cmd.arm_pose.psi_e])
            + finite_probe(&cmd.servo_angles_rad)
            + finite_probe(&cmd.torque_caps_nm);
        if probe != T::zero() {
            return Err(first_non_finite(cmd));
        }
        let tol = Self::tolerance();
        let one = T::one();
        let t = &self.thrust;
        let lam = cmd.thrust_n;
        let v = &cmd.thrust_vector_world;
        let (s, c) = self.tilt_sin_cos;
        let h2 = v.x * v.x + v.y * v.y;
        let n2 = h2 + v.z * v.z;
        let tilt_ok = v.z > T::zero() && h2 * c * c <= s * s * v.z * v.z * (one + tol);
        let norm_ok = (n2 - lam * lam).abs() <= lam * lam * tol;
        let rp_max = t.max_tilt_rad * (one + tol);
        let (lo, hi) = self.servo_range_rad;
        let span = (hi - lo).abs() * tol;
        let mut ok = lam >= t.min_thrust_n * (one - tol)
            && lam <= t.max_thrust_n * (one + tol)
            && tilt_ok
            && norm_ok
            && cmd.attitude_rpy[0].abs() <= rp_max
            && cmd.attitude_rpy[1].abs() <= rp_max;
        for i in 0..3 {
            ok &= cmd.servo_angles_rad[i] >= lo - span && cmd.servo_angles_rad[i] <= hi + span;
            ok &= cmd.torque_caps_nm[i] > T::zero();
        }
        if ok {
            Ok(())
        } else {
            Err(self.first_out_of_range(cmd, (s, c)))
        }
    }

    #[cold]
    #[inline(never)]
    fn first_out_of_range(&self, cmd: &Command<T>, (s, c): (T, T)) -> StepError<T> {
        let tol = Self::tolerance();
        let one = T::one();
        let t = &self.thrust;
        let lam = cmd.thrust_n;
        let bad = |field, value| StepError::UnsafeOutput { field, value };
        if !(lam >= t.min_thrust_n * (one - tol) && lam <= t.max_thrust_n * (one + tol)) {
            return bad("thrust_n", lam);
        }
        let v = &cmd.thrust_vector_world;
        let h2 = v.x * v.x + v.y * v.y;
        if !(v.z > T::zero() && h2 * c * c <= s * s * v.z * v.z * (one + tol)) {
            return bad("thrust_vector", h2.sqrt().atan2(v.z));
        }
        let n2 = h2 + v.z * v.z;
        if !((n2 - lam * lam).abs() <= lam * lam * tol) {
            return bad("thrust_vector", n2.sqrt());
        }
        for (i, field) in [(0, "attitude_rpy.roll"), (1, "attitude_rpy.pitch")] {
            if !(cmd.attitude_rpy[i].abs() <= t.max_tilt_rad * (one + tol)) {
                return bad(field, cmd.attitude_rpy[i]);
            }
        }
        let (lo, hi) = self.servo_range_rad;
        let span = (hi - lo).abs() * tol;
        for &a in &cmd.servo_angles_rad {
            if !(a >= lo - span && a <= hi + span) {
                return bad("servo_angles_rad", a);
            }
        }
        for &cap in &cmd.torque_caps_nm {
            if !(cap > T::zero()) {
                return bad("torque_caps_nm", cap);
            }
        }
        StepError::NonFiniteOutput { field: "command" }
    }
}

/// The first field of `cmd` (named as `apm step` prints it) that is not
/// finite, or `None` when all are: for writers that must never print a NaN
/// (JSON has none, and serde_json would print `null`).
#[cold]
#[inline(never)]
pub fn first_non_finite_field<T: Real>(cmd: &Command<T>) -> Option<&'static str> {
    let fields: [(&'static str, &[T]); 11] = [
        ("thrust_n", &[cmd.thrust_n]),
        ("attitude_rpy", &cmd.attitude_rpy),
        ("thrust_vector", cmd.thrust_vector_world.as_slice()),
        ("reference_p", cmd.reference_position_world.as_slice()),
        ("reference_v", cmd.reference_velocity_world.as_slice()),
        ("reference_yaw", &[cmd.reference_yaw]),
        ("force_estimate", cmd.force_estimate_world.as_slice()),
        ("torque_estimate", cmd.torque_estimate_world.as_slice()),
        (
            "arm_pose",
            &[cmd.arm_pose.z_e, cmd.arm_pose.theta_e, cmd.arm_pose.psi_e],
        ),
        ("servo_angles_rad", &cmd.servo_angles_rad),
        ("torque_caps_nm", &cmd.torque_caps_nm),
    ];
    fields
        .iter()
        .find(|(_, values)| values.iter().any(|v| !v.is_finite()))
        .map(|(field, _)| *field)
}

#[cold]
#[inline(never)]
fn first_non_finite<T: Real>(cmd: &Command<T>) -> StepError<T> {
    StepError::NonFiniteOutput {
        field: first_non_finite_field(cmd).unwrap_or("command"),
    }
}
