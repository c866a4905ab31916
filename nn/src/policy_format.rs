//! The safetensors encoding of a [`PolicyFile`].
//!
//! Tensors (all F32, little-endian): `layers.{l}.weight` `[out, in]`, `layers.{l}.bias`
//! `[out]` (the `Mlp` layout, and in that order in the data section, so the data section
//! starts with the flat parameter buffer byte for byte), then `input_scale` `[inputs]`.
//! `__metadata__`: `format` = `flock-policy`, `format_version` = `1`, `sizes` (e.g.
//! `6,256,256,128,1`), `hidden_activation` and `output_activation`
//! (`relu`/`tanh`/`identity`), plus every user entry.
//!
//! Written by hand rather than with `safetensors::serialize`, whose metadata map is a
//! `HashMap`: its order, and so the file's bytes, would change from run to run. Read
//! with the `safetensors` crate.

use crate::{Activation, Mlp, MlpSpec, NnError, POLICY_FORMAT_NAME, POLICY_FORMAT_VERSION, PolicyFile};
use safetensors::tensor::{Dtype, SafeTensorError, SafeTensors};
use serde_json::{Map, Value, json};
use std::collections::BTreeMap;

const RESERVED: [&str; 5] = ["format", "format_version", "sizes", "hidden_activation", "output_activation"];
const INPUT_SCALE: &str = "input_scale";

pub(crate) fn check(p: &PolicyFile) -> Result<(), NnError> {
    if let Some(key) = RESERVED.iter().find(|k| p.metadata.contains_key(**k)) {
        return Err(NnError::ReservedMetadataKey(key.to_string()));
    }
    let spec = p.mlp.spec();
    if p.input_scale.len() != spec.inputs() {
        return Err(NnError::InputScaleLen { expected: spec.inputs(), found: p.input_scale.len() });
    }
    for t in spec.layout() {
        finite(&format!("tensor \"{}\"", t.name), &p.mlp.params()[t.offset..t.offset + t.len])?;
    }
    finite("tensor \"input_scale\"", &p.input_scale)
}

fn finite(what: &str, values: &[f32]) -> Result<(), NnError> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(NnError::NonFinite { what: what.to_string(), index, value: values[index] }),
        None => Ok(()),
    }
}

pub(crate) fn encode(p: &PolicyFile) -> Result<Vec<u8>, NnError> {
    check(p)?;
    let spec = p.mlp.spec();
    let mut meta: BTreeMap<String, String> = p.metadata.clone();
    meta.insert("format".into(), POLICY_FORMAT_NAME.into());
    meta.insert("format_version".into(), POLICY_FORMAT_VERSION.to_string());
    meta.insert("sizes".into(), spec.sizes_string());
    meta.insert("hidden_activation".into(), spec.hidden.name().into());
    meta.insert("output_activation".into(), spec.output.name().into());

    // Sorted keys, inserted in order, so the header is the same whatever map serde_json uses.
    let mut header: BTreeMap<String, Value> = BTreeMap::new();
    header.insert("__metadata__".into(), json!(meta));
    let mut data: Vec<u8> = Vec::with_capacity(4 * (p.mlp.params().len() + p.input_scale.len()));
    let mut add = |name: String, shape: Vec<usize>, values: &[f32]| {
        let start = data.len();
        data.extend(values.iter().flat_map(|v| v.to_le_bytes()));
        let entry = json!({"dtype": "F32", "shape": shape, "data_offsets": [start, data.len()]});
        header.insert(name, entry);
    };
    for t in spec.layout() {
        add(t.name, t.shape, &p.mlp.params()[t.offset..t.offset + t.len]);
    }
    add(INPUT_SCALE.into(), vec![p.input_scale.len()], &p.input_scale);

    let mut text = serde_json::to_string(&Value::Object(header.into_iter().collect::<Map<_, _>>()))
        .expect("a JSON value always serialises");
    // The safetensors convention: pad the header with spaces to a multiple of 8 bytes.
    let pad = (8 - text.len() % 8) % 8;
    text.extend(std::iter::repeat_n(' ', pad));
    let mut out = Vec::with_capacity(8 + text.len() + data.len());
    out.extend((text.len() as u64).to_le_bytes());
    out.extend(text.as_bytes());
    out.extend(data);
    Ok(out)
}

pub(crate) fn decode(bytes: &[u8]) -> Result<PolicyFile, NnError> {
    let (_, header) = SafeTensors::read_metadata(bytes).map_err(not_safetensors)?;
    let tensors = SafeTensors::deserialize(bytes).map_err(not_safetensors)?;
    let mut meta: BTreeMap<String, String> = header.metadata().clone().unwrap_or_default().into_iter().collect();
    let spec = read_spec(&mut meta)?;

    let mut expected: Vec<String> = vec![INPUT_SCALE.into()];
    let mut params = vec![0.0f32; spec.num_params()];
    for t in spec.layout() {
        let values = read_f32(&tensors, &t.name, &t.shape, &spec)?;
        finite(&format!("tensor \"{}\"", t.name), &values)?;
        params[t.offset..t.offset + t.len].copy_from_slice(&values);
        expected.push(t.name);
    }
    let input_scale = read_input_scale(&tensors, &spec)?;
    finite("tensor \"input_scale\"", &input_scale)?;
    if let Some(extra) = tensors.names().into_iter().find(|n| !expected.contains(n)) {
        return Err(NnError::UnexpectedTensor { name: extra.clone(), sizes: spec.sizes.clone() });
    }
    Ok(PolicyFile { mlp: Mlp::from_params(spec, params)?, input_scale, metadata: meta })
}

/// Checks the format entries and takes the reserved keys out of `meta`.
fn read_spec(meta: &mut BTreeMap<String, String>) -> Result<MlpSpec, NnError> {
    let mut take = |key: &str| meta.remove(key).ok_or_else(|| NnError::MissingMetadata { key: key.into() });
    let format = take("format")?;
    if format != POLICY_FORMAT_NAME {
        return Err(bad("format", format!("\"{POLICY_FORMAT_NAME}\""), format));
    }
    let version = take("format_version")?;
    if version != POLICY_FORMAT_VERSION.to_string() {
        return Err(bad("format_version", POLICY_FORMAT_VERSION.to_string(), version));
    }
    let sizes_text = take("sizes")?;
    let sizes: Vec<usize> = sizes_text
        .split(',')
        .map(|s| s.trim().parse::<usize>())
        .collect::<Result<_, _>>()
        .map_err(|_| bad("sizes", "comma-separated layer widths like \"6,256,1\"".into(), sizes_text.clone()))?;
    let mut activation = |key: &str| {
        let name = take(key)?;
        Activation::from_name(&name).ok_or_else(|| bad(key, "relu, tanh or identity".into(), name))
    };
    let spec = MlpSpec { sizes, hidden: activation("hidden_activation")?, output: activation("output_activation")? };
    spec.validate().map_err(|_| bad("sizes", "at least two widths, none zero".into(), sizes_text))?;
    Ok(spec)
}

fn bad(key: &str, expected: String, found: String) -> NnError {
    NnError::BadMetadata { key: key.into(), expected, found }
}

fn read_f32(tensors: &SafeTensors<'_>, name: &str, shape: &[usize], spec: &MlpSpec) -> Result<Vec<f32>, NnError> {
    let view = tensors.tensor(name).map_err(|_| NnError::MissingTensor {
        name: name.into(),
        expected: shape.to_vec(),
        sizes: spec.sizes.clone(),
    })?;
    if view.dtype() != Dtype::F32 {
        return Err(NnError::TensorDtype { name: name.into(), found: format!("{:?}", view.dtype()) });
    }
    if view.shape() != shape {
        return Err(NnError::TensorShape {
            name: name.into(),
            expected: shape.to_vec(),
            found: view.shape().to_vec(),
            sizes: spec.sizes.clone(),
        });
    }
    Ok(view.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect())
}

/// input_scale gets its own error when it is a vector of the wrong length.
fn read_input_scale(tensors: &SafeTensors<'_>, spec: &MlpSpec) -> Result<Vec<f32>, NnError> {
    match tensors.tensor(INPUT_SCALE) {
        Ok(view) if view.shape().len() == 1 && view.shape()[0] != spec.inputs() => {
            return Err(NnError::InputScaleLen { expected: spec.inputs(), found: view.shape()[0] });
        }
        _ => {}
    }
    read_f32(tensors, INPUT_SCALE, &[spec.inputs()], spec)
}

fn not_safetensors(e: SafeTensorError) -> NnError {
    let why = match e {
        SafeTensorError::HeaderTooSmall => "shorter than the 8-byte header length".into(),
        SafeTensorError::HeaderTooLarge => {
            "the header length field is implausibly large (garbage or another format)".into()
        }
        SafeTensorError::InvalidHeaderLength => {
            "the header length points past the end of the data (truncated, or another format)".into()
        }
        SafeTensorError::InvalidHeader => "the header is not UTF-8".into(),
        SafeTensorError::InvalidHeaderStart | SafeTensorError::InvalidHeaderDeserialization => {
            "the header is not a safetensors JSON header".into()
        }
        SafeTensorError::MetadataIncompleteBuffer => {
            "the tensor data does not end where the file ends (truncated body or trailing bytes)".into()
        }
        SafeTensorError::InvalidOffset(name) => format!("tensor \"{name}\" has invalid data offsets"),
        SafeTensorError::TensorInvalidInfo => "a tensor's byte range does not match its shape and dtype".into(),
        other => format!("{other:?}"),
    };
    NnError::NotSafetensors(why)
}
