//! A run's configuration from Python: a TOML file (and what it `extends`, as every flock
//! command reads it) with `section.key` overrides on top, validated by the simulator.

use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyString};
use simulator::SimConfig;
use std::path::PathBuf;

/// The configuration of `path` (or SPEC.md's defaults) with `overrides` laid over it.
/// Unknown keys, values of the wrong type and values out of range are `ValueError`s.
pub fn load(path: Option<PathBuf>, overrides: Option<&Bound<'_, PyDict>>) -> PyResult<SimConfig> {
    let mut table = match &path {
        Some(p) => {
            let mut t = simulator::config::read_layered_toml(p).map_err(|e| PyValueError::new_err(e.to_string()))?;
            // A whole run file's learner section belongs to the learner (as `flock rollout`).
            t.remove("learner");
            t
        }
        None => toml::Table::new(),
    };
    if let Some(d) = overrides {
        for (k, v) in d.iter() {
            let key: String = k.extract().map_err(|_| PyTypeError::new_err("config keys must be strings"))?;
            let (section, name) = key
                .split_once('.')
                .filter(|(s, n)| !s.is_empty() && !n.is_empty() && !n.contains('.'))
                .ok_or_else(|| {
                    PyValueError::new_err(format!(
                        "config key {key:?}: write it as section.key, e.g. \"mdp.action_bound_deg\""
                    ))
                })?;
            let value = to_toml(&key, &v)?;
            let entry = table.entry(section.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
            match entry {
                toml::Value::Table(t) => {
                    t.insert(name.to_string(), value);
                }
                _ => return Err(PyValueError::new_err(format!("config key {key:?}: {section} is not a section"))),
            }
        }
    }
    let text = toml::to_string(&table).map_err(|e| PyValueError::new_err(format!("config: {e}")))?;
    SimConfig::from_toml_str(&text).map_err(|e| {
        let origin = path.as_ref().map_or("config".to_string(), |p| p.display().to_string());
        PyValueError::new_err(format!("{origin}: {e}"))
    })
}

fn to_toml(key: &str, v: &Bound<'_, PyAny>) -> PyResult<toml::Value> {
    // bool before int: a Python bool is an int.
    if v.is_instance_of::<PyBool>() {
        Ok(toml::Value::Boolean(v.extract()?))
    } else if v.is_instance_of::<PyInt>() {
        let i: i64 = v
            .extract()
            .map_err(|_| PyValueError::new_err(format!("config key {key:?}: {v} does not fit in 64 bits")))?;
        Ok(toml::Value::Integer(i))
    } else if v.is_instance_of::<PyFloat>() {
        Ok(toml::Value::Float(v.extract()?))
    } else if v.is_instance_of::<PyString>() {
        Ok(toml::Value::String(v.extract()?))
    } else {
        Err(PyTypeError::new_err(format!(
            "config key {key:?}: a bool, int, float or str is needed, not {}",
            v.get_type().name()?
        )))
    }
}

/// The whole configuration (every key written out) of `path` with `overrides`, as TOML:
/// what an environment built from them flies.
#[pyfunction]
#[pyo3(signature = (path=None, overrides=None))]
pub fn config_toml(path: Option<PathBuf>, overrides: Option<&Bound<'_, PyDict>>) -> PyResult<String> {
    Ok(load(path, overrides)?.to_toml())
}
