//! `flock plant`: the JSBSim 6-DoF plant over MAVLink: measure it and fit the kinematic
//! model to it (`measure_cmd`), fly the formation on it in lockstep (`plant_fly`), and the
//! paper's Section 4.3 experiment with real processes (`formation_cmd`, watched live by
//! `formation_live`).

pub mod formation_cmd;
pub mod formation_live;
pub mod measure_cmd;
pub mod plant_fly;
