//! Bindings for opening geometry and fitting: conversion and errors only.

use super::convert::Wrap;
use super::equilibrium::flat;
use super::structure::PyStructure;
use super::{array, interruptible, thread_count};
use crate::batch::try_map_batch;
use crate::error::{check_finite, check_len, InputError};
use crate::fitting::{self, Criterion};
use crate::geometry::{self, unit_directions};
use numpy::{PyArray1, PyReadonlyArray1, PyReadonlyArrayDyn};
use pyo3::prelude::*;

/// Positions of `B` configurations of `num_nodes` nodes (flat), checked finite; returns B.
fn configurations(name: &str, x: &[f64], num_nodes: usize) -> Result<usize, InputError> {
    if num_nodes == 0 {
        return Err(InputError::new(name, "needs at least one node"));
    }
    let count = check_len(name, x, 3 * num_nodes, &format!("{num_nodes} nodes x 3"))?;
    check_finite(name, x)?;
    Ok(count)
}

/// Usable flags for a pool of `count` (all usable when None).
fn usable_flags(
    usable: Option<PyReadonlyArray1<'_, bool>>,
    count: usize,
) -> Result<Vec<bool>, InputError> {
    match usable {
        None => Ok(vec![true; count]),
        Some(u) => {
            let flags = u
                .as_slice()
                .map_err(|_| InputError::new("usable", "must be a contiguous 1-D bool array"))?;
            if flags.len() != count {
                return Err(InputError::new(
                    "usable",
                    format!("has {} flags for a pool of {count}", flags.len()),
                ));
            }
            Ok(flags.to_vec())
        }
    }
}

/// Smallest distance between two rods' axes of each of B configurations: (B,).
#[pyfunction]
#[pyo3(signature = (structure, positions, threads))]
fn min_rod_distance<'py>(
    py: Python<'py>,
    structure: &PyStructure,
    positions: PyReadonlyArrayDyn<'_, f64>,
    threads: Option<usize>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let s = &structure.inner;
    let x = flat("positions", &positions)?;
    s.check_positions("positions", x)?;
    let threads = thread_count(threads)?;
    let out = py.allow_threads(|| crate::validity::min_rod_distances(s, x, threads));
    Ok(PyArray1::from_vec(py, out))
}

/// Widths of B configurations: along all D directions, (B, D); or, `paired`, configuration
/// b along direction b only, (B,) (FK verification: one opening per configuration).
#[pyfunction]
#[pyo3(signature = (positions, num_nodes, directions, threads, paired = false))]
fn widths<'py>(
    py: Python<'py>,
    positions: PyReadonlyArrayDyn<'_, f64>,
    num_nodes: usize,
    directions: PyReadonlyArrayDyn<'_, f64>,
    threads: Option<usize>,
    paired: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let x = flat("positions", &positions)?;
    let count = configurations("positions", x, num_nodes)?;
    let dirs = unit_directions("direction", flat("direction", &directions)?)?;
    let (dof, d) = (3 * num_nodes, dirs.len() / 3);
    if paired && d != count {
        return Err(InputError::new(
            "direction",
            format!("paired widths need one direction per configuration: {d} for {count}"),
        )
        .into());
    }
    let per_sample = if paired { 1 } else { d };
    let threads = thread_count(threads)?;
    let out = interruptible(
        py,
        count.saturating_mul(per_sample).saturating_mul(num_nodes),
        |cancel| {
            try_map_batch(
                count,
                threads,
                cancel,
                || (),
                |_, b| {
                    let mine = if paired {
                        &dirs[3 * b..3 * b + 3]
                    } else {
                        &dirs[..]
                    };
                    mine.chunks_exact(3)
                        .map(|a| geometry::width(&x[b * dof..(b + 1) * dof], &[a[0], a[1], a[2]]))
                        .collect::<Vec<f64>>()
                },
            )
            .unwrap_or_default() // None only when cancelled, and then this is not returned
        },
    )?;
    let shape: &[usize] = if paired { &[count] } else { &[count, d] };
    array(py, out.concat(), shape)
}

/// Openings of B configurations: ((B, 3) directions, (B,) widths), SVD or exact.
fn openings<'py>(
    py: Python<'py>,
    positions: PyReadonlyArrayDyn<'_, f64>,
    num_nodes: usize,
    threads: Option<usize>,
    opening: fn(&[f64]) -> ([f64; 3], f64),
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let x = flat("positions", &positions)?;
    let count = configurations("positions", x, num_nodes)?;
    let (dof, threads) = (3 * num_nodes, thread_count(threads)?);
    let effort = count.saturating_mul(num_nodes).saturating_mul(num_nodes);
    let out = interruptible(py, effort, |cancel| {
        try_map_batch(
            count,
            threads,
            cancel,
            || (),
            |_, b| opening(&x[b * dof..(b + 1) * dof]),
        )
        .unwrap_or_default() // None only when cancelled, and then this is not returned
    })?;
    let dirs: Vec<f64> = out.iter().flat_map(|(a, _)| *a).collect();
    let w: Vec<f64> = out.iter().map(|(_, w)| *w).collect();
    Ok((array(py, dirs, &[count, 3])?, array(py, w, &[count])?))
}

#[pyfunction]
fn svd_openings<'py>(
    py: Python<'py>,
    positions: PyReadonlyArrayDyn<'_, f64>,
    num_nodes: usize,
    threads: Option<usize>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    openings(py, positions, num_nodes, threads, geometry::svd_opening)
}

#[pyfunction]
fn min_width_openings<'py>(
    py: Python<'py>,
    positions: PyReadonlyArrayDyn<'_, f64>,
    num_nodes: usize,
    threads: Option<usize>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    openings(
        py,
        positions,
        num_nodes,
        threads,
        geometry::min_width_opening,
    )
}

/// The smallest translation (3,) placing every node in `A y <= b`, or None.
#[pyfunction]
#[pyo3(name = "fit_polytope")]
fn py_fit_polytope<'py>(
    py: Python<'py>,
    positions: PyReadonlyArrayDyn<'_, f64>,
    a: PyReadonlyArrayDyn<'_, f64>,
    b: PyReadonlyArrayDyn<'_, f64>,
) -> PyResult<Option<Bound<'py, PyAny>>> {
    let t = fitting::fit_polytope(
        flat("positions", &positions)?,
        flat("A", &a)?,
        flat("b", &b)?,
    )?;
    t.map(|t| array(py, t.to_vec(), &[3])).transpose()
}

/// Validated pool: (rest lengths, positions, count).
fn pool<'a>(
    s: &PyStructure,
    pool_rest_lengths: &'a PyReadonlyArrayDyn<'_, f64>,
    pool_positions: &'a PyReadonlyArrayDyn<'_, f64>,
) -> Result<(&'a [f64], &'a [f64], usize), InputError> {
    let s = &s.inner;
    let x = flat("pool_positions", pool_positions)?;
    let rest = flat("pool_rest_lengths", pool_rest_lengths)?;
    s.check_positions("pool_positions", x)?;
    s.check_rest_lengths("pool_rest_lengths", rest)?;
    let count = x.len() / s.dof();
    if count == 0 {
        return Err(InputError::new("pool_positions", "the pool is empty"));
    }
    if rest.len() / s.num_members() != count {
        return Err(InputError::new(
            "pool_rest_lengths",
            format!(
                "has {} samples for {count} pool configurations",
                rest.len() / s.num_members()
            ),
        ));
    }
    Ok((rest, x, count))
}

/// (N,) costs of the pool configurations under `criterion`.
#[pyfunction]
fn criterion_costs<'py>(
    py: Python<'py>,
    structure: &PyStructure,
    pool_rest_lengths: PyReadonlyArrayDyn<'_, f64>,
    pool_positions: PyReadonlyArrayDyn<'_, f64>,
    criterion: Wrap<Criterion>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let criterion = criterion.0;
    let (rest, x, _) = pool(structure, &pool_rest_lengths, &pool_positions)?;
    let costs = fitting::criterion_costs(&structure.inner, rest, x, criterion);
    Ok(PyArray1::from_vec(py, costs))
}

/// Pool indices and widths of direct fitting.
type Labels<'py> = (Bound<'py, PyArray1<i64>>, Bound<'py, PyArray1<f64>>);

/// Direct fitting: ((K,) pool indices, -1 where nothing fits; (K,) widths, NaN there).
#[pyfunction]
#[pyo3(signature = (structure, pool_rest_lengths, pool_positions, directions, widths, criterion, usable, threads))]
#[allow(clippy::too_many_arguments)]
fn best_fit<'py>(
    py: Python<'py>,
    structure: &PyStructure,
    pool_rest_lengths: PyReadonlyArrayDyn<'_, f64>,
    pool_positions: PyReadonlyArrayDyn<'_, f64>,
    directions: PyReadonlyArrayDyn<'_, f64>,
    widths: PyReadonlyArrayDyn<'_, f64>,
    criterion: Wrap<Criterion>,
    usable: Option<PyReadonlyArray1<'_, bool>>,
    threads: Option<usize>,
) -> PyResult<Labels<'py>> {
    let criterion = criterion.0;
    let (rest, x, count) = pool(structure, &pool_rest_lengths, &pool_positions)?;
    let h = flat("widths", &widths)?;
    let dirs = fitting::check_openings(flat("directions", &directions)?, h)?;
    let usable = usable_flags(usable, count)?;
    let threads = thread_count(threads)?;
    let s = &structure.inner;
    let found = py.allow_threads(|| {
        let costs = fitting::criterion_costs(s, rest, x, criterion);
        fitting::best_fit(x, &costs, &usable, &dirs, h, threads)
    });
    let index = found.iter().map(|f| f.map_or(-1, |(i, _)| i as i64));
    let width = found.iter().map(|f| f.map_or(f64::NAN, |(_, w)| w));
    Ok((
        PyArray1::from_iter(py, index),
        PyArray1::from_iter(py, width),
    ))
}

/// (K,) narrowest width any usable pool configuration reaches along each direction.
#[pyfunction]
#[pyo3(signature = (pool_positions, num_nodes, directions, usable, threads))]
fn narrowest_along<'py>(
    py: Python<'py>,
    pool_positions: PyReadonlyArrayDyn<'_, f64>,
    num_nodes: usize,
    directions: PyReadonlyArrayDyn<'_, f64>,
    usable: Option<PyReadonlyArray1<'_, bool>>,
    threads: Option<usize>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let x = flat("pool_positions", &pool_positions)?;
    let count = configurations("pool_positions", x, num_nodes)?;
    if count == 0 {
        return Err(InputError::new("pool_positions", "the pool is empty").into());
    }
    let dirs = unit_directions("directions", flat("directions", &directions)?)?;
    let usable = usable_flags(usable, count)?;
    if !usable.iter().any(|&u| u) {
        return Err(InputError::new("usable", "no pool configuration is usable").into());
    }
    let threads = thread_count(threads)?;
    let out = py.allow_threads(|| fitting::narrowest_along(x, &usable, &dirs, threads));
    Ok(PyArray1::from_vec(py, out))
}

/// Unit directions (K, 3) of nonzero finite directions (K, 3): the one rule, named `argument`.
#[pyfunction(name = "unit_directions")]
fn py_unit_directions<'py>(
    py: Python<'py>,
    directions: PyReadonlyArrayDyn<'_, f64>,
    argument: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let unit = unit_directions(argument, flat(argument, &directions)?)?;
    let count = unit.len() / 3;
    array(py, unit, &[count, 3])
}

/// Openings checked by the one rule (`fitting::check_openings`): their unit normals (K, 3).
#[pyfunction]
fn check_openings<'py>(
    py: Python<'py>,
    directions: PyReadonlyArrayDyn<'_, f64>,
    widths: PyReadonlyArrayDyn<'_, f64>,
) -> PyResult<Bound<'py, PyAny>> {
    let h = flat("widths", &widths)?;
    let unit = fitting::check_openings(flat("directions", &directions)?, h)?;
    array(py, unit, &[h.len(), 3])
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(min_rod_distance, m)?)?;
    m.add_function(wrap_pyfunction!(py_unit_directions, m)?)?;
    m.add_function(wrap_pyfunction!(check_openings, m)?)?;
    m.add_function(wrap_pyfunction!(widths, m)?)?;
    m.add_function(wrap_pyfunction!(svd_openings, m)?)?;
    m.add_function(wrap_pyfunction!(min_width_openings, m)?)?;
    m.add_function(wrap_pyfunction!(py_fit_polytope, m)?)?;
    m.add_function(wrap_pyfunction!(criterion_costs, m)?)?;
    m.add_function(wrap_pyfunction!(best_fit, m)?)?;
    m.add_function(wrap_pyfunction!(narrowest_along, m)?)?;
    Ok(())
}
