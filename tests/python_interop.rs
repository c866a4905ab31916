//! Readers nobody here wrote: Python's `mcap` package (with `mcap-protobuf-support` for the
//! Foxglove SDK's protobuf messages) opens a recording of `flock fly` and one of the layout
//! before the SDK (tests/fixtures), and a numpy forward pass written from docs/policy-file.md's
//! layout of the policy file (read with the `safetensors` package) gives flock's actions; and a
//! Foxglove WebSocket client on the `websockets` package watches `flock fly --live`. `.ci/run` installs the packages; the test
//! installs them itself (pip --user) where they are missing.

mod support;

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::OnceLock;

fn python() -> &'static str {
    static READY: OnceLock<()> = OnceLock::new();
    READY.get_or_init(|| {
        let has = || {
            Command::new("python3")
                .args(["-c", "import mcap, mcap_protobuf, safetensors, numpy, websockets"])
                .status()
                .is_ok_and(|s| s.success())
        };
        if !has() {
            let _ = Command::new("python3")
                .args(["-m", "pip", "install", "--quiet", "--user"])
                .args(["mcap", "mcap-protobuf-support", "safetensors", "numpy", "websockets"])
                .status();
        }
        assert!(
            has(),
            "python3 with the mcap, mcap-protobuf-support, safetensors, numpy and websockets packages is \
             needed (pip install mcap mcap-protobuf-support safetensors numpy websockets)"
        );
    });
    "python3"
}

fn script(name: &str) -> PathBuf {
    support::tests_dir().join("python").join(name)
}

/// `--layout` and the repository's Foxglove layout, for read_mcap.py.
fn layout() -> [PathBuf; 2] {
    let file = support::workspace_dir().join("docs").join("foxglove").join("flock-layout.json");
    ["--layout".into(), file]
}

fn fresh_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("flock-python-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run_ok(cmd: &mut Command) -> String {
    let out = cmd.output().unwrap();
    assert!(out.status.success(), "{cmd:?}: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn pythons_mcap_reader_finds_every_channel_and_one_state_per_uav_per_step() {
    let dir = fresh_dir("mcap");
    let run = dir.join("fly");
    run_ok(Command::new(support::flock()).args(["fly", "--policy", "imitation", "--followers", "2"]).args([
        "--episodes",
        "2",
        "--out",
        run.to_str().unwrap(),
    ]));
    let file = run.join("recording.mcap");
    let out = run_ok(Command::new(python()).arg(script("read_mcap.py")).arg(&file));
    let r: serde_json::Value = serde_json::from_str(&out).unwrap();
    let ch = &r["channels"];
    // flock's own channels are JSON with a JSON schema; Foxglove's, the SDK's protobuf.
    for (topic, schema, encoding) in [
        ("/uav/0/state", "flock.UavState", "json"),
        ("/uav/2/state", "flock.UavState", "json"),
        ("/leader/broadcast", "flock.LeaderBroadcast", "json"),
        ("/follower/1/station", "flock.Station", "json"),
        ("/follower/2/station", "flock.Station", "json"),
        ("/scene", "foxglove.SceneUpdate", "protobuf"),
        ("/tf", "foxglove.FrameTransform", "protobuf"),
        ("/poses", "foxglove.PosesInFrame", "protobuf"),
    ] {
        assert_eq!(ch[topic]["schema"], schema, "{topic}: {ch}");
        let schema_encoding = if encoding == "json" { "jsonschema" } else { "protobuf" };
        assert_eq!(ch[topic]["schema_encoding"], schema_encoding, "{topic}");
        assert_eq!(ch[topic]["message_encoding"], encoding, "{topic}");
    }
    // The 3D panel's content: an entity per UAV (the leader's with its trail and the band's
    // two rings), labelled, and a transform world -> uav<id> per UAV.
    assert_eq!(r["scene"]["entities"], serde_json::json!([3]), "{r}");
    assert_eq!(r["scene"]["leader_lines"], serde_json::json!([3]), "{r}");
    assert_eq!(r["scene"]["texts"], serde_json::json!(["follower 1", "follower 2", "leader"]), "{r}");
    assert_eq!(r["tf"], serde_json::json!(["world->uav0", "world->uav1", "world->uav2"]), "{r}");
    for (topic, field) in [("/scene", "entities"), ("/tf", "child_frame_id"), ("/poses", "poses")] {
        let fields = ch[topic]["schema_fields"].as_array().unwrap();
        assert!(fields.iter().any(|x| x == field), "{topic}.{field}: {fields:?}");
    }
    let fields = ch["/follower/1/station"]["schema_fields"].as_array().unwrap();
    for f in ["g", "rho_m", "z3_deg"] {
        assert!(fields.iter().any(|x| x == f), "{f}");
    }
    // 2 test episodes of 120 steps, 3 UAVs.
    let counts = r["counts"].as_object().unwrap();
    let states: u64 = counts
        .iter()
        .filter(|(t, _)| t.starts_with("/uav/") && t.ends_with("/state"))
        .map(|(_, n)| n.as_u64().unwrap())
        .sum();
    assert_eq!(states, 3 * 240, "{counts:?}");
    assert_eq!(counts["/tf"], 3 * 240);
    assert_eq!(counts["/scene"], 240);
    assert_eq!(r["bad"], serde_json::json!([]), "{r}");
    assert_eq!(r["compression"], serde_json::json!(["zstd"]));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// In one plane (SPEC-FLOCK.md) a recording carries each follower's nearest distance and
/// marks every loss of separation, in messages the `mcap` package decodes against their
/// schemas.
#[test]
fn a_one_plane_recording_carries_the_nearest_distance_and_marks_losses_of_separation() {
    let dir = fresh_dir("mcap-plane");
    std::fs::write(dir.join("plane.toml"), "[flock]\nsame_altitude = true\n").unwrap();
    // Six followers circling at 30 deg of roll (17.7 m radius) from starts 15 m apart or
    // more: they come closer than d_safe.
    run_ok(
        Command::new(support::flock())
            .args(["rollout", "--policy", "hold", "--hold-roll-deg", "30", "--followers", "6", "--episodes", "2"])
            .args(["--family", "test", "--config", "plane.toml", "--out", "r.csv", "--record", "r.mcap"])
            .current_dir(&dir),
    );
    let out = run_ok(Command::new(python()).arg(script("read_mcap.py")).arg(dir.join("r.mcap")).args(layout()));
    let r: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(r["bad"], serde_json::json!([]), "{r}");
    // The layout's separation tab plots what a one-plane recording holds.
    assert_eq!(r["layout"]["missing_field"], serde_json::json!([]), "{r}");
    let resolved = r["layout"]["resolved"].as_array().unwrap();
    for p in ["/follower/3/station.nearest_m", "/flock/separation.min_pair_m", "/flock/separation.collisions"] {
        assert!(resolved.iter().any(|x| x == p), "{p}: {resolved:?}");
    }
    let ch = &r["channels"];
    assert_eq!(ch["/flock/separation"]["schema"], "flock.Separation", "{ch}");
    let fields = ch["/follower/3/station"]["schema_fields"].as_array().unwrap();
    for f in ["nearest_m", "loss_of_separation"] {
        assert!(fields.iter().any(|x| x == f), "{f}: {fields:?}");
    }
    assert_eq!(r["counts"]["/flock/separation"], 240, "{r}");
    let flagged = r["loss_of_separation"].as_object().unwrap();
    let periods = flagged.get("/flock/separation").and_then(|v| v.as_u64()).unwrap_or(0);
    let stations: u64 = flagged.iter().filter(|(t, _)| t.ends_with("/station")).map(|(_, n)| n.as_u64().unwrap()).sum();
    assert!(periods > 0 && periods <= 240 && stations > 0 && stations <= 6 * 240, "{flagged:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A recording of the layout before flock wrote through Foxglove's SDK (every channel JSON,
/// `foxglove.*` under hand-written JSON schemas; `flock rollout --followers 2 --steps 8
/// --policy hold --hold-roll-deg 30` in one plane, made before the change) still reads.
#[test]
fn a_recording_of_the_layout_before_the_sdk_still_reads() {
    let file = support::tests_dir().join("fixtures").join("recording-json-2026-12.mcap");
    let out = run_ok(Command::new(python()).arg(script("read_mcap.py")).arg(&file));
    let r: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(r["bad"], serde_json::json!([]), "{r}");
    assert_eq!(r["channels"]["/scene"]["message_encoding"], "json", "{r}");
    assert_eq!(r["channels"]["/follower/2/station"]["schema"], "flock.Station", "{r}");
    for topic in ["/uav/0/state", "/uav/2/state", "/follower/1/station", "/scene", "/poses", "/flock/separation"] {
        assert_eq!(r["counts"][topic], 8, "{topic}: {r}");
    }
    assert_eq!(r["counts"]["/tf"], 24, "{r}");
    assert_eq!(r["scene"]["entities"], serde_json::json!([3]), "{r}");
}

#[test]
fn a_numpy_forward_pass_from_the_documented_layout_gives_flocks_actions() {
    let dir = fresh_dir("policy");
    run_ok(
        Command::new(support::flock())
            .args(["train", "--in-process", "--episodes", "4", "--out", "run"])
            .current_dir(&dir),
    );
    let policy = dir.join("run/policy.safetensors");
    let states = "50,0,10,0,0,0\n30,-20,-45,5,3,2\n-80,120,170,-30,25,-10\n0.5,0.5,0,0,0,0\n200,-200,-179,44,-44,30\n";
    let feed = |cmd: &mut Command| -> String {
        let mut child = cmd.stdin(Stdio::piped()).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
        child.stdin.take().unwrap().write_all(states.as_bytes()).unwrap();
        let out = child.wait_with_output().unwrap();
        assert!(out.status.success(), "{cmd:?}: {}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8(out.stdout).unwrap()
    };
    let ours = feed(Command::new(support::flock()).arg("act").arg("--policy").arg(&policy));
    let theirs = feed(Command::new(python()).arg(script("policy_forward.py")).arg(&policy));
    let ours: Vec<f64> = ours.lines().skip(1).map(|l| l.split(',').next().unwrap().parse().unwrap()).collect();
    let theirs: Vec<f64> = theirs.lines().map(|l| l.parse().unwrap()).collect();
    assert_eq!(ours.len(), 5);
    assert_eq!(theirs.len(), 5);
    for (a, b) in ours.iter().zip(&theirs) {
        assert!((a - b).abs() < 1e-5, "flock {a} numpy {b}");
        assert!((-1.0..=1.0).contains(a));
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_recorded_training_run_holds_the_flight_and_the_learners_metrics() {
    let dir = fresh_dir("train");
    let file = dir.join("train.mcap");
    run_ok(
        Command::new(support::flock())
            .args(["train", "--followers", "2", "--episodes", "10", "--out", "run", "--record"])
            .arg(&file)
            .current_dir(&dir),
    );
    let out = run_ok(Command::new(python()).arg(script("read_mcap.py")).arg(&file).args(layout()));
    let r: serde_json::Value = serde_json::from_str(&out).unwrap();
    // Every series of the layout (docs/foxglove) that a training run over processes has a
    // topic for names a field of it: rho, g and z3 per follower, the learner's metrics (and,
    // declared but off the plane in no message, the nearest distance).
    assert_eq!(r["layout"]["missing_field"], serde_json::json!([]), "{r}");
    let declared = serde_json::json!(["/follower/1/station.nearest_m", "/follower/2/station.nearest_m"]);
    assert_eq!(r["layout"]["declared_only"], declared, "{r}");
    let resolved = r["layout"]["resolved"].as_array().unwrap();
    for p in [
        "/follower/1/station.rho_m",
        "/follower/2/station.g",
        "/follower/2/station.z3_deg",
        "/learner/metrics.critic_loss",
        "/learner/metrics.actor_loss",
        "/learner/metrics.episode_g",
        "/learner/metrics.updates",
    ] {
        assert!(resolved.iter().any(|x| x == p), "{p}: {resolved:?}");
    }
    let counts = &r["counts"];
    // 5 world episodes of 30 steps, 3 UAVs; one metrics message per follower-episode.
    for uav in 0..3 {
        assert_eq!(counts[format!("/uav/{uav}/state")], 150, "{counts}");
    }
    assert_eq!(counts["/learner/metrics"], 10, "{counts}");
    assert_eq!(r["channels"]["/learner/metrics"]["schema"], "flock.Metrics");
    assert_eq!(r["bad"], serde_json::json!([]), "{r}");
    // The run folder's evaluation flight is recorded too.
    assert!(dir.join("run/flight.mcap").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A port on 127.0.0.1 that nothing listens on (now).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// `flock fly` of 2 followers, 1 test episode, reporting as JSON, with `extra` flags.
fn fly_json(dir: &std::path::Path, name: &str, extra: &[&str]) -> serde_json::Value {
    let out = run_ok(
        Command::new(support::flock())
            .args(["fly", "--policy", "imitation", "--followers", "2", "--json", "--out"])
            .arg(dir.join(name))
            .args(extra),
    );
    serde_json::from_str(out.trim()).unwrap()
}

/// A Foxglove WebSocket client (tests/python/live_client.py, on the `websockets` package)
/// subscribes to every channel of `flock fly --live` before the first step, decodes every
/// message (JSON, and protobuf from the advertised descriptor sets) and finds every UAV's
/// state of every step; the flight is the one flown without the live view.
#[test]
fn a_live_client_decodes_every_channel_and_finds_every_uavs_state_of_every_step() {
    let dir = fresh_dir("live");
    let addr = format!("127.0.0.1:{}", free_port());
    let client = Command::new(python())
        .arg(script("live_client.py"))
        .arg(format!("ws://{addr}"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let watched = fly_json(&dir, "live", &["--live", &addr, "--live-wait", "20"]);
    let seen = client.wait_with_output().unwrap();
    assert!(seen.status.success(), "client: {}", String::from_utf8_lossy(&seen.stderr));
    let r: serde_json::Value = serde_json::from_slice(&seen.stdout).unwrap();
    assert_eq!(r["bad"], serde_json::json!([]), "{r}");
    for (topic, encoding) in [
        ("/uav/0/state", "json"),
        ("/uav/2/state", "json"),
        ("/leader/broadcast", "json"),
        ("/follower/1/station", "json"),
        ("/follower/2/station", "json"),
        ("/simulator/metrics", "json"),
        ("/scene", "protobuf"),
        ("/tf", "protobuf"),
        ("/poses", "protobuf"),
    ] {
        assert_eq!(r["channels"][topic]["encoding"], encoding, "{topic}: {r}");
        let n = if topic == "/tf" { 3 * 120 } else { 120 };
        assert_eq!(r["counts"][topic], n, "{topic}: {r}");
    }
    let every_step: Vec<serde_json::Value> = (0..120).map(|k| serde_json::json!([0, k])).collect();
    for uav in ["0", "1", "2"] {
        assert_eq!(r["states"][uav], serde_json::json!(every_step), "UAV {uav}");
    }
    let live = &watched["live"];
    assert_eq!(live["connections"], 1, "{watched}");
    // One client subscribed to every channel before the first step, and it found every
    // message: the summary counts each, none dropped.
    let to_clients = live["messages_to_clients"].as_u64().unwrap();
    assert!(to_clients >= 12 * 120, "{watched}");
    assert_eq!((live["sent"].as_u64(), live["dropped"].as_u64()), (Some(to_clients), Some(0)), "{watched}");
    // The live view changes nothing of what is flown.
    let plain = fly_json(&dir, "plain", &[]);
    for k in ["episode_means", "g_ave", "missed", "steps"] {
        assert_eq!(watched[k], plain[k], "{k}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Twenty clients at once, one of them sending garbage first (text that is not JSON, an
/// unknown op and opcode, subscriptions to no channel): every one finds every UAV's state
/// of every step, the summary counts each piece of garbage as the client sent it, and the
/// flight is the one flown without them.
#[test]
fn twenty_live_clients_at_once_each_find_every_step_and_garbage_changes_nothing() {
    let dir = fresh_dir("live-twenty");
    let addr = format!("127.0.0.1:{}", free_port());
    let clients: Vec<_> = (0..20)
        .map(|k| {
            let mut c = Command::new(python());
            c.arg(script("live_client.py")).arg(format!("ws://{addr}"));
            if k == 0 {
                c.arg("--garbage");
            }
            c.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap()
        })
        .collect();
    // Paced (120 steps in 6 s): twenty Python clients decoding every message on two cores
    // keep up then; a client that falls behind loses the oldest messages.
    let live = ["--live", &addr, "--live-wait", "20", "--live-clients", "20", "--realtime", "20"];
    let watched = fly_json(&dir, "twenty", &live);
    let every_step: Vec<serde_json::Value> = (0..120).map(|k| serde_json::json!([0, k])).collect();
    let mut garbage_sent = serde_json::Value::Null;
    for (k, c) in clients.into_iter().enumerate() {
        let seen = c.wait_with_output().unwrap();
        assert!(seen.status.success(), "client {k}: {}", String::from_utf8_lossy(&seen.stderr));
        let r: serde_json::Value = serde_json::from_slice(&seen.stdout).unwrap();
        assert_eq!(r["bad"], serde_json::json!([]), "client {k}: {r}");
        for uav in ["0", "1", "2"] {
            assert_eq!(r["states"][uav], serde_json::json!(every_step), "client {k}, UAV {uav}");
        }
        if k == 0 {
            garbage_sent = r["garbage_sent"].clone();
        }
    }
    let live = &watched["live"];
    assert_eq!(live["connections"], 20, "{watched}");
    // Each piece of garbage counted by its kind, exactly as the client sent it.
    for kind in ["not_json", "unknown_op", "unknown_binary_opcode"] {
        assert!(garbage_sent[kind].as_u64().unwrap() > 0, "{garbage_sent}");
        assert_eq!(live["garbage"][kind], garbage_sent[kind], "{kind}: {watched}");
    }
    assert_eq!(live["garbage"]["malformed"], 0, "{watched}");
    assert_eq!(live["unknown_channel_subscriptions"], garbage_sent["unknown_channel_subscriptions"], "{watched}");
    let to_clients = live["messages_to_clients"].as_u64().unwrap();
    assert_eq!(live["sent"].as_u64().unwrap() + live["dropped"].as_u64().unwrap(), to_clients, "{watched}");
    let plain = fly_json(&dir, "plain", &[]);
    for k in ["episode_means", "g_ave", "missed", "steps"] {
        assert_eq!(watched[k], plain[k], "{k}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `flock train --live`: over processes the simulator streams the flight and the learner's
/// metrics, every UAV's state of every step and every metrics message; in-process the
/// learner's metrics of every round.
#[test]
fn a_live_client_watches_a_training_over_processes_and_in_process() {
    let dir = fresh_dir("live-train");
    let watch = |name: &str, args: &[&str]| -> serde_json::Value {
        let addr = format!("127.0.0.1:{}", free_port());
        let client = Command::new(python())
            .arg(script("live_client.py"))
            .arg(format!("ws://{addr}"))
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        run_ok(
            Command::new(support::flock())
                .arg("train")
                .args(args)
                .args(["--out", name, "--record", &format!("{name}.mcap"), "--live", &addr, "--live-wait", "20"])
                .current_dir(&dir),
        );
        let seen = client.wait_with_output().unwrap();
        assert!(seen.status.success(), "client: {}", String::from_utf8_lossy(&seen.stderr));
        serde_json::from_slice(&seen.stdout).unwrap()
    };
    let r = watch("processes", &["--followers", "2", "--episodes", "10"]);
    assert_eq!(r["bad"], serde_json::json!([]), "{r}");
    // 5 world episodes of 30 steps, 3 UAVs; one metrics message per follower-episode.
    let every_step: Vec<serde_json::Value> =
        (0..5).flat_map(|e| (0..30).map(move |k| serde_json::json!([e, k]))).collect();
    for uav in ["0", "1", "2"] {
        assert_eq!(r["states"][uav], serde_json::json!(every_step), "UAV {uav}");
    }
    assert_eq!(r["counts"]["/learner/metrics"], 10, "{r}");
    let r = watch("in-process", &["--in-process", "--episodes", "40"]);
    assert_eq!(r["bad"], serde_json::json!([]), "{r}");
    assert_eq!(r["counts"]["/learner/metrics"], 40, "{r}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A client that subscribes and then reads nothing does not hold the flight up: it ends,
/// recorded in full, the same flight as without the live view; what the client could not
/// take (a flight long enough to overflow its queue many times) is counted as dropped.
#[test]
fn a_stalled_live_client_does_not_hold_the_flight() {
    let dir = fresh_dir("live-stall");
    let addr = format!("127.0.0.1:{}", free_port());
    let mut client = Command::new(python())
        .arg(script("live_client.py"))
        .args([format!("ws://{addr}").as_str(), "--stall"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let episodes = "20";
    let r = fly_json(&dir, "stall", &["--live", &addr, "--live-wait", "20", "--episodes", episodes]);
    let _ = client.kill();
    let _ = client.wait();
    assert_eq!(r["steps"], 2400, "{r}");
    assert_eq!(r["missed"], serde_json::json!([0, 0, 0]), "{r}");
    let live = &r["live"];
    assert_eq!(live["connections"], 1, "{r}");
    // 11 messages a step for 2400 steps: far more than the client's socket buffers and its
    // queue of 4096 hold. One client: it lost them all.
    let (to_clients, dropped) = (live["messages_to_clients"].as_u64().unwrap(), live["dropped"].as_u64().unwrap());
    assert!(to_clients >= 11 * 2400 && dropped > 0, "{r}");
    assert_eq!(live["dropped_max_client"].as_u64(), Some(dropped), "{r}");
    assert_eq!(live["sent"].as_u64().unwrap() + dropped, to_clients, "{r}");
    let out = run_ok(Command::new(python()).arg(script("read_mcap.py")).arg(dir.join("stall/recording.mcap")));
    let rec: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(rec["counts"]["/uav/2/state"], 2400, "{rec}");
    // The flight is the one flown unwatched.
    let plain = fly_json(&dir, "plain", &["--episodes", episodes]);
    for k in ["episode_means", "g_ave", "missed", "steps"] {
        assert_eq!(r[k], plain[k], "{k}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `--live` on an address that is taken: one clear error before any process starts (no
/// run folder either).
#[test]
fn a_live_address_that_is_taken_fails_before_any_process_starts() {
    let dir = fresh_dir("live-taken");
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let started = std::time::Instant::now();
    let out = Command::new(support::flock())
        .args(["fly", "--policy", "imitation", "--live", &addr, "--out"])
        .arg(dir.join("run"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(&format!("--live {addr}")) && err.contains("in use"), "{err}");
    assert!(!err.contains("simulator:"), "a process started: {err}");
    assert!(!dir.join("run").exists());
    assert!(started.elapsed() < std::time::Duration::from_secs(5));
    std::fs::remove_dir_all(&dir).unwrap();
}
