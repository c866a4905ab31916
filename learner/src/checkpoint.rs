//! Checkpoints: everything a stopped run needs to resume where it stood (networks,
//! optimiser state, schedules and counters, replay buffers, RNG states), in one
//! safetensors file: arrays as tensors, scalars and settings in its metadata.

use crate::nets::Trained;
use rand_chacha::ChaCha8Rng;
use replay::{PrioritizedState, RingState, Transition};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

/// The `format` metadata of every flock checkpoint.
pub const CHECKPOINT_FORMAT: &str = "flock-checkpoint";
/// Version 2: the one learner core's named records (`learner.run`, `learner.counters`, a
/// section per feed). Version 1 is still read (`learner_core::legacy`).
pub const CHECKPOINT_VERSION: &str = "2";
const OLDER_VERSIONS_READ: [&str; 1] = ["1"];

/// Why a checkpoint cannot be read, written or used.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// The file cannot be read.
    #[error("cannot read checkpoint {path}")]
    Read {
        /// The checkpoint file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file cannot be written.
    #[error("cannot write checkpoint {path}")]
    Write {
        /// The checkpoint file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Not a safetensors file of [`CHECKPOINT_FORMAT`], or of a version this build does not read.
    #[error("not a flock checkpoint: {0}")]
    Format(String),
    /// An entry this method or feed needs is not there (its name).
    #[error("checkpoint lacks {0}")]
    Missing(String),
    /// An entry that is there but cannot be used.
    #[error("checkpoint entry {name}: {message}")]
    Invalid {
        /// The entry (array or metadata key).
        name: String,
        /// What is wrong with it.
        message: String,
    },
}

impl CheckpointError {
    /// Entry `name` is there but cannot be used, for `why`.
    pub fn invalid(name: &str, why: impl std::fmt::Display) -> CheckpointError {
        CheckpointError::Invalid { name: name.into(), message: why.to_string() }
    }
}

enum Array {
    F32(Vec<f32>),
    F64(Vec<f64>),
    U64(Vec<u64>),
}

/// A checkpoint being written or read.
#[derive(Default)]
pub struct Checkpoint {
    arrays: BTreeMap<String, Array>,
    meta: BTreeMap<String, String>,
}

fn bytes_of<T: Copy, const N: usize>(v: &[T], to: impl Fn(T) -> [u8; N]) -> Vec<u8> {
    v.iter().flat_map(|x| to(*x)).collect()
}

impl Checkpoint {
    /// An empty checkpoint, to fill with the `put_*` methods.
    pub fn new() -> Self {
        Self::default()
    }

    /// Stores an f32 array under `name` (replacing any of that name).
    pub fn put_f32(&mut self, name: &str, v: &[f32]) {
        self.arrays.insert(name.into(), Array::F32(v.to_vec()));
    }
    /// Stores an f64 array under `name`.
    pub fn put_f64(&mut self, name: &str, v: &[f64]) {
        self.arrays.insert(name.into(), Array::F64(v.to_vec()));
    }
    /// Stores a u64 array under `name`.
    pub fn put_u64(&mut self, name: &str, v: &[u64]) {
        self.arrays.insert(name.into(), Array::U64(v.to_vec()));
    }
    /// Stores a metadata string under `name`.
    pub fn put_meta(&mut self, name: &str, value: impl ToString) {
        self.meta.insert(name.into(), value.to_string());
    }

    /// Array `name`: missing or of another dtype is an error.
    pub fn f32(&self, name: &str) -> Result<&[f32], CheckpointError> {
        match self.arrays.get(name) {
            Some(Array::F32(v)) => Ok(v),
            Some(_) => Err(CheckpointError::Invalid { name: name.into(), message: "expected F32".into() }),
            None => Err(CheckpointError::Missing(name.into())),
        }
    }
    /// Array `name`, as f64.
    pub fn f64(&self, name: &str) -> Result<&[f64], CheckpointError> {
        match self.arrays.get(name) {
            Some(Array::F64(v)) => Ok(v),
            Some(_) => Err(CheckpointError::Invalid { name: name.into(), message: "expected F64".into() }),
            None => Err(CheckpointError::Missing(name.into())),
        }
    }
    /// Array `name`, as u64.
    pub fn u64(&self, name: &str) -> Result<&[u64], CheckpointError> {
        match self.arrays.get(name) {
            Some(Array::U64(v)) => Ok(v),
            Some(_) => Err(CheckpointError::Invalid { name: name.into(), message: "expected U64".into() }),
            None => Err(CheckpointError::Missing(name.into())),
        }
    }
    /// Metadata `name`.
    pub fn meta(&self, name: &str) -> Result<&str, CheckpointError> {
        self.meta.get(name).map(String::as_str).ok_or_else(|| CheckpointError::Missing(format!("metadata {name}")))
    }
    /// Whether array `name` is stored.
    pub fn has_array(&self, name: &str) -> bool {
        self.arrays.contains_key(name)
    }

    /// Whether metadata `name` is stored.
    pub fn has_meta(&self, name: &str) -> bool {
        self.meta.contains_key(name)
    }

    /// A record stored as JSON in the metadata (named fields, not positions).
    pub fn put_json<T: serde::Serialize>(&mut self, name: &str, record: &T) {
        self.put_meta(name, serde_json::to_string(record).expect("checkpoint records serialise"));
    }

    /// A record stored by [`Checkpoint::put_json`].
    pub fn json<T: for<'de> serde::Deserialize<'de>>(&self, name: &str) -> Result<T, CheckpointError> {
        serde_json::from_str(self.meta(name)?).map_err(|e| CheckpointError::invalid(name, e))
    }

    /// A metadata value parsed as `T`.
    pub fn meta_parse<T: std::str::FromStr>(&self, name: &str) -> Result<T, CheckpointError> {
        self.meta(name)?
            .parse()
            .map_err(|_| CheckpointError::Invalid { name: name.into(), message: "cannot parse".into() })
    }
    /// One u64 scalar stored as a one-element array.
    pub fn scalar_u64(&self, name: &str) -> Result<u64, CheckpointError> {
        match self.u64(name)? {
            [v] => Ok(*v),
            _ => Err(CheckpointError::Invalid { name: name.into(), message: "expected one value".into() }),
        }
    }

    /// A network with its Adam state, under `prefix`.
    pub fn put_trained(&mut self, prefix: &str, t: &Trained) {
        self.put_f32(&format!("{prefix}.params"), t.net.params());
        self.put_f32(&format!("{prefix}.adam_m"), &t.adam.m);
        self.put_f32(&format!("{prefix}.adam_v"), &t.adam.v);
        self.put_u64(&format!("{prefix}.adam_t"), &[t.adam.t]);
    }

    /// Restores a network stored by `put_trained` into `t` (same architecture).
    pub fn load_trained(&self, prefix: &str, t: &mut Trained) -> Result<(), CheckpointError> {
        let n = t.net.params().len();
        let get = |suffix: &str| -> Result<&[f32], CheckpointError> {
            let name = format!("{prefix}.{suffix}");
            let v = self.f32(&name)?;
            if v.len() != n {
                return Err(CheckpointError::Invalid {
                    name,
                    message: format!("{} values, the network has {n} parameters", v.len()),
                });
            }
            Ok(v)
        };
        t.net.params_mut().copy_from_slice(get("params")?);
        t.adam.m.copy_from_slice(get("adam_m")?);
        t.adam.v.copy_from_slice(get("adam_v")?);
        t.adam.t = self.scalar_u64(&format!("{prefix}.adam_t"))?;
        Ok(())
    }

    /// A ChaCha8 generator's seed, stream and position.
    pub fn put_rng(&mut self, name: &str, rng: &ChaCha8Rng) {
        let seed = rng.get_seed();
        let mut v: Vec<u64> = seed.chunks_exact(8).map(|c| u64::from_le_bytes(c.try_into().unwrap())).collect();
        v.push(rng.get_stream());
        let pos = rng.get_word_pos();
        v.push(pos as u64);
        v.push((pos >> 64) as u64);
        self.put_u64(name, &v);
    }

    /// The generator stored by [`Checkpoint::put_rng`], at the position it had.
    pub fn rng(&self, name: &str) -> Result<ChaCha8Rng, CheckpointError> {
        use rand::SeedableRng;
        let v = self.u64(name)?;
        if v.len() != 7 {
            return Err(CheckpointError::Invalid { name: name.into(), message: "expected 7 words".into() });
        }
        let mut seed = [0u8; 32];
        for (i, w) in v[..4].iter().enumerate() {
            seed[8 * i..8 * i + 8].copy_from_slice(&w.to_le_bytes());
        }
        let mut rng = ChaCha8Rng::from_seed(seed);
        rng.set_stream(v[4]);
        rng.set_word_pos(v[5] as u128 | ((v[6] as u128) << 64));
        Ok(rng)
    }

    /// A ring of transitions: `2 w + 2` f32 per transition (z, action, reward, z'; 14 for
    /// SPEC.md's w = 6, the rows of every older checkpoint), its width w and the next slot.
    pub fn put_ring(&mut self, prefix: &str, r: &RingState) {
        self.put_f32(&format!("{prefix}.transitions"), &r.rows);
        self.put_u64(&format!("{prefix}.width"), &[r.width as u64]);
        self.put_u64(&format!("{prefix}.next"), &[r.next as u64]);
    }

    /// A ring stored by [`Checkpoint::put_ring`], for a run whose observations are `width`
    /// wide (a ring stored without its width is of SPEC.md's 6).
    pub fn ring(&self, prefix: &str, width: usize) -> Result<RingState, CheckpointError> {
        let width_name = format!("{prefix}.width");
        let stored = if self.has_array(&width_name) { self.scalar_u64(&width_name)? as usize } else { 6 };
        if stored != width {
            return Err(CheckpointError::Invalid {
                name: width_name,
                message: format!("transitions of width {stored}, this run's observations are {width} wide"),
            });
        }
        let name = format!("{prefix}.transitions");
        let rows = self.f32(&name)?;
        let row_len = Transition::row_len(width);
        if !rows.len().is_multiple_of(row_len) {
            return Err(CheckpointError::Invalid {
                name,
                message: format!("length is not a multiple of {row_len} (width {width})"),
            });
        }
        Ok(RingState { width, rows: rows.to_vec(), next: self.scalar_u64(&format!("{prefix}.next"))? as usize })
    }

    /// A prioritised buffer: its ring, the raw priority of every stored slot, the max seen.
    pub fn put_prioritized(&mut self, prefix: &str, p: &PrioritizedState) {
        self.put_ring(prefix, &p.ring);
        self.put_f64(&format!("{prefix}.priorities"), &p.priorities);
        self.put_f64(&format!("{prefix}.max_priority"), &[p.max_priority]);
    }

    /// A prioritised buffer stored by [`Checkpoint::put_prioritized`], for observations of
    /// `width` values (as [`Checkpoint::ring`]).
    pub fn prioritized(&self, prefix: &str, width: usize) -> Result<PrioritizedState, CheckpointError> {
        let max = format!("{prefix}.max_priority");
        let max_priority = match self.f64(&max)? {
            [m] => *m,
            _ => return Err(CheckpointError::Invalid { name: max, message: "expected one value".into() }),
        };
        Ok(PrioritizedState {
            ring: self.ring(prefix, width)?,
            priorities: self.f64(&format!("{prefix}.priorities"))?.to_vec(),
            max_priority,
        })
    }

    /// The safetensors file's bytes, with the format and its version in the metadata.
    pub fn to_bytes(&self) -> Result<Vec<u8>, CheckpointError> {
        let encoded: Vec<(String, Dtype, Vec<u8>, usize)> = self
            .arrays
            .iter()
            .map(|(k, a)| match a {
                Array::F32(v) => (k.clone(), Dtype::F32, bytes_of(v, f32::to_le_bytes), v.len()),
                Array::F64(v) => (k.clone(), Dtype::F64, bytes_of(v, f64::to_le_bytes), v.len()),
                Array::U64(v) => (k.clone(), Dtype::U64, bytes_of(v, u64::to_le_bytes), v.len()),
            })
            .collect();
        let views = encoded
            .iter()
            .map(|(k, d, b, n)| {
                TensorView::new(*d, vec![*n], b)
                    .map(|v| (k.clone(), v))
                    .map_err(|e| CheckpointError::Format(format!("{k}: {e}")))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let mut meta: HashMap<String, String> = self.meta.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
        meta.insert("format".into(), CHECKPOINT_FORMAT.into());
        meta.insert("format_version".into(), CHECKPOINT_VERSION.into());
        safetensors::serialize(views, &Some(meta)).map_err(|e| CheckpointError::Format(e.to_string()))
    }

    /// Reads a checkpoint of this format, of version [`CHECKPOINT_VERSION`] or an older one it
    /// still reads.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, CheckpointError> {
        let st = SafeTensors::deserialize(bytes).map_err(|e| CheckpointError::Format(format!("{e:?}")))?;
        let (_, header) = SafeTensors::read_metadata(bytes).map_err(|e| CheckpointError::Format(format!("{e:?}")))?;
        let meta: BTreeMap<String, String> = header.metadata().clone().unwrap_or_default().into_iter().collect();
        match (meta.get("format").map(String::as_str), meta.get("format_version").map(String::as_str)) {
            (Some(CHECKPOINT_FORMAT), Some(v)) if v == CHECKPOINT_VERSION || OLDER_VERSIONS_READ.contains(&v) => {}
            (Some(CHECKPOINT_FORMAT), v) => {
                return Err(CheckpointError::Format(format!(
                    "format version {v:?}, this build reads version {CHECKPOINT_VERSION}"
                )));
            }
            (f, _) => return Err(CheckpointError::Format(format!("format {f:?}, expected {CHECKPOINT_FORMAT}"))),
        }
        let mut arrays = BTreeMap::new();
        for (name, view) in st.tensors() {
            let d = view.data();
            let a = match view.dtype() {
                Dtype::F32 => {
                    Array::F32(d.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect())
                }
                Dtype::F64 => {
                    Array::F64(d.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect())
                }
                Dtype::U64 => {
                    Array::U64(d.chunks_exact(8).map(|c| u64::from_le_bytes(c.try_into().unwrap())).collect())
                }
                other => {
                    return Err(CheckpointError::Invalid { name, message: format!("unexpected dtype {other:?}") });
                }
            };
            arrays.insert(name, a);
        }
        Ok(Checkpoint { arrays, meta })
    }

    /// Writes atomically: a temporary file beside `path`, then a rename.
    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        let bytes = self.to_bytes()?;
        let tmp = path.with_extension("tmp");
        let werr = |source| CheckpointError::Write { path: path.display().to_string(), source };
        std::fs::write(&tmp, &bytes).map_err(werr)?;
        std::fs::rename(&tmp, path).map_err(werr)
    }

    /// Reads the file at `path` (see [`Checkpoint::from_bytes`]).
    pub fn load(path: &Path) -> Result<Self, CheckpointError> {
        let bytes =
            std::fs::read(path).map_err(|source| CheckpointError::Read { path: path.display().to_string(), source })?;
        Self::from_bytes(&bytes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::method::{MethodKind, build};
    use crate::{LearnerConfig, Schedule};

    /// Width 6 stores today's rows, 14 f32 (z, action, reward, z') each, and a ring
    /// written before rings recorded their width (none stored) loads as width 6.
    #[test]
    fn width_6_rows_are_the_format_of_older_checkpoints() {
        let cfg = LearnerConfig { capacity: 200, ..Default::default() };
        let s = Schedule::at(&cfg, 0, 0);
        let rows: Vec<[f32; 14]> = (0..50)
            .map(|i| {
                let f = i as f32;
                [f, 1.0 + f, 0.1, -0.2, 0.3, 0.01 * f, (0.3 * f).sin(), -f, 2.0 + f, 3.0, 0.2, -0.1, 0.0, 0.5]
            })
            .collect();
        for kind in [MethodKind::Cacer, MethodKind::CacerP, MethodKind::CacerDp, MethodKind::Ddpg] {
            let mut m = build(kind, &cfg, 0.95, 2, 6).unwrap();
            for r in &rows {
                m.insert(Transition { z: &r[..6], action: r[6], reward: r[7], z_next: &r[8..] }, &s);
            }
            for _ in 0..5 {
                m.update(&s);
            }
            let mut ck = Checkpoint::new();
            m.save(&mut ck);
            let ring = if kind == MethodKind::CacerDp { "d2" } else { "buffer" };
            assert_eq!(ck.f32(&format!("{ring}.transitions")).unwrap(), rows.concat(), "{kind}");
            for prefix in ["buffer", "d1", "d2"] {
                ck.arrays.remove(&format!("{prefix}.width"));
            }
            let old = Checkpoint::from_bytes(&ck.to_bytes().unwrap()).unwrap();
            let mut back = build(kind, &cfg, 0.95, 2, 6).unwrap();
            back.load(&old).unwrap();
            for _ in 0..5 {
                assert_eq!(back.update(&s), m.update(&s), "{kind}");
            }
            assert_eq!(back.actor().params(), m.actor().params(), "{kind}");
            // A run of another width refuses them, naming both.
            let e = build(kind, &cfg, 0.95, 2, 26).unwrap().load(&old).err().unwrap().to_string();
            assert!(e.contains("width 6") && e.contains("26 wide"), "{kind}: {e}");
        }
    }
}
