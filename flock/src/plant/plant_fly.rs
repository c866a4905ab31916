//! The formation on the JSBSim plant: a leader and N followers, each a 6-DoF c172x behind
//! its own MAVLink link, flown in lockstep (every plant advances one control period per
//! setpoint), with the same mission and follower policy code as the kinematic simulator.
//! Each control step becomes a `recording::Frame`, as in `flock rollout`, so the table, the
//! recording and the figures are the same.
//!
//! Each plant is taken into OFFBOARD first, the PX4 way (`vehicle::Pilot::engage_offboard`:
//! setpoints streaming step by step, then the mode command, confirmed from HEARTBEAT).
//!
//! Frames: the plants fly in one local NED frame (north, east, down) about a shared origin;
//! the kinematic model's x is east, y is north, psi is counter-clockwise from east
//! (psi = pi/2 - yaw) and a positive roll turns clockwise in both.

use anyhow::{Context, Result, ensure};
use follower::PolicyKind;
use leader::MissionKind;
use plant::{PlantOptions, PlantProcess};
use recording::{Frame, Station, UavFrame};
use simulator::{EpisodeId, SimConfig, UavState, mdp};
use std::path::Path;
use std::time::Duration;
use vehicle::{Handshake, LinkConfig, Pilot};

/// What to fly on the plant.
#[derive(Debug, Clone)]
pub struct PlantFlight {
    /// Followers, 1 to 8 (UAV ids 1..=N).
    pub followers: usize,
    /// Control steps.
    pub steps: u32,
    /// The followers' policy.
    pub policy: PolicyKind,
    /// The leader's mission.
    pub mission: MissionKind,
    /// Test seed of the flight: the leader's random roll commands, a random policy's draws.
    pub seed: u64,
    /// How far behind the leader each follower starts, in band outer radii (d2).
    pub start_behind_d2: f64,
}

/// Flies the formation once and hands every control step to `on_frame`; returns the
/// kinematic states the plants started from.
pub fn fly(
    cfg: &SimConfig,
    o: &PlantFlight,
    work: &Path,
    on_frame: &mut dyn FnMut(&Frame) -> Result<()>,
) -> Result<Vec<UavState>> {
    ensure!(o.followers >= 1 && o.followers <= 8, "the plant flies 1 to 8 followers ({} asked)", o.followers);
    let period_ms = (cfg.uav.control_period_s * 1000.0).round() as u32;
    ensure!(period_ms >= 10 && period_ms.is_multiple_of(10), "the plant steps in multiples of 10 ms");
    let mut plants = Plants::start(cfg, o, work, period_ms)?;
    plants.engage_offboard()?;
    let ep = EpisodeId::test(o.seed);
    let mut mission = o.mission.build(cfg, ep);
    let mut policies: Vec<_> = (1..=o.followers).map(|f| o.policy.build(cfg, ep, f as u32)).collect();
    let reward = cfg.mdp.reward_params();
    let plane = cfg.flock.same_altitude.then(|| simulator::flock::FlockParams::new(&cfg.flock));
    let mut uavs = plants.first_states()?;
    let start = uavs.clone();
    // As in the kinematic world: the random mission starts at r_l = 0, a scripted one with
    // its first setpoint.
    let mut r_l = match o.mission {
        MissionKind::Random => 0.0,
        _ => mission.setpoint(&uavs[0], 0),
    };
    for step in 0..o.steps {
        let zs: Vec<_> = uavs[1..].iter().map(|u| mdp::observe(&uavs[0], r_l, u)).collect();
        let setpoints = decide(r_l, &uavs, &zs, &mut policies, plane.as_ref());
        let mut frame = frame_before(step, &uavs, &zs, &setpoints);
        plants.fly_period(&setpoints, &mut uavs, step)?;
        r_l = mission.setpoint(&uavs[0], step + 1);
        // The step's reward (Eq. 5) from the state it reached; the airspeed it flew.
        for (id, u) in frame.uavs.iter_mut().enumerate() {
            u.airspeed_m_s = plants.pilots[id].ground_speed().unwrap_or(f64::NAN);
            if let Some(s) = &mut u.station {
                s.g = mdp::reward(&mdp::observe(&uavs[0], r_l, &uavs[id]), &reward);
            }
        }
        on_frame(&frame).with_context(|| format!("step {step}"))?;
    }
    Ok(start)
}

/// One JSBSim process and one MAVLink pilot per UAV of the flight (the leader first).
struct Plants {
    pilots: Vec<Pilot>,
    processes: Vec<PlantProcess>,
}

impl Plants {
    /// Starts the plants. Everyone heads east; followers start behind the leader, side by
    /// side, each 30 m higher than the one before (the station keeping is planar; separate
    /// altitudes keep the aircraft apart, as the paper's flights do).
    fn start(cfg: &SimConfig, o: &PlantFlight, work: &Path, period_ms: u32) -> Result<Plants> {
        let n = o.followers;
        let mut plants = Plants { pilots: Vec::new(), processes: Vec::new() };
        for id in 0..=n {
            let mut p = PlantOptions::local(work)?;
            p.sysid = id as u8 + 1;
            p.lockstep_ms = Some(period_ms);
            p.speed_mps = cfg.disturbance.airspeed_mean_m_s;
            p.heading_deg = 90.0;
            // Different heights as in the paper, or one plane (SPEC-FLOCK.md).
            p.alt_m = if cfg.flock.same_altitude { 100.0 } else { 100.0 + 30.0 * id as f64 };
            if id > 0 {
                p.east_m = -o.start_behind_d2 * cfg.mdp.d2_m;
                p.north_m = (id as f64 - (n as f64 + 1.0) / 2.0) * cfg.mdp.d1_m;
            }
            let mut lc = LinkConfig::new(p.peer, p.bind);
            lc.target_sysid = p.sysid;
            // Lockstep: one setpoint per step, never streamed between steps.
            plants.pilots.push(Pilot::connect(lc, None, Duration::MAX)?);
            plants.processes.push(PlantProcess::start(&p)?);
        }
        Ok(plants)
    }

    /// Each plant says its t = 0 state once it has loaded; then it goes into OFFBOARD (each
    /// flies the same warm-up steps, so they stay in step with one another).
    fn engage_offboard(&mut self) -> Result<()> {
        let since = std::time::Instant::now();
        for (i, (pilot, plant)) in self.pilots.iter_mut().zip(self.processes.iter_mut()).enumerate() {
            while pilot.planar().is_none() {
                plant.check_alive()?;
                ensure!(since.elapsed() < Duration::from_secs(90), "a plant did not come up within 90 s");
                std::thread::sleep(Duration::from_millis(50));
            }
            let engaged =
                pilot.engage_offboard(Handshake { patience: Duration::from_secs(10), ..Handshake::default() }, true);
            if let Err(e) = engaged {
                plant.check_alive()?;
                return Err(e).with_context(|| format!("plant {} would not go into OFFBOARD", i + 1));
            }
        }
        Ok(())
    }

    /// The state every plant reports first in OFFBOARD: the flight's start.
    fn first_states(&mut self) -> Result<Vec<UavState>> {
        let mut uavs = Vec::new();
        for p in self.pilots.iter_mut() {
            uavs.push(UavState::from(p.wait_next(Duration::from_secs(10))?));
        }
        Ok(uavs)
    }

    /// Every plant flies the period at once (one process each), then reports its state
    /// into `uavs`.
    fn fly_period(&mut self, setpoints: &[f64], uavs: &mut [UavState], step: u32) -> Result<()> {
        for (pilot, r) in self.pilots.iter_mut().zip(setpoints) {
            pilot.command(*r)?;
        }
        for (i, pilot) in self.pilots.iter_mut().enumerate() {
            uavs[i] = match pilot.wait_next(Duration::from_secs(10)) {
                Ok(p) => p.into(),
                Err(e) => {
                    self.processes[i].check_alive()?;
                    return Err(e).with_context(|| format!("plant {} gave no state for step {step}", i + 1));
                }
            };
        }
        Ok(())
    }
}

/// Every UAV's roll setpoint of one step: the leader's `r_l`, then each follower's policy
/// on its observation (in one plane with its neighbours too, from the plants' states).
fn decide(
    r_l: f64,
    uavs: &[UavState],
    zs: &[mdp::Observation],
    policies: &mut [Box<dyn follower::FollowerPolicy>],
    plane: Option<&simulator::flock::FlockParams>,
) -> Vec<f64> {
    let (x, y): (Vec<f64>, Vec<f64>) = uavs.iter().map(|u| (u.x, u.y)).unzip();
    let (psi, phi): (Vec<f64>, Vec<f64>) = uavs.iter().map(|u| (u.psi, u.phi)).unzip();
    let observation = |f: usize| -> Vec<f64> {
        let u = simulator::flock::Uavs { x: &x, y: &y, psi: &psi, phi: &phi };
        plane.map_or_else(|| zs[f].to_vec(), |p| simulator::flock::observation(&zs[f], u, f + 1, p))
    };
    let mut setpoints = vec![r_l];
    setpoints.extend(policies.iter_mut().enumerate().map(|(f, p)| p.command(&observation(f)).setpoint));
    setpoints
}

/// The step's frame as it starts: every UAV's state and setpoint, each follower's station
/// (its reward and every airspeed are filled in once the period is flown).
fn frame_before(step: u32, uavs: &[UavState], zs: &[mdp::Observation], setpoints: &[f64]) -> Frame {
    let mut frame = Frame { episode: 0, step, uavs: Vec::new(), separation: None };
    for (id, u) in uavs.iter().enumerate() {
        let station = (id > 0).then(|| Station {
            z: zs[id - 1],
            rho_m: mdp::distance(&zs[id - 1]),
            g: f64::NAN,
            nearest_m: None,
        });
        frame.uavs.push(UavFrame {
            id: id as u32,
            x_m: u.x,
            y_m: u.y,
            psi_rad: u.psi,
            phi_rad: u.phi,
            setpoint_rad: setpoints[id],
            airspeed_m_s: 0.0,
            station,
        });
    }
    frame
}

/// How a flight kept station: the share of follower decisions taken inside the band, the
/// mean cost per step (-g, Eq. 5) and each follower's last distance.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct StationScore {
    /// Share of follower decisions taken with d1 <= rho <= d2, in [0, 1].
    pub in_band_fraction: f64,
    /// Mean cost per follower step (-g of Eq. 5).
    pub mean_cost_per_step: f64,
    /// Each follower's distance rho to the leader at the last step (m), by id - 1.
    pub final_rho_m: Vec<f64>,
    #[serde(skip)]
    in_band: u64,
    #[serde(skip)]
    cost: f64,
    #[serde(skip)]
    samples: u64,
}

impl StationScore {
    /// Counts one control step's followers.
    pub fn add(&mut self, cfg: &SimConfig, f: &Frame) {
        for u in f.uavs.iter().filter(|u| u.id > 0) {
            if let Some(s) = &u.station {
                self.in_band += (cfg.mdp.d1_m..=cfg.mdp.d2_m).contains(&s.rho_m) as u64;
                self.cost += -s.g;
                self.samples += 1;
                let i = u.id as usize - 1;
                if self.final_rho_m.len() <= i {
                    self.final_rho_m.resize(i + 1, f64::NAN);
                }
                self.final_rho_m[i] = s.rho_m;
            }
        }
        self.in_band_fraction = self.in_band as f64 / self.samples.max(1) as f64;
        self.mean_cost_per_step = self.cost / self.samples.max(1) as f64;
    }
}

/// The same flight on the kinematic model (its profile `cfg`), from the plants' start: the
/// comparison of the transfer experiment. At most the model's test episode length.
pub fn kinematic_twin(cfg: &SimConfig, o: &PlantFlight, start: &[UavState]) -> StationScore {
    let mut world = simulator::World::new(cfg, o.followers, EpisodeId::test(o.seed), simulator::Start::Random);
    for (id, s) in start.iter().enumerate() {
        world.set_state(id, *s);
    }
    let mut score = StationScore::default();
    let flown = crate::rollout::fly_episode(cfg, &mut world, 0, o.mission, &o.policy, o.steps, &mut |f| {
        score.add(cfg, f);
        Ok(())
    });
    flown.expect("scoring a frame cannot fail");
    score
}

/// SPEC-FLOCK.md's measures of a flight in one plane on the plants, from their positions
/// at each decision (a plant gives no RK4 substeps: control-step resolution).
#[derive(Debug, Clone, Default)]
pub struct PlantSeparation {
    follower_steps: u64,
    los: u64,
    collisions: u64,
    steps_with_collision: u64,
    min_separation: Option<f64>,
}

impl PlantSeparation {
    /// Writes each follower's nearest other UAV into `frame`; counts the frame if `counted`.
    pub fn add(&mut self, cfg: &SimConfig, frame: &mut Frame, counted: bool) {
        let f = &cfg.flock;
        let at: Vec<(f64, f64)> = frame.uavs.iter().map(|u| (u.x_m, u.y_m)).collect();
        let d = |i: usize, j: usize| (at[i].0 - at[j].0).hypot(at[i].1 - at[j].1);
        let mut collided = false;
        for i in 0..at.len() {
            for j in i + 1..at.len() {
                let dij = d(i, j);
                if counted {
                    self.min_separation = Some(self.min_separation.map_or(dij, |m: f64| m.min(dij)));
                    if dij < f.d_col_m {
                        self.collisions += 1;
                        collided = true;
                    }
                }
            }
        }
        self.steps_with_collision += collided as u64;
        for i in 0..frame.uavs.len() {
            let nearest = (0..at.len()).filter(|&j| j != i).map(|j| d(i, j)).fold(f64::INFINITY, f64::min);
            if let Some(s) = &mut frame.uavs[i].station {
                s.nearest_m = Some(nearest);
                if counted {
                    self.follower_steps += 1;
                    self.los += (nearest < f.d_safe_m) as u64;
                }
            }
        }
    }

    /// The measures as the run's summary holds them.
    pub fn to_json(&self, cfg: &SimConfig) -> serde_json::Value {
        serde_json::json!({
            "resolution": "control steps (the plants' positions at each decision)",
            "d_col_m": cfg.flock.d_col_m, "d_safe_m": cfg.flock.d_safe_m,
            "collisions_pair_steps": self.collisions,
            "steps_with_collision": self.steps_with_collision,
            "los_fraction_of_follower_steps": self.los as f64 / self.follower_steps.max(1) as f64,
            "min_separation_m": self.min_separation,
        })
    }
}
