//! Small MLPs for the actor and the critic: one flat f32 parameter buffer, forward,
//! backward, Adam, and safetensors policy files, on the crate's own FMA kernels.

pub mod adam;
mod error;
pub mod flops;
mod gemm;
mod kernels;
mod loops;
mod loss;
pub mod mlp;
pub mod pair;
mod passes;
pub mod peak;
pub mod policy_file;
mod policy_format;
mod spec;
mod workspace;

pub use adam::*;
pub use error::NnError;
pub use mlp::*;
pub use pair::PairWorker;
pub use policy_file::*;
pub use workspace::Workspace;
