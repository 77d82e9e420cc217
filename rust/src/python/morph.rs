use super::equilibrium::flat;
use super::structure::PyStructure;
use super::{array, interruptible, thread_count};
use crate::equilibrium::{SolverSettings, Workspace};
use crate::error::{check_finite, InputError};
use crate::geometry::unit_direction;
use crate::morph::{certify_batch, check_path, replay, MorphSettings, StepCheck};
use crate::validity::check_bounds;
use numpy::{PyArray1, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// Batched certified morphing; `directions` must be unit vectors (the Python layer normalises).
#[pyfunction]
#[pyo3(signature = (structure, proposals, fallbacks, directions, widths, margin, max_iter, bounds, threads))]
#[allow(clippy::too_many_arguments)]
fn certify<'py>(
    py: Python<'py>,
    structure: &PyStructure,
    proposals: PyReadonlyArrayDyn<'_, f64>,
    fallbacks: Option<PyReadonlyArrayDyn<'_, f64>>,
    directions: PyReadonlyArrayDyn<'_, f64>,
    widths: PyReadonlyArrayDyn<'_, f64>,
    margin: f64,
    max_iter: usize,
    bounds: Option<(f64, f64)>,
    threads: Option<usize>,
) -> PyResult<Bound<'py, PyDict>> {
    let s = &structure.inner;
    let proposals = flat("proposals", &proposals)?;
    s.check_rest_lengths("proposals", proposals)?;
    let count = proposals.len() / s.num_members();
    let fallbacks = fallbacks
        .as_ref()
        .map(|f| flat("fallbacks", f))
        .transpose()?;
    if let Some(f) = fallbacks {
        s.check_rest_lengths("fallbacks", f)?;
        if f.len() != proposals.len() {
            return Err(
                InputError::new("fallbacks", "must have the same shape as proposals").into(),
            );
        }
    }
    let (directions, widths) = (flat("directions", &directions)?, flat("widths", &widths)?);
    check_finite("directions", directions)?;
    if directions.len() != 3 * count || widths.len() != count {
        return Err(InputError::new(
            "directions",
            format!("expects ({count}, 3) directions and ({count},) widths"),
        )
        .into());
    }
    if let Some(k) = widths.iter().position(|w| !(w.is_finite() && *w > 0.0)) {
        return Err(InputError::new(
            "widths",
            format!("entry {k} is {} (must be finite and > 0)", widths[k]),
        )
        .into());
    }
    let threads = thread_count(threads)?;
    let settings = MorphSettings {
        margin,
        max_iter,
        bounds: bounds.unwrap_or(s.actuator_limits()),
        solver: SolverSettings::default(),
    };
    settings.validate(s)?;
    // Every repair iteration runs a few solves of up to 100 Newton iterations.
    let effort = count.saturating_mul(max_iter.saturating_add(1).saturating_mul(1000));
    let out = interruptible(py, effort.saturating_mul(s.dof()), |cancel| {
        let mut settings = settings.clone();
        settings.solver.cancel = cancel.clone();
        certify_batch(
            s, proposals, fallbacks, directions, widths, &settings, threads,
        )
    })?;
    let dict = PyDict::new(py);
    let (m, n) = (s.num_members(), s.num_nodes());
    dict.set_item(
        "rest_lengths",
        array(
            py,
            out.iter().flat_map(|o| o.rest_lengths.clone()).collect(),
            &[count, m],
        )?,
    )?;
    dict.set_item(
        "positions",
        array(
            py,
            out.iter().flat_map(|o| o.positions.clone()).collect(),
            &[count, n, 3],
        )?,
    )?;
    dict.set_item(
        "width",
        PyArray1::from_iter(py, out.iter().map(|o| o.width)),
    )?;
    dict.set_item(
        "fitted",
        PyArray1::from_iter(py, out.iter().map(|o| o.fitted)),
    )?;
    dict.set_item(
        "stable",
        PyArray1::from_iter(py, out.iter().map(|o| o.stable)),
    )?;
    dict.set_item(
        "iterations",
        PyArray1::from_iter(py, out.iter().map(|o| o.iterations as i64)),
    )?;
    let paths = out
        .iter()
        .map(|o| array(py, o.path.clone(), &[o.path.len() / m, m]))
        .collect::<PyResult<Vec<_>>>()?;
    dict.set_item("path", paths)?;
    let sources: Vec<&str> = out.iter().map(|o| o.source.as_str()).collect();
    dict.set_item("source", sources)?;
    Ok(dict)
}

/// Replays a rest-length path (K, m) from the nominal shape and checks every step.
#[pyfunction]
#[pyo3(signature = (structure, path, direction, bounds))]
fn replay_path<'py>(
    py: Python<'py>,
    structure: &PyStructure,
    path: PyReadonlyArrayDyn<'_, f64>,
    direction: PyReadonlyArrayDyn<'_, f64>,
    bounds: Option<(f64, f64)>,
) -> PyResult<Bound<'py, PyDict>> {
    let s = &structure.inner;
    let bounds = bounds.unwrap_or(s.actuator_limits());
    let path = flat("path", &path)?;
    let steps = check_path(s, "path", path)?;
    let a = unit_direction("direction", flat("direction", &direction)?)?;
    check_bounds("bounds", bounds)?;
    let effort = steps.saturating_mul(100).saturating_mul(s.dof());
    let out = interruptible(py, effort, |cancel| {
        let solver = SolverSettings {
            cancel: cancel.clone(),
            ..SolverSettings::default()
        };
        replay(s, path, &a, bounds, &solver, &mut Workspace::new(s))
    })?;
    let dict = PyDict::new(py);
    dict.set_item(
        "positions",
        array(py, out.positions, &[steps, s.num_nodes(), 3])?,
    )?;
    dict.set_item("width", PyArray1::from_vec(py, out.widths))?;
    let flags = |f: fn(&StepCheck) -> bool| PyArray1::from_iter(py, out.checks.iter().map(f));
    dict.set_item("converged", flags(|c| c.converged))?;
    dict.set_item("stable", flags(|c| c.stable))?;
    dict.set_item("taut", flags(|c| c.taut))?;
    dict.set_item("actuatable", flags(|c| c.actuatable))?;
    dict.set_item("clear", flags(|c| c.clear))?;
    Ok(dict)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(certify, m)?)?;
    m.add_function(wrap_pyfunction!(replay_path, m)?)?;
    Ok(())
}
