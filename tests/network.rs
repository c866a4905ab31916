//! Two hosts made of network namespaces (a veth pair, addresses of the test's own): the
//! learner on one, simulator + leader + followers on the other, a gateway on each, Zenoh
//! between them; each "host" has its own shared-memory domain (FLOCK_SHM_DOMAIN). A Python
//! `eclipse-zenoh` subscriber decodes the leader broadcast and a follower's state from
//! PROTOCOL.md alone. Needs root (ip netns); without it the test says so and passes.

mod support;

use flock::netns::{Hosts, NetnsError, ip};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// The network tests run one at a time: each starts a dozen processes, and on two cores
/// three at once starve the TLS handshakes and keep-alives.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// The two hosts, or None (and a word) where namespaces cannot be made.
fn hosts(tag: &str) -> Option<Hosts> {
    match Hosts::create(tag) {
        Ok(h) => Some(h),
        Err(NetnsError::Unavailable) => {
            eprintln!("SKIPPED: cannot create network namespaces here (needs root and iproute2)");
            None
        }
        Err(e) => panic!("{e}"),
    }
}

/// Kills the children on drop (a failed test leaves nothing running).
struct Procs(Vec<(String, Child)>);

impl Procs {
    fn start(&mut self, name: &str, c: &mut Command) {
        let child = c.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().expect("spawn");
        self.0.push((name.to_string(), child));
    }

    fn finish(&mut self, name: &str, timeout: Duration) -> Output {
        let i = self.0.iter().position(|(n, _)| n == name).expect("started");
        let (_, mut child) = self.0.remove(i);
        let start = Instant::now();
        while child.try_wait().unwrap().is_none() {
            if start.elapsed() > timeout {
                let _ = child.kill();
                let out = child.wait_with_output().unwrap();
                panic!("{name} did not finish: {}\n{}", String::from_utf8_lossy(&out.stderr), self.stop_and_tell());
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let out = child.wait_with_output().unwrap();
        if !out.status.success() {
            panic!("{name} failed: {}\n{}", String::from_utf8_lossy(&out.stderr), self.stop_and_tell());
        }
        out
    }

    /// Kills one (SIGKILL, as a crash would).
    fn kill(&mut self, name: &str) {
        let i = self.0.iter().position(|(n, _)| n == name).expect("started");
        let (_, mut child) = self.0.remove(i);
        let _ = child.kill();
        let _ = child.wait();
    }

    /// Stops the others and says what they printed (for a failure's message).
    fn stop_and_tell(&mut self) -> String {
        let mut all = String::new();
        for (name, mut c) in self.0.drain(..) {
            let _ = c.kill();
            if let Ok(o) = c.wait_with_output() {
                let err = String::from_utf8_lossy(&o.stderr);
                let tail: String = err.chars().rev().take(600).collect::<Vec<_>>().into_iter().rev().collect();
                all += &format!("--- {name}: {}\n{tail}\n", String::from_utf8_lossy(&o.stdout).trim());
            }
        }
        all
    }
}

impl Drop for Procs {
    fn drop(&mut self) {
        for (_, c) in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn json(o: &Output) -> serde_json::Value {
    let text = String::from_utf8_lossy(&o.stdout);
    serde_json::from_str(text.trim().lines().last().unwrap_or("")).unwrap_or_else(|_| panic!("not JSON: {text}"))
}

fn python_zenoh() -> bool {
    let has = || Command::new("python3").args(["-c", "import zenoh"]).status().is_ok_and(|s| s.success());
    if !has() {
        let _ = Command::new("python3")
            .args(["-m", "pip", "install", "--quiet", "--user", "eclipse-zenoh==1.10.2"])
            .status();
    }
    has()
}

/// A training run across the two hosts: gateway A + learner on host 0; simulator, gateway
/// B, leader and 2 followers on host 1.
struct TwoHostRun<'h> {
    h: &'h Hosts,
    run: String,
    dir: PathBuf,
    p: Procs,
    /// Given to the learner and to each follower besides their usual flags.
    learner_args: Vec<String>,
    follower_args: Vec<String>,
}

/// What each process reported at the end.
struct Reports {
    sim: serde_json::Value,
    f1: serde_json::Value,
    f2: serde_json::Value,
    learner: serde_json::Value,
    ga: serde_json::Value,
    gb: serde_json::Value,
}

impl<'h> TwoHostRun<'h> {
    fn new(h: &'h Hosts, name: &str) -> TwoHostRun<'h> {
        let dir = std::env::temp_dir().join(format!("flock-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        TwoHostRun {
            h,
            run: format!("{name}{}", std::process::id()),
            dir,
            p: Procs(Vec::new()),
            learner_args: Vec::new(),
            follower_args: Vec::new(),
        }
    }

    /// `flock train --deterministic` by hand: the learner holds each step until both
    /// followers' transitions are in, the followers wait for the weights of every step; the
    /// policy is then the in-process trainer's of the same method and seed, bit for bit.
    fn deterministic(mut self, method: &str, seed: u64) -> TwoHostRun<'h> {
        self.learner_args = strings(&["--deterministic", "--method", method, "--seed", &seed.to_string()]);
        self.follower_args = strings(&["--deterministic"]);
        self
    }

    /// The policy file the learner wrote.
    fn policy(&self) -> Vec<u8> {
        std::fs::read(self.dir.join("policy.safetensors")).expect("the learner wrote its policy")
    }

    /// Gateway A (learner side, with `gateway_args`) and the learner.
    fn learner_host(&mut self, gateway_args: &[String]) {
        let (h, run) = (self.h, self.run.clone());
        self.p.start(
            "gateway A",
            h.cmd(0, &support::flock())
                .arg("gateway")
                .args(["--run-id", &run, "--side", "learner", "--followers", "2"])
                .args(gateway_args),
        );
        self.p.start(
            "learner",
            h.cmd(0, &support::flock())
                .arg("learner")
                .args(["--run-id", &run, "--followers", "2", "--timeout-ms", "60000", "--policy-out"])
                .arg(self.dir.join("policy.safetensors"))
                .args(&self.learner_args),
        );
    }

    /// The simulator first (it creates the host's services), then gateway B.
    fn flock_host(&mut self, sim_args: &[&str], gateway_args: &[String]) {
        let (h, run) = (self.h, self.run.clone());
        self.p.start(
            "simulator",
            h.cmd(1, &support::flock())
                .arg("simulator")
                .args(["--run-id", &run, "--followers", "2", "--family", "train"])
                .args(sim_args),
        );
        self.p.start(
            "gateway B",
            h.cmd(1, &support::flock()).arg("gateway").args(["--run-id", &run, "--side", "flock"]).args(gateway_args),
        );
    }

    /// The leader and the two followers (they fly once the learner's weights arrive).
    fn flock_agents(&mut self) {
        let (h, run) = (self.h, self.run.clone());
        self.p.start("leader", h.cmd(1, &support::flock()).arg("leader").args(["--run-id", &run]));
        for k in ["1", "2"] {
            self.p.start(
                &format!("follower {k}"),
                h.cmd(1, &support::flock())
                    .arg("follower")
                    .args(["--run-id", &run, "--id", k, "--train"])
                    .args(&self.follower_args),
            );
        }
    }

    fn finish(&mut self) -> Reports {
        let long = Duration::from_secs(90);
        let sim = json(&self.p.finish("simulator", long));
        let f1 = json(&self.p.finish("follower 1", long));
        let f2 = json(&self.p.finish("follower 2", long));
        self.p.finish("leader", long);
        let learner = json(&self.p.finish("learner", long));
        let gb = json(&self.p.finish("gateway B", long));
        let ga = json(&self.p.finish("gateway A", long));
        Reports { sim, f1, f2, learner, ga, gb }
    }
}

impl Drop for TwoHostRun<'_> {
    /// The hosts torn down: every process gone, then each host's shared-memory domain (the
    /// one `..._node.global_mgmt` file iceoryx2 keeps per domain, and what killed processes
    /// left).
    fn drop(&mut self) {
        for (_, c) in &mut self.p.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
        self.p.0.clear();
        remove_domains(self.h);
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// Removes both hosts' shared-memory domains (no process of them may live any more).
fn remove_domains(h: &Hosts) {
    for domain in &h.ns {
        if let Err(e) = messages::bus::Bus::remove_domain(domain) {
            eprintln!("shared-memory domain {domain} left behind: {e}");
        }
    }
}

fn strings(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

#[test]
fn training_runs_across_two_hosts_and_a_python_client_reads_the_flock() {
    let _serial = one_at_a_time();
    let Some(h) = hosts("t") else { return };
    assert!(python_zenoh(), "python3 with eclipse-zenoh==1.10.2 is needed (pip install eclipse-zenoh==1.10.2)");
    let (a, b) = (&h.addr[0], &h.addr[1]);
    let mut r = TwoHostRun::new(&h, "net");
    // Plain TCP between the test's own namespaces: opted into (--insecure).
    r.learner_host(&strings(&["--listen", &format!("tcp/{a}:7447"), "--insecure"]));
    let gb = ["--connect", &format!("tcp/{a}:7447"), "--listen", &format!("tcp/{b}:7448"), "--insecure"];
    r.flock_host(&["--episodes", "40"], &strings(&gb));
    // A client nobody here wrote, on the flock host's gateway.
    let script = support::tests_dir().join("python/zenoh_listen.py");
    let mut py = h
        .cmd(1, Path::new("python3"))
        .arg(&script)
        .args([&format!("tcp/{b}:7448"), &r.run, "1", "6"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = BufReader::new(py.stderr.take().unwrap());
    let mut line = String::new();
    err.read_line(&mut line).unwrap();
    assert_eq!(line.trim(), "ready", "the Python subscriber: {line}");
    r.flock_agents();
    let Reports { f1, f2, learner, ga, gb, .. } = r.finish();
    let py = py.wait_with_output().unwrap();
    assert!(py.status.success());
    let heard: serde_json::Value = serde_json::from_slice(&py.stdout).unwrap();

    // Every transition crossed: 40 world episodes x 30 steps x 2 followers.
    assert_eq!(learner["transitions"], 2400, "{learner}");
    assert_eq!(learner["per_follower"], serde_json::json!([0, 1200, 1200]));
    assert_eq!(gb["sent"]["learner/transition"], 2400, "{gb}");
    assert_eq!(ga["received"]["learner/transition"], 2400, "{ga}");
    assert_eq!(gb["transitions_acked"], 2400, "{gb}");
    assert_eq!((&gb["transitions_lost_in_transit"], &gb["transitions_dropped_outbox_full"]), (&0.into(), &0.into()));
    // Weights reached the remote followers (they flew versions past the initial actor).
    assert!(ga["sent"]["learner/weights"].as_u64().unwrap() > 1, "{ga}");
    assert!(
        f1["weights_version"].as_u64().unwrap() > 0 && f2["weights_version"].as_u64().unwrap() > 0,
        "{f1} {f2}\nlearner {learner}\ngateway A {ga}\ngateway B {gb}"
    );
    assert!(learner["newest_version_in_transitions"].as_u64().unwrap() > 0);
    // The Python client decoded broadcasts and follower 1's state.
    assert!(heard["broadcasts"].as_u64().unwrap() > 10 && heard["states"].as_u64().unwrap() > 10, "{heard}");
    assert_eq!(heard["bad"], 0);
    let b = &heard["last_broadcast"];
    let s = &heard["last_follower_state"];
    assert_eq!(b["protocol"], messages::PROTOCOL_VERSION);
    assert_eq!(s["uav"], 1);
    for v in [&b["x"], &b["y"], &s["x"], &s["y"]] {
        assert!(v.as_f64().unwrap().abs() < 5_000.0, "{heard}");
    }
    assert!(b["setpoint"].as_f64().unwrap().abs() <= 30f64.to_radians() + 1e-9, "{b}");
}

/// Zenoh's optional router: both gateways join as clients of a router (Python
/// `eclipse-zenoh` in router mode, on the learner's host) instead of meeting as peers.
#[test]
fn training_runs_with_both_gateways_as_clients_of_a_zenoh_router() {
    let _serial = one_at_a_time();
    let Some(h) = hosts("r") else { return };
    assert!(python_zenoh(), "python3 with eclipse-zenoh==1.10.2 is needed");
    let router_at = format!("tcp/{}:7450", h.addr[0]);
    let script = support::tests_dir().join("python/zenoh_router.py");
    let mut router = h
        .cmd(0, Path::new("python3"))
        .arg(&script)
        .arg(&router_at)
        .stdin(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(router.stderr.take().unwrap()).read_line(&mut line).unwrap();
    assert_eq!(line.trim(), "ready", "the router: {line}");
    let client = strings(&["--mode", "client", "--connect", &router_at, "--insecure"]);
    let mut r = TwoHostRun::new(&h, "rtr");
    r.learner_host(&client);
    r.flock_host(&["--episodes", "40"], &client);
    r.flock_agents();
    let Reports { f1, learner, ga, gb, .. } = r.finish();
    drop(router.stdin.take()); // the router's end
    let _ = router.wait();
    assert_eq!(learner["transitions"], 2400, "{learner}\n{gb}");
    assert_eq!(gb["transitions_acked"], 2400, "{gb}");
    assert!(f1["weights_version"].as_u64().unwrap() > 0, "{f1}\nlearner {learner}\ngateway A {ga}\ngateway B {gb}");
}

/// The run's certificate authority and the hosts' certificates it signed, made by `flock
/// gateway certs`; a rogue authority is the same command in another folder.
struct Certs {
    dir: PathBuf,
    rogue: PathBuf,
}

/// `flock gateway certs --out DIR --name NAME...` (and `extra` flags): its output.
fn gateway_certs(dir: &Path, names: &[&str], extra: &[&str]) -> Output {
    let mut c = support::process("gateway");
    c.arg("certs").arg("--out").arg(dir).args(extra);
    for n in names {
        c.args(["--name", n]);
    }
    c.output().unwrap()
}

impl Certs {
    fn make(dir: &Path) -> Certs {
        let ok = |dir: &Path, names: &[&str]| {
            let o = gateway_certs(dir, names, &[]);
            assert!(o.status.success(), "flock gateway certs: {}", String::from_utf8_lossy(&o.stderr));
        };
        ok(dir, &["learner-host", "flock-host"]);
        // A host added later: the authority already there signs it.
        ok(dir, &["stranger"]);
        let rogue = dir.join("rogue");
        ok(&rogue, &["rogue"]);
        Certs { dir: dir.to_path_buf(), rogue }
    }

    /// The gateway flags of `name` (signed by the run's CA).
    fn flags(&self, name: &str) -> Vec<String> {
        let p = |f: &str| self.dir.join(f).display().to_string();
        vec![
            "--tls-ca".into(),
            p("ca.pem"),
            "--tls-cert".into(),
            p(&format!("{name}.pem")),
            "--tls-key".into(),
            p(&format!("{name}.key")),
        ]
    }
}

/// Over TLS links between these namespaces Zenoh 1.10.2 loses a few messages now and then
/// (bursts of 2-4 puts, seen at every second run; plain TCP loses none): the gateways' resend
/// makes up for it, and the test demands every transition.
#[test]
fn over_mutual_tls_training_runs_and_peers_without_the_runs_certificate_or_name_inject_nothing() {
    let _serial = one_at_a_time();
    let Some(h) = hosts("s") else { return };
    assert!(python_zenoh(), "python3 with eclipse-zenoh==1.10.2 is needed");
    let mut r = TwoHostRun::new(&h, "tls");
    let certs = Certs::make(&r.dir.join("certs"));
    let a = &h.addr[0];
    // Access control on top: each host takes the run's data only from the other's name.
    // Unnumbered transitions (the intruders') are taken here: only TLS and access control
    // keep them out.
    r.learner_host(
        &[
            strings(&["--listen", &format!("tls/{a}:7447"), "--allow", "flock-host", "--accept-unnumbered"]),
            certs.flags("learner-host"),
        ]
        .concat(),
    );
    // Intruders on the flock's host, all trying the learner host's endpoint for 8 s from before the
    // flock's gateway starts (most of the run): one with a certificate of another
    // authority, one speaking plain TCP, and one with a certificate of the run's own
    // authority but a name the learner host does not allow. (They must not keep the flock
    // out either.)
    let script = support::tests_dir().join("python/zenoh_inject.py");
    let c = |f: &str| certs.dir.join(f).display().to_string();
    let rc = |f: &str| certs.rogue.join(f).display().to_string();
    let rogue = h
        .cmd(1, Path::new("python3"))
        .arg(&script)
        .args([&format!("tls/{a}:7447"), &r.run, "8", &rc("ca.pem"), &rc("rogue.pem"), &rc("rogue.key")])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let stranger = h
        .cmd(1, Path::new("python3"))
        .arg(&script)
        .args([&format!("tls/{a}:7447"), &r.run, "8", &c("ca.pem"), &c("stranger.pem"), &c("stranger.key")])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let plain = h
        .cmd(1, Path::new("python3"))
        .arg(&script)
        .args([&format!("tcp/{a}:7447"), &r.run, "8"])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(1));
    r.flock_host(
        &["--episodes", "40"],
        &[strings(&["--connect", &format!("tls/{a}:7447"), "--allow", "learner-host"]), certs.flags("flock-host")]
            .concat(),
    );
    r.flock_agents();
    let Reports { learner, ga, gb, .. } = r.finish();
    eprintln!("over TLS: {gb}\n{ga}");
    let rogue: serde_json::Value = serde_json::from_slice(&rogue.wait_with_output().unwrap().stdout).unwrap();
    let plain: serde_json::Value = serde_json::from_slice(&plain.wait_with_output().unwrap().stdout).unwrap();
    let stranger: serde_json::Value = serde_json::from_slice(&stranger.wait_with_output().unwrap().stdout).unwrap();
    // The intruders did try (their puts went nowhere) ...
    for i in [&rogue, &plain, &stranger] {
        assert!(i["puts"].as_u64().unwrap() > 100, "{rogue} {plain} {stranger}");
    }
    // ... and the learner got the flock's transitions, every one (what a TLS link lost on
    // the way was sent again), and nothing else: an injected one (follower 1, the last step
    // of episode 1000) would push follower 1 past its 40 x 30 and count a follower-episode
    // the run never flew.
    assert_eq!(learner["per_follower"], serde_json::json!([0, 1200, 1200]), "{learner}\n{ga}\n{gb}");
    assert_eq!(ga["received"]["learner/transition"], gb["sent"]["learner/transition"], "{ga}");
    assert!(gb["sent"]["learner/transition"].as_u64().unwrap() >= 2400, "{gb}");
    assert_eq!(gb["transitions_acked"], gb["sent"]["learner/transition"], "{gb}");
    assert_eq!(ga["refused"], 0);
    assert_eq!(ga["transitions_unnumbered_refused"], 0, "{ga}");
    assert_eq!(learner["rejected_follower"], 0);
    assert!(learner["episodes"].as_u64().unwrap() <= 80, "{learner}");
}

#[test]
fn cutting_the_link_for_10_s_loses_no_transition_and_training_goes_on() {
    let _serial = one_at_a_time();
    let Some(h) = hosts("c") else { return };
    let a = &h.addr[0];
    let mut r = TwoHostRun::new(&h, "cut");
    r.learner_host(&strings(&["--listen", &format!("tcp/{a}:7447"), "--insecure"]));
    // 8 episodes of 31 ticks at 10 ticks a second: about 25 s of flight.
    r.flock_host(
        &["--episodes", "8", "--realtime", "10"],
        &strings(&["--connect", &format!("tcp/{a}:7447"), "--insecure"]),
    );
    r.flock_agents();
    std::thread::sleep(Duration::from_secs(5));
    let link = &h.veth[0];
    assert!(ip(&["-n", &h.ns[0], "link", "set", link, "down"]), "cut {link}");
    std::thread::sleep(Duration::from_secs(10));
    assert!(ip(&["-n", &h.ns[0], "link", "set", link, "up"]), "restore {link}");
    let Reports { sim, f1, f2, learner, ga, gb } = r.finish();
    let n = |v: &serde_json::Value| v.as_u64().unwrap();
    // The followers flew the whole run on the weights they had, and never had to drop a
    // transition (their gateway takes them whatever the link does).
    assert_eq!(sim["steps"], 240);
    assert_eq!(n(&f1["transitions_sent"]) + n(&f2["transitions_sent"]), 480, "{f1} {f2}");
    assert_eq!(n(&f1["transitions_dropped"]) + n(&f2["transitions_dropped"]), 0, "{f1} {f2}");
    // Nothing was lost: the gateway held what the cut link could not carry and sent again
    // what it had put into the dead link; the learner took every transition once.
    assert_eq!(learner["transitions"], 480, "{learner}\n{gb}\n{ga}");
    // (While the link was down the followers heard nothing from the learner and sent what it
    // had not taken again, 1, 2, 4 and 8 s into the silence: the learner ignored those.)
    let put = n(&gb["sent"]["learner/transition"]);
    assert!(put >= 480, "{gb}");
    // Every put was acknowledged as taken by the learner: the learner host's gateway
    // acknowledges only what its learner took (a transition that found the learner's buffer
    // full under load is rewound and put again, never processed untaken, which is how 664
    // of 931 were once seen).
    assert_eq!(n(&gb["transitions_acked"]), put, "{gb}\n{ga}");
    assert_eq!((n(&gb["transitions_lost_in_transit"]), n(&gb["transitions_dropped_outbox_full"])), (0, 0), "{gb}");
    assert_eq!(n(&ga["received"]["learner/transition"]), put, "{ga}");
    assert_eq!(n(&learner["duplicates"]) + n(&learner["out_of_order"]), put - 480, "{learner}");
    eprintln!(
        "after the cut: {} transitions resent, {} duplicates ignored",
        gb["transitions_resent"], ga["transitions_duplicate"]
    );
    // The link came back by itself and training went on: the last episode's transitions
    // reached the learner.
    assert_eq!(learner["world_episodes"], 8, "{learner}");
}

/// The end-to-end scheme across hosts: the learner, killed with SIGKILL and started again
/// from its checkpoint, gets from the followers on the other host everything it had not
/// written into a checkpoint (through both gateways), and takes each transition once.
#[test]
fn a_learner_killed_across_hosts_loses_no_transition() {
    let _serial = one_at_a_time();
    let Some(h) = hosts("k") else { return };
    let a = &h.addr[0];
    let mut r = TwoHostRun::new(&h, "killed");
    let run = r.run.clone();
    let checkpoint = r.dir.join("checkpoint.safetensors");
    let policy = r.dir.join("policy.safetensors");
    let learner = |resume: bool| {
        let mut c = h.cmd(0, &support::flock());
        c.arg("learner").args(["--run-id", &run, "--followers", "2", "--timeout-ms", "60000", "--policy-out"]);
        c.arg(&policy).arg("--checkpoint").arg(&checkpoint);
        c.args(["--checkpoint-every", "4"]);
        if resume {
            c.arg("--resume");
        }
        c
    };
    r.p.start(
        "gateway A",
        h.cmd(0, &support::flock()).arg("gateway").args([
            "--run-id",
            &run,
            "--side",
            "learner",
            "--followers",
            "2",
            "--listen",
            &format!("tcp/{a}:7447"),
            "--insecure",
        ]),
    );
    r.p.start("learner", &mut learner(false));
    // 20 episodes of 31 ticks at 40 ticks a second: about 16 s of flight.
    r.flock_host(
        &["--episodes", "20", "--realtime", "40"],
        &strings(&["--connect", &format!("tcp/{a}:7447"), "--insecure"]),
    );
    r.flock_agents();
    let start = Instant::now();
    while !checkpoint.exists() {
        assert!(start.elapsed() < Duration::from_secs(60), "no checkpoint");
        std::thread::sleep(Duration::from_millis(20));
    }
    // Past the checkpoint: what the learner takes now is not yet durable.
    std::thread::sleep(Duration::from_millis(1500));
    r.p.kill("learner");
    std::thread::sleep(Duration::from_millis(500));
    r.p.start("learner", &mut learner(true));
    let Reports { sim, f1, f2, learner, ga, gb } = r.finish();
    eprintln!("learner killed across hosts: {learner}\n{gb}\n{ga}\n{f1}\n{f2}");
    assert_eq!(sim["steps"], 20 * 30);
    assert!(learner["resumed_at_episodes"].as_u64().is_some(), "{learner}");
    // Every transition, once: the followers' outboxes held what the killed learner had
    // taken since its checkpoint, and what came while no learner ran.
    assert_eq!(learner["transitions"], 2 * 20 * 30, "{learner}");
    assert_eq!(learner["per_follower"], serde_json::json!([0, 600, 600]), "{learner}");
    assert_eq!(learner["world_episodes"], 20, "{learner}");
    for f in [&f1, &f2] {
        assert_eq!((f["transitions_sent"].as_u64(), f["transitions_untaken"].as_u64()), (Some(600), Some(0)), "{f}");
        assert!(f["transitions_resent"].as_u64().unwrap() > 0, "{f}");
    }
}

/// SPEC-FLOCK.md's flock in one plane with followers on both hosts: the simulator, the
/// leader and followers 1-2 on one, followers 3-4 on the other (a `followers` side gateway
/// carries every UAV's state and the broadcast to them, their commands back). Each follower
/// builds its neighbour slots from the states it gets; the flight is the in-process one, to
/// the bit.
#[test]
fn a_one_plane_flock_flies_with_followers_on_both_hosts() {
    let _serial = one_at_a_time();
    let Some(h) = hosts("p") else { return };
    let (a, b) = (&h.addr[0], &h.addr[1]);
    let r = TwoHostRun::new(&h, "plane");
    let plane = r.dir.join("plane.toml");
    std::fs::write(&plane, "[flock]\nsame_altitude = true\n").unwrap();
    let out = Command::new(support::flock())
        .args(["train", "--in-process", "--method", "ddpg", "--episodes", "4", "--out"])
        .arg(r.dir.join("run"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let policy = format!("blind+rule:{}", r.dir.join("run/policy.safetensors").display());
    let (plane_s, run) = (plane.to_str().unwrap().to_string(), r.run.clone());
    let common = ["--run-id", &run, "--config", &plane_s];
    let mut p = Procs(Vec::new());
    // Host 0: the followers' gateway (it creates the run's services there), followers 3-4.
    p.start(
        "gateway A",
        h.cmd(0, &support::flock())
            .arg("gateway")
            .args(["--run-id", &run, "--side", "followers", "--followers", "4"])
            .args(["--listen", &format!("tcp/{a}:7447"), "--insecure"]),
    );
    // Host 1: the simulator first, its gateway, the leader, followers 1-2.
    p.start(
        "simulator",
        h.cmd(1, &support::flock())
            .arg("simulator")
            .args(common)
            .args(["--followers", "4", "--episodes", "2", "--family", "test", "--start", "random"])
            .args(["--start-timeout-ms", "60000"]),
    );
    p.start(
        "gateway B",
        h.cmd(1, &support::flock())
            .arg("gateway")
            .args(["--run-id", &run, "--side", "flock", "--connect", &format!("tcp/{a}:7447")])
            .args(["--listen", &format!("tcp/{b}:7448"), "--insecure"]),
    );
    p.start("leader", h.cmd(1, &support::flock()).arg("leader").args(common));
    for k in 1..=4 {
        let host = if k <= 2 { 1 } else { 0 };
        p.start(
            &format!("follower {k}"),
            h.cmd(host, &support::flock()).arg("follower").args(common).args([
                "--id",
                &k.to_string(),
                "--policy",
                &policy,
            ]),
        );
    }
    let long = Duration::from_secs(120);
    let sim = json(&p.finish("simulator", long));
    for k in 1..=4 {
        p.finish(&format!("follower {k}"), long);
    }
    p.finish("leader", long);
    let _ = p.finish("gateway B", long);
    let _ = p.finish("gateway A", long);

    let mut cfg = simulator::SimConfig::default();
    cfg.flock.same_altitude = true;
    let kind = follower::PolicyKind::parse_or_load(&policy, &cfg).unwrap();
    let inproc = learner::eval::evaluate_flock(&cfg, 2, 0, 4, &kind);
    assert_eq!(sim["missed"], serde_json::json!([0, 0, 0, 0, 0]), "{sim}");
    let o = &sim["one_plane"];
    assert_eq!(o["collisions"].as_u64().unwrap(), inproc.collisions, "{o}");
    assert_eq!(o["los"].as_f64().unwrap(), inproc.los, "{o}");
    assert_eq!(o["in_band"].as_f64().unwrap(), inproc.in_band, "{o}");
    let mins: Vec<f64> = o["episode_min_separation"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    assert_eq!(mins, inproc.episode_min_separation, "{o}");
}

/// A free TCP port on loopback (the tests below run beside others on this machine).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// A learner-side gateway started by hand on this host (no namespaces): `args` after the run's.
fn learner_gateway_by_hand(run: &str, args: &[String]) -> Child {
    let child = support::process("gateway")
        .args(["--run-id", run, "--side", "learner", "--followers", "1"])
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Up once it has created the run's services (its Zenoh session is open by then).
    messages::bus::Bus::new(run).unwrap().wait_for_services(Duration::from_secs(20)).expect("the gateway came up");
    child
}

/// Sends `signal` (TERM, INT) to a process and waits for it (20 s at most): its exit code,
/// report and standard error.
fn stop_with(signal: &str, mut child: Child) -> (Option<i32>, serde_json::Value, String) {
    assert!(Command::new("kill").args([&format!("-{signal}"), &child.id().to_string()]).status().unwrap().success());
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > Duration::from_secs(20) {
            let _ = child.kill();
            panic!("the gateway still runs 20 s after SIG{signal}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(!out.stdout.is_empty(), "no report after SIG{signal} ({}): {err}", out.status);
    (out.status.code(), json(&out), err)
}

/// A gateway started by hand (as systemd or a container stops one: SIGTERM; Ctrl-C:
/// SIGINT) prints what went through it, marked interrupted, and exits as a shell reports a
/// process ended by that signal (143, 130), with no error line.
#[test]
fn a_gateway_stopped_by_sigterm_or_sigint_prints_its_report_and_exits_143_or_130() {
    for (signal, code) in [("TERM", 143), ("INT", 130)] {
        let run = format!("gwsig{signal}{}", std::process::id());
        let g = learner_gateway_by_hand(&run, &strings(&["--listen", &format!("tcp/127.0.0.1:{}", free_port())]));
        let (status, report, err) = stop_with(signal, g);
        assert_eq!(status, Some(code), "SIG{signal}: {err}");
        assert_eq!(report["interrupted"], true, "{report}");
        assert_eq!(report["transitions_unnumbered_refused"], 0, "{report}");
        assert!(!err.to_lowercase().contains("error"), "SIG{signal}: {err}");
    }
}

/// Plain TCP off loopback (or multicast scouting) without TLS is refused before anything
/// starts, exit 2, with one line that says why and how to set up TLS; `--insecure` opts in.
#[test]
fn a_plain_tcp_gateway_off_loopback_exits_2_unless_insecure() {
    let run = format!("gwexp{}", std::process::id());
    let port = free_port();
    let refused: [&[&str]; 4] = [
        &["--side", "learner", "--followers", "1", "--listen", &format!("tcp/0.0.0.0:{port}")],
        &["--side", "learner", "--followers", "1", "--listen", &format!("tcp/[::]:{port}")],
        &["--side", "flock", "--connect", "tcp/192.0.2.1:7447"],
        &["--side", "flock", "--multicast"],
    ];
    for args in refused {
        let start = Instant::now();
        let o = support::process("gateway").args(["--run-id", &run]).args(args).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(start.elapsed() < Duration::from_secs(5), "refused at once");
        assert_eq!(err.trim().lines().count(), 1, "one line: {err}");
        for word in ["without TLS", "feed the learner", "flock gateway certs", "--tls-ca", "--tls-cert", "--insecure"] {
            assert!(err.contains(word), "{word}: {err}");
        }
        assert!(o.stdout.is_empty(), "nothing started");
    }
    // Opted into: it runs (and stops on SIGTERM as any gateway does).
    let g = learner_gateway_by_hand(&run, &strings(&["--listen", &format!("tcp/0.0.0.0:{port}"), "--insecure"]));
    let (status, report, err) = stop_with("TERM", g);
    assert_eq!((status, &report["interrupted"]), (Some(143), &true.into()), "{err}");
    // --accept-unnumbered is the learner host's: anywhere else, a usage error too.
    let o = support::process("gateway")
        .args(["--run-id", &run, "--side", "flock", "--accept-unnumbered"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", String::from_utf8_lossy(&o.stderr));
}

/// `flock gateway certs` makes what the gateways' TLS takes, over loopback on one host:
/// the learner host's gateway (TLS, `--allow` of two names) takes a host's puts signed by the
/// run's authority, also for a host added later (the authority already in the folder signed
/// it), and nothing from a rogue authority's (a second folder). What gets through but comes
/// without a flock gateway's number (a third party's transitions) is refused and counted,
/// unless that gateway was given `--accept-unnumbered`. Keys are private, and never
/// overwritten without `--force`.
#[test]
fn gateway_certs_are_taken_by_tls_a_rogue_ca_is_not_and_unnumbered_transitions_need_accept_unnumbered() {
    let _serial = one_at_a_time();
    assert!(python_zenoh(), "python3 with eclipse-zenoh==1.10.2 is needed (pip install eclipse-zenoh==1.10.2)");
    let dir = std::env::temp_dir().join(format!("flock-gwcerts-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (certs, rogue) = (dir.join("certs"), dir.join("rogue"));
    let ok = |d: &Path, names: &[&str]| {
        let o = gateway_certs(d, names, &[]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stdout).to_string()
    };
    assert!(ok(&certs, &["learner-host", "flock-host"]).contains("a new test CA"));
    let ca = std::fs::read(certs.join("ca.pem")).unwrap();
    assert!(ok(&certs, &["late-host"]).contains("the CA already there signed"));
    assert_eq!(std::fs::read(certs.join("ca.pem")).unwrap(), ca, "the authority was kept");
    ok(&rogue, &["rogue"]);
    {
        use std::os::unix::fs::PermissionsExt;
        for k in ["ca.key", "learner-host.key", "flock-host.key", "late-host.key"] {
            let mode = std::fs::metadata(certs.join(k)).unwrap().permissions().mode() & 0o777;
            assert_eq!(mode, 0o600, "{k}");
        }
    }
    let key = std::fs::read(certs.join("flock-host.key")).unwrap();
    let again = gateway_certs(&certs, &["flock-host"], &[]);
    assert_eq!(again.status.code(), Some(2), "{}", String::from_utf8_lossy(&again.stderr));
    assert!(String::from_utf8_lossy(&again.stderr).contains("--force"));
    assert_eq!(std::fs::read(certs.join("flock-host.key")).unwrap(), key, "not overwritten");
    assert!(gateway_certs(&certs, &["flock-host"], &["--force"]).status.success());
    assert_ne!(std::fs::read(certs.join("flock-host.key")).unwrap(), key, "replaced with --force");

    let p = |d: &Path, f: &str| d.join(f).display().to_string();
    let script = support::tests_dir().join("python/zenoh_inject.py");
    // One learner-host gateway per case, a host's injector putting for 3 s once it is up.
    let case = |tag: &str, flags: &[&str], from: (&Path, &str)| -> serde_json::Value {
        let run = format!("gwc{tag}{}", std::process::id());
        let at = format!("tls/127.0.0.1:{}", free_port());
        let mut args = strings(&["--listen", &at, "--allow", "flock-host", "--allow", "late-host"]);
        args.extend(strings(&["--tls-ca", &p(&certs, "ca.pem"), "--tls-cert", &p(&certs, "learner-host.pem")]));
        args.extend(strings(&["--tls-key", &p(&certs, "learner-host.key")]));
        args.extend(strings(flags));
        let g = learner_gateway_by_hand(&run, &args);
        let (d, name) = from;
        let inject = Command::new("python3")
            .arg(&script)
            .args([&at, &run, "3", &p(d, "ca.pem"), &p(d, &format!("{name}.pem")), &p(d, &format!("{name}.key"))])
            .output()
            .unwrap();
        let puts: serde_json::Value = serde_json::from_slice(&inject.stdout).unwrap();
        assert!(puts["puts"].as_u64().unwrap() > 100, "{tag}: {puts}");
        let (status, report, err) = stop_with("TERM", g);
        assert_eq!(status, Some(143), "{tag}: {err}");
        assert_eq!(report["interrupted"], true, "{tag}: {report}");
        eprintln!("{tag}: {puts} -> {report}");
        report
    };
    let taken = |r: &serde_json::Value| r["received"]["learner/transition"].as_u64().unwrap_or(0);
    let refused = |r: &serde_json::Value| r["transitions_unnumbered_refused"].as_u64().unwrap();
    // A rogue authority's certificate: no TLS link, nothing arrives (even with the flag).
    let r = case("rogue", &["--accept-unnumbered"], (&rogue, "rogue"));
    assert_eq!((taken(&r), refused(&r)), (0, 0), "{r}");
    // The run's authority (a host added later): through TLS and access control, but its
    // transitions carry no number: refused and counted.
    let r = case("late", &[], (&certs, "late-host"));
    assert_eq!(taken(&r), 0, "{r}");
    assert!(refused(&r) > 0, "{r}");
    // The learner host opted in: taken (and, no learner running here, counted as dropped).
    let r = case("accept", &["--accept-unnumbered"], (&certs, "flock-host"));
    assert_eq!(refused(&r), 0, "{r}");
    assert!(taken(&r) > 0, "{r}");
    assert_eq!(r["transitions_dropped_no_learner"].as_u64().unwrap(), taken(&r), "{r}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The hostile peer of tests/python/zenoh_hostile.py, started in host `k`'s namespace
/// against `endpoints` once its session is open (and, where it is let in, both gateways'
/// subscribers showed); stopped by its PID.
struct Hostile(Option<Child>);

impl Hostile {
    fn start(h: &Hosts, k: usize, endpoints: &[String], run: &str, flags: &[String]) -> Hostile {
        let script = support::tests_dir().join("python/zenoh_hostile.py");
        let mut child = h
            .cmd(k, Path::new("python3"))
            .arg(&script)
            .args([&endpoints.join(","), run, "0"])
            .args(flags)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut err = BufReader::new(child.stderr.take().unwrap());
        let mut line = String::new();
        err.read_line(&mut line).unwrap();
        // What it says later (Zenoh's warnings) must not fill the pipe and stop it.
        std::thread::spawn(move || std::io::copy(&mut err, &mut std::io::sink()));
        assert_eq!(line.trim(), "ready", "the hostile peer: {line}");
        Hostile(Some(child))
    }

    /// SIGTERM to it (by its PID): what it put, per key and per kind.
    fn stop(mut self) -> serde_json::Value {
        let child = self.0.take().unwrap();
        assert!(Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap().success());
        let out = child.wait_with_output().unwrap();
        assert!(out.status.success(), "the hostile peer: {}", out.status);
        json(&out)
    }
}

impl Drop for Hostile {
    fn drop(&mut self) {
        if let Some(c) = &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The hostile-peer test's two hosts, or None (skipped outside CI, failed under CI=true)
/// where namespaces cannot be made or Python has no `eclipse-zenoh`.
fn hostile_hosts(tag: &str) -> Option<Hosts> {
    if !python_zenoh() {
        support::skip_or_fail_in_ci("python3 with eclipse-zenoh==1.10.2 (pip install eclipse-zenoh==1.10.2)");
        return None;
    }
    match Hosts::create(tag) {
        Ok(h) => Some(h),
        Err(NetnsError::Unavailable) => {
            support::skip_or_fail_in_ci("network namespaces (root and iproute2: `ip netns add`)");
            None
        }
        Err(e) => panic!("{e}"),
    }
}

/// The deterministic run of the hostile-peer tests: DDPG, seed 3, 2 followers, 20 world
/// episodes (40 follower-episodes of 30 steps).
const HOSTILE_METHOD: &str = "ddpg";
const HOSTILE_SEED: u64 = 3;
const HOSTILE_WORLD_EPISODES: u64 = 20;

/// The policy of the same training in one process (`flock train --in-process`), which the
/// deterministic processes reproduce bit for bit: what the runs beside a hostile peer must
/// still train.
fn in_process_policy(dir: &Path) -> Vec<u8> {
    let out = Command::new(support::flock())
        .args(["train", "--in-process", "--method", HOSTILE_METHOD, "--followers", "2"])
        .args(["--episodes", &(2 * HOSTILE_WORLD_EPISODES).to_string(), "--seed", &HOSTILE_SEED.to_string()])
        .arg("--out")
        .arg(dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "flock train --in-process: {}", String::from_utf8_lossy(&out.stderr));
    std::fs::read(dir.join("policy.safetensors")).unwrap()
}

/// A deterministic run across the hosts with a hostile peer putting on every key of the run
/// for all of it (it starts once both gateways are up, before the leader and followers, and
/// stops after the last process exited). `learner_gw`, `flock_gw`: the gateways' flags;
/// `hostile`: the peer's endpoints and flags.
fn deterministic_run_beside_a_hostile_peer(
    r: &mut TwoHostRun,
    learner_gw: &[String],
    flock_gw: &[String],
    hostile: (&[String], &[String]),
) -> (Reports, serde_json::Value) {
    let episodes = HOSTILE_WORLD_EPISODES.to_string();
    let seed = HOSTILE_SEED.to_string();
    r.learner_host(learner_gw);
    r.flock_host(&["--episodes", &episodes, "--seed", &seed, "--command-timeout-ms", "30000"], flock_gw);
    let peer = Hostile::start(r.h, 1, hostile.0, &r.run, hostile.1);
    r.flock_agents();
    let reports = r.finish();
    (reports, peer.stop())
}

fn n(v: &serde_json::Value) -> u64 {
    v.as_u64().unwrap_or_else(|| panic!("not a count: {v}"))
}

/// The transitions a learner refused, every reason.
fn learner_rejected(learner: &serde_json::Value) -> u64 {
    ["protocol", "values", "follower", "family", "implausible"]
        .iter()
        .map(|w| n(&learner[format!("rejected_{w}")]))
        .sum()
}

/// Issue 27, item 3 (a): over mutual TLS with access control (`--allow`), a hostile peer
/// with a certificate of the run's own authority but a name nobody allowed puts garbage,
/// other protocols, huge numbers, absurd values and well-formed impersonations (a final
/// state, plausible transitions, weights, commands for the run's steps) on every key,
/// thousands of times a second, for the whole deterministic run: the run trains the policy
/// of the same run without it, bit for bit.
#[test]
fn a_hostile_peer_changes_no_bit_of_a_deterministic_run_over_mutual_tls_with_access_control() {
    let _serial = one_at_a_time();
    let Some(h) = hostile_hosts("h") else { return };
    let started = Instant::now();
    let (a, b) = (&h.addr[0], &h.addr[1]);
    let mut r = TwoHostRun::new(&h, "hostiletls").deterministic(HOSTILE_METHOD, HOSTILE_SEED);
    let expected = in_process_policy(&r.dir.join("in-process"));
    let certs = Certs::make(&r.dir.join("certs"));
    let (at_a, at_b) = (format!("tls/{a}:7447"), format!("tls/{b}:7448"));
    let learner_gw = [strings(&["--listen", &at_a, "--allow", "flock-host"]), certs.flags("learner-host")].concat();
    let flock_gw =
        [strings(&["--connect", &at_a, "--listen", &at_b, "--allow", "learner-host"]), certs.flags("flock-host")]
            .concat();
    let c = |f: &str| certs.dir.join(f).display().to_string();
    let peer = strings(&[
        "--tls",
        &c("ca.pem"),
        &c("stranger.pem"),
        &c("stranger.key"),
        "--impersonate",
        "--read",
        "--wait-matching",
        "3",
    ]);
    let (reports, put) =
        deterministic_run_beside_a_hostile_peer(&mut r, &learner_gw, &flock_gw, (&[at_a, at_b], &peer));
    let Reports { sim, f1, f2, learner, ga, gb } = reports;
    eprintln!("hostile peer over TLS ({:?}): {put}\n{ga}\n{gb}\n{learner}", started.elapsed());
    // It did put, for the whole run (access control hid the gateways' subscribers from it,
    // and the run's data) ...
    assert!(n(&put["puts"]) > 10_000 && n(&put["errors"]) == 0, "{put}");
    assert!(put["per_key"].as_object().unwrap().len() == 8, "every key: {put}");
    assert_eq!(put["matched"], serde_json::json!({"learner/transition": false, "learner/weights": false}), "{put}");
    assert_eq!(put["heard"], serde_json::json!({}), "it read nothing of the run: {put}");
    // ... and the run went as without it: every step flown, every transition once, the
    // in-process policy to the bit.
    assert_eq!(sim["steps"], HOSTILE_WORLD_EPISODES * 30, "{sim}");
    assert_eq!(n(&sim["rejected_protocol"]), 0, "{sim}");
    let sent = n(&f1["transitions_sent"]) + n(&f2["transitions_sent"]);
    assert_eq!(sent, 2 * HOSTILE_WORLD_EPISODES * 30, "{f1} {f2}");
    assert_eq!(learner["transitions"], sent, "{learner}");
    assert_eq!(learner["world_episodes"], HOSTILE_WORLD_EPISODES, "{learner}");
    assert_eq!(learner_rejected(&learner), 0, "{learner}");
    assert_eq!((n(&ga["refused"]), n(&ga["transitions_unnumbered_refused"])), (0, 0), "{ga}");
    assert_eq!(n(&gb["refused"]), 0, "{gb}");
    assert!(r.policy() == expected, "the policy differs from the in-process one: something hostile got in");
}

/// Issue 27, item 3 (b): plain TCP between the hosts (`--insecure`), the learner host without
/// `--accept-unnumbered`, the same hostile peer on both gateways with everything of its that
/// a reader must refuse (garbage, other protocols, huge numbers, absurd values, the flood; not
/// the well-formed impersonations, which only TLS keeps out): the run completes, every process
/// exits 0, the reports count what was refused where it was refused, and the learner took
/// exactly the followers' transitions. It even trains the in-process policy to the bit:
/// nothing hostile was trained on, and nothing hostile was flown.
#[test]
fn a_hostile_peer_on_plain_tcp_stops_nothing_and_trains_nothing_and_what_it_put_is_counted_as_refused() {
    let _serial = one_at_a_time();
    let Some(h) = hostile_hosts("i") else { return };
    let started = Instant::now();
    let (a, b) = (&h.addr[0], &h.addr[1]);
    let mut r = TwoHostRun::new(&h, "hostiletcp").deterministic(HOSTILE_METHOD, HOSTILE_SEED);
    let expected = in_process_policy(&r.dir.join("in-process"));
    let (at_a, at_b) = (format!("tcp/{a}:7447"), format!("tcp/{b}:7448"));
    let learner_gw = strings(&["--listen", &at_a, "--insecure"]);
    let flock_gw = strings(&["--connect", &at_a, "--listen", &at_b, "--insecure"]);
    // A slow reader of everything too (`--read`: the gateways must drop for it, never wait),
    // forging acknowledgements for the sender numbers it hears.
    let peer = strings(&["--read"]);
    let (reports, put) =
        deterministic_run_beside_a_hostile_peer(&mut r, &learner_gw, &flock_gw, (&[at_a, at_b], &peer));
    let Reports { sim, f1, f2, learner, ga, gb } = reports;
    eprintln!(
        "hostile peer on plain TCP ({:?}): {put}\nsimulator {sim}\nfollowers {f1} {f2}\nlearner {learner}\ngateway A {ga}\ngateway B {gb}",
        started.elapsed()
    );
    // It was let in by both gateways, read the run and put on every key for the whole run.
    assert!(n(&put["puts"]) > 10_000 && n(&put["errors"]) == 0, "{put}");
    assert!(n(&put["heard"]["learner/transition"]) > 0 && n(&put["per_kind"]["forged"]) > 0, "{put}");
    assert!(put["per_key"].as_object().unwrap().len() == 8, "every key: {put}");
    assert_eq!(put["matched"], serde_json::json!({"learner/transition": true, "learner/weights": true}), "{put}");
    // The run completed (every process exited 0: `finish` demands it), every command in
    // time, every step's weights flown (one version per step).
    assert_eq!(sim["steps"], HOSTILE_WORLD_EPISODES * 30, "{sim}");
    assert_eq!(sim["missed"], serde_json::json!([0, 0, 0]), "{sim}");
    assert_eq!(learner["world_episodes"], HOSTILE_WORLD_EPISODES, "{learner}");
    assert_eq!(learner["weights_version"], HOSTILE_WORLD_EPISODES * 30, "{learner}");
    for f in [&f1, &f2] {
        assert_eq!(f["weights_version"], HOSTILE_WORLD_EPISODES * 30 - 1, "{f}");
    }
    // Nothing hostile was trained on: the learner took exactly the followers' transitions.
    let (s1, s2) = (n(&f1["transitions_sent"]), n(&f2["transitions_sent"]));
    assert_eq!((s1, s2), (HOSTILE_WORLD_EPISODES * 30, HOSTILE_WORLD_EPISODES * 30), "{f1} {f2}");
    assert_eq!(learner["transitions"], s1 + s2, "{learner}");
    assert_eq!(learner["per_follower"], serde_json::json!([0, s1, s2]), "{learner}");
    for f in [&f1, &f2] {
        assert_eq!(n(&f["transitions_untaken"]), 0, "the learner's acknowledgements reached it: {f}");
    }
    // What was refused, where: the learner host's gateway (garbage, other protocols, bad
    // attachments, huge numbers, states of more UAVs than the run's or of no seed family,
    // transitions no follower makes: NaN, infinite, an action out of range, no follower of
    // the run; transitions without a number; resends of numbers taken or after a gap) ...
    assert!(n(&ga["refused"]) > 0, "{ga}");
    assert!(n(&ga["transitions_unnumbered_refused"]) > 0, "{ga}");
    assert!(n(&ga["transitions_out_of_order"]) > 0 && n(&ga["transitions_duplicate"]) > 0, "{ga}");
    // ... the learner (what only it can judge: another observation width than its own, a
    // test episode's, finite values beyond the world's reach) ...
    for w in ["values", "family", "implausible"] {
        assert!(n(&learner[format!("rejected_{w}")]) > 0, "rejected_{w}: {learner}");
    }
    // ... and the flock host's gateway (garbage, other protocols, weights that are no whole
    // actor of finite parameters, acknowledgements that are none). What reaches the
    // simulator, the leader and the followers from the network is then what a run sends
    // (their own rejected_* counts stay 0).
    assert!(n(&gb["refused"]) > 0, "{gb}");
    // Acknowledgements forged for the numbers it heard, claiming what no sender numbered:
    // refused by the flock host's gateway (its own outbox's, and the followers' records).
    assert!(n(&gb["acks_refused"]) > 0, "{gb}");
    for f in [&f1, &f2] {
        assert_eq!(n(&f["acks_refused"]), 0, "no forged record reached a follower: {f}");
    }
    for p in [&sim, &f1, &f2] {
        assert_eq!(n(&p["rejected_protocol"]), 0, "{p}");
    }
    assert_eq!((n(&f1["rejected_malformed"]), n(&f2["rejected_malformed"])), (0, 0), "{f1} {f2}");
    assert!(r.policy() == expected, "the policy differs from the in-process one: something hostile got in");
    // Both hosts' shared-memory domains go with them.
    let domains = h.ns.clone();
    drop(r);
    for d in &domains {
        assert_eq!(messages::bus::Bus::domain_files(d).unwrap(), Vec::<PathBuf>::new(), "domain {d} left behind");
    }
}
