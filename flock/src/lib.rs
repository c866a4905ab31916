//! The library behind the `flock` command, so that tests and other tools can run
//! every subcommand in-process.
#![warn(missing_docs)]

pub mod act_cmd;
pub mod bench;
pub mod cli;
pub mod config;
pub mod eval_cmd;
pub mod experiment;
pub mod fly_cmd;
pub mod interrupt;
pub mod launcher;
pub mod live;
pub mod netns;
pub mod plant;
pub mod plot_cmd;
pub mod progress;
pub mod rollout;
pub mod rollout_cmd;
pub mod run_dir;
pub mod run_id;
pub mod train;
