//! The geometric tracking controller on SE(3), as a baseline.
//!
//! Source: T. Lee, M. Leok and N. H. McClamroch, "Geometric tracking control
//! of a quadrotor UAV on SE(3)", 49th IEEE Conference on Decision and Control
//! (CDC), 2010, pp. 5420-5425 (section III, "Geometric tracking controls").
//! Written here from that description in this crate's conventions (world and
//! body z **up**; Lee et al. use z down, which flips the sign of the gravity
//! and thrust terms but not the law).
//!
//! # The law
//!
//! ```text
//! e_x = p − p_d,   e_v = v − v_d
//! F_d = −k_x e_x − k_v e_v + m g e3 + m a_d        (the desired force)
//! f   = F_d · R e3                                  (thrust along the *current* body z)
//! b3d = F_d / ‖F_d‖,   b1c = (cos ψ_d, sin ψ_d, 0)
//! b2d = b3d × b1c / ‖b3d × b1c‖,   b1d = b2d × b3d,   R_d = [b1d b2d b3d]
//! e_R = ½ (R_dᵀ R − Rᵀ R_d)^∨,   e_Ω = Ω − Rᵀ R_d Ω_d
//! M   = −k_R e_R − k_Ω e_Ω + Ω × JΩ − J (Ω̂ Rᵀ R_d Ω_d − Rᵀ R_d Ω̇_d)
//! ```
//!
//! # How it meets the shared inner loop
//!
//! The flight stack under every controller here takes a thrust and an
//! attitude setpoint (paper section IV-A, PX4's attitude loop), so the
//! command carries `λ = f` and the attitude setpoint `R_d` (as Z-Y-X angles);
//! Lee's moment `M` is computed and exposed ([`LeeSe3::attitude`]) for a
//! stack that takes torques, and drives the unit tests' rigid body. `R_d` is
//! Lee's construction (`b1d` the projection of the heading `b1c`), not the
//! paper's Z-Y-X decomposition: both share `b3d`, and differ in yaw by a
//! second-order amount when roll and pitch are both non-zero, so the
//! decomposition does not fit here and `R_d` is converted directly.
//! `Ω_d` is the finite difference of `R_d` over the step (zero at the first
//! step) and `Ω̇_d` is neglected (Lee et al. differentiate the reference
//! analytically; the setpoint here carries no jerk or snap).
//!
//! Where Lee et al. are silent (saturation): `F_d` is limited by the same
//! safe output as every controller (`ThrustLimits::limit`: tilt, magnitude,
//! minimum; straight down maps to the level minimum) before `b3d` is formed, and `f` is kept in `[λ_min, λ_max]`. The
//! command's thrust vector is `f b3d`, the vector the (thrust, attitude)
//! setpoint describes; the vehicle produces `f R e3` at this instant.
//!
//! # Defaults
//!
//! The vehicle and arm are the paper controller's (`PaperConfig::stiff`);
//! `k_x`, `k_v` are its eq. 9 gains (`K_p = diag(25, 25, 35)` N/m, `K_d =
//! diag(16, 16, 20)` N·s/m), so the translational bandwidth is the paper's.
//! Attitude: Lee et al. flew `k_R = 8.81`, `k_Ω = 2.54` on `J ≈ diag(0.082,
//! 0.085, 0.138)` kg·m² (`k_R/J ≈ 100 s⁻²`); here `k_R = 100 J`, `k_Ω = 20 J`
//! per axis (10 rad/s, critically damped) on the plant's assumed inertia
//! `J = diag(0.030, 0.060, 0.085)` kg·m².

use crate::common::{
    arm, arm_caps, command, command_limits, monitor, positive, spectral_radius_2x2,
    validate_vehicle, ConfigError, Reference,
};
use apm_core::envelope::FlightEnvelope;
use apm_core::interface::ActiveSet;
use apm_core::interface::Faults;
use apm_core::laws::decomposition::{Decomposed, ThrustLimits};
use apm_core::laws::manipulator::{ManipulatorCommand, ManipulatorConfig};
use apm_core::laws::position_pd::{PositionPd, PositionPdConfig};
use apm_core::monitor::{FaultMonitor, MonitorConfig};
use apm_core::paper::PaperConfig;
use apm_core::rotation::to_rpy;
use apm_core::safety::{CommandLimits, InputLimits};
use apm_core::scalar::{lit, Real};
use apm_core::{Command, Controller, Measurements, Setpoint, StepError};
use nalgebra::{Matrix3, Vector3};

/// The plant's assumed inertia, kg·m² (`apm_plant`), Lee's `J`.
pub const DEFAULT_INERTIA_KG_M2: [f64; 3] = [0.030, 0.060, 0.085];

/// Configuration of [`LeeSe3`]; TOML through serde, validated by
/// [`LeeSe3::new`]. Defaults: [`LeeSe3Config::default`].
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LeeSe3Config<T: Real> {
    /// Mass `m`, kg.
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
    /// `k_x` (as `kp`, N/m) and `k_v` (as `kd`, N·s/m), symmetric positive
    /// definite, sampled-stable at `nominal_dt_s`.
    pub position_pd: PositionPdConfig<T>,
    /// `k_R` per body axis, N·m/rad (> 0).
    pub attitude_gain: [T; 3],
    /// `k_Ω` per body axis, N·m·s/rad (> 0).
    pub rate_gain: [T; 3],
    /// Principal inertia `J` (body axes), kg·m² (> 0).
    pub inertia_kg_m2: [T; 3],
    /// The safe output's thrust and tilt limits.
    pub thrust: ThrustLimits<T>,
    /// The arm.
    pub manipulator: ManipulatorConfig<T>,
}

impl<T: Real> Default for LeeSe3Config<T> {
    /// The defaults of the module doc.
    fn default() -> Self {
        let paper = PaperConfig::<T>::stiff();
        let j = DEFAULT_INERTIA_KG_M2.map(lit::<T>);
        Self {
            mass_kg: paper.mass_kg,
            gravity_mps2: paper.gravity_mps2,
            nominal_dt_s: paper.nominal_dt_s,
            max_dt_s: paper.max_dt_s,
            input_limits: paper.input_limits,
            monitor: paper.monitor,
            envelope: paper.envelope,
            position_pd: paper.position_pd,
            attitude_gain: j.map(|x| x * lit(100.0)),
            rate_gain: j.map(|x| x * lit(20.0)),
            inertia_kg_m2: j,
            thrust: paper.thrust,
            manipulator: paper.manipulator,
        }
    }
}

impl<T: Real> LeeSe3Config<T> {
    /// The arm's torque caps: stiff 0.28 N·m or compliant 0.06 N·m.
    pub fn with_stiff_arm(mut self, stiff: bool) -> Self {
        self.manipulator.torque_cap_nm = arm_caps(stiff);
        self
    }
}

/// Lee's attitude law at one step (for logging and torque-level stacks).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LeeAttitude<T: Real> {
    /// `R_d`.
    pub desired_rotation: Matrix3<T>,
    /// `e_R`, rad (body frame).
    pub attitude_error: Vector3<T>,
    /// `Ω_d`, rad/s (desired frame), from the finite difference of `R_d`.
    pub desired_angular_velocity: Vector3<T>,
    /// `e_Ω`, rad/s (body frame).
    pub angular_velocity_error: Vector3<T>,
    /// Lee's moment `M`, N·m (body frame).
    pub moment_body: Vector3<T>,
    /// `f = F_d · R e3` before its clamp to the thrust limits, N.
    pub projected_thrust_n: T,
}

/// Everything a step advances; `Copy`, committed only on success.
#[derive(Clone, Copy, Debug, PartialEq)]
struct LeeState<T: Real> {
    previous_desired: Option<Matrix3<T>>,
    attitude: Option<LeeAttitude<T>>,
    arm: ManipulatorCommand<T>,
    monitor: FaultMonitor<T>,
}

/// Lee, Leok and McClamroch's geometric controller behind [`Controller`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LeeSe3<T: Real> {
    config: LeeSe3Config<T>,
    limits: CommandLimits<T>,
    pd: PositionPd<T>,
    initial: LeeState<T>,
    state: LeeState<T>,
}

/// `m^∨` of a skew-symmetric matrix: `(m₃₂, m₁₃, m₂₁)`.
#[inline]
pub fn vee<T: Real>(m: &Matrix3<T>) -> Vector3<T> {
    Vector3::new(m[(2, 1)], m[(0, 2)], m[(1, 0)])
}

/// Lee et al.'s attitude error `e_R = ½ (R_dᵀ R − Rᵀ R_d)^∨`; zero iff
/// `R = R_d` (within the half-turn), `sin θ · a` for `R = R_d exp(θ â)`.
#[inline]
pub fn attitude_error<T: Real>(rotation: &Matrix3<T>, desired: &Matrix3<T>) -> Vector3<T> {
    let m = desired.transpose() * rotation - rotation.transpose() * desired;
    vee(&m) * lit::<T>(0.5)
}

/// Lee et al.'s desired attitude from the desired body z `b3d` (unit) and
/// the yaw heading `b1c = (cos ψ, sin ψ, 0)`: `b2d ∝ b3d × b1c`,
/// `b1d = b2d × b3d`.
#[inline]
pub fn desired_rotation<T: Real>(b3d: &Vector3<T>, yaw: T) -> Matrix3<T> {
    let (s, c) = yaw.sin_cos();
    let b1c = Vector3::new(c, s, T::zero());
    let b2d = b3d.cross(&b1c).normalize();
    let b1d = b2d.cross(b3d);
    Matrix3::from_columns(&[b1d, b2d, *b3d])
}

impl<T: Real> LeeSe3<T> {
    /// Validates `config` and builds the controller.
    pub fn new(config: LeeSe3Config<T>) -> Result<Self, ConfigError<T>> {
        let c = &config;
        validate_vehicle(
            c.mass_kg,
            c.gravity_mps2,
            c.nominal_dt_s,
            c.max_dt_s,
            &c.thrust,
            &c.input_limits,
            &c.envelope,
        )?;
        let pd = PositionPd::new(&c.position_pd, c.mass_kg, c.gravity_mps2)
            .map_err(ConfigError::PositionPd)?;
        pd.check_rate(c.nominal_dt_s)
            .map_err(ConfigError::PositionPd)?;
        let h = c.nominal_dt_s;
        let two = lit::<T>(2.0);
        for i in 0..3 {
            let k = positive("attitude_gain", c.attitude_gain[i])?;
            let d = positive("rate_gain", c.rate_gain[i])?;
            let j = positive("inertia_kg_m2", c.inertia_kg_m2[i])?;
            // The ZOH double integrator J θ̈ = −k θ − d θ̇ held over one step.
            let rho = spectral_radius_2x2(
                T::one() - k * h * h / (two * j),
                h - d * h * h / (two * j),
                -k * h / j,
                T::one() - d * h / j,
            );
            if !rho.is_finite() || rho >= T::one() {
                return Err(ConfigError::UnstableLoop {
                    field: "attitude_gain/rate_gain",
                    spectral_radius: rho,
                });
            }
        }
        let state = LeeState {
            previous_desired: None,
            attitude: None,
            arm: arm(&c.manipulator)?,
            monitor: monitor(&c.monitor, &c.thrust)?,
        };
        Ok(Self {
            limits: command_limits(&config.thrust, &state.arm),
            config,
            pd,
            initial: state,
            state,
        })
    }

    /// The validated configuration.
    pub fn config(&self) -> &LeeSe3Config<T> {
        &self.config
    }

    /// Lee's attitude law at the last successful step (`None` before it).
    pub fn attitude(&self) -> Option<&LeeAttitude<T>> {
        self.state.attitude.as_ref()
    }
}

impl<T: Real> Controller<T> for LeeSe3<T> {
    fn step(
        &mut self,
        m: &Measurements<T>,
        sp: &Setpoint<T>,
        dt: T,
    ) -> Result<Command<T>, StepError<T>> {
        let c = &self.config;
        let (q, sp, mut input_active) = c.input_limits.check_input(m, sp, dt, c.max_dt_s)?;
        let sp = &sp;
        let mut next = self.state;
        let r = q.to_rotation_matrix().into_inner();
        // Lee's law reads no force: the monitor flags stale sensors only.
        let faults: Faults;
        (faults, next.monitor) = next
            .monitor
            .assess(m, &r, &Vector3::zeros(), c.gravity_mps2);

        // F_d = −k_x e_x − k_v e_v + m g e3 + m a_d (eq. 9's form).
        let (f_desired, approach_limited) = self.pd.thrust_vector_limited(
            &m.state.position_world,
            &m.state.velocity_world,
            &sp.position_world,
            &sp.velocity_world,
            &sp.acceleration_world,
        );
        if approach_limited {
            input_active.insert(ActiveSet::APPROACH_SPEED);
        }
        let (f_limited, mut active) = c.thrust.saturate(&f_desired);
        let b3d = f_limited / f_limited.norm();
        let rd = desired_rotation(&b3d, sp.yaw);

        // Thrust along the current body z.
        let projected = f_limited.dot(&(r * Vector3::z()));
        let mut thrust = projected;
        if thrust < c.thrust.min_thrust_n || !thrust.is_finite() {
            thrust = c.thrust.min_thrust_n;
            active.insert(ActiveSet::THRUST_MIN);
        }
        if thrust > c.thrust.max_thrust_n {
            thrust = c.thrust.max_thrust_n;
            active.insert(ActiveSet::THRUST_MAGNITUDE);
        }

        // Attitude law on SO(3).
        let e_r = attitude_error(&r, &rd);
        let omega_d = match next.previous_desired {
            Some(prev) => {
                vee(&(prev.transpose() * rd - rd.transpose() * prev)) * (lit::<T>(0.5) / dt)
            }
            None => Vector3::zeros(),
        };
        let omega = m.state.angular_velocity_body;
        let omega_d_body = r.transpose() * rd * omega_d;
        let e_omega = omega - omega_d_body;
        let j = Vector3::from(c.inertia_kg_m2);
        let kr = Vector3::from(c.attitude_gain);
        let kw = Vector3::from(c.rate_gain);
        let moment = -kr.component_mul(&e_r) - kw.component_mul(&e_omega)
            + omega.cross(&j.component_mul(&omega))
            - j.component_mul(&omega.cross(&omega_d_body));
        next.previous_desired = Some(rd);
        next.attitude = Some(LeeAttitude {
            desired_rotation: rd,
            attitude_error: e_r,
            desired_angular_velocity: omega_d,
            angular_velocity_error: e_omega,
            moment_body: moment,
            projected_thrust_n: projected,
        });

        // Lee's own setpoint (`R_d` converted directly, module doc).
        let setpoint = Decomposed {
            thrust_n: thrust,
            attitude_rpy: to_rpy(&rd),
            thrust_vector_world: b3d * thrust,
            active,
        };
        let cmd = command(
            &self.limits,
            &mut next.arm,
            sp,
            &setpoint,
            input_active,
            Reference::setpoint(sp),
            [Vector3::zeros(); 2],
            faults,
        )?;
        if !(moment.iter().all(|x| x.is_finite()) && omega_d.iter().all(|x| x.is_finite())) {
            return Err(StepError::NonFiniteOutput {
                field: "moment_body",
            });
        }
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
    use crate::test_plant::{uniform, PointMass, RigidBody};
    use apm_core::laws::decomposition::decompose;
    use apm_core::rng::Rng;
    use apm_core::rotation::from_rpy;
    use apm_core::Status;
    use nalgebra::{Quaternion, Rotation3, Unit};

    fn ctrl() -> LeeSe3<f64> {
        LeeSe3::new(LeeSe3Config::default()).unwrap()
    }

    fn random_rotation(rng: &mut Rng) -> Matrix3<f64> {
        let axis = Vector3::new(rng.normal(), rng.normal(), rng.normal());
        Rotation3::from_axis_angle(&Unit::new_normalize(axis), uniform(rng, -3.0, 3.0)).into_inner()
    }

    #[test]
    fn so3_attitude_error_is_zero_on_the_desired_attitude() {
        let mut rng = Rng::new(11);
        for _ in 0..1000 {
            let rd = random_rotation(&mut rng);
            assert!(attitude_error(&rd, &rd).norm() < 1e-15);
            // R = R_d exp(θ â) gives e_R = sin θ · a.
            let a = Unit::new_normalize(Vector3::new(rng.normal(), rng.normal(), rng.normal()));
            let theta = uniform(&mut rng, -1.5, 1.5);
            let r = rd * Rotation3::from_axis_angle(&a, theta).into_inner();
            let e = attitude_error(&r, &rd);
            assert!(
                (e - a.into_inner() * theta.sin()).norm() < 1e-12,
                "{e} vs {}",
                a.into_inner() * theta.sin()
            );
        }
    }

    #[test]
    fn at_the_desired_attitude_the_step_reports_zero_error_and_full_thrust() {
        let mut c = ctrl();
        let sp = Setpoint {
            position_world: Vector3::new(0.4, -0.2, 1.3),
            velocity_world: Vector3::new(0.3, 0.0, 0.0),
            acceleration_world: Vector3::new(0.0, 0.5, 0.0),
            yaw: 0.6,
            ee_desired: None,
        };
        let mut m = Measurements::at_rest(Vector3::new(0.0, 0.0, 1.0), 9.81);
        let first = c.step(&m, &sp, 0.01).unwrap();
        let rd = c.attitude().unwrap().desired_rotation;
        m.state.attitude = *nalgebra::UnitQuaternion::from_matrix(&rd).quaternion();
        let mut c2 = ctrl();
        let cmd = c2.step(&m, &sp, 0.01).unwrap();
        assert!(c2.attitude().unwrap().attitude_error.norm() < 1e-12);
        assert!((c2.attitude().unwrap().desired_rotation - rd).amax() < 1e-12);
        // Aligned: f = ‖F_d‖, and (λ, R_d) describe the commanded vector.
        assert!((cmd.thrust_n - cmd.thrust_vector_world.norm()).abs() < 1e-9);
        assert!(cmd.thrust_n > first.thrust_n);
        let [r, p, y] = cmd.attitude_rpy;
        assert!((from_rpy(r, p, y) - rd).amax() < 1e-12);
    }

    #[test]
    fn desired_rotation_has_the_desired_body_z_and_heading() {
        let mut rng = Rng::new(5);
        let limits = LeeSe3Config::<f64>::default().thrust;
        for _ in 0..1000 {
            // Inside the tilt limit, where the decomposition leaves Λ as it is.
            let lam = Vector3::new(
                uniform(&mut rng, -15.0, 15.0),
                uniform(&mut rng, -15.0, 15.0),
                uniform(&mut rng, 40.0, 60.0),
            );
            let yaw = uniform(&mut rng, -3.1, 3.1);
            let b3d = lam.normalize();
            let rd = desired_rotation(&b3d, yaw);
            assert!(
                (rd.transpose() * rd - Matrix3::identity()).amax() < 1e-12
                    && (rd.determinant() - 1.0).abs() < 1e-12
            );
            assert!((rd.column(2) - b3d).norm() < 1e-12);
            // b2d ⟂ b1c: b1d is the heading projected on the plane ⟂ b3d.
            assert!(
                rd.column(1)
                    .dot(&Vector3::new(yaw.cos(), yaw.sin(), 0.0))
                    .abs()
                    < 1e-12
            );
            // Same body z as the paper's decomposition (which differs in yaw only).
            let d = decompose(&lam, yaw, &limits).unwrap();
            let z =
                from_rpy(d.attitude_rpy[0], d.attitude_rpy[1], d.attitude_rpy[2]) * Vector3::z();
            assert!((z - b3d).norm() < 1e-12);
        }
    }

    #[test]
    fn thrust_is_the_desired_force_along_the_current_body_z() {
        let mut c = ctrl();
        let sp = Setpoint::hover(Vector3::new(0.0, 0.0, 1.0), 0.0);
        let mut m = Measurements::at_rest(Vector3::new(0.0, 0.0, 1.0), 9.81);
        m.state.attitude = *nalgebra::UnitQuaternion::from_euler_angles(0.3, 0.0, 0.0).quaternion();
        let cmd = c.step(&m, &sp, 0.01).unwrap();
        assert!((cmd.thrust_n - 3.53 * 9.81 * 0.3f64.cos()).abs() < 1e-9);
        // The attitude setpoint stays level: the desired body z is vertical.
        assert!(cmd.attitude_rpy[0].abs() < 1e-12 && cmd.attitude_rpy[1].abs() < 1e-12);
        let e = c.attitude().unwrap().attitude_error;
        assert!((e - Vector3::new(0.3f64.sin(), 0.0, 0.0)).norm() < 1e-12);
        assert!(c.attitude().unwrap().moment_body.x < 0.0);
    }

    fn circle(t: f64, radius: f64, w: f64) -> Setpoint<f64> {
        let (s, c) = (w * t).sin_cos();
        Setpoint {
            position_world: Vector3::new(radius * c, radius * s, 1.5),
            velocity_world: Vector3::new(-radius * w * s, radius * w * c, 0.0),
            acceleration_world: Vector3::new(-radius * w * w * c, -radius * w * w * s, 0.0),
            yaw: 0.0,
            ee_desired: None,
        }
    }

    #[test]
    fn tracks_a_circle_with_bounded_error_under_its_own_attitude_law() {
        let cfg = LeeSe3Config::<f64>::default();
        let mut c = ctrl();
        let mut body = RigidBody::new(Vector3::new(1.2, -0.1, 1.4), cfg.inertia_kg_m2);
        let (radius, w, dt) = (1.0, 1.0, 0.01);
        let mut worst = 0.0f64;
        for k in 0..3000 {
            let t = k as f64 * dt;
            let sp = circle(t, radius, w);
            let cmd = c.step(&body.measurements(), &sp, dt).unwrap();
            let moment = c.attitude().unwrap().moment_body;
            body.apply(cmd.thrust_n, &moment, dt);
            if t > 8.0 {
                worst =
                    worst.max((body.position - circle(t + dt, radius, w).position_world).norm());
            }
        }
        assert!(
            worst < 0.005,
            "worst tracking error after the transient {worst} m"
        );
    }

    #[test]
    fn tracks_a_circle_closely_through_an_ideal_inner_loop() {
        let mut c = ctrl();
        let mut plant = PointMass::new(Vector3::new(1.0, 0.0, 1.5));
        let (radius, w, dt) = (1.0, 1.0, 0.01);
        plant.velocity = Vector3::new(0.0, radius * w, 0.0);
        let mut worst = 0.0f64;
        for k in 0..2000 {
            let t = k as f64 * dt;
            let cmd = c
                .step(&plant.measurements(), &circle(t, radius, w), dt)
                .unwrap();
            plant.apply(&cmd, dt);
            worst = worst.max((plant.position - circle(t + dt, radius, w).position_world).norm());
        }
        assert!(worst < 0.002, "worst tracking error {worst} m");
    }

    #[test]
    fn saturates_to_the_safe_output() {
        let mut c = ctrl();
        let m = Measurements::at_rest(Vector3::zeros(), 9.81);
        // Far above and sideways: tilt and magnitude limited, never NaN.
        let cmd = c
            .step(
                &m,
                &Setpoint::hover(Vector3::new(-40.0, 30.0, 90.0), 0.0),
                0.01,
            )
            .unwrap();
        assert_eq!(cmd.status, Status::Saturated);
        let lam = cmd.thrust_vector_world;
        assert!(lam.xy().norm().atan2(lam.z) <= 0.6 + 1e-9);
        // Far below: the desired force points down; minimum thrust, level-ish.
        let cmd = c
            .step(
                &m,
                &Setpoint::hover(Vector3::new(0.0, 0.0, -90.0), 0.0),
                0.01,
            )
            .unwrap();
        assert!(cmd.active.contains(ActiveSet::THRUST_MIN));
        assert!(cmd.thrust_n >= 0.1 * 3.53 * 9.81 - 1e-9);
    }

    #[test]
    fn bad_input_leaves_the_state_untouched() {
        let mut c = ctrl();
        let m = Measurements::at_rest(Vector3::new(0.2, 0.0, 1.0), 9.81);
        let sp = Setpoint::hover(Vector3::new(0.0, 0.0, 1.0), 0.1);
        c.step(&m, &sp, 0.01).unwrap();
        let before = c;
        let mut bad = m;
        bad.state.angular_velocity_body.z = f64::INFINITY;
        assert!(matches!(
            c.step(&bad, &sp, 0.01),
            Err(StepError::NonFinite { .. })
        ));
        let mut bad = m;
        bad.state.attitude = Quaternion::new(1.0, 0.2, 0.0, 0.0);
        assert!(matches!(
            c.step(&bad, &sp, 0.01),
            Err(StepError::NonUnitQuaternion { .. })
        ));
        let mut bad_sp = sp;
        bad_sp.position_world.x = f64::NAN;
        assert!(c.step(&m, &bad_sp, 0.01).is_err());
        assert!(matches!(
            c.step(&m, &sp, 0.0),
            Err(StepError::TimeStep { .. })
        ));
        assert_eq!(c, before);
        c.reset();
        assert_eq!(c, ctrl());
    }

    #[test]
    fn config_round_trips_through_toml_and_errors_carry_the_value() {
        let cfg = LeeSe3Config::<f64>::default();
        let text = toml::to_string(&cfg).unwrap();
        let back: LeeSe3Config<f64> = toml::from_str(&text).unwrap();
        assert_eq!(back, cfg);
        assert!(
            toml::from_str::<LeeSe3Config<f64>>(&text.replace("rate_gain", "rate_gains")).is_err()
        );
        let mut bad = cfg;
        bad.inertia_kg_m2[1] = 0.0;
        assert_eq!(
            LeeSe3::new(bad).err(),
            Some(ConfigError::NotPositive {
                field: "inertia_kg_m2",
                value: 0.0
            })
        );
        let mut bad = cfg;
        bad.attitude_gain = [1e4; 3];
        assert!(matches!(
            LeeSe3::new(bad).err(),
            Some(ConfigError::UnstableLoop { .. })
        ));
        let mut bad = cfg;
        bad.position_pd.kp[0][0] = -1.0;
        assert!(matches!(
            LeeSe3::new(bad).err(),
            Some(ConfigError::PositionPd(_))
        ));
    }
}
