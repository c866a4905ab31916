//! flock_rl (python/), the Python package over the simulator: gymnasium's `check_env`,
//! PettingZoo's `parallel_api_test` and `parallel_seed_test` on its environments, its
//! vector env against gymnasium's own SyncVectorEnv, bad input, and its rollouts and
//! evaluations against the `flock` binary's, bit for bit (tests/python/flock_rl_checks.py).
//! `.ci/run` installs the package (`pip install ./python`); where it is missing the tests
//! say so and pass, except under CI=true.

mod support;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

/// Whether `import flock_rl` works (with gymnasium and pettingzoo).
fn flock_rl() -> bool {
    static HAS: OnceLock<bool> = OnceLock::new();
    let has = *HAS.get_or_init(|| {
        Command::new("python3")
            .args(["-c", "import flock_rl, gymnasium, pettingzoo"])
            .status()
            .is_ok_and(|s| s.success())
    });
    if !has {
        support::skip_or_fail_in_ci(
            "the flock_rl package with gymnasium and pettingzoo (pip install ./python gymnasium pettingzoo)",
        );
    }
    has
}

fn check(name: &str, args: &[&Path]) {
    let script = support::tests_dir().join("python").join("flock_rl_checks.py");
    let out = Command::new("python3").arg(script).arg(name).args(args).output().unwrap();
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{name}: {stdout}\n{stderr}");
    assert!(stdout.contains("ok:"), "{name}: {stdout}");
    println!("{stdout}");
}

fn fresh_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("flock-python-env-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn flock(args: &[&str]) {
    let out = Command::new(support::flock()).args(args).output().unwrap();
    assert!(out.status.success(), "flock {args:?}: {}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn gymnasiums_check_env_passes_on_flock_env() {
    if flock_rl() {
        check("check_env", &[]);
    }
}

#[test]
fn the_vector_env_equals_gymnasiums_sync_vector_env_bit_for_bit() {
    if flock_rl() {
        check("check_vector", &[]);
    }
}

#[test]
fn pettingzoos_parallel_api_and_seed_tests_pass() {
    if flock_rl() {
        check("check_pettingzoo", &[]);
    }
}

#[test]
fn policy_files_round_trip_through_numpy() {
    if flock_rl() {
        check("check_policy_files", &[]);
    }
}

#[test]
fn bad_input_is_a_python_exception_never_a_crash() {
    if flock_rl() {
        check("check_bad_input", &[]);
    }
}

#[test]
fn a_python_rollout_equals_flock_rollout_bit_for_bit() {
    if !flock_rl() {
        return;
    }
    let dir = fresh_dir("rollout");
    let policy = dir.join("actor.safetensors");
    check("write_actor", &[&policy]);
    for (family, seed, episodes) in [("train", "7", "3"), ("test", "40", "2")] {
        let csv = dir.join(format!("{family}.csv"));
        let p = policy.to_str().unwrap();
        flock(&[
            "rollout",
            "--policy",
            p,
            "--seed",
            seed,
            "--family",
            family,
            "--episodes",
            episodes,
            "--out",
            csv.to_str().unwrap(),
        ]);
        check("check_rollout", &[&csv, &policy, Path::new(family), Path::new(seed), Path::new(episodes)]);
    }
}

#[test]
fn flock_eval_scores_a_policy_written_from_python_as_python_does() {
    if !flock_rl() {
        return;
    }
    let dir = fresh_dir("eval");
    let policy = dir.join("actor.safetensors");
    let summary = dir.join("summary.json");
    check("write_actor", &[&policy]);
    let p = policy.to_str().unwrap();
    flock(&["eval", "--policy", p, "--episodes", "20", "--summary", summary.to_str().unwrap()]);
    check("check_eval", &[&summary, &policy, Path::new("20")]);
}
