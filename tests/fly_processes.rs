//! The multi-process flock over iceoryx2: the real simulator, leader and follower binaries.

mod support;

use follower::PolicyKind;
use learner::eval::evaluate;
use simulator::{SimConfig, Start};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

fn flock(args: &[&str]) -> Output {
    Command::new(support::flock()).args(args).output().expect("run flock")
}

fn fly_json(args: &[&str]) -> serde_json::Value {
    let mut all = vec!["fly", "--json", "--no-record"];
    all.extend_from_slice(args);
    let out = flock(&all);
    assert!(out.status.success(), "flock {all:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("JSON report")
}

fn means(report: &serde_json::Value, follower: usize) -> Vec<f64> {
    report["episode_means"].as_array().unwrap().iter().map(|e| e[follower].as_f64().unwrap()).collect()
}

#[test]
fn processes_fly_exactly_what_the_in_process_world_flies() {
    let sim = SimConfig::default();
    for (policy, start) in [("imitation", Start::AtLeader), ("random", Start::Random)] {
        let report = fly_json(&["--policy", policy, "--followers", "1", "--episodes", "3"]);
        let kind: PolicyKind = policy.parse().unwrap();
        let mut make = |ep| kind.build(&sim, ep, 1);
        let inproc = evaluate(&sim, 3, 0, start, &mut make);
        assert_eq!(report["missed"], serde_json::json!([0, 0]), "{policy}");
        assert_eq!(means(&report, 0), inproc.episode_means, "{policy}: processes and in-process differ");
    }
}

#[test]
fn more_follower_processes_leave_follower_1_unchanged() {
    let one = fly_json(&["--policy", "random", "--followers", "1", "--episodes", "2", "--family", "train"]);
    let four = fly_json(&["--policy", "random", "--followers", "4", "--episodes", "2", "--family", "train"]);
    assert_eq!(means(&one, 0), means(&four, 0));
    assert_ne!(means(&four, 0), means(&four, 1));
    assert_eq!(four["steps"], 60);
}

#[test]
fn a_trained_policy_file_flies_over_processes() {
    let dir = std::env::temp_dir().join(format!("flock-fly-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = Command::new(support::flock())
        .args(["train", "--in-process", "--method", "cacer", "--episodes", "3", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let policy = dir.join("policy.safetensors");
    let report = fly_json(&["--policy", policy.to_str().unwrap(), "--followers", "2", "--episodes", "2"]);
    let sim = SimConfig::default();
    let kind = PolicyKind::parse_or_load(policy.to_str().unwrap(), &sim).unwrap();
    let mut make = |ep| kind.build(&sim, ep, 1);
    let inproc = evaluate(&sim, 2, 0, Start::Random, &mut make);
    assert_eq!(means(&report, 0), inproc.episode_means);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// In one plane (SPEC-FLOCK.md) every follower process builds its neighbour slots from the
/// simulator's slice of states: the flight over processes is the in-process one, to the
/// bit, separation measures included.
#[test]
fn a_flock_in_one_plane_flies_over_processes_as_in_process() {
    let dir = std::env::temp_dir().join(format!("flock-fly-plane-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let plane = dir.join("plane.toml");
    std::fs::write(&plane, "[flock]\nsame_altitude = true\n").unwrap();
    let out = Command::new(support::flock())
        .args(["train", "--in-process", "--method", "ddpg", "--episodes", "4", "--out"])
        .arg(dir.join("run"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let file = dir.join("run/policy.safetensors");
    // The separation rule reads the neighbour slots: what the processes build is flown.
    let policy = format!("blind+rule:{}", file.display());
    let args = ["--policy", &policy, "--followers", "5", "--episodes", "2", "--config", plane.to_str().unwrap()];
    let report = fly_json(&args);
    assert_eq!(report["missed"], serde_json::json!([0, 0, 0, 0, 0, 0]));
    let mut sim = SimConfig::default();
    sim.flock.same_altitude = true;
    let kind = PolicyKind::parse_or_load(&policy, &sim).unwrap();
    let inproc = learner::eval::evaluate_flock(&sim, 2, 0, 5, &kind);
    let p = &report["one_plane"];
    assert_eq!(p["collisions"].as_u64().unwrap(), inproc.collisions, "{p}");
    assert_eq!(p["episodes_with_collision"].as_u64().unwrap(), inproc.episodes_with_collision);
    assert_eq!(p["los"].as_f64().unwrap(), inproc.los, "{p}");
    assert_eq!(p["in_band"].as_f64().unwrap(), inproc.in_band, "{p}");
    let mins: Vec<f64> = p["episode_min_separation"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    assert_eq!(mins, inproc.episode_min_separation);
    assert!((report["g_ave"].as_f64().unwrap() - inproc.g_ave).abs() < 1e-9, "{report} {}", inproc.g_ave);
    assert!(inproc.los > 0.0, "five followers meet: the measures are not all zero");
    // The summary a user reads says it too.
    let out =
        flock(&["fly", "--no-record", "--policy", &policy, "--followers", "2", "--config", plane.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && text.contains("one plane") && text.contains("LoS"), "{text}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_input_starts_no_process() {
    let out = flock(&["fly", "--policy", "no-such-policy"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no-such-policy"));
    let out = flock(&["fly", "--policy", "imitation", "--leader", "zigzag"]);
    assert_eq!(out.status.code(), Some(2));
}

/// Waits up to 10 s for a child, kills it if it is still running, returns its output.
/// Waits for a process to end by itself (killed after 20 s: longer than a follower may
/// spend handing its last transitions to a learner, `FLUSH_LIMIT`, 10 s).
fn finish(mut c: Child) -> Output {
    let deadline = Instant::now() + Duration::from_secs(20);
    while c.try_wait().unwrap().is_none() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = c.kill();
    c.wait_with_output().unwrap()
}

fn spawn(name: &str, args: &[&str]) -> Child {
    support::process(name).args(args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap()
}

#[test]
fn a_killed_follower_costs_one_timeout_and_the_flock_flies_on() {
    let run = format!("kill-test-{}", std::process::id());
    let sim = spawn(
        "simulator",
        &["--run-id", &run, "--followers", "2", "--episodes", "200", "--family", "test", "--command-timeout-ms", "500"],
    );
    let leader = spawn("leader", &["--run-id", &run]);
    let f1 = spawn("follower", &["--run-id", &run, "--id", "1", "--policy", "random"]);
    let mut f2 = spawn("follower", &["--run-id", &run, "--id", "2", "--policy", "random"]);
    // Wait until the handshake is done, so that the kill lands mid-run.
    let mut sim = sim;
    let mut lines = std::io::BufRead::lines(std::io::BufReader::new(sim.stderr.take().unwrap()));
    assert!(lines.any(|l| l.unwrap().contains("connected")), "the simulator never started flying");
    // kill -9, by PID.
    let status = Command::new("kill").args(["-9", &f2.id().to_string()]).status().unwrap();
    assert!(status.success());
    let _ = f2.wait();
    let started = Instant::now();
    let out = sim.wait_with_output().unwrap();
    assert!(out.status.success(), "simulator: {}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let (leader, f1) = (finish(leader), finish(f1));
    let why = format!(
        "leader: {}\nfollower 1: {}",
        String::from_utf8_lossy(&leader.stderr),
        String::from_utf8_lossy(&f1.stderr)
    );
    assert_eq!(report["steps"], 200 * 120);
    let missed: Vec<u64> = report["missed"].as_array().unwrap().iter().map(|m| m.as_u64().unwrap()).collect();
    assert_eq!(missed[0], 0, "the leader missed commands: {missed:?}\n{why}");
    // Follower 1 flew on: at most a few late steps on a loaded machine.
    assert!(missed[1] < 24, "follower 1 missed commands: {missed:?}\n{why}");
    assert!(missed[2] > 12_000, "the killed follower's misses were not counted: {missed:?}");
    // One timeout, not one per step: the rest of the run is fast.
    assert!(started.elapsed() < Duration::from_secs(60), "took {:?}", started.elapsed());
    assert!(leader.status.success() && f1.status.success(), "{why}");
}

#[test]
fn training_over_processes_delivers_every_transition_and_fresh_weights() {
    let dir = std::env::temp_dir().join(format!("flock-train-processes-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = Command::new(support::flock())
        .args(["train", "--followers", "2", "--episodes", "20", "--method", "cacer", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    // 2 followers x 10 episodes x 30 steps, every one received, per follower.
    assert_eq!(summary["transitions_sent"], 600);
    assert_eq!(summary["transitions_received"], 600);
    assert_eq!(summary["learner"]["per_follower"], serde_json::json!([0, 300, 300]));
    assert_eq!(summary["learner"]["episodes"], 20);
    // The followers flew weights the learner published after training began.
    assert!(summary["learner"]["newest_version_in_transitions"].as_u64().unwrap() > 0);
    assert!(summary["learner"]["updates"].as_u64().unwrap() > 500);
    assert_eq!(summary["simulator"]["missed"], serde_json::json!([0, 0, 0]));
    // The policy it left flies.
    let policy = dir.join("policy.safetensors");
    let sim = SimConfig::default();
    PolicyKind::parse_or_load(policy.to_str().unwrap(), &sim).expect("a valid policy file");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_flock_larger_than_iceoryx2_defaults_flies() {
    // iceoryx2 allows 20 nodes per service unless told otherwise; 24 followers need more.
    let report = fly_json(&["--policy", "hold", "--followers", "24", "--episodes", "1"]);
    assert_eq!(report["steps"], 120);
    assert!(report["missed"].as_array().unwrap().iter().all(|m| m == 0), "{}", report["missed"]);
}

#[test]
fn a_crashed_runs_shared_memory_does_not_block_the_next_start() {
    let run = format!("stale-test-{}", std::process::id());
    let mut sim = spawn("simulator", &["--run-id", &run, "--followers", "1", "--episodes", "1000"]);
    let mut leader = spawn("leader", &["--run-id", &run]);
    let mut f1 = spawn("follower", &["--run-id", &run, "--id", "1", "--policy", "hold"]);
    let mut lines = std::io::BufRead::lines(std::io::BufReader::new(sim.stderr.take().unwrap()));
    assert!(lines.any(|l| l.unwrap().contains("connected")));
    // The whole run crashes: kill -9 every process, by PID.
    for c in [&mut sim, &mut leader, &mut f1] {
        assert!(Command::new("kill").args(["-9", &c.id().to_string()]).status().unwrap().success());
        let _ = c.wait();
    }
    // The same run id starts again: the dead nodes' services are cleaned up, not in the way.
    let sim = spawn("simulator", &["--run-id", &run, "--followers", "1", "--episodes", "2"]);
    let leader = spawn("leader", &["--run-id", &run]);
    let f1 = spawn("follower", &["--run-id", &run, "--id", "1", "--policy", "hold"]);
    let out = sim.wait_with_output().unwrap();
    assert!(out.status.success(), "restart failed: {}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["steps"], 240);
    assert!(finish(leader).status.success() && finish(f1).status.success());
}

#[test]
fn a_restarted_follower_rejoins_training_with_the_latest_weights() {
    let run = format!("rejoin-test-{}", std::process::id());
    let dir = std::env::temp_dir().join(&run);
    std::fs::create_dir_all(&dir).unwrap();
    let policy = dir.join("policy.safetensors");
    let mut sim = spawn("simulator", &["--run-id", &run, "--followers", "2", "--episodes", "120", "--family", "train"]);
    let learner = spawn(
        "learner",
        &["--run-id", &run, "--followers", "2", "--method", "cacer", "--policy-out", policy.to_str().unwrap()],
    );
    let leader = spawn("leader", &["--run-id", &run]);
    let f1 = spawn("follower", &["--run-id", &run, "--id", "1", "--train"]);
    let mut f2 = spawn("follower", &["--run-id", &run, "--id", "2", "--train"]);
    let mut lines = std::io::BufRead::lines(std::io::BufReader::new(sim.stderr.take().unwrap()));
    assert!(lines.any(|l| l.unwrap().contains("connected")));
    std::thread::sleep(Duration::from_millis(1500));
    assert!(Command::new("kill").args(["-9", &f2.id().to_string()]).status().unwrap().success());
    let _ = f2.wait();
    std::thread::sleep(Duration::from_millis(300));
    let f2b = spawn("follower", &["--run-id", &run, "--id", "2", "--train"]);
    let out = sim.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (learner, leader, f1, f2b) = (finish(learner), finish(leader), finish(f1), finish(f2b));
    let why = format!(
        "learner: {}\nfollower 2: {}",
        String::from_utf8_lossy(&learner.stderr),
        String::from_utf8_lossy(&f2b.stderr)
    );
    assert!(
        learner.status.success() && leader.status.success() && f1.status.success() && f2b.status.success(),
        "{why}"
    );
    let l: serde_json::Value = serde_json::from_slice(&learner.stdout).unwrap();
    let again: serde_json::Value = serde_json::from_slice(&f2b.stdout).unwrap();
    // The restarted follower flew and learned again, with weights the learner had trained.
    assert!(again["transitions_sent"].as_u64().unwrap() > 0, "{again}");
    assert!(again["weights_version"].as_u64().unwrap() > 0, "{again}");
    assert!(l["per_follower"][2].as_u64().unwrap() > again["transitions_sent"].as_u64().unwrap(), "{l}");
    assert!(policy.exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_killed_learner_leaves_the_followers_flying_and_every_transition_accounted() {
    let run = format!("learner-kill-test-{}", std::process::id());
    let dir = std::env::temp_dir().join(&run);
    std::fs::create_dir_all(&dir).unwrap();
    let policy = dir.join("policy.safetensors");
    let mut sim = spawn("simulator", &["--run-id", &run, "--followers", "2", "--episodes", "60", "--family", "train"]);
    let mut learner = spawn(
        "learner",
        &["--run-id", &run, "--followers", "2", "--method", "cacer", "--policy-out", policy.to_str().unwrap()],
    );
    let leader = spawn("leader", &["--run-id", &run]);
    let f1 = spawn("follower", &["--run-id", &run, "--id", "1", "--train"]);
    // Follower 2 holds at most 100: the rest is dropped, oldest first, and counted.
    let f2 = spawn("follower", &["--run-id", &run, "--id", "2", "--train", "--outbox", "100"]);
    let mut lines = std::io::BufRead::lines(std::io::BufReader::new(sim.stderr.take().unwrap()));
    assert!(lines.any(|l| l.unwrap().contains("connected")));
    std::thread::sleep(Duration::from_millis(1000));
    assert!(Command::new("kill").args(["-9", &learner.id().to_string()]).status().unwrap().success());
    let _ = learner.wait();
    let out = sim.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["steps"], 60 * 30, "the flock did not fly every step");
    let (leader, f1, f2) = (finish(leader), finish(f1), finish(f2));
    assert!(leader.status.success(), "leader: {}", String::from_utf8_lossy(&leader.stderr));
    for (k, f) in [(1, f1), (2, f2)] {
        assert!(f.status.success(), "{}", String::from_utf8_lossy(&f.stderr));
        let r: serde_json::Value = serde_json::from_slice(&f.stdout).unwrap();
        let n = |k: &str| r[k].as_u64().unwrap();
        // Every transition of the run was made and held until the outbox was full; what no
        // learner took when the run ended is counted, not lost silently.
        assert_eq!(n("transitions_sent"), 60 * 30, "{r}");
        assert!(n("transitions_untaken") > 0, "{r}");
        if k == 1 {
            assert_eq!(n("transitions_dropped"), 0, "{r}");
        } else {
            assert!(n("transitions_dropped") > 0 && n("transitions_untaken") <= 100, "{r}");
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_real_time_clock_paces_steps_and_flies_the_same_flight() {
    let start = Instant::now();
    let paced = fly_json(&["--policy", "random", "--followers", "2", "--episodes", "1", "--realtime", "200"]);
    let took = start.elapsed();
    // 120 steps at 1 s / 200 = 5 ms each.
    assert!(took >= Duration::from_millis(595), "took only {took:?}");
    let lockstep = fly_json(&["--policy", "random", "--followers", "2", "--episodes", "1"]);
    assert_eq!(paced["episode_means"], lockstep["episode_means"]);
    let out = flock(&["fly", "--policy", "random", "--realtime", "0"]);
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn ctrl_c_stops_every_process_of_the_flock() {
    let mut fly = Command::new(support::flock())
        .args(["fly", "--no-record", "--policy", "hold", "--followers", "2", "--episodes", "10", "--realtime", "1"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = fly.id();
    let mut lines = std::io::BufRead::lines(std::io::BufReader::new(fly.stderr.take().unwrap()));
    assert!(lines.any(|l| l.unwrap().contains("connected")));
    assert!(Command::new("kill").args(["-INT", &pid.to_string()]).status().unwrap().success());
    let started = Instant::now();
    let status = fly.wait().unwrap();
    assert_eq!(status.code(), Some(130));
    assert!(started.elapsed() < Duration::from_secs(5));
    // None of its children is left: their command lines carry the run id fly-<pid>-...
    let left = Command::new("pgrep").args(["-f", &format!("run-id fly-{pid}-")]).output().unwrap();
    assert!(left.stdout.is_empty(), "processes left: {}", String::from_utf8_lossy(&left.stdout));
}
