//! Measures the plant the way the kinematic model needs it (issue 7: "matching the model to
//! the plant"): its straight-flight airspeed and its roll response to steps of the roll
//! setpoint, fitted with the model's second-order roll loop. The plant runs in lockstep
//! (20 ms steps), so the measurement is exact and faster than real time. It is taken into
//! OFFBOARD first, the PX4 way (`vehicle::Pilot::engage_offboard`).

use crate::fit::{RollFit, RollTrace, fit_roll};
use crate::launch::{PlantError, PlantOptions, PlantProcess};
use std::time::Duration;
use vehicle::{Handshake, LinkConfig, Pilot, VehicleState};

/// What the kinematic model takes from the plant.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PlantProfile {
    /// Mean ground speed in straight and level flight, no wind (= true airspeed), m/s.
    pub airspeed_mps: f64,
    /// Its standard deviation over the measurement, m/s.
    pub airspeed_sd_mps: f64,
    /// The fitted roll loop.
    pub omega_n: f64,
    pub zeta: f64,
    /// The fitted model's RMS roll error over the steps (deg).
    pub roll_rms_deg: f64,
    /// The plant's initial airspeed (m/s), as it was started.
    pub started_at_mps: f64,
}

/// The lockstep step of the measurement (ms).
pub const STEP_MS: u32 = 20;
/// Straight flight before measuring (s), then the speed measurement (s).
const SETTLE_S: f64 = 5.0;
const SPEED_S: f64 = 20.0;
/// The roll program after that: (setpoint in deg, seconds held).
const STEPS: [(f64, f64); 9] =
    [(0.0, 2.0), (15.0, 8.0), (0.0, 8.0), (-15.0, 8.0), (0.0, 8.0), (30.0, 8.0), (0.0, 8.0), (-30.0, 8.0), (0.0, 4.0)];

/// One lockstep exchange: the setpoint goes, the state of the next step comes back.
fn step(pilot: &mut Pilot, plant: &mut PlantProcess, after: u32, roll: f64) -> Result<VehicleState, PlantError> {
    pilot.command(roll)?;
    let patience = Duration::from_secs(5);
    match pilot.wait_next(patience) {
        Ok(_) => Ok(pilot.link().state()),
        Err(_) => {
            plant.check_alive()?;
            Err(PlantError::Measure(format!("no state after t = {after} ms within {patience:?}")))
        }
    }
}

/// Flies the measurement on a plant started with `o` (its lockstep step is set to
/// `STEP_MS`); returns the profile and the roll trace it was fitted to.
pub fn measure(o: &PlantOptions) -> Result<(PlantProfile, RollTrace, RollFit), PlantError> {
    let o = PlantOptions { lockstep_ms: Some(STEP_MS), ..o.clone() };
    // Listening before the plant starts: it says its t = 0 state once, at start.
    let mut pilot = Pilot::connect(LinkConfig::new(o.peer, o.bind), None, Duration::MAX)?;
    let mut plant = PlantProcess::start(&o)?;
    let since = std::time::Instant::now();
    while pilot.planar().is_none() {
        plant.check_alive()?;
        if since.elapsed() > Duration::from_secs(60) {
            return Err(PlantError::Measure("the plant said nothing for 60 s".into()));
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    if let Err(e) = pilot.engage_offboard(Handshake { patience: Duration::from_secs(10), ..Handshake::default() }, true)
    {
        plant.check_alive()?;
        return Err(e.into());
    }
    let mut t_ms = pilot.link().state().time_boot_ms.unwrap_or(0);
    let mut speeds = Vec::new();
    let dt = STEP_MS as f64 / 1000.0;
    let steps_of = |s: f64| (s / dt).round() as usize;
    for i in 0..steps_of(SETTLE_S + SPEED_S) {
        let s = step(&mut pilot, &mut plant, t_ms, 0.0)?;
        t_ms = s.time_boot_ms.unwrap_or(t_ms + STEP_MS);
        if i >= steps_of(SETTLE_S)
            && let Some(v) = s.ground_speed()
        {
            speeds.push(v);
        }
    }
    let mut trace = RollTrace::default();
    let mut last = pilot.link().state();
    for (deg, secs) in STEPS {
        let r = f64::to_radians(deg);
        for _ in 0..steps_of(secs) {
            let roll = last.attitude.map(|a| a.value.roll).ok_or_else(|| PlantError::Measure("no ATTITUDE".into()))?;
            trace.t.push(t_ms as f64 / 1000.0);
            trace.setpoint.push(r);
            trace.roll.push(roll);
            last = step(&mut pilot, &mut plant, t_ms, r)?;
            t_ms = last.time_boot_ms.unwrap_or(t_ms + STEP_MS);
        }
    }
    if speeds.is_empty() {
        return Err(PlantError::Measure("the plant reported no velocity (LOCAL_POSITION_NED)".into()));
    }
    let n = speeds.len() as f64;
    let mean = speeds.iter().sum::<f64>() / n;
    let sd = (speeds.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
    let fit = fit_roll(&trace).map_err(|e| PlantError::Measure(e.to_string()))?;
    let profile = PlantProfile {
        airspeed_mps: mean,
        airspeed_sd_mps: sd,
        omega_n: fit.omega_n,
        zeta: fit.zeta,
        roll_rms_deg: fit.rms_rad.to_degrees(),
        started_at_mps: o.speed_mps,
    };
    Ok((profile, trace, fit))
}
