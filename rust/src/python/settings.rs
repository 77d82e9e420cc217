//! The Rust defaults of every settings struct, handed to Python once so that each default
//! is written in one place (the `Default` impls); Python signatures read them at import.

use crate::equilibrium::SolverSettings;
use crate::kinematics::IkSettings;
use crate::morph::MorphSettings;
use pyo3::prelude::*;
use pyo3::types::PyDict;

fn solver_dict<'py>(py: Python<'py>, solver: &SolverSettings) -> PyResult<Bound<'py, PyDict>> {
    let out = PyDict::new(py);
    out.set_item("tol", solver.tol)?;
    out.set_item("max_iter", solver.max_iter)?;
    out.set_item("frame", solver.frame.as_str())?;
    out.set_item("dense_max_nodes", solver.dense_max_nodes)?;
    out.set_item("method", solver.method.as_str())?;
    Ok(out)
}

/// `{"solver": {...}, "ik": {...}, "morph": {...}}`: every settings default by field.
#[pyfunction]
fn default_settings(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let (ik, morph) = (IkSettings::default(), MorphSettings::default());
    let ik_dict = PyDict::new(py);
    ik_dict.set_item("tol", ik.tol)?;
    ik_dict.set_item("max_iter", ik.max_iter)?;
    ik_dict.set_item("min_rest_length", ik.min_rest_length)?;
    let morph_dict = PyDict::new(py);
    morph_dict.set_item("margin", morph.margin)?;
    morph_dict.set_item("max_iter", morph.max_iter)?;
    morph_dict.set_item("bounds", morph.bounds)?;
    let out = PyDict::new(py);
    out.set_item("solver", solver_dict(py, &SolverSettings::default())?)?;
    out.set_item("ik", ik_dict)?;
    out.set_item("morph", morph_dict)?;
    Ok(out)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(default_settings, m)?)
}
