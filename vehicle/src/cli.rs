//! The command-line options of a process that flies a vehicle (the `leader` and `follower`
//! binaries share them).

use crate::{GeoPoint, LinkConfig, VehicleError};

/// Flying a MAVLink vehicle (the JSBSim plant, or a PX4 in offboard mode) instead of the
/// kinematic simulator.
#[derive(Debug, Clone, PartialEq, clap::Args)]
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

impl Default for VehicleArgs {
    /// As the command line leaves them: no vehicle.
    fn default() -> VehicleArgs {
        VehicleArgs {
            vehicle: None,
            vehicle_bind: "udp:0.0.0.0:14550".into(),
            sysid: 1,
            origin: None,
            speedup: 1.0,
            lockstep: false,
        }
    }
}

impl VehicleArgs {
    /// Flying the vehicle at `vehicle`, bound to `bind`, every other option at its default.
    pub fn at(vehicle: &str, bind: &str) -> VehicleArgs {
        VehicleArgs { vehicle: Some(vehicle.into()), vehicle_bind: bind.into(), ..VehicleArgs::default() }
    }

    /// The options as a command line (a launcher starts a leader or follower with them);
    /// parsing it gives the same options. Nothing without a vehicle.
    pub fn to_args(&self) -> Vec<std::ffi::OsString> {
        let Some(v) = &self.vehicle else { return Vec::new() };
        let mut a: Vec<std::ffi::OsString> = vec!["--vehicle".into(), v.into()];
        let mut push = |flag: &str, value: String| {
            a.push(flag.into());
            a.push(value.into());
        };
        push("--vehicle-bind", self.vehicle_bind.clone());
        push("--sysid", self.sysid.to_string());
        if let Some(o) = &self.origin {
            push("--origin", format!("{},{}", o.lat_deg, o.lon_deg));
        }
        if self.lockstep {
            a.push("--lockstep".into());
        } else {
            push("--speedup", self.speedup.to_string());
        }
        a
    }

    /// The link to the vehicle, if one was asked for.
    pub fn link(&self) -> Result<Option<LinkConfig>, VehicleError> {
        let Some(addr) = &self.vehicle else { return Ok(None) };
        let mut link = LinkConfig::from_endpoints(&self.vehicle_bind, addr)?;
        link.target_sysid = self.sysid;
        link.validate()?;
        Ok(Some(link))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Cmd {
        #[command(flatten)]
        v: VehicleArgs,
    }

    fn parse(v: &VehicleArgs) -> VehicleArgs {
        Cmd::try_parse_from(std::iter::once("x".into()).chain(v.to_args())).unwrap().v
    }

    #[test]
    fn the_options_given_back_as_a_command_line_parse_to_the_same() {
        assert_eq!(parse(&VehicleArgs::default()), VehicleArgs::default());
        let mut v = VehicleArgs::at("udp:127.0.0.1:14580", "udp:0.0.0.0:14590");
        v.sysid = 3;
        v.origin = Some(GeoPoint::new(47.25, 8.5, 0.0));
        v.speedup = 4.0;
        assert_eq!(parse(&v), v);
        let lockstep = VehicleArgs { lockstep: true, ..VehicleArgs::at("udp:127.0.0.1:1", "udp:0.0.0.0:2") };
        assert_eq!(parse(&lockstep), lockstep);
    }
}
