//! The command-line options of a process that flies a vehicle (the `leader` and `follower`
//! binaries share them).

use crate::{GeoPoint, LinkConfig, VehicleError};

/// Flying a MAVLink vehicle (the JSBSim plant, or a PX4 in offboard mode) instead of the
/// kinematic simulator.
#[derive(Debug, Clone, clap::Args)]
pub struct VehicleArgs {
    /// The vehicle's MAVLink UDP address, e.g. udp:127.0.0.1:14580.
    #[arg(long, value_name = "udp:IP:PORT")]
    pub vehicle: Option<String>,
    /// Where we receive the vehicle's telemetry.
    #[arg(long, value_name = "udp:IP:PORT", default_value = "udp:0.0.0.0:14550", requires = "vehicle")]
    pub vehicle_bind: String,
    /// The vehicle's MAVLink system id.
    #[arg(long, default_value_t = 1, requires = "vehicle")]
    pub sysid: u8,
    /// Positions from GLOBAL_POSITION_INT about this origin (LAT,LON in degrees), the frame
    /// several real vehicles share (give every process the same) [default: the vehicle's
    /// LOCAL_POSITION_NED].
    #[arg(long, value_name = "LAT,LON", value_parser = crate::geo::parse_origin, requires = "vehicle")]
    pub origin: Option<GeoPoint>,
    /// The vehicle flies this many times faster than real time (a plant run with --speedup).
    #[arg(long, default_value_t = 1.0, requires = "vehicle")]
    pub speedup: f64,
    /// Lockstep with a plant that advances one control period per setpoint (run with
    /// --lockstep --step-ms): one setpoint per step, every step waited for.
    #[arg(long, requires = "vehicle", conflicts_with = "speedup")]
    pub lockstep: bool,
}

impl VehicleArgs {
    /// The link to the vehicle, if one was asked for.
    pub fn link(&self) -> Result<Option<LinkConfig>, VehicleError> {
        let Some(addr) = &self.vehicle else { return Ok(None) };
        let mut link = LinkConfig::from_endpoints(&self.vehicle_bind, addr)?;
        link.target_sysid = self.sysid;
        link.validate()?;
        Ok(Some(link))
    }
}
