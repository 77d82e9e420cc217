use super::convert::Wrap;
use super::structure::PyStructure;
use super::{array, interruptible, thread_count};
use crate::energy as model;
use crate::equilibrium::{solve_batch, Frame, Method, SolverSettings, Start};
use crate::error::InputError;
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// A contiguous float64 array as a flat slice.
pub(crate) fn flat<'a>(
    name: &str,
    a: &'a PyReadonlyArrayDyn<'_, f64>,
) -> Result<&'a [f64], InputError> {
    a.as_slice()
        .map_err(|_| InputError::new(name, "must be a C-contiguous float64 array"))
}

/// Validated single configuration and rest lengths.
fn single<'a>(
    s: &PyStructure,
    positions: &'a PyReadonlyArrayDyn<'_, f64>,
    rest_lengths: &'a PyReadonlyArrayDyn<'_, f64>,
) -> PyResult<(&'a [f64], &'a [f64])> {
    let (x, rest) = (
        flat("positions", positions)?,
        flat("rest_lengths", rest_lengths)?,
    );
    if x.len() != s.inner.dof() {
        return Err(InputError::new(
            "positions",
            format!("must have shape ({}, 3)", s.inner.num_nodes()),
        )
        .into());
    }
    if rest.len() != s.inner.num_members() {
        return Err(InputError::new(
            "rest_lengths",
            format!("must have shape ({},)", s.inner.num_members()),
        )
        .into());
    }
    s.inner.check_positions("positions", x)?;
    s.inner.check_rest_lengths("rest_lengths", rest)?;
    Ok((x, rest))
}

#[pyfunction]
fn energy(
    structure: &PyStructure,
    positions: PyReadonlyArrayDyn<'_, f64>,
    rest_lengths: PyReadonlyArrayDyn<'_, f64>,
) -> PyResult<f64> {
    let (x, rest) = single(structure, &positions, &rest_lengths)?;
    Ok(model::energy(&structure.inner, x, rest))
}

#[pyfunction]
fn forces<'py>(
    py: Python<'py>,
    structure: &PyStructure,
    positions: PyReadonlyArrayDyn<'_, f64>,
    rest_lengths: PyReadonlyArrayDyn<'_, f64>,
) -> PyResult<Bound<'py, PyAny>> {
    let (x, rest) = single(structure, &positions, &rest_lengths)?;
    let mut g = vec![0.0; x.len()];
    model::energy_gradient(&structure.inner, x, rest, &mut g);
    array(
        py,
        g.into_iter().map(|v| -v).collect(),
        &[structure.inner.num_nodes(), 3],
    )
}

#[pyfunction]
fn stiffness_matrix<'py>(
    py: Python<'py>,
    structure: &PyStructure,
    positions: PyReadonlyArrayDyn<'_, f64>,
    rest_lengths: PyReadonlyArrayDyn<'_, f64>,
) -> PyResult<Bound<'py, PyAny>> {
    let (x, rest) = single(structure, &positions, &rest_lengths)?;
    let dof = x.len();
    let mut h = vec![0.0; dof * dof];
    model::hessian_dense(&structure.inner, x, rest, &mut h);
    // Symmetric, so column-major and row-major agree.
    array(py, h, &[dof, dof])
}

/// Batched FK. `rest_lengths` is (B, m) flat; `initial` is None, one configuration, or B.
#[pyfunction]
#[pyo3(signature = (structure, rest_lengths, initial, tol, max_iter, threads, frame, dense_max_nodes, method))]
#[allow(clippy::too_many_arguments)]
fn solve_equilibrium<'py>(
    py: Python<'py>,
    structure: &PyStructure,
    rest_lengths: PyReadonlyArrayDyn<'_, f64>,
    initial: Option<PyReadonlyArrayDyn<'_, f64>>,
    tol: f64,
    max_iter: usize,
    threads: Option<usize>,
    frame: Wrap<Frame>,
    dense_max_nodes: usize,
    method: Wrap<Method>,
) -> PyResult<Bound<'py, PyDict>> {
    let s = &structure.inner;
    let rest = flat("rest_lengths", &rest_lengths)?;
    s.check_rest_lengths("rest_lengths", rest)?;
    let count = rest.len() / s.num_members();
    let threads = thread_count(threads)?;
    let initial = initial.as_ref().map(|a| flat("initial", a)).transpose()?;
    let start = match initial {
        None => Start::Nominal,
        Some(x) => {
            s.check_positions("initial", x)?;
            match x.len() / s.dof() {
                1 => Start::Shared(x),
                b if b == count => Start::PerSample(x),
                b => {
                    return Err(InputError::new(
                        "initial",
                        format!("has {b} configurations for {count} rest-length samples"),
                    )
                    .into())
                }
            }
        }
    };
    let settings = SolverSettings {
        tol,
        max_iter,
        frame: frame.0,
        dense_max_nodes,
        method: method.0,
        ..SolverSettings::default()
    };
    settings.validate(s)?;
    let effort = count.saturating_mul(max_iter).saturating_mul(s.dof());
    let (positions, reports) = interruptible(py, effort, |cancel| {
        let settings = SolverSettings {
            cancel: cancel.clone(),
            ..settings.clone()
        };
        solve_batch(s, rest, start, &settings, threads)
    })?;
    let out = PyDict::new(py);
    let slack = crate::validity::slack_flags_batch(s, rest, &positions);
    out.set_item(
        "slack",
        PyArray1::from_vec(py, slack).reshape([count, s.num_members()])?,
    )?;
    out.set_item(
        "positions",
        array(py, positions, &[count, s.num_nodes(), 3])?,
    )?;
    out.set_item(
        "converged",
        PyArray1::from_iter(py, reports.iter().map(|r| r.converged)),
    )?;
    out.set_item(
        "stable",
        PyArray1::from_iter(py, reports.iter().map(|r| r.stable)),
    )?;
    out.set_item(
        "iterations",
        PyArray1::from_iter(py, reports.iter().map(|r| r.iterations as i64)),
    )?;
    out.set_item(
        "residual",
        PyArray1::from_iter(py, reports.iter().map(|r| r.residual)),
    )?;
    out.set_item(
        "energy",
        PyArray1::from_iter(py, reports.iter().map(|r| r.energy)),
    )?;
    out.set_item(
        "status",
        reports
            .iter()
            .map(|r| r.status.as_str())
            .collect::<Vec<_>>(),
    )?;
    Ok(out)
}

/// Per sample and member, cables shorter than their rest length (`validity::slack_flags`):
/// `rest_lengths` (B, m), `positions` (B, n, 3) flat.
#[pyfunction]
fn slack_flags<'py>(
    py: Python<'py>,
    structure: &PyStructure,
    rest_lengths: PyReadonlyArrayDyn<'_, f64>,
    positions: PyReadonlyArrayDyn<'_, f64>,
) -> PyResult<Bound<'py, PyArray2<bool>>> {
    let s = &structure.inner;
    let (rest, x) = (
        flat("rest_lengths", &rest_lengths)?,
        flat("positions", &positions)?,
    );
    s.check_rest_lengths("rest_lengths", rest)?;
    let count = rest.len() / s.num_members();
    if x.len() != count * s.dof() {
        return Err(InputError::new(
            "positions",
            format!(
                "has {} values for {count} samples of {} nodes x 3",
                x.len(),
                s.num_nodes()
            ),
        )
        .into());
    }
    let flags = crate::validity::slack_flags_batch(s, rest, x);
    PyArray1::from_vec(py, flags).reshape([count, s.num_members()])
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(slack_flags, m)?)?;
    m.add_function(wrap_pyfunction!(energy, m)?)?;
    m.add_function(wrap_pyfunction!(forces, m)?)?;
    m.add_function(wrap_pyfunction!(stiffness_matrix, m)?)?;
    m.add_function(wrap_pyfunction!(solve_equilibrium, m)?)?;
    Ok(())
}
