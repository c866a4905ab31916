//! `flock train` over processes: deterministic mode against the in-process trainer, the
//! supervisor restarting a killed learner (from its checkpoint) and a killed follower,
//! resuming a stopped run, and malformed transitions injected into a running learner.

mod support;

use messages::bus::{Bus, Topic};
use messages::{FAMILY_TEST, FAMILY_TRAIN, PROTOCOL_VERSION, Tick, TransitionMsg};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

fn flock(args: &[&str], cwd: &Path) -> Output {
    Command::new(support::flock()).args(args).current_dir(cwd).output().expect("run flock")
}

fn fresh_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("flock-train-processes-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn summary(run: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap()
}

fn ok(args: &[&str], cwd: &Path) {
    let out = flock(args, cwd);
    assert!(out.status.success(), "flock {args:?}: {}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn deterministic_processes_train_the_in_process_policy_bit_for_bit() {
    let dir = fresh_dir("deterministic");
    for method in ["cacer-dp", "ddpg"] {
        let common = ["--method", method, "--followers", "3", "--episodes", "45", "--seed", "5"];
        let p = format!("p-{method}");
        let i = format!("i-{method}");
        ok(&[&["train", "--deterministic", "--out", &p][..], &common].concat(), &dir);
        ok(&[&["train", "--in-process", "--out", &i][..], &common].concat(), &dir);
        let (sp, si) = (summary(&dir.join(&p)), summary(&dir.join(&i)));
        assert!(sp["updates"].as_u64().unwrap() > 1000, "{method}: too few updates to mean anything: {sp}");
        assert_eq!(sp["updates"], si["updates"], "{method}");
        let a = std::fs::read(dir.join(&p).join("policy.safetensors")).unwrap();
        let b = std::fs::read(dir.join(&i).join("policy.safetensors")).unwrap();
        assert!(a == b, "{method}: the deterministic processes and the in-process trainer differ");
    }
    // Free running, the same seed trains another policy: the followers fly newer or older
    // weights depending on timing (a sanity check that the comparison above can fail).
    ok(&["train", "--method", "ddpg", "--followers", "3", "--episodes", "45", "--seed", "5", "--out", "free"], &dir);
    let a = std::fs::read(dir.join("free/policy.safetensors")).unwrap();
    let b = std::fs::read(dir.join("i-ddpg/policy.safetensors")).unwrap();
    assert!(a != b);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// SPEC-FLOCK.md's flock in one plane trains over processes as in-process: each follower
/// process builds its neighbour slots and the reward's separation term from the
/// simulator's slice of states and sends 26-value observations; bit for bit.
#[test]
fn a_flock_in_one_plane_trains_over_processes_as_in_process() {
    let dir = fresh_dir("plane");
    std::fs::write(dir.join("plane.toml"), "[flock]\nsame_altitude = true\n").unwrap();
    let common = ["--method", "ddpg", "--followers", "4", "--episodes", "40", "--seed", "2", "--config", "plane.toml"];
    ok(&[&["train", "--deterministic", "--out", "p"][..], &common].concat(), &dir);
    ok(&[&["train", "--in-process", "--out", "i"][..], &common].concat(), &dir);
    let (sp, si) = (summary(&dir.join("p")), summary(&dir.join("i")));
    assert!(sp["updates"].as_u64().unwrap() > 1000, "too few updates to mean anything: {sp}");
    assert_eq!(sp["updates"], si["updates"]);
    // Measured as the flock it was trained as: SPEC-FLOCK.md's protocol at 4 followers.
    for s in [&sp, &si] {
        assert_eq!(s["eval"]["flock"]["followers"], 4, "{s}");
        assert!(s["eval"]["flock"]["collisions"].is_u64() && s["eval"]["flock"]["los"].is_number());
    }
    assert_eq!(sp["eval"], si["eval"]);
    let a = nn::PolicyFile::load(&dir.join("p/policy.safetensors")).unwrap();
    assert_eq!(a.mlp.spec().inputs(), 26);
    assert_eq!(a.metadata["observation"], "z1..z6 + 4 neighbour slots");
    let (a, b) = (
        std::fs::read(dir.join("p/policy.safetensors")).unwrap(),
        std::fs::read(dir.join("i/policy.safetensors")).unwrap(),
    );
    assert!(a == b, "one plane: the deterministic processes and the in-process trainer differ");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The PID of the child of `parent` whose command line matches `pattern`.
fn child_pid(parent: u32, pattern: &str) -> Option<String> {
    let out = Command::new("pgrep").args(["-P", &parent.to_string(), "-f", "--", pattern]).output().unwrap();
    String::from_utf8_lossy(&out.stdout).lines().next().map(str::to_string)
}

fn kill9(pid: &str) {
    assert!(Command::new("kill").args(["-9", pid]).status().unwrap().success());
}

fn wait_for(what: &str, timeout: Duration, mut done: impl FnMut() -> bool) {
    let start = Instant::now();
    while !done() {
        assert!(start.elapsed() < timeout, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Kills the run's learner (SIGKILL) and waits until the supervisor has started a new one.
fn kill_the_learner(train: u32) {
    let learner = child_pid(train, "/flock learner ").expect("the learner runs");
    kill9(&learner);
    wait_for("a new learner", Duration::from_secs(20), || {
        child_pid(train, "/flock learner ").is_some_and(|p| p != learner)
    });
}

/// `flock train` of 600 CACER episodes over 2 followers, checkpointing every 20, once its
/// first checkpoint is written (its PID, and a guard that interrupts it if the test fails).
fn supervised_run_past_its_first_checkpoint(run: &Path) -> (Child, support::InterruptOnPanic) {
    let train = Command::new(support::flock())
        .args(["train", "--method", "cacer", "--followers", "2", "--episodes", "600", "--checkpoint-every", "20"])
        .arg("--out")
        .arg(run)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let guard = support::InterruptOnPanic(train.id());
    let checkpoint = run.join("checkpoint.safetensors");
    wait_for("the first checkpoint", Duration::from_secs(60), || checkpoint.exists());
    (train, guard)
}

/// Every transition of a summary accounted for, per follower and in total.
fn assert_counts_add_up(s: &serde_json::Value) {
    let n = |v: &serde_json::Value, k: &str| v[k].as_u64().unwrap_or_else(|| panic!("{k} in {v}"));
    for f in s["transitions_per_follower"].as_array().unwrap() {
        assert_eq!(
            n(f, "sent"),
            n(f, "taken") + n(f, "dropped") + n(f, "untaken_at_exit") + n(f, "lost_with_killed_processes"),
            "{f}"
        );
    }
    assert_eq!(
        n(s, "transitions_sent"),
        n(s, "transitions_received")
            + n(s, "transitions_rejected")
            + n(s, "transitions_dropped")
            + n(s, "transitions_lost_with_killed_followers"),
        "{s}"
    );
    assert_eq!(s["transitions_lost_with_killed_learners"], 0, "{s}");
}

#[test]
fn a_learner_killed_twice_loses_no_transition() {
    let dir = fresh_dir("learner-killed");
    let run = dir.join("run");
    let (train, _guard) = supervised_run_past_its_first_checkpoint(&run);
    let pid = train.id();
    kill_the_learner(pid);
    // Let the new one resume and take the followers' outboxes, then again.
    std::thread::sleep(Duration::from_secs(2));
    kill_the_learner(pid);
    let out = train.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let s = summary(&run);
    assert_eq!(s["restarts"], serde_json::json!({"learner": 2}), "{s}");
    assert!(s["learner"]["resumed_at_episodes"].as_u64().is_some(), "{s}");
    // Every transition the followers sent was inserted, once: the whole budget.
    assert_eq!(s["transitions_sent"], 600 * 30, "{s}");
    assert_eq!(s["transitions_received"], 600 * 30, "{s}");
    assert_eq!(s["learner"]["episodes"], 600, "{s}");
    assert_eq!(s["learner"]["per_follower"], serde_json::json!([0, 9000, 9000]), "{s}");
    assert_counts_add_up(&s);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn flock_train_restarts_a_killed_learner_from_its_checkpoint_and_a_killed_follower() {
    let dir = fresh_dir("supervisor");
    let run = dir.join("run");
    let (train, _guard) = supervised_run_past_its_first_checkpoint(&run);
    let pid = train.id();
    kill_the_learner(pid);
    // The new learner takes over, then a follower dies too.
    kill9(&child_pid(pid, "--id 2 --train").expect("follower 2 runs"));
    let out = train.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("the learner died") && err.contains("the follower 2 died"), "{err}");
    let s = summary(&run);
    assert_eq!(s["restarts"], serde_json::json!({"learner": 1, "follower 2": 1}), "{s}");
    let resumed = s["learner"]["resumed_at_episodes"].as_u64().expect("the learner resumed from a checkpoint");
    // (Not a multiple of 2: one follower's transitions can run episodes ahead of the other's.)
    assert!(resumed >= 20, "resumed at {resumed}");
    // Training went on after the restart: the budget's episodes, less the steps follower 2
    // did not fly while it was dead (nothing it had made died with it).
    let episodes = s["learner"]["episodes"].as_u64().unwrap();
    assert!(episodes > resumed + 100, "{s}");
    assert!(episodes <= 600);
    assert!(s["updates"].as_u64().unwrap() > 3000, "{s}");
    assert_eq!(s["simulator"]["steps"], 300 * 30);
    // The dead follower's transitions are counted from what the learner took of them, and
    // the summary says which process died and when.
    let died = s["followers_died"].as_array().unwrap();
    assert_eq!(died.len(), 1, "{s}");
    assert_eq!(died[0]["follower"], 2);
    assert!(died[0]["died_at_s"].as_f64().unwrap() > 0.0);
    let f2 = &s["transitions_per_follower"][1];
    assert_eq!((f2["follower"].as_u64(), f2["died"].as_u64()), (Some(2), Some(1)), "{s}");
    // Its new process went on from the outbox file, with the killed one's sender number:
    // every transition the killed one had made reached the learner.
    assert_eq!(f2["lost_with_killed_processes"], 0, "{s}");
    assert_eq!(s["transitions_lost_with_killed_followers"], 0, "{s}");
    assert!(err.contains("follower 2: going on with"), "{err}");
    assert_counts_add_up(&s);
    for f in ["policy.safetensors", "curve.csv", "checkpoint.safetensors"] {
        assert!(run.join(f).exists(), "{f}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A simulator killed with SIGKILL ends the run (a new one would fly its episodes anew), but
/// the training is kept: the learner writes its checkpoint, the other processes are stopped,
/// and flock says how to go on; `--resume` then trains the rest of the budget.
#[test]
fn a_killed_simulator_keeps_the_training_and_says_how_to_go_on() {
    let dir = fresh_dir("simulator-killed");
    let run = dir.join("run");
    let (train, _guard) = supervised_run_past_its_first_checkpoint(&run);
    let others: Vec<String> = ["/flock learner ", "/flock leader ", "--id 1 --train", "--id 2 --train"]
        .iter()
        .map(|p| child_pid(train.id(), p).unwrap_or_else(|| panic!("{p} runs")))
        .collect();
    kill9(&child_pid(train.id(), "/flock simulator ").expect("the simulator runs"));
    let out = train.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("the simulator died (signal: 9"), "{err}");
    let ck = run.join("checkpoint.safetensors");
    let resume = format!("flock train --resume {} --episodes 600", ck.display());
    assert!(err.contains(&resume), "{err}");
    // Nothing of the run goes on (orphans would be reaped at once).
    wait_for("the run's processes to be gone", Duration::from_secs(5), || {
        others.iter().all(|pid| !Path::new(&format!("/proc/{pid}")).exists())
    });
    ok(&["train", "--resume", ck.to_str().unwrap(), "--episodes", "600"], &dir);
    let s = summary(&run);
    assert!(s["learner"]["resumed_at_episodes"].as_u64().is_some_and(|e| e >= 20), "{s}");
    assert!(s["learner"]["episodes"].as_u64().is_some_and(|e| e > 500 && e <= 600), "{s}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_process_run_resumes_from_its_checkpoint() {
    let dir = fresh_dir("resume");
    ok(&["train", "--method", "cacer-dp", "--followers", "2", "--episodes", "20", "--out", "r"], &dir);
    let first = summary(&dir.join("r"));
    assert_eq!(first["learner"]["episodes"], 20);
    let ck = dir.join("r/checkpoint.safetensors");
    ok(&["train", "--resume", ck.to_str().unwrap(), "--episodes", "40"], &dir);
    let s = summary(&dir.join("r"));
    assert_eq!(s["learner"]["resumed_at_episodes"], 20);
    assert_eq!(s["learner"]["episodes"], 40);
    assert_eq!(s["learner"]["per_follower"], serde_json::json!([0, 600, 600]));
    assert!(s["updates"].as_u64().unwrap() > first["updates"].as_u64().unwrap());
    // The simulator flew episodes 10..20 of the seed, not 0..10 again.
    assert_eq!(s["simulator"]["steps"], 10 * 30);
    // Nothing left to do, another formation, or the in-process trainer: refused.
    for (args, needle) in [
        (vec!["--episodes", "40"], "larger --episodes"),
        (vec!["--episodes", "80", "--followers", "3"], "2 followers"),
        (vec!["--episodes", "80", "--in-process"], "without --in-process"),
    ] {
        let all = [&["train", "--resume", ck.to_str().unwrap()][..], &args].concat();
        let out = flock(&all, &dir);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(needle), "{all:?}: {err}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

fn spawn(name: &str, args: &[&str]) -> Child {
    support::process(name).args(args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap()
}

#[test]
fn malformed_transitions_are_refused_counted_and_never_inserted() {
    let run = format!("inject-test-{}", std::process::id());
    let dir = fresh_dir("inject");
    let policy = dir.join("policy.safetensors");
    let mut sim = spawn("simulator", &["--run-id", &run, "--followers", "1", "--episodes", "40", "--family", "train"]);
    let learner = spawn(
        "learner",
        &["--run-id", &run, "--followers", "1", "--method", "cacer", "--policy-out", policy.to_str().unwrap()],
    );
    let leader = spawn("leader", &["--run-id", &run]);
    let follower = spawn("follower", &["--run-id", &run, "--id", "1", "--train"]);
    let mut lines = std::io::BufRead::lines(std::io::BufReader::new(sim.stderr.take().unwrap()));
    assert!(lines.any(|l| l.unwrap().contains("connected")));
    // A rogue publisher on the run's transition service.
    let bus = Bus::new(&run).unwrap();
    let rogue = bus.transition_publisher().unwrap();
    let ev = bus.notifier(Topic::Transition).unwrap();
    let tick = Tick { protocol: PROTOCOL_VERSION, family: FAMILY_TRAIN, seed: 0, episode: 0, step: 3, flags: 0 };
    let good = TransitionMsg { tick, follower: 1, action: 0.1, reward: -1.0, ..Default::default() };
    let mut bad = vec![
        TransitionMsg { tick: Tick { protocol: 99, ..tick }, ..good },
        TransitionMsg { reward: f32::NAN, ..good },
        TransitionMsg { action: 7.0, ..good },
        TransitionMsg { follower: 5, ..good },
        TransitionMsg { follower: 0, ..good },
        TransitionMsg { tick: Tick { family: FAMILY_TEST, ..tick }, ..good },
    ];
    let mut inf = good;
    inf.z[0] = f32::INFINITY;
    bad.push(inf);
    // Finite but beyond any world of the run: a position of 1e30 m, a roll of 40 rad, a
    // reward above Eq. 5's maximum of 0.
    let (mut far, mut spun) = (good, good);
    far.z[0] = 1e30;
    spun.z_next[3] = 40.0;
    bad.extend([far, spun, TransitionMsg { reward: 5.0, ..good }]);
    for t in &bad {
        let mut patient = true;
        assert!(messages::bus::deliver(&rogue, &ev, *t, &mut patient).unwrap(), "the learner takes samples");
    }
    // A command of another protocol (a peer of another version, bridged by a gateway): the
    // simulator refuses and counts it, and flies on.
    let commands = bus.command_publisher().unwrap();
    let command_ev = bus.notifier(Topic::Command).unwrap();
    let foreign = messages::RollCommand { tick: Tick { protocol: 99, ..tick }, uav: 1, ..Default::default() };
    messages::bus::send(&commands, &command_ev, foreign).unwrap();
    // A leader state of another protocol (the leader refuses and counts it) and a broadcast
    // of another protocol (the follower does).
    let states = bus.peer_state_publisher().unwrap();
    let state_ev = bus.notifier(Topic::State).unwrap();
    let st = messages::UavState { tick: Tick { protocol: 99, ..tick }, uav: 0, ..Default::default() };
    states.loan_slice_uninit(1).unwrap().write_from_fn(|_| st).send().unwrap();
    state_ev.notify().unwrap();
    let broadcasts = bus.broadcast_publisher().unwrap();
    let broadcast_ev = bus.notifier(Topic::Broadcast).unwrap();
    let b = messages::LeaderBroadcast { tick: Tick { protocol: 99, ..tick }, ..Default::default() };
    messages::bus::send(&broadcasts, &broadcast_ev, b).unwrap();
    let out = sim.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let s: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(s["rejected_protocol"], 1, "{s}");
    let finish = |c: Child| c.wait_with_output().unwrap();
    let (l, f) = (finish(learner), finish(follower));
    let leader = finish(leader);
    assert!(leader.status.success());
    let leader: serde_json::Value = serde_json::from_slice(&leader.stdout).unwrap();
    assert_eq!(leader["rejected_protocol"], 1, "{leader}");
    assert!(l.status.success(), "{}", String::from_utf8_lossy(&l.stderr));
    let l: serde_json::Value = serde_json::from_slice(&l.stdout).unwrap();
    let f: serde_json::Value = serde_json::from_slice(&f.stdout).unwrap();
    let counts: Vec<u64> =
        ["rejected_protocol", "rejected_values", "rejected_follower", "rejected_family", "rejected_implausible"]
            .iter()
            .map(|k| l[k].as_u64().unwrap())
            .collect();
    assert_eq!(counts, [1, 3, 2, 1, 3], "{l}");
    assert_eq!(f["rejected_protocol"], 1, "{f}");
    // Exactly the follower's transitions went in.
    assert_eq!(l["transitions"], f["transitions_sent"]);
    assert_eq!(l["transitions"], 40 * 30);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Starts `flock train ARGS` in a process group of its own (as a shell runs a job), so that
/// the test can send a signal to every process of the run, as Ctrl-C in a terminal does.
fn train_in_own_group(args: &[&str], cwd: &Path) -> Child {
    use std::os::unix::process::CommandExt;
    Command::new(support::flock())
        .args(args)
        .current_dir(cwd)
        .process_group(0)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// The follower-episode the interrupted run says its checkpoint holds; `code` is the exit
/// status the signal gives (130 for SIGINT, 143 for SIGTERM).
fn interrupted_at(out: &Output, code: i32) -> u64 {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(code), "{err}");
    let at = err.split("at follower-episode ").nth(1).unwrap_or_else(|| panic!("no checkpoint written: {err}"));
    at.split(' ').next().unwrap().parse().unwrap()
}

#[test]
fn ctrl_c_keeps_the_training_early_and_mid_run() {
    let dir = fresh_dir("ctrl-c");
    // No periodic checkpoint before the end: whatever there is comes from the interrupt.
    for (name, wait_s) in [("early", 5), ("mid", 14)] {
        let args =
            ["train", "--followers", "2", "--episodes", "100000", "--checkpoint-every", "1000000", "--out", name];
        let train = train_in_own_group(&args, &dir);
        let _guard = support::InterruptOnPanic(train.id());
        std::thread::sleep(Duration::from_secs(wait_s));
        // Ctrl-C: SIGINT to the whole group.
        assert!(Command::new("kill").args(["-INT", "--", &format!("-{}", train.id())]).status().unwrap().success());
        let started = Instant::now();
        let out = train.wait_with_output().unwrap();
        // (2.4 s here; bounded by the learner's 3 s drain and one checkpoint write.)
        assert!(started.elapsed() < Duration::from_secs(30), "{name}: the stop took {:?}", started.elapsed());
        let at = interrupted_at(&out, 130);
        let run = dir.join(name);
        for f in ["checkpoint.safetensors", "policy.safetensors", "curve.csv"] {
            assert!(run.join(f).exists(), "{name}: {f}");
        }
        if name == "mid" {
            // (No periodic checkpoint was due: everything in it comes from the interrupt.)
            assert!(at > 0, "mid-run, the checkpoint holds no follower-episode");
        }
        // `--resume` goes on from that moment.
        let to = (at / 2 + 20) * 2;
        let ck = run.join("checkpoint.safetensors");
        ok(&["train", "--resume", ck.to_str().unwrap(), "--episodes", &to.to_string()], &dir);
        let s = summary(&run);
        assert_eq!(s["learner"]["resumed_at_episodes"], at, "{name}: {s}");
        // The run flies on from the last complete world episode: a follower whose episode of
        // the one cut short had already ended flies it again, and it counts once more.
        let episodes = s["learner"]["episodes"].as_u64().unwrap();
        assert!((to..to + 2).contains(&episodes), "{name}: {episodes} episodes for a budget of {to}: {s}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn sigterm_keeps_the_in_process_training() {
    let dir = fresh_dir("sigterm-in-process");
    let args = ["train", "--in-process", "--episodes", "100000", "--checkpoint-every", "1000000", "--out", "r"];
    let train = train_in_own_group(&args, &dir);
    let _guard = support::InterruptOnPanic(train.id());
    std::thread::sleep(Duration::from_secs(5));
    assert!(Command::new("kill").args(["-TERM", &train.id().to_string()]).status().unwrap().success());
    let out = train.wait_with_output().unwrap();
    let at = interrupted_at(&out, 143);
    assert!(at > 0);
    let ck = dir.join("r/checkpoint.safetensors");
    ok(&["train", "--in-process", "--resume", ck.to_str().unwrap(), "--episodes", &(at + 10).to_string()], &dir);
    assert_eq!(summary(&dir.join("r"))["episodes"], at + 10);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Processes started by hand, killed (SIGKILL) when the test ends, their shared memory removed.
struct ByHand(Vec<Child>);

impl ByHand {
    fn start(&mut self, args: &[&str]) -> usize {
        self.start_in(None, args)
    }

    /// Starts a process in shared-memory domain `domain` (None: the default one).
    fn start_in(&mut self, domain: Option<&str>, args: &[&str]) -> usize {
        let mut c = Command::new(support::flock());
        if let Some(d) = domain {
            c.env(messages::bus::SHM_DOMAIN_ENV, d);
        }
        let child = c.args(args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().expect("start a flock process");
        self.0.push(child);
        self.0.len() - 1
    }

    fn sigterm(&self, i: usize) {
        assert!(Command::new("kill").args(["-TERM", &self.0[i].id().to_string()]).status().unwrap().success());
    }

    /// Waits up to `limit` for process `i` to exit; its status, standard output and error.
    fn wait(&mut self, i: usize, limit: Duration) -> (std::process::ExitStatus, String, String) {
        let deadline = Instant::now() + limit;
        let status = loop {
            if let Some(s) = self.0[i].try_wait().unwrap() {
                break s;
            }
            assert!(Instant::now() < deadline, "process {i} still runs after {limit:?}");
            std::thread::sleep(Duration::from_millis(20));
        };
        let read = |r: Option<&mut dyn std::io::Read>| {
            let mut s = String::new();
            if let Some(r) = r {
                let _ = r.read_to_string(&mut s);
            }
            s
        };
        let c = &mut self.0[i];
        let out = read(c.stdout.as_mut().map(|r| r as &mut dyn std::io::Read));
        let err = read(c.stderr.as_mut().map(|r| r as &mut dyn std::io::Read));
        (status, out, err)
    }
}

impl Drop for ByHand {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
        Bus::clean_dead_nodes();
    }
}

/// SIGTERM to process `i`: it exits 143 (128 + SIGTERM) within 20 s without an error line,
/// and its report (returned) says it was interrupted.
fn stopped_by_sigterm(p: &mut ByHand, i: usize) -> (serde_json::Value, String) {
    p.sigterm(i);
    let (status, out, err) = p.wait(i, Duration::from_secs(20));
    assert_eq!(status.code(), Some(143), "{err}");
    assert!(!err.to_lowercase().contains("error"), "{err}");
    let report: serde_json::Value = serde_json::from_str(out.trim()).unwrap_or_else(|e| panic!("{e}: {out}"));
    assert_eq!(report["interrupted"], true, "{report}");
    (report, err)
}

/// A learner started by hand (as systemd, a container or a cluster manager starts one)
/// keeps its work on SIGTERM: it drains what is queued, writes checkpoint, policy and curve,
/// prints its report and exits 143, with no error line.
#[test]
fn a_learner_started_by_hand_writes_its_training_on_sigterm() {
    let dir = fresh_dir("learner-sigterm");
    let run = format!("bysig{}", std::process::id());
    let (policy, curve, ck) =
        (dir.join("policy.safetensors"), dir.join("curve.csv"), dir.join("checkpoint.safetensors"));
    let mut p = ByHand(Vec::new());
    p.start(&["simulator", "--run-id", &run, "--followers", "1", "--family", "train", "--episodes", "100000"]);
    let learner = p.start(&[
        "learner",
        "--run-id",
        &run,
        "--followers",
        "1",
        "--timeout-ms",
        "60000",
        "--checkpoint-every",
        "1000000",
        "--policy-out",
        policy.to_str().unwrap(),
        "--curve-out",
        curve.to_str().unwrap(),
        "--checkpoint",
        ck.to_str().unwrap(),
    ]);
    p.start(&["leader", "--run-id", &run]);
    p.start(&["follower", "--run-id", &run, "--id", "1", "--train"]);
    std::thread::sleep(Duration::from_secs(6));
    assert!(!ck.exists() && !policy.exists(), "nothing is written before the stop");
    let (report, err) = stopped_by_sigterm(&mut p, learner);
    assert!(err.contains("learner: interrupted"), "{err}");
    assert!(report["episodes"].as_u64().unwrap() > 0 && report["updates"].as_u64().unwrap() > 0, "{report}");
    assert!(report["checkpoints"].as_u64().unwrap() >= 1, "{report}");
    for f in [&policy, &curve, &ck] {
        assert!(f.metadata().is_ok_and(|m| m.len() > 0), "{} was not written", f.display());
    }
    drop(p);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A learner blocked on its events (its run's simulator up, no follower yet: the learner host
/// of a cross-host run waiting for the network) used to end with "error: wait for an event:
/// InterruptSignal" on SIGTERM and write nothing; it stops as a busy one does.
#[test]
fn an_idle_learner_started_by_hand_stops_cleanly_on_sigterm() {
    let dir = fresh_dir("learner-sigterm-idle");
    let run = format!("bysigi{}", std::process::id());
    let (policy, ck) = (dir.join("policy.safetensors"), dir.join("checkpoint.safetensors"));
    let mut p = ByHand(Vec::new());
    p.start(&["simulator", "--run-id", &run, "--followers", "1", "--family", "train", "--episodes", "100"]);
    let learner = p.start(&[
        "learner",
        "--run-id",
        &run,
        "--followers",
        "1",
        "--timeout-ms",
        "60000",
        "--policy-out",
        policy.to_str().unwrap(),
        "--checkpoint",
        ck.to_str().unwrap(),
    ]);
    std::thread::sleep(Duration::from_secs(3));
    stopped_by_sigterm(&mut p, learner);
    assert!(policy.exists() && ck.exists());
    drop(p);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A learner still waiting for its run's simulator stops at once on SIGTERM (it used to
/// wait out its timeout and then fail).
#[test]
fn a_learner_waiting_for_its_run_stops_at_once_on_sigterm() {
    let dir = fresh_dir("learner-sigterm-waiting");
    let run = format!("bysigw{}", std::process::id());
    let policy = dir.join("policy.safetensors");
    let mut p = ByHand(Vec::new());
    let learner = p.start(&[
        "learner",
        "--run-id",
        &run,
        "--followers",
        "1",
        "--timeout-ms",
        "30000",
        "--policy-out",
        policy.to_str().unwrap(),
    ]);
    std::thread::sleep(Duration::from_millis(700));
    let t = Instant::now();
    p.sigterm(learner);
    let (status, _, err) = p.wait(learner, Duration::from_secs(5));
    assert!(t.elapsed() < Duration::from_secs(2), "took {:?}", t.elapsed());
    assert_eq!(status.code(), Some(143), "{err}");
    assert!(err.contains("stopped before the run's simulator appeared") && !err.contains("error"), "{err}");
    assert!(!policy.exists());
    drop(p);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Every method trains over processes: the follower flies whatever actor the learner trains
/// (its shape comes with the weights), CACLA's 6-32-1 as the deep methods' 6-256-256-128-1.
#[test]
fn every_method_trains_over_processes() {
    let dir = fresh_dir("every-method");
    for method in ["cacla", "cacer", "cacer-p", "cacer-dp", "ddpg"] {
        ok(&["train", "--method", method, "--followers", "2", "--episodes", "20", "--out", method], &dir);
        let s = summary(&dir.join(method));
        assert_eq!(s["learner"]["episodes"], 20, "{method}: {s}");
        assert_eq!(s["transitions_received"], 20 * 30, "{method}: {s}");
        assert!(s["restarts"].as_object().unwrap().is_empty(), "{method}: a process died: {s}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Every process kind of a run started by hand (as systemd or a container starts one) ends
/// cleanly on SIGTERM: the follower gives the learner what its outbox holds, the leader
/// leaves, the simulator ends the run (its shutdown reaches the learner, which writes its
/// training and exits 0); each prints its report (`"interrupted": true`) and exits 143
/// without an error line, and nothing of theirs is left in shared memory.
#[test]
fn simulator_leader_and_follower_started_by_hand_stop_cleanly_on_sigterm() {
    let dir = fresh_dir("every-kind-sigterm");
    let run = format!("bysigk{}", std::process::id());
    let domain = format!("flsig{}", std::process::id());
    let d = Some(domain.as_str());
    let policy = dir.join("policy.safetensors");
    let mut p = ByHand(Vec::new());
    let sim = p
        .start_in(d, &["simulator", "--run-id", &run, "--followers", "1", "--family", "train", "--episodes", "100000"]);
    let learner = p.start_in(
        d,
        &[
            "learner",
            "--run-id",
            &run,
            "--followers",
            "1",
            "--timeout-ms",
            "60000",
            "--policy-out",
            policy.to_str().unwrap(),
        ],
    );
    let leader = p.start_in(d, &["leader", "--run-id", &run]);
    let follower = p.start_in(d, &["follower", "--run-id", &run, "--id", "1", "--train"]);
    std::thread::sleep(Duration::from_secs(5));

    let (f, err) = stopped_by_sigterm(&mut p, follower);
    assert!(err.contains("follower 1: interrupted"), "{err}");
    assert!(f["steps"].as_u64().unwrap() > 0 && f["transitions_sent"].as_u64().unwrap() > 0, "{f}");
    // The learner was there to take them: nothing is left in the outbox.
    assert_eq!(f["transitions_untaken"], 0, "{f}");

    let (l, err) = stopped_by_sigterm(&mut p, leader);
    assert!(err.contains("leader: interrupted") && l["steps"].as_u64().unwrap() > 0, "{l}: {err}");

    let (s, err) = stopped_by_sigterm(&mut p, sim);
    assert!(err.contains("simulator: interrupted") && s["steps"].as_u64().unwrap() > 0, "{s}: {err}");

    // The simulator's shutdown is the end of the run for the learner: it finishes normally.
    let (status, out, err) = p.wait(learner, Duration::from_secs(30));
    assert!(status.success(), "{err}");
    let r: serde_json::Value = serde_json::from_str(out.trim()).unwrap_or_else(|e| panic!("{e}: {out}"));
    assert!(r["updates"].as_u64().unwrap() > 0 && policy.exists(), "{r}");

    // Every node removed what it had in shared memory; only the domain's own file is left,
    // and it goes with the domain.
    let left: Vec<_> = Bus::domain_files(&domain)
        .unwrap()
        .into_iter()
        .filter(|f| !f.to_string_lossy().ends_with(".global_mgmt"))
        .collect();
    assert!(left.is_empty(), "left in /dev/shm: {left:?}");
    Bus::remove_domain(&domain).unwrap();
    assert!(Bus::domain_files(&domain).unwrap().is_empty());
    drop(p);
    std::fs::remove_dir_all(&dir).unwrap();
}
