//! The semi-physical plant: JSBSim's 6-DoF Cessna 172 (`c172x`) flying behind a
//! PX4-like MAVLink interface (`jsbsim_plant.py`, beside this crate, embedded in it), the
//! Rust side that starts and stops it, and the measurement that fits the kinematic model
//! (airspeed, omega_n, zeta) to it.

pub mod fit;
pub mod launch;
pub mod measure;

pub use fit::{FitError, RollFit, RollTrace, fit_roll};
pub use launch::{PlantError, PlantOptions, PlantProcess};
pub use measure::{PlantProfile, measure};
