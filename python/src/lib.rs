//! flock_rl's native module. `Batch` steps B worlds of N followers in one call, arrays in
//! and out, with the interpreter released; `Policy`, `save_policy` and `load_policy` read
//! and write flock's policy file through `nn`. The Gymnasium and PettingZoo classes
//! (python/flock_rl/) are thin wrappers over these: no model logic lives in Python.

mod batch;
mod config;
mod policy;

use pyo3::prelude::*;

#[pymodule]
#[pyo3(name = "_native")]
fn native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<batch::Batch>()?;
    m.add_class::<policy::Policy>()?;
    m.add_function(wrap_pyfunction!(policy::save_policy, m)?)?;
    m.add_function(wrap_pyfunction!(policy::load_policy, m)?)?;
    m.add_function(wrap_pyfunction!(config::config_toml, m)?)?;
    m.add("SPEC_INPUT_SCALE", nn::SPEC_INPUT_SCALE.to_vec())?;
    Ok(())
}
