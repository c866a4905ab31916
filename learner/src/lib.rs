//! The learning core: the six methods of the paper (CACLA, CACER, CACER-P, CACER-DP,
//! DDPG, Imitation) over the `nn` networks and the `replay` buffers, the in-process
//! trainer, the Table 2 evaluation, checkpoints and the paper's experiment.
#![warn(missing_docs)]

pub mod calibration;
pub mod checkpoint;
pub mod config;
pub mod curve;
pub mod diagnostics;
pub mod eval;
pub mod experiment;
pub mod flock_experiment;
pub mod learner_core;
pub mod method;
pub mod methods;
pub mod nets;
pub mod pair_worker;
pub mod run_config;
pub mod schedule;
pub mod td_sign;
pub mod trainer;

pub use config::LearnerConfig;
pub use curve::{CURVE_BLOCK, Curve, CurvePoint};
pub use eval::{EvalResult, evaluate};
pub use method::{DEFAULT_METHOD, Method, MethodKind, build};
pub use run_config::RunConfig;
pub use schedule::Schedule;
pub use trainer::{Progress, TrainOptions, Trainer};
