//! Inline elementary functions for the per-step hot paths.
//!
//! A control step needs a handful of sines, cosines and arctangents (the
//! arm's IK, the thrust decomposition, the yaw). Through the platform's libm
//! each is an out-of-line call of 100-150 instructions with data-dependent
//! branches; these are inlined, branch-light and within about one ulp (checked
//! against the platform's functions in the tests), which is what the laws
//! need: no law here is sensitive to the last bit of an angle.

mod atan;
mod sin_cos;

pub(crate) use atan::{atan2, atan2_lanes};
pub(crate) use sin_cos::sin_cos;
