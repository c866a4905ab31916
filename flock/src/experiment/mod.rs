//! `flock experiment`: the paper's experiments and the project's own.

pub mod flock_cmd;
pub mod table2_cmd;
pub mod td_sign_cmd;
