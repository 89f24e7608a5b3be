//! The paper's controller.
