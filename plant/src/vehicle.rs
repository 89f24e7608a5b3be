//! The plant of a described vehicle: [`PlantConfig::for_vehicle`] builds
//! the simulated aerial manipulator from an
//! [`apm_core::vehicle::VehicleDescription`], and
//! [`LabParams::for_vehicle`] sizes the lab's imperfections to it.
//!
//! Every figure of [`PlantConfig::paper`] that a description does not give
//! is kept from the paper's plant or scaled from it by a ratio of the
//! description to the paper's ([`Vehicle::Paper`]), so that the paper's
//! description gives back [`PlantConfig::paper`] field for field, bit for
//! bit (in `f64`): a ratio of equal figures is exactly 1.
//!
//! | description | plant |
//! | --- | --- |
//! | `mass_kg` | [`RigidBody`] mass (take-off mass with the arm, as the paper's 3.53 kg) |
//! | `inertia_kg_m2` | [`RigidBody`] inertia, diagonal |
//! | `rotor_count` | must be 4 (the plant is a quad-X) |
//! | `arm_length_m` | [`QuadrotorParams::arm_length_m`]; the crash body's size |
//! | `rotor_radius_m` | [`CrashLimits::rotor_disc_radius_m`], the crash body's size, [`LabParams::rotor_radius_m`] |
//! | `max_thrust_per_rotor_n` | `k_f = T_max / ω_max²` on the paper's speed range; `k_m` at the paper's `k_m / k_f` |
//! | `max_tilt_rad` | nothing (a command limit of the controllers; a crash is at 90°) |
//! | `outer_loop_hz` | nothing in the config (the [`crate::ClosedLoop`]'s rate); the lab's vibration per sample |
//! | `attitude_loop_hz` | [`PlantConfig::inner_rate_hz`] (inner loop, IMU, integration step) |
//! | `accel_full_scale_mps2` | [`AccelerometerParams::full_scale_mps2`], as the nearest whole g |
//! | `gyro_full_scale_radps` | nothing: the plant's gyro does not clip ([`crate::sensors::Gyroscope`]) |
//! | `tilt_bandwidth_radps` (optional) | roll and pitch [`AttitudeGains::attitude_p`]; their rate P and I scaled up with a tilt loop faster than PX4's 6.5 /s (never down); missing, the paper's gains |
//! | `accel_noise_mps2`, `drag_n_s_per_m` (optional) | nothing: the lab's vibration and rotor drag are [`LabParams`]' own, sized from the paper's plant; these two tell the controllers' designs what the real airframe reads (force-pi's contact floor) |

use crate::attitude::AttitudeGains;
use crate::crash::CrashLimits;
use crate::quadrotor::QuadrotorParams;
use crate::realism::LabParams;
use crate::rigid_body::{RigidBody, RigidBodyError, GRAVITY};
use crate::sensors::{AccelerometerParams, MotionCapture};
use crate::system::PlantConfig;
use apm_core::rng::Rng;
use apm_core::scalar::{lit, Real};
use apm_core::vehicle::{Vehicle, VehicleDescription, VehicleError};
use core::fmt;
use nalgebra::{Matrix3, Vector3};

/// Standard gravity `g₀`, m/s²: the unit accelerometer ranges are set in.
pub const STANDARD_GRAVITY_MPS2: f64 = 9.80665;

/// Why a [`VehicleDescription`] could not become a plant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PlantVehicleError<T> {
    /// The description itself is refused ([`VehicleDescription::validate`]).
    Description(VehicleError<T>),
    /// The plant's rotors are a quad-X: `rotor_count` must be 4.
    RotorCount {
        /// The count described.
        count: u8,
    },
    /// On the paper's rotor speed range (idle at 140 of 1155 rad/s) the
    /// idle thrust is above the hover thrust: the vehicle could not hover
    /// (a thrust-to-weight ratio above about 68).
    IdleAboveHover {
        /// Idle thrust per rotor, N.
        idle_thrust_n: T,
        /// Hover thrust per rotor (weight / 4), N.
        hover_thrust_n: T,
    },
    /// The motion capture's period (the lab's 100 Hz) is not a whole
    /// number of inner steps at `attitude_loop_hz`.
    InnerRate {
        /// The attitude loop's rate described, Hz.
        attitude_loop_hz: T,
        /// The motion capture's rate, Hz.
        mocap_hz: T,
    },
    /// The mass properties were refused (not reached after a valid
    /// description).
    Body(RigidBodyError),
}

impl<T: fmt::Display> fmt::Display for PlantVehicleError<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PlantVehicleError::Description(e) => write!(f, "{e}"),
            PlantVehicleError::RotorCount { count } => write!(
                f,
                "rotor_count = {count}: the plant is a quad-X (4 rotors)"
            ),
            PlantVehicleError::IdleAboveHover {
                idle_thrust_n,
                hover_thrust_n,
            } => write!(
                f,
                "idle thrust {idle_thrust_n} N per rotor is above the hover thrust {hover_thrust_n} N: the vehicle cannot hover on the plant's rotor speed range"
            ),
            PlantVehicleError::InnerRate {
                attitude_loop_hz,
                mocap_hz,
            } => write!(
                f,
                "attitude_loop_hz = {attitude_loop_hz}: the motion capture's {mocap_hz} Hz is not a whole number of inner steps"
            ),
            PlantVehicleError::Body(e) => write!(f, "{e}"),
        }
    }
}

impl<T: fmt::Debug + fmt::Display> core::error::Error for PlantVehicleError<T> {}

impl<T> From<VehicleError<T>> for PlantVehicleError<T> {
    fn from(e: VehicleError<T>) -> Self {
        PlantVehicleError::Description(e)
    }
}

/// `(arm_length + rotor_radius)` of `desc` over the paper's: the ratio the
/// crash body and the CoM offset scale by (1 for the paper, exactly).
fn size_ratio<T: Real>(desc: &VehicleDescription<T>) -> T {
    let p = Vehicle::Paper.description::<T>();
    (desc.arm_length_m + desc.rotor_radius_m) / (p.arm_length_m + p.rotor_radius_m)
}

/// The largest angular acceleration about body x, y, z the rotors of
/// `desc` give about hover, rad/s², on the plant's rotors (the paper's
/// speed range and `k_m / k_f`, [`PlantConfig::for_vehicle`]): every rotor
/// moves by `Δf = min(hover − idle, max − hover)` (the side that saturates
/// first), so `4 (l/√2) Δf / I_xx`, `4 (l/√2) Δf / I_yy`, `4 (k_m/k_f) Δf /
/// I_zz`. On the paper's vehicle: about (197, 99, 6.3) rad/s².
pub fn angular_authority<T: Real>(desc: &VehicleDescription<T>) -> Vector3<T> {
    let q = QuadrotorParams::<T>::assumed();
    let idle_ratio = q.rotor_speed_min / q.rotor_speed_max;
    let t_max = desc.max_thrust_per_rotor_n;
    let idle = t_max * idle_ratio * idle_ratio;
    let hover = desc.weight_n() / lit(4.0);
    let df = (hover - idle).min(t_max - hover);
    let four: T = lit(4.0);
    let lever = desc.arm_length_m / lit::<T>(2.0).sqrt();
    let yaw_lever = q.torque_coefficient / q.thrust_coefficient;
    let i = desc.inertia_kg_m2;
    Vector3::new(
        four * lever * df / i[0],
        four * lever * df / i[1],
        four * yaw_lever * df / i[2],
    )
}

impl<T: Real> PlantConfig<T> {
    /// The plant of the vehicle `desc`, seed `seed`, the ideal plant (no
    /// lab effects: [`PlantConfig::with_realism`] adds them, sized to the
    /// vehicle). `desc` is checked first ([`VehicleDescription::validate`]).
    ///
    /// From the description (module table):
    ///
    /// - **body**: `mass_kg` and the diagonal `inertia_kg_m2`, g = 9.81.
    ///   The mass is the take-off mass *with* the arm, as the paper's
    ///   3.53 kg: the plant's arm is quasi-static (it adds no inertia, its
    ///   weight is part of the mass, [`crate::system`]), so the arm's mass
    ///   never enters the ideal dynamics apart from `mass_kg`, and nothing
    ///   of the arm is scaled;
    /// - **rotors**: `arm_length_m`; the paper's speed range 140..1155 rad/s
    ///   and 30 ms time constant, with `k_f = T_max / ω_max²` (so that
    ///   `k_f ω_max² = max_thrust_per_rotor_n`; on the paper's
    ///   20.010375 N it gives back 1.5e-5 exactly) and `k_m` at the
    ///   paper's `k_m / k_f` (0.016 m);
    /// - **inner loop** at `attitude_loop_hz` ([`Self::inner_rate_hz`]: also
    ///   the IMU's rate and the integration step). The gains of
    ///   [`AttitudeGains::assumed`] are PX4's, in angular-acceleration units
    ///   (attitude P in 1/s, rate P in 1/s, I in 1/s², D dimensionless,
    ///   multiplied by the inertia to give torque): kept on every vehicle.
    ///   The rate integral's limits are not gains: they are PX4's 0.3 of
    ///   full authority as worked out for the paper's rotors and inertia
    ///   ((60, 60, 2) rad/s²), so they are scaled per axis by the vehicle's
    ///   [`angular_authority`] over the paper's, which keeps them the same
    ///   share of what the rotors can give;
    /// - **accelerometer**: the full scale is `accel_full_scale_mps2` taken
    ///   to the nearest whole g (g₀ = 9.80665 m/s², at least 1 g), since
    ///   MEMS ranges are set in g: the descriptions' 160 m/s² is ±16 g
    ///   (156.9 m/s², the paper plant's), the Crazyflie's 235 m/s² is
    ///   ±24 g (235.4 m/s²). Noise and bias are the paper plant's;
    /// - **gyro**: `gyro_full_scale_radps` is not used: the plant's gyro
    ///   does not clip (and the inner loop's rate limits, 220 °/s, are far
    ///   below the 35 rad/s of every preset);
    /// - **crash body**: rotor discs of `rotor_radius_m`; the hull sphere
    ///   (0.15 m) and the rotor plane's height above the CoM (0.04 m)
    ///   scaled by `(arm_length_m + rotor_radius_m)` over the paper's
    ///   (0.4024 m); tilt limit 90°, no ground, the ±1 km box.
    ///
    /// Kept from the paper's plant on every vehicle: the arm (its geometry,
    /// stops and XH430 servos), the accelerometer's noise and bias, the
    /// motion capture (the lab's 100 Hz Vicon: `attitude_loop_hz` must be a
    /// whole multiple of 100 Hz) and the gyro noise (off).
    ///
    /// **The arm on a small vehicle.** The paper's arm weighs 518 g (three
    /// 82 g servos, 272 g of links, platform and tool), 15 % of 3.53 kg.
    /// Kept on the Hummingbird (0.5 kg) it would be 104 % of the take-off
    /// mass, on the PX4 SIH quadrotor (1 kg) 52 %, on the Crazyflie (30 g)
    /// 17 times it: such a vehicle could not carry it. The ideal plant does
    /// not notice (the arm's mass is inside `mass_kg`, and the servos react
    /// no inertia onto the base); what the arm *does* to the base — the tip
    /// force, the contact moment, with the lab effects the shift of its
    /// moving mass ([`LabParams::for_vehicle`], kept at 0.10 kg) — is the
    /// paper's arm's, which is large against a small vehicle's thrust and
    /// torque authority. The arm is kept and not scaled, so that every
    /// vehicle carries the same tool; read the small vehicles' contact
    /// results with this in mind.
    ///
    /// The outer loop's rate `outer_loop_hz` is the [`crate::ClosedLoop`]'s
    /// (`ClosedLoop::new(plant, outer_loop_hz)`), not part of the plant.
    ///
    /// `PlantConfig::for_vehicle(&Vehicle::Paper.description(), seed)` is
    /// [`PlantConfig::paper`]`(seed)`, every field bit for bit (in `f64`).
    pub fn for_vehicle(
        desc: &VehicleDescription<T>,
        seed: u64,
    ) -> Result<Self, PlantVehicleError<T>> {
        desc.validate()?;
        if desc.rotor_count != 4 {
            return Err(PlantVehicleError::RotorCount {
                count: desc.rotor_count,
            });
        }
        let paper = Self::paper(seed);
        let i = desc.inertia_kg_m2;
        let inertia = Matrix3::from_diagonal(&Vector3::new(i[0], i[1], i[2]));
        let body =
            RigidBody::new(desc.mass_kg, lit(GRAVITY), inertia).map_err(PlantVehicleError::Body)?;

        let p = paper.rotors;
        let w = p.rotor_speed_max;
        let k_f = desc.max_thrust_per_rotor_n / (w * w);
        let rotors = QuadrotorParams {
            arm_length_m: desc.arm_length_m,
            thrust_coefficient: k_f,
            torque_coefficient: k_f * (p.torque_coefficient / p.thrust_coefficient),
            ..p
        };
        let (idle, _) = rotors.thrust_limits();
        let hover = desc.weight_n() / lit(4.0);
        if !(idle < hover) {
            return Err(PlantVehicleError::IdleAboveHover {
                idle_thrust_n: idle,
                hover_thrust_n: hover,
            });
        }

        let mut attitude: AttitudeGains<T> = paper.attitude;
        let authority = angular_authority(desc)
            .component_div(&angular_authority(&Vehicle::Paper.description::<T>()));
        attitude.rate_integral_limit = attitude.rate_integral_limit.component_mul(&authority);
        if let Some(w) = desc.tilt_bandwidth_radps {
            // The tilt follows at the description's bandwidth; a rate loop
            // slower than PX4's default is never asked for (it stays at
            // least as fast, scaled up with a faster tilt loop).
            let speed_up = (w / paper.attitude.attitude_p.x).max(T::one());
            attitude.attitude_p.x = w;
            attitude.attitude_p.y = w;
            for i in 0..2 {
                attitude.rate_p[i] *= speed_up;
                attitude.rate_i[i] *= speed_up * speed_up;
            }
        }

        let inner_rate_hz = desc.attitude_loop_hz;
        MotionCapture::<T>::new(paper.mocap, T::one() / inner_rate_hz, Rng::stream(seed, 3))
            .map_err(|_| PlantVehicleError::InnerRate {
                attitude_loop_hz: inner_rate_hz,
                mocap_hz: paper.mocap.rate_hz,
            })?;

        let g0: T = lit(STANDARD_GRAVITY_MPS2);
        let accelerometer = AccelerometerParams {
            full_scale_mps2: (desc.accel_full_scale_mps2 / g0).round().max(T::one()) * g0,
            ..paper.accelerometer
        };

        let size = size_ratio(desc);
        let crash = CrashLimits {
            rotor_disc_radius_m: desc.rotor_radius_m,
            rotor_height_m: paper.crash.rotor_height_m * size,
            hull_radius_m: paper.crash.hull_radius_m * size,
            ..paper.crash
        };

        Ok(Self {
            body,
            rotors,
            attitude,
            accelerometer,
            crash,
            inner_rate_hz,
            vehicle: *desc,
            ..paper
        })
    }
}

impl<T: Real> LabParams<T> {
    /// The lab's imperfections of [`LabParams::cited`] on the vehicle
    /// `desc` ([`LabParams::cited`] itself on the paper's, bit for bit):
    /// what is in absolute units scales with the vehicle where a size law
    /// is physical, the rest is kept.
    ///
    /// Scaled:
    ///
    /// - `rotor_radius_m` (the near-wall pull's ramp, one rotor diameter,
    ///   and the derived inflow): the description's `rotor_radius_m`;
    /// - `mass_error_std_kg`: the paper's weighing precision (±5 g on
    ///   3.53 kg) as a share of the mass, × `mass_kg / 3.53`;
    /// - `com_offset_std_m` (5 mm on the paper's frame): × the vehicle's
    ///   size `(arm_length_m + rotor_radius_m) / 0.4024 m`, as the crash
    ///   body ([`PlantConfig::for_vehicle`]), so the offset stays the same
    ///   share of the rotor lever;
    /// - `gyro_noise_std_radps`: the same noise density at another sample
    ///   rate, × `√(attitude_loop_hz / 1000 Hz)`;
    /// - `accel_vibration_std_mps2`: the same deviation of the reading the
    ///   controller gets (the mean over one outer period) from white
    ///   samples at the inner rate, × `√((attitude_loop_hz / outer_loop_hz)
    ///   / 10)`. The blade-passing frequency behind the cited figure is not
    ///   worked out again: the plant's rotors keep the paper's speed range,
    ///   so their hover speed is no property of the described vehicle.
    ///
    /// Kept: the rotor drag (already per unit mass, multiplied by the
    /// mass), the airflow, air density, battery, misalignment (an angle),
    /// the wall pull's fraction of the thrust and the derived inflow's
    /// scale, and everything of the arm: its servos' resolution and
    /// backlash and **its moving mass, 0.10 kg**, the paper's arm's, which
    /// is 3.3 times a Crazyflie's whole take-off mass and 20 % of a
    /// Hummingbird's (see [`PlantConfig::for_vehicle`] on the arm): its
    /// shift with the extension tilts a small vehicle far harder than the
    /// paper's.
    pub fn for_vehicle(desc: &VehicleDescription<T>) -> Self {
        let p = Vehicle::Paper.description::<T>();
        let c = Self::cited();
        let per_outer =
            (desc.attitude_loop_hz / desc.outer_loop_hz) / (p.attitude_loop_hz / p.outer_loop_hz);
        Self {
            accel_vibration_std_mps2: c.accel_vibration_std_mps2 * per_outer.sqrt(),
            gyro_noise_std_radps: c.gyro_noise_std_radps
                * (desc.attitude_loop_hz / p.attitude_loop_hz).sqrt(),
            mass_error_std_kg: c.mass_error_std_kg * (desc.mass_kg / p.mass_kg),
            rotor_radius_m: desc.rotor_radius_m,
            com_offset_std_m: c.com_offset_std_m * size_ratio(desc),
            ..c
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::quadrotor::Quadrotor;
    use crate::rigid_body::{BodyInput, RigidBodyState};
    use crate::system::{InnerCommand, Plant};
    use crate::Realism;
    use apm_core::kinematics::ArmPose;

    fn desc(v: Vehicle) -> VehicleDescription<f64> {
        v.description()
    }

    #[test]
    fn the_papers_description_gives_the_papers_plant_bit_for_bit() {
        for seed in [0, 1, 7, u64::MAX] {
            let c = PlantConfig::for_vehicle(&desc(Vehicle::Paper), seed).unwrap();
            assert_eq!(c, PlantConfig::paper(seed));
            // == takes 0.0 for -0.0: the printout tells them apart.
            assert_eq!(
                format!("{c:?}"),
                format!("{:?}", PlantConfig::<f64>::paper(seed))
            );
            // The formulas that had to round-trip, one by one.
            let p = PlantConfig::<f64>::paper(seed);
            assert_eq!(c.rotors.thrust_coefficient.to_bits(), 1.5e-5f64.to_bits());
            assert_eq!(c.rotors.torque_coefficient.to_bits(), 2.4e-7f64.to_bits());
            assert_eq!(
                c.accelerometer.full_scale_mps2.to_bits(),
                p.accelerometer.full_scale_mps2.to_bits()
            );
            assert_eq!(
                c.attitude.rate_integral_limit,
                Vector3::new(60.0, 60.0, 2.0)
            );
            assert_eq!(c.crash, CrashLimits::assumed());
            // And with the lab's imperfections.
            assert_eq!(c.with_realism(Realism::Lab), p.with_realism(Realism::Lab));
            assert_eq!(c.with_realism(Realism::Lab), p.with_lab(LabParams::cited()));
        }
        assert_eq!(
            LabParams::for_vehicle(&desc(Vehicle::Paper)),
            LabParams::cited()
        );
    }

    #[test]
    fn every_preset_hovers_at_a_quarter_of_its_weight_per_rotor() {
        for v in Vehicle::ALL {
            let d = desc(v);
            let c = PlantConfig::for_vehicle(&d, 1).unwrap();
            // Mass, inertia and rate read back.
            assert_eq!(c.body.mass(), d.mass_kg, "{v}");
            let i = c.body.inertia();
            assert_eq!([i[(0, 0)], i[(1, 1)], i[(2, 2)]], d.inertia_kg_m2, "{v}");
            assert_eq!(i[(0, 1)], 0.0);
            assert_eq!(c.inner_rate_hz, d.attitude_loop_hz);
            assert_eq!(c.vehicle, d);
            // The per-rotor maximum is the description's.
            let (idle, max) = c.rotors.thrust_limits();
            assert!(
                (max - d.max_thrust_per_rotor_n).abs() <= 1e-14 * d.max_thrust_per_rotor_n,
                "{v}: {max} vs {}",
                d.max_thrust_per_rotor_n
            );
            assert_eq!(c.rotors.arm_length_m, d.arm_length_m);
            // Every rotor at weight/4: no vertical acceleration, no torque.
            let per = d.weight_n() / 4.0;
            assert!(idle < per && per < max, "{v}: {idle} < {per} < {max}");
            let quad = Quadrotor::new(c.rotors, d.weight_n()).unwrap();
            for f in quad.rotor_thrusts() {
                assert!((f - per).abs() <= 1e-12 * per, "{v}: {f} vs {per}");
            }
            let (lambda, tau) = quad.wrench();
            let input = BodyInput {
                force_body: Vector3::new(0.0, 0.0, lambda),
                torque_body: tau,
                ..BodyInput::zero()
            };
            let dt = 1.0 / c.inner_rate_hz;
            let next = c
                .body
                .step_rk4(&RigidBodyState::at_rest(Vector3::zeros()), &input, dt);
            let a_z = next.velocity_world.z / dt;
            assert!(a_z.abs() < 1e-9, "{v}: a_z = {a_z}");
            assert!(next.angular_velocity_body.norm() < 1e-9, "{v}");
            // The mixer splits the hover thrust the same way.
            let (f, sat) = quad.mix(d.weight_n(), &Vector3::zeros());
            assert!(!sat.thrust && !sat.roll_pitch && !sat.yaw, "{v}");
            assert!(f.iter().all(|&x| (x - per).abs() <= 1e-12 * per), "{v}");
        }
    }

    #[test]
    fn the_presets_figures() {
        let cf = PlantConfig::for_vehicle(&desc(Vehicle::Crazyflie), 1).unwrap();
        // 0.14375 N at 1155 rad/s.
        assert!((cf.rotors.thrust_coefficient - 0.14375 / 1155.0 / 1155.0).abs() < 1e-22);
        assert!(
            (cf.rotors.torque_coefficient / cf.rotors.thrust_coefficient - 0.016).abs() < 1e-15
        );
        // ±24 g.
        assert!((cf.accelerometer.full_scale_mps2 - 24.0 * 9.80665).abs() < 1e-12);
        // Hull and rotor plane by (0.043 + 0.0225) / 0.4024.
        let s = 0.0655 / 0.4024;
        assert!((cf.crash.hull_radius_m - 0.15 * s).abs() < 1e-15);
        assert!((cf.crash.rotor_height_m - 0.04 * s).abs() < 1e-15);
        assert_eq!(cf.crash.rotor_disc_radius_m, 0.0225);
        assert_eq!(cf.crash.tilt_limit_rad, core::f64::consts::FRAC_PI_2);
        assert_eq!(cf.inner_rate_hz, 500.0);
        // The integral limits keep their share of the authority.
        let share = |c: &PlantConfig<f64>, d: &VehicleDescription<f64>| {
            c.attitude
                .rate_integral_limit
                .component_div(&angular_authority(d))
        };
        let paper = share(&PlantConfig::paper(1), &desc(Vehicle::Paper));
        assert!((paper.x - 60.0 / 197.1).abs() < 1e-3, "{paper}");
        for v in Vehicle::ALL {
            let d = desc(v);
            let c = PlantConfig::for_vehicle(&d, 1).unwrap();
            assert!((share(&c, &d) - paper).amax() < 1e-12, "{v}");
            // The inner loop's gains themselves are the paper's.
            let (a, b) = (c.attitude, PlantConfig::<f64>::paper(1).attitude);
            assert_eq!(
                (a.attitude_p, a.rate_p, a.rate_i),
                (b.attitude_p, b.rate_p, b.rate_i)
            );
            assert_eq!((a.rate_d, a.max_rate), (b.rate_d, b.max_rate));
        }
        let sih = PlantConfig::for_vehicle(&desc(Vehicle::Px4Sih), 1).unwrap();
        assert_eq!(sih.inner_rate_hz, 400.0);
        assert!((sih.accelerometer.full_scale_mps2 - 16.0 * 9.80665).abs() < 1e-12);
        // The lab's magnitudes on the Crazyflie.
        let lab = LabParams::<f64>::for_vehicle(&desc(Vehicle::Crazyflie));
        let c = LabParams::<f64>::cited();
        assert_eq!(lab.rotor_radius_m, 0.0225);
        assert!((lab.mass_error_std_kg - c.mass_error_std_kg * 0.03 / 3.53).abs() < 1e-18);
        assert!((lab.com_offset_std_m - 0.005 * s).abs() < 1e-15);
        assert!((lab.gyro_noise_std_radps - c.gyro_noise_std_radps * 0.5f64.sqrt()).abs() < 1e-15);
        assert!(
            (lab.accel_vibration_std_mps2 - c.accel_vibration_std_mps2 * 0.5f64.sqrt()).abs()
                < 1e-15
        );
        assert_eq!(lab.arm_moving_mass_kg, c.arm_moving_mass_kg);
        assert!(lab.is_valid());
        let on_cf = cf.with_realism(Realism::Lab);
        assert_eq!(on_cf.lab.unwrap().params, lab);
        // Generic over the float type.
        let f = PlantConfig::<f32>::for_vehicle(&Vehicle::Crazyflie.description(), 1).unwrap();
        assert!((f.rotors.thrust_coefficient - 1.0776e-7).abs() < 1e-10);
        assert!(Plant::new(f).is_ok());
    }

    #[test]
    fn descriptions_the_plant_cannot_take_are_refused() {
        let good = desc(Vehicle::Px4Sih);
        let mut d = good;
        d.mass_kg = -1.0;
        assert_eq!(
            PlantConfig::for_vehicle(&d, 1),
            Err(PlantVehicleError::Description(VehicleError::NotPositive {
                field: "mass_kg",
                value: -1.0
            }))
        );
        let mut d = good;
        d.rotor_count = 6;
        let e = PlantConfig::for_vehicle(&d, 1).unwrap_err();
        assert_eq!(e, PlantVehicleError::RotorCount { count: 6 });
        assert_eq!(
            e.to_string(),
            "rotor_count = 6: the plant is a quad-X (4 rotors)"
        );
        let mut d = good;
        d.attitude_loop_hz = 450.0;
        assert!(matches!(
            PlantConfig::for_vehicle(&d, 1),
            Err(PlantVehicleError::InnerRate { .. })
        ));
        let mut d = good;
        d.max_thrust_per_rotor_n = 200.0;
        assert!(matches!(
            PlantConfig::for_vehicle(&d, 1),
            Err(PlantVehicleError::IdleAboveHover { .. })
        ));
    }

    /// The Crazyflie and PX4 SIH plants under a hover command (weight,
    /// level, the arm held at the workspace centre) for 2 s: finite, no
    /// crash; the ideal plant stays where it started.
    #[test]
    fn small_vehicles_step_under_a_hover_command() {
        for v in [Vehicle::Crazyflie, Vehicle::Px4Sih] {
            let d = desc(v);
            for realism in Realism::ALL {
                let c = PlantConfig::for_vehicle(&d, 3)
                    .unwrap()
                    .with_realism(realism);
                let mut plant = Plant::new(c).unwrap();
                let p0 = Vector3::new(0.0, 0.0, 1.0);
                let centre = ArmPose::workspace_centre();
                plant.reset_hover(p0, 0.0, &centre).unwrap();
                let angles = c.geometry.inverse(&centre).unwrap().servo_angles_rad;
                let cmd = InnerCommand::new(d.weight_n(), [0.0; 3], angles, [0.28; 3]);
                let steps = (2.0 * c.inner_rate_hz) as usize;
                for _ in 0..steps {
                    plant.step(&cmd);
                }
                assert!((plant.time_s() - 2.0).abs() < 1e-9);
                let s = *plant.state();
                assert!(s.is_finite(), "{v} {realism:?}");
                assert!(plant.crash().is_none(), "{v} {realism:?}");
                let m = plant.measurements();
                assert!(
                    m.specific_force_body.iter().all(|x| x.is_finite()),
                    "{v} {realism:?}"
                );
                if realism == Realism::Ideal {
                    let drift = (s.position_world - p0).norm();
                    assert!(drift < 1e-6, "{v}: drifted {drift} m");
                    assert!(s.angular_velocity_body.norm() < 1e-9, "{v}");
                }
            }
        }
    }
}
