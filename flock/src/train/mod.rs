//! `flock train`: over processes (`processes`), or in this one process (`in_process`).

pub mod in_process;
pub mod processes;
