//! `flock bench`: benchmarks that need real processes (the others are `cargo bench` targets).

pub mod peak_cmd;
pub mod transport_cmd;
