//! Binding of the narrowest passable gap: conversion and errors only.

use super::equilibrium::flat;
use super::morph::{interruptible_morph, morph_settings};
use super::structure::PyStructure;
use super::{array, thread_count};
use crate::error::InputError;
use crate::geometry::unit_directions;
use crate::reachable::{narrowest_reachable_batch, MAX_ROUNDS};
use numpy::{PyArray1, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// Narrowest certified width along each of B directions from (B, K, m) starts.
#[pyfunction]
#[pyo3(signature = (structure, directions, starts, margin, max_iter, bounds, threads))]
#[allow(clippy::too_many_arguments)]
fn narrowest_reachable<'py>(
    py: Python<'py>,
    structure: &PyStructure,
    directions: PyReadonlyArrayDyn<'_, f64>,
    starts: PyReadonlyArrayDyn<'_, f64>,
    margin: f64,
    max_iter: usize,
    bounds: Option<(f64, f64)>,
    threads: Option<usize>,
) -> PyResult<Bound<'py, PyDict>> {
    let s = &structure.inner;
    let a = unit_directions("directions", flat("directions", &directions)?)?;
    let count = a.len() / 3;
    let starts = flat("starts", &starts)?;
    if count == 0 {
        return Err(InputError::new("directions", "needs at least one direction").into());
    }
    if !starts.is_empty() {
        s.check_rest_lengths("starts", starts)?;
    }
    if starts.len() % (count * s.num_members()) != 0 {
        return Err(InputError::new(
            "starts",
            format!("must have shape ({count}, K, {})", s.num_members()),
        )
        .into());
    }
    let settings = morph_settings(s, margin, max_iter, bounds)?;
    let threads = thread_count(threads)?;
    let per = starts.len() / (count * s.num_members()) + 1;
    let effort = count
        .saturating_mul(per)
        .saturating_mul(MAX_ROUNDS * 1000 * max_iter.max(1));
    let out = interruptible_morph(py, effort.saturating_mul(s.dof()), &settings, |settings| {
        narrowest_reachable_batch(s, &a, starts, settings, threads)
    })?;
    let (m, n) = (s.num_members(), s.num_nodes());
    let nominal = (s.rest_lengths(), s.nominal_positions().to_vec());
    let dict = PyDict::new(py);
    let pick = |f: &dyn Fn(&crate::morph::MorphOutcome) -> Vec<f64>, none: &Vec<f64>| {
        out.iter()
            .flat_map(|o| o.as_ref().map_or(none.clone(), |(o, _)| f(o)))
            .collect::<Vec<f64>>()
    };
    dict.set_item(
        "rest_lengths",
        array(
            py,
            pick(&|o| o.rest_lengths.clone(), &nominal.0),
            &[count, m],
        )?,
    )?;
    dict.set_item(
        "positions",
        array(
            py,
            pick(&|o| o.positions.clone(), &nominal.1),
            &[count, n, 3],
        )?,
    )?;
    let width = out
        .iter()
        .map(|o| o.as_ref().map_or(f64::NAN, |(o, _)| o.measure));
    dict.set_item("width", PyArray1::from_iter(py, width))?;
    let start = out
        .iter()
        .map(|o| o.as_ref().map_or(-1, |(_, k)| *k as i64));
    dict.set_item("start", PyArray1::from_iter(py, start))?;
    let paths = out
        .iter()
        .map(|o| {
            let path = o
                .as_ref()
                .map_or(nominal.0.clone(), |(o, _)| o.path.clone());
            let steps = path.len() / m;
            array(py, path, &[steps, m])
        })
        .collect::<PyResult<Vec<_>>>()?;
    dict.set_item("path", paths)?;
    Ok(dict)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(narrowest_reachable, m)?)
}
