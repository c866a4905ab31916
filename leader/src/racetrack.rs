//! A racetrack: fly straight for a number of control periods, turn 180 degrees at a
//! fixed bank, repeat. The roll setpoint moves at most one action bound per period
//! (Eq. 3) and stays within r_bd (Eq. 4), like every command of the paper.

use simulator::{LeaderPolicy, SimConfig, UavState, angles::wrap, mdp};
use std::f64::consts::PI;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Straight { left: u32 },
    Turn { turned: f64 },
}

pub struct Racetrack {
    leg_steps: u32,
    bank: f64,
    /// Heading change left to the wings-level roll-out, taken off the end of each turn.
    anticipation: f64,
    action_bound: f64,
    roll_bound: f64,
    phase: Phase,
    last_psi: Option<f64>,
}

impl Racetrack {
    pub const DEFAULT_LEG_STEPS: u32 = 20;
    pub const DEFAULT_BANK_DEG: f64 = 20.0;

    /// `leg_steps` straight control periods, then a turn banked at `bank_deg` (positive:
    /// clockwise, as Eq. 1 turns for positive roll).
    pub fn new(cfg: &SimConfig, leg_steps: u32, bank_deg: f64) -> Self {
        let roll_bound = cfg.mdp.roll_bound();
        let bank = bank_deg.to_radians().clamp(-roll_bound, roll_bound);
        let rate = cfg.uav.gravity_m_s2 * bank.abs().tan() / cfg.disturbance.airspeed_mean_m_s;
        Racetrack {
            leg_steps,
            bank,
            anticipation: 0.5 * rate * cfg.uav.control_period_s,
            action_bound: cfg.mdp.action_bound(),
            roll_bound,
            phase: Phase::Straight { left: leg_steps },
            last_psi: None,
        }
    }
}

impl LeaderPolicy for Racetrack {
    fn setpoint(&mut self, leader: &UavState, _step: u32) -> f64 {
        if let (Some(prev), Phase::Turn { turned }) = (self.last_psi, &mut self.phase) {
            *turned += wrap(leader.psi - prev).abs();
        }
        self.last_psi = Some(leader.psi);
        let target = match self.phase {
            Phase::Straight { left: 0 } => {
                self.phase = Phase::Turn { turned: 0.0 };
                self.bank
            }
            Phase::Straight { left } => {
                self.phase = Phase::Straight { left: left - 1 };
                0.0
            }
            Phase::Turn { turned } if turned >= PI - self.anticipation => {
                self.phase = Phase::Straight { left: self.leg_steps };
                0.0
            }
            Phase::Turn { .. } => self.bank,
        };
        let a = mdp::clamp_action(target - leader.phi, self.action_bound);
        mdp::roll_setpoint(leader.phi, a, self.roll_bound)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use simulator::{EpisodeId, Start, World};

    #[test]
    fn flies_a_closed_pattern() {
        let mut cfg = SimConfig::default();
        cfg.episode.test_steps = 400;
        let mut w = World::new(&cfg, 0, EpisodeId::test(0), Start::Random);
        let mut leader = Racetrack::new(&cfg, 20, 20.0);
        let (mut max_r, mut turns, mut prev_turning) = (0.0f64, 0, false);
        while !w.is_done() {
            w.step(&[], &mut leader);
            let l = w.leader();
            max_r = max_r.max(l.x.hypot(l.y));
            let turning = w.leader_setpoint() > 0.1;
            turns += (turning && !prev_turning) as u32;
            prev_turning = turning;
            assert!(w.leader_setpoint() <= 30f64.to_radians());
        }
        // 400 s at 10 m/s is 4 km of flight; a racetrack keeps it within a few hundred m
        // (the wind disturbance adds a random walk of a few tens of metres).
        assert!(max_r < 600.0, "left the pattern: {max_r} m");
        assert!(turns >= 8, "only {turns} turns");
    }
}
