use super::equilibrium::flat;
use super::structure::PyStructure;
use super::{array, interruptible};
use crate::equilibrium::{SolverSettings, Workspace};
use crate::error::InputError;
use crate::kinematics::{check_ik_input, inverse_kinematics as ik, IkSettings};
use crate::sensitivity;
use numpy::PyReadonlyArrayDyn;
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// d(body-frame positions)/d(rest lengths of `members`) at a stable equilibrium: (3n, k).
#[pyfunction]
fn equilibrium_jacobian<'py>(
    py: Python<'py>,
    structure: &PyStructure,
    rest_lengths: PyReadonlyArrayDyn<'_, f64>,
    positions: PyReadonlyArrayDyn<'_, f64>,
    members: Vec<usize>,
) -> PyResult<Bound<'py, PyAny>> {
    let s = &structure.inner;
    let (rest, x) = (
        flat("rest_lengths", &rest_lengths)?,
        flat("positions", &positions)?,
    );
    if rest.len() != s.num_members() || x.len() != s.dof() {
        return Err(InputError::new(
            "positions",
            "expects one sample: rest_lengths (m,) and positions (n, 3)",
        )
        .into());
    }
    s.check_rest_lengths("rest_lengths", rest)?;
    s.check_positions("positions", x)?;
    if let Some(&bad) = members.iter().find(|&&k| k >= s.num_members()) {
        return Err(InputError::new(
            "members",
            format!("index {bad} is outside 0..{}", s.num_members()),
        )
        .into());
    }
    sensitivity::check_equilibrium(s, rest, x, "positions")?;
    let mut ws = Workspace::new(s);
    let jac =
        sensitivity::equilibrium_jacobian(s, rest, x, &members, &mut ws).ok_or_else(|| {
            InputError::new(
                "positions",
                "is not a stable equilibrium (Hessian not positive definite)",
            )
        })?;
    // Column-major (3n, k) -> row-major (3n, k).
    let (dof, k) = (s.dof(), members.len());
    let rows: Vec<f64> = (0..dof)
        .flat_map(|r| (0..k).map(move |c| (r, c)))
        .map(|(r, c)| jac[c * dof + r])
        .collect();
    array(py, rows, &[dof, k])
}

#[pyfunction]
#[pyo3(signature = (structure, target, output_matrix, initial_rest_lengths, tol, max_iter, min_rest_length, bounds = None))]
#[allow(clippy::too_many_arguments)]
fn inverse_kinematics<'py>(
    py: Python<'py>,
    structure: &PyStructure,
    target: PyReadonlyArrayDyn<'_, f64>,
    output_matrix: PyReadonlyArrayDyn<'_, f64>,
    initial_rest_lengths: PyReadonlyArrayDyn<'_, f64>,
    tol: f64,
    max_iter: usize,
    min_rest_length: f64,
    bounds: Option<(f64, f64)>,
) -> PyResult<Bound<'py, PyDict>> {
    let s = &structure.inner;
    let target = flat("target", &target)?;
    let c = flat("output_matrix", &output_matrix)?;
    let rest = flat("initial_rest_lengths", &initial_rest_lengths)?;
    check_ik_input(s, target, c, rest)?;
    let settings = IkSettings {
        tol,
        max_iter,
        min_rest_length,
        bounds: bounds.unwrap_or(s.actuator_limits()),
        solver: SolverSettings::default(),
    };
    settings.validate(s)?;
    // Every IK iteration runs a few solves of up to 100 Newton iterations.
    let effort = max_iter.saturating_mul(1000).saturating_mul(s.dof());
    let result = interruptible(py, effort, |cancel| {
        let mut settings = settings.clone();
        settings.solver.cancel = cancel.clone();
        let mut ws = Workspace::new(s);
        ik(s, target, c, rest, &settings, &mut ws)
    })?;
    let out = PyDict::new(py);
    out.set_item(
        "rest_lengths",
        array(py, result.rest_lengths, &[s.num_members()])?,
    )?;
    out.set_item(
        "positions",
        array(py, result.positions, &[s.num_nodes(), 3])?,
    )?;
    out.set_item("output", array(py, result.output, &[target.len()])?)?;
    out.set_item("residual", result.residual)?;
    out.set_item("iterations", result.iterations)?;
    out.set_item("converged", result.converged)?;
    out.set_item("stable", result.stable)?;
    Ok(out)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(equilibrium_jacobian, m)?)?;
    m.add_function(wrap_pyfunction!(inverse_kinematics, m)?)?;
    Ok(())
}
