use std::net::SocketAddr;
use std::time::Duration;

use crate::VehicleError;

/// How to reach one vehicle and how to address it.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkConfig {
    /// Our UDP address; the vehicle streams its telemetry here. Port 0 picks a free port.
    pub bind: SocketAddr,
    /// Where the vehicle listens; every message we send goes here.
    pub vehicle: SocketAddr,
    /// Our MAVLink system id. 255 is the customary id of a ground-side controller.
    pub our_sysid: u8,
    /// Our MAVLink component id. 191 is MAV_COMP_ID_ONBOARD_COMPUTER.
    pub our_compid: u8,
    /// The vehicle's system id; telemetry from any other system is ignored.
    pub target_sysid: u8,
    /// The vehicle's component id (1 = MAV_COMP_ID_AUTOPILOT1); other components are ignored.
    pub target_compid: u8,
    /// The link counts as lost when nothing valid has arrived from the vehicle for this long.
    pub link_timeout: Duration,
    /// Collective thrust in [0, 1] sent with every attitude setpoint.
    pub thrust: f32,
    /// Interval of our own HEARTBEAT, sent from a background thread.
    pub heartbeat_interval: Duration,
}

impl LinkConfig {
    /// A config with the defaults: ids 255/191 -> 1/1, 2 s timeout, thrust 0.5, 1 Hz heartbeat.
    pub fn new(bind: SocketAddr, vehicle: SocketAddr) -> Self {
        LinkConfig {
            bind,
            vehicle,
            our_sysid: 255,
            our_compid: 191,
            target_sysid: 1,
            target_compid: 1,
            link_timeout: Duration::from_secs(2),
            thrust: 0.5,
            heartbeat_interval: Duration::from_secs(1),
        }
    }

    /// Like [`LinkConfig::new`], from endpoint strings such as `"udp:0.0.0.0:14540"`.
    pub fn from_endpoints(bind: &str, vehicle: &str) -> Result<Self, VehicleError> {
        Ok(Self::new(parse_endpoint(bind)?, parse_endpoint(vehicle)?))
    }

    /// Rejects values that would make the link misbehave silently.
    pub fn validate(&self) -> Result<(), VehicleError> {
        if !(self.thrust.is_finite() && (0.0..=1.0).contains(&self.thrust)) {
            return Err(VehicleError::Config(format!("thrust must be in [0, 1], got {}", self.thrust)));
        }
        if self.link_timeout.is_zero() {
            return Err(VehicleError::Config("link_timeout must be > 0".into()));
        }
        if self.heartbeat_interval.is_zero() {
            return Err(VehicleError::Config("heartbeat_interval must be > 0".into()));
        }
        if self.vehicle.port() == 0 || self.vehicle.ip().is_unspecified() {
            return Err(VehicleError::Config(format!("vehicle address {} cannot be sent to", self.vehicle)));
        }
        Ok(())
    }
}

/// Parses `udp:IP:PORT` (IPv6 as `udp:[::1]:14580`) into a socket address.
///
/// Only numeric addresses are accepted: a control loop should not depend on name resolution.
pub fn parse_endpoint(input: &str) -> Result<SocketAddr, VehicleError> {
    let bad = |reason: &str| VehicleError::BadEndpoint { input: input.to_string(), reason: reason.to_string() };
    let s = input.trim();
    let Some((scheme, rest)) = s.split_once(':') else {
        return Err(bad("missing scheme; only \"udp:\" is supported"));
    };
    if !scheme.eq_ignore_ascii_case("udp") {
        return Err(bad(&format!("unsupported scheme {scheme:?}; only \"udp\" is supported")));
    }
    // Tolerate the URL spelling udp://host:port too.
    let rest = rest.strip_prefix("//").unwrap_or(rest);
    if rest.is_empty() {
        return Err(bad("missing IP:PORT after \"udp:\""));
    }
    rest.parse::<SocketAddr>().map_err(|_| {
        if !rest.contains(':') {
            bad("missing port")
        } else {
            bad("address is not a numeric IP:PORT with a port in 0..=65535")
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_good_endpoints() {
        assert_eq!(parse_endpoint("udp:127.0.0.1:14580").unwrap(), "127.0.0.1:14580".parse().unwrap());
        assert_eq!(parse_endpoint(" UDP://0.0.0.0:14540 ").unwrap(), "0.0.0.0:14540".parse().unwrap());
        assert_eq!(parse_endpoint("udp:[::1]:5760").unwrap(), "[::1]:5760".parse().unwrap());
    }

    #[test]
    fn bad_endpoints_say_why() {
        for (input, why) in [
            ("", "missing scheme"),
            ("127.0.0.1:14580", "unsupported scheme"),
            ("tcp:127.0.0.1:5760", "unsupported scheme \"tcp\""),
            ("serial:/dev/ttyUSB0:57600", "unsupported scheme"),
            ("udp:", "missing IP:PORT"),
            ("udp:127.0.0.1", "missing port"),
            ("udp:127.0.0.1:99999", "port in 0..=65535"),
            ("udp:localhost:14580", "numeric IP:PORT"),
            ("udp:127.0.0.1:abc", "numeric IP:PORT"),
        ] {
            let err = parse_endpoint(input).unwrap_err();
            let msg = err.to_string();
            assert!(matches!(err, VehicleError::BadEndpoint { .. }), "{input:?}: {msg}");
            assert!(msg.contains(why), "{input:?}: {msg:?} lacks {why:?}");
            assert!(msg.contains(&format!("{input:?}")), "{msg:?} should quote the input");
        }
    }

    #[test]
    fn validate_catches_bad_values() {
        let mut cfg = LinkConfig::from_endpoints("udp:127.0.0.1:0", "udp:127.0.0.1:14580").unwrap();
        assert!(cfg.validate().is_ok());
        cfg.thrust = 1.5;
        assert!(cfg.validate().is_err());
        cfg.thrust = 0.5;
        cfg.vehicle = "0.0.0.0:14580".parse().unwrap();
        assert!(cfg.validate().is_err());
    }
}
