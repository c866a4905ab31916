//! The JSBSim plant over MAVLink (issues 7 and 16): `flock plant measure` flies it in lockstep
//! and fits the kinematic model to it; a link to the plant in real time takes it into OFFBOARD
//! the PX4 way, notices a lost link within 2 s, commands wings level, and resumes when the link
//! returns; MAVSDK (a real MAVLink SDK, as PX4 users script with) finds a healthy PX4 in it,
//! starts, flies and stops offboard, and watches one aircraft of a formation flock flies. Needs
//! python3 with jsbsim and pymavlink, and mavsdk for the MAVSDK tests (the tests try to
//! pip-install them; where that is impossible they say so and pass, except under CI=true,
//! where they fail).

mod support;

use plant::{PlantOptions, PlantProcess};
use std::process::Command;
use std::time::{Duration, Instant};
use vehicle::{Handshake, LinkConfig, Pilot};

fn python_plant() -> bool {
    if plant::launch::check_python("python3").is_ok() {
        return true;
    }
    let _ = Command::new("python3").args(["-m", "pip", "install", "--quiet", "jsbsim", "pymavlink"]).status();
    match plant::launch::check_python("python3") {
        Ok(()) => true,
        Err(e) => {
            support::skip_or_fail_in_ci(&format!("python3 with jsbsim and pymavlink: {e}"));
            false
        }
    }
}

fn temp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("flock-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn the_plant_follows_roll_steps_and_the_fit_describes_it() {
    if !python_plant() {
        return;
    }
    let out = temp_dir("plant-measure");
    let run = Command::new(support::flock()).args(["plant", "measure", "--out"]).arg(&out).output().unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let p: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
    let f = |k: &str| p[k].as_f64().unwrap();
    // Straight flight holds the speed it was started at (fixed trimmed throttle).
    assert!((f("airspeed_mps") - 40.0).abs() < 3.0, "{p}");
    // A roll loop of an aircraft, and a model that follows it to within a few degrees.
    assert!((1.0..12.0).contains(&f("omega_n")) && (0.3..1.5).contains(&f("zeta")), "{p}");
    assert!(f("roll_rms_deg") < 3.0, "{p}");
    // The plant reached every setpoint: +-15 and +-30 deg, within a degree.
    let csv = std::fs::read_to_string(out.join("roll-steps.csv")).unwrap();
    let rows: Vec<Vec<f64>> = csv.lines().skip(1).map(|l| l.split(',').map(|v| v.parse().unwrap()).collect()).collect();
    assert!(rows.len() > 3000, "{} rows", rows.len());
    for target in [15.0, -15.0, 30.0, -30.0] {
        let held: Vec<&Vec<f64>> = rows.iter().filter(|r| r[1] == target).collect();
        let settled = held[held.len() - 1][2];
        assert!((settled - target).abs() < 1.0, "roll {settled} for setpoint {target}");
    }
    assert!(std::fs::read_to_string(out.join("plant-profile.toml")).unwrap().contains("omega_n"));
    let _ = std::fs::remove_dir_all(&out);
}

/// Real time: the PX4 handshake takes the plant into OFFBOARD (setpoints first, then the mode
/// command, confirmed from HEARTBEAT); a lost link (the plant frozen with SIGSTOP) is noticed
/// within 2 s and the commander falls back to wings level; when the plant runs again the
/// pilot has it in OFFBOARD again (taken back if its failsafe had left it) and the aircraft
/// rolls to the policy's roll.
#[test]
fn a_lost_link_is_noticed_within_2_s_and_flight_resumes_when_it_returns() {
    if !python_plant() {
        return;
    }
    let dir = temp_dir("plant-link");
    let o = PlantOptions::local(&dir).unwrap();
    let mut pilot = Pilot::connect(LinkConfig::new(o.peer, o.bind), None, vehicle::STREAM_INTERVAL).unwrap();
    let mut plant = PlantProcess::start(&o).unwrap();
    let policy = 20f64.to_radians();
    let start = Instant::now();
    while pilot.planar().is_none() {
        plant.check_alive().unwrap();
        assert!(start.elapsed() < Duration::from_secs(60), "the plant never spoke");
        std::thread::sleep(Duration::from_millis(50));
    }
    // Before the handshake the plant is in ALTCTL: setpoints alone are not flown.
    let altctl = pilot.link().state().heartbeat.unwrap().value;
    assert_eq!(altctl.px4_main_mode(), Some(vehicle::PX4_MAIN_MODE_ALTCTL));
    let e = pilot.engage_offboard(Handshake::default(), false).unwrap();
    eprintln!("OFFBOARD engaged: {e:?}");
    assert!(pilot.in_offboard() && pilot.link().state().heartbeat.unwrap().value.is_offboard());
    // A second of the plant's clock (its time stamps), which ours may see as a little less
    // (991 ms once): the first stamp it counts from was sent before we started timing.
    assert!(e.took >= Duration::from_millis(900), "the stream ran a second first: {e:?}");
    assert!(e.confirmed_after < Duration::from_millis(500), "{e:?}");
    // Fly the policy's roll until the aircraft holds it.
    let fly = |pilot: &mut Pilot, secs: f64| -> Vec<(f64, f64)> {
        let start = Instant::now();
        let mut seen = Vec::new();
        while start.elapsed().as_secs_f64() < secs {
            let r = pilot.command(policy).unwrap();
            seen.push((r, pilot.link().state().attitude.map_or(f64::NAN, |a| a.value.roll)));
            std::thread::sleep(Duration::from_millis(100));
        }
        seen
    };
    let before = fly(&mut pilot, 5.0);
    let roll = before.last().unwrap().1;
    assert!((roll - policy).abs() < 2f64.to_radians(), "roll {} deg", roll.to_degrees());
    // The link goes (the plant freezes): within 2 s (+ one control period) wings level.
    let pid = plant.pid().to_string();
    assert!(Command::new("kill").args(["-STOP", &pid]).status().unwrap().success());
    let lost = Instant::now();
    while pilot.command(policy).unwrap() != 0.0 {
        assert!(lost.elapsed() < Duration::from_millis(2300), "the lost link went unnoticed");
        std::thread::sleep(Duration::from_millis(50));
    }
    let noticed = lost.elapsed();
    assert!(noticed >= Duration::from_millis(1500), "noticed after {noticed:?}: too soon for a 2 s timeout");
    assert!(pilot.failsafe_active() && !pilot.in_offboard());
    std::thread::sleep(Duration::from_secs(1));
    assert!(Command::new("kill").args(["-CONT", &pid]).status().unwrap().success());
    // The link returns by itself; the policy flies again, in OFFBOARD.
    let after = fly(&mut pilot, 6.0);
    assert!(!pilot.failsafe_active() && pilot.link_losses() == 1);
    assert!(pilot.in_offboard(), "not back in OFFBOARD (retakes {})", pilot.offboard_retakes());
    assert_eq!(pilot.offboard_yielded(), 0);
    assert_eq!(after.last().unwrap().0, policy);
    let roll = after.last().unwrap().1;
    assert!((roll - policy).abs() < 2f64.to_radians(), "roll {} deg after the link returned", roll.to_degrees());
    drop(plant);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The plant script's own end-to-end tests (Python, over UDP with pymavlink), so that one
/// `cargo test` runs them too.
#[test]
fn the_plant_scripts_own_tests_pass() {
    if !python_plant() {
        return;
    }
    let script = support::workspace_dir().join("plant/tests/test_plant.py");
    let out = Command::new("python3").arg(&script).output().unwrap();
    assert!(out.status.success(), "{}\n{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
}

/// The transfer, end to end: measure the plant, train on the kinematic model matched to it,
/// fly the trained policy on the plant without any tuning. The follower starts 1.5 outer
/// band radii behind the leader and closes in (everything here is deterministic: a seeded
/// in-process training, the plant in lockstep).
#[test]
fn a_follower_flying_a_policy_trained_on_the_matched_profile_closes_in_on_the_plant() {
    if !python_plant() {
        return;
    }
    let dir = temp_dir("plant-transfer");
    let flock = support::flock();
    let ok = |c: &mut Command| {
        let o = c.output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        o
    };
    // Matched from the 1 deg/s reading of the heading disturbance: under SPEC.md's 0.1 rad/s
    // a 40 m/s follower, whose turns are 16 times wider for a 4 times wider band, learns
    // nothing in 2000 episodes (measured: 4 % in band, README).
    let reading = support::tests_dir().parent().unwrap().join("configs/readings/eta-psi-1-deg-s.toml");
    ok(Command::new(&flock).args(["plant", "measure", "--config"]).arg(&reading).arg("--out").arg(dir.join("measure")));
    let profile = dir.join("measure/kinematic-profile.toml");
    ok(Command::new(&flock)
        .args(["train", "--in-process", "--episodes", "2000", "--config"])
        .arg(&profile)
        .arg("--out")
        .arg(dir.join("train")));
    let fly = ok(Command::new(&flock)
        .args(["plant", "fly", "--steps", "120", "--policy"])
        .arg(dir.join("train/policy.safetensors"))
        .arg("--config")
        .arg(&profile)
        .arg("--out")
        .arg(dir.join("fly")));
    let s: serde_json::Value = serde_json::from_slice(&fly.stdout).unwrap();
    let band = s["band_m"].as_array().unwrap();
    let (d1, d2) = (band[0].as_f64().unwrap(), band[1].as_f64().unwrap());
    assert!((d1 / 40.0 - d2 / 65.0).abs() < 1e-9 && d1 > 120.0, "the band scales with the speed: {s}");
    let final_rho = s["final_rho_m"][0].as_f64().unwrap();
    assert!(final_rho < 1.5 * d2 * 0.75, "the follower did not close in: {s}");
    assert!(s["in_band_fraction"].as_f64().unwrap() > 0.1, "{s}");
    for f in ["flight.csv", "recording.mcap", "figure6-station-keeping.png", "summary.json"] {
        assert!(dir.join("fly").join(f).exists(), "{f}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The paper's Section 4.3 experiment, as `flock plant formation` flies it: the real leader
/// and follower binaries, one plant each, MISSION -> OFFBOARD -> RETURN at 5x real time, the
/// leader on another host (a network namespace; where none can be made, both on this host)
/// sending its broadcast over Zenoh. The follower flies imitation (r_f = z6, the leader's
/// setpoint), so every OFFBOARD roll it flew must be one the leader broadcast for that step.
/// Then the same in lockstep (the leader waits for the follower's command, which comes back
/// over Zenoh): every step of every phase is flown.
#[test]
fn the_formation_flies_mission_offboard_return_with_the_leader_on_another_host() {
    if !python_plant() {
        return;
    }
    let flock = support::flock();
    let dir = temp_dir("formation");
    std::fs::create_dir_all(&dir).unwrap();
    // The kinematic profile of a 40 m/s plant: the band is 160-260 m.
    let m = Command::new(&flock).args(["plant", "measure", "--out"]).arg(dir.join("measure")).output().unwrap();
    assert!(m.status.success(), "{}", String::from_utf8_lossy(&m.stderr));
    let profile = dir.join("measure/kinematic-profile.toml");
    let hosts = flock::netns::Hosts::create("fm");
    fly_formation(&flock, &profile, &dir.join("real-time"), &hosts, &["--speedup", "5"]);
    fly_formation(&flock, &profile, &dir.join("lockstep"), &hosts, &["--lockstep"]);
    drop(hosts);
    let _ = std::fs::remove_dir_all(&dir);
}

fn fly_formation(
    flock: &std::path::Path,
    profile: &std::path::Path,
    dir: &std::path::Path,
    hosts: &Result<flock::netns::Hosts, flock::netns::NetnsError>,
    mode: &[&str],
) {
    let lockstep = mode.contains(&"--lockstep");
    let mut phases = vec!["--mission-s", "5", "--offboard-s", "40", "--return-s", "8"];
    phases.extend(mode);
    let run_id = format!("formation-test-{}-{}", std::process::id(), lockstep as u8);
    let out = dir.join("followers");
    let formation = |c: &mut Command, role: &str, out: &std::path::Path| {
        c.args(["plant", "formation", "--role", role, "--run-id", &run_id, "--policy", "imitation"]);
        c.arg("--config").arg(profile).args(&phases).arg("--out").arg(out);
    };
    let (followers, leader) = match hosts {
        Ok(h) => {
            let endpoint = format!("tcp/{}:7447", h.addr[0]);
            let mut f = h.cmd(1, flock);
            formation(&mut f, "followers", &out);
            // Plain TCP between the test's namespaces: opted into.
            f.args(["--connect", &endpoint, "--gateway-arg=--insecure"]);
            let mut l = h.cmd(0, flock);
            formation(&mut l, "leader", &dir.join("leader"));
            l.args(["--listen", &endpoint, "--gateway-arg=--insecure"]);
            (f.spawn().unwrap(), Some(l.spawn().unwrap()))
        }
        Err(e) => {
            eprintln!("no second host ({e}): the formation flies on this host");
            let mut c = Command::new(flock);
            c.args(["plant", "formation", "--policy", "imitation", "--config"]).arg(profile);
            c.args(&phases).arg("--out").arg(&out);
            (c.spawn().unwrap(), None)
        }
    };
    let wait = |mut c: std::process::Child, what: &str| {
        let since = Instant::now();
        loop {
            if let Some(s) = c.try_wait().unwrap() {
                assert!(s.success(), "the {what} failed ({s})");
                return;
            }
            if since.elapsed() > Duration::from_secs(240) {
                let _ = c.kill();
                panic!("the {what} did not finish in 240 s");
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    };
    wait(followers, "followers' host");
    if let Some(l) = leader {
        wait(l, "leader's host");
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let logged = &summary["steps_logged"];
    // In lockstep every single step reaches the follower. In real time nearly every one
    // (a follower held up past a period skips to the newest broadcast: a loaded CI machine
    // may cost one or two), and MISSION but for the start-up.
    let n = |p: &str| logged[p].as_u64().unwrap();
    if lockstep {
        assert_eq!((n("MISSION"), n("OFFBOARD"), n("RETURN")), (5, 40, 8), "{summary}");
    } else {
        assert!(n("MISSION") >= 2 && n("OFFBOARD") >= 36 && n("RETURN") >= 6, "{summary}");
    }
    let log = std::fs::read_to_string(out.join("follower-1.csv")).unwrap();
    let header: Vec<&str> = log.lines().next().unwrap().split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    let rows: Vec<Vec<&str>> = log.lines().skip(1).map(|l| l.split(',').collect()).collect();
    let num = |r: &Vec<&str>, n: &str| r[col(n)].parse::<f64>().unwrap();
    let mut steps = Vec::new();
    for r in &rows {
        steps.push(num(r, "step") as u32);
        assert_eq!(r[col("link_alive")], "1", "the plant's link never dropped: {r:?}");
        assert_eq!(r[col("failsafe")], "0");
        if r[col("phase")] == "OFFBOARD" {
            assert_eq!(num(r, "roll_setpoint_deg"), num(r, "leader_setpoint_deg"), "imitation flies z6: {r:?}");
        }
    }
    assert!(steps.windows(2).all(|w| w[0] < w[1]), "one decision per broadcast, in order: {steps:?}");
    // The leader's random commands (U(-15, 15) deg, a new one each 10 s) did reach it...
    let offboard: Vec<&Vec<&str>> = rows.iter().filter(|r| r[col("phase")] == "OFFBOARD").collect();
    assert!(offboard.iter().any(|r| num(r, "leader_setpoint_deg").abs() > 1.0), "no leader command came through");
    // ... and the plants flew: the leader went east at about 40 m/s in MISSION.
    let mission: Vec<&Vec<&str>> = rows.iter().filter(|r| r[col("phase")] == "MISSION").collect();
    let (a, b) = (mission[0], mission[mission.len() - 1]);
    let speed = (num(b, "leader_x_m") - num(a, "leader_x_m")) / (num(b, "step") - num(a, "step"));
    assert!((30.0..50.0).contains(&speed), "leader flew {speed} m/s east");
    // MISSION holds the start heading, RETURN flies home (where the follower first was):
    // each scripted roll is the heading hold's for the state logged beside it.
    let at = |r: &Vec<&str>| simulator::UavState {
        x: num(r, "x_m"),
        y: num(r, "y_m"),
        psi: num(r, "psi_deg").to_radians(),
        phi: 0.0,
        phi_dot: 0.0,
    };
    let (home, bound) = (at(&rows[0]), 30f64.to_radians());
    for r in rows.iter().filter(|r| r[col("phase")] != "OFFBOARD") {
        let want = simulator::phases::scripted_roll(
            if r[col("phase")] == "MISSION" {
                simulator::phases::Phase::Mission
            } else {
                simulator::phases::Phase::Return
            },
            &at(r),
            &home,
            bound,
        )
        .unwrap();
        assert!((num(r, "roll_setpoint_deg") - want.to_degrees()).abs() < 0.01, "{r:?}: want {}", want.to_degrees());
    }
    for f in ["recording.mcap", "flight.csv", "figure5-trajectories.svg", "figure6-station-keeping.svg"] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    assert!(summary["kinematic_model_same_start"]["in_band_fraction"].is_number(), "{summary}");
}

/// The same loss of the MAVLink link, seen by the real `follower` binary flying a plant: the
/// test plays the leader (it creates the run's services and broadcasts 10 times a second,
/// OFFBOARD) and reads the roll the follower flew at each step from its commands. Policy
/// hold:10 asks 10 deg throughout; the plant frozen for 4 s must give 0 deg (wings level)
/// within 2 s, and 10 deg again once it runs.
#[test]
fn the_follower_binary_flies_wings_level_while_its_vehicle_link_is_lost_and_resumes() {
    if !python_plant() {
        return;
    }
    use messages::bus::{Bus, Topic, send};
    let dir = temp_dir("follower-link");
    std::fs::create_dir_all(&dir).unwrap();
    let run = format!("link-loss-{}", std::process::id());
    let bus = Bus::new(&run).unwrap();
    let ports = bus.create_services(2).unwrap();
    let broadcast = bus.broadcast_publisher().unwrap();
    let broadcast_ev = bus.notifier(Topic::Broadcast).unwrap();
    let o = PlantOptions::local(&dir).unwrap();
    let mut plant = PlantProcess::start(&o).unwrap();
    let mut follower = support::process("follower")
        .args(["--run-id", &run, "--id", "1", "--policy", "hold:10", "--speedup", "10"])
        .args(["--vehicle", &format!("udp:{}", o.bind), "--vehicle-bind", &format!("udp:{}", o.peer)])
        .spawn()
        .unwrap();
    let tick = |step: u32, flags: u32| messages::Tick {
        protocol: messages::PROTOCOL_VERSION,
        family: messages::FAMILY_TEST,
        seed: 0,
        episode: 0,
        step,
        flags,
    };
    let start = Instant::now();
    let mut flown: Vec<(Duration, f64)> = Vec::new();
    let (mut step, pid) = (0u32, plant.pid().to_string());
    let (mut stopped_at, mut resumed_at) = (None, None);
    loop {
        let t = start.elapsed();
        // Fly until the follower answers, then: 3 s, freeze 4 s, 4 s more.
        let answering = flown.first().map(|f| f.0);
        if let Some(a) = answering {
            if stopped_at.is_none() && t > a + Duration::from_secs(3) {
                assert!(Command::new("kill").args(["-STOP", &pid]).status().unwrap().success());
                stopped_at = Some(t);
            }
            if let Some(s) = stopped_at
                && resumed_at.is_none()
                && t > s + Duration::from_secs(4)
            {
                assert!(Command::new("kill").args(["-CONT", &pid]).status().unwrap().success());
                resumed_at = Some(t);
            }
            if resumed_at.is_some_and(|r| t > r + Duration::from_secs(4)) {
                break;
            }
        }
        assert!(t < Duration::from_secs(90), "the follower never answered");
        if let Some(s) = follower.try_wait().unwrap() {
            panic!("the follower exited ({s}) before the flight ended");
        }
        plant.check_alive().unwrap();
        let b = messages::LeaderBroadcast { tick: tick(step, 0), x: 0.0, y: 0.0, psi: 0.0, phi: 0.0, setpoint: 0.0 };
        send(&broadcast, &broadcast_ev, b).unwrap();
        step += 1;
        std::thread::sleep(Duration::from_millis(100));
        while let Some(c) = ports.commands.receive().unwrap() {
            flown.push((start.elapsed(), c.payload().setpoint.to_degrees()));
        }
    }
    send(
        &broadcast,
        &broadcast_ev,
        messages::LeaderBroadcast { tick: tick(step, messages::flags::SHUTDOWN), ..Default::default() },
    )
    .unwrap();
    let since = Instant::now();
    while follower.try_wait().unwrap().is_none() {
        assert!(since.elapsed() < Duration::from_secs(10), "the follower did not stop");
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(follower.wait().unwrap().success());
    let (stop, resume) = (stopped_at.unwrap(), resumed_at.unwrap());
    // Before the loss: the policy's 10 deg (once the link was up).
    let before: Vec<f64> =
        flown.iter().filter(|f| f.0 > stop - Duration::from_secs(2) && f.0 < stop).map(|f| f.1).collect();
    assert!(!before.is_empty() && before.iter().all(|r| (r - 10.0).abs() < 1e-9), "{before:?}");
    // Lost: wings level within 2 s (+ one 100 ms decision), and held until the link returned.
    let level = flown.iter().find(|f| f.0 > stop && f.1 == 0.0).expect("never wings level");
    assert!(level.0 - stop <= Duration::from_millis(2300), "wings level after {:?}", level.0 - stop);
    assert!(level.0 - stop >= Duration::from_millis(1500), "wings level too soon for a 2 s timeout");
    assert!(flown.iter().filter(|f| f.0 > stop + Duration::from_millis(2300) && f.0 < resume).all(|f| f.1 == 0.0));
    // Back: 10 deg again within a second, to the end.
    let back = flown.iter().find(|f| f.0 > resume && f.1 != 0.0).expect("never resumed");
    assert!(back.0 - resume < Duration::from_secs(1) && back.1 == 10.0, "{back:?}");
    assert!(flown.iter().filter(|f| f.0 > resume + Duration::from_secs(1)).all(|f| f.1 == 10.0));
    drop(plant);
    let _ = std::fs::remove_dir_all(&dir);
}

/// MAVSDK's Python binding (PyPI `mavsdk` >= 4) importable, pip-installing it if needed.
fn python_mavsdk() -> bool {
    if !python_plant() {
        return false;
    }
    let ok = || Command::new("python3").args(["-c", "import mavsdk"]).output().is_ok_and(|o| o.status.success());
    if ok() {
        return true;
    }
    let _ = Command::new("python3").args(["-m", "pip", "install", "--quiet", "mavsdk"]).status();
    if ok() {
        return true;
    }
    support::skip_or_fail_in_ci("python3 with mavsdk (python3 -m pip install mavsdk)");
    false
}

/// Runs tests/python/mavsdk_plant.py with `args`; its JSON, or a panic with its words. Killed
/// (by its PID) if it has not finished within `limit`.
fn mavsdk_script(args: &[&str], limit: Duration) -> serde_json::Value {
    let script = support::tests_dir().join("python/mavsdk_plant.py");
    let mut child = Command::new("python3")
        .arg(&script)
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let since = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if since.elapsed() > limit {
            let _ = Command::new("kill").args(["-KILL", &child.id().to_string()]).status();
            let _ = child.wait();
            panic!("mavsdk_plant.py {args:?} did not finish within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let out = child.wait_with_output().unwrap();
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "mavsdk_plant.py {args:?} failed ({}):\n{stderr}", out.status);
    let json = stdout.lines().last().unwrap_or("");
    serde_json::from_str(json).unwrap_or_else(|e| panic!("not JSON ({e}): {stdout}\n{stderr}"))
}

/// MAVSDK as a ground station on the plant (real time): it finds a PX4 fixed wing, health all
/// ok, home and in air, a version, the parameters and an empty mission; offboard starts only
/// the PX4 way, the aircraft follows +20 and -20 deg of roll, offboard stops into Hold (a
/// circle), and Hold is accepted again.
#[test]
fn mavsdk_finds_a_healthy_px4_and_flies_offboard_start_attitude_stop_on_the_plant() {
    if !python_mavsdk() {
        return;
    }
    let dir = temp_dir("plant-mavsdk");
    let o = PlantOptions::local(&dir).unwrap();
    let mut plant = PlantProcess::start(&o).unwrap();
    let r = mavsdk_script(&["check", "--plant", &o.bind.to_string()], Duration::from_secs(150));
    plant.check_alive().unwrap();
    eprintln!("MAVSDK on the plant: {r}");
    let f = |k: &str| r[k].as_f64().unwrap_or_else(|| panic!("{k} missing: {r}"));
    // The plant loads in 1-2 s; MAVSDK waits for it.
    assert!(f("discovery_s") < 30.0 && f("health_all_ok_s") < 10.0, "{r}");
    assert!(r["health"].as_object().unwrap().values().all(|v| v == true), "{r}");
    assert_eq!(r["version"], "0.2.0");
    assert_eq!((r["mission_items"].as_u64(), r["mav_sys_id"].as_u64()), (Some(0), Some(1)), "{r}");
    assert_eq!(f("com_of_loss_t"), 1.0);
    assert_eq!(r["mode_before"], "ALTCTL");
    assert!(f("offboard_mode_s") < 2.0 && f("hold_mode_s") < 2.0, "{r}");
    // The roll loop: 0 -> 20 deg in about 0.7 s, 20 -> -20 in about 1.6 s; a loaded machine
    // may be slower, never by seconds.
    assert!(f("roll_plus20_within_2deg_s") < 2.5 && f("roll_minus20_within_2deg_s") < 3.5, "{r}");
    assert!(f("roll_plus20_error_deg") < 1.0 && f("roll_minus20_error_deg") < 1.0, "{r}");
    assert!(f("hold_turned_deg_in_6s") > 20.0 && f("hold_mean_roll_deg") > 10.0, "{r}");
    for w in r["sdk_warnings"].as_array().unwrap() {
        let w = w.as_str().unwrap().to_lowercase();
        assert!(!w.contains("unsupported") && !w.contains("not supported"), "MAVSDK: {w}");
    }
    drop(plant);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Both clients on one plant at once: `flock plant formation` (the real leader and follower
/// processes, 5x real time) flies while MAVSDK, as a ground station, watches the follower's
/// aircraft: it sees a healthy PX4 in OFFBOARD, flying, and the formation is not disturbed.
#[test]
fn mavsdk_watches_a_follower_while_flock_flies_the_formation() {
    if !python_mavsdk() {
        return;
    }
    let flock = support::flock();
    let dir = temp_dir("formation-mavsdk");
    std::fs::create_dir_all(&dir).unwrap();
    let m = Command::new(&flock).args(["plant", "measure", "--out"]).arg(dir.join("measure")).output().unwrap();
    assert!(m.status.success(), "{}", String::from_utf8_lossy(&m.stderr));
    let out = dir.join("run");
    let mut formation = Command::new(&flock)
        .args(["plant", "formation", "--policy", "imitation", "--speedup", "5", "--config"])
        .arg(dir.join("measure/kinematic-profile.toml"))
        .args(["--mission-s", "5", "--offboard-s", "40", "--return-s", "5", "--out"])
        .arg(&out)
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let _stop = support::InterruptOnPanic(formation.id());
    let since = Instant::now();
    while !out.join("plants.json").exists() {
        assert!(formation.try_wait().unwrap().is_none(), "the formation ended before its plants started");
        assert!(since.elapsed() < Duration::from_secs(60), "no plants.json");
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(100)); // written in one go; let it land
    let plants: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("plants.json")).unwrap()).unwrap();
    let follower = plants.as_array().unwrap().iter().find(|p| p["uav"] == 1).expect("follower 1's plant");
    let (addr, sysid) = (follower["mavlink_udp"].as_str().unwrap(), follower["sysid"].to_string());
    let w = mavsdk_script(&["watch", "--plant", addr, "--sysid", &sysid, "--duration", "6"], Duration::from_secs(90));
    eprintln!("MAVSDK watching follower 1: {w}");
    let modes: Vec<&str> = w["modes"].as_array().unwrap().iter().map(|m| m.as_str().unwrap()).collect();
    assert!(modes.contains(&"OFFBOARD"), "MAVSDK never saw OFFBOARD: {w}");
    assert_eq!(w["health_all_ok"], true, "{w}");
    // 6 s at 5x is 30 s of flight at 40 m/s.
    assert!(w["moved_m"].as_f64().unwrap() > 300.0, "{w}");
    let since = Instant::now();
    let status = loop {
        if let Some(s) = formation.try_wait().unwrap() {
            break s;
        }
        assert!(since.elapsed() < Duration::from_secs(180), "the formation did not finish");
        std::thread::sleep(Duration::from_millis(100));
    };
    assert!(status.success(), "the formation failed ({status})");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert!(summary["steps_logged"]["OFFBOARD"].as_u64().unwrap() >= 36, "{summary}");
    let log = std::fs::read_to_string(out.join("follower-1.csv")).unwrap();
    let header: Vec<&str> = log.lines().next().unwrap().split(',').collect();
    let alive = header.iter().position(|h| *h == "link_alive").unwrap();
    assert!(log.lines().skip(1).all(|l| l.split(',').nth(alive) == Some("1")), "the follower lost its plant");
    let _ = std::fs::remove_dir_all(&dir);
}

/// SPEC-FLOCK.md's flock in one plane on the plants: three followers at the leader's
/// altitude, each sharing its plant's state with the others for its neighbour slots (the
/// separation rule reads them), in lockstep; the run's summary measures the separation
/// from the plants' own positions, and the recording marks each follower's nearest UAV.
#[test]
fn three_plants_fly_in_one_plane_and_the_run_measures_their_separation() {
    if !python_plant() {
        return;
    }
    let flock = support::flock();
    let dir = temp_dir("formation-plane");
    std::fs::create_dir_all(&dir).unwrap();
    let m = Command::new(&flock).args(["plant", "measure", "--out"]).arg(dir.join("measure")).output().unwrap();
    assert!(m.status.success(), "{}", String::from_utf8_lossy(&m.stderr));
    let profile = dir.join("measure/kinematic-profile.toml");
    let plane = dir.join("plane.toml");
    std::fs::write(
        &plane,
        format!("extends = {:?}\n[flock]\nsame_altitude = true\nr_sense_m = 2000.0\n", profile.display().to_string()),
    )
    .unwrap();
    // (A sensing range that holds the whole flock: every slot is filled from the peers.)
    // A policy of the plant's profile (SPEC.md's 6 inputs), flown blind + the rule.
    let t = Command::new(&flock)
        .args(["train", "--in-process", "--episodes", "4", "--config"])
        .arg(&profile)
        .arg("--out")
        .arg(dir.join("policy"))
        .output()
        .unwrap();
    assert!(t.status.success(), "{}", String::from_utf8_lossy(&t.stderr));
    let policy = format!("blind+rule:{}", dir.join("policy/policy.safetensors").display());
    let out = dir.join("flight");
    let f = Command::new(&flock)
        .args(["plant", "formation", "--followers", "3", "--lockstep", "--policy", &policy, "--config"])
        .arg(&plane)
        .args(["--mission-s", "3", "--offboard-s", "20", "--return-s", "3", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(f.status.success(), "{}", String::from_utf8_lossy(&f.stderr));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["steps_logged"]["OFFBOARD"], 20, "{summary}");
    let p = &summary["one_plane"];
    assert!(p["los_fraction_of_follower_steps"].is_number() && p["collisions_pair_steps"].is_u64(), "{summary}");
    // Started d1 apart at one altitude, 160 m for this profile: far beyond d_col.
    assert!(p["min_separation_m"].as_f64().unwrap() > 3.0, "{summary}");
    // Every follower's log holds the whole flight (none waited out its peers).
    for id in 1..=3 {
        let log = std::fs::read_to_string(out.join(format!("follower-{id}.csv"))).unwrap();
        assert_eq!(log.lines().count(), 1 + 26, "follower {id}");
    }
    // `flock plant fly` (one process, the plants in lockstep) in one plane too.
    let fly = dir.join("fly");
    let f = Command::new(&flock)
        .args(["plant", "fly", "--followers", "2", "--steps", "10", "--policy", &policy, "--config"])
        .arg(&plane)
        .arg("--out")
        .arg(&fly)
        .output()
        .unwrap();
    assert!(f.status.success(), "{}", String::from_utf8_lossy(&f.stderr));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fly.join("summary.json")).unwrap()).unwrap();
    assert!(summary["one_plane"]["min_separation_m"].as_f64().unwrap() > 3.0, "{summary}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// PIDs of the JSBSim plants whose command line names `dir` (their work directory).
fn plants_under(dir: &std::path::Path) -> Vec<u32> {
    let needle = dir.to_string_lossy().into_owned();
    let mut pids = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|n| n.parse::<u32>().ok()) else { continue };
        let cmd = std::fs::read(e.path().join("cmdline")).unwrap_or_default();
        let cmd = String::from_utf8_lossy(&cmd);
        if cmd.contains("jsbsim_plant.py") && cmd.contains(&needle) {
            pids.push(pid);
        }
    }
    pids
}

/// The plant launcher stopped by SIGTERM (as a service manager stops it) exits 143 with no
/// error line, and its JSBSim plant does not fly on without it.
#[test]
fn the_plant_launcher_stopped_by_sigterm_takes_its_plant_with_it() {
    if !python_plant() {
        return;
    }
    let dir = temp_dir("plant-sigterm");
    let mut launcher = Command::new(support::flock())
        .args(["plant", "measure", "--out"])
        .arg(&dir)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    while plants_under(&dir).is_empty() {
        assert!(Instant::now() < deadline, "no plant started");
        assert!(launcher.try_wait().unwrap().is_none(), "the launcher ended before its plant started");
        std::thread::sleep(Duration::from_millis(100));
    }
    std::thread::sleep(Duration::from_secs(1));
    assert!(Command::new("kill").args(["-TERM", &launcher.id().to_string()]).status().unwrap().success());
    let out = launcher.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(143), "{err}");
    assert!(!err.contains("error"), "{err}");
    let deadline = Instant::now() + Duration::from_secs(10);
    while !plants_under(&dir).is_empty() {
        assert!(Instant::now() < deadline, "the plant {:?} flies on after its launcher stopped", plants_under(&dir));
        std::thread::sleep(Duration::from_millis(100));
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// python3 with the packages of the live view's client (tests/python/live_client.py).
fn python_live_client() -> bool {
    let has = || {
        Command::new("python3")
            .args(["-c", "import websockets, mcap, mcap_protobuf"])
            .status()
            .is_ok_and(|s| s.success())
    };
    if !has() {
        let _ = Command::new("python3")
            .args(["-m", "pip", "install", "--quiet", "--user", "websockets", "mcap", "mcap-protobuf-support"])
            .status();
    }
    if has() {
        return true;
    }
    support::skip_or_fail_in_ci("python3 with websockets, mcap and mcap-protobuf-support");
    false
}

/// `flock plant formation --live`: a Foxglove WebSocket client (tests/python/live_client.py,
/// on the `websockets` package) watches the formation as it flies, the leader from its
/// broadcast and the follower from its plant, on every channel of the recording; and an
/// address that is taken is one clear error before any plant starts (no run folder).
#[test]
fn a_live_client_watches_the_formation_and_a_taken_address_fails_before_any_plant() {
    if !python_plant() || !python_live_client() {
        return;
    }
    let flock = support::flock();
    let dir = temp_dir("formation-live");
    std::fs::create_dir_all(&dir).unwrap();
    let m = Command::new(&flock).args(["plant", "measure", "--out"]).arg(dir.join("measure")).output().unwrap();
    assert!(m.status.success(), "{}", String::from_utf8_lossy(&m.stderr));
    let profile = dir.join("measure/kinematic-profile.toml");
    let formation = |addr: &str, out: &std::path::Path| {
        let mut c = Command::new(&flock);
        c.args(["plant", "formation", "--policy", "imitation", "--speedup", "5", "--config"]).arg(&profile);
        c.args(["--mission-s", "5", "--offboard-s", "20", "--return-s", "5", "--live", addr, "--out"]).arg(out);
        c
    };
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let started = Instant::now();
    let r = formation(&addr, &dir.join("taken")).output().unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success() && err.contains(&format!("--live {addr}")) && err.contains("in use"), "{err}");
    assert!(!dir.join("taken").exists(), "a run folder before the error");
    assert!(started.elapsed() < Duration::from_secs(5));
    drop(taken);

    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let addr = format!("127.0.0.1:{port}");
    let client = Command::new("python3")
        .arg(support::tests_dir().join("python/live_client.py"))
        .arg(format!("ws://{addr}"))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let out = dir.join("watched");
    let r = formation(&addr, &out).stdout(std::process::Stdio::null()).output().unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let seen = client.wait_with_output().unwrap();
    assert!(seen.status.success(), "client: {}", String::from_utf8_lossy(&seen.stderr));
    let c: serde_json::Value = serde_json::from_slice(&seen.stdout).unwrap();
    assert_eq!(c["bad"], serde_json::json!([]), "{c}");
    for (topic, encoding) in [
        ("/uav/0/state", "json"),
        ("/uav/1/state", "json"),
        ("/leader/broadcast", "json"),
        ("/follower/1/station", "json"),
        ("/flight/phase", "json"),
        ("/scene", "protobuf"),
        ("/tf", "protobuf"),
        ("/poses", "protobuf"),
    ] {
        assert_eq!(c["channels"][topic]["encoding"], encoding, "{topic}: {c}");
    }
    // 30 control steps in real time (5x): the leader's broadcasts as they came, in order,
    // the follower's plant from the moment it streamed to the view.
    let steps = |uav: &str| -> Vec<u64> {
        c["states"][uav].as_array().map_or(vec![], |s| s.iter().map(|p| p[1].as_u64().unwrap()).collect())
    };
    let (leader, follower) = (steps("0"), steps("1"));
    assert!(leader.len() >= 25 && leader.windows(2).all(|w| w[0] < w[1]), "{leader:?}");
    assert!(follower.len() >= 20, "{follower:?}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let live = &summary["live"];
    assert_eq!(live["connections"], 1, "{live}");
    let to_clients = live["messages_to_clients"].as_u64().unwrap();
    assert_eq!(live["sent"].as_u64().unwrap() + live["dropped"].as_u64().unwrap(), to_clients, "{live}");
    assert!(to_clients > 0 && out.join("recording.mcap").exists(), "{live}");
    let _ = std::fs::remove_dir_all(&dir);
}
