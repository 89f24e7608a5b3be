//! The whole plant: base, rotors, inner loop, sensors, arm, contact and
//! disturbances, advanced one inner step (1 kHz by default) at a time.
//!
//! One inner step from `t = k dt`:
//!
//! 0. faults: an armed [`Fault`] that starts or ends at `t` changes the
//!    models it acts on ([`super::fault`]);
//! 1. arm: the pose from FK of the servo angles (warm-started Newton), the
//!    tool tip in the world by eq. 1;
//! 2. contact: the force on the tip from every plane ([`super::contact`]);
//! 3. servos: each steps towards its goal angle under its torque cap against
//!    the load `τ = J⁻ᵀ F` of the tip force at the present pose;
//! 4. flight controller: gyro sample, PX4-style attitude and rate loop
//!    ([`super::attitude`]), saturating mixer and rotor lag
//!    ([`super::quadrotor`]);
//! 5. base: RK4 on eqs. 5-7 with `f_e` = tip force + string force and
//!    `τ_e = (p_tip − p_B) × f_tip` (eq. 8) + disturbance torque;
//!    then the crash check of the new state ([`super::crash`], latched);
//! 6. sensors at `t + dt`: accelerometer sample, motion capture (each
//!    corrupted by an armed fault that acts at `t`).
//!
//! The arm is quasi-static for the base (paper section III-C): it adds no
//! inertia, its weight is part of the total mass, and the tip force reaches
//! the base unchanged (whether the servos or their end stops carry it).
//! Gravity loads on the light links are neglected (assumption).
//!
//! The same holds for a tool plate's aligning moment: the plate turns the
//! platform against the servos (the moment's `(θ_e, ψ_e)` work reaches them
//! through `J⁻ᵀ` like the tip force), and the whole moment reaches the base,
//! also while a capped servo is back-driven. The servo's output inertia is
//! almost all the motor rotor reflected through the 353.5:1 gear (see
//! [`super::servo::ServoParams::xh430`]), whose own angular momentum is
//! 353.5 times smaller than that of the reflected figure: the torque that
//! turns the output shaft is reacted by the gear train on the housing, which
//! is the base. What the torque caps decide is how far the plate turns the
//! arm, hence, once it sits flush, how large the moment it keeps is: with a
//! flush plate the moment settles at what the capped servos hold (k_r φ
//! against their `(θ_e, ψ_e)` torques), well below the plate's own tipping
//! limit for the compliant caps.

use super::attitude::{AttitudeController, AttitudeGains};
use super::contact::{ContactForce, ContactState, Plane};
use super::crash::{Crash, CrashCause, CrashCheck, CrashLimits};
use super::disturbance::{Disturbance, ForcePoint};
use super::fault::{Fault, FaultError, FaultKind};
use super::quadrotor::{MixerSaturation, Quadrotor, QuadrotorError, QuadrotorParams};
use super::realism::{LabEffects, LabParams, LabState, Realism};
use super::rigid_body::{BodyInput, RigidBody, RigidBodyState};
use super::sensors::{
    Accelerometer, AccelerometerParams, Gyroscope, MocapParams, MocapSample, MotionCapture,
    SensorError,
};
use super::servo::{Servo, ServoParams};
use apm_core::interface::{BaseState, Measurements};
use apm_core::kinematics::{ArmPose, Geometry, Preset};
use apm_core::rng::Rng;
use apm_core::rotation::quaternion_from_rpy;
use apm_core::scalar::{lit, Real};
use apm_core::vehicle::{Vehicle, VehicleDescription};
use nalgebra::{Matrix3, UnitQuaternion, Vector3};

/// Most contact planes a plant holds.
pub const MAX_PLANES: usize = 4;

/// Everything that defines a plant. [`PlantConfig::paper`] gives the paper's
/// mass with the documented assumptions for everything else;
/// [`PlantConfig::for_vehicle`] the plant of any described vehicle
/// ([`super::vehicle`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlantConfig<T: Real> {
    /// Mass properties (eqs. 5, 6).
    pub body: RigidBody<T>,
    /// Rotors and allocation (eq. 7).
    pub rotors: QuadrotorParams<T>,
    /// Inner attitude/rate loop.
    pub attitude: AttitudeGains<T>,
    /// The three servos (their own end stops at the geometry's servo range).
    pub servo: ServoParams<T>,
    /// The arm's mechanical stops in pose space.
    pub arm_stops: ArmStops<T>,
    /// Arm geometry and mounting (eqs. 1, 2).
    pub geometry: Geometry<T>,
    /// Accelerometer.
    pub accelerometer: AccelerometerParams<T>,
    /// Gyroscope white noise, rad/s.
    pub gyro_noise_std: T,
    /// Motion capture.
    pub mocap: MocapParams<T>,
    /// What counts as a crash (body geometry, tilt, ground, box).
    pub crash: CrashLimits<T>,
    /// Inner-loop (and IMU) rate, Hz.
    pub inner_rate_hz: T,
    /// Seed of every random stream.
    pub seed: u64,
    /// The lab's imperfections ([`super::realism`]); `None`: the ideal
    /// plant.
    pub lab: Option<LabEffects<T>>,
    /// The vehicle this was built for: the paper's ([`Self::paper`]) or the
    /// one given to [`Self::for_vehicle`]. [`Self::with_realism`] sizes the
    /// lab's imperfections to it ([`LabParams::for_vehicle`]); changing
    /// the other fields does not change it.
    pub vehicle: VehicleDescription<T>,
}

impl<T: Real> PlantConfig<T> {
    /// The paper's vehicle (3.53 kg) with the assumed inertia, rotors, PX4
    /// gains, XH430 servos, default arm geometry, sensor noise and latency
    /// (gyro noise off, see [`Gyroscope`]), the assumed crash geometry
    /// ([`CrashLimits::assumed`]: no ground, a ±1 km box), a 1 kHz inner
    /// loop, seed `seed`.
    pub fn paper(seed: u64) -> Self {
        Self {
            body: RigidBody::paper(),
            rotors: QuadrotorParams::assumed(),
            attitude: AttitudeGains::assumed(),
            servo: ServoParams::xh430(),
            arm_stops: ArmStops::assumed(),
            geometry: Geometry::preset(Preset::Default),
            accelerometer: AccelerometerParams::assumed(),
            gyro_noise_std: lit(Gyroscope::<T>::ASSUMED_NOISE_STD),
            mocap: MocapParams::assumed(),
            crash: CrashLimits::assumed(),
            inner_rate_hz: lit(1000.0),
            seed,
            lab: None,
            vehicle: Vehicle::Paper.description(),
        }
    }

    /// This configuration under `realism`: unchanged for
    /// [`Realism::Ideal`]; for [`Realism::Lab`], the imperfections of
    /// [`LabParams::cited`] sized to [`Self::vehicle`]
    /// ([`LabParams::for_vehicle`]: the cited figures themselves on the
    /// paper's vehicle) drawn from the seed ([`Self::with_lab`]).
    pub fn with_realism(self, realism: Realism) -> Self {
        match realism {
            Realism::Ideal => self,
            Realism::Lab => {
                let params = LabParams::for_vehicle(&self.vehicle);
                self.with_lab(params)
            }
        }
    }

    /// This configuration with the lab's imperfections of magnitudes
    /// `params`, drawn from the seed: the true mass off by the drawn error
    /// (the controllers keep their own), the accelerometer's vibration added
    /// in quadrature to its noise, the gyro's noise set, the rest acting in
    /// [`Plant::step`]. `params` are taken as they are (absolute figures);
    /// [`LabParams::for_vehicle`] gives the cited ones sized to a vehicle.
    pub fn with_lab(mut self, params: LabParams<T>) -> Self {
        let effects = LabEffects::draw(params, self.seed);
        let body = self.body;
        if let Ok(b) = RigidBody::new(
            body.mass() + effects.mass_error_kg,
            body.gravity(),
            *body.inertia(),
        ) {
            self.body = b;
        }
        let n = self.accelerometer.noise_std;
        let v = params.accel_vibration_std_mps2;
        self.accelerometer.noise_std = (n * n + v * v).sqrt();
        self.gyro_noise_std = params.gyro_noise_std_radps;
        self.lab = Some(effects);
        self
    }

    /// The same with noise-free, latency-free sensors (the accelerometer
    /// keeps its range: a range is not noise).
    pub fn ideal_sensors(mut self) -> Self {
        let full_scale = self.accelerometer.full_scale_mps2;
        self.accelerometer = AccelerometerParams::ideal();
        self.accelerometer.full_scale_mps2 = full_scale;
        self.gyro_noise_std = T::zero();
        self.mocap = MocapParams::ideal();
        self
    }
}

/// The arm's mechanical limits in pose space (linkage collisions and the
/// spherical joint's range, paper section III-B), as stiff spring-dampers
/// on `(z_e, θ_e, ψ_e)` whose generalised force reaches the servos through
/// `J⁻ᵀ`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmStops<T: Real> {
    /// Extension range, m.
    pub z_range_m: (T, T),
    /// Largest |θ_e| and |ψ_e|, rad.
    pub tilt_max_rad: T,
    /// Stiffness on z_e, N/m.
    pub z_stiffness: T,
    /// Damping on z_e, N·s/m.
    pub z_damping: T,
    /// Stiffness on θ_e, ψ_e, N·m/rad.
    pub tilt_stiffness: T,
    /// Damping on θ_e, ψ_e, N·m·s/rad.
    pub tilt_damping: T,
}

impl<T: Real> ArmStops<T> {
    /// Assumed: just outside the paper's box (0.13 ≤ z_e ≤ 0.22 m,
    /// |θ_e|, |ψ_e| ≤ π/4): z_e in [0.12, 0.23] m, tilt ≤ π/4 + 0.05 rad;
    /// 5000 N/m, 50 N·s/m, 5 N·m/rad, 0.05 N·m·s/rad.
    pub fn assumed() -> Self {
        Self {
            z_range_m: (lit(0.12), lit(0.23)),
            tilt_max_rad: T::frac_pi_4() + lit(0.05),
            z_stiffness: lit(5000.0),
            z_damping: lit(50.0),
            tilt_stiffness: lit(5.0),
            tilt_damping: lit(0.05),
        }
    }

    /// The generalised stop force on `(z_e, θ_e, ψ_e)` at `pose` moving at
    /// `rate` (zero inside the limits).
    pub fn force(&self, pose: &ArmPose<T>, rate: &Vector3<T>) -> Vector3<T> {
        let one = |q: T, lo: T, hi: T, k: T, c: T, v: T| {
            if q < lo {
                k * (lo - q) - c * v.min(T::zero())
            } else if q > hi {
                k * (hi - q) - c * v.max(T::zero())
            } else {
                T::zero()
            }
        };
        let t = self.tilt_max_rad;
        Vector3::new(
            one(
                pose.z_e,
                self.z_range_m.0,
                self.z_range_m.1,
                self.z_stiffness,
                self.z_damping,
                rate.x,
            ),
            one(
                pose.theta_e,
                -t,
                t,
                self.tilt_stiffness,
                self.tilt_damping,
                rate.y,
            ),
            one(
                pose.psi_e,
                -t,
                t,
                self.tilt_stiffness,
                self.tilt_damping,
                rate.z,
            ),
        )
    }
}

/// Why a plant could not be built or configured.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PlantError {
    /// Rotor figures.
    Rotors(QuadrotorError),
    /// Sensor figures.
    Sensors(SensorError),
    /// A named figure is invalid.
    Parameter(&'static str),
    /// The arm pose has no servo angles (IK failed) or the stops do not.
    ArmPose,
    /// All [`MAX_PLANES`] plane slots are taken.
    TooManyPlanes,
}

impl core::fmt::Display for PlantError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            PlantError::Rotors(e) => write!(f, "{e}"),
            PlantError::Sensors(e) => write!(f, "{e}"),
            PlantError::Parameter(p) => write!(f, "plant parameter {p} is not valid"),
            PlantError::ArmPose => write!(f, "arm pose is not reachable"),
            PlantError::TooManyPlanes => write!(f, "at most {MAX_PLANES} contact planes"),
        }
    }
}

impl From<QuadrotorError> for PlantError {
    fn from(e: QuadrotorError) -> Self {
        PlantError::Rotors(e)
    }
}

impl From<SensorError> for PlantError {
    fn from(e: SensorError) -> Self {
        PlantError::Sensors(e)
    }
}

/// What the inner loop and the servos receive from the outer controller
/// (paper section IV: `[λ ψ_d θ_d φ_d]` to the flight stack, angles and
/// torque caps to the servos).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InnerCommand<T: Real> {
    /// Thrust λ, N.
    pub thrust_n: T,
    /// Attitude setpoint.
    pub attitude: UnitQuaternion<T>,
    /// Servo goal angles, rad.
    pub servo_angles_rad: [T; 3],
    /// Servo torque caps, N·m.
    pub torque_caps_nm: [T; 3],
}

impl<T: Real> InnerCommand<T> {
    /// From thrust, Z-Y-X attitude setpoint (φ, θ, ψ), servo goals and caps.
    pub fn new(
        thrust_n: T,
        attitude_rpy: [T; 3],
        servo_angles_rad: [T; 3],
        torque_caps_nm: [T; 3],
    ) -> Self {
        Self {
            thrust_n,
            attitude: quaternion_from_rpy(&attitude_rpy),
            servo_angles_rad,
            torque_caps_nm,
        }
    }
}

/// The last exact FK and its inverse Jacobian, for first-order updates.
#[derive(Clone, Copy, Debug, PartialEq)]
struct FkLinear<T: Real> {
    angles: [T; 3],
    pose: ArmPose<T>,
    tip: Vector3<T>,
    j_inv: Matrix3<T>,
}

/// Contact bookkeeping of one plane slot.
#[derive(Clone, Copy, Debug, PartialEq)]
struct PlaneSlot<T: Real> {
    plane: Plane<T>,
    state: ContactState<T>,
    last: ContactForce<T>,
}

/// Diagnostics counters of a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PlantDiagnostics {
    /// Inner steps at which FK failed (the previous pose was kept).
    pub fk_failures: u64,
    /// Inner steps at which the torque map refused the pose (the previous
    /// load torques were kept).
    pub torque_map_failures: u64,
    /// Inner steps at which the mixer saturated.
    pub mixer_saturations: u64,
    /// FK solves (run only when the servos moved and the pose is needed).
    pub fk_solves: u64,
    /// Rebuilds of the cached torque map.
    pub torque_map_builds: u64,
}

/// The plant. Build with [`Plant::new`], place with [`Plant::reset_hover`],
/// advance with [`Plant::step`], read the controller's inputs with
/// [`Plant::measurements`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plant<T: Real> {
    config: PlantConfig<T>,
    dt: T,
    step: u64,
    state: RigidBodyState<T>,
    quad: Quadrotor<T>,
    attitude: AttitudeController<T>,
    servos: [Servo<T>; 3],
    arm_pose: ArmPose<T>,
    arm_fresh: bool,
    tip_manipulator: Vector3<T>,
    tip_manipulator_step: Option<u64>,
    previous_pose: ArmPose<T>,
    tool_axis_world: Vector3<T>,
    contact_moment_world: Vector3<T>,
    mount_origin: Vector3<T>,
    mount_rotation: Matrix3<T>,
    fk_angles: [T; 3],
    torque_map: Option<(ArmPose<T>, Matrix3<T>)>,
    /// Per-pose cache: tool axis z_E in M, tip Jacobian, (sin, cos) θ_e.
    arm_cache: (Vector3<T>, Matrix3<T>, (T, T)),
    fk_linear: Option<FkLinear<T>>,
    tip_world: Vector3<T>,
    tip_velocity_world: Vector3<T>,
    reach_m: T,
    planes: [Option<PlaneSlot<T>>; MAX_PLANES],
    disturbance: Disturbance<T>,
    accelerometer: Accelerometer<T>,
    gyro: Gyroscope<T>,
    mocap: MotionCapture<T>,
    last_gyro: Vector3<T>,
    initial_sample: MocapSample<T>,
    tip_force_world: Vector3<T>,
    external_force_world: Vector3<T>,
    external_torque_world: Vector3<T>,
    last_rotor_commands: [T; 4],
    last_saturation: MixerSaturation,
    torque_over_cap_max: T,
    caps: [T; 3],
    diagnostics: PlantDiagnostics,
    crash: Option<Crash<T>>,
    crash_check: CrashCheck<T>,
    faults: FaultState<T>,
    /// The lab's imperfections in time (`None`: the ideal plant).
    lab: Option<LabState<T>>,
    /// The tip in `M` at the workspace centre (the arm's nominal CoM).
    tip_nominal_manipulator: Vector3<T>,
}

/// The armed fault and what it took out of the world while it acts.
#[derive(Clone, Copy, Debug, PartialEq)]
struct FaultState<T: Real> {
    fault: Option<Fault<T>>,
    /// Whether it acted at the last inner step.
    on: bool,
    /// A plane taken out by [`FaultKind::ContactLoss`].
    removed_plane: Option<PlaneSlot<T>>,
    /// The pull-off force taken by [`FaultKind::MagnetRelease`].
    removed_magnet_n: Option<T>,
    /// The accelerometer mean last handed to the controller.
    accel_out: Vector3<T>,
    /// The reading an [`FaultKind::AccelStuck`] repeats.
    accel_frozen: Option<Vector3<T>>,
    /// The position a [`FaultKind::MocapFrozen`] repeats.
    position_frozen: Option<Vector3<T>>,
    /// Dead-reckoned attitude: the last fix turned by the gyro since
    /// (kept only while a dropout is armed).
    dr_attitude: UnitQuaternion<T>,
    /// Capture step of the fix `dr_attitude` started from.
    dr_fix_step: Option<u64>,
}

impl<T: Real> FaultState<T> {
    fn new() -> Self {
        Self {
            fault: None,
            on: false,
            removed_plane: None,
            removed_magnet_n: None,
            accel_out: Vector3::zeros(),
            accel_frozen: None,
            position_frozen: None,
            dr_attitude: UnitQuaternion::identity(),
            dr_fix_step: None,
        }
    }

    fn kind(&self) -> Option<FaultKind<T>> {
        self.fault.map(|f| f.kind)
    }
}

impl<T: Real> Plant<T> {
    /// Validates `config` and builds a plant hovering level at the origin
    /// with the arm at the workspace centre.
    pub fn new(config: PlantConfig<T>) -> Result<Self, PlantError> {
        let rate = config.inner_rate_hz;
        if !(rate.is_finite() && rate > T::zero()) {
            return Err(PlantError::Parameter("inner_rate_hz"));
        }
        if !config.attitude.is_valid() {
            return Err(PlantError::Parameter("attitude"));
        }
        if !config.servo.is_valid() {
            return Err(PlantError::Parameter("servo"));
        }
        if !config.crash.is_valid() {
            return Err(PlantError::Parameter("crash"));
        }
        if !(config.gyro_noise_std.is_finite() && config.gyro_noise_std >= T::zero()) {
            return Err(PlantError::Parameter("gyro_noise_std"));
        }
        if config.lab.is_some_and(|l| !l.is_valid()) {
            return Err(PlantError::Parameter("lab"));
        }
        let a = &config.accelerometer;
        if !(a.noise_std.is_finite()
            && a.noise_std >= T::zero()
            && a.bias_body.iter().all(|v| v.is_finite())
            && a.full_scale_mps2.is_finite()
            && a.full_scale_mps2 > T::zero())
        {
            return Err(PlantError::Parameter("accelerometer"));
        }
        let dt = T::one() / rate;
        let body = config.body;
        let mg = body.mass() * body.gravity();
        let quad = Quadrotor::new(config.rotors, mg)?;
        let mocap = MotionCapture::new(config.mocap, dt, Rng::stream(config.seed, 3))?;
        // The servos' own end stops at the geometry's servo range.
        let g = &config.geometry;
        let (lo, hi) = g.servo_range_rad();
        let mut servo_params = [config.servo; 3];
        for p in servo_params.iter_mut() {
            p.angle_min = lo;
            p.angle_max = hi;
        }
        // |tip| <= |C_i| + l + L + r + tool (triangle inequality), plus margin.
        let reach_m = g.b() + g.l() + g.big_l() + g.r() + g.tool_length() + lit(0.02);
        let centre = ArmPose::workspace_centre();
        let ik = g.inverse(&centre).map_err(|_| PlantError::ArmPose)?;
        let servos = [
            Servo::new(servo_params[0], ik.servo_angles_rad[0]),
            Servo::new(servo_params[1], ik.servo_angles_rad[1]),
            Servo::new(servo_params[2], ik.servo_angles_rad[2]),
        ];
        let state = RigidBodyState::at_rest(Vector3::zeros());
        let mut plant = Self {
            config,
            dt,
            step: 0,
            state,
            quad,
            attitude: AttitudeController::new(config.attitude, *body.inertia()),
            servos,
            arm_pose: centre,
            arm_fresh: true,
            tip_manipulator: g.tip_position_manipulator(&centre),
            tip_manipulator_step: None,
            previous_pose: centre,
            tool_axis_world: Vector3::x(),
            contact_moment_world: Vector3::zeros(),
            mount_origin: Vector3::zeros(),
            mount_rotation: Matrix3::identity(),
            fk_angles: ik.servo_angles_rad,
            torque_map: None,
            arm_cache: Self::arm_cache_of(&config.geometry, &centre),
            fk_linear: None,
            tip_world: Vector3::zeros(),
            tip_velocity_world: Vector3::zeros(),
            reach_m,
            planes: [None; MAX_PLANES],
            disturbance: Disturbance::none(),
            accelerometer: Accelerometer::new(config.accelerometer, Rng::stream(config.seed, 1)),
            gyro: Gyroscope::new(config.gyro_noise_std, Rng::stream(config.seed, 2)),
            mocap,
            last_gyro: Vector3::zeros(),
            initial_sample: MocapSample {
                position_world: state.position_world,
                velocity_world: state.velocity_world,
                attitude: state.attitude,
                captured_step: 0,
            },
            tip_force_world: Vector3::zeros(),
            external_force_world: Vector3::zeros(),
            external_torque_world: Vector3::zeros(),
            last_rotor_commands: [mg / lit(4.0); 4],
            last_saturation: MixerSaturation::default(),
            torque_over_cap_max: lit(-1e300),
            caps: [lit(0.28); 3],
            diagnostics: PlantDiagnostics::default(),
            crash: None,
            crash_check: CrashCheck::new(&config.crash, &config.rotors),
            faults: FaultState::new(),
            lab: config
                .lab
                .map(|l| LabState::new(l, config.seed, ik.servo_angles_rad)),
            tip_nominal_manipulator: g.tip_position_manipulator(&centre),
        };
        plant.reset_hover(Vector3::zeros(), T::zero(), &centre)?;
        Ok(plant)
    }

    /// Puts the base at rest, level at `position_world` with yaw `yaw`, the
    /// rotors at hover speed, the arm at `arm_pose` (servos at its IK angles),
    /// time at 0, integrators and sensors cleared (the random streams keep
    /// going), no contact memory. The mocap and IMU start with the exact
    /// state.
    pub fn reset_hover(
        &mut self,
        position_world: Vector3<T>,
        yaw: T,
        arm_pose: &ArmPose<T>,
    ) -> Result<(), PlantError> {
        if !(position_world.iter().all(|v| v.is_finite()) && yaw.is_finite()) {
            return Err(PlantError::Parameter("position_world/yaw"));
        }
        let ik = self
            .config
            .geometry
            .inverse(arm_pose)
            .map_err(|_| PlantError::ArmPose)?;
        self.restore_fault_effects();
        self.step = 0;
        self.state = RigidBodyState {
            position_world,
            velocity_world: Vector3::zeros(),
            attitude: quaternion_from_rpy(&[T::zero(), T::zero(), yaw]),
            angular_velocity_body: Vector3::zeros(),
        };
        let mg = self.config.body.mass() * self.config.body.gravity();
        self.quad.set_hover(mg);
        self.last_rotor_commands = [mg / lit(4.0); 4];
        self.attitude.reset();
        for i in 0..3 {
            self.servos[i].set_angle(ik.servo_angles_rad[i]);
        }
        if let Some(lab) = &mut self.lab {
            lab.reset(ik.servo_angles_rad);
        }
        self.arm_pose = *arm_pose;
        self.arm_fresh = true;
        self.fk_angles = ik.servo_angles_rad;
        self.torque_map = None;
        self.arm_cache = Self::arm_cache_of(&self.config.geometry, arm_pose);
        self.fk_linear = None;
        self.tip_manipulator = self.config.geometry.tip_position_manipulator(arm_pose);
        self.tip_manipulator_step = None;
        self.update_tip_world();
        self.tip_velocity_world = Vector3::zeros();
        for slot in self.planes.iter_mut().flatten() {
            slot.state = ContactState::default();
            slot.last = ContactForce::none();
        }
        self.tip_force_world = Vector3::zeros();
        self.external_force_world = Vector3::zeros();
        self.external_torque_world = Vector3::zeros();
        self.mocap.clear();
        // Seed the sensors with the exact initial state.
        let g = self.config.body.gravity();
        let _ = self.accelerometer.take_mean();
        self.accelerometer
            .accumulate(&Vector3::new(T::zero(), T::zero(), g));
        self.last_gyro = self.gyro.sample(&Vector3::zeros());
        self.mocap.step(0, &self.state);
        self.initial_sample = MocapSample {
            position_world: self.state.position_world,
            velocity_world: self.state.velocity_world,
            attitude: self.state.attitude,
            captured_step: 0,
        };
        self.torque_over_cap_max = lit(-1e300);
        self.diagnostics = PlantDiagnostics::default();
        self.faults.accel_out = Vector3::new(T::zero(), T::zero(), g);
        self.crash = None;
        self.check_crash(true);
        Ok(())
    }

    /// Inner step length, s.
    pub fn dt(&self) -> T {
        self.dt
    }

    /// Inner steps taken since the last reset.
    pub fn step_index(&self) -> u64 {
        self.step
    }

    /// Simulated time since the last reset, s.
    pub fn time_s(&self) -> T {
        lit::<T>(self.step as f64) * self.dt
    }

    /// The configuration.
    pub fn config(&self) -> &PlantConfig<T> {
        &self.config
    }

    /// The true state of the base.
    pub fn state(&self) -> &RigidBodyState<T> {
        &self.state
    }

    /// Overwrites the true state of the base (tests, scenario set-up).
    pub fn set_state(&mut self, state: RigidBodyState<T>) {
        if state.is_finite() {
            self.state = state;
            self.update_tip_world();
        }
    }

    /// Replaces the disturbances.
    pub fn set_disturbance(&mut self, disturbance: Disturbance<T>) {
        self.disturbance = disturbance;
    }

    /// The disturbances.
    pub fn disturbance(&self) -> &Disturbance<T> {
        &self.disturbance
    }

    /// Adds a contact plane; returns its slot.
    pub fn add_plane(&mut self, plane: Plane<T>) -> Result<usize, PlantError> {
        for (i, slot) in self.planes.iter_mut().enumerate() {
            if slot.is_none() {
                *slot = Some(PlaneSlot {
                    plane,
                    state: ContactState::default(),
                    last: ContactForce::none(),
                });
                return Ok(i);
            }
        }
        Err(PlantError::TooManyPlanes)
    }

    /// Removes every contact plane.
    pub fn clear_planes(&mut self) {
        self.planes = [None; MAX_PLANES];
    }

    /// The plane in slot `i` with its contact memory and last result.
    pub fn plane(&self, i: usize) -> Option<(&Plane<T>, &ContactState<T>, &ContactForce<T>)> {
        self.planes
            .get(i)
            .and_then(|s| s.as_ref())
            .map(|s| (&s.plane, &s.state, &s.last))
    }

    /// Mutable access to the plane in slot `i` (e.g. to change its magnet).
    pub fn plane_mut(&mut self, i: usize) -> Option<&mut Plane<T>> {
        self.planes
            .get_mut(i)
            .and_then(|s| s.as_mut())
            .map(|s| &mut s.plane)
    }

    /// The servos.
    pub fn servos(&self) -> &[Servo<T>; 3] {
        &self.servos
    }

    /// Servo angles, rad.
    pub fn servo_angles_rad(&self) -> [T; 3] {
        [
            self.servos[0].angle(),
            self.servos[1].angle(),
            self.servos[2].angle(),
        ]
    }

    /// Servo motor torques of the last step (present current), N·m.
    pub fn servo_motor_torques_nm(&self) -> [T; 3] {
        [
            self.servos[0].motor_torque(),
            self.servos[1].motor_torque(),
            self.servos[2].motor_torque(),
        ]
    }

    /// Servo load torques (tip force through `J⁻ᵀ`) of the last step, N·m.
    pub fn servo_load_torques_nm(&self) -> [T; 3] {
        [
            self.servos[0].load_torque(),
            self.servos[1].load_torque(),
            self.servos[2].load_torque(),
        ]
    }

    /// Torque caps of the last step, N·m.
    pub fn torque_caps_nm(&self) -> [T; 3] {
        self.caps
    }

    /// Largest `|τ_motor| − cap` over the servos and the inner steps since
    /// the last call, N·m (≤ 0 when the caps held); resets the maximum.
    pub fn take_torque_over_cap_max(&mut self) -> T {
        let m = self.torque_over_cap_max;
        self.torque_over_cap_max = lit(-1e300);
        m
    }

    /// The arm pose (FK of the servo angles; refreshed here if stale).
    pub fn arm_pose(&mut self) -> ArmPose<T> {
        self.refresh_arm();
        self.arm_pose
    }

    /// The tool tip in the world (eq. 1), refreshed here if stale.
    pub fn tip_world(&mut self) -> Vector3<T> {
        self.refresh_arm();
        self.tip_world
    }

    /// Velocity of the tool tip of the last step, world, m/s.
    pub fn tip_velocity_world(&self) -> Vector3<T> {
        self.tip_velocity_world
    }

    /// Force on the tool tip from all planes at the last step, world, N.
    pub fn tip_force_world(&self) -> Vector3<T> {
        self.tip_force_world
    }

    /// Aligning moment of a tool plate at the last step, world, N·m.
    pub fn contact_moment_world(&self) -> Vector3<T> {
        self.contact_moment_world
    }

    /// Total external force on the base at the last step (`f_e`), world, N.
    pub fn external_force_world(&self) -> Vector3<T> {
        self.external_force_world
    }

    /// Total external torque about the CoM at the last step (`τ_e`), world,
    /// N·m.
    pub fn external_torque_world(&self) -> Vector3<T> {
        self.external_torque_world
    }

    /// Whether the tip touched any plane at the last step.
    pub fn in_contact(&self) -> bool {
        self.planes.iter().flatten().any(|s| s.last.in_contact)
    }

    /// Whether a magnetic tip holds on any plane.
    pub fn magnet_attached(&self) -> bool {
        self.planes.iter().flatten().any(|s| s.state.attached)
    }

    /// Per-rotor thrusts, N.
    pub fn rotor_thrusts_n(&self) -> [T; 4] {
        self.quad.rotor_thrusts()
    }

    /// Per-rotor thrust commands of the last step (after the mixer), N.
    pub fn rotor_commands_n(&self) -> [T; 4] {
        self.last_rotor_commands
    }

    /// Which mixer limits were hit at the last step.
    pub fn mixer_saturation(&self) -> MixerSaturation {
        self.last_saturation
    }

    /// The rotors.
    pub fn quadrotor(&self) -> &Quadrotor<T> {
        &self.quad
    }

    /// Counters of failures kept quiet during the run.
    pub fn diagnostics(&self) -> PlantDiagnostics {
        self.diagnostics
    }

    /// The first crash since the last reset ([`super::crash`]), if any. The
    /// plant keeps integrating after it (the state is then the physics of
    /// a vehicle that would be in pieces); [`super::ClosedLoop`] ends the run
    /// at the inner step that crashed.
    pub fn crash(&self) -> Option<Crash<T>> {
        self.crash
    }

    /// Arms `fault` (replacing any other; `None` disarms), checked against
    /// this plant: its window and spike ([`Fault::validate`]), the servo
    /// index, and for [`FaultKind::ContactLoss`] and
    /// [`FaultKind::MagnetRelease`] a plane in the slot (with a magnet for
    /// the latter). Whatever a previous fault took out is put back first.
    pub fn set_fault(&mut self, fault: Option<Fault<T>>) -> Result<(), FaultError<T>> {
        self.restore_fault_effects();
        if let Some(f) = &fault {
            f.validate()?;
            match f.kind {
                FaultKind::ContactLoss { plane } => {
                    self.plane(plane).ok_or(FaultError::Plane(plane))?;
                }
                FaultKind::MagnetRelease { plane } => {
                    let (p, _, _) = self.plane(plane).ok_or(FaultError::Plane(plane))?;
                    p.magnet_pull_off_n.ok_or(FaultError::NoMagnet(plane))?;
                }
                _ => {}
            }
        }
        self.faults.fault = fault;
        Ok(())
    }

    /// The armed fault.
    pub fn fault(&self) -> Option<&Fault<T>> {
        self.faults.fault.as_ref()
    }

    /// Whether the armed fault acted at the last inner step.
    pub fn fault_active(&self) -> bool {
        self.faults.on
    }

    /// Starts (`on`) or ends the effect of a fault on the models it changes
    /// in place.
    #[cold]
    #[inline(never)]
    fn switch_fault(&mut self, kind: FaultKind<T>, on: bool) {
        match kind {
            FaultKind::ServoStall { servo } => {
                if let Some(s) = self.servos.get_mut(servo) {
                    s.set_stalled(on);
                }
            }
            FaultKind::ContactLoss { plane } => {
                if on {
                    self.faults.removed_plane = self.planes.get_mut(plane).and_then(Option::take);
                } else if let Some(mut slot) = self.faults.removed_plane.take() {
                    slot.state = ContactState::default();
                    slot.last = ContactForce::none();
                    if let Some(s) = self.planes.get_mut(plane) {
                        *s = Some(slot);
                    }
                }
            }
            FaultKind::MagnetRelease { plane } => {
                if let Some(Some(slot)) = self.planes.get_mut(plane) {
                    if on {
                        self.faults.removed_magnet_n = slot.plane.magnet_pull_off_n.take();
                        slot.state.attached = false;
                    } else if let Some(f) = self.faults.removed_magnet_n.take() {
                        slot.plane.magnet_pull_off_n = Some(f);
                    }
                }
            }
            // The frozen values are taken at the first reading in the
            // window and dropped when it closes.
            FaultKind::AccelStuck if !on => self.faults.accel_frozen = None,
            FaultKind::MocapFrozen if !on => self.faults.position_frozen = None,
            FaultKind::AccelStuck | FaultKind::MocapFrozen => {}
            FaultKind::AccelSpike { .. } | FaultKind::MocapDropout => {}
        }
    }

    /// Ends whatever the armed fault is doing (before a reset or a new fault).
    fn restore_fault_effects(&mut self) {
        if let Some(f) = self.faults.fault {
            if self.faults.on {
                self.switch_fault(f.kind, false);
            }
        }
        self.faults.on = false;
        self.faults.accel_frozen = None;
        self.faults.position_frozen = None;
        self.faults.dr_fix_step = None;
    }

    /// Latches the first crash of the present state (`finite`: whether the
    /// integrator's last result was finite).
    fn check_crash(&mut self, finite: bool) {
        if self.crash.is_some() {
            return;
        }
        let cause = if finite {
            self.crash_check
                .check_finite(&self.state, self.planes.iter().flatten().map(|s| &s.plane))
        } else {
            Some(CrashCause::NonFiniteState)
        };
        if let Some(cause) = cause {
            self.crash = Some(Crash {
                cause,
                time_s: self.time_s(),
            });
        }
    }

    /// What the controller reads now: the newest released motion-capture
    /// sample (delayed, noisy) for position, velocity and attitude, the last
    /// gyro sample for the body rate, the mean accelerometer reading since
    /// the previous call, and the servos' present torques.
    ///
    /// An armed fault changes what it reads ([`super::fault`]): a dropout
    /// makes the estimator dead-reckon from the last fix once a fix is
    /// overdue (older than one mocap period), a frozen estimate repeats its
    /// position, a stuck accelerometer its last reading.
    pub fn measurements(&mut self) -> Measurements<T> {
        let mut m = *self.mocap.latest().unwrap_or(&self.initial_sample);
        let kind = self.faults.kind();
        let now = self.time_s();
        let acting = self.faults.fault.is_some_and(|f| f.is_active(now));
        if kind == Some(FaultKind::MocapDropout) && self.mocap.latest().is_some() {
            let release = m.captured_step.saturating_add(self.mocap.latency_steps());
            let age = self.step.saturating_sub(release);
            if age > self.mocap.period_steps() {
                let age_s = lit::<T>(age as f64) * self.dt;
                m.position_world += m.velocity_world * age_s;
                m.attitude = self.faults.dr_attitude;
            }
        }
        if kind == Some(FaultKind::MocapFrozen) && acting {
            m.position_world = *self.faults.position_frozen.get_or_insert(m.position_world);
        }
        let fresh = self.accelerometer.take_mean();
        let specific_force_body = if kind == Some(FaultKind::AccelStuck) && acting {
            *self
                .faults
                .accel_frozen
                .get_or_insert(self.faults.accel_out)
        } else {
            fresh
        };
        self.faults.accel_out = specific_force_body;
        Measurements {
            state: BaseState {
                position_world: m.position_world,
                velocity_world: m.velocity_world,
                attitude: m.attitude.into_inner(),
                angular_velocity_body: self.last_gyro,
            },
            specific_force_body,
            servo_torques_nm: Some(self.servo_motor_torques_nm()),
        }
    }

    /// `(W p_M, W R_M)` of the present base pose (cached per step).
    fn mount(&self) -> (Vector3<T>, Matrix3<T>) {
        (self.mount_origin, self.mount_rotation)
    }

    /// Recomputes the mount cache and the tip from the base state.
    fn update_tip_world(&mut self) {
        let g = &self.config.geometry;
        let r_b = self.state.attitude.to_rotation_matrix().into_inner();
        self.mount_origin = self.state.position_world + r_b * g.mount_position_body();
        self.mount_rotation = r_b * g.mount_rotation_body();
        self.tip_world = self.mount_origin + self.mount_rotation * self.tip_manipulator;
    }

    /// `τ = J⁻ᵀ F` for a generalised force on `(z_e, θ_e, ψ_e)`, through a
    /// matrix cached per pose (rebuilt when the pose moved by more than
    /// 0.2 mm or 2 mrad: J changes on scales of centimetres and tenths of a
    /// radian, so the error stays below a percent).
    fn servo_loads(&mut self, generalised: &Vector3<T>) -> Option<[T; 3]> {
        let pose = self.arm_pose;
        let stale = match &self.torque_map {
            Some((p, _)) => {
                (p.z_e - pose.z_e).abs() > lit(2e-4)
                    || (p.theta_e - pose.theta_e).abs() > lit(2e-3)
                    || (p.psi_e - pose.psi_e).abs() > lit(2e-3)
            }
            None => true,
        };
        if stale {
            let g = &self.config.geometry;
            let mut m = Matrix3::zeros();
            for k in 0..3 {
                let mut e = Vector3::zeros();
                e[k] = T::one();
                match g.servo_torques(&pose, &e) {
                    Ok(t) => {
                        for i in 0..3 {
                            m[(i, k)] = t[i];
                        }
                    }
                    Err(_) => return None,
                }
            }
            self.torque_map = Some((pose, m));
            self.diagnostics.torque_map_builds += 1;
        }
        let (_, m) = self.torque_map.as_ref()?;
        let t = m * generalised;
        Some([t[0], t[1], t[2]])
    }

    fn arm_cache_of(g: &Geometry<T>, pose: &ArmPose<T>) -> (Vector3<T>, Matrix3<T>, (T, T)) {
        (
            g.end_effector_rotation_manipulator(pose)
                .column(2)
                .into_owned(),
            g.tip_jacobian(pose),
            pose.theta_e.sin_cos(),
        )
    }

    /// FK of the present servo angles if they changed since the last FK.
    fn refresh_arm(&mut self) {
        if self.arm_fresh {
            return;
        }
        let angles = self.arm_angles_rad();
        // Small moves from the last exact FK: first order, Δx = J⁻¹ ΔΘ and
        // Δp_tip = J_tip Δx (error O(ΔΘ²) < 1e-7 m below the 5e-4 rad
        // threshold); exact Newton FK otherwise.
        if let Some(lin) = &self.fk_linear {
            let d = Vector3::new(
                angles[0] - lin.angles[0],
                angles[1] - lin.angles[1],
                angles[2] - lin.angles[2],
            );
            if d.amax() < lit(5e-4) {
                let dx = lin.j_inv * d;
                self.arm_pose = ArmPose::from_vector(&(lin.pose.to_vector() + dx));
                self.tip_manipulator = lin.tip + self.arm_cache.1 * dx;
                self.fk_angles = angles;
                self.arm_fresh = true;
                self.update_tip_world();
                return;
            }
        }
        let g = self.config.geometry;
        self.diagnostics.fk_solves += 1;
        let pose = match g.forward(&angles, &self.arm_pose) {
            Ok(p) => Some(p),
            Err(_) => g.forward(&angles, &ArmPose::workspace_centre()).ok(),
        };
        match pose {
            Some(p) => {
                self.arm_pose = p;
                self.tip_manipulator = g.tip_position_manipulator(&p);
                self.arm_cache = Self::arm_cache_of(&g, &p);
                self.fk_linear = g
                    .jacobian(&p)
                    .ok()
                    .and_then(|j| j.j.try_inverse())
                    .map(|j_inv| FkLinear {
                        angles,
                        pose: p,
                        tip: self.tip_manipulator,
                        j_inv,
                    });
            }
            None => {
                self.diagnostics.fk_failures += 1;
                self.fk_linear = None;
            }
        }
        self.fk_angles = angles;
        self.arm_fresh = true;
        self.update_tip_world();
    }

    /// Whether the tip can reach any plane from where the arm is mounted.
    fn near_a_plane(&self) -> bool {
        let (o, _) = self.mount();
        self.planes
            .iter()
            .flatten()
            .any(|s| s.plane.signed_distance(&o) < self.reach_m)
    }

    /// Advances the plant by one inner step under `cmd`.
    pub fn step(&mut self, cmd: &InnerCommand<T>) {
        let dt = self.dt;
        let t = self.time_s();
        // 0. The armed fault starts or ends at t.
        if let Some(f) = self.faults.fault {
            let on = f.is_active(t);
            if on != self.faults.on {
                self.switch_fault(f.kind, on);
                self.faults.on = on;
            }
        }
        // Disturbances at t; a string at the tool tip acts like a contact.
        let (f_d, tau_d) = self.disturbance.at(t);
        let string_at_tip =
            self.disturbance.force_point == ForcePoint::ToolTip && f_d != Vector3::zeros();

        // 1-2. Arm pose, tip, contact.
        let mut tip_force = Vector3::zeros();
        if string_at_tip {
            self.refresh_arm();
        }
        let mut pose_rate: Option<Vector3<T>> = None;
        let mut moment = Vector3::zeros();
        if self.near_a_plane() {
            let prev_tip_m = self.tip_manipulator;
            let prev_pose = self.arm_pose;
            let prev_axis = self.tool_axis_world;
            let prev_step = self.tip_manipulator_step;
            self.refresh_arm();
            self.tip_manipulator_step = Some(self.step);
            let (_, r_wm) = self.mount();
            let omega_world = self
                .state
                .attitude
                .transform_vector(&self.state.angular_velocity_body);
            let arm_rate = match prev_step {
                Some(k) if k.wrapping_add(1) == self.step => {
                    pose_rate = Some((self.arm_pose.to_vector() - prev_pose.to_vector()) / dt);
                    (self.tip_manipulator - prev_tip_m) / dt
                }
                _ => Vector3::zeros(),
            };
            self.tip_velocity_world = self.state.velocity_world
                + omega_world.cross(&(self.tip_world - self.state.position_world))
                + r_wm * arm_rate;
            let (tip, vel) = (self.tip_world, self.tip_velocity_world);
            let axis = r_wm * self.arm_cache.0;
            let axis_rate = match prev_step {
                Some(k) if k.wrapping_add(1) == self.step => (axis - prev_axis) / dt,
                _ => omega_world.cross(&axis),
            };
            self.tool_axis_world = axis;
            for slot in self.planes.iter_mut().flatten() {
                slot.last = slot.plane.contact(&mut slot.state, &tip, &vel);
                slot.last.moment_world =
                    slot.plane
                        .plate_moment(&slot.state, &slot.last, &axis, &axis_rate);
                tip_force += slot.last.force_world;
                moment += slot.last.moment_world;
            }
        } else {
            self.tip_manipulator_step = None;
            for slot in self.planes.iter_mut().flatten() {
                slot.state = ContactState::default();
                slot.last = ContactForce::none();
            }
        }
        self.tip_force_world = tip_force;
        self.contact_moment_world = moment;
        let tip_load = if string_at_tip {
            tip_force + f_d
        } else {
            tip_force
        };

        // 3. Servos against the tip load and the arm's stops (τ = J⁻ᵀ F at
        // the present pose).
        let mut load = [T::zero(); 3];
        let stop = if self.arm_fresh {
            self.config
                .arm_stops
                .force(&self.arm_pose, &pose_rate.unwrap_or_else(Vector3::zeros))
        } else {
            Vector3::zeros()
        };
        if tip_load != Vector3::zeros() || stop != Vector3::zeros() || moment != Vector3::zeros() {
            let (_, r_wm) = self.mount();
            let f_m = r_wm.transpose() * tip_load;
            // A moment M on the platform: ω_M = θ̇_e e_y + ψ̇_e R_y(θ_e) e_x,
            // so it does the generalised work (M·e_y, M·R_y(θ_e) e_x).
            let m_m = r_wm.transpose() * moment;
            let (st, ct) = self.arm_cache.2;
            let m_gen = Vector3::new(T::zero(), m_m.y, m_m.x * ct - m_m.z * st);
            let generalised = self.arm_cache.1.transpose() * f_m + stop + m_gen;
            match self.servo_loads(&generalised) {
                Some(tau) => load = tau,
                None => {
                    self.diagnostics.torque_map_failures += 1;
                    load = self.servo_load_torques_nm();
                }
            }
        }
        for i in 0..3 {
            let goal = match &self.lab {
                Some(lab) => lab.quantise_goal(cmd.servo_angles_rad[i]),
                None => cmd.servo_angles_rad[i],
            };
            self.servos[i].step(goal, cmd.torque_caps_nm[i], load[i], dt);
            let cap = if cmd.torque_caps_nm[i].is_finite() {
                cmd.torque_caps_nm[i].max(T::zero())
            } else {
                T::zero()
            };
            self.caps[i] = cap;
            let over = self.servos[i].motor_torque().abs() - cap;
            if over > self.torque_over_cap_max {
                self.torque_over_cap_max = over;
            }
        }
        // The arm follows the motors through the backlash (lab only).
        if let Some(lab) = &mut self.lab {
            let motors = [
                self.servos[0].angle(),
                self.servos[1].angle(),
                self.servos[2].angle(),
            ];
            lab.update_backlash(&motors);
        }
        // FK again once the servos moved by more than 1e-10 rad in all
        // (a 7e-12 m tip error) since the last one.
        let now = self.arm_angles_rad();
        if (0..3).any(|i| (now[i] - self.fk_angles[i]).abs() > lit(1e-10)) {
            self.arm_fresh = false;
        }

        // 4. Inner loop, mixer, rotors.
        self.last_gyro = self.gyro.sample(&self.state.angular_velocity_body);
        let torque_sp =
            self.attitude
                .update(&self.state.attitude, &self.last_gyro, &cmd.attitude, dt);
        let thrust_n = match &self.lab {
            Some(lab) => cmd.thrust_n * lab.effects().thrust_gain_at(t),
            None => cmd.thrust_n,
        };
        let (f_cmd, sat) = self.quad.mix(thrust_n, &torque_sp);
        if sat != MixerSaturation::default() {
            self.diagnostics.mixer_saturations += 1;
        }
        self.last_saturation = sat;
        self.last_rotor_commands = f_cmd;
        self.quad.step(&f_cmd, dt);
        let (lambda, mut tau) = self.quad.wrench();

        // 5. Base: eqs. 5-7 with the contact wrench of eq. 8 (and the lab's
        // drag, airflow, wall pull and CoM offset).
        let d = self.tip_world - self.state.position_world;
        self.external_force_world = tip_force + f_d;
        if self.lab.is_some() {
            let (f_lab, tau_lab) = self.lab_wrench(lambda, dt);
            self.external_force_world += f_lab;
            tau += tau_lab;
        }
        self.external_torque_world = d.cross(&tip_load) + moment + tau_d;
        let input = BodyInput {
            force_body: Vector3::new(T::zero(), T::zero(), lambda),
            torque_body: tau,
            force_world: self.external_force_world,
            torque_world: self.external_torque_world,
        };
        let next = self.config.body.step_rk4(&self.state, &input, dt);
        let finite = next.is_finite();
        if finite {
            self.state = next;
        }
        self.step = self.step.wrapping_add(1);
        // Keep the tip in step with the base (the arm part updates lazily).
        self.update_tip_world();
        self.check_crash(finite);

        // 6. Sensors at t + dt (an armed fault acting at t corrupts them).
        let mut sf = self.config.body.specific_force_body(&self.state, &input);
        if let Some(lab) = &self.lab {
            sf = lab.effects().imu_misalignment * sf;
        }
        let on = self.faults.on;
        if let (
            true,
            Some(FaultKind::AccelSpike {
                specific_force_body,
            }),
        ) = (on, self.faults.kind())
        {
            sf += specific_force_body;
        }
        self.accelerometer.accumulate(&sf);
        let state = self.state;
        if on && self.faults.kind() == Some(FaultKind::MocapDropout) {
            self.mocap.step_dropped(self.step, &state);
        } else {
            self.mocap.step(self.step, &state);
        }
        if self.faults.kind() == Some(FaultKind::MocapDropout) {
            self.dead_reckon_attitude();
        }
    }

    /// The lab's force (world: rotor drag in the airflow, the pull of every
    /// plane within a rotor diameter of the nearest rotor disc, and the
    /// derived near-wall inflow where it is on) and torque (body: gravity at
    /// the offset CoM, the inflow's forces at the rotor hubs) for thrust
    /// `lambda`, after stepping the airflow by `dt`.
    #[cold]
    #[inline(never)]
    fn lab_wrench(&mut self, lambda: T, dt: T) -> (Vector3<T>, Vector3<T>) {
        let Some(lab) = &mut self.lab else {
            return (Vector3::zeros(), Vector3::zeros());
        };
        lab.step_wind(dt);
        let body = self.config.body;
        let mut f = lab.drag_force_world(
            body.mass(),
            &self.state.velocity_world,
            &self.state.attitude,
        );
        let (p, q) = (self.state.position_world, self.state.attitude);
        // The derived inflow is a cross-check, off in the cited set: only
        // then are the hubs needed.
        let hubs = (lab.effects().params.wall_image_scale > T::zero()).then(|| {
            self.config
                .rotors
                .rotor_offsets_body()
                .map(|r| p + q.transform_vector(&r))
        });
        let reach = self.config.rotors.arm_length_m + lab.effects().params.rotor_radius_m;
        let mut tau_world = Vector3::zeros();
        for slot in self.planes.iter().flatten() {
            let gap = slot.plane.signed_distance(&p) - reach;
            f -= slot.plane.normal_world.into_inner() * lab.wall_pull_n(gap, lambda);
            if let Some(hubs) = &hubs {
                let (fw, tw) =
                    lab.near_wall_wrench_world(body.mass(), lambda, &q, &p, hubs, &slot.plane);
                f += fw;
                tau_world += tw;
            }
        }
        let shift = self.config.geometry.mount_rotation_body()
            * (self.tip_manipulator - self.tip_nominal_manipulator);
        let tau = lab.com_torque_body(&q, body.mass(), body.gravity(), &shift)
            + q.inverse_transform_vector(&tau_world);
        (f, tau)
    }

    /// The arm-side servo angles: the motors' behind the backlash (lab),
    /// the motors' themselves (ideal), rad.
    fn arm_angles_rad(&self) -> [T; 3] {
        match &self.lab {
            Some(lab) => lab.output_angles_rad(),
            None => self.servo_angles_rad(),
        }
    }

    /// The lab's imperfections of this flight, if the plant has them.
    pub fn lab_effects(&self) -> Option<&LabEffects<T>> {
        self.lab.as_ref().map(|l| l.effects())
    }

    /// The estimator's attitude without fixes: reset to each new fix, turned
    /// by the gyro's last sample over every inner step in between.
    #[cold]
    #[inline(never)]
    fn dead_reckon_attitude(&mut self) {
        let Some(fix) = self.mocap.latest() else {
            return;
        };
        if self.faults.dr_fix_step == Some(fix.captured_step) {
            let turn = UnitQuaternion::from_scaled_axis(self.last_gyro * self.dt);
            self.faults.dr_attitude *= turn;
        } else {
            self.faults.dr_attitude = fix.attitude;
            self.faults.dr_fix_step = Some(fix.captured_step);
        }
    }
}
