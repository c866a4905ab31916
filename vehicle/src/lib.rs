//! The Rust side of a MAVLink link to one fixed-wing aircraft that behaves like a PX4 in offboard mode
//! (a JSBSim plant speaking MAVLink, or a real PX4).
//!
//! A follower or leader process opens a [`VehicleLink`], reads the newest [`VehicleState`] each control
//! step (never blocking on the network) and commands a roll-angle setpoint with
//! [`VehicleLink::send_roll_setpoint`]. [`RollCommander`] holds the wings level while the link is lost.
//! [`Pilot::engage_offboard`] takes the vehicle into OFFBOARD the way a PX4 needs it: setpoints
//! streaming first, then the mode command, confirmed from HEARTBEAT, retried a bounded number of
//! times.
//!
//! Conventions: SI units, angles in radians, positions and velocities in NED (north, east, down).

pub mod cli;
mod commander;
mod config;
mod decode;
mod error;
pub mod geo;
mod link;
mod pilot;
pub mod setpoint;
mod state;

pub use commander::{LinkStatus, RollCommander};
pub use config::{LinkConfig, parse_endpoint};
pub use decode::{Decoded, decode_datagram};
pub use error::VehicleError;
pub use geo::GeoPoint;
pub use link::{LinkStats, VehicleLink};
pub use pilot::{Engaged, Handshake, Pilot, STREAM_INTERVAL};
pub use state::{
    Attitude, CommandAck, GlobalPosition, Heartbeat, LocalPosition, PX4_MAIN_MODE_ALTCTL, PX4_MAIN_MODE_OFFBOARD,
    Planar, Stamped, VehicleState,
};

/// The MAVLink dialect this crate speaks, re-exported so users (and test doubles) build the same messages.
pub use mavlink::dialects::common as dialect;
