//! The library behind the `flock` command, so that tests and other tools can run
//! every subcommand in-process.

pub mod cli;
pub mod rollout;
