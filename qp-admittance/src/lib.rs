//! placeholder crate doc
