//! One error type for the crate. Every message says what was expected and what was
//! found, because a policy file is often loaded far from where it was written.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum NnError {
    #[error("invalid MLP spec: {0}")]
    InvalidSpec(String),

    #[error("parameter buffer has {found} values, the spec {sizes:?} needs {expected}")]
    ParamLen { sizes: Vec<usize>, expected: usize, found: usize },

    #[error("{action} {path}")]
    Io { action: &'static str, path: PathBuf, source: std::io::Error },

    #[error("not a readable safetensors file: {0}")]
    NotSafetensors(String),

    #[error("policy file has no \"{key}\" entry in its __metadata__")]
    MissingMetadata { key: String },

    #[error("policy file metadata \"{key}\" = {found:?}: expected {expected}")]
    BadMetadata { key: String, expected: String, found: String },

    #[error("metadata key \"{0}\" is reserved for the file format; choose another name")]
    ReservedMetadataKey(String),

    #[error("policy file has no tensor \"{name}\" (expected shape {expected:?} from sizes {sizes:?})")]
    MissingTensor { name: String, expected: Vec<usize>, sizes: Vec<usize> },

    #[error("policy file has tensor \"{name}\", which sizes {sizes:?} do not account for")]
    UnexpectedTensor { name: String, sizes: Vec<usize> },

    #[error("tensor \"{name}\" has shape {found:?}, expected {expected:?} (sizes {sizes:?})")]
    TensorShape { name: String, expected: Vec<usize>, found: Vec<usize>, sizes: Vec<usize> },

    #[error("tensor \"{name}\" has dtype {found}, expected F32")]
    TensorDtype { name: String, found: String },

    #[error("{what} holds a non-finite value {value} at index {index}")]
    NonFinite { what: String, index: usize, value: f32 },

    #[error("input_scale has {found} entries, the network has {expected} inputs")]
    InputScaleLen { expected: usize, found: usize },

    #[error("architecture mismatch: expected {expected}, found {found}")]
    ArchitectureMismatch { expected: String, found: String },
}
