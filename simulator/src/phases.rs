//! The phases of a flight on real (or semi-physical) aircraft, after the paper's Section
//! 4.3: MISSION, every UAV flies its own predefined path (here: straight on at its start
//! heading) and they keep apart; OFFBOARD, the leader flies its mission and the followers
//! their policy, as in training; RETURN, every UAV flies home (towards where it started).
//! The leader's broadcast carries the phase (`simulator_process::PhaseFlags`).

use crate::angles::wrap;
use crate::dynamics::UavState;

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "UPPERCASE")]
pub enum Phase {
    Mission,
    Offboard,
    Return,
}

impl Phase {
    pub fn name(self) -> &'static str {
        match self {
            Phase::Mission => "MISSION",
            Phase::Offboard => "OFFBOARD",
            Phase::Return => "RETURN",
        }
    }
}

/// How many control steps each phase lasts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PhasePlan {
    pub mission: u32,
    pub offboard: u32,
    pub ret: u32,
}

impl PhasePlan {
    /// The phase of control step `step` of the flight, None once the flight is over.
    pub fn at(&self, step: u32) -> Option<Phase> {
        if step < self.mission {
            Some(Phase::Mission)
        } else if step < self.mission + self.offboard {
            Some(Phase::Offboard)
        } else if step < self.mission + self.offboard + self.ret {
            Some(Phase::Return)
        } else {
            None
        }
    }

    pub fn steps(&self) -> u32 {
        self.mission + self.offboard + self.ret
    }
}

/// Roll (rad) per rad of heading error of [`hold_heading`]: gentle enough for a 1 s control
/// period (a 0.2 rad error asks 11 deg of bank).
pub const HEADING_GAIN: f64 = 1.0;

/// The roll setpoint that turns `u` towards heading `target_psi` (counter-clockwise from
/// east), at most `roll_bound` rad. A positive roll turns clockwise (psi decreases, Eq. 1).
pub fn hold_heading(u: &UavState, target_psi: f64, roll_bound: f64) -> f64 {
    (-HEADING_GAIN * wrap(target_psi - u.psi)).clamp(-roll_bound, roll_bound)
}

/// The roll setpoint that flies `u` towards the point (x, y).
pub fn fly_towards(u: &UavState, x: f64, y: f64, roll_bound: f64) -> f64 {
    hold_heading(u, (y - u.y).atan2(x - u.x), roll_bound)
}

/// The roll setpoint of a phase that is not OFFBOARD: MISSION holds the heading the UAV
/// started the flight with, RETURN flies home. None for OFFBOARD (the policy decides).
pub fn scripted_roll(phase: Phase, u: &UavState, start: &UavState, roll_bound: f64) -> Option<f64> {
    match phase {
        Phase::Mission => Some(hold_heading(u, start.psi, roll_bound)),
        Phase::Return => Some(fly_towards(u, start.x, start.y, roll_bound)),
        Phase::Offboard => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn at(x: f64, y: f64, psi: f64) -> UavState {
        UavState { x, y, psi, phi: 0.0, phi_dot: 0.0 }
    }

    #[test]
    fn phases_follow_the_plan() {
        let p = PhasePlan { mission: 2, offboard: 3, ret: 1 };
        let got: Vec<_> = (0..7).map(|s| p.at(s)).collect();
        use Phase::*;
        assert_eq!(
            got,
            [Some(Mission), Some(Mission), Some(Offboard), Some(Offboard), Some(Offboard), Some(Return), None]
        );
        assert_eq!(p.steps(), 6);
    }

    #[test]
    fn heading_hold_turns_the_short_way_and_is_bounded() {
        let b = 0.5;
        // Heading east, target north (counter-clockwise): a left bank (negative roll).
        assert!(hold_heading(&at(0.0, 0.0, 0.0), PI / 2.0, b) == -b);
        // A small error to the right: a small right bank.
        let r = hold_heading(&at(0.0, 0.0, 0.0), -0.1, b);
        assert!((r - 0.1).abs() < 1e-12);
        // Across the +-pi seam: from 179 deg to -179 deg is 2 deg counter-clockwise.
        let r = hold_heading(&at(0.0, 0.0, 179f64.to_radians()), (-179f64).to_radians(), b);
        assert!((r + 2f64.to_radians()).abs() < 1e-9);
        // Home is straight behind, a little to the left: turn left.
        let r = fly_towards(&at(100.0, 0.0, 0.0), 0.0, 1.0, b);
        assert_eq!(r, -b);
        assert_eq!(scripted_roll(Phase::Offboard, &at(0.0, 0.0, 0.0), &at(0.0, 0.0, 0.0), b), None);
    }
}
