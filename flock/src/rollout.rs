//! `flock rollout`: fly episodes and write one CSV row per UAV per control step.
//!
//! A row of step t holds the state at the moment the decision of step t is taken, the
//! roll setpoint chosen then, the airspeed drawn for the period that follows, and (for
//! followers) z and rho at that moment and the reward g of the step, which Eq. 5
//! computes from the state reached at the end of the period. That is the (z_t, a_t, g_t)
//! of a transition; docs/rollout.md documents every column.

use follower::PolicyKind;
use leader::MissionKind;
use recording::{Frame, Recorder};
use simulator::{EpisodeId, Family, SimConfig, Start, World};
use std::io::Write;

/// What `flock rollout` flies.
#[derive(Debug, Clone)]
pub struct RolloutOptions {
    /// Followers per episode (UAV ids 1..=N; the leader is UAV 0).
    pub followers: usize,
    /// Episodes to fly.
    pub episodes: u64,
    /// Run seed (training) or first test seed: episode e uses test seed `seed + e`.
    pub seed: u64,
    /// Which seed family the episodes come from.
    pub family: Family,
    /// The followers' policy.
    pub policy: PolicyKind,
    /// The leader's mission.
    pub mission: MissionKind,
    /// Where the followers start (None, `--start auto`: the policy's own start).
    pub start: Option<Start>,
}

/// The first line of the table: one column per field of a row (degrees, metres, m/s).
pub const CSV_HEADER: &str = "episode,step,uav,role,x_m,y_m,psi_deg,phi_deg,roll_setpoint_deg,airspeed_m_s,\
z1_m,z2_m,z3_deg,z4_deg,z5_deg,z6_deg,rho_m,g";

impl RolloutOptions {
    /// The episode id of the `e`-th episode of this rollout.
    pub fn episode(&self, e: u64) -> EpisodeId {
        match self.family {
            Family::Train => EpisodeId::train(self.seed, e),
            Family::Test => EpisodeId::test(self.seed + e),
        }
    }

    fn start(&self, cfg: &SimConfig) -> Start {
        self.start.unwrap_or_else(|| self.policy.start(cfg))
    }
}

/// Flies every episode and hands each control step to `on_frame`: the state at the moment
/// the step's decision is taken, the setpoints chosen, and (after the step) each follower's
/// reward and the airspeed drawn for the period.
pub fn fly(
    cfg: &SimConfig,
    opts: &RolloutOptions,
    on_frame: &mut dyn FnMut(&Frame) -> std::io::Result<()>,
) -> std::io::Result<()> {
    for e in 0..opts.episodes {
        let ep = opts.episode(e);
        let mut world = World::new(cfg, opts.followers, ep, opts.start(cfg));
        fly_episode(cfg, &mut world, e, opts.mission, &opts.policy, u32::MAX, on_frame)?;
    }
    Ok(())
}

/// Flies `world` (set up for its episode) with `mission` and `policy` until the episode
/// ends or `max_steps` steps have flown, handing each step to `on_frame` (as `fly` does);
/// frames say episode `e`.
pub fn fly_episode(
    cfg: &SimConfig,
    world: &mut World,
    e: u64,
    mission: MissionKind,
    policy: &PolicyKind,
    max_steps: u32,
    on_frame: &mut dyn FnMut(&Frame) -> std::io::Result<()>,
) -> std::io::Result<()> {
    use learner::episodes::{Flight, Moment, Policies};
    use std::ops::ControlFlow;

    let (ep, n) = (world.episode(), world.followers());
    let mut leader = mission.build(cfg, ep);
    let policies = (0..n).map(|f| policy.build(cfg, ep, f as u32 + 1)).collect();
    // The leader's first setpoint comes from its mission (the random mission starts at
    // r_l = 0 as SPEC.md says: its first command is drawn at the end of period 1).
    if !matches!(mission, MissionKind::Random) {
        let r = leader.setpoint(&world.leader(), 0);
        world.set_leader_setpoint(r);
    }
    // Each step's frame: the state at the decision with every UAV's setpoint (the leader's
    // first), completed once the period is flown.
    let (mut setpoints, mut frame, mut result) = (Vec::with_capacity(n + 1), None, Ok(()));
    let mut pilot = Policies::new(policies, |moment| match moment {
        Moment::Decided { world, setpoints: followers } => {
            setpoints.clear();
            setpoints.push(world.leader_setpoint());
            setpoints.extend_from_slice(followers);
            frame = Some(simulator_process::record::capture(world, e, &setpoints));
            ControlFlow::Continue(())
        }
        Moment::Flown(world) => {
            let mut f = frame.take().expect("captured at the decision");
            simulator_process::record::complete(&mut f, world);
            result = on_frame(&f);
            if result.is_ok() { ControlFlow::Continue(()) } else { ControlFlow::Break(()) }
        }
    });
    learner::episodes::fly(&mut [Flight::new(world, leader)], max_steps, &mut pilot);
    drop(pilot);
    result
}

/// Flies every episode and writes the table to `out`; and each step to `record`, if given.
pub fn write_csv(
    cfg: &SimConfig,
    opts: &RolloutOptions,
    out: &mut dyn Write,
    mut record: Option<&mut Recorder>,
) -> std::io::Result<()> {
    writeln!(out, "{CSV_HEADER}")?;
    fly(cfg, opts, &mut |f| {
        write_frame(out, f)?;
        if let Some(r) = record.as_deref_mut() {
            r.frame(f).map_err(std::io::Error::other)?;
        }
        Ok(())
    })
}

/// One control step's rows of the table (`CSV_HEADER`).
pub fn write_frame(out: &mut dyn Write, f: &Frame) -> std::io::Result<()> {
    for u in &f.uavs {
        let role = if u.id == 0 { "leader" } else { "follower" };
        write!(out, "{},{},{},{role}", f.episode, f.step, u.id)?;
        let deg = |v: f64| v.to_degrees();
        write_numbers(out, &[u.x_m, u.y_m, deg(u.psi_rad), deg(u.phi_rad), deg(u.setpoint_rad), u.airspeed_m_s])?;
        match &u.station {
            Some(s) => {
                let z = &s.z;
                write_numbers(out, &[z[0], z[1], deg(z[2]), deg(z[3]), deg(z[4]), deg(z[5]), s.rho_m, s.g])?
            }
            None => write!(out, ",,,,,,,,")?,
        }
        writeln!(out)?;
    }
    Ok(())
}

/// Writes `,v` for each value: shortest round-trip decimal, and no "-0".
fn write_numbers(out: &mut dyn Write, values: &[f64]) -> std::io::Result<()> {
    for v in values {
        write!(out, ",{}", v + 0.0)?;
    }
    Ok(())
}
