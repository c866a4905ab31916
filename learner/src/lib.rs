//! The learning core: the six methods of the paper (CACLA, CACER, CACER-P, CACER-DP,
//! DDPG, Imitation) over the `nn` networks and the `replay` buffers, the in-process
//! trainer, the Table 2 evaluation and checkpoints; beside them, in `experiments/`, the
//! paper's experiments and the project's own.
#![warn(missing_docs)]

pub mod checkpoint;
pub mod config;
pub mod curve;
pub mod diagnostics;
pub mod episodes;
pub mod eval;
pub mod experiments;
pub mod learner_core;
pub mod method;
pub mod methods;
pub mod nets;
pub mod pair_worker;
pub mod run_config;
pub mod schedule;
pub mod trainer;

// The experiments' old paths (`learner::td_sign`, ...), which the commands use.
pub use experiments::{calibration, experiment, flock_experiment, td_sign};

pub use config::LearnerConfig;
pub use curve::{CURVE_BLOCK, Curve, CurvePoint};
pub use eval::{EvalResult, evaluate};
pub use method::{DEFAULT_METHOD, Method, MethodKind, build};
pub use run_config::RunConfig;
pub use schedule::Schedule;
pub use trainer::{Progress, TrainOptions, Trainer};
