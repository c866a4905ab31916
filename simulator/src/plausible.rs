//! What a transition of this world can hold: bounds for what comes from the network.
//!
//! A finite but absurd transition (|z1| = 1e30, a roll of 40 rad, a reward above Eq. 5's
//! maximum of 0) cannot come from a follower of this world: it is a bug or a hostile peer,
//! and one such sample in the replay buffer poisons the critic. The bounds are generous
//! (a margin of 2 on everything that can move), so that no transition a world flies is
//! ever refused; they only keep out what no world can make.

use crate::SimConfig;
use crate::flock::SLOT_WIDTH;
use std::f64::consts::PI;

/// The ranges of z, z' and the reward of a transition of one world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TransitionBounds {
    /// |z1|, |z2| at most this (m): the start box, then both UAVs flying apart at the
    /// fastest airspeed and drift for the longest episode, times 2.
    pub reach_m: f64,
    /// Angles (z3 to z6) within +-pi, with rounding room.
    pub angle: f64,
    /// The reward at least this: Eq. 5's worst at `reach_m` (heading cost included), less the
    /// largest separation term in one plane. Its best is 0.
    pub min_reward: f64,
    /// Neighbour slots (in one plane): how many, and |dx / 100|, |dy / 100| at most this.
    pub slots: usize,
    pub slot_offset: f64,
}

/// Rounding room: values are sent as f32.
const ROOM: f64 = 1e-3;

impl TransitionBounds {
    /// The bounds of `cfg`'s world with `followers` followers.
    pub fn new(cfg: &SimConfig, followers: usize) -> TransitionBounds {
        let d = &cfg.disturbance;
        let e = &cfg.episode;
        // Six standard deviations of airspeed and drift: nothing the world draws goes beyond.
        let v_max = d.airspeed_mean_m_s + 6.0 * (d.airspeed_std_m_s + d.eta_x_std_m_s.max(d.eta_y_std_m_s));
        let t_max = f64::from(e.train_steps.max(e.test_steps)) * cfg.uav.control_period_s;
        // In one plane followers start spread over a wider box (World's start).
        let box_half = e.start_offset_half_width_m.max(cfg.flock.d_safe_m * (followers.max(1) as f64).sqrt());
        let reach_m = 2.0 * (2f64.sqrt() * box_half + 2.0 * v_max * t_max);
        let rho_max = 2f64.sqrt() * reach_m;
        // Eq. 5: d <= max(d1, rho - d2); the heading cost <= d1.
        let eq5_worst = rho_max.max(cfg.mdp.d1_m);
        let plane = cfg.flock.same_altitude;
        // The separation term: c_sep times at most 1 per other UAV.
        let separation = if plane { cfg.flock.c_sep * followers as f64 } else { 0.0 };
        TransitionBounds {
            reach_m,
            angle: PI + ROOM,
            min_reward: -(eq5_worst + separation) * (1.0 + ROOM) - ROOM,
            slots: if plane { cfg.flock.neighbours as usize } else { 0 },
            slot_offset: cfg.flock.r_sense_m / 100.0 + ROOM,
        }
    }

    /// Whether observation `z` (6 values, then the neighbour slots) is one this world makes;
    /// the first value out of range if not.
    pub fn check_observation(&self, z: &[f32]) -> Result<(), String> {
        if z.len() != 6 + SLOT_WIDTH * self.slots {
            return Err(format!("{} values where the world observes {}", z.len(), 6 + SLOT_WIDTH * self.slots));
        }
        let out = |i: usize, v: f32, bound: f64| {
            (!(f64::from(v).abs() <= bound)).then(|| format!("z{} = {v} is outside +-{bound}", i + 1))
        };
        let mut bad = out(0, z[0], self.reach_m).or_else(|| out(1, z[1], self.reach_m));
        for i in 2..6 {
            bad = bad.or_else(|| out(i, z[i], self.angle));
        }
        for (s, slot) in z[6..].chunks_exact(SLOT_WIDTH).enumerate() {
            let i = 6 + SLOT_WIDTH * s;
            if slot[0] != 0.0 && slot[0] != 1.0 {
                bad = bad.or_else(|| Some(format!("z{} = {} is a slot's presence flag (0 or 1)", i + 1, slot[0])));
            }
            bad = bad
                .or_else(|| out(i + 1, slot[1], self.slot_offset))
                .or_else(|| out(i + 2, slot[2], self.slot_offset))
                .or_else(|| out(i + 3, slot[3], 1.0 + ROOM))
                .or_else(|| out(i + 4, slot[4], 1.0 + ROOM));
        }
        bad.map_or(Ok(()), Err)
    }

    /// Whether reward `r` is within Eq. 5's range (less the separation term in one plane).
    pub fn check_reward(&self, r: f32) -> Result<(), String> {
        let r = f64::from(r);
        if (self.min_reward..=0.0).contains(&r) {
            Ok(())
        } else {
            Err(format!("reward {r} is outside [{:.1}, 0]", self.min_reward))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{EpisodeId, Start, World};

    #[test]
    fn every_transition_a_world_flies_is_within_the_bounds() {
        for plane in [false, true] {
            let mut cfg = SimConfig::default();
            cfg.flock.same_altitude = plane;
            let followers = 8;
            let b = TransitionBounds::new(&cfg, followers);
            for e in 0..20 {
                let mut w = World::new(&cfg, followers, EpisodeId::train(3, e), Start::Random);
                // Hard turns both ways: the widest spread a policy can make.
                let setpoints: Vec<f64> = (0..followers).map(|f| if f % 2 == 0 { 1.0 } else { -1.0 }).collect();
                while !w.is_done() {
                    w.set_leader_setpoint(0.0);
                    w.advance(&setpoints);
                    for f in 0..followers {
                        let mut wide = vec![0.0; w.inputs()];
                        w.observe_into(f, &mut wide);
                        let z: Vec<f32> = wide.iter().map(|v| *v as f32).collect();
                        b.check_observation(&z).unwrap();
                        b.check_reward(w.reward(f) as f32).unwrap();
                    }
                }
            }
        }
    }

    #[test]
    fn absurd_values_are_named() {
        let b = TransitionBounds::new(&SimConfig::default(), 1);
        let good = [50.0f32, 0.1, 0.2, 0.0, 0.0, 0.0];
        assert!(b.check_observation(&good).is_ok());
        let mut z = good;
        z[0] = 1e30;
        assert!(b.check_observation(&z).unwrap_err().starts_with("z1 = 1"));
        z = good;
        z[3] = 40.0;
        assert!(b.check_observation(&z).unwrap_err().starts_with("z4 = 40"));
        assert!(b.check_observation(&good[..5]).is_err());
        assert!(b.check_reward(-3.0).is_ok() && b.check_reward(0.0).is_ok());
        assert!(b.check_reward(0.5).is_err(), "Eq. 5 is never positive");
        assert!(b.check_reward(-1e9).is_err());
        let mut plane = SimConfig::default();
        plane.flock.same_altitude = true;
        let b = TransitionBounds::new(&plane, 8);
        let mut wide = vec![0.0f32; 26];
        wide[..6].copy_from_slice(&good);
        assert!(b.check_observation(&wide).is_ok());
        wide[6] = 0.5;
        assert!(b.check_observation(&wide).unwrap_err().contains("presence flag"));
        wide[6] = 1.0;
        wide[7] = 9.0;
        assert!(b.check_observation(&wide).unwrap_err().starts_with("z8 = 9"));
    }
}
