//! The firmware's `f32` commands against the host's `f64` ones: same
//! outcome (status, or rejection kind and field) at every step, and every
//! value within [`TOLERANCE`].
//!
//! # The tolerance
//!
//! A value passes when `|firmware - host| <= absolute + relative |host|`
//! (attitude and yaw differences wrapped to `(-π, π]` first). The two runs
//! differ only in the float type: the same frames (bit for bit, see
//! [`crate::frames`]), the same code, the configuration's constants rounded
//! to `f32`, and `f32` arithmetic with unit roundoff `u = 2^-24 ≈ 6.0e-8`.
//!
//! - `relative = 2e-5 ≈ 340 u`: a step is a few hundred dependent
//!   operations (rotation, force estimate, admittance filters, eq. 9, the
//!   thrust decomposition's square roots and arctangents, the arm's IK),
//!   and the filters carry the error of earlier steps forward, so a few
//!   hundred `u` is the scale of an honest `f32` result.
//! - `absolute`, per kind of field: the error of a small value that is the
//!   difference of large terms, or that inherits a filter state built from
//!   large inputs, does not scale with the value itself. Each bound is a
//!   generous multiple of `u` times the largest term its computation sees
//!   in this sequence:
//!   - thrust and its components, 1e-3 N: `≈ 200 u` of the largest thrust,
//!     `λ_max = 2.2 m g ≈ 76` N;
//!   - force estimate, 2e-2 N: the 5000 m/s² accelerometer frame makes the
//!     estimator's terms `m |a| ≈ 1.8e4` N (the estimate itself reaches
//!     1.8e3 N), whose `f32` spacing is 2e-3 N, and the low-pass filter
//!     carries that error into later frames (`≈ 20 u` of the largest term);
//!   - reference position, 2e-4 m: the admittance turns that force into
//!     references up to 12 m from the setpoint (`≈ 270 u` of it);
//!   - angles, 5e-5 rad (attitude, yaw, servo angles): the attitude is an
//!     arctangent of thrust components that `f32` holds to a few `u` of
//!     76 N (≈ 5e-6 N) over a thrust of at least `λ_min = 0.1 m g ≈ 3.5`
//!     N, so ≈ 1.5e-6 rad; the servo angles are the arm's IK of a pose
//!     exact to `u`, through a Jacobian of order one;
//!   - torque caps, 1e-9 N·m: configured constants (their `f32` rounding
//!     is inside the relative part).
//!
//! The measured deviations (docs/src/flying.md, "On a microcontroller") use a fraction of
//! this allowance, and it is tight enough to catch a modelling error: a
//! test changes the mass by 0.01 % (3.5 mN of hover thrust) and sees the
//! comparison fail.

use crate::record::{Outcome, StepRecord, FIELDS, FIELD_COUNT};
use core::f64::consts::{PI, TAU};
use core::fmt;

/// `|firmware - host| <= absolute[field] + relative |host|`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tolerance {
    /// Relative part, dimensionless.
    pub relative: f64,
    /// Absolute part per field of [`FIELDS`], in the field's unit.
    pub absolute: [f64; FIELD_COUNT],
}

const THRUST_N: f64 = 1e-3;
const FORCE_N: f64 = 2e-2;
const POSITION_M: f64 = 2e-4;
const ANGLE_RAD: f64 = 5e-5;
const TORQUE_NM: f64 = 1e-9;

/// The tolerance of the module doc.
pub const TOLERANCE: Tolerance = Tolerance {
    relative: 2e-5,
    absolute: [
        THRUST_N, ANGLE_RAD, ANGLE_RAD, ANGLE_RAD, THRUST_N, THRUST_N, THRUST_N, POSITION_M,
        POSITION_M, POSITION_M, ANGLE_RAD, FORCE_N, FORCE_N, FORCE_N, ANGLE_RAD, ANGLE_RAD,
        ANGLE_RAD, TORQUE_NM, TORQUE_NM, TORQUE_NM,
    ],
};

impl Tolerance {
    /// The largest deviation allowed for `field` around the host's value.
    pub fn allowed(&self, field: usize, host: f64) -> f64 {
        self.absolute[field] + self.relative * host.abs()
    }
}

/// Fields compared modulo 2π: the attitude setpoint and the reference yaw
/// (a yaw of π and one of -π are the same command).
const WRAPPED: [usize; 4] = [1, 2, 3, 10];

/// `firmware - host`, wrapped to `(-π, π]` for the attitude and yaw fields.
pub fn deviation(field: usize, host: f64, firmware: f64) -> f64 {
    let d = firmware - host;
    if WRAPPED.contains(&field) && d.abs() > PI {
        d - TAU * libm::round(d / TAU)
    } else {
        d
    }
}

/// The largest deviations seen for one field.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Worst {
    /// Largest `|firmware - host|`, in the field's unit.
    pub deviation: f64,
    /// Largest deviation over the allowed one (`<= 1` passes).
    pub share: f64,
    /// Controller and frame where the share peaked.
    pub at: Option<(usize, usize)>,
}

/// Running comparison of step records; see the module doc.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Comparison {
    tolerance: Tolerance,
    /// Steps compared so far.
    pub steps: usize,
    /// Of which rejected (by both).
    pub rejected: usize,
    /// Per field of [`FIELDS`], the largest share of the allowance used
    /// (controller index as passed to [`Comparison::check`]).
    pub worst: [Worst; FIELD_COUNT],
}

/// Why a firmware record disagrees with the host's.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Mismatch<'a> {
    /// The records are of different steps (an output out of order, or
    /// missing).
    Step {
        /// Host controller and frame.
        host: (&'a str, usize),
        /// Firmware controller and frame.
        firmware: (&'a str, usize),
    },
    /// A different outcome: status, rejection kind or rejected field.
    Outcome {
        /// Controller.
        controller: &'a str,
        /// Frame.
        frame: usize,
        /// The host's status, or rejection kind and field.
        host: (&'a str, &'a str),
        /// The firmware's.
        firmware: (&'a str, &'a str),
    },
    /// A value outside the tolerance.
    Value {
        /// Controller.
        controller: &'a str,
        /// Frame.
        frame: usize,
        /// The field's name ([`FIELDS`]); `"rejected value"` for a
        /// rejection's offending value.
        field: &'static str,
        /// The host's value.
        host: f64,
        /// The firmware's value.
        firmware: f64,
        /// The allowed deviation.
        allowed: f64,
    },
}

impl fmt::Display for Mismatch<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Mismatch::Step { host, firmware } => write!(
                f,
                "expected step {} {}, firmware printed step {} {}",
                host.0, host.1, firmware.0, firmware.1
            ),
            Mismatch::Outcome {
                controller,
                frame,
                host,
                firmware,
            } => write!(
                f,
                "{controller} frame {frame}: host {} {}, firmware {} {}",
                host.0, host.1, firmware.0, firmware.1
            ),
            Mismatch::Value {
                controller,
                frame,
                field,
                host,
                firmware,
                allowed,
            } => write!(
                f,
                "{controller} frame {frame} {field}: host {host}, firmware {firmware}, \
                 deviation {:e} > allowed {allowed:e}",
                (firmware - host).abs()
            ),
        }
    }
}

impl core::error::Error for Mismatch<'_> {}

impl Comparison {
    /// An empty comparison against `tolerance`.
    pub fn new(tolerance: Tolerance) -> Self {
        Self {
            tolerance,
            steps: 0,
            rejected: 0,
            worst: [Worst::default(); FIELD_COUNT],
        }
    }

    /// The tolerance in use.
    pub fn tolerance(&self) -> &Tolerance {
        &self.tolerance
    }

    /// Compares one step; `controller` indexes [`Worst::at`].
    pub fn check<'a>(
        &mut self,
        controller: usize,
        host: &StepRecord<'a>,
        firmware: &StepRecord<'a>,
    ) -> Result<(), Mismatch<'a>> {
        if host.controller != firmware.controller || host.frame != firmware.frame {
            return Err(Mismatch::Step {
                host: (host.controller, host.frame),
                firmware: (firmware.controller, firmware.frame),
            });
        }
        let (name, frame) = (host.controller, host.frame);
        let outcome = |o: &Outcome<'a>| match *o {
            Outcome::Command { status, .. } => (status, ""),
            Outcome::Rejected { kind, field, .. } => (kind, field),
        };
        let different = Mismatch::Outcome {
            controller: name,
            frame,
            host: outcome(&host.outcome),
            firmware: outcome(&firmware.outcome),
        };
        match (&host.outcome, &firmware.outcome) {
            (
                Outcome::Command {
                    status: hs,
                    values: hv,
                },
                Outcome::Command {
                    status: fs,
                    values: fv,
                },
            ) => {
                if hs != fs {
                    return Err(different);
                }
                // Every field is checked before the step counts, so the
                // statistics only ever hold passing steps.
                let mut deviations = [(0.0, 0.0); FIELD_COUNT];
                for i in 0..FIELD_COUNT {
                    let d = deviation(i, hv[i], fv[i]).abs();
                    let allowed = self.tolerance.allowed(i, hv[i]);
                    // `!(d <= allowed)` also refuses a NaN on either side.
                    if !(d <= allowed) {
                        return Err(Mismatch::Value {
                            controller: name,
                            frame,
                            field: FIELDS[i],
                            host: hv[i],
                            firmware: fv[i],
                            allowed,
                        });
                    }
                    deviations[i] = (d, d / allowed);
                }
                for (w, (d, share)) in self.worst.iter_mut().zip(deviations) {
                    w.deviation = w.deviation.max(d);
                    if w.at.is_none() || share > w.share {
                        w.share = share;
                        w.at = Some((controller, frame));
                    }
                }
            }
            (
                Outcome::Rejected {
                    kind: hk,
                    value: hv,
                    field: hf,
                },
                Outcome::Rejected {
                    kind: fk,
                    value: fv,
                    field: ff,
                },
            ) => {
                if hk != fk || hf != ff {
                    return Err(different);
                }
                if !same_offending_value(*hv, *fv, self.tolerance.relative) {
                    return Err(Mismatch::Value {
                        controller: name,
                        frame,
                        field: "rejected value",
                        host: hv.unwrap_or(f64::NAN),
                        firmware: fv.unwrap_or(f64::NAN),
                        allowed: self.tolerance.relative * hv.map_or(0.0, f64::abs),
                    });
                }
                self.rejected += 1;
            }
            _ => return Err(different),
        }
        self.steps += 1;
        Ok(())
    }

    /// The largest share of the allowance any field used.
    pub fn worst_share(&self) -> f64 {
        self.worst.iter().map(|w| w.share).fold(0.0, f64::max)
    }
}

/// The offending input of a rejection: equal, both NaN, equal infinities,
/// or (a quaternion's norm, computed) within the relative tolerance.
fn same_offending_value(host: Option<f64>, firmware: Option<f64>, relative: f64) -> bool {
    match (host, firmware) {
        (None, None) => true,
        (Some(h), Some(f)) => {
            (h.is_nan() && f.is_nan()) || h == f || (f - h).abs() <= relative * h.abs()
        }
        _ => false,
    }
}
