//! Helpers shared by the integration tests (each test file includes this module).
//!
//! The tests run the real `flock` binary that cargo builds for them (`CARGO_BIN_EXE_flock`),
//! with the same features and profile as the tests: nothing is built twice. Every process
//! kind is a subcommand of it (`flock simulator|leader|follower|learner|gateway`).

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

/// The `flock` binary under test.
pub fn flock() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_flock"))
}

/// A command that runs process `kind` (simulator, leader, follower, learner, gateway).
pub fn process(kind: &str) -> Command {
    let mut c = Command::new(flock());
    c.arg(kind);
    c
}

/// The workspace's `tests/` folder (the Python scripts live in `tests/python`).
pub fn tests_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests")
}

/// The workspace root (README.md, configs/).
pub fn workspace_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A test that cannot run here (`reason`: what is missing) is skipped with a word outside
/// CI; under `CI=true`, where `.ci/run` installed everything, it fails instead.
pub fn skip_or_fail_in_ci(reason: &str) {
    if std::env::var("CI").is_ok_and(|v| v == "true" || v == "1") {
        panic!("cannot run under CI=true: {reason}");
    }
    eprintln!("SKIPPED (not under CI=true): {reason}");
}

/// Interrupts a launcher (SIGINT, as Ctrl-C would: it stops its children and cleans up)
/// if the test panics before it finished, so that a failed test leaves no processes behind.
pub struct InterruptOnPanic(pub u32);

impl Drop for InterruptOnPanic {
    fn drop(&mut self) {
        if std::thread::panicking() {
            let _ = Command::new("kill").args(["-INT", &self.0.to_string()]).status();
        }
    }
}

/// Width, height and the variance of the grey level of a PNG file: a blank image has 0.
pub fn png_stats(path: &std::path::Path) -> (u32, u32, f64) {
    let decoder = png::Decoder::new(std::fs::File::open(path).expect("open the PNG"));
    let mut reader = decoder.read_info().expect("a PNG header");
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).expect("a PNG frame");
    let px = info.color_type.samples();
    let grey: Vec<f64> = buf[..info.buffer_size()]
        .chunks(px)
        .map(|c| c.iter().take(3).map(|v| *v as f64).sum::<f64>() / c.len().min(3) as f64)
        .collect();
    let mean = grey.iter().sum::<f64>() / grey.len() as f64;
    let var = grey.iter().map(|g| (g - mean).powi(2)).sum::<f64>() / grey.len() as f64;
    (info.width, info.height, var)
}
