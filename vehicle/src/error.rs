use std::io;
use std::net::SocketAddr;

/// Everything that can go wrong on a vehicle link.
#[derive(Debug, thiserror::Error)]
pub enum VehicleError {
    #[error("bad endpoint {input:?}: {reason} (expected e.g. \"udp:127.0.0.1:14580\")")]
    BadEndpoint { input: String, reason: String },
    #[error("cannot bind UDP socket to {addr}")]
    Bind { addr: SocketAddr, source: io::Error },
    #[error("UDP send to {addr} failed")]
    Send { addr: SocketAddr, source: io::Error },
    #[error("cannot start the {what} thread")]
    Thread { what: &'static str, source: io::Error },
    #[error("cannot encode MAVLink message: {0}")]
    Encode(String),
    #[error("{what} must be finite, got {value}")]
    NonFinite { what: &'static str, value: f64 },
    #[error("no position and attitude from the vehicle at {addr} within {waited:?}: is it running, and sending to us?")]
    NotHeard { addr: SocketAddr, waited: std::time::Duration },
    #[error("bad link configuration: {0}")]
    Config(String),
    #[error(
        "the vehicle at {addr} refused OFFBOARD: its COMMAND_ACK said {result} (is it a PX4, armed and flying, \
         with OFFBOARD allowed?)"
    )]
    OffboardRefused { addr: SocketAddr, result: &'static str },
    #[error(
        "the vehicle at {addr} did not confirm OFFBOARD in its HEARTBEAT after {attempts} mode command(s) in \
         {waited:?}{last}"
    )]
    OffboardNotConfirmed { addr: SocketAddr, attempts: u32, waited: std::time::Duration, last: String },
}
