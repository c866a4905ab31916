//! MCAP recordings of flock runs, for Foxglove (and any MCAP reader), written through
//! Foxglove's SDK (the `foxglove` crate): one [`foxglove::Context`] per recording, its
//! channels typed, an MCAP writer as its sink.
//!
//! A [`Recorder`] takes one [`Frame`] per control step (every UAV's state and roll
//! setpoint, every follower's z, rho and reward) and writes, at the step's simulated time
//! (step k of the run at k x the control period; zstd-compressed chunks):
//!
//! | topic | schema (encoding) | what |
//! | --- | --- | --- |
//! | `/uav/<id>/state` | `flock.UavState` (json) | position, heading, roll, roll setpoint, airspeed |
//! | `/leader/broadcast` | `flock.LeaderBroadcast` (json) | what the leader broadcasts: its state and setpoint |
//! | `/follower/<id>/station` | `flock.Station` (json) | reward g (Eq. 5), rho, z1, z2, z3; in one plane the nearest other UAV and whether it is a loss of separation |
//! | `/flock/separation` | `flock.Separation` (json) | in one plane: the smallest pair distance over the RK4 substeps of the period flown, whether it was a loss of separation, collisions so far |
//! | `/scene` | `foxglove.SceneUpdate` (protobuf) | aircraft (arrows), their trails, the 40-65 m ring round the leader; in one plane a red d_safe ring round every follower in a loss of separation |
//! | `/tf` | `foxglove.FrameTransform` (protobuf) | `world` -> `uav<id>`, one per UAV per step |
//! | `/poses` | `foxglove.PosesInFrame` (protobuf) | every UAV's pose in `world` |
//! | `/learner/metrics` (and others) | `flock.Metrics` (json) | named numbers (updates, losses, buffer sizes, ...) |
//!
//! The `foxglove.*` messages are the SDK's own types (protobuf, their schema a descriptor
//! set); flock's own are typed structs in [`messages`], JSON with a schema generated from
//! the type (see there why). Angles are in degrees in the `flock.*` messages, radians in
//! the Foxglove ones (their convention); distances in metres.

pub mod live;
pub mod messages;
pub mod scene;

pub use live::{LiveOptions, LiveSummary};

use foxglove::messages::{FrameTransform, PosesInFrame, SceneUpdate};
use foxglove::{Channel, Context, Encode, McapCompression, McapWriteOptions, McapWriterHandle};
use messages::{LeaderBroadcast, Metrics, Role, Separation, UavState};
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("cannot write the recording {path}: {message}")]
    Write { path: String, message: String },
    /// The live view could not start (an address that is taken, or this build has none).
    #[error("--live {addr}: {message}")]
    Live { addr: String, message: String },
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
    /// With a live view: what it saw of its clients.
    pub live: Option<LiveSummary>,
}

/// Positions kept per trail in the scene.
const TRAIL: usize = 60;
/// Colours of the UAVs in the scene (leader first).
const COLOURS: [[f64; 3]; 6] =
    [[0.1, 0.1, 0.1], [0.9, 0.62, 0.0], [0.34, 0.71, 0.91], [0.0, 0.62, 0.45], [0.84, 0.37, 0.0], [0.8, 0.47, 0.65]];

/// The recording's file, keeping the first I/O error: the SDK's MCAP sink logs a failed
/// write and goes on, so the recorder looks here after each frame and reports it.
struct Watched {
    file: BufWriter<File>,
    error: Arc<Mutex<Option<String>>>,
}

impl Watched {
    fn keep<T>(&self, r: std::io::Result<T>) -> std::io::Result<T> {
        if let Err(e) = &r {
            self.error.lock().unwrap_or_else(|p| p.into_inner()).get_or_insert_with(|| e.to_string());
        }
        r
    }
}

impl Write for Watched {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let r = self.file.write(buf);
        self.keep(r)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        let r = self.file.flush();
        self.keep(r)
    }
}

impl Seek for Watched {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        let r = self.file.seek(pos);
        self.keep(r)
    }
}

/// The typed channels of one message type, by topic, created on first use (a topic appears
/// in the file only once something is written on it).
struct Topics<T: Encode>(HashMap<String, Channel<T>>);

impl<T: Encode> Topics<T> {
    fn new() -> Self {
        Topics(HashMap::new())
    }

    fn channel(&mut self, ctx: &Arc<Context>, topic: &str) -> &Channel<T> {
        if !self.0.contains_key(topic) {
            self.0.insert(topic.to_string(), ctx.channel_builder(topic).build::<T>());
        }
        &self.0[topic]
    }

    fn log(&mut self, ctx: &Arc<Context>, counts: &mut BTreeMap<String, u64>, topic: &str, ns: u64, msg: &T) {
        self.channel(ctx, topic).log_with_time(msg, ns);
        *counts.entry(topic.to_string()).or_default() += 1;
    }
}

pub struct Recorder {
    path: PathBuf,
    context: Arc<Context>,
    mcap: Option<McapWriterHandle<Watched>>,
    io_error: Arc<Mutex<Option<String>>>,
    states: Topics<UavState>,
    broadcast: Topics<LeaderBroadcast>,
    stations: Topics<messages::Station>,
    separation: Topics<Separation>,
    scene: Topics<SceneUpdate>,
    tf: Topics<FrameTransform>,
    poses: Topics<PosesInFrame>,
    metrics: Topics<Metrics>,
    counts: BTreeMap<String, u64>,
    #[cfg(feature = "live")]
    live: Option<live::Live>,
    period_ns: u64,
    frames: u64,
    trails: Vec<VecDeque<(f64, f64)>>,
    band_m: (f64, f64),
    d_safe_m: Option<f64>,
}

impl Recorder {
    pub fn create(path: &Path, cfg: RecordConfig) -> Result<Recorder, RecordError> {
        let err = |m: String| RecordError::Write { path: path.display().to_string(), message: m };
        let file = File::create(path).map_err(|e| err(e.to_string()))?;
        let io_error = Arc::new(Mutex::new(None));
        let context = Context::new();
        let options = McapWriteOptions::new().compression(Some(McapCompression::Zstd)).profile("");
        let mcap = context
            .mcap_writer_with_options(options)
            .create(Watched { file: BufWriter::new(file), error: io_error.clone() })
            .map_err(|e| err(e.to_string()))?;
        Ok(Recorder { mcap: Some(mcap), io_error, ..Recorder::on(path.to_path_buf(), context, cfg) })
    }

    /// A recorder that writes no file: what it is given goes only to its live view
    /// ([`serve`](Self::serve)), for a flight whose recording is made after it from other
    /// sources (`flock plant formation`'s, from the followers' flight logs).
    pub fn live_only(cfg: RecordConfig) -> Recorder {
        Recorder::on(PathBuf::from("(live view)"), Context::new(), cfg)
    }

    fn on(path: PathBuf, context: Arc<Context>, cfg: RecordConfig) -> Recorder {
        Recorder {
            path,
            context,
            mcap: None,
            io_error: Arc::new(Mutex::new(None)),
            states: Topics::new(),
            broadcast: Topics::new(),
            stations: Topics::new(),
            separation: Topics::new(),
            scene: Topics::new(),
            tf: Topics::new(),
            poses: Topics::new(),
            metrics: Topics::new(),
            counts: BTreeMap::new(),
            #[cfg(feature = "live")]
            live: None,
            period_ns: (cfg.control_period_s * 1e9).round() as u64,
            frames: 0,
            trails: Vec::new(),
            band_m: (cfg.d1_m, cfg.d2_m),
            d_safe_m: cfg.d_safe_m,
        }
    }

    fn err(&self, e: impl std::fmt::Display) -> RecordError {
        RecordError::Write { path: self.path.display().to_string(), message: e.to_string() }
    }

    /// The first write error the file met, if any.
    fn check(&self) -> Result<(), RecordError> {
        match self.io_error.lock().unwrap_or_else(|p| p.into_inner()).as_ref() {
            Some(e) => Err(self.err(e)),
            None => Ok(()),
        }
    }

    /// The simulated time of the next frame.
    pub fn now_ns(&self) -> u64 {
        self.frames * self.period_ns
    }

    /// Records one control step of every UAV.
    pub fn frame(&mut self, f: &Frame) -> Result<(), RecordError> {
        self.frame_messages(f);
        self.check()
    }

    /// Every message of one frame, in the order a frame writes them: each UAV's state, the
    /// leader's broadcast, each follower's station and transform; then the scene, the
    /// flock's separation and the poses.
    fn frame_messages(&mut self, f: &Frame) {
        let ns = self.now_ns();
        self.frames += 1;
        if f.step == 0 {
            self.trails.clear();
        }
        let mut entities = Vec::new();
        let mut poses = Vec::new();
        for u in &f.uavs {
            self.uav_messages(ns, f, u);
            poses.push(scene::pose(u.x_m, u.y_m, u.psi_rad));
            entities.push(self.scene_entity(ns, u));
        }
        let (ctx, counts) = (&self.context, &mut self.counts);
        self.scene.log(ctx, counts, "/scene", ns, &SceneUpdate { deletions: Vec::new(), entities });
        if let Some(s) = &f.separation {
            let m = Separation {
                episode: f.episode,
                step: f.step,
                min_pair_m: s.min_pair_m,
                loss_of_separation: self.d_safe_m.is_some_and(|safe| s.min_pair_m < safe),
                collisions: s.collisions,
            };
            self.separation.log(ctx, counts, "/flock/separation", ns, &m);
        }
        let p = PosesInFrame { timestamp: Some(scene::time(ns)), frame_id: "world".to_string(), poses };
        self.poses.log(ctx, counts, "/poses", ns, &p);
    }

    /// One UAV's messages of frame `f`: its state, the leader's broadcast, a follower's
    /// station, its transform.
    fn uav_messages(&mut self, ns: u64, f: &Frame, u: &UavFrame) {
        let deg = f64::to_degrees;
        let (e, t) = (f.episode, f.step);
        let (ctx, counts) = (&self.context, &mut self.counts);
        let role = if u.id == 0 { Role::Leader } else { Role::Follower };
        let state = UavState {
            episode: e,
            step: t,
            uav: u.id,
            role,
            x_m: u.x_m,
            y_m: u.y_m,
            psi_deg: deg(u.psi_rad),
            phi_deg: deg(u.phi_rad),
            roll_setpoint_deg: deg(u.setpoint_rad),
            airspeed_m_s: u.airspeed_m_s,
        };
        self.states.log(ctx, counts, &format!("/uav/{}/state", u.id), ns, &state);
        if u.id == 0 {
            let b = LeaderBroadcast {
                episode: e,
                step: t,
                x_m: u.x_m,
                y_m: u.y_m,
                psi_deg: deg(u.psi_rad),
                phi_deg: deg(u.phi_rad),
                roll_setpoint_deg: deg(u.setpoint_rad),
            };
            self.broadcast.log(ctx, counts, "/leader/broadcast", ns, &b);
        }
        if let Some(s) = &u.station {
            let st = messages::Station {
                episode: e,
                step: t,
                follower: u.id,
                g: s.g,
                rho_m: s.rho_m,
                z1_m: s.z[0],
                z2_m: s.z[1],
                z3_deg: deg(s.z[2]),
                in_band: (self.band_m.0..=self.band_m.1).contains(&s.rho_m),
                nearest_m: s.nearest_m,
                loss_of_separation: s.nearest_m.map(|d| self.d_safe_m.is_some_and(|safe| d < safe)),
            };
            self.stations.log(ctx, counts, &format!("/follower/{}/station", u.id), ns, &st);
        }
        let tf = FrameTransform {
            timestamp: Some(scene::time(ns)),
            parent_frame_id: "world".to_string(),
            child_frame_id: format!("uav{}", u.id),
            translation: Some(foxglove::messages::Vector3 { x: u.x_m, y: u.y_m, z: 0.0 }),
            rotation: Some(scene::yaw(u.psi_rad)),
        };
        self.tf.log(ctx, counts, "/tf", ns, &tf);
    }

    /// The UAV in the scene: an arrow along the heading, its trail (which this frame
    /// extends), a label; round the leader the station-keeping band, round a follower that
    /// lost separation a red ring of radius d_safe.
    fn scene_entity(&mut self, ns: u64, u: &UavFrame) -> foxglove::messages::SceneEntity {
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
        let mut lines = vec![scene::line(scene::LineKind::LineStrip, &pts, 0.8, scene::colour(c, 0.7))];
        if u.id == 0 {
            for r in [self.band_m.0, self.band_m.1] {
                lines.push(scene::line(
                    scene::LineKind::LineLoop,
                    &circle(u.x_m, u.y_m, r),
                    0.5,
                    scene::colour([0.0, 0.62, 0.45], 0.8),
                ));
            }
        }
        if let (Some(d), Some(safe)) = (u.station.and_then(|s| s.nearest_m), self.d_safe_m)
            && d < safe
        {
            lines.push(scene::line(
                scene::LineKind::LineLoop,
                &circle(u.x_m, u.y_m, safe),
                0.6,
                scene::colour([0.84, 0.15, 0.16], 1.0),
            ));
        }
        let arrow = scene::arrow(u.x_m, u.y_m, u.psi_rad, 12.0, scene::colour(c, 1.0));
        let label = scene::text(u.x_m, u.y_m, &name, scene::colour(c, 1.0));
        scene::entity(ns, &format!("uav{}", u.id), vec![arrow], lines, vec![label])
    }

    /// Records named numbers on `topic` (schema `flock.Metrics`) at simulated time `ns`.
    /// Non-finite values are written as null (JSON has no NaN).
    pub fn metrics(&mut self, topic: &str, ns: u64, values: &[(&str, f64)]) -> Result<(), RecordError> {
        let m = Metrics(values.iter().map(|(k, v)| (k.to_string(), v.is_finite().then_some(*v))).collect());
        self.metrics.log(&self.context, &mut self.counts, topic, ns, &m);
        self.check()
    }

    /// Creates now the channels that frames of `uavs` UAVs (leader included) write, and the
    /// metrics topics named, so that a live client can subscribe to them before the first
    /// frame (the file gets a channel only with its first message, as before); `uavs` 0
    /// declares the metrics only. Returns how many channels there are.
    pub fn declare(&mut self, uavs: u32, metrics: &[&str]) -> usize {
        let ctx = &self.context;
        for id in 0..uavs {
            self.states.channel(ctx, &format!("/uav/{id}/state"));
            if id > 0 {
                self.stations.channel(ctx, &format!("/follower/{id}/station"));
            }
        }
        if uavs > 0 {
            self.broadcast.channel(ctx, "/leader/broadcast");
            self.scene.channel(ctx, "/scene");
            self.tf.channel(ctx, "/tf");
            self.poses.channel(ctx, "/poses");
        }
        if uavs > 0 && self.d_safe_m.is_some() {
            self.separation.channel(ctx, "/flock/separation");
        }
        for m in metrics {
            self.metrics.channel(ctx, m);
        }
        [self.states.0.len(), self.stations.0.len(), self.broadcast.0.len(), self.scene.0.len(), self.tf.0.len()]
            .iter()
            .sum::<usize>()
            + self.poses.0.len()
            + self.separation.0.len()
            + self.metrics.0.len()
    }

    /// Serves the recording live (Foxglove's WebSocket protocol) on `o.addr`: a sink on the
    /// recording's own context, so every message written from now on goes to the clients too.
    /// Returns the address served (its port, when `o.addr` asks for port 0).
    #[cfg(feature = "live")]
    pub fn serve(&mut self, o: &LiveOptions) -> Result<std::net::SocketAddr, RecordError> {
        let l = live::Live::start(&self.context, o)
            .map_err(|message| RecordError::Live { addr: o.addr.to_string(), message })?;
        let addr = l.addr();
        self.live = Some(l);
        Ok(addr)
    }

    /// This build has no live view (recording's `live` feature).
    #[cfg(not(feature = "live"))]
    pub fn serve(&mut self, o: &LiveOptions) -> Result<std::net::SocketAddr, RecordError> {
        Err(RecordError::Live { addr: o.addr.to_string(), message: "this build has no live view".into() })
    }

    /// With a live view: waits up to `timeout` until its clients have made `subscriptions`
    /// subscriptions (e.g. one client to every [`declare`](Self::declare)d channel).
    /// Returns whether they did; without a live view, false at once.
    pub fn wait_for_viewers(&self, subscriptions: usize, timeout: std::time::Duration) -> bool {
        #[cfg(feature = "live")]
        if let Some(l) = &self.live {
            return l.wait_for_subscriptions(subscriptions as u64, timeout);
        }
        let _ = (subscriptions, timeout);
        false
    }

    /// Writes the summary and closes the file.
    pub fn finish(mut self) -> Result<RecordSummary, RecordError> {
        #[cfg(feature = "live")]
        let live = self.live.take().map(|l| l.stop());
        #[cfg(not(feature = "live"))]
        let live = None;
        if let Some(mcap) = self.mcap.take() {
            let mut w = mcap.close().map_err(|e| self.err(e))?;
            w.flush().map_err(|e| self.err(e))?;
        }
        self.check()?;
        Ok(RecordSummary { path: self.path.clone(), frames: self.frames, messages: self.counts.clone(), live })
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

    /// The SDK's MCAP sink only logs a failed write; the recorder still reports it.
    #[test]
    fn a_full_disk_is_an_error_not_a_short_file() {
        let cfg = RecordConfig { control_period_s: 1.0, d1_m: 40.0, d2_m: 65.0, d_safe_m: None };
        let path = Path::new("/dev/full");
        if !path.exists() {
            return;
        }
        let mut rec = Recorder::create(path, cfg).unwrap();
        let mut first_error = None;
        for step in 0..200 {
            if let Err(e) = rec.frame(&frame(step, 3)) {
                first_error = Some(e);
                break;
            }
        }
        let e = match first_error {
            Some(e) => e,
            None => rec.finish().expect_err("writing to /dev/full fails"),
        };
        assert!(e.to_string().contains("/dev/full"), "{e}");
    }

    /// Two live views cannot share an address: the second is a clear error at once.
    #[cfg(feature = "live")]
    #[test]
    fn a_live_address_that_is_taken_is_a_clear_error() {
        let dir = std::env::temp_dir().join(format!("recording-live-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let cfg = RecordConfig { control_period_s: 1.0, d1_m: 40.0, d2_m: 65.0, d_safe_m: None };
        let mut a = Recorder::create(&dir.join("a.mcap"), cfg).unwrap();
        let addr = a.serve(&LiveOptions { addr: "127.0.0.1:0".parse().unwrap(), backlog: 16 }).unwrap();
        assert_eq!(a.declare(3, &["/simulator/metrics"]), 3 + 2 + 1 + 3 + 1);
        let mut b = Recorder::create(&dir.join("b.mcap"), cfg).unwrap();
        let e = b.serve(&LiveOptions { addr, backlog: 16 }).unwrap_err().to_string();
        assert!(e.contains(&format!("--live {addr}")), "{e}");
        a.frame(&frame(0, 3)).unwrap();
        let s = a.finish().unwrap();
        assert_eq!(s.live.unwrap().connections, 0);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn an_unwritable_path_is_a_clear_error() {
        let cfg = RecordConfig { control_period_s: 1.0, d1_m: 40.0, d2_m: 65.0, d_safe_m: None };
        let e = Recorder::create(Path::new("/nonexistent-dir/x.mcap"), cfg).err().unwrap().to_string();
        assert!(e.contains("/nonexistent-dir/x.mcap"), "{e}");
    }
}
