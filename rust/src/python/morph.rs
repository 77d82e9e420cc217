use super::equilibrium::flat;
use super::structure::PyStructure;
use super::{array, interruptible, thread_count};
use crate::equilibrium::{SolverSettings, Workspace};
use crate::error::{check_finite, InputError};
use crate::geometry::unit_direction;
use crate::morph::{
    certify_batch, certify_windows_batch, check_path, replay, MorphOutcome, MorphSettings,
    StepCheck,
};
use crate::structure::Structure;
use crate::validity::check_limits;
use crate::window::Prism;
use numpy::{PyArray1, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// Proposals, fallbacks and their count K.
type Starts<'a> = (&'a [f64], Option<&'a [f64]>, usize);

/// Proposals (K, m) and fallbacks of the same shape, checked; returns them and K.
fn starts<'a>(
    s: &Structure,
    proposals: &'a PyReadonlyArrayDyn<'_, f64>,
    fallbacks: &'a Option<PyReadonlyArrayDyn<'_, f64>>,
) -> PyResult<Starts<'a>> {
    let proposals = flat("proposals", proposals)?;
    s.check_rest_lengths("proposals", proposals)?;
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
    Ok((proposals, fallbacks, proposals.len() / s.num_members()))
}

/// The morph settings of a binding call, validated.
pub(super) fn morph_settings(
    s: &Structure,
    margin: f64,
    max_iter: usize,
    bounds: Option<(f64, f64)>,
) -> PyResult<MorphSettings> {
    let settings = MorphSettings {
        margin,
        max_iter,
        // None: the structure's own actuator limits.
        bounds: bounds.unwrap_or(s.actuator_limits()),
        solver: SolverSettings::default(),
    };
    settings.validate(s)?;
    Ok(settings)
}

/// `job` on `settings` with the caller's Ctrl-C wired to the solver's cancel flag.
pub(super) fn interruptible_morph<T: Send>(
    py: Python<'_>,
    effort: usize,
    settings: &MorphSettings,
    job: impl Fn(&MorphSettings) -> T + Send + Sync,
) -> PyResult<T> {
    interruptible(py, effort, |cancel| {
        let mut settings = settings.clone();
        settings.solver.cancel = cancel.clone();
        job(&settings)
    })
}

/// Every repair iteration runs a few solves of up to 100 Newton iterations.
fn effort(s: &Structure, count: usize, max_iter: usize) -> usize {
    let work = count.saturating_mul(max_iter.saturating_add(1).saturating_mul(1000));
    work.saturating_mul(s.dof())
}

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
    let (proposals, fallbacks, count) = starts(s, &proposals, &fallbacks)?;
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
    let settings = morph_settings(s, margin, max_iter, bounds)?;
    let out = interruptible_morph(py, effort(s, count, max_iter), &settings, |settings| {
        certify_batch(
            s, proposals, fallbacks, directions, widths, settings, threads,
        )
    })?;
    outcomes(py, s, &out, "width")
}

/// Windows from their normals (K, 3), faces (K arrays (r, 3)) and offsets (K arrays (r,));
/// the error names the window.
fn windows(
    normals: &[f64],
    faces: &[PyReadonlyArrayDyn<'_, f64>],
    offsets: &[PyReadonlyArrayDyn<'_, f64>],
) -> PyResult<Vec<Prism>> {
    if normals.len() != 3 * faces.len() || offsets.len() != faces.len() {
        return Err(InputError::new(
            "faces",
            format!(
                "expects one (r, 3) face array and (r,) offsets per (3,) normal; got {} \
                 values of normals, {} face arrays, {} offset arrays",
                normals.len(),
                faces.len(),
                offsets.len()
            ),
        )
        .into());
    }
    let mut out = Vec::with_capacity(faces.len());
    for (k, (f, b)) in faces.iter().zip(offsets).enumerate() {
        let (f, b) = (flat("faces", f)?, flat("offsets", b)?);
        let prism = Prism::new(&normals[3 * k..3 * k + 3], f, b)
            .map_err(|e| InputError::new(e.argument, format!("window {k}: {}", e.problem)))?;
        out.push(prism);
    }
    Ok(out)
}

/// Batched certified morphing through windows (prisms of faces parallel to the normals).
#[pyfunction]
#[pyo3(signature = (structure, proposals, fallbacks, normals, faces, offsets, margin, max_iter, bounds, threads))]
#[allow(clippy::too_many_arguments)]
fn certify_windows<'py>(
    py: Python<'py>,
    structure: &PyStructure,
    proposals: PyReadonlyArrayDyn<'_, f64>,
    fallbacks: Option<PyReadonlyArrayDyn<'_, f64>>,
    normals: PyReadonlyArrayDyn<'_, f64>,
    faces: Vec<PyReadonlyArrayDyn<'_, f64>>,
    offsets: Vec<PyReadonlyArrayDyn<'_, f64>>,
    margin: f64,
    max_iter: usize,
    bounds: Option<(f64, f64)>,
    threads: Option<usize>,
) -> PyResult<Bound<'py, PyDict>> {
    let s = &structure.inner;
    let (proposals, fallbacks, count) = starts(s, &proposals, &fallbacks)?;
    let prisms = windows(flat("normals", &normals)?, &faces, &offsets)?;
    if prisms.len() != count {
        return Err(InputError::new(
            "normals",
            format!(
                "expects one window per proposal ({count}), got {}",
                prisms.len()
            ),
        )
        .into());
    }
    let threads = thread_count(threads)?;
    let settings = morph_settings(s, margin, max_iter, bounds)?;
    let out = interruptible_morph(py, effort(s, count, max_iter), &settings, |settings| {
        certify_windows_batch(s, proposals, fallbacks, &prisms, settings, threads)
    })?;
    let dict = outcomes(py, s, &out, "excess")?;
    let moved: Vec<f64> = out
        .iter()
        .zip(&prisms)
        .flat_map(|(o, p)| p.excess(&o.positions).translation)
        .collect();
    dict.set_item("translation", array(py, moved, &[count, 3])?)?;
    Ok(dict)
}

/// Excess (N,) and translation (N, 3) of configurations (N * n * 3, n nodes each) for one
/// window.
#[pyfunction]
#[pyo3(signature = (positions, nodes, normal, faces, offsets))]
fn window_excess<'py>(
    py: Python<'py>,
    positions: PyReadonlyArrayDyn<'_, f64>,
    nodes: usize,
    normal: PyReadonlyArrayDyn<'_, f64>,
    faces: PyReadonlyArrayDyn<'_, f64>,
    offsets: PyReadonlyArrayDyn<'_, f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let x = flat("positions", &positions)?;
    check_finite("positions", x)?;
    if nodes == 0 || x.is_empty() || !x.len().is_multiple_of(3 * nodes) {
        return Err(InputError::new("positions", "must have shape (N, n, 3) with n >= 1").into());
    }
    let prism = Prism::new(
        flat("normal", &normal)?,
        flat("faces", &faces)?,
        flat("offsets", &offsets)?,
    )?;
    let all: Vec<_> =
        py.allow_threads(|| x.chunks_exact(3 * nodes).map(|c| prism.excess(c)).collect());
    let dict = PyDict::new(py);
    dict.set_item(
        "excess",
        PyArray1::from_iter(py, all.iter().map(|e| e.excess)),
    )?;
    let moved: Vec<f64> = all.iter().flat_map(|e| e.translation).collect();
    dict.set_item("translation", array(py, moved, &[all.len(), 3])?)?;
    dict.set_item("inradius", prism.inradius())?;
    Ok(dict)
}

/// The outcomes as the dict of arrays the Python layer reads; `measure` names the
/// outcomes' measure (`width` for slabs, `excess` for windows).
fn outcomes<'py>(
    py: Python<'py>,
    s: &Structure,
    out: &[MorphOutcome],
    measure: &str,
) -> PyResult<Bound<'py, PyDict>> {
    let count = out.len();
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
        measure,
        PyArray1::from_iter(py, out.iter().map(|o| o.measure)),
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
    check_limits(s, "bounds", bounds)?;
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
    dict.set_item("width", PyArray1::from_vec(py, out.measures))?;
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
    m.add_function(wrap_pyfunction!(certify_windows, m)?)?;
    m.add_function(wrap_pyfunction!(window_excess, m)?)?;
    Ok(())
}
