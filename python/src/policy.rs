//! flock's policy file from Python: fly one (`Policy.act`, the same forward pass as
//! `flock eval`), write one from any actor's weights (`save_policy`), read one back as numpy
//! (`load_policy`). The encoding is `nn`'s; nothing of it is written again here.

use nn::{Activation, Mlp, MlpSpec, PolicyFile, Workspace};
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;

fn nn_error(e: nn::NnError) -> PyErr {
    match e {
        nn::NnError::Io { .. } => PyOSError::new_err(e.to_string()),
        _ => PyValueError::new_err(e.to_string()),
    }
}

/// A loaded policy file's actor.
#[pyclass(module = "flock_rl._native")]
pub struct Policy {
    file: Arc<PolicyFile>,
    ws: Workspace,
}

#[pymethods]
impl Policy {
    #[new]
    fn new(path: PathBuf) -> PyResult<Policy> {
        let file = PolicyFile::load(&path).map_err(nn_error)?;
        if file.mlp.spec().outputs() != 1 {
            return Err(PyValueError::new_err(format!("{}: an actor has one output", path.display())));
        }
        Ok(Policy { file: Arc::new(file), ws: Workspace::new() })
    }

    /// Values per observation the actor reads.
    #[getter]
    fn inputs(&self) -> usize {
        self.file.mlp.spec().inputs()
    }

    /// The actions in [-1, 1] (float32) for raw observations (M, inputs), as flock's
    /// follower computes them: Act(z * input_scale), clamped to the action space.
    fn act<'py>(&mut self, py: Python<'py>, obs: PyReadonlyArray2<'py, f64>) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let k = self.inputs();
        if obs.shape()[1] != k {
            return Err(PyValueError::new_err(format!(
                "observations of shape {:?}: this actor reads {k} values each",
                obs.shape()
            )));
        }
        let view = obs.as_array();
        let mut out = Vec::with_capacity(view.nrows());
        let mut z = vec![0.0; k];
        for row in view.rows() {
            z.iter_mut().zip(row.iter()).for_each(|(d, s)| *d = *s);
            if z.iter().any(|v| !v.is_finite()) {
                return Err(PyValueError::new_err("an observation holds NaN or infinity"));
            }
            out.push(self.file.act(&z, &mut self.ws).clamp(-1.0, 1.0));
        }
        Ok(PyArray1::from_vec(py, out))
    }

    /// The metadata entries of the file.
    fn metadata(&self) -> BTreeMap<String, String> {
        self.file.metadata.clone()
    }
}

fn activation(name: &str) -> PyResult<Activation> {
    Activation::from_name(name)
        .ok_or_else(|| PyValueError::new_err(format!("activation {name:?}: relu, tanh or identity")))
}

/// Writes a policy file: layer l computes `act(weights[l] @ x + biases[l])`, weights
/// (out, in) float32, every hidden layer with `hidden`, the last with `output` ("tanh" for
/// a bounded actor; "identity" is clamped to [-1, 1] when flown). `input_scale` multiplies
/// the raw observation first (SPEC.md's by default).
#[pyfunction]
#[pyo3(signature = (path, weights, biases, hidden="relu", output="tanh", input_scale=None, metadata=None))]
#[allow(clippy::too_many_arguments)]
pub fn save_policy(
    path: PathBuf,
    weights: Vec<PyReadonlyArray2<'_, f32>>,
    biases: Vec<PyReadonlyArray1<'_, f32>>,
    hidden: &str,
    output: &str,
    input_scale: Option<PyReadonlyArray1<'_, f32>>,
    metadata: Option<&Bound<'_, PyDict>>,
) -> PyResult<()> {
    if weights.is_empty() || weights.len() != biases.len() {
        return Err(PyValueError::new_err(format!(
            "{} weight matrices and {} bias vectors: one of each per layer, at least one layer",
            weights.len(),
            biases.len()
        )));
    }
    let mut sizes = vec![weights[0].shape()[1]];
    let mut params = Vec::new();
    for (l, (w, b)) in weights.iter().zip(&biases).enumerate() {
        let (out, inp) = (w.shape()[0], w.shape()[1]);
        if inp != *sizes.last().expect("sizes starts with the inputs") {
            return Err(PyValueError::new_err(format!(
                "layer {l}: weights of shape ({out}, {inp}) after a layer of {} outputs",
                sizes.last().unwrap()
            )));
        }
        if b.shape()[0] != out {
            return Err(PyValueError::new_err(format!("layer {l}: {} biases for {out} outputs", b.shape()[0])));
        }
        // The Mlp layout: weight [out, in] row-major, then bias (nn/src/spec.rs).
        params.extend(w.as_array().iter().copied());
        params.extend(b.as_array().iter().copied());
        sizes.push(out);
    }
    let spec = MlpSpec { sizes, hidden: activation(hidden)?, output: activation(output)? };
    spec.validate().map_err(nn_error)?;
    let inputs = spec.inputs();
    let input_scale = match input_scale {
        Some(s) => s.as_array().to_vec(),
        None if inputs == 6 => nn::spec_input_scale(),
        None => return Err(PyValueError::new_err(format!("{inputs} inputs: give input_scale (SPEC.md's is for 6)"))),
    };
    let mut meta = BTreeMap::new();
    if let Some(d) = metadata {
        for (k, v) in d.iter() {
            meta.insert(k.extract::<String>()?, v.str()?.to_string());
        }
    }
    let mlp = Mlp::from_params(spec, params).map_err(nn_error)?;
    let file = PolicyFile { mlp, input_scale, metadata: meta };
    file.save(&path).map_err(nn_error)
}

/// Reads a policy file as numpy: a dict of `weights` and `biases` (lists, one array per
/// layer), `hidden`, `output`, `sizes`, `input_scale` and `metadata`.
#[pyfunction]
pub fn load_policy<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let file = PolicyFile::load(&path).map_err(nn_error)?;
    let spec = file.mlp.spec();
    let d = PyDict::new(py);
    let (mut weights, mut biases) = (Vec::new(), Vec::new());
    for t in spec.layout() {
        let values = file.mlp.params()[t.offset..t.offset + t.len].to_vec();
        let a = PyArray1::from_vec(py, values).reshape(t.shape.clone())?.into_any();
        if t.name.ends_with(".weight") { weights.push(a) } else { biases.push(a) }
    }
    d.set_item("weights", weights)?;
    d.set_item("biases", biases)?;
    d.set_item("hidden", spec.hidden.name())?;
    d.set_item("output", spec.output.name())?;
    d.set_item("sizes", spec.sizes.clone())?;
    d.set_item("input_scale", PyArray1::from_vec(py, file.input_scale.clone()))?;
    d.set_item("metadata", file.metadata.clone())?;
    Ok(d)
}
