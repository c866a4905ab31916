//! A control step of the world as a recording frame (`recording::Frame`): what `flock
//! rollout`, `flock train`'s flight and the simulator process record.

use recording::{Frame, PeriodSeparation, RecordConfig, Station, UavFrame};
use simulator::{World, mdp};

pub fn record_config(cfg: &simulator::SimConfig) -> RecordConfig {
    RecordConfig {
        control_period_s: cfg.uav.control_period_s,
        d1_m: cfg.mdp.d1_m,
        d2_m: cfg.mdp.d2_m,
        d_safe_m: cfg.flock.same_altitude.then_some(cfg.flock.d_safe_m),
    }
}

/// The world before it flies step `world.step_index()`, with this step's setpoints (index
/// 0: the leader). Call [`complete`] after the step.
pub fn capture(world: &World, episode: u64, setpoints: &[f64]) -> Frame {
    let uavs = (0..=world.followers())
        .map(|id| {
            let s = world.uav(id);
            let station = (id > 0).then(|| {
                let z = world.observe(id - 1);
                let nearest_m = world.same_altitude().then(|| world.nearest_distance(id - 1));
                Station { z, rho_m: mdp::distance(&z), g: f64::NAN, nearest_m }
            });
            UavFrame {
                id: id as u32,
                x_m: s.x,
                y_m: s.y,
                psi_rad: s.psi,
                phi_rad: s.phi,
                setpoint_rad: setpoints.get(id).copied().unwrap_or(0.0),
                airspeed_m_s: f64::NAN,
                station,
            }
        })
        .collect();
    Frame { episode, step: world.step_index(), uavs, separation: None }
}

/// After the step: each follower's reward (Eq. 5), the airspeed drawn for the period and,
/// in one plane, the separation over its substeps.
pub fn complete(frame: &mut Frame, world: &World) {
    for u in &mut frame.uavs {
        u.airspeed_m_s = world.held(u.id as usize).airspeed;
        if let Some(s) = &mut u.station {
            s.g = world.reward(u.id as usize - 1);
        }
    }
    if world.same_altitude()
        && let (Some(min_pair_m), Some(stats)) = (world.period_min_separation(), world.separation_stats())
    {
        frame.separation = Some(PeriodSeparation { min_pair_m, collisions: stats.collisions });
    }
}

/// Records one learner metrics message on `/learner/metrics` at simulated time `ns`.
pub fn learner_metrics(
    r: &mut recording::Recorder,
    ns: u64,
    m: &messages::LearnerMetricsMsg,
) -> Result<(), recording::RecordError> {
    r.metrics(
        "/learner/metrics",
        ns,
        &[
            ("episode", m.episode as f64),
            ("follower", m.follower as f64),
            ("updates", m.updates as f64),
            ("transitions", m.transitions as f64),
            ("follower_episodes", m.episodes as f64),
            ("weights_version", m.weights_version as f64),
            ("policy_lag", m.policy_lag as f64),
            ("rejected", m.rejected as f64),
            ("actor_buffer", m.actor_buffer as f64),
            ("critic_buffer", m.critic_buffer as f64),
            ("td_variance", m.td_variance),
            ("actor_loss", m.actor_loss as f64),
            ("critic_loss", m.critic_loss as f64),
            ("td_abs_mean", m.td_abs_mean as f64),
            ("episode_g", m.episode_g as f64),
        ],
    )
}
