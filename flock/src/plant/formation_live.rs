//! `flock plant formation --live`: the formation watched as it flies, on the host that
//! writes its recording (the followers'; the only one when both fly on one host).
//!
//! The recording itself is made after the flight from the followers' flight logs (what each
//! decided on, in step order). The live view cannot wait for those, so it watches the way a
//! ground station does, without taking part: the leader's broadcast on this host's bus (the
//! leader as the followers hear it, as the recording has it) and each follower's own plant
//! over MAVLink (one more client the plant streams its telemetry to, as to MAVSDK in the
//! plant tests). Every broadcast is one frame on the recording's channels, each follower's
//! station keeping (z, rho, g) computed from the two as the follower computes it, and the
//! phase on `/flight/phase`. It never sends a plant a setpoint, and nothing waits on it.

use anyhow::{Context, Result};
use messages::bus::{Bus, Topic, wait};
use messages::{check_protocol, flags};
use recording::{Frame, LiveOptions, LiveSummary, Recorder, Station, UavFrame};
use simulator::phases::Phase;
use simulator::{SimConfig, UavState, mdp};
use simulator_process::PhaseFlags;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;
use vehicle::{LinkConfig, VehicleLink};

/// A follower's plant on this host: its UAV id, where it listens, its MAVLink system id.
#[derive(Debug, Clone, Copy)]
pub struct PlantLink {
    /// The follower's UAV id (1..=N).
    pub id: u32,
    /// Where the plant listens for MAVLink (UDP).
    pub addr: SocketAddr,
    /// The plant's MAVLink system id.
    pub sysid: u8,
}

/// The live view, bound (before any plant starts), not yet watching.
pub struct Bound {
    recorder: Recorder,
    addr: SocketAddr,
}

/// Binds the live view: an address that is taken is an error here, before anything starts.
pub fn bind(cfg: &SimConfig, addr: SocketAddr) -> Result<Bound> {
    let mut recorder = Recorder::live_only(simulator_process::record::record_config(cfg));
    let addr = recorder.serve(&LiveOptions { addr, backlog: recording::live::DEFAULT_BACKLOG })?;
    eprintln!("live view on ws://{addr} (Foxglove: Open connection, Foxglove WebSocket)");
    Ok(Bound { recorder, addr })
}

/// The live view watching the flight from a thread of its own (which ends when this is
/// dropped, e.g. on an error).
pub struct Watch {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<Result<LiveSummary>>>,
}

impl Bound {
    /// The address served (its port, when port 0 was asked for).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Watches the run `run_id`: `uavs` UAVs (leader included), the followers' plants here.
    /// Called once the plants run and before the processes start: the plants hear from the
    /// view before the first step (in lockstep a whole flight may take a second).
    pub fn watch(mut self, cfg: &SimConfig, run_id: &str, uavs: u32, plants: &[PlantLink]) -> Result<Watch> {
        let links = plants
            .iter()
            .map(|p| {
                let local: SocketAddr =
                    if p.addr.is_ipv4() { "127.0.0.1:0" } else { "[::1]:0" }.parse().expect("an address");
                let link = LinkConfig { target_sysid: p.sysid, ..LinkConfig::new(local, p.addr) };
                VehicleLink::connect(link)
                    .map(|l| (p.id, l))
                    .with_context(|| format!("the live view's link to plant {}", p.id))
            })
            .collect::<Result<Vec<_>>>()?;
        self.recorder.declare(uavs, &["/flight/phase"]);
        let stop = Arc::new(AtomicBool::new(false));
        let (cfg, run_id, s) = (cfg.clone(), run_id.to_string(), stop.clone());
        let thread = std::thread::Builder::new()
            .name("formation-live".into())
            .spawn(move || {
                let r = follow(&cfg, &run_id, &links, &mut self.recorder, &s);
                let summary = self.recorder.finish()?.live.context("the live view has its summary")?;
                r.map(|_| summary)
            })
            .context("cannot start the live view's thread")?;
        Ok(Watch { stop, thread: Some(thread) })
    }
}

impl Watch {
    /// Ends the watch (the flight is over) and returns what the live view saw.
    pub fn finish(mut self) -> Result<LiveSummary> {
        self.stop.store(true, Ordering::SeqCst);
        let thread = self.thread.take().expect("a watch is finished once");
        thread.join().map_err(|_| anyhow::anyhow!("the live view's thread panicked"))?
    }
}

impl Drop for Watch {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
    }
}

/// One frame per broadcast until the leader's shutdown or the stop.
fn follow(
    cfg: &SimConfig,
    run_id: &str,
    links: &[(u32, VehicleLink)],
    rec: &mut Recorder,
    stop: &AtomicBool,
) -> Result<()> {
    let stopped = || stop.load(Ordering::SeqCst);
    let bus = Bus::new(run_id)?;
    // The leader (or, on the followers' host, the gateway) creates the run's services.
    if !bus.wait_for_services_unless(Duration::from_secs(240), stopped)? {
        return Ok(());
    }
    let broadcasts = bus.broadcast_subscriber()?;
    let event = bus.listener(Topic::Broadcast)?;
    let reward = cfg.mdp.reward_params();
    let mut last_step = None;
    while !stopped() {
        wait(&event, Duration::from_millis(100))?;
        // In real time only the newest broadcast counts, as for the followers.
        let mut newest = None;
        while let Some(sample) = broadcasts.receive().map_err(|e| anyhow::anyhow!("receive broadcasts: {e}"))? {
            let b = *sample.payload();
            if check_protocol(&b.tick).is_ok() {
                newest = Some(b);
            }
        }
        let Some(b) = newest else { continue };
        if b.tick.flags & flags::SHUTDOWN != 0 {
            break;
        }
        if last_step.is_some_and(|s| s >= b.tick.step) {
            continue;
        }
        last_step = Some(b.tick.step);
        let leader = simulator_process::leader_kinematic(&b);
        let mut uavs = vec![UavFrame {
            id: 0,
            x_m: b.x,
            y_m: b.y,
            psi_rad: b.psi,
            phi_rad: b.phi,
            setpoint_rad: b.setpoint,
            airspeed_m_s: f64::NAN,
            station: None,
        }];
        for (id, link) in links {
            let state = link.state();
            // A plant not heard from yet is left out of this frame.
            let Some(p) = state.planar(None) else { continue };
            let me = UavState::from(p);
            let z = mdp::observe(&leader, b.setpoint, &me);
            uavs.push(UavFrame {
                id: *id,
                x_m: me.x,
                y_m: me.y,
                psi_rad: me.psi,
                phi_rad: me.phi,
                // What the follower commanded goes to its plant, not past this view.
                setpoint_rad: f64::NAN,
                airspeed_m_s: state.ground_speed().unwrap_or(f64::NAN),
                station: Some(Station { z, rho_m: mdp::distance(&z), g: mdp::reward(&z, &reward), nearest_m: None }),
            });
        }
        let ns = rec.now_ns();
        rec.frame(&Frame { episode: 0, step: b.tick.step, uavs, separation: None })?;
        rec.metrics("/flight/phase", ns, &[("phase", Phase::of_flags(b.tick.flags) as u8 as f64)])?;
    }
    Ok(())
}
