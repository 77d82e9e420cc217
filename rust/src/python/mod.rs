//! pyo3 bindings: conversion and errors only, no logic. Compiled as `tensegrity_rs._core`.

mod equilibrium;
mod geometry;
mod kinematics;
mod morph;
mod structure;

use crate::error::InputError;
use numpy::{PyArray1, PyArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

pyo3::create_exception!(
    _core,
    TensegrityInputError,
    PyValueError,
    "Bad input: the message names the argument and what is wrong with it."
);

impl From<InputError> for PyErr {
    fn from(e: InputError) -> PyErr {
        TensegrityInputError::new_err(e.to_string())
    }
}

/// `threads=None` means all cores; zero is an error.
pub(crate) fn thread_count(threads: Option<usize>) -> Result<usize, InputError> {
    match threads {
        None => Ok(crate::batch::default_threads()),
        Some(0) => Err(InputError::new(
            "threads",
            "must be at least 1 (or None for all cores)",
        )),
        Some(t) => Ok(t),
    }
}

/// A flat vector as a numpy array of the given shape.
pub(crate) fn array<'py>(
    py: Python<'py>,
    values: Vec<f64>,
    shape: &[usize],
) -> PyResult<Bound<'py, PyAny>> {
    Ok(PyArray1::from_vec(py, values).reshape(shape)?.into_any())
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add(
        "TensegrityInputError",
        m.py().get_type::<TensegrityInputError>(),
    )?;
    structure::register(m)?;
    equilibrium::register(m)?;
    kinematics::register(m)?;
    morph::register(m)?;
    geometry::register(m)?;
    Ok(())
}
