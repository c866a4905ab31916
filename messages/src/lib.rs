//! The message contract of the flock runtime, defined once for every process.
//!
//! Every message is a fixed-layout `#[repr(C)]` type with an explicit iceoryx2 type name
//! that carries its version (`flock.UavState.v1`), and starts with the protocol version,
//! so that a process built from another contract refuses it with a clear message instead
//! of reading garbage. Service names are namespaced by a run id (`flock/<run>/state`), so
//! two runs on one machine never mix.
#![warn(missing_docs)]

pub mod bus;
pub mod cli;
pub mod outbox_file;
pub mod reliable;
pub mod signals;
pub mod types;
pub mod weights;

pub mod wire;

pub use bus::{Bus, BusError, Topic};
pub use types::*;
