//! Link dimensions, servo range and mounting of the arm: the configuration
//! ([`GeometryConfig`], serialisable, unchecked), its presets, and the
//! validated [`Geometry`] every kinematic function is a method of.
//!
//! Paper section III-A-2 names r, b, l, L but gives no values; the two
//! presets and the mounting defaults are assumptions documented in
//! `shared/design/KINEMATICS.md`.

use crate::rotation::from_rpy;
use crate::scalar::{lit, Real};
use core::fmt;
use nalgebra::{Matrix3, Vector3};

/// The scaled condition number of `G_x` (see
/// [`crate::kinematics::ArmJacobian::condition`]) above which
/// [`Geometry::servo_torques`] and [`Geometry::servo_torques_for_tip_force`]
/// refuse a pose. Over its reachable part of the paper's box the Default
/// preset stays below 30 and the Authors preset below 150; 1e3 refuses
/// torques amplified a thousandfold by a nearly parallel-singular arm.
/// Change it per geometry with [`Geometry::with_max_condition`].
pub const DEFAULT_MAX_CONDITION: f64 = 1e3;

/// A named link set.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Preset {
    /// r = 0.04, b = 0.03, l = 0.07, L = 0.18 m (KINEMATICS.md, "Default
    /// geometry"): reaches most of the paper's box with one sign of
    /// `det G_x`. An assumption: the paper gives no dimensions.
    Default,
    /// r = 0.08, b = 0.063, l = 0.06, L = 0.18 m: the authors' public
    /// configuration, re-expressed in this crate's convention (z_e > 0).
    /// Reaches only part of the box with servos in [-π/2, π/2].
    Authors,
}

impl Preset {
    /// Every preset, in listing order.
    pub const ALL: [Preset; 2] = [Preset::Default, Preset::Authors];

    /// Stable lower-case name (CLI, file names, JSON).
    pub fn name(self) -> &'static str {
        match self {
            Preset::Default => "default",
            Preset::Authors => "authors",
        }
    }

    /// The preset called `name` (as printed by [`Preset::name`]).
    pub fn from_name(name: &str) -> Option<Preset> {
        Preset::ALL.into_iter().find(|p| p.name() == name)
    }

    /// One-line description for listings.
    pub fn description(self) -> &'static str {
        match self {
            Preset::Default => "r 0.04, b 0.03, l 0.07, L 0.18 m (KINEMATICS.md default, assumed)",
            Preset::Authors => "r 0.08, b 0.063, l 0.06, L 0.18 m (authors' public configuration)",
        }
    }
}

impl fmt::Display for Preset {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The arm's dimensions and mounting, as configured (unchecked). Build a
/// [`Geometry`] from it to use it.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GeometryConfig<T: Real> {
    /// Platform (end-effector) radius r: |A_i - E|, m.
    pub r: T,
    /// Base radius b: |C_i - M|, m.
    pub b: T,
    /// Proximal (servo) link length l: |B_i - C_i|, m.
    pub l: T,
    /// Distal link length L: |A_i - B_i|, m.
    pub big_l: T,
    /// Lower servo limit, rad (paper: -π/2).
    pub servo_min_rad: T,
    /// Upper servo limit, rad (paper: π/2).
    pub servo_max_rad: T,
    /// Position of the manipulator frame M in the body frame, `B p_M`
    /// (paper eq. 1), m. Assumed (0.25, 0, 0.05): the paper mounts the arm
    /// forward of the propellers and above the CoM but gives no figure.
    pub mount_position_body: [T; 3],
    /// Orientation of M in the body frame, `B R_M` (eqs. 1, 2), as Z-Y-X
    /// roll, pitch, yaw (rad). Assumed (0, π/2, 0), i.e. `R_M = R_y(π/2)`:
    /// the arm's extension axis z_M points along body x.
    pub mount_rpy_body: [T; 3],
    /// Distance from the platform centre E along z_E to the tool tip, m.
    /// Assumed 0.03 m (the paper's sensor payload is not dimensioned).
    pub tool_length: T,
}

impl<T: Real> GeometryConfig<T> {
    /// The configuration of a preset, with the mounting and tool defaults.
    pub fn preset(preset: Preset) -> Self {
        let (r, b, l, big_l) = match preset {
            Preset::Default => (0.04, 0.03, 0.07, 0.18),
            Preset::Authors => (0.08, 0.063, 0.06, 0.18),
        };
        Self {
            r: lit(r),
            b: lit(b),
            l: lit(l),
            big_l: lit(big_l),
            servo_min_rad: -T::frac_pi_2(),
            servo_max_rad: T::frac_pi_2(),
            mount_position_body: [lit(0.25), T::zero(), lit(0.05)],
            mount_rpy_body: [T::zero(), T::frac_pi_2(), T::zero()],
            tool_length: lit(0.03),
        }
    }

    /// KINEMATICS.md's singularity-crossing example: r 0.04, b 0.05,
    /// l 0.08, L 0.16 m on the default mounting, tool and servo range.
    /// `det G_x` changes sign inside the paper's workspace box, so the
    /// forward kinematics has two assembly modes there and the torque map
    /// meets a parallel singularity. Not a flying preset: the tests and
    /// the QP's configuration check use it as the geometry to refuse.
    pub fn singularity_crossing() -> Self {
        Self {
            r: lit(0.04),
            b: lit(0.05),
            l: lit(0.08),
            big_l: lit(0.16),
            ..Self::preset(Preset::Default)
        }
    }

    /// Checks the configuration; see [`Geometry::new`].
    pub fn build(self) -> Result<Geometry<T>, GeometryError<T>> {
        Geometry::new(self)
    }
}

impl<T: Real> Default for GeometryConfig<T> {
    fn default() -> Self {
        Self::preset(Preset::Default)
    }
}

/// Why a [`GeometryConfig`] was refused. Every variant carries the value.
#[non_exhaustive]
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum GeometryError<T> {
    /// A field is NaN or infinite.
    NonFinite {
        /// Which field.
        field: &'static str,
        /// The offending value.
        value: T,
    },
    /// A link length or radius is zero or negative.
    NonPositiveLength {
        /// Which field (`r`, `b`, `l`, `big_l`).
        field: &'static str,
        /// The offending value, m.
        value: T,
    },
    /// The tool length is negative.
    NegativeToolLength {
        /// The offending value, m.
        value: T,
    },
    /// The distal link cannot close a leg at the neutral orientation for any
    /// extension: `L + l <= |r - b|` (the radial gap alone is longer than
    /// both links stretched out).
    DistalTooShort {
        /// The configured distal length L, m.
        big_l: T,
        /// The length L must exceed, `|r - b| - l`, m.
        min_exclusive: T,
    },
    /// The servo range is not `-π < min < max <= π`.
    ServoRange {
        /// Configured lower limit, rad.
        min: T,
        /// Configured upper limit, rad.
        max: T,
    },
    /// The singularity threshold is not finite and at least 1.
    MaxCondition {
        /// The offending value.
        value: T,
    },
}

impl<T: fmt::Display> fmt::Display for GeometryError<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            GeometryError::NonFinite { field, value } => {
                write!(f, "geometry field {field} is not finite ({value})")
            }
            GeometryError::NonPositiveLength { field, value } => {
                write!(f, "geometry length {field} = {value} m is not positive")
            }
            GeometryError::NegativeToolLength { value } => {
                write!(f, "tool length {value} m is negative")
            }
            GeometryError::DistalTooShort { big_l, min_exclusive } => write!(
                f,
                "distal link L = {big_l} m cannot close a leg: it must exceed |r - b| - l = {min_exclusive} m"
            ),
            GeometryError::ServoRange { min, max } => write!(
                f,
                "servo range [{min}, {max}] rad is not -pi < min < max <= pi"
            ),
            GeometryError::MaxCondition { value } => {
                write!(f, "max condition {value} is not a finite number >= 1")
            }
        }
    }
}

impl<T: fmt::Debug + fmt::Display> core::error::Error for GeometryError<T> {}

/// A validated arm geometry: the configuration plus the derived constants
/// the kinematic functions use. Construct with [`Geometry::new`] or
/// [`Geometry::preset`]; every kinematic routine is a method of it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Geometry<T: Real> {
    config: GeometryConfig<T>,
    mount_rotation_body: Matrix3<T>,
    max_condition: T,
    /// cos and sin of the servo range's midpoint, cos of its half width.
    servo_mid_trig: (T, T, T),
    /// `(L² - l², 1 / (2 l))` for `c_i = (L² - l² - a_i² - b_i²) / (2 l)`.
    closure_constants: (T, T),
}

impl<T: Real> Geometry<T> {
    /// Validates `config`: every field finite, `r, b, l, L > 0`,
    /// `tool_length >= 0`, `L > |r - b| - l` (some extension closes every leg
    /// at the neutral orientation), `-π < servo_min < servo_max <= π`.
    pub fn new(config: GeometryConfig<T>) -> Result<Self, GeometryError<T>> {
        let c = &config;
        let scalars = [
            ("r", c.r),
            ("b", c.b),
            ("l", c.l),
            ("big_l", c.big_l),
            ("servo_min_rad", c.servo_min_rad),
            ("servo_max_rad", c.servo_max_rad),
            ("mount_position_body[0]", c.mount_position_body[0]),
            ("mount_position_body[1]", c.mount_position_body[1]),
            ("mount_position_body[2]", c.mount_position_body[2]),
            ("mount_rpy_body[0]", c.mount_rpy_body[0]),
            ("mount_rpy_body[1]", c.mount_rpy_body[1]),
            ("mount_rpy_body[2]", c.mount_rpy_body[2]),
            ("tool_length", c.tool_length),
        ];
        for (field, value) in scalars {
            if !value.is_finite() {
                return Err(GeometryError::NonFinite { field, value });
            }
        }
        for (field, value) in [("r", c.r), ("b", c.b), ("l", c.l), ("big_l", c.big_l)] {
            if value <= T::zero() {
                return Err(GeometryError::NonPositiveLength { field, value });
            }
        }
        if c.tool_length < T::zero() {
            return Err(GeometryError::NegativeToolLength {
                value: c.tool_length,
            });
        }
        let min_exclusive = (c.r - c.b).abs() - c.l;
        if c.big_l <= min_exclusive {
            return Err(GeometryError::DistalTooShort {
                big_l: c.big_l,
                min_exclusive,
            });
        }
        // (Finite already.)
        if c.servo_min_rad <= -T::pi()
            || c.servo_min_rad >= c.servo_max_rad
            || c.servo_max_rad > T::pi()
        {
            return Err(GeometryError::ServoRange {
                min: c.servo_min_rad,
                max: c.servo_max_rad,
            });
        }
        Ok(Self::from_checked(config))
    }

    /// The validated geometry of a preset (presets always validate).
    pub fn preset(preset: Preset) -> Self {
        Self::from_checked(GeometryConfig::preset(preset))
    }

    fn from_checked(config: GeometryConfig<T>) -> Self {
        let [roll, pitch, yaw] = config.mount_rpy_body;
        let half = lit::<T>(0.5);
        let mid = (config.servo_min_rad + config.servo_max_rad) * half;
        let half_width = (config.servo_max_rad - config.servo_min_rad) * half;
        let (sin_mid, cos_mid) = mid.sin_cos();
        Self {
            config,
            mount_rotation_body: from_rpy(roll, pitch, yaw),
            max_condition: lit(DEFAULT_MAX_CONDITION),
            servo_mid_trig: (cos_mid, sin_mid, half_width.cos()),
            closure_constants: (
                config.big_l * config.big_l - config.l * config.l,
                T::one() / (config.l + config.l),
            ),
        }
    }

    /// The same geometry with another singularity threshold for the torque
    /// maps (default [`DEFAULT_MAX_CONDITION`]); must be finite and >= 1.
    pub fn with_max_condition(mut self, max_condition: T) -> Result<Self, GeometryError<T>> {
        if !max_condition.is_finite() || max_condition < T::one() {
            return Err(GeometryError::MaxCondition {
                value: max_condition,
            });
        }
        self.max_condition = max_condition;
        Ok(self)
    }

    /// `(cos mid, sin mid, cos half-width)` of the servo range.
    #[inline]
    pub(crate) fn servo_mid_trig(&self) -> (T, T, T) {
        self.servo_mid_trig
    }

    /// `(L² - l², 1 / (2 l))`.
    #[inline]
    pub(crate) fn closure_constants(&self) -> (T, T) {
        self.closure_constants
    }

    /// The configuration this geometry was built from.
    #[inline]
    pub fn config(&self) -> &GeometryConfig<T> {
        &self.config
    }
    /// Platform radius r, m.
    #[inline]
    pub fn r(&self) -> T {
        self.config.r
    }
    /// Base radius b, m.
    #[inline]
    pub fn b(&self) -> T {
        self.config.b
    }
    /// Proximal link length l, m.
    #[inline]
    pub fn l(&self) -> T {
        self.config.l
    }
    /// Distal link length L, m.
    #[inline]
    pub fn big_l(&self) -> T {
        self.config.big_l
    }
    /// Servo range `[min, max]`, rad.
    #[inline]
    pub fn servo_range_rad(&self) -> (T, T) {
        (self.config.servo_min_rad, self.config.servo_max_rad)
    }
    /// Tool length (centre E to tip along z_E), m.
    #[inline]
    pub fn tool_length(&self) -> T {
        self.config.tool_length
    }
    /// The torque maps' singularity threshold on the scaled condition number.
    #[inline]
    pub fn max_condition(&self) -> T {
        self.max_condition
    }
    /// `B p_M` (eq. 1), m.
    #[inline]
    pub fn mount_position_body(&self) -> Vector3<T> {
        Vector3::from(self.config.mount_position_body)
    }
    /// `B R_M` (eqs. 1, 2).
    #[inline]
    pub fn mount_rotation_body(&self) -> Matrix3<T> {
        self.mount_rotation_body
    }
}

/// One of the three legs (KINEMATICS.md's table). Legs 1 and 3 end in
/// universal joints on the x axis, leg 2 in the spherical joint on +y.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Leg {
    /// Leg 1: C_1 = (b, 0, 0), radial direction +x.
    One,
    /// Leg 2: C_2 = (0, b, 0), radial direction +y (spherical joint).
    Two,
    /// Leg 3: C_3 = (-b, 0, 0), radial direction -x.
    Three,
}

impl Leg {
    /// The legs in order.
    pub const ALL: [Leg; 3] = [Leg::One, Leg::Two, Leg::Three];

    /// Array index 0..=2.
    #[inline]
    pub fn index(self) -> usize {
        self as usize
    }

    /// The paper's number 1..=3.
    #[inline]
    pub fn number(self) -> u8 {
        self as u8 + 1
    }
}

impl fmt::Display for Leg {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "leg {}", self.number())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_validate_and_round_trip_names() {
        for p in Preset::ALL {
            let cfg = GeometryConfig::<f64>::preset(p);
            let g = Geometry::new(cfg).expect("preset validates");
            assert_eq!(g, Geometry::preset(p));
            assert_eq!(Preset::from_name(p.name()), Some(p));
        }
        assert_eq!(Preset::from_name("Default"), None);
        let d = Geometry::<f64>::preset(Preset::Default);
        assert_eq!((d.r(), d.b(), d.l(), d.big_l()), (0.04, 0.03, 0.07, 0.18));
        let a = Geometry::<f64>::preset(Preset::Authors);
        assert_eq!((a.r(), a.b(), a.l(), a.big_l()), (0.08, 0.063, 0.06, 0.18));
    }

    #[test]
    fn default_mount_points_the_arm_along_body_x() {
        let g = Geometry::<f64>::preset(Preset::Default);
        let z_m_in_body = g.mount_rotation_body() * Vector3::z();
        assert!((z_m_in_body - Vector3::x()).norm() < 1e-15);
        assert_eq!(g.mount_position_body(), Vector3::new(0.25, 0.0, 0.05));
    }

    #[test]
    fn errors_carry_the_offending_value() {
        let base = GeometryConfig::<f64>::preset(Preset::Default);
        let e = Geometry::new(GeometryConfig { l: -0.01, ..base }).unwrap_err();
        assert_eq!(
            e,
            GeometryError::NonPositiveLength {
                field: "l",
                value: -0.01
            }
        );
        let e = Geometry::new(GeometryConfig { r: 0.0, ..base }).unwrap_err();
        assert_eq!(
            e,
            GeometryError::NonPositiveLength {
                field: "r",
                value: 0.0
            }
        );
        let e = Geometry::new(GeometryConfig {
            b: f64::INFINITY,
            ..base
        })
        .unwrap_err();
        assert_eq!(
            e,
            GeometryError::NonFinite {
                field: "b",
                value: f64::INFINITY
            }
        );
        match Geometry::new(GeometryConfig {
            mount_rpy_body: [0.0, f64::NAN, 0.0],
            ..base
        }) {
            Err(GeometryError::NonFinite {
                field: "mount_rpy_body[1]",
                value,
            }) => assert!(value.is_nan()),
            other => panic!("expected NonFinite, got {other:?}"),
        }
        let e = Geometry::new(GeometryConfig {
            tool_length: -0.001,
            ..base
        })
        .unwrap_err();
        assert_eq!(e, GeometryError::NegativeToolLength { value: -0.001 });
        // |r - b| = 0.3, l = 0.1: L must exceed 0.2.
        let far = GeometryConfig {
            r: 0.4,
            b: 0.1,
            l: 0.1,
            big_l: 0.2,
            ..base
        };
        match Geometry::new(far) {
            Err(GeometryError::DistalTooShort {
                big_l,
                min_exclusive,
            }) => {
                assert_eq!(big_l, 0.2);
                assert!((min_exclusive - 0.2).abs() < 1e-15);
            }
            other => panic!("expected DistalTooShort, got {other:?}"),
        }
        assert!(Geometry::new(GeometryConfig {
            big_l: 0.2001,
            ..far
        })
        .is_ok());
        let e = Geometry::new(GeometryConfig {
            servo_min_rad: 0.5,
            servo_max_rad: 0.5,
            ..base
        })
        .unwrap_err();
        assert_eq!(e, GeometryError::ServoRange { min: 0.5, max: 0.5 });
        let e = Geometry::new(GeometryConfig {
            servo_min_rad: -core::f64::consts::PI,
            ..base
        })
        .unwrap_err();
        assert_eq!(
            e,
            GeometryError::ServoRange {
                min: -core::f64::consts::PI,
                max: core::f64::consts::FRAC_PI_2
            }
        );
        assert!(Geometry::new(GeometryConfig {
            servo_max_rad: core::f64::consts::PI,
            ..base
        })
        .is_ok());
        let g = Geometry::new(base).unwrap();
        assert_eq!(
            g.with_max_condition(0.5).unwrap_err(),
            GeometryError::MaxCondition { value: 0.5 }
        );
        assert_eq!(g.with_max_condition(50.0).unwrap().max_condition(), 50.0);
    }

    #[cfg(feature = "std")]
    #[test]
    fn errors_display_the_value() {
        let base = GeometryConfig::<f64>::preset(Preset::Default);
        let e = Geometry::new(GeometryConfig {
            big_l: -2.5,
            ..base
        })
        .unwrap_err();
        let s = std::format!("{e}");
        assert!(s.contains("big_l") && s.contains("-2.5"), "{s}");
    }

    #[test]
    fn legs_number_from_one() {
        assert_eq!(Leg::ALL.map(Leg::number), [1, 2, 3]);
        assert_eq!(Leg::ALL.map(Leg::index), [0, 1, 2]);
    }
}
