//! Control laws of the paper, section IV.
