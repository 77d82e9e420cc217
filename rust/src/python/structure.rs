use super::array;
use super::convert::Wrap;
use crate::equilibrium::nominal_equilibrium;
use crate::error::InputError;
use crate::presets;
use crate::structure::{CableLaw, Member, MemberKind, Structure};
use numpy::{PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use std::sync::Arc;

/// A validated tensegrity with its nominal equilibrium (immutable).
#[pyclass(name = "Structure", module = "tensegrity_rs._core", frozen)]
pub struct PyStructure {
    pub inner: Arc<Structure>,
}

fn slice<'a, T: numpy::Element>(
    name: &str,
    a: &'a PyReadonlyArray1<'_, T>,
) -> Result<&'a [T], InputError> {
    a.as_slice()
        .map_err(|_| InputError::new(name, "must be a contiguous 1-D array"))
}

/// The model's arrays as Rust members: shapes checked, node indices non-negative.
/// Returns the node count (rows of `positions`), the members and the flat positions.
fn model_arrays(
    members: &PyReadonlyArray2<'_, i64>,
    is_rod: &PyReadonlyArray1<'_, bool>,
    stiffness: &PyReadonlyArray1<'_, f64>,
    rest_lengths: &PyReadonlyArray1<'_, f64>,
    actuated: &PyReadonlyArray1<'_, bool>,
    (positions_name, positions): (&str, &PyReadonlyArray2<'_, f64>),
) -> Result<(usize, Vec<Member>, Vec<f64>), InputError> {
    let pairs = members.as_array();
    if pairs.ncols() != 2 {
        return Err(InputError::new(
            "members",
            format!("must have shape (m, 2), got (m, {})", pairs.ncols()),
        ));
    }
    let m = pairs.nrows();
    let xyz = positions.as_array();
    if xyz.ncols() != 3 {
        return Err(InputError::new(
            positions_name,
            format!("must have shape (n, 3), got (n, {})", xyz.ncols()),
        ));
    }
    let (is_rod, stiffness) = (slice("is_rod", is_rod)?, slice("stiffness", stiffness)?);
    let (rest, actuated) = (
        slice("rest_lengths", rest_lengths)?,
        slice("actuated", actuated)?,
    );
    for (name, len) in [
        ("is_rod", is_rod.len()),
        ("stiffness", stiffness.len()),
        ("rest_lengths", rest.len()),
        ("actuated", actuated.len()),
    ] {
        if len != m {
            return Err(InputError::new(
                name,
                format!("has {len} entries for {m} members"),
            ));
        }
    }
    let mut list = Vec::with_capacity(m);
    for k in 0..m {
        let (i, j) = (pairs[[k, 0]], pairs[[k, 1]]);
        if i < 0 || j < 0 {
            return Err(InputError::new(
                "members",
                format!("member {k} ({i}, {j}) has a negative node index"),
            ));
        }
        list.push(Member::from_flags(
            [i as usize, j as usize],
            is_rod[k],
            stiffness[k],
            rest[k],
            actuated[k],
        ));
    }
    Ok((xyz.nrows(), list, xyz.iter().copied().collect()))
}

#[pymethods]
impl PyStructure {
    /// Validates the model and solves its nominal equilibrium from `initial_guess`.
    #[new]
    #[pyo3(signature = (members, is_rod, stiffness, rest_lengths, actuated, initial_guess, rod_radius = None, actuator_limits = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        members: PyReadonlyArray2<'_, i64>,
        is_rod: PyReadonlyArray1<'_, bool>,
        stiffness: PyReadonlyArray1<'_, f64>,
        rest_lengths: PyReadonlyArray1<'_, f64>,
        actuated: PyReadonlyArray1<'_, bool>,
        initial_guess: PyReadonlyArray2<'_, f64>,
        rod_radius: Option<f64>,
        actuator_limits: Option<(f64, f64)>,
    ) -> PyResult<Self> {
        let (n, list, guess) = model_arrays(
            &members,
            &is_rod,
            &stiffness,
            &rest_lengths,
            &actuated,
            ("initial_guess", &initial_guess),
        )?;
        let s = nominal_equilibrium(n, list, &guess)?;
        Ok(Self {
            inner: Arc::new(s.with_rules(rod_radius, actuator_limits)?),
        })
    }

    /// The same structure with other validity rules (None keeps the current value).
    #[pyo3(signature = (rod_radius = None, actuator_limits = None))]
    fn with_rules(
        &self,
        rod_radius: Option<f64>,
        actuator_limits: Option<(f64, f64)>,
    ) -> PyResult<Self> {
        Ok(Self {
            inner: Arc::new(self.inner.with_rules(rod_radius, actuator_limits)?),
        })
    }

    #[getter]
    fn rod_radius(&self) -> f64 {
        self.inner.rod_radius()
    }

    #[getter]
    fn actuator_limits(&self) -> (f64, f64) {
        self.inner.actuator_limits()
    }

    /// Validates the model and verifies (does not solve) the stored `nominal_positions`.
    #[staticmethod]
    #[pyo3(signature = (members, is_rod, stiffness, rest_lengths, actuated, nominal_positions))]
    fn from_nominal(
        members: PyReadonlyArray2<'_, i64>,
        is_rod: PyReadonlyArray1<'_, bool>,
        stiffness: PyReadonlyArray1<'_, f64>,
        rest_lengths: PyReadonlyArray1<'_, f64>,
        actuated: PyReadonlyArray1<'_, bool>,
        nominal_positions: PyReadonlyArray2<'_, f64>,
    ) -> PyResult<Self> {
        let (n, list, nominal) = model_arrays(
            &members,
            &is_rod,
            &stiffness,
            &rest_lengths,
            &actuated,
            ("nominal_positions", &nominal_positions),
        )?;
        Ok(Self {
            inner: Arc::new(Structure::with_nominal(n, list, &nominal)?),
        })
    }

    /// The first part in which `other` is not the same structure, or None.
    fn difference(&self, other: &PyStructure) -> Option<&'static str> {
        self.inner.difference(&other.inner)
    }

    /// `sha256:<hex>` of the exact model data (nominal positions left out).
    #[getter]
    fn digest(&self) -> String {
        self.inner.digest()
    }

    #[getter]
    fn num_nodes(&self) -> usize {
        self.inner.num_nodes()
    }

    #[getter]
    fn num_members(&self) -> usize {
        self.inner.num_members()
    }

    #[getter]
    fn members<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<i64>>> {
        let rows: Vec<Vec<i64>> = self
            .inner
            .members()
            .iter()
            .map(|m| vec![m.nodes[0] as i64, m.nodes[1] as i64])
            .collect();
        PyArray2::from_vec2(py, &rows)
            .map_err(|e| pyo3::exceptions::PyRuntimeError::new_err(e.to_string()))
    }

    #[getter]
    fn is_rod<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        PyArray1::from_iter(
            py,
            self.inner
                .members()
                .iter()
                .map(|m| m.kind == MemberKind::Rod),
        )
    }

    #[getter]
    fn actuated<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        PyArray1::from_iter(py, self.inner.members().iter().map(|m| m.actuated))
    }

    #[getter]
    fn stiffness<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_iter(py, self.inner.members().iter().map(|m| m.stiffness))
    }

    #[getter]
    fn rest_lengths<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.inner.rest_lengths())
    }

    #[getter]
    fn nominal_positions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        array(
            py,
            self.inner.nominal_positions().to_vec(),
            &[self.inner.num_nodes(), 3],
        )
    }

    /// The force law of the cables: `"linear"` or `"tension_only"`.
    #[getter]
    fn cable_law(&self) -> &'static str {
        self.inner.cable_law().as_str()
    }

    /// The same structure under another cable law, its nominal positions verified.
    fn with_cable_law(&self, cable_law: Wrap<CableLaw>) -> PyResult<Self> {
        Ok(Self {
            inner: Arc::new(self.inner.with_cable_law(cable_law.0)?),
        })
    }

    /// The same structure with another set of actuated members.
    fn with_actuated(&self, actuated: PyReadonlyArray1<'_, bool>) -> PyResult<Self> {
        let flags = slice("actuated", &actuated)?;
        Ok(Self {
            inner: Arc::new(self.inner.with_actuated(flags)?),
        })
    }
}

#[pyfunction]
fn six_bar() -> PyStructure {
    PyStructure {
        inner: Arc::new(presets::six_bar()),
    }
}

#[pyfunction]
fn prism(p: usize) -> PyResult<PyStructure> {
    Ok(PyStructure {
        inner: Arc::new(presets::prism(p)?),
    })
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyStructure>()?;
    m.add_function(wrap_pyfunction!(six_bar, m)?)?;
    m.add_function(wrap_pyfunction!(prism, m)?)?;
    Ok(())
}
