//! `flock rollout` as a user runs it: the real binary, its CSV, its errors.

mod support;

use std::process::{Command, Output};

fn flock(args: &[&str]) -> Output {
    Command::new(support::flock()).args(args).output().expect("run flock")
}

fn ok_stdout(args: &[&str]) -> String {
    let out = flock(args);
    assert!(out.status.success(), "flock {args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

fn rows_of<'a>(csv: &'a str, uav: &str) -> Vec<&'a str> {
    csv.lines().skip(1).filter(|l| l.split(',').nth(2) == Some(uav)).collect()
}

#[test]
fn same_seed_gives_bit_identical_tables() {
    let args = ["rollout", "--followers", "3", "--episodes", "2", "--seed", "11", "--policy", "random"];
    let a = ok_stdout(&args);
    assert_eq!(a, ok_stdout(&args));
    let other = ok_stdout(&["rollout", "--followers", "3", "--episodes", "2", "--seed", "12", "--policy", "random"]);
    assert_ne!(a, other);
}

#[test]
fn adding_followers_leaves_the_leader_and_follower_1_unchanged() {
    for policy in ["random", "imitation", "hold"] {
        let one = ok_stdout(&["rollout", "--followers", "1", "--episodes", "2", "--seed", "5", "--policy", policy]);
        let five = ok_stdout(&["rollout", "--followers", "5", "--episodes", "2", "--seed", "5", "--policy", policy]);
        assert_eq!(rows_of(&one, "0"), rows_of(&five, "0"), "leader changed ({policy})");
        assert_eq!(rows_of(&one, "1"), rows_of(&five, "1"), "follower 1 changed ({policy})");
        assert_ne!(rows_of(&five, "1"), rows_of(&five, "2"), "followers 1 and 2 share draws ({policy})");
    }
}

#[test]
fn table_has_one_row_per_uav_per_step_and_documented_columns() {
    let csv = ok_stdout(&["rollout", "--followers", "2", "--episodes", "3", "--steps", "7"]);
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header.len(), 18);
    // The book's `flock rollout` page documents every column (it was the README's section).
    let page = std::fs::read_to_string(support::workspace_dir().join("docs/rollout.md")).unwrap();
    for col in &header {
        assert!(page.contains(&format!("`{col}`")), "column {col} is not documented in docs/rollout.md");
    }
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 3 * 7 * 3);
    for r in &rows {
        assert_eq!(r.len(), 18);
        let is_leader = r[3] == "leader";
        assert_eq!(is_leader, r[2] == "0");
        // Followers carry z, rho and g; the leader leaves them empty.
        assert_eq!(r[10..].iter().all(|c| c.is_empty()), is_leader, "{r:?}");
        if !is_leader {
            let g: f64 = r[17].parse().unwrap();
            assert!(g <= 0.0);
            let (z1, z2, rho): (f64, f64, f64) =
                (r[10].parse().unwrap(), r[11].parse().unwrap(), r[16].parse().unwrap());
            assert!((z1.hypot(z2) - rho).abs() < 1e-9);
        }
    }
    // The test family defaults to 120 steps.
    let csv = ok_stdout(&["rollout", "--family", "test", "--followers", "1"]);
    assert_eq!(csv.lines().count() - 1, 120 * 2);
}

#[test]
fn imitation_starts_at_the_leader_and_copies_its_setpoint() {
    let csv = ok_stdout(&["rollout", "--followers", "1", "--steps", "10", "--policy", "imitation"]);
    let leader = rows_of(&csv, "0");
    let follower = rows_of(&csv, "1");
    let cols = |r: &str| r.split(',').map(str::to_string).collect::<Vec<_>>();
    // Step 0: same state (x, y, psi, phi).
    assert_eq!(cols(leader[0])[4..8], cols(follower[0])[4..8]);
    // Every step: the follower's setpoint is the leader's.
    for (l, f) in leader.iter().zip(&follower) {
        assert_eq!(cols(l)[8], cols(f)[8]);
    }
}

#[test]
fn bad_config_is_a_clear_error_and_writes_nothing() {
    let dir = std::env::temp_dir().join(format!("flock-rollout-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cases = [
        ("[mdp]\nd3_m = 1\n", "d3_m"),
        ("[uav]\ndt_s = -0.05\n", "uav.dt_s"),
        ("[disturbance]\nairspeed_std_m_s = -0.1\n", "disturbance.airspeed_std_m_s"),
        ("[mdp]\nd1_m = 70\n", "mdp.d2_m"),
        ("this is not toml", "config file"),
    ];
    for (i, (text, key)) in cases.iter().enumerate() {
        let cfg = dir.join(format!("bad{i}.toml"));
        std::fs::write(&cfg, text).unwrap();
        let out_csv = dir.join(format!("out{i}.csv"));
        let out = flock(&["rollout", "--config", cfg.to_str().unwrap(), "--out", out_csv.to_str().unwrap()]);
        assert_eq!(out.status.code(), Some(2), "{text}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(key), "error for {text:?} does not name {key}: {err}");
        assert!(!out_csv.exists(), "output written despite the error");
    }
    let out = flock(&["rollout", "--config", dir.join("missing.toml").to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("missing.toml"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_flags_are_clear_errors() {
    let out = flock(&["rollout", "--policy", "cacer-x"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("cacer-x"));
    let out = flock(&["rollout", "--leader", "zigzag"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("zigzag"));
    let out = flock(&["rollout", "--episodes", "0"]);
    assert!(!out.status.success());
    let out = flock(&["rollout", "--followers", "-1"]);
    assert!(!out.status.success());
}

#[test]
fn good_config_overrides_apply() {
    let dir = std::env::temp_dir().join(format!("flock-rollout-ok-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("calm.toml");
    std::fs::write(
        &cfg,
        "[disturbance]\nairspeed_std_m_s = 0\neta_x_std_m_s = 0\neta_y_std_m_s = 0\neta_psi_std_deg_s = 0\n",
    )
    .unwrap();
    let csv = ok_stdout(&["rollout", "--config", cfg.to_str().unwrap(), "--policy", "hold", "--steps", "4"]);
    for r in csv.lines().skip(1) {
        assert_eq!(r.split(',').nth(9), Some("10"), "airspeed not exactly 10 with sigma_s = 0: {r}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn help_states_units() {
    let help = ok_stdout(&["rollout", "--help"]);
    for needle in ["degrees", "--followers", "--seed", "--config", "--out", "--steps", "--episodes"] {
        assert!(help.contains(needle), "--help lacks {needle}");
    }
}
