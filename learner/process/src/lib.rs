//! The learner as a process: receives every follower's transitions over iceoryx2, feeds
//! the learner core (`learner::learner_core`), publishes the actor's weights, acknowledges
//! what is durable and writes checkpoints. The learning itself (methods, core, checkpoints)
//! is the `learner` crate, which knows no transport.
#![warn(missing_docs)]

pub mod cli;
pub mod intake;
pub mod learner_loop;

pub use intake::{CheckpointInfo, Intake, LearnerReport, Refusal, SenderCount};
pub use learner_loop::{DRAIN_LIMIT, LearnerProcessError, LearnerProcessOptions, PROGRESS_PREFIX, Progress, run};
