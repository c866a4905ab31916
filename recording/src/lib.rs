//! MCAP recordings of flock runs, for Foxglove (and any MCAP reader).
//!
//! A [`Recorder`] takes one [`Frame`] per control step (every UAV's state and roll
//! setpoint, every follower's z, rho and reward) and writes, at the step's simulated time
//! (step k of the run at k x the control period; zstd-compressed chunks):
//!
//! | topic | schema | what |
//! | --- | --- | --- |
//! | `/uav/<id>/state` | `flock.UavState` | position, heading, roll, roll setpoint, airspeed |
//! | `/leader/broadcast` | `flock.LeaderBroadcast` | what the leader broadcasts: its state and setpoint |
//! | `/follower/<id>/station` | `flock.Station` | reward g (Eq. 5), rho, z1, z2, z3; in one plane the nearest other UAV and whether it is a loss of separation |
//! | `/flock/separation` | `flock.Separation` | in one plane: the smallest pair distance over the RK4 substeps of the period flown, whether it was a loss of separation, collisions so far |
//! | `/scene` | `foxglove.SceneUpdate` | aircraft (arrows), their trails, the 40-65 m ring round the leader; in one plane a red d_safe ring round every follower in a loss of separation |
//! | `/tf` | `foxglove.FrameTransform` | `world` -> `uav<id>`, one per UAV per step |
//! | `/poses` | `foxglove.PosesInFrame` | every UAV's pose in `world` |
//! | `/learner/metrics` (and others) | `flock.Metrics` | named numbers (updates, losses, buffer sizes, ...) |
//!
//! Angles are in degrees in the `flock.*` messages, radians in the Foxglove ones (their
//! convention); distances in metres.

pub mod foxglove;

use mcap::records::MessageHeader;
use serde_json::{Map, Value, json};
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("cannot write the recording {path}: {message}")]
    Write { path: String, message: String },
}

/// One follower's station keeping at a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Station {
    /// The observation z (Eq. 2): z1, z2 in m, z3..z6 in rad.
    pub z: [f64; 6],
    pub rho_m: f64,
    /// The step's reward (Eq. 5), from the state reached at the end of the period.
    pub g: f64,
    /// In one plane (SPEC-FLOCK.md): the distance to the nearest other UAV, leader included (m).
    pub nearest_m: Option<f64>,
}

/// In one plane: the separation over the RK4 substeps of the period flown after a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeriodSeparation {
    /// The smallest pair distance over the period's substeps (m).
    pub min_pair_m: f64,
    /// (pair, substep) collisions since the episode started.
    pub collisions: u64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UavFrame {
    pub id: u32,
    pub x_m: f64,
    pub y_m: f64,
    pub psi_rad: f64,
    pub phi_rad: f64,
    pub setpoint_rad: f64,
    pub airspeed_m_s: f64,
    pub station: Option<Station>,
}

/// Every UAV at the moment the decision of a control step is taken (the rows of a
/// `flock rollout` table).
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub episode: u64,
    pub step: u32,
    pub uavs: Vec<UavFrame>,
    /// In one plane, once the step is flown.
    pub separation: Option<PeriodSeparation>,
}

/// What a recording needs of the run's configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecordConfig {
    /// Simulated time between two frames.
    pub control_period_s: f64,
    /// The station-keeping band (the ring round the leader in the scene).
    pub d1_m: f64,
    pub d2_m: f64,
    /// In one plane: d_safe (m), closer than which is a loss of separation.
    pub d_safe_m: Option<f64>,
}

/// What a finished recording holds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordSummary {
    pub path: PathBuf,
    pub frames: u64,
    /// Messages per topic.
    pub messages: BTreeMap<String, u64>,
}

/// Positions kept per trail in the scene.
const TRAIL: usize = 60;
/// Colours of the UAVs in the scene (leader first).
const COLOURS: [[f64; 3]; 6] =
    [[0.1, 0.1, 0.1], [0.9, 0.62, 0.0], [0.34, 0.71, 0.91], [0.0, 0.62, 0.45], [0.84, 0.37, 0.0], [0.8, 0.47, 0.65]];

pub struct Recorder {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    schemas: HashMap<&'static str, u16>,
    channels: HashMap<String, u16>,
    counts: BTreeMap<String, u64>,
    period_ns: u64,
    frames: u64,
    trails: Vec<VecDeque<(f64, f64)>>,
    band_m: (f64, f64),
    d_safe_m: Option<f64>,
}

/// The JSON schema of one of flock's own messages; `one_plane` adds the separation fields
/// of `flock.Station` (a recording of SPEC-FLOCK.md's model writes them in every message).
fn flock_schema(name: &str, one_plane: bool) -> Value {
    let n = json!({ "type": "number" });
    let i = json!({ "type": "integer" });
    let props = match name {
        "flock.UavState" => json!({ "episode": i, "step": i, "uav": i, "role": { "type": "string" },
            "x_m": n, "y_m": n, "psi_deg": n, "phi_deg": n, "roll_setpoint_deg": n, "airspeed_m_s": n }),
        "flock.LeaderBroadcast" => json!({ "episode": i, "step": i,
            "x_m": n, "y_m": n, "psi_deg": n, "phi_deg": n, "roll_setpoint_deg": n }),
        "flock.Station" => json!({ "episode": i, "step": i, "follower": i, "g": n, "rho_m": n,
            "z1_m": n, "z2_m": n, "z3_deg": n, "in_band": { "type": "boolean" } }),
        "flock.Separation" => json!({ "episode": i, "step": i, "min_pair_m": n,
            "loss_of_separation": { "type": "boolean" }, "collisions": i }),
        _ => json!({}),
    };
    let mut props = props;
    if name == "flock.Station" && one_plane {
        props["nearest_m"] = n.clone();
        props["loss_of_separation"] = json!({ "type": "boolean" });
    }
    let mut s = json!({ "title": name, "type": "object", "properties": props });
    if name == "flock.Metrics" {
        s["description"] = "Named numbers (a learner's or a process's counters and losses)".into();
        s["additionalProperties"] = n;
    }
    s
}

impl Recorder {
    pub fn create(path: &Path, cfg: RecordConfig) -> Result<Recorder, RecordError> {
        let err = |m: String| RecordError::Write { path: path.display().to_string(), message: m };
        let file = File::create(path).map_err(|e| err(e.to_string()))?;
        let writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("")
            .create(BufWriter::new(file))
            .map_err(|e| err(e.to_string()))?;
        Ok(Recorder {
            path: path.to_path_buf(),
            writer,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            counts: BTreeMap::new(),
            period_ns: (cfg.control_period_s * 1e9).round() as u64,
            frames: 0,
            trails: Vec::new(),
            band_m: (cfg.d1_m, cfg.d2_m),
            d_safe_m: cfg.d_safe_m,
        })
    }

    fn err(&self, e: impl std::fmt::Display) -> RecordError {
        RecordError::Write { path: self.path.display().to_string(), message: e.to_string() }
    }

    fn write(&mut self, topic: &str, schema: &'static str, ns: u64, msg: &Value) -> Result<(), RecordError> {
        let channel = match self.channels.get(topic) {
            Some(c) => *c,
            None => {
                let sid = match self.schemas.get(schema) {
                    Some(s) => *s,
                    None => {
                        let body = match schema {
                            foxglove::SCENE_UPDATE => foxglove::scene_update_schema(),
                            foxglove::FRAME_TRANSFORM => foxglove::frame_transform_schema(),
                            foxglove::POSES_IN_FRAME => foxglove::poses_in_frame_schema(),
                            other => flock_schema(other, self.d_safe_m.is_some()),
                        };
                        let bytes = serde_json::to_vec(&body).map_err(|e| self.err(e))?;
                        let id = self.writer.add_schema(schema, "jsonschema", &bytes).map_err(|e| self.err(e))?;
                        self.schemas.insert(schema, id);
                        id
                    }
                };
                let c = self.writer.add_channel(sid, topic, "json", &BTreeMap::new()).map_err(|e| self.err(e))?;
                self.channels.insert(topic.to_string(), c);
                c
            }
        };
        let data = serde_json::to_vec(msg).map_err(|e| self.err(e))?;
        let n = self.counts.entry(topic.to_string()).or_default();
        let header = MessageHeader { channel_id: channel, sequence: *n as u32, log_time: ns, publish_time: ns };
        *n += 1;
        self.writer.write_to_known_channel(&header, &data).map_err(|e| self.err(e))
    }

    /// The simulated time of the next frame.
    pub fn now_ns(&self) -> u64 {
        self.frames * self.period_ns
    }

    /// Records one control step of every UAV.
    pub fn frame(&mut self, f: &Frame) -> Result<(), RecordError> {
        let ns = self.now_ns();
        self.frames += 1;
        if f.step == 0 {
            self.trails.clear();
        }
        let deg = f64::to_degrees;
        let (e, t) = (f.episode, f.step);
        let mut entities = Vec::new();
        let mut poses = Vec::new();
        for u in &f.uavs {
            let role = if u.id == 0 { "leader" } else { "follower" };
            let state = json!({ "episode": e, "step": t, "uav": u.id, "role": role, "x_m": u.x_m, "y_m": u.y_m,
                "psi_deg": deg(u.psi_rad), "phi_deg": deg(u.phi_rad), "roll_setpoint_deg": deg(u.setpoint_rad),
                "airspeed_m_s": u.airspeed_m_s });
            self.write(&format!("/uav/{}/state", u.id), "flock.UavState", ns, &state)?;
            if u.id == 0 {
                let b = json!({ "episode": e, "step": t, "x_m": u.x_m, "y_m": u.y_m, "psi_deg": deg(u.psi_rad),
                    "phi_deg": deg(u.phi_rad), "roll_setpoint_deg": deg(u.setpoint_rad) });
                self.write("/leader/broadcast", "flock.LeaderBroadcast", ns, &b)?;
            }
            if let Some(s) = &u.station {
                let inside = (self.band_m.0..=self.band_m.1).contains(&s.rho_m);
                let mut st = json!({ "episode": e, "step": t, "follower": u.id, "g": s.g, "rho_m": s.rho_m,
                    "z1_m": s.z[0], "z2_m": s.z[1], "z3_deg": deg(s.z[2]), "in_band": inside });
                if let Some(d) = s.nearest_m {
                    st["nearest_m"] = json!(d);
                    st["loss_of_separation"] = json!(self.d_safe_m.is_some_and(|safe| d < safe));
                }
                self.write(&format!("/follower/{}/station", u.id), "flock.Station", ns, &st)?;
            }
            let tf = json!({ "timestamp": foxglove::time(ns), "parent_frame_id": "world",
                "child_frame_id": format!("uav{}", u.id),
                "translation": { "x": u.x_m, "y": u.y_m, "z": 0.0 },
                "rotation": foxglove::pose(0.0, 0.0, u.psi_rad)["orientation"].clone() });
            self.write("/tf", foxglove::FRAME_TRANSFORM, ns, &tf)?;
            poses.push(foxglove::pose(u.x_m, u.y_m, u.psi_rad));
            // The scene: an arrow along the heading, the trail, a label.
            let i = u.id as usize;
            if self.trails.len() <= i {
                self.trails.resize_with(i + 1, VecDeque::new);
            }
            let trail = &mut self.trails[i];
            trail.push_back((u.x_m, u.y_m));
            if trail.len() > TRAIL {
                trail.pop_front();
            }
            let pts: Vec<(f64, f64)> = trail.iter().copied().collect();
            let c = COLOURS[i % COLOURS.len()];
            let name = if u.id == 0 { "leader".to_string() } else { format!("follower {}", u.id) };
            let mut lines = vec![foxglove::line(foxglove::LineKind::Strip, &pts, 0.8, foxglove::colour(c, 0.7))];
            if u.id == 0 {
                for r in [self.band_m.0, self.band_m.1] {
                    lines.push(foxglove::line(
                        foxglove::LineKind::Loop,
                        &circle(u.x_m, u.y_m, r),
                        0.5,
                        foxglove::colour([0.0, 0.62, 0.45], 0.8),
                    ));
                }
            }
            // A loss of separation: a red ring of radius d_safe round the follower.
            if let (Some(d), Some(safe)) = (u.station.and_then(|s| s.nearest_m), self.d_safe_m)
                && d < safe
            {
                lines.push(foxglove::line(
                    foxglove::LineKind::Loop,
                    &circle(u.x_m, u.y_m, safe),
                    0.6,
                    foxglove::colour([0.84, 0.15, 0.16], 1.0),
                ));
            }
            let arrow = foxglove::arrow(u.x_m, u.y_m, u.psi_rad, 12.0, foxglove::colour(c, 1.0));
            let label = foxglove::text(u.x_m, u.y_m, &name, foxglove::colour(c, 1.0));
            entities.push(foxglove::entity(ns, &format!("uav{}", u.id), vec![arrow], lines, vec![label]));
        }
        self.write("/scene", foxglove::SCENE_UPDATE, ns, &json!({ "deletions": [], "entities": entities }))?;
        if let Some(s) = &f.separation {
            let m = json!({ "episode": e, "step": t, "min_pair_m": s.min_pair_m,
                "loss_of_separation": self.d_safe_m.is_some_and(|safe| s.min_pair_m < safe),
                "collisions": s.collisions });
            self.write("/flock/separation", "flock.Separation", ns, &m)?;
        }
        let p = json!({ "timestamp": foxglove::time(ns), "frame_id": "world", "poses": poses });
        self.write("/poses", foxglove::POSES_IN_FRAME, ns, &p)
    }

    /// Records named numbers on `topic` (schema `flock.Metrics`) at simulated time `ns`.
    /// Non-finite values are written as null (JSON has no NaN).
    pub fn metrics(&mut self, topic: &str, ns: u64, values: &[(&str, f64)]) -> Result<(), RecordError> {
        let m: Map<String, Value> =
            values.iter().map(|(k, v)| (k.to_string(), if v.is_finite() { json!(v) } else { Value::Null })).collect();
        self.write(topic, "flock.Metrics", ns, &Value::Object(m))
    }

    /// Writes the summary and closes the file.
    pub fn finish(mut self) -> Result<RecordSummary, RecordError> {
        self.writer.finish().map_err(|e| self.err(e))?;
        Ok(RecordSummary { path: self.path.clone(), frames: self.frames, messages: self.counts.clone() })
    }
}

/// 72 points round (x, y) at radius r.
fn circle(x: f64, y: f64, r: f64) -> Vec<(f64, f64)> {
    (0..72)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / 72.0;
            (x + r * a.cos(), y + r * a.sin())
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(step: u32, uavs: u32) -> Frame {
        let uavs = (0..uavs)
            .map(|id| UavFrame {
                id,
                x_m: step as f64 * 10.0,
                y_m: id as f64 * 50.0,
                psi_rad: 0.1,
                phi_rad: 0.0,
                setpoint_rad: 0.2,
                airspeed_m_s: 10.0,
                station: (id > 0).then_some(Station {
                    z: [50.0, 0.0, 0.1, 0.0, 0.0, 0.0],
                    rho_m: 50.0,
                    g: -1.0,
                    nearest_m: None,
                }),
            })
            .collect();
        Frame { episode: 0, step, uavs, separation: None }
    }

    #[test]
    fn a_recording_counts_one_state_per_uav_per_step() {
        let dir = std::env::temp_dir().join(format!("recording-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("r.mcap");
        let cfg = RecordConfig { control_period_s: 1.0, d1_m: 40.0, d2_m: 65.0, d_safe_m: None };
        let mut rec = Recorder::create(&path, cfg).unwrap();
        for step in 0..10 {
            rec.frame(&frame(step, 3)).unwrap();
        }
        assert_eq!(rec.now_ns(), 10_000_000_000);
        rec.metrics("/learner/metrics", rec.now_ns(), &[("updates", 3.0), ("loss", f64::NAN)]).unwrap();
        let s = rec.finish().unwrap();
        assert_eq!(s.frames, 10);
        for uav in 0..3 {
            assert_eq!(s.messages[&format!("/uav/{uav}/state")], 10);
        }
        assert_eq!(s.messages["/tf"], 30);
        assert_eq!(s.messages["/scene"], 10);
        assert_eq!(s.messages["/follower/2/station"], 10);
        assert!(std::fs::metadata(&path).unwrap().len() > 1000);
    }

    #[test]
    fn an_unwritable_path_is_a_clear_error() {
        let cfg = RecordConfig { control_period_s: 1.0, d1_m: 40.0, d2_m: 65.0, d_safe_m: None };
        let e = Recorder::create(Path::new("/nonexistent-dir/x.mcap"), cfg).err().unwrap().to_string();
        assert!(e.contains("/nonexistent-dir/x.mcap"), "{e}");
    }
}
