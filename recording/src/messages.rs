//! flock's own channels as typed messages for Foxglove's SDK: JSON-encoded, declared with a
//! JSON schema generated from the type itself (schemars), under the names the recordings
//! have always used (`flock.UavState`, ...).
//!
//! Why JSON and not the SDK's `#[derive(Encode)]` (protobuf): the derived schema assigns
//! field tags by position and its docs call it unfit for recordings that must stay readable
//! as the types change; `flock.Metrics` is an open set of named numbers (a learner's,
//! the simulator's, a formation's phase) that a protobuf struct cannot hold without turning
//! `/learner/metrics.actor_loss` into a filtered list; and the one-plane fields of
//! `flock.Station` are there only in one plane (JSON leaves them out, proto3 would write
//! zeros). The SDK's own JSON-schema support (its `schemars` feature) names a schema after
//! the Rust type path, so the [`Encode`] impls here are written out (one macro) to keep the
//! `flock.*` names.

use foxglove::bytes::BufMut;
use foxglove::{Encode, Schema};
use schemars::JsonSchema;
use serde::Serialize;
use std::collections::BTreeMap;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    Leader,
    Follower,
}

/// A UAV's state at the decision of a control step (angles in degrees).
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
#[schemars(rename = "flock.UavState")]
pub struct UavState {
    pub episode: u64,
    pub step: u32,
    /// 0 is the leader.
    pub uav: u32,
    pub role: Role,
    pub x_m: f64,
    pub y_m: f64,
    pub psi_deg: f64,
    pub phi_deg: f64,
    pub roll_setpoint_deg: f64,
    pub airspeed_m_s: f64,
}

/// What the leader broadcasts: its state and roll setpoint (degrees).
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
#[schemars(rename = "flock.LeaderBroadcast")]
pub struct LeaderBroadcast {
    pub episode: u64,
    pub step: u32,
    pub x_m: f64,
    pub y_m: f64,
    pub psi_deg: f64,
    pub phi_deg: f64,
    pub roll_setpoint_deg: f64,
}

/// A follower's station keeping: reward g (Eq. 5), rho, z1, z2, z3; in one plane the
/// nearest other UAV and whether that is a loss of separation.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
#[schemars(rename = "flock.Station")]
pub struct Station {
    pub episode: u64,
    pub step: u32,
    pub follower: u32,
    pub g: f64,
    pub rho_m: f64,
    pub z1_m: f64,
    pub z2_m: f64,
    pub z3_deg: f64,
    /// rho within the band [d1, d2].
    pub in_band: bool,
    /// In one plane: the distance to the nearest other UAV, leader included (m).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub nearest_m: Option<f64>,
    /// In one plane: nearest_m < d_safe.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub loss_of_separation: Option<bool>,
}

/// In one plane: the separation over the RK4 substeps of the period flown.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
#[schemars(rename = "flock.Separation")]
pub struct Separation {
    pub episode: u64,
    pub step: u32,
    pub min_pair_m: f64,
    pub loss_of_separation: bool,
    /// (pair, substep) collisions since the episode started.
    pub collisions: u64,
}

/// Named numbers (a learner's or a process's counters and losses); a non-finite one is
/// null (JSON has no NaN).
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
#[serde(transparent)]
#[schemars(rename = "flock.Metrics")]
pub struct Metrics(pub BTreeMap<String, Option<f64>>);

/// The JSON schema of `T`, subschemas inlined (Foxglove follows no `$ref`).
fn json_schema<T: JsonSchema>() -> Vec<u8> {
    let generator = schemars::generate::SchemaSettings::draft07().with(|s| s.inline_subschemas = true).into_generator();
    serde_json::to_vec(&generator.into_root_schema_for::<T>()).expect("a JSON schema serialises")
}

/// A flock message: its schema name and its SDK encoding (JSON with a JSON schema).
pub trait FlockMessage: Serialize + JsonSchema {
    const NAME: &'static str;
}

macro_rules! flock_message {
    ($($t:ty => $name:literal),* $(,)?) => {$(
        impl FlockMessage for $t {
            const NAME: &'static str = $name;
        }
        impl Encode for $t {
            type Error = serde_json::Error;
            fn get_schema() -> Option<Schema> {
                Some(Schema::new(<$t as FlockMessage>::NAME, "jsonschema", json_schema::<$t>()))
            }
            fn get_message_encoding() -> String {
                "json".to_string()
            }
            fn encode(&self, buf: &mut impl BufMut) -> Result<(), Self::Error> {
                serde_json::to_writer(buf.writer(), self)
            }
        }
    )*};
}

flock_message! {
    UavState => "flock.UavState",
    LeaderBroadcast => "flock.LeaderBroadcast",
    Station => "flock.Station",
    Separation => "flock.Separation",
    Metrics => "flock.Metrics",
}

#[cfg(test)]
mod tests {
    use super::*;

    fn schema<T: Encode>() -> (String, serde_json::Value) {
        let s = T::get_schema().unwrap();
        assert_eq!(s.encoding, "jsonschema");
        assert_eq!(T::get_message_encoding(), "json");
        (s.name.clone(), serde_json::from_slice(&s.data).unwrap())
    }

    #[test]
    fn every_flock_schema_keeps_its_name_and_fields() {
        let (name, s) = schema::<Station>();
        assert_eq!(name, "flock.Station");
        let props = s["properties"].as_object().unwrap();
        for f in ["episode", "step", "follower", "g", "rho_m", "z1_m", "z2_m", "z3_deg", "in_band", "nearest_m"] {
            assert!(props.contains_key(f), "{f}: {s}");
        }
        let required: Vec<&str> = s["required"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
        assert!(required.contains(&"rho_m") && !required.contains(&"nearest_m"), "{required:?}");
        let (name, s) = schema::<UavState>();
        assert_eq!(name, "flock.UavState");
        assert_eq!(s["properties"]["role"]["enum"], serde_json::json!(["leader", "follower"]), "{s}");
        assert!(!s.to_string().contains("$ref"), "{s}");
        let (name, s) = schema::<Metrics>();
        assert_eq!(name, "flock.Metrics");
        assert_eq!(s["type"], "object", "{s}");
    }

    #[test]
    fn a_non_finite_metric_is_null_and_the_plane_fields_are_left_out_off_the_plane() {
        let m = Metrics([("loss".to_string(), None), ("updates".to_string(), Some(3.0))].into());
        assert_eq!(serde_json::to_string(&m).unwrap(), r#"{"loss":null,"updates":3.0}"#);
        let s = Station {
            episode: 0,
            step: 1,
            follower: 1,
            g: -1.0,
            rho_m: 50.0,
            z1_m: 50.0,
            z2_m: 0.0,
            z3_deg: 5.0,
            in_band: true,
            nearest_m: None,
            loss_of_separation: None,
        };
        let doc = serde_json::to_value(&s).unwrap();
        assert!(doc.get("nearest_m").is_none() && doc.get("loss_of_separation").is_none(), "{doc}");
    }
}
