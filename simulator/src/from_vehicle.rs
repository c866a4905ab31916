//! A MAVLink vehicle's planar state (the `vehicle` crate's [`vehicle::Planar`]: east, north,
//! heading counter-clockwise from east, roll, roll rate) as the kinematic model's state: the
//! one place the two meet, so the leader, the followers and `flock plant` convert alike.

use crate::UavState;

impl From<vehicle::Planar> for UavState {
    fn from(p: vehicle::Planar) -> UavState {
        UavState { x: p.east_m, y: p.north_m, psi: p.psi, phi: p.roll, phi_dot: p.roll_rate }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn east_is_x_north_is_y() {
        let p = vehicle::Planar { east_m: 1.0, north_m: 2.0, psi: 0.3, roll: -0.1, roll_rate: 0.05 };
        assert_eq!(UavState::from(p), UavState { x: 1.0, y: 2.0, psi: 0.3, phi: -0.1, phi_dot: 0.05 });
    }
}
