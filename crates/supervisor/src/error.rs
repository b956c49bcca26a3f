//! The supervisor's error type.

/// A message for the operator: what failed and why.
pub type Error = Box<dyn std::error::Error>;
