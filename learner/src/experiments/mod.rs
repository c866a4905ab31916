//! The paper's experiments and the project's own, built on the learning beside them: Table 2
//! and its curves (`experiment`), the flock of N followers (`flock_experiment`), the
//! calibration of the paper's constants (`calibration`) and the TD-error sign measurement
//! (`td_sign`, issue 23). Nothing of the learning itself imports them.

pub mod calibration;
pub mod experiment;
pub mod flock_experiment;
pub mod td_sign;
