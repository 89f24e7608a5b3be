//! Plant model.
