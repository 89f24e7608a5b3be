//! The lab's imperfections: what a real indoor flight of this
//! vehicle has that the ideal plant does not, each with its magnitude and
//! where the magnitude comes from.
//!
//! [`Realism::Ideal`] is the plant as it was before this module (every
//! figure of [`super::PlantConfig::paper`]); [`Realism::Lab`] adds
//! [`LabEffects`] on top. The ideal plant runs no code of this module, so
//! its runs are bit-identical to those before it.
//!
//! | effect | magnitude (lab) | source |
//! | --- | --- | --- |
//! | motion capture noise, latency | 1 mm, 0.002 rad, 10 ms (both modes, [`super::sensors::MocapParams::assumed`]) | Vicon: mean absolute static error 0.15 mm, dynamic error below 2 mm (Merriaux et al., *A Study of Vicon System Positioning Performance*, Sensors 17(7) 1591, 2017); Qualisys: 6-7 ms capture-to-host latency (ETH Zürich test, Qualisys news page "Real-time latency tests of a Qualisys system in the Sensory-Motor Systems Lab at ETH Zurich") |
//! | IMU vibration | accelerometer 0.73 m/s² per 1 kHz sample (white, in quadrature with the sensor's own noise): 0.23 m/s² on the 100 Hz reading the controller gets | ArduPilot *Measuring Vibration* (ardupilot_wiki `common-measuring-vibration.rst`): the VIBE figure is the standard deviation of the raw accelerometer above 5 Hz; a 3DR IRIS shows normal levels below 15 m/s², levels below 30 m/s² are normally acceptable: 15 m/s² raw. PX4 low-passes the accelerometer for the controllers (IMU_ACCEL_CUTOFF 30 Hz, 2nd-order Butterworth); a frame's vibration sits at the blade-passing frequency (≈100 Hz on PX4's F450 example, *Log Analysis using Flight Review*), here 242 Hz: the scaling is on [`LabParams::vibration_std_per_sample_mps2`]. Not scaled for size (no size law is published); swept 0-15 m/s² per sample in the report (2.9: the once-per-revolution line instead; 15: the raw figure taken as white) |
//! | gyro noise | 0.0107 rad/s per 1 kHz sample | PX4 SITL's IMU default (`gazebo_imu_plugin.h`, from RotorS): gyro noise density 2 × 35 °/h/√Hz = 3.39e-4 rad/s/√Hz (twice the ADIS16448 datasheet's), discretised as density / √Δt with Δt = 1 ms |
//! | thrust mismatch, battery | thrust gain (V/V_cal)², V per cell uniform in [3.70, 4.05] V, V_cal the middle; sag 0.5 mV/s per cell | PX4 parameter defaults BAT_V_CHARGED 4.05 V and MC_BAT_SCALE_EN 0 ("Multicopter Rate Control" group: no battery-voltage compensation of the thrust); LiPo nominal 3.7 V; thrust ∝ ω² ∝ V² at a fixed duty. The sag rate has no published figure: chosen; it lowers the gain by 2 × 0.5 mV/s / 3.875 V = 0.026 %/s, small beside the spread, not swept |
//! | mass estimate | true mass 3.53 kg + N(0, 2.9 g), the controller keeps 3.53 kg | the paper's own precision (section II): base 3.01 kg stated to 10 g, arm 518 g to 1 g, so the controller's 3.53 kg is known to ±5 g, uniform: σ = 5 g / √3 = 2.9 g. No published figure for the per-flight spread (battery and payload swaps) was found; swept 0-50 g in the report |
//! | IMU / mocap frame misalignment | N(0, 0.5°) about body x and y | no published figure found (searched: PX4's level-horizon calibration and SENS_BOARD_*_OFF, mocap-IMU calibration papers); chosen as 0.5° (a mocap body frame defined with the vehicle on the floor, the IMU levelled by PX4's level calibration), swept 0-1° in the report |
//! | rotor drag | −m R diag(d, d, 0) Rᵀ (v − w), d = 0.465 /s | Faessler, Franchi, Scaramuzza, *Differential Flatness of Quadrotor Dynamics Subject to Rotor Drag*, RA-L 2018, model `−R D Rᵀ v`; the mass-normalised coefficients identified with their code (uzh-rpg/rpg_quadrotor_control, `position_controller/parameters/waterbug.yaml`): d_x 0.544, d_y 0.386, d_z 0 /s; d is the middle of d_x, d_y (a symmetric quad-X frame). Not scaled: the vehicle behind those figures is not described there, so no size ratio could be formed; swept 0-1 /s in the report |
//! | indoor airflow | Gauss-Markov (first-order Dryden form) per axis, σ 0.1 m/s, correlation 2 s | ASHRAE 55 treats air below 0.20 m/s as still air (its PMV comfort model applies below 0.20 m/s; quoted in pythermalcomfort's `pmv` documentation, CBE Berkeley); σ is chosen so that 2σ is that bound; the Dryden spectrum (MIL-F-8785C) at low intensity |
//! | near-wall effect | pull towards a plane, 2 % of the thrust at zero gap, falling linearly to 0 at one rotor diameter | **no published measurement found** of the lateral pull of a wall on a hovering rotor (searched: Conyers et al., McKinnon & Schoellig, the unibz *Experimental evaluation of wall effect* abstract, Carreño Ruiz et al. *Assessment of Quadrotor Near-Wall behaviour using 6-DoF CFD* (AIAA 2023) and Yang et al. *Wall Inspector* (2025), which both report a pull towards the wall but whose figures were not found); the one measurement found is of thrust, not pull (Aeronautical Journal 2025, *Thrust variations in small rotors due to corner and vertex effects*: small near one wall and the ground, 93 % at a vertex of two walls). Chosen as 2 %, swept 0-6 % in the report. Cross-checked by a derivation from published pieces ([`LabState::near_wall_wrench_world`]: momentum theory's inflow, the wall's images of the rotors' sinks as in Cheeseman and Bennett's ground-effect model, Faessler et al.'s drag below): 4.5 % of the thrust with both front discs' edges at the wall (2.25 % with a sink drawing from the whole space), falling as 1/d². The chosen ramp is at that derivation's lower variant; the report runs the derivation in its place ([`LabParams::wall_image_scale`]) |
//! | arm CoM | vehicle CoM off the body origin by N(0, 5 mm) in x, y; the arm's moving parts (0.10 kg) shift it with the extension | no published figure found for the residual offset (the paper says the battery is moved to counterbalance the arm, section II, without a figure); chosen as 5 mm, swept 0-15 mm in the report. Three XH430s (82 g each, ROBOTIS e-Manual) sit on the base, only the links, platform and tool move: at most 518 − 3 × 82 = 272 g (the paper's arm mass, section II); no split of that figure is published, 0.10 kg is chosen and swept 0-272 g in the report |
//! | servo resolution, backlash | goal on the 4096-step grid (0.088°), 0.25° play between motor and arm | ROBOTIS e-Manual, XH430: 4096 pulse/rev, backlash 15 arcmin (0.25°) |
//!
//! Every per-flight figure (mass, battery, misalignment, CoM) is drawn from
//! the seed ([`LabEffects::draw`]); every random process draws from its own
//! stream of the seed, so a lab run is as repeatable as an ideal one.

use super::contact::Plane;
use apm_core::rng::Rng;
use apm_core::scalar::{lit, Real};
use nalgebra::{UnitQuaternion, Vector3};

/// Which plant model runs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Realism {
    /// The lab's imperfections on top of the ideal plant ([`LabEffects`]).
    #[default]
    Lab,
    /// The plant without them: bit-identical to the model before the lab effects were added.
    Ideal,
}

impl Realism {
    /// Both, `lab` first.
    pub const ALL: [Realism; 2] = [Realism::Lab, Realism::Ideal];

    /// The name on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            Realism::Lab => "lab",
            Realism::Ideal => "ideal",
        }
    }

    /// From the command-line name.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "lab" => Some(Realism::Lab),
            "ideal" => Some(Realism::Ideal),
            _ => None,
        }
    }
}

/// The magnitudes of the lab's imperfections (module table), before the
/// per-flight draw.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LabParams<T: Real> {
    /// Accelerometer vibration noise per inner-rate sample, m/s² (added in
    /// quadrature to the sensor's own noise).
    pub accel_vibration_std_mps2: T,
    /// Gyro noise per inner-rate sample, rad/s.
    pub gyro_noise_std_radps: T,
    /// Battery voltage per cell at the start of a flight: uniform in this
    /// range, V.
    pub cell_voltage_range_v: (T, T),
    /// Voltage drop per cell during a flight, V/s.
    pub cell_sag_v_per_s: T,
    /// Standard deviation of the true mass about the controller's, kg.
    pub mass_error_std_kg: T,
    /// Standard deviation of the IMU's tilt against the mocap body frame,
    /// per axis (x, y), rad.
    pub misalignment_std_rad: T,
    /// Linear rotor drag per unit mass in the rotor plane (body x and y),
    /// 1/s.
    pub drag_rotor_plane_per_s: T,
    /// Linear rotor drag per unit mass along the thrust axis (body z), 1/s.
    pub drag_thrust_axis_per_s: T,
    /// Airflow standard deviation per axis, m/s.
    pub gust_std_mps: T,
    /// Airflow correlation time, s.
    pub gust_correlation_s: T,
    /// Pull towards a plane as a fraction of the thrust at zero gap (the
    /// chosen ramp, [`LabState::wall_pull_n`]).
    pub wall_pull_fraction: T,
    /// Scale on the derived near-wall inflow
    /// ([`LabState::near_wall_wrench_world`]), a cross-check of the ramp:
    /// 1 is the derivation, 0 (the cited set) leaves it out.
    pub wall_image_scale: T,
    /// Rotor radius, m (the 12-inch propellers of
    /// [`super::crash::CrashLimits`]).
    pub rotor_radius_m: T,
    /// Air density, kg/m³.
    pub air_density_kg_per_m3: T,
    /// Standard deviation of the CoM offset in body x and y, m.
    pub com_offset_std_m: T,
    /// Mass of the arm's moving parts (links, platform, tool), kg: at most
    /// the arm's 518 g less its three 82 g servos (module table).
    pub arm_moving_mass_kg: T,
    /// Servo goal resolution, rad.
    pub servo_resolution_rad: T,
    /// Servo backlash (total play), rad.
    pub servo_backlash_rad: T,
}

impl<T: Real> LabParams<T> {
    /// ArduPilot's normal raw-accelerometer vibration level of a 3DR IRIS
    /// (standard deviation above 5 Hz), m/s² (module table).
    pub const RAW_VIBRATION_STD_MPS2: f64 = 15.0;
    /// PX4's accelerometer low-pass for the controllers (IMU_ACCEL_CUTOFF,
    /// a 2nd-order Butterworth), Hz.
    pub const PX4_ACCEL_CUTOFF_HZ: f64 = 30.0;
    /// The outer loop's rate, Hz (the paper's 100 Hz Vicon, section II):
    /// the accelerometer reading is the mean over one period.
    pub const CONTROL_RATE_HZ: f64 = 100.0;

    /// Blades per propeller (two-blade propellers assumed, as the plant's
    /// 12-inch rotor discs of [`super::crash::CrashLimits`]).
    pub const BLADES: f64 = 2.0;

    /// The vibration of [`Self::RAW_VIBRATION_STD_MPS2`] as this model's
    /// white noise per inner-rate sample, m/s².
    ///
    /// A real frame's vibration is tonal, at the blade-passing frequency
    /// (the line PX4's *Log Analysis using Flight Review* shows, ≈100 Hz on
    /// its F450 example), not white. Here the blade-passing frequency is
    /// `f = B ω_h / 2π` with the plant's hover speed `ω_h = √(m g / 4 k_f)`
    /// (3.53 kg, `k_f` of [`super::quadrotor::QuadrotorParams::assumed`]:
    /// 760 rad/s) and B = 2 blades: 242 Hz. PX4's filter leaves
    /// `15 / √(1 + (f / 30)⁴) = 0.23 m/s²` of it. The white noise whose
    /// mean over one 10 ms control period has that deviation has
    /// `0.23 × √(Δt_c / Δt) = 0.23 × √10 = 0.73 m/s²` per 1 kHz sample.
    /// (With the once-per-revolution line, 121 Hz, instead: 2.9 m/s²; the
    /// report's sweep covers both.)
    pub fn vibration_std_per_sample_mps2() -> f64 {
        let k_f: f64 = nalgebra::try_convert(
            super::quadrotor::QuadrotorParams::<f64>::assumed().thrust_coefficient,
        )
        .unwrap_or(f64::NAN);
        let hover_radps =
            libm::sqrt(crate::rigid_body::PAPER_MASS_KG * crate::rigid_body::GRAVITY / (4.0 * k_f));
        let f_hz = Self::BLADES * hover_radps / core::f64::consts::TAU;
        let gain = 1.0 / libm::sqrt(1.0 + libm::pow(f_hz / Self::PX4_ACCEL_CUTOFF_HZ, 4.0));
        let per_period = Self::RAW_VIBRATION_STD_MPS2 * gain;
        per_period * libm::sqrt(1.0 / (Self::CONTROL_RATE_HZ * Self::SAMPLE_PERIOD_S))
    }
    /// PX4 SITL's gyro noise density (2 × 35 °/h/√Hz), rad/s/√Hz.
    pub const GYRO_NOISE_DENSITY_RADPS_PER_SQRT_HZ: f64 =
        2.0 * 35.0 / 3600.0 / 180.0 * core::f64::consts::PI;
    /// The inner-rate sample period the noise figures are per, s.
    pub const SAMPLE_PERIOD_S: f64 = 1e-3;
    /// Faessler et al.'s rotor drag, mass-normalised, body x and y, 1/s.
    pub const FAESSLER_DRAG_XY_PER_S: (f64, f64) = (0.544, 0.386);
    /// The paper's base mass is stated to 10 g: half a step, kg.
    pub const PAPER_MASS_HALF_STEP_KG: f64 = 0.005;
    /// Dry air at 20 °C and the ISA's sea-level 101 325 Pa, `p / (R T)` with
    /// R = 287.05 J/(kg K): 1.204 kg/m³.
    pub const AIR_DENSITY_KG_PER_M3: f64 = 101_325.0 / (287.05 * 293.15);

    /// The magnitudes of the module table.
    pub fn cited() -> Self {
        let (dx, dy) = Self::FAESSLER_DRAG_XY_PER_S;
        Self {
            accel_vibration_std_mps2: lit(Self::vibration_std_per_sample_mps2()),
            gyro_noise_std_radps: lit(
                Self::GYRO_NOISE_DENSITY_RADPS_PER_SQRT_HZ / libm::sqrt(Self::SAMPLE_PERIOD_S)
            ),
            cell_voltage_range_v: (lit(3.70), lit(4.05)),
            cell_sag_v_per_s: lit(0.0005),
            // Uniform on ±half a step: σ = h / √3.
            mass_error_std_kg: lit(Self::PAPER_MASS_HALF_STEP_KG / libm::sqrt(3.0)),
            misalignment_std_rad: lit(0.5f64.to_radians()),
            drag_rotor_plane_per_s: lit(0.5 * (dx + dy)),
            drag_thrust_axis_per_s: T::zero(),
            gust_std_mps: lit(0.1),
            gust_correlation_s: lit(2.0),
            wall_pull_fraction: lit(0.02),
            wall_image_scale: T::zero(),
            rotor_radius_m: lit(0.1524),
            air_density_kg_per_m3: lit(Self::AIR_DENSITY_KG_PER_M3),
            com_offset_std_m: lit(0.005),
            arm_moving_mass_kg: lit(0.10),
            servo_resolution_rad: lit(core::f64::consts::TAU / 4096.0),
            servo_backlash_rad: lit(0.25f64.to_radians()),
        }
    }

    /// Whether every figure is finite and non-negative, the voltage range
    /// ordered and positive, the correlation time, rotor radius and air
    /// density positive.
    pub fn is_valid(&self) -> bool {
        let nonneg = |v: T| v.is_finite() && v >= T::zero();
        let pos = |v: T| v.is_finite() && v > T::zero();
        let (lo, hi) = self.cell_voltage_range_v;
        nonneg(self.accel_vibration_std_mps2)
            && nonneg(self.gyro_noise_std_radps)
            && pos(lo)
            && pos(hi)
            && lo <= hi
            && nonneg(self.cell_sag_v_per_s)
            && nonneg(self.mass_error_std_kg)
            && nonneg(self.misalignment_std_rad)
            && nonneg(self.drag_rotor_plane_per_s)
            && nonneg(self.drag_thrust_axis_per_s)
            && nonneg(self.gust_std_mps)
            && pos(self.gust_correlation_s)
            && nonneg(self.wall_pull_fraction)
            && nonneg(self.wall_image_scale)
            && pos(self.rotor_radius_m)
            && pos(self.air_density_kg_per_m3)
            && nonneg(self.com_offset_std_m)
            && nonneg(self.arm_moving_mass_kg)
            && nonneg(self.servo_resolution_rad)
            && nonneg(self.servo_backlash_rad)
    }
}

/// One flight's imperfections: the magnitudes and what was drawn for this
/// flight from its seed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LabEffects<T: Real> {
    /// The magnitudes.
    pub params: LabParams<T>,
    /// True mass minus the controller's (3.53 kg), kg.
    pub mass_error_kg: T,
    /// Thrust produced per thrust commanded at the start of the flight.
    pub thrust_gain: T,
    /// Thrust gain lost per second of flight (battery sag), 1/s.
    pub thrust_gain_sag_per_s: T,
    /// The IMU's frame in the mocap body frame (what turns a true specific
    /// force into the reading).
    pub imu_misalignment: UnitQuaternion<T>,
    /// The CoM's offset from the body origin at the arm's nominal extension,
    /// body frame, m.
    pub com_offset_body_m: Vector3<T>,
}

impl<T: Real> LabEffects<T> {
    /// The random stream the per-flight draw uses.
    pub const DRAW_STREAM: u64 = 20;
    /// The airflow's stream.
    pub const GUST_STREAM: u64 = 21;

    /// Draws one flight's figures from `seed`: the cell voltage uniform in
    /// its range (the thrust gain `(V/V_mid)²`, its sag `2 V̇/V_mid`), the
    /// mass error, the misalignment about x and y and the CoM offset in x
    /// and y, Gaussian with the given deviations.
    pub fn draw(params: LabParams<T>, seed: u64) -> Self {
        let mut rng = Rng::stream(seed, Self::DRAW_STREAM);
        let f = |v: T| -> f64 { nalgebra::try_convert(v).unwrap_or(0.0) };
        let (lo, hi) = (
            f(params.cell_voltage_range_v.0),
            f(params.cell_voltage_range_v.1),
        );
        let mid = 0.5 * (lo + hi);
        let v = lo + (hi - lo) * rng.uniform();
        let (gain, sag) = if mid > 0.0 {
            (
                (v / mid) * (v / mid),
                2.0 * f(params.cell_sag_v_per_s) / mid,
            )
        } else {
            (1.0, 0.0)
        };
        let mass = rng.gaussian(f(params.mass_error_std_kg));
        let s = f(params.misalignment_std_rad);
        let (ax, ay) = (rng.gaussian(s), rng.gaussian(s));
        let c = f(params.com_offset_std_m);
        let (cx, cy) = (rng.gaussian(c), rng.gaussian(c));
        Self {
            params,
            mass_error_kg: lit(mass),
            thrust_gain: lit(gain),
            thrust_gain_sag_per_s: lit(sag),
            imu_misalignment: UnitQuaternion::from_euler_angles(lit(ax), lit(ay), T::zero()),
            com_offset_body_m: Vector3::new(lit(cx), lit(cy), T::zero()),
        }
    }

    /// The thrust gain `t` seconds into the flight (never below 0.5).
    pub fn thrust_gain_at(&self, t: T) -> T {
        (self.thrust_gain - self.thrust_gain_sag_per_s * t.max(T::zero())).max(lit(0.5))
    }

    /// Whether the figures are usable: valid magnitudes, finite draws, a
    /// positive thrust gain.
    pub fn is_valid(&self) -> bool {
        self.params.is_valid()
            && self.mass_error_kg.is_finite()
            && self.thrust_gain.is_finite()
            && self.thrust_gain > T::zero()
            && self.thrust_gain_sag_per_s.is_finite()
            && self.imu_misalignment.coords.iter().all(|v| v.is_finite())
            && self.com_offset_body_m.iter().all(|v| v.is_finite())
    }
}

/// The time-varying part of the lab's imperfections, stepped with the plant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LabState<T: Real> {
    effects: LabEffects<T>,
    rng: Rng,
    wind_world: Vector3<T>,
    /// Arm-side (output) servo angles behind the backlash, rad.
    output_angles_rad: [T; 3],
}

impl<T: Real> LabState<T> {
    /// Still air, the arm's output angles at `servo_angles_rad`.
    pub fn new(effects: LabEffects<T>, seed: u64, servo_angles_rad: [T; 3]) -> Self {
        Self {
            effects,
            rng: Rng::stream(seed, LabEffects::<T>::GUST_STREAM),
            wind_world: Vector3::zeros(),
            output_angles_rad: servo_angles_rad,
        }
    }

    /// The figures of this flight.
    pub fn effects(&self) -> &LabEffects<T> {
        &self.effects
    }

    /// Back to still air with the output angles at `servo_angles_rad` (the
    /// random stream goes on).
    pub fn reset(&mut self, servo_angles_rad: [T; 3]) {
        self.wind_world = Vector3::zeros();
        self.output_angles_rad = servo_angles_rad;
    }

    /// The airflow now, world, m/s.
    pub fn wind_world(&self) -> Vector3<T> {
        self.wind_world
    }

    /// Advances the airflow by `dt`: exact discretisation of the
    /// first-order Gauss-Markov process, `w ← a w + σ √(1 − a²) n`,
    /// `a = exp(−dt/τ)`.
    pub fn step_wind(&mut self, dt: T) {
        let p = &self.effects.params;
        let f = |v: T| -> f64 { nalgebra::try_convert(v).unwrap_or(0.0) };
        let sigma = f(p.gust_std_mps);
        if sigma <= 0.0 {
            return;
        }
        let a = libm::exp(-f(dt) / f(p.gust_correlation_s));
        let s = sigma * libm::sqrt((1.0 - a * a).max(0.0));
        let n = Vector3::new(
            lit::<T>(self.rng.gaussian(s)),
            lit(self.rng.gaussian(s)),
            lit(self.rng.gaussian(s)),
        );
        self.wind_world = self.wind_world * lit::<T>(a) + n;
    }

    /// Rotor drag with the airflow (Faessler et al.'s `−R D Rᵀ v`, mass
    /// times the mass-normalised `D`): `−m R diag(d, d, d_z) Rᵀ (v − w)`,
    /// world, N, for a vehicle of `mass_kg` in attitude `attitude`.
    pub fn drag_force_world(
        &self,
        mass_kg: T,
        velocity_world: &Vector3<T>,
        attitude: &UnitQuaternion<T>,
    ) -> Vector3<T> {
        let p = &self.effects.params;
        let v_body = attitude.inverse_transform_vector(&(velocity_world - self.wind_world));
        let d_body = Vector3::new(
            v_body.x * p.drag_rotor_plane_per_s,
            v_body.y * p.drag_rotor_plane_per_s,
            v_body.z * p.drag_thrust_axis_per_s,
        );
        attitude.transform_vector(&d_body) * (-mass_kg)
    }

    /// Pull towards a plane whose nearest rotor disc edge is `gap_m` away
    /// (≤ 0 touching), along `-normal`, for thrust `thrust_n`, N: the
    /// fraction of the thrust falling linearly from the gap 0 to one rotor
    /// diameter (the chosen ramp of the module table).
    pub fn wall_pull_n(&self, gap_m: T, thrust_n: T) -> T {
        let p = &self.effects.params;
        let d = p.rotor_radius_m * lit(2.0);
        let g = gap_m.max(T::zero());
        if g >= d || !thrust_n.is_finite() {
            return T::zero();
        }
        p.wall_pull_fraction * thrust_n.max(T::zero()) * (T::one() - g / d)
    }

    /// The near-wall effect of one plane: force (world, N) and torque about
    /// the CoM `centre_world` (world, N·m) on rotors whose hubs are at
    /// `rotors_world`, each making a quarter of the thrust `thrust_n`, in
    /// attitude `attitude`, for a vehicle of `mass_kg`, from `plane`; a
    /// vehicle whose CoM is not on the plane's free side feels nothing.
    ///
    /// No measurement of this pull was found (module table), so it is
    /// derived from three published pieces:
    ///
    /// 1. **Inflow** (momentum theory, Rankine-Froude; e.g. Leishman,
    ///    *Principles of Helicopter Aerodynamics*, ch. 2): a hovering rotor
    ///    of thrust `T` and disc area `A = π R²` has the induced velocity
    ///    `v_h = √(T / 2ρA)` and draws the volume flow `Q = A v_h`. Far from
    ///    the disc that inflow is a sink drawing `Q` from the half-space
    ///    above it: airflow `Q / (2π r²)` towards the hub.
    /// 2. **The wall** lets no air through. As in Cheeseman and Bennett's
    ///    ground-effect model (an image source under the rotor), each
    ///    rotor's sink has its mirror image in the plane, and the images
    ///    draw the air at rotor `i` towards the wall:
    ///    `u_i = Σ_j Q_j / (2π |s_ij|²) ŝ_ij`, `s_ij` from hub `i` to the
    ///    image of hub `j`, `|s_ij|` held at least `2R` (a disc whose edge
    ///    touches the wall).
    /// 3. **The force** is each rotor's share of the rotor drag in that
    ///    airflow (Faessler et al.'s `R D Rᵀ`, linear in the airspeed in the
    ///    rotor plane, as [`Self::drag_force_world`]):
    ///    `F_i = (m/4) R diag(d, d, d_z) Rᵀ u_i`, at hub `i`.
    ///
    /// For this vehicle (8.66 N per rotor in hover, R = 0.1524 m,
    /// ρ = 1.204 kg/m³, d = 0.465 /s): `v_h` = 7.02 m/s, `Q` = 0.512 m³/s;
    /// a rotor whose disc's edge touches the wall gets `|u|` = 0.878 m/s from
    /// its own image, a pull of 0.360 N, 4.2 % of its thrust. With both front
    /// discs' edges at the wall, every hub also sees the other three images:
    /// 1.56 N in all, 4.5 % of the vehicle's thrust. The far-field sink is
    /// stretched to the near field here, and a sink drawing from the whole
    /// space would halve it ([`LabParams::wall_image_scale`] 0.5). The
    /// direction, towards the wall, is the one the near-wall studies of the
    /// module table report.
    pub fn near_wall_wrench_world(
        &self,
        mass_kg: T,
        thrust_n: T,
        attitude: &UnitQuaternion<T>,
        centre_world: &Vector3<T>,
        rotors_world: &[Vector3<T>; 4],
        plane: &Plane<T>,
    ) -> (Vector3<T>, Vector3<T>) {
        let p = &self.effects.params;
        let zero = (Vector3::zeros(), Vector3::zeros());
        let normal_world = plane.normal_world.into_inner();
        let side = |r: &Vector3<T>| plane.signed_distance(r);
        if !(p.wall_image_scale > T::zero())
            || !thrust_n.is_finite()
            || !(side(centre_world) > T::zero())
        {
            return zero;
        }
        let r = p.rotor_radius_m;
        let area = lit::<T>(core::f64::consts::PI) * r * r;
        let per_rotor = (thrust_n / lit(4.0)).max(T::zero());
        // Q = A v_h = √(T A / 2ρ); the sink's strength over 2π.
        let q = (per_rotor * area / (lit::<T>(2.0) * p.air_density_kg_per_m3)).sqrt();
        let strength = q / lit::<T>(core::f64::consts::TAU) * p.wall_image_scale;
        let min_sq = lit::<T>(4.0) * r * r;
        let images = rotors_world.map(|h| h - normal_world * (lit::<T>(2.0) * side(&h)));
        let share = mass_kg / lit(4.0);
        let (mut force, mut torque) = zero;
        for hub in rotors_world {
            let mut u = Vector3::zeros();
            for image in &images {
                let s = image - hub;
                let len = s.norm();
                if len > T::zero() {
                    // Q / (2π |s|²) along ŝ = s / |s|, |s| at least 2R.
                    u += s * (strength / (s.norm_squared().max(min_sq) * len));
                }
            }
            let u_body = attitude.inverse_transform_vector(&u);
            let f_i = attitude.transform_vector(&Vector3::new(
                u_body.x * p.drag_rotor_plane_per_s,
                u_body.y * p.drag_rotor_plane_per_s,
                u_body.z * p.drag_thrust_axis_per_s,
            )) * share;
            force += f_i;
            torque += (hub - centre_world).cross(&f_i);
        }
        (force, torque)
    }

    /// Gravity's torque about the body origin of a CoM at
    /// `com_offset_body_m` plus the arm's moving mass shifted by
    /// `arm_shift_body_m`, body frame, N·m, for a vehicle of `mass_kg` in
    /// attitude `attitude`.
    pub fn com_torque_body(
        &self,
        attitude: &UnitQuaternion<T>,
        mass_kg: T,
        gravity: T,
        arm_shift_body_m: &Vector3<T>,
    ) -> Vector3<T> {
        let e = &self.effects;
        let w = attitude.inverse_transform_vector(&Vector3::new(
            T::zero(),
            T::zero(),
            -mass_kg * gravity,
        ));
        let w_arm = attitude.inverse_transform_vector(&Vector3::new(
            T::zero(),
            T::zero(),
            -e.params.arm_moving_mass_kg * gravity,
        ));
        e.com_offset_body_m.cross(&w) + arm_shift_body_m.cross(&w_arm)
    }

    /// A servo goal on the servo's resolution grid.
    pub fn quantise_goal(&self, goal_rad: T) -> T {
        let r = self.effects.params.servo_resolution_rad;
        if r > T::zero() && goal_rad.is_finite() {
            (goal_rad / r).round() * r
        } else {
            goal_rad
        }
    }

    /// Moves the arm-side angles by the backlash's play: each follows its
    /// motor angle only once the motor has taken up the play.
    pub fn update_backlash(&mut self, motor_angles_rad: &[T; 3]) {
        let half = self.effects.params.servo_backlash_rad * lit(0.5);
        for (out, m) in self.output_angles_rad.iter_mut().zip(motor_angles_rad) {
            if m.is_finite() {
                *out = out.max(*m - half).min(*m + half);
            }
        }
    }

    /// The arm-side angles, rad.
    pub fn output_angles_rad(&self) -> [T; 3] {
        self.output_angles_rad
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::{PI, TAU};

    #[test]
    fn names_round_trip_and_lab_is_default() {
        for r in Realism::ALL {
            assert_eq!(Realism::from_name(r.as_str()), Some(r));
        }
        assert_eq!(Realism::from_name("real"), None);
        assert_eq!(Realism::default(), Realism::Lab);
    }

    #[test]
    fn draw_is_repeatable_and_in_range() {
        let p = LabParams::<f64>::cited();
        assert!(p.is_valid());
        let a = LabEffects::draw(p, 7);
        assert_eq!(a, LabEffects::draw(p, 7));
        assert_ne!(a, LabEffects::draw(p, 8));
        // (3.70/3.875)² .. (4.05/3.875)².
        for seed in 0..200 {
            let e = LabEffects::draw(p, seed);
            assert!(e.is_valid());
            assert!(
                e.thrust_gain >= 0.9116 && e.thrust_gain <= 1.0924,
                "{}",
                e.thrust_gain
            );
        }
        // Sag: 2 × 0.5 mV/s / 3.875 V.
        assert!((a.thrust_gain_sag_per_s - 2.0 * 0.0005 / 3.875).abs() < 1e-15);
        assert!(
            (a.thrust_gain_at(10.0) - (a.thrust_gain - 10.0 * a.thrust_gain_sag_per_s)).abs()
                < 1e-15
        );
    }

    #[test]
    fn wind_has_the_configured_spread() {
        let e = LabEffects::draw(LabParams::<f64>::cited(), 3);
        let mut s = LabState::new(e, 3, [0.0; 3]);
        let (mut sum2, mut n) = (0.0, 0.0);
        for k in 0..400_000 {
            s.step_wind(1e-3);
            if k > 10_000 && k % 100 == 0 {
                sum2 += s.wind_world().x.powi(2);
                n += 1.0;
            }
        }
        let std = (sum2 / n).sqrt();
        // 390 s of a 2 s-correlated process: ≈ 100 independent samples.
        assert!((std - 0.1).abs() < 0.03, "{std}");
    }

    #[test]
    fn cited_magnitudes_follow_their_sources() {
        let p = LabParams::<f64>::cited();
        // 2 × 35 °/h/√Hz = 3.394e-4 rad/s/√Hz over √(1 ms).
        assert!(
            (p.gyro_noise_std_radps - 0.010732).abs() < 1e-6,
            "{}",
            p.gyro_noise_std_radps
        );
        // ±5 g uniform: 5 / √3 g.
        assert!((p.mass_error_std_kg - 0.0028868).abs() < 1e-7);
        // The middle of Faessler et al.'s 0.544 and 0.386 /s.
        assert!((p.drag_rotor_plane_per_s - 0.465).abs() < 1e-12);
        assert_eq!(p.drag_thrust_axis_per_s, 0.0);
        // 15 m/s² at 242 Hz through a 30 Hz 2nd-order Butterworth (gain
        // 1/√(1 + 8.061⁴) = 0.01539), spread over ten 1 kHz samples.
        assert!(
            (p.accel_vibration_std_mps2 - 15.0 * 0.01539 * 10f64.sqrt()).abs() < 0.001,
            "{}",
            p.accel_vibration_std_mps2
        );
    }

    #[test]
    fn rotor_drag_acts_in_the_rotor_plane_only() {
        let e = LabEffects::draw(LabParams::<f64>::cited(), 2);
        let s = LabState::new(e, 2, [0.0; 3]);
        let level = UnitQuaternion::identity();
        // Level: 1 m/s along x gives −m d along x; climbing gives nothing.
        let f = s.drag_force_world(2.0, &Vector3::new(1.0, 0.0, 0.0), &level);
        assert!(
            (f - Vector3::new(-2.0 * 0.465, 0.0, 0.0)).norm() < 1e-12,
            "{f}"
        );
        assert_eq!(
            s.drag_force_world(2.0, &Vector3::new(0.0, 0.0, 1.0), &level),
            Vector3::zeros()
        );
        // Pitched 30° about y: a vertical 1 m/s has sin 30° of it in the
        // rotor plane, so the drag is m d sin 30° along the body x axis.
        let q = UnitQuaternion::from_euler_angles(0.0, 30f64.to_radians(), 0.0);
        let f = s.drag_force_world(2.0, &Vector3::new(0.0, 0.0, 1.0), &q);
        let bx = q * Vector3::x();
        let expect = bx * (-2.0 * 0.465 * bx.z);
        assert!((f - expect).norm() < 1e-12, "{f} vs {expect}");
        assert!((f.norm() - 2.0 * 0.465 * 0.5).abs() < 1e-12);
    }

    /// Hubs of the plant's level quad-X (arm 0.25 m) around `c`, yawed.
    fn hubs(c: Vector3<f64>, yaw: f64) -> [Vector3<f64>; 4] {
        let q = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
        let r = super::super::quadrotor::QuadrotorParams::<f64>::assumed();
        assert_eq!(r.arm_length_m, 0.25);
        r.rotor_offsets_body().map(|h| c + q * h)
    }

    #[test]
    fn near_wall_inflow_pulls_towards_the_wall() {
        let mut p1 = LabParams::<f64>::cited();
        p1.wall_image_scale = 1.0;
        let e = LabEffects::draw(p1, 1);
        let s = LabState::new(e, 1, [0.0; 3]);
        let (m, thrust, r) = (3.53, 3.53 * 9.81, 0.1524);
        let level = UnitQuaternion::identity();
        let plane = |point: Vector3<f64>, normal: Vector3<f64>| Plane::new(point, normal).unwrap();
        let wall_at = |x: f64| plane(Vector3::new(x, 0.0, 0.0), -Vector3::x());
        // All four hubs at the CoM, R from the wall: each rotor sees four
        // images at 2R, so the pull is 16 times one rotor's share with one
        // image, the module doc's 0.360 N (Q = √(8.66 N · π R² / 2ρ),
        // |u| = Q / 2π(2R)², F = (m/4) 0.465 |u|).
        let c = Vector3::zeros();
        let (f, tau) = s.near_wall_wrench_world(m, thrust, &level, &c, &[c; 4], &wall_at(r));
        let one =
            0.25 * m * 0.465 * (8.66 * PI * r * r / (2.0 * 1.204)).sqrt() / (TAU * 4.0 * r * r);
        assert!((one - 0.3602).abs() < 2e-4, "{one}");
        assert!((f.x / 16.0 - one).abs() < 1e-3 * one, "{f}");
        assert!(f.y.abs() < 1e-12 && f.z.abs() < 1e-12 && tau.norm() < 1e-12);
        // Twice as far: a quarter of it.
        let (f2, _) = s.near_wall_wrench_world(m, thrust, &level, &c, &[c; 4], &wall_at(2.0 * r));
        assert!((f2.x - f.x / 4.0).abs() < 1e-9 * f.x, "{f2} vs {f}");
        // The real layout, front discs touching the wall: every hub also
        // sees the other three images. Summed by hand (x parts of each
        // image's Q / 2π|s|²): 1.438 m/s at each front hub, 0.463 m/s at
        // each rear one, so (m/4) 0.465 × 3.803 = 1.561 N towards the wall,
        // 4.5 % of the thrust; no yaw, roll or sideways part by symmetry.
        let a = 0.25 / 2f64.sqrt();
        let touching = wall_at(a + r);
        let (f, tau) = s.near_wall_wrench_world(m, thrust, &level, &c, &hubs(c, 0.0), &touching);
        assert!((f.x - 1.5606).abs() < 1e-3, "{f}");
        assert!(f.y.abs() < 1e-12 && f.z.abs() < 1e-12, "{f}");
        assert!(tau.x.abs() < 1e-12 && tau.z.abs() < 1e-12, "{tau}");
        // Yawed towards a wall, the nearer front rotor pulls harder: the
        // torque turns the vehicle away from facing the wall square on
        // (here yawed +10°: the front-right hub is nearer, torque about +z).
        let (_, tau) = s.near_wall_wrench_world(
            m,
            thrust,
            &level,
            &c,
            &hubs(c, 10f64.to_radians()),
            &wall_at(a + 2.0 * r),
        );
        assert!(tau.z > 1e-3, "{tau}");
        // Level under a ceiling or over a floor: the inflow is along the
        // thrust axis, where the drag is 0. Behind the plane, or scaled to
        // 0, nothing.
        let (f, _) = s.near_wall_wrench_world(
            m,
            thrust,
            &level,
            &c,
            &hubs(c, 0.0),
            &plane(Vector3::new(0.0, 0.0, -0.5), Vector3::z()),
        );
        assert!(f.norm() < 1e-12, "{f}");
        let (f, _) = s.near_wall_wrench_world(
            m,
            thrust,
            &level,
            &c,
            &hubs(c, 0.0),
            &plane(Vector3::new(-1.0, 0.0, 0.0), -Vector3::x()),
        );
        assert_eq!(f, Vector3::zeros());
        let mut p0 = LabParams::<f64>::cited();
        p0.wall_image_scale = 0.0;
        let s0 = LabState::new(LabEffects::draw(p0, 1), 1, [0.0; 3]);
        let (f, _) = s0.near_wall_wrench_world(m, thrust, &level, &c, &hubs(c, 0.0), &touching);
        assert_eq!(f, Vector3::zeros());
    }

    #[test]
    fn wall_pull_and_backlash() {
        let e = LabEffects::draw(LabParams::<f64>::cited(), 1);
        let mut s = LabState::new(e, 1, [0.0; 3]);
        assert!((s.wall_pull_n(0.0, 35.0) - 0.7).abs() < 1e-12);
        assert!((s.wall_pull_n(0.1524, 35.0) - 0.35).abs() < 1e-12);
        assert_eq!(s.wall_pull_n(0.31, 35.0), 0.0);
        let half = 0.125f64.to_radians();
        s.update_backlash(&[0.001, -0.01, half]);
        let o = s.output_angles_rad();
        assert_eq!(o[0], 0.0);
        assert!((o[1] - (-0.01 + half)).abs() < 1e-15);
        assert_eq!(o[2], 0.0);
        let q = s.quantise_goal(0.3);
        assert!((q - 0.3).abs() <= core::f64::consts::TAU / 8192.0 + 1e-15);
        assert!((q / (core::f64::consts::TAU / 4096.0)).fract().abs() < 1e-9);
    }
}
