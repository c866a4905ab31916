//! Small MLPs for the actor and the critic: one flat f32 parameter buffer, forward,
//! backward, Adam, and safetensors policy files. Single-threaded by design: the
//! learner runs one network update per environment step, and the nets are small.

pub mod adam;
mod error;
mod kernels;
mod loops;
mod loss;
pub mod mlp;
pub mod policy_file;
mod policy_format;
mod spec;
mod workspace;

pub use adam::*;
pub use error::NnError;
pub use mlp::*;
pub use policy_file::*;
pub use workspace::Workspace;
