//! Unit tests of the kinematics.
