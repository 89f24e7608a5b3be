//! # apm-tests
//!
//! Cross-crate integration and property tests of apm, in `tests/tests/`:
//! kinematics round-trips (IK → FK, loop closure, Jacobian against finite
//! differences, virtual work), the laws' closed-form steady states, the
//! QP variant's equivalence with the paper's law when no constraint is active
//! (with a CasADi oracle under `tests/oracle/`), the no-allocation and
//! bad-input contracts over every registered controller, and the closed-loop
//! scenarios' paper behaviour.
//!
//! The library holds what the property tests share with the cargo-fuzz
//! targets under `fuzz/`:
//!
//! - [`frames`]: hostile step inputs decoded from bytes;
//! - [`lockstep`]: every registered controller held to the safety contract
//!   frame by frame (output invariant, a rejection changes nothing, invalid
//!   input rejected alike);
//! - [`replies`]: the same contract for `apm step`'s JSON lines and for
//!   configurations loaded from TOML.
//!
//! Its one binary, `firmware-replay` (`src/bin/`), is the host's side of the
//! firmware example (`scripts/firmware-check`).

pub mod frames;
pub mod lockstep;
pub mod replies;
