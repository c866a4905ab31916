//! The trained actor as a file: an [`Mlp`], the input normalisation it was trained
//! with, and free-form metadata, stored as safetensors (see `policy_format.rs`).

use crate::{Mlp, MlpSpec, NnError, Workspace};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Bumped whenever the file's meaning changes; loading any other version fails.
pub const POLICY_FORMAT_VERSION: u32 = 1;

/// The value of the `format` metadata entry.
pub const POLICY_FORMAT_NAME: &str = "flock-policy";

/// A deployable actor.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyFile {
    /// The actor (tanh output).
    pub mlp: Mlp,
    /// `z_normalised[i] = z[i] * input_scale[i]`, one entry per network input.
    pub input_scale: Vec<f32>,
    /// Method, seed, episodes, settings...: anything but the reserved format keys.
    pub metadata: BTreeMap<String, String>,
}

/// SPEC.md's normalisation of z = (z1..z6): metres divided by 100, radians by pi.
pub const SPEC_INPUT_SCALE: [f32; 6] = {
    const A: f32 = 1.0 / std::f32::consts::PI;
    [0.01, 0.01, A, A, A, A]
};

/// [`SPEC_INPUT_SCALE`] as a policy file holds it.
pub fn spec_input_scale() -> Vec<f32> {
    SPEC_INPUT_SCALE.to_vec()
}

impl PolicyFile {
    /// Checks that the file could be loaded back: scale length, finite values, no
    /// reserved metadata keys.
    pub fn validate(&self) -> Result<(), NnError> {
        crate::policy_format::check(self)
    }

    /// The encoded file. The bytes are deterministic: the same policy always gives
    /// the same file.
    pub fn to_bytes(&self) -> Result<Vec<u8>, NnError> {
        crate::policy_format::encode(self)
    }

    pub fn from_bytes(bytes: &[u8]) -> Result<PolicyFile, NnError> {
        crate::policy_format::decode(bytes)
    }

    /// Writes `path.tmp`, syncs it, then renames it over `path`, so a reader sees the
    /// old file or the new one, never a half-written one.
    pub fn save(&self, path: &Path) -> Result<(), NnError> {
        let bytes = self.to_bytes()?;
        let mut tmp = path.as_os_str().to_owned();
        tmp.push(".tmp");
        let tmp = PathBuf::from(tmp);
        let written = std::fs::File::create(&tmp)
            .and_then(|mut f| f.write_all(&bytes).and_then(|()| f.sync_all()))
            .map_err(|e| io_error("writing", &tmp, e));
        let renamed = written.and_then(|()| std::fs::rename(&tmp, path).map_err(|e| io_error("renaming", &tmp, e)));
        if renamed.is_err() {
            let _ = std::fs::remove_file(&tmp);
        }
        renamed?;
        // Make the rename itself durable; not all filesystems allow syncing a directory.
        let dir = path.parent().filter(|d| !d.as_os_str().is_empty());
        if let Some(d) = dir.and_then(|d| std::fs::File::open(d).ok()) {
            let _ = d.sync_all();
        }
        Ok(())
    }

    pub fn load(path: &Path) -> Result<PolicyFile, NnError> {
        let bytes = std::fs::read(path).map_err(|e| io_error("reading", path, e))?;
        Self::from_bytes(&bytes)
    }

    /// Fails unless the actor has exactly the architecture `spec`.
    pub fn expect_spec(&self, spec: &MlpSpec) -> Result<(), NnError> {
        if self.mlp.spec() == spec {
            Ok(())
        } else {
            Err(NnError::ArchitectureMismatch { expected: spec.describe(), found: self.mlp.spec().describe() })
        }
    }

    /// Actor output in [-1, 1] for one raw (un-normalised) observation. The product
    /// `z[i] * input_scale[i]` is taken in f64, then rounded to f32 (as numpy does for
    /// a float64 z times a float32 scale followed by `.astype(np.float32)`).
    pub fn act(&self, z: &[f64], ws: &mut Workspace) -> f32 {
        let spec = self.mlp.spec();
        assert_eq!(z.len(), spec.inputs(), "act: observation length");
        assert_eq!(spec.outputs(), 1, "act: the actor must have one output");
        let mut input = std::mem::take(&mut ws.input);
        input.clear();
        input.extend(z.iter().zip(&self.input_scale).map(|(&z, &s)| (z * f64::from(s)) as f32));
        let a = self.mlp.forward(&input, 1, ws)[0];
        ws.input = input;
        a
    }
}

fn io_error(action: &'static str, path: &Path, source: std::io::Error) -> NnError {
    NnError::Io { action, path: path.to_path_buf(), source }
}
