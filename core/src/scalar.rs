//! The scalar bound every law and model in the crate is generic over.

use nalgebra::RealField;

/// The float type of the crate: a nalgebra real field that is `Copy`
/// (f32 and f64). Blanket-implemented, so users never name it.
pub trait Real: RealField + Copy {}

impl<T: RealField + Copy> Real for T {}

/// A literal in the working float type: `lit::<T>(9.81)`.
#[inline(always)]
pub fn lit<T: Real>(x: f64) -> T {
    nalgebra::convert(x)
}

/// Whether every entry of a slice is finite.
#[inline]
pub fn all_finite<T: Real>(values: &[T]) -> bool {
    values.iter().all(|v| v.is_finite())
}
