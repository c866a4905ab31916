//! Errors for bad construction parameters and bad checkpoint states.
//!
//! Misuse at run time (a slot out of range, a non-positive priority) is a
//! programming error and panics instead; see the methods' `# Panics`.

/// Why a buffer could not be built or restored.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("capacity must be at least 1, got {0}")]
    InvalidCapacity(usize),
    #[error("observation width must be at least 1, got {0}")]
    InvalidWidth(usize),
    #[error("lambda (priority exponent of Eq. 10) must be finite and >= 0, got {0}")]
    InvalidLambda(f64),
    #[error("invalid replay state: {0}")]
    InvalidState(String),
}
