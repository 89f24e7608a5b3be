//! Explicit force control along a contact normal, as a baseline: the usual
//! peer for sustained-contact tasks such as sensor placement.
//!
//! Source: the explicit force-control loop with a PI on the force error and
//! velocity damping (B. Siciliano and L. Villani, *Robot Force Control*,
//! Kluwer, 1999, ch. 3, "Direct force control"), in the hybrid
//! position/force split of M. H. Raibert and J. J. Craig, "Hybrid
//! position/force control of manipulators", ASME J. Dyn. Sys. Meas. Control
//! 103(2), 1981: force-controlled along the contact normal, position-controlled
//! on the other axes. Written here for the underactuated base, whose control
//! input is the thrust vector.
//!
//! # The law
//!
//! With `n` the configured contact normal (unit, world frame, pointing from
//! the vehicle into the surface), f̃_e the accelerometer force estimate of the
//! paper (section IV-A-2, [`ForceEstimator`]) and `f_c = −f̃_e · n` the force
//! the vehicle presses with:
//!
//! ```text
//! Λ_pd = m a_d + m g e3 − K_d ė − K_p e                        (eq. 9)
//! outside contact:  Λ = Λ_pd                                   (approach)
//! in contact:       Λ = (I − n nᵀ) Λ_pd
//!                     + n [ m g (e3·n) + F_d + k_p (F_d − f_c) + I_f − (nᵀ K_d n)(v·n) ]
//!                   I_f ← clamp(I_f + k_i (F_d − f_c) dt, ±I_max)
//! ```
//!
//! i.e. PD on the tangential axes and, along `n`, the set force as
//! feed-forward, a PI on the force error, and velocity damping.
//!
//! Contact detection has hysteresis on `f_c`: it enters above `contact_on_n`
//! and leaves below `contact_off_n`; and it needs the speed along `n` at most
//! `contact_max_speed_mps` (entering and staying): a surface stops the
//! vehicle, while the air drag of a fast move reads as a pressing force too
//! (the accelerometer estimate sees every external force), and a force loop
//! that took it for contact would press against the air for ever, flying
//! off along `n` (it did: 13 m off the goal in the `moves` scenario's
//! lab-plant descents). Entering initialises `I_f` so that the
//! normal thrust is continuous (bumpless transfer, clamped); leaving clears
//! it. Anti-windup: `|I_f| <= I_max`, and `I_f` is frozen at a step whose
//! thrust the decomposition limited (conditional integration).
//!
//! Stability of the force loop is checked at construction on the
//! quasi-static rigid-wall model (the wall returns the commanded normal thrust
//! one step later, seen through the estimator's low-pass α):
//! `[f_c, I_f]⁺ = [[1 − α(1 + k_p), α], [−k_i dt, 1]] [f_c, I_f] + …`.
//!
//! # Defaults
//!
//! The vehicle, arm, eq. 9 gains and estimator α (0.1) are the paper
//! controller's (`PaperConfig::stiff`). Normal `+x` (the wall scenario's
//! vertical wall), set force 3 N, enter/leave contact at 1.0/0.5 N,
//! `k_p = 0.5`, `k_i = 2.0 /s`, `I_max = 5 N` (assumptions: the paper flies
//! no force controller).

use crate::common::{
    arm, arm_caps, command, command_limits, decompose_or_err, in_range, monitor, positive,
    spectral_radius_2x2, validate_vehicle, ConfigError, Reference,
};
use apm_core::envelope::FlightEnvelope;
use apm_core::interface::ActiveSet;
use apm_core::interface::Faults;
use apm_core::laws::decomposition::ThrustLimits;
use apm_core::laws::force_estimator::{contact_torque, ForceEstimator};
use apm_core::laws::manipulator::{ManipulatorCommand, ManipulatorConfig};
use apm_core::laws::position_pd::{PositionPd, PositionPdConfig};
use apm_core::monitor::{FaultMonitor, MonitorConfig};
use apm_core::paper::PaperConfig;
use apm_core::safety::{CommandLimits, InputLimits};
use apm_core::scalar::{lit, Real};
use apm_core::{Command, Controller, Measurements, Setpoint, StepError};
use nalgebra::Vector3;

/// Configuration of [`ForcePi`]; TOML through serde, validated by
/// [`ForcePi::new`]. Defaults: [`ForcePiConfig::default`].
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForcePiConfig<T: Real> {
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
    /// Eq. 9 gains `K_p`, `K_d` (approach, and tangential in contact).
    pub position_pd: PositionPdConfig<T>,
    /// Limits of the decomposition's safe output.
    pub thrust: ThrustLimits<T>,
    /// Low-pass smoothing factor α of the force estimate, per step, in
    /// `(0, 1]`.
    pub force_estimator_alpha: T,
    /// Contact normal `n`, world frame, from the vehicle into the surface
    /// (normalised at construction; finite and non-zero).
    pub contact_normal_world: [T; 3],
    /// Set force `F_d` pressed along `n`, N.
    pub set_force_n: T,
    /// Enter contact when `f_c` exceeds this, N.
    pub contact_on_n: T,
    /// Leave contact when `f_c` drops below this, N (`0 <= off < on < F_d`).
    pub contact_off_n: T,
    /// The largest speed along `n` at which a pressing force counts as
    /// contact, m/s (> 0): a surface stops the vehicle, air does not
    /// (module doc, "Contact detection"); defaults when missing.
    #[serde(default = "default_contact_max_speed")]
    pub contact_max_speed_mps: T,
    /// Proportional gain on the force error, N/N (`>= 0`).
    pub force_kp: T,
    /// Integral gain on the force error, 1/s (`>= 0`).
    pub force_ki: T,
    /// Bound on the force integral `|I_f|`, N (> 0).
    pub force_integral_limit_n: T,
    /// The arm.
    pub manipulator: ManipulatorConfig<T>,
}

/// [`ForcePiConfig::contact_max_speed_mps`]'s default, 0.5 m/s (configs
/// written before it existed load with it).
fn default_contact_max_speed<T: Real>() -> T {
    lit(0.5)
}

impl<T: Real> Default for ForcePiConfig<T> {
    /// The defaults of the module doc.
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
            position_pd: paper.position_pd,
            thrust: paper.thrust,
            force_estimator_alpha: paper.force_estimator_alpha,
            contact_normal_world: [l(1.0), l(0.0), l(0.0)],
            set_force_n: l(3.0),
            contact_on_n: l(1.0),
            contact_off_n: l(0.5),
            contact_max_speed_mps: default_contact_max_speed(),
            force_kp: l(0.5),
            force_ki: l(2.0),
            force_integral_limit_n: l(5.0),
            manipulator: paper.manipulator,
        }
    }
}

impl<T: Real> ForcePiConfig<T> {
    /// The arm's torque caps: stiff 0.28 N·m or compliant 0.06 N·m.
    pub fn with_stiff_arm(mut self, stiff: bool) -> Self {
        self.manipulator.torque_cap_nm = arm_caps(stiff);
        self
    }
}

/// Everything a step advances; `Copy`, committed only on success.
#[derive(Clone, Copy, Debug, PartialEq)]
struct ForceState<T: Real> {
    estimator: ForceEstimator<T>,
    in_contact: bool,
    integral_n: T,
    normal_force_n: T,
    last_thrust_n: T,
    last_thrust_vector: Vector3<T>,
    arm: ManipulatorCommand<T>,
    monitor: FaultMonitor<T>,
}

/// Explicit force control along a contact normal behind [`Controller`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForcePi<T: Real> {
    config: ForcePiConfig<T>,
    limits: CommandLimits<T>,
    pd: PositionPd<T>,
    normal: Vector3<T>,
    initial: ForceState<T>,
    state: ForceState<T>,
}

impl<T: Real> ForcePi<T> {
    /// Validates `config` (module doc) and builds the controller, out of
    /// contact.
    pub fn new(config: ForcePiConfig<T>) -> Result<Self, ConfigError<T>> {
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
        positive("force_estimator_alpha", c.force_estimator_alpha)?;
        in_range(
            "force_estimator_alpha",
            c.force_estimator_alpha,
            T::zero(),
            T::one(),
        )?;
        let n = Vector3::from(c.contact_normal_world);
        let norm = n.norm();
        if !(norm.is_finite() && norm > T::zero()) {
            return Err(ConfigError::ContactNormal { norm });
        }
        let normal = n / norm;
        positive("set_force_n", c.set_force_n)?;
        positive("contact_max_speed_mps", c.contact_max_speed_mps)?;
        let (off, on, f) = (c.contact_off_n, c.contact_on_n, c.set_force_n);
        if !(off >= T::zero() && off < on && on < f) {
            return Err(ConfigError::Hysteresis {
                off,
                on,
                set_force: f,
            });
        }
        let big = T::max_value().unwrap_or(T::one());
        in_range("force_kp", c.force_kp, T::zero(), big)?;
        in_range("force_ki", c.force_ki, T::zero(), big)?;
        positive("force_integral_limit_n", c.force_integral_limit_n)?;
        let a = c.force_estimator_alpha;
        let rho = spectral_radius_2x2(
            T::one() - a * (T::one() + c.force_kp),
            a,
            -c.force_ki * c.nominal_dt_s,
            T::one(),
        );
        let marginal = c.force_ki == T::zero() && a * (T::one() + c.force_kp) < lit(2.0);
        if !(rho < T::one() || marginal) {
            return Err(ConfigError::UnstableLoop {
                field: "force_kp/force_ki",
                spectral_radius: rho,
            });
        }
        let state = ForceState {
            estimator: ForceEstimator::new(c.force_estimator_alpha, c.mass_kg),
            in_contact: false,
            integral_n: T::zero(),
            normal_force_n: T::zero(),
            last_thrust_n: c.mass_kg * c.gravity_mps2,
            last_thrust_vector: Vector3::z() * (c.mass_kg * c.gravity_mps2),
            arm: arm(&c.manipulator)?,
            monitor: monitor(&c.monitor, &c.thrust)?,
        };
        Ok(Self {
            limits: command_limits(&config.thrust, &state.arm),
            config,
            pd,
            normal,
            initial: state,
            state,
        })
    }

    /// The validated configuration.
    pub fn config(&self) -> &ForcePiConfig<T> {
        &self.config
    }

    /// The unit contact normal `n`.
    pub fn normal(&self) -> Vector3<T> {
        self.normal
    }

    /// Whether the last step was in contact.
    pub fn in_contact(&self) -> bool {
        self.state.in_contact
    }

    /// The pressing force `f_c = −f̃_e · n` at the last step, N.
    pub fn normal_force_n(&self) -> T {
        self.state.normal_force_n
    }

    /// The force integral `I_f`, N.
    pub fn integral_n(&self) -> T {
        self.state.integral_n
    }
}

impl<T: Real> Controller<T> for ForcePi<T> {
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
        let n = self.normal;
        let p = m.state.position_world;
        let v = m.state.velocity_world;

        // The paper's force estimate, and the force pressed along n.
        let raw = next
            .estimator
            .raw(&r, &m.specific_force_body, next.last_thrust_n);
        let faults: Faults;
        (faults, next.monitor) = next.monitor.assess(m, &r, &raw, c.gravity_mps2);
        // A sample the monitor distrusts is not fed to the filter.
        if !faults.holds_force() {
            let filtered = next.estimator.filter(&raw);
            next.estimator.commit(&filtered);
        }
        let force = next.estimator.estimate_world();
        let f_c = -force.dot(&n);
        next.normal_force_n = f_c;
        let err = c.set_force_n - f_c;
        let kd_n = (self.pd.kd() * n).dot(&n);
        let v_n = v.dot(&n);
        let gravity_n = c.mass_kg * c.gravity_mps2 * n.z;

        // Contact detection with hysteresis.
        let was_in_contact = next.in_contact;
        // Moving along n faster than a contact allows: no surface is there,
        // whatever the estimate (drag at speed reads as a pressing force).
        let free = v_n.abs() > c.contact_max_speed_mps;
        if !was_in_contact && f_c > c.contact_on_n && !free {
            next.in_contact = true;
            // Bumpless: keep the normal thrust of the previous step.
            let i0 = next.last_thrust_vector.dot(&n) - gravity_n - c.set_force_n - c.force_kp * err
                + kd_n * v_n;
            next.integral_n = i0
                .max(-c.force_integral_limit_n)
                .min(c.force_integral_limit_n);
        } else if was_in_contact && (f_c < c.contact_off_n || free) {
            next.in_contact = false;
            next.integral_n = T::zero();
        }

        let (lam_pd, approach_limited) = self.pd.thrust_vector_limited(
            &p,
            &v,
            &sp.position_world,
            &sp.velocity_world,
            &sp.acceleration_world,
        );
        if approach_limited {
            input_active.insert(ActiveSet::APPROACH_SPEED);
        }
        let (lam, reference_position, reference_velocity) = if next.in_contact {
            let normal_thrust =
                gravity_n + c.set_force_n + c.force_kp * err + next.integral_n - kd_n * v_n;
            let lam = lam_pd - n * lam_pd.dot(&n) + n * normal_thrust;
            // Along n the law tracks force, not position: report the measured.
            let rp = sp.position_world - n * (sp.position_world - p).dot(&n);
            let rv = sp.velocity_world - n * (sp.velocity_world - v).dot(&n);
            (lam, rp, rv)
        } else {
            (lam_pd, sp.position_world, sp.velocity_world)
        };

        let d = decompose_or_err(&lam, sp.yaw, &c.thrust)?;
        if next.in_contact && d.active.is_empty() {
            let i = next.integral_n + c.force_ki * err * dt;
            next.integral_n = i
                .max(-c.force_integral_limit_n)
                .min(c.force_integral_limit_n);
        }

        let arm_prev = next.arm.last_pose();
        let g = next.arm.geometry();
        let lever_body = g.mount_position_body()
            + g.mount_rotation_body() * g.tip_position_manipulator(&arm_prev);
        let torque = contact_torque(&r, &lever_body, &force);
        let reference = Reference {
            position_world: reference_position,
            velocity_world: reference_velocity,
            yaw: sp.yaw,
        };
        let cmd = command(
            &self.limits,
            &mut next.arm,
            sp,
            &d,
            input_active,
            reference,
            [force, torque],
            faults,
        )?;
        if !next.integral_n.is_finite() {
            return Err(StepError::NonFiniteOutput {
                field: "force integral",
            });
        }
        next.last_thrust_n = d.thrust_n;
        next.last_thrust_vector = d.thrust_vector_world;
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
    use crate::test_plant::{PointMass, Wall};
    use apm_core::Status;
    use nalgebra::Quaternion;

    fn ctrl() -> ForcePi<f64> {
        ForcePi::new(ForcePiConfig::default()).unwrap()
    }

    fn wall_at(x: f64, stiffness: f64) -> Wall {
        Wall {
            normal: Vector3::x(),
            offset_m: x,
            stiffness_n_per_m: stiffness,
            damping_n_s_per_m: 20.0,
        }
    }

    /// Approach a wall at x = 0.5 with the setpoint 0.3 m behind it.
    fn run_wall(c: &mut ForcePi<f64>, stiffness: f64, steps: usize) -> (PointMass, Vec<f64>) {
        let mut plant = PointMass::new(Vector3::new(0.0, 0.0, 1.0));
        plant.wall = Some(wall_at(0.5, stiffness));
        let sp = Setpoint::hover(Vector3::new(0.8, 0.0, 1.0), 0.0);
        let mut pressed = Vec::with_capacity(steps);
        for _ in 0..steps {
            let cmd = c.step(&plant.measurements(), &sp, 0.01).unwrap();
            plant.apply(&cmd, 0.01);
            pressed.push(-plant.wall_force().x);
        }
        (plant, pressed)
    }

    #[test]
    fn contact_force_converges_to_the_set_force_on_a_wall() {
        for stiffness in [500.0, 3000.0, 20000.0] {
            let mut c = ctrl();
            let (plant, pressed) = run_wall(&mut c, stiffness, 1500);
            assert!(c.in_contact(), "k_w {stiffness}: never detected contact");
            let last = pressed[pressed.len() - 1];
            assert!(
                (last - 3.0).abs() < 0.02,
                "k_w {stiffness}: pressing {last} N"
            );
            assert!(
                (c.normal_force_n() - 3.0).abs() < 0.02,
                "estimate {}",
                c.normal_force_n()
            );
            // Position-controlled on the other axes.
            assert!(plant.position.y.abs() < 1e-6 && (plant.position.z - 1.0).abs() < 1e-3);
        }
    }

    #[test]
    fn outside_contact_it_is_the_eq9_pd() {
        let cfg = ForcePiConfig::<f64>::default();
        let pd = PositionPd::new(&cfg.position_pd, cfg.mass_kg, cfg.gravity_mps2).unwrap();
        let mut c = ctrl();
        let mut m = Measurements::at_rest(Vector3::new(0.2, -0.1, 0.9), 9.81);
        m.state.velocity_world = Vector3::new(0.1, 0.3, -0.2);
        let sp = Setpoint::hover(Vector3::new(0.0, 0.0, 1.0), 0.2);
        let cmd = c.step(&m, &sp, 0.01).unwrap();
        let lam = pd.thrust_vector(
            &m.state.position_world,
            &m.state.velocity_world,
            &sp.position_world,
            &Vector3::zeros(),
            &Vector3::zeros(),
        );
        assert!((cmd.thrust_vector_world - lam).norm() < 1e-12);
        assert!(!c.in_contact());
        assert_eq!(cmd.reference_position_world, sp.position_world);
        assert_eq!(cmd.status, Status::Nominal);
    }

    /// Accelerometer reading of a level base pressed by `pressing` N along
    /// +x, under the thrust it was last commanded.
    fn pressed(c: &ForcePi<f64>, pressing: f64) -> Measurements<f64> {
        let mut m = Measurements::at_rest(Vector3::new(0.5, 0.0, 1.0), 9.81);
        let thrust = Vector3::z() * c.state.last_thrust_n;
        m.specific_force_body = (thrust + Vector3::new(-pressing, 0.0, 0.0)) / c.config.mass_kg;
        m
    }

    #[test]
    fn contact_detection_has_hysteresis() {
        let cfg = ForcePiConfig::<f64> {
            force_estimator_alpha: 1.0,
            ..Default::default()
        };
        let mut c = ForcePi::new(cfg).unwrap();
        let sp = Setpoint::hover(Vector3::new(0.5, 0.0, 1.0), 0.0);
        for (f, expect) in [
            (0.9, false),
            (1.1, true),
            (0.7, true),
            (0.55, true),
            (0.45, false),
            (0.9, false),
            (1.2, true),
        ] {
            let m = pressed(&c, f);
            c.step(&m, &sp, 0.01).unwrap();
            assert_eq!(c.in_contact(), expect, "at {f} N");
            assert!((c.normal_force_n() - f).abs() < 1e-9);
        }
    }

    #[test]
    fn entering_contact_is_bumpless_and_the_integral_stays_bounded() {
        let cfg = ForcePiConfig::<f64> {
            force_estimator_alpha: 1.0,
            ..Default::default()
        };
        let mut c = ForcePi::new(cfg).unwrap();
        // Setpoint behind the wall: the PD presses; then contact is seen.
        let sp = Setpoint::hover(Vector3::new(0.7, 0.0, 1.0), 0.0);
        let m = pressed(&c, 0.0);
        let before = c.step(&m, &sp, 0.01).unwrap();
        let m = pressed(&c, 1.5);
        let after = c.step(&m, &sp, 0.01).unwrap();
        assert!(c.in_contact());
        assert!((after.thrust_vector_world.x - before.thrust_vector_world.x).abs() < 1e-9);
        // A surface that never pushes back enough (the force is stuck at
        // 1.5 N): the integral saturates at its bound, never beyond.
        for _ in 0..5000 {
            let m = pressed(&c, 1.5);
            c.step(&m, &sp, 0.01).unwrap();
            assert!(c.integral_n().abs() <= 5.0 + 1e-12);
        }
        assert!((c.integral_n() - 5.0).abs() < 1e-12);
        // Leaving contact clears it.
        let m = pressed(&c, 0.0);
        c.step(&m, &sp, 0.01).unwrap();
        assert!(!c.in_contact() && c.integral_n() == 0.0);
    }

    #[test]
    fn bad_input_leaves_the_state_untouched() {
        let mut c = ctrl();
        run_wall(&mut c, 3000.0, 400);
        assert!(c.in_contact());
        let before = c;
        let m = pressed(&c, 3.0);
        let sp = Setpoint::hover(Vector3::new(0.8, 0.0, 1.0), 0.0);
        let mut bad = m;
        bad.specific_force_body.x = f64::NAN;
        assert!(matches!(
            c.step(&bad, &sp, 0.01),
            Err(StepError::NonFinite { .. })
        ));
        let mut bad = m;
        bad.state.attitude = Quaternion::new(0.0, 0.0, 0.0, 0.0);
        assert!(matches!(
            c.step(&bad, &sp, 0.01),
            Err(StepError::NonUnitQuaternion { .. })
        ));
        assert!(c.step(&m, &sp, 0.5).is_err());
        let mut bad_sp = sp;
        bad_sp.yaw = f64::NAN;
        assert!(c.step(&m, &bad_sp, 0.01).is_err());
        assert_eq!(c, before);
        c.reset();
        assert_eq!(c, ctrl());
    }

    #[test]
    fn config_round_trips_through_toml_and_errors_carry_the_value() {
        let cfg = ForcePiConfig::<f64>::default().with_stiff_arm(true);
        let text = toml::to_string(&cfg).unwrap();
        let back: ForcePiConfig<f64> = toml::from_str(&text).unwrap();
        assert_eq!(back, cfg);
        assert!(toml::from_str::<ForcePiConfig<f64>>(&format!("extra = true\n{text}")).is_err());
        let mut bad = cfg;
        bad.contact_normal_world = [0.0; 3];
        assert_eq!(
            ForcePi::new(bad).err(),
            Some(ConfigError::ContactNormal { norm: 0.0 })
        );
        let mut bad = cfg;
        bad.contact_off_n = 1.5;
        assert_eq!(
            ForcePi::new(bad).err(),
            Some(ConfigError::Hysteresis {
                off: 1.5,
                on: 1.0,
                set_force: 3.0
            })
        );
        let mut bad = cfg;
        bad.force_kp = 25.0;
        assert!(matches!(
            ForcePi::new(bad).err(),
            Some(ConfigError::UnstableLoop { .. })
        ));
        let mut bad = cfg;
        bad.force_estimator_alpha = 0.0;
        assert_eq!(
            ForcePi::new(bad).err(),
            Some(ConfigError::NotPositive {
                field: "force_estimator_alpha",
                value: 0.0
            })
        );
        // An angled wall's normal is normalised.
        let mut angled = cfg;
        angled.contact_normal_world = [2.0, 0.5, 0.0];
        let c = ForcePi::new(angled).unwrap();
        assert!((c.normal().norm() - 1.0).abs() < 1e-15);
    }
}
