//! The flocking MDP of Section 2.2: the state z (Eq. 2), the action and the roll
//! setpoint (Eqs. 3-4) and the reward (Eq. 5).

use crate::angles::wrap;
use crate::dynamics::UavState;
use std::f64::consts::PI;

/// The MDP state z = (z1..z6) of one follower (Eq. 2): z1, z2 in metres, the rest in radians.
pub type Observation = [f64; 6];

/// Eq. 2: the follower's position relative to the leader, rotated into the leader's
/// heading frame; the heading difference; both rolls; the leader's roll setpoint.
#[inline]
pub fn observe(leader: &UavState, leader_setpoint: f64, follower: &UavState) -> Observation {
    let (dx, dy) = (follower.x - leader.x, follower.y - leader.y);
    let (s, c) = crate::trig::sin_cos(leader.psi);
    [c * dx + s * dy, -s * dx + c * dy, wrap(follower.psi - leader.psi), follower.phi, leader.phi, leader_setpoint]
}

/// Eq. 3: a roll command clipped to A = [-bound, bound].
#[inline]
pub fn clamp_action(a_r: f64, bound: f64) -> f64 {
    a_r.clamp(-bound, bound)
}

/// Eq. 4: the roll setpoint r = clamp(phi + a_r, -r_bd, r_bd).
#[inline]
pub fn roll_setpoint(phi: f64, a_r: f64, roll_bound: f64) -> f64 {
    (phi + a_r).clamp(-roll_bound, roll_bound)
}

/// Eq. 15: G_Ave, the mean over episodes of each episode's mean reward per step (0 for no
/// episodes). The test protocol, the training curve and the simulator's report use it.
pub fn g_ave(episode_means: &[f64]) -> f64 {
    if episode_means.is_empty() { 0.0 } else { episode_means.iter().sum::<f64>() / episode_means.len() as f64 }
}

/// An exploring actor's action: the actor's output with Gaussian noise, in its range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Explored {
    /// a in [-1, 1], as the learner stores it.
    pub action: f32,
}

impl Explored {
    /// The roll command a_r = a x action_bound (rad, Eq. 3).
    #[inline]
    pub fn roll_command(&self, action_bound: f64) -> f64 {
        self.action as f64 * action_bound
    }

    /// Eq. 4 for this action: the roll setpoint of a follower at roll `phi`.
    #[inline]
    pub fn setpoint(&self, phi: f64, action_bound: f64, roll_bound: f64) -> f64 {
        roll_setpoint(phi, self.roll_command(action_bound), roll_bound)
    }
}

/// Eq. 9: a = Act(z) + N(0, sigma^2), clipped to the actor's range [-1, 1]. The in-process
/// trainer and a follower process draw it the same way, from the follower's exploration
/// stream, so both fly the same actions.
#[inline]
pub fn explore(mu: f32, sigma: f64, rng: &mut impl rand::Rng) -> Explored {
    let noise: f64 = rng.sample(rand_distr::StandardNormal);
    Explored { action: (mu as f64 + sigma * noise).clamp(-1.0, 1.0) as f32 }
}

/// The parameters of Eq. 5.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RewardParams {
    /// Inner radius of the band (m).
    pub d1: f64,
    /// Outer radius of the band (m).
    pub d2: f64,
    /// Tuning parameter omega (1/m).
    pub omega: f64,
}

/// rho = sqrt(z1^2 + z2^2), the leader-follower distance (m).
#[inline]
pub fn distance(z: &Observation) -> f64 {
    // sqrt is correctly rounded everywhere (hypot is a libm call).
    (z[0] * z[0] + z[1] * z[1]).sqrt()
}

/// Eq. 5: g = -max(d, d1 |z3| / (pi (1 + omega d))), d = max(d1 - rho, 0, rho - d2).
#[inline]
pub fn reward(z: &Observation, p: &RewardParams) -> f64 {
    let rho = distance(z);
    let d = (p.d1 - rho).max(0.0).max(rho - p.d2);
    let heading_cost = p.d1 * z[2].abs() / (PI * (1.0 + p.omega * d));
    -d.max(heading_cost)
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: RewardParams = RewardParams { d1: 40.0, d2: 65.0, omega: 0.05 };

    fn z(z1: f64, z2: f64, z3: f64) -> Observation {
        [z1, z2, z3, 0.0, 0.0, 0.0]
    }

    #[test]
    fn eq2_rotates_into_the_leader_frame() {
        // Leader heading +90 deg (along +y); a follower 10 m further along +y is 10 m
        // ahead (z1 = 10), one 10 m along +x is to the leader's right (z2 = -10).
        let leader = UavState { x: 5.0, y: 5.0, psi: PI / 2.0, phi: 0.1, phi_dot: 0.0 };
        let ahead = UavState { x: 5.0, y: 15.0, psi: PI / 2.0 + 0.3, phi: -0.2, phi_dot: 0.0 };
        let zz = observe(&leader, 0.25, &ahead);
        assert!((zz[0] - 10.0).abs() < 1e-12 && zz[1].abs() < 1e-12, "{zz:?}");
        assert!((zz[2] - 0.3).abs() < 1e-12);
        assert_eq!((zz[3], zz[4], zz[5]), (-0.2, 0.1, 0.25));
        let right = UavState { x: 15.0, y: 5.0, ..ahead };
        let zz = observe(&leader, 0.0, &right);
        assert!(zz[0].abs() < 1e-12 && (zz[1] + 10.0).abs() < 1e-12, "{zz:?}");
        // At 30 deg: (dx, dy) = (3, 4) -> (3c + 4s, -3s + 4c).
        let l30 = UavState { psi: PI / 6.0, ..Default::default() };
        let f = UavState { x: 3.0, y: 4.0, ..Default::default() };
        let zz = observe(&l30, 0.0, &f);
        let (s, c) = (0.5, 3f64.sqrt() / 2.0);
        assert!((zz[0] - (3.0 * c + 4.0 * s)).abs() < 1e-12);
        assert!((zz[1] - (-3.0 * s + 4.0 * c)).abs() < 1e-12);
    }

    #[test]
    fn eq2_heading_difference_is_wrapped() {
        let l = UavState { psi: 3.0, ..Default::default() };
        let f = UavState { psi: -3.0, ..Default::default() };
        let zz = observe(&l, 0.0, &f);
        assert!((zz[2] - (2.0 * PI - 6.0)).abs() < 1e-12, "{}", zz[2]);
    }

    #[test]
    fn eq4_clamps_the_setpoint() {
        let bd = 30f64.to_radians();
        let a = 15f64.to_radians();
        assert_eq!(roll_setpoint(0.1, 0.05, bd), 0.15000000000000002);
        assert_eq!(roll_setpoint(25f64.to_radians(), a, bd), bd);
        assert_eq!(roll_setpoint(-25f64.to_radians(), -a, bd), -bd);
        assert_eq!(clamp_action(0.5, a), a);
        assert_eq!(clamp_action(-0.5, a), -a);
        assert_eq!(clamp_action(0.1, a), 0.1);
    }

    #[test]
    fn eq5_at_hand_computed_points() {
        // Inside the band with z3 = 0: no cost.
        assert_eq!(reward(&z(30.0, 40.0, 0.0), &P), 0.0);
        // rho = 20: d = 20 and the heading term is 0.
        assert_eq!(reward(&z(20.0, 0.0, 0.0), &P), -20.0);
        // rho = 100: d = 35.
        assert_eq!(reward(&z(0.0, 100.0, 0.0), &P), -35.0);
        // Inside the band, heading off by pi/2: cost = 40 * (pi/2) / pi = 20.
        assert!((reward(&z(50.0, 0.0, PI / 2.0), &P) + 20.0).abs() < 1e-12);
        // rho = 35 (d = 5), z3 = pi: heading term 40 / 1.25 = 32 wins over d = 5.
        assert!((reward(&z(35.0, 0.0, -PI), &P) + 32.0).abs() < 1e-12);
        // rho = 100 (d = 35), z3 = pi: heading term 40 / 2.75 = 14.5 loses to d = 35.
        assert_eq!(reward(&z(100.0, 0.0, PI), &P), -35.0);
    }
}
