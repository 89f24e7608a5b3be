//! The vehicle a controller flies, as physical facts only: mass, inertia,
//! rotors, thrust, tilt, loop rates and sensor ranges.
//!
//! Every controller's gains are *derived* from a [`VehicleDescription`] and
//! from dimensionless design choices (the paper's law: [`crate::design`]),
//! so that moving to another airframe means describing it, not re-tuning
//! absolute numbers that were right for one 3.53 kg vehicle.
//!
//! The paper gives its vehicle's take-off mass (3.53 kg) and little else;
//! the [`Vehicle::Paper`] preset fills the rest with the figures this
//! workspace's plant already assumes (`apm_plant`), each named below.
//!
//! | field | unit | frame |
//! | --- | --- | --- |
//! | `mass_kg` | kg | |
//! | `inertia_kg_m2` | kg·m², diagonal | body (x forward, y left, z up) |
//! | `rotor_count` | | |
//! | `arm_length_m` | m, CoM to rotor axis | body x-y plane |
//! | `rotor_radius_m` | m | |
//! | `max_thrust_per_rotor_n` | N | along body z |
//! | `max_tilt_rad` | rad, from world z | |
//! | `outer_loop_hz`, `attitude_loop_hz` | Hz | |
//! | `accel_full_scale_mps2` | m/s², specific force | body |
//! | `gyro_full_scale_radps` | rad/s | body |
//! | `tilt_bandwidth_radps` (optional) | rad/s | |
//! | `accel_noise_mps2` (optional) | m/s², 1σ per outer step | body, noisiest axis |
//! | `drag_n_s_per_m` (optional) | N per m/s of airspeed | rotor plane |

use crate::scalar::{lit, Real};
use core::fmt;

/// A vehicle's physical description (TOML through serde; every table and
/// key is checked: an unknown key is an error). Check one with
/// [`VehicleDescription::validate`].
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleDescription<T: Real> {
    /// Take-off mass with the arm, kg.
    pub mass_kg: T,
    /// Principal moments of inertia about the CoM, body axes (x forward,
    /// y left, z up), kg·m².
    pub inertia_kg_m2: [T; 3],
    /// Number of rotors (all parallel to body z).
    pub rotor_count: u8,
    /// Distance from the CoM to each rotor's axis, m (crash detection and
    /// the plant's rotor layout).
    pub arm_length_m: T,
    /// Rotor (propeller) radius, m (crash detection, near-wall effects).
    pub rotor_radius_m: T,
    /// The largest thrust one rotor gives, N. The vehicle's maximum is
    /// `rotor_count` times it ([`VehicleDescription::max_total_thrust_n`]).
    pub max_thrust_per_rotor_n: T,
    /// The largest tilt of body z from world z the vehicle may be asked
    /// for, rad.
    pub max_tilt_rad: T,
    /// The rate the position controller (this library's step) runs at, Hz.
    pub outer_loop_hz: T,
    /// The rate of the autopilot's attitude loop below it, Hz.
    pub attitude_loop_hz: T,
    /// The accelerometer's full scale, m/s² (specific force).
    pub accel_full_scale_mps2: T,
    /// The gyro's full scale, rad/s.
    pub gyro_full_scale_radps: T,
    /// The attitude loop's tilt bandwidth, rad/s: the rate at which the
    /// tilt follows its setpoint (a PX4-style loop's attitude P gain,
    /// `MC_ROLL_P` / `MC_PITCH_P`, when its rate loop is faster). Optional;
    /// missing, PX4's default 6.5 /s, which the simulated plant flies
    /// ([`Self::tilt_bandwidth_radps`]). Given, the plant's inner loop is
    /// retimed to it, and the start check of the position loop against it
    /// ([`crate::design::LateralLoop::check`]) uses it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tilt_bandwidth_radps: Option<T>,
    /// The accelerometer's noise as one outer-loop step reads it: 1σ of
    /// the specific force the controller gets per step (the mean of the
    /// IMU's samples over the step), on its noisiest axis, m/s². Optional;
    /// missing, unknown: no design takes a noise floor from it. Given,
    /// force-pi keeps its contact thresholds above the force estimate's
    /// noise (`apm_baselines::design`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub accel_noise_mps2: Option<T>,
    /// The airframe's linear air drag in the rotor plane, N per m/s of
    /// airspeed (PX4 SIH's `SIH_KDV`). Optional; missing, unknown: no
    /// design takes a drag floor from it. Given, force-pi keeps its
    /// contact threshold above the drag at its contact speed gate, and the
    /// SIH harness sets `SIH_KDV` to it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drag_n_s_per_m: Option<T>,
}

/// PX4's default attitude P gain (`MC_ROLL_P`, `MC_PITCH_P`), 1/s: the
/// tilt bandwidth of a vehicle whose description gives none.
pub const DEFAULT_TILT_BANDWIDTH_RADPS: f64 = 6.5;

/// The descriptions this crate ships, each number with its source.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Vehicle {
    /// The paper's aerial manipulator, 3.53 kg.
    Paper,
    /// UPenn RotorPy's AscTec Hummingbird, 0.5 kg.
    Hummingbird,
    /// The Bitcraze Crazyflie 2.x, 30 g.
    Crazyflie,
    /// PX4 v1.16.2's SIH quadrotor (simulation-in-hardware), 1 kg.
    Px4Sih,
}

impl Vehicle {
    /// Every preset, in listing order.
    pub const ALL: [Vehicle; 4] = [
        Vehicle::Paper,
        Vehicle::Hummingbird,
        Vehicle::Crazyflie,
        Vehicle::Px4Sih,
    ];

    /// Stable lower-case name (`--vehicle NAME`, `vehicle=`).
    pub fn name(self) -> &'static str {
        match self {
            Vehicle::Paper => "paper",
            Vehicle::Hummingbird => "hummingbird",
            Vehicle::Crazyflie => "crazyflie",
            Vehicle::Px4Sih => "px4-sih",
        }
    }

    /// The preset called `name` (as printed by [`Vehicle::name`]).
    pub fn from_name(name: &str) -> Option<Vehicle> {
        Vehicle::ALL.into_iter().find(|v| v.name() == name)
    }

    /// One line for listings.
    pub fn summary(self) -> &'static str {
        match self {
            Vehicle::Paper => {
                "the paper's aerial manipulator, 3.53 kg (the rest as apm_plant assumes)"
            }
            Vehicle::Hummingbird => {
                "AscTec Hummingbird, 0.5 kg (RotorPy 3.0.0 hummingbird_params.py)"
            }
            Vehicle::Crazyflie => {
                "Bitcraze Crazyflie 2.x, 30 g (RotorPy 3.0.0 crazyflie_params.py)"
            }
            Vehicle::Px4Sih => "PX4 v1.16.2 SIH quadrotor, 1 kg (its SIH_* parameters as shipped)",
        }
    }

    /// The description.
    pub fn description<T: Real>(self) -> VehicleDescription<T> {
        let l = lit::<T>;
        match self {
            // Mass: the paper (section V). The rest are the plant's
            // assumptions (apm_plant): inertia diag(0.030, 0.060, 0.085)
            // kg·m² (rigid_body::ASSUMED_INERTIA_DIAG), 4 rotors on 0.25 m
            // arms, k_f 1.5e-5 N/(rad/s)² up to 1155 rad/s, so
            // 1.5e-5 · 1155² = 20.010375 N per rotor
            // (quadrotor::QuadrotorParams::assumed), 6-inch rotors of
            // 0.1524 m radius (realism::LabParams::cited), the paper's
            // 100 Hz motion-capture loop, PX4's 1 kHz attitude-rate loop
            // (system::PlantConfig), tilt 0.6 rad and PX4-class sensor
            // ranges (16 g, 2000 °/s ≈ 35 rad/s: safety::InputLimits).
            Vehicle::Paper => VehicleDescription {
                mass_kg: l(3.53),
                inertia_kg_m2: [l(0.030), l(0.060), l(0.085)],
                rotor_count: 4,
                arm_length_m: l(0.25),
                rotor_radius_m: l(0.1524),
                max_thrust_per_rotor_n: l(20.010375),
                max_tilt_rad: l(0.6),
                outer_loop_hz: l(100.0),
                attitude_loop_hz: l(1000.0),
                accel_full_scale_mps2: l(160.0),
                gyro_full_scale_radps: l(35.0),
                tilt_bandwidth_radps: None,
                accel_noise_mps2: None,
                drag_n_s_per_m: None,
            },
            // RotorPy 3.0.0 (PyPI), rotorpy/vehicles/hummingbird_params.py:
            // mass 0.500 kg; Ixx 3.65e-3, Iyy 3.68e-3, Izz 7.03e-3 kg·m²;
            // num_rotors 4; d = 0.17 m; rotor_radius 0.10 m;
            // k_eta 5.57e-6 N/(rad/s)² up to rotor_speed_max 1500 rad/s, so
            // 5.57e-6 · 1500² = 12.5325 N per rotor. Not in the file
            // (assumed): tilt 0.6 rad as for the paper, a 100 Hz outer and
            // 1 kHz attitude loop (the AscTec autopilot's rate), 16 g and
            // 35 rad/s sensor ranges.
            Vehicle::Hummingbird => VehicleDescription {
                mass_kg: l(0.5),
                inertia_kg_m2: [l(3.65e-3), l(3.68e-3), l(7.03e-3)],
                rotor_count: 4,
                arm_length_m: l(0.17),
                rotor_radius_m: l(0.10),
                max_thrust_per_rotor_n: l(12.5325),
                max_tilt_rad: l(0.6),
                outer_loop_hz: l(100.0),
                attitude_loop_hz: l(1000.0),
                accel_full_scale_mps2: l(160.0),
                gyro_full_scale_radps: l(35.0),
                tilt_bandwidth_radps: None,
                accel_noise_mps2: None,
                drag_n_s_per_m: None,
            },
            // RotorPy 3.0.0, rotorpy/vehicles/crazyflie_params.py: mass
            // 0.03 kg; Ixx = Iyy 1.43e-5, Izz 2.89e-5 kg·m²; num_rotors 4;
            // d = 0.043 m; k_eta 2.3e-8 N/(rad/s)² up to 2500 rad/s, so
            // 2.3e-8 · 2500² = 0.14375 N per rotor (the file: "k_thrust is
            // inferred from 14.5 g thrust at 2500 rad/s"). Not in the file:
            // the rotor radius, 0.0225 m (Bitcraze's 45 mm propellers); the
            // rates, 100 Hz outer and 500 Hz attitude (the Crazyflie
            // firmware's attitude loop); the BMI088's ranges as the
            // firmware sets them, ±24 g (235 m/s²) and ±2000 °/s
            // (35 rad/s); tilt 0.6 rad.
            Vehicle::Crazyflie => VehicleDescription {
                mass_kg: l(0.03),
                inertia_kg_m2: [l(1.43e-5), l(1.43e-5), l(2.89e-5)],
                rotor_count: 4,
                arm_length_m: l(0.043),
                rotor_radius_m: l(0.0225),
                max_thrust_per_rotor_n: l(0.14375),
                max_tilt_rad: l(0.6),
                outer_loop_hz: l(100.0),
                attitude_loop_hz: l(500.0),
                accel_full_scale_mps2: l(235.0),
                gyro_full_scale_radps: l(35.0),
                tilt_bandwidth_radps: None,
                accel_noise_mps2: None,
                drag_n_s_per_m: None,
            },
            // PX4 v1.16.2's SIH quadrotor as shipped in the SITL build
            // (parameters.xml): SIH_MASS 1 kg; SIH_IXX = SIH_IYY 0.025,
            // SIH_IZZ 0.030 kg·m²; SIH_T_MAX 5 N per rotor; 4 rotors;
            // SIH_L_ROLL 0.2 m. Not SIH parameters (assumed): the rotor
            // radius 0.1 m (SIH models none), tilt 0.6 rad (below PX4's
            // MPC_TILTMAX_AIR 45°), 100 Hz offboard setpoints over
            // MAVLink, PX4's 400 Hz rate loop (IMU_GYRO_RATEMAX), and PX4's
            // 16 g / 2000 °/s sensor ranges. The drag is SIH_KDV as
            // shipped, 1.0 N/(m/s) (SIH's `-KDV v`; a fit of the force
            // estimate against the velocity over five flights gave
            // 0.84-0.97). The accelerometer noise is measured: SIH v1.16
            // adds white noise to each sample while armed
            // (`reconstruct_sensors_signals`); HIGHRES_IMU at 200 Hz in
            // hover, the mean of a 100 Hz step's two samples, read 0.18,
            // 0.60 and 0.50 m/s² (1σ, body x, y, z) in a paper-stiff flight.
            Vehicle::Px4Sih => VehicleDescription {
                mass_kg: l(1.0),
                inertia_kg_m2: [l(0.025), l(0.025), l(0.030)],
                rotor_count: 4,
                arm_length_m: l(0.2),
                rotor_radius_m: l(0.1),
                max_thrust_per_rotor_n: l(5.0),
                max_tilt_rad: l(0.6),
                outer_loop_hz: l(100.0),
                attitude_loop_hz: l(400.0),
                accel_full_scale_mps2: l(160.0),
                gyro_full_scale_radps: l(35.0),
                tilt_bandwidth_radps: None,
                accel_noise_mps2: Some(l(0.6)),
                drag_n_s_per_m: Some(l(1.0)),
            },
        }
    }
}

impl fmt::Display for Vehicle {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Why a [`VehicleDescription`] was refused: the field and its value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum VehicleError<T> {
    /// A figure that must be positive and finite is not.
    NotPositive {
        /// The field.
        field: &'static str,
        /// Its value.
        value: T,
    },
    /// Fewer than three rotors cannot hold an attitude.
    RotorCount {
        /// The count given.
        count: u8,
    },
    /// The vehicle cannot lift itself: its maximum total thrust is at most
    /// its weight.
    CannotHover {
        /// `rotor_count · max_thrust_per_rotor_n`, N.
        max_total_thrust_n: T,
        /// `mass_kg · g`, N.
        weight_n: T,
    },
    /// The tilt limit is not in (0, π/2).
    Tilt {
        /// The value, rad.
        value: T,
    },
    /// An optional figure that must be zero or more and finite (a noise,
    /// a drag) is not.
    Negative {
        /// The field.
        field: &'static str,
        /// Its value.
        value: T,
    },
    /// The attitude loop is not faster than the outer loop.
    LoopRates {
        /// Outer loop, Hz.
        outer_hz: T,
        /// Attitude loop, Hz.
        attitude_hz: T,
    },
}

impl<T> VehicleError<T> {
    /// The key of the description that sets the figure at fault (for
    /// [`CannotHover`](Self::CannotHover), the per-rotor thrust; for
    /// [`LoopRates`](Self::LoopRates), the attitude loop's rate).
    pub fn field(&self) -> &'static str {
        match self {
            VehicleError::NotPositive { field, .. } | VehicleError::Negative { field, .. } => field,
            VehicleError::RotorCount { .. } => "rotor_count",
            VehicleError::CannotHover { .. } => "max_thrust_per_rotor_n",
            VehicleError::Tilt { .. } => "max_tilt_rad",
            VehicleError::LoopRates { .. } => "attitude_loop_hz",
        }
    }
}

impl<T: fmt::Display> fmt::Display for VehicleError<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            VehicleError::NotPositive { field, value } => {
                write!(f, "{field} = {value}: must be positive and finite")
            }
            VehicleError::Negative { field, value } => {
                write!(f, "{field} = {value}: must be zero or more and finite")
            }
            VehicleError::RotorCount { count } => {
                write!(f, "rotor_count = {count}: at least 3 rotors")
            }
            VehicleError::CannotHover {
                max_total_thrust_n,
                weight_n,
            } => write!(
                f,
                "rotor_count × max_thrust_per_rotor_n = {max_total_thrust_n} N is not above the weight {weight_n} N: the vehicle cannot hover"
            ),
            VehicleError::Tilt { value } => {
                write!(f, "max_tilt_rad = {value}: must be in (0, π/2)")
            }
            VehicleError::LoopRates {
                outer_hz,
                attitude_hz,
            } => write!(
                f,
                "attitude_loop_hz = {attitude_hz} is not above outer_loop_hz = {outer_hz}"
            ),
        }
    }
}

/// Gravity the descriptions are checked with, m/s² (the library's `g`).
pub const GRAVITY_MPS2: f64 = 9.81;

impl<T: Real> VehicleDescription<T> {
    /// The preset `vehicle`'s description.
    pub fn preset(vehicle: Vehicle) -> Self {
        vehicle.description()
    }

    /// `rotor_count · max_thrust_per_rotor_n`, N.
    pub fn max_total_thrust_n(&self) -> T {
        lit::<T>(f64::from(self.rotor_count)) * self.max_thrust_per_rotor_n
    }

    /// `mass_kg · g`, N.
    pub fn weight_n(&self) -> T {
        self.mass_kg * lit(GRAVITY_MPS2)
    }

    /// The outer loop's step, s.
    pub fn outer_step_s(&self) -> T {
        T::one() / self.outer_loop_hz
    }

    /// The tilt bandwidth given, or PX4's default
    /// ([`DEFAULT_TILT_BANDWIDTH_RADPS`]), rad/s.
    pub fn tilt_bandwidth_radps(&self) -> T {
        self.tilt_bandwidth_radps
            .unwrap_or_else(|| lit(DEFAULT_TILT_BANDWIDTH_RADPS))
    }

    /// Checks every figure; the error names the field and carries its value.
    pub fn validate(&self) -> Result<(), VehicleError<T>> {
        let positive = [
            ("tilt_bandwidth_radps", self.tilt_bandwidth_radps()),
            ("mass_kg", self.mass_kg),
            ("inertia_kg_m2[0]", self.inertia_kg_m2[0]),
            ("inertia_kg_m2[1]", self.inertia_kg_m2[1]),
            ("inertia_kg_m2[2]", self.inertia_kg_m2[2]),
            ("arm_length_m", self.arm_length_m),
            ("rotor_radius_m", self.rotor_radius_m),
            ("max_thrust_per_rotor_n", self.max_thrust_per_rotor_n),
            ("outer_loop_hz", self.outer_loop_hz),
            ("attitude_loop_hz", self.attitude_loop_hz),
            ("accel_full_scale_mps2", self.accel_full_scale_mps2),
            ("gyro_full_scale_radps", self.gyro_full_scale_radps),
        ];
        for (field, value) in positive {
            if !(value > T::zero() && value.is_finite()) {
                return Err(VehicleError::NotPositive { field, value });
            }
        }
        let optional = [
            ("accel_noise_mps2", self.accel_noise_mps2),
            ("drag_n_s_per_m", self.drag_n_s_per_m),
        ];
        for (field, value) in optional {
            if let Some(value) = value {
                if !(value >= T::zero() && value.is_finite()) {
                    return Err(VehicleError::Negative { field, value });
                }
            }
        }
        if self.rotor_count < 3 {
            return Err(VehicleError::RotorCount {
                count: self.rotor_count,
            });
        }
        if !(self.max_total_thrust_n() > self.weight_n()) {
            return Err(VehicleError::CannotHover {
                max_total_thrust_n: self.max_total_thrust_n(),
                weight_n: self.weight_n(),
            });
        }
        if !(self.max_tilt_rad > T::zero() && self.max_tilt_rad < T::frac_pi_2()) {
            return Err(VehicleError::Tilt {
                value: self.max_tilt_rad,
            });
        }
        if !(self.attitude_loop_hz > self.outer_loop_hz) {
            return Err(VehicleError::LoopRates {
                outer_hz: self.outer_loop_hz,
                attitude_hz: self.attitude_loop_hz,
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_validates_and_can_hover_with_margin() {
        for v in Vehicle::ALL {
            let d = VehicleDescription::<f64>::preset(v);
            d.validate().unwrap_or_else(|e| panic!("{v}: {e:?}"));
            let ratio = d.max_total_thrust_n() / d.weight_n();
            assert!(ratio > 1.5, "{v}: thrust-to-weight {ratio}");
            assert_eq!(Vehicle::from_name(v.name()), Some(v));
        }
        // Thrust-to-weight as the sources give it.
        let tw = |v| {
            let d = VehicleDescription::<f64>::preset(v);
            d.max_total_thrust_n() / d.weight_n()
        };
        assert!((tw(Vehicle::Paper) - 80.0415 / (3.53 * 9.81)).abs() < 1e-12);
        assert!((tw(Vehicle::Px4Sih) - 20.0 / 9.81).abs() < 1e-12);
        assert!((tw(Vehicle::Crazyflie) - 0.575 / (0.03 * 9.81)).abs() < 1e-12);
        assert!((tw(Vehicle::Hummingbird) - 50.13 / (0.5 * 9.81)).abs() < 1e-12);
    }

    #[test]
    fn bad_figures_are_refused_with_the_field_and_value() {
        let good = VehicleDescription::<f64>::preset(Vehicle::Px4Sih);
        let mut d = good;
        d.inertia_kg_m2[2] = -0.1;
        assert_eq!(
            d.validate(),
            Err(VehicleError::NotPositive {
                field: "inertia_kg_m2[2]",
                value: -0.1
            })
        );
        let mut d = good;
        d.max_thrust_per_rotor_n = 2.0;
        assert_eq!(
            d.validate(),
            Err(VehicleError::CannotHover {
                max_total_thrust_n: 8.0,
                weight_n: 9.81
            })
        );
        let mut d = good;
        d.rotor_count = 2;
        assert_eq!(d.validate(), Err(VehicleError::RotorCount { count: 2 }));
        let mut d = good;
        d.max_tilt_rad = 2.0;
        assert_eq!(d.validate(), Err(VehicleError::Tilt { value: 2.0 }));
        let mut d = good;
        d.attitude_loop_hz = 50.0;
        let e = d.validate().unwrap_err();
        assert_eq!(
            e.to_string(),
            "attitude_loop_hz = 50 is not above outer_loop_hz = 100"
        );
        // The optional noise and drag may be zero, not negative or NaN.
        let mut d = good;
        d.drag_n_s_per_m = Some(0.0);
        d.accel_noise_mps2 = Some(0.0);
        assert_eq!(d.validate(), Ok(()));
        d.drag_n_s_per_m = Some(-1.0);
        assert_eq!(
            d.validate(),
            Err(VehicleError::Negative {
                field: "drag_n_s_per_m",
                value: -1.0
            })
        );
        d.drag_n_s_per_m = None;
        d.accel_noise_mps2 = Some(f64::NAN);
        let e = d.validate().unwrap_err();
        assert_eq!(e.field(), "accel_noise_mps2");
        assert_eq!(
            e.to_string(),
            "accel_noise_mps2 = NaN: must be zero or more and finite"
        );
        // Each refusal names the key that sets the figure at fault.
        let field = |change: fn(&mut VehicleDescription<f64>)| {
            let mut d = good;
            change(&mut d);
            d.validate().unwrap_err().field()
        };
        assert_eq!(field(|d| d.inertia_kg_m2[2] = -0.1), "inertia_kg_m2[2]");
        assert_eq!(
            field(|d| d.max_thrust_per_rotor_n = 2.0),
            "max_thrust_per_rotor_n"
        );
        assert_eq!(field(|d| d.rotor_count = 2), "rotor_count");
        assert_eq!(field(|d| d.max_tilt_rad = 2.0), "max_tilt_rad");
        assert_eq!(field(|d| d.attitude_loop_hz = 50.0), "attitude_loop_hz");
        let mut d = good;
        d.mass_kg = f64::NAN;
        assert!(matches!(
            d.validate(),
            Err(VehicleError::NotPositive {
                field: "mass_kg",
                ..
            })
        ));
    }
}
