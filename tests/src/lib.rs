//! Helpers for the integration tests: find (or build) the real binaries.

use std::path::PathBuf;
use std::process::Command;
use std::sync::OnceLock;

/// The directory cargo puts this profile's binaries in (target/debug or target/release),
/// found from the running test executable (target/<profile>/deps/<test>).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    exe.parent().and_then(|deps| deps.parent()).expect("target/<profile> directory").to_path_buf()
}

/// Path of workspace binary `name`, built (once per test process) with the same cargo
/// and profile that built the tests, so the tests never run a stale binary.
pub fn bin(name: &str) -> PathBuf {
    static BUILT: OnceLock<()> = OnceLock::new();
    BUILT.get_or_init(|| {
        if std::env::var_os("FLOCK_TESTS_NO_BUILD").is_some() {
            return;
        }
        let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
        let dir = bin_dir();
        let mut cmd = Command::new(cargo);
        cmd.args(["build", "--workspace", "--bins", "--target-dir"]);
        cmd.arg(dir.parent().expect("target directory"));
        if dir.file_name().is_some_and(|p| p == "release") {
            cmd.arg("--release");
        }
        let status = cmd.status().expect("run cargo build for the binaries");
        assert!(status.success(), "cargo build --bins failed");
    });
    let p = bin_dir().join(name);
    assert!(p.exists(), "binary {} not found", p.display());
    p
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
