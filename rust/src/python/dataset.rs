use super::convert::Wrap;
use super::equilibrium::flat;
use super::structure::PyStructure;
use super::{array, interruptible, thread_count};
use crate::batch::Cancel;
use crate::dataset::table::{self, Column, ColumnType, Kind, Table, Values};
use crate::dataset::{
    self, files, jobs, Dataset, Distribution, InverseMethod, OpeningsSettings, PoolData,
    PoolSettings, Sampling, Shard,
};
use crate::equilibrium::SolverSettings;
use crate::error::InputError;
use crate::fitting::Criterion;
use crate::structure_file;
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray1, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::ops::ControlFlow;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

fn shard(spec: Option<&str>) -> Result<Option<Shard>, InputError> {
    spec.map(Shard::parse).transpose()
}

fn column<'py, T: pyo3::FromPyObject<'py>>(
    columns: &Bound<'py, PyDict>,
    name: &str,
) -> PyResult<T> {
    match columns.get_item(name)? {
        Some(v) => v.extract().map_err(|_| {
            InputError::new(name, "has the wrong dtype or is not a contiguous array").into()
        }),
        None => Err(InputError::new(name, "column is missing").into()),
    }
}

fn kind(text: &str) -> Result<Kind, InputError> {
    let meta = parse_json("metadata", text)?;
    meta["kind"]
        .as_str()
        .unwrap_or("")
        .parse::<Kind>()
        .map_err(|e| InputError::new("metadata", e.to_string()))
}

/// A table of `kind` from a dict of numpy columns (list columns as 2-D arrays, strings as
/// lists) and a dict of row-presence masks for the columns that have nulls.
fn table_from_columns(
    kind: Kind,
    structure: &PyStructure,
    columns: &Bound<'_, PyDict>,
    valid: &Bound<'_, PyDict>,
) -> PyResult<Result<Table, String>> {
    let mut out = Vec::new();
    for spec in table::schema(kind, &structure.inner) {
        let name = spec.name;
        let floats = || -> PyResult<Vec<f64>> {
            let a: PyReadonlyArrayDyn<'_, f64> = column(columns, name)?;
            Ok(flat(name, &a)?.to_vec())
        };
        let values = match spec.ty {
            ColumnType::U64 => Values::U64(
                column::<PyReadonlyArray1<'_, u64>>(columns, name)?
                    .as_array()
                    .to_vec(),
            ),
            ColumnType::U32 => Values::U32(
                column::<PyReadonlyArray1<'_, u32>>(columns, name)?
                    .as_array()
                    .to_vec(),
            ),
            ColumnType::Bool => Values::Bool(
                column::<PyReadonlyArray1<'_, bool>>(columns, name)?
                    .as_array()
                    .to_vec(),
            ),
            ColumnType::Str => Values::Str(column(columns, name)?),
            ColumnType::F64 => Values::F64(floats()?),
            ColumnType::F64List(_) => Values::F64List(floats()?),
            ColumnType::BoolList(_) => {
                let a: PyReadonlyArrayDyn<'_, bool> = column(columns, name)?;
                Values::BoolList(a.as_array().iter().copied().collect())
            }
        };
        let valid = match valid.get_item(name)? {
            Some(_) => Some(
                column::<PyReadonlyArray1<'_, bool>>(valid, name)?
                    .as_array()
                    .to_vec(),
            ),
            None => None,
        };
        out.push(Column { values, valid });
    }
    Ok(Table::new(kind, &structure.inner, out))
}

/// A problem of `file` (of the data in memory when `file` is empty).
fn located(argument: &str, file: &str, problem: String) -> InputError {
    match file {
        "" => InputError::new(argument, problem),
        _ => InputError::new(argument, format!("{file}: {problem}")),
    }
}

/// The columns of a file of `kind`: `(name, dtype name, nullable)` in file order.
#[pyfunction]
fn dataset_schema(
    kind: Wrap<Kind>,
    structure: &PyStructure,
) -> PyResult<Vec<(String, String, bool)>> {
    let kind = kind.0;
    Ok(table::schema(kind, &structure.inner)
        .iter()
        .map(|c| (c.name.to_string(), c.ty.to_string(), c.nullable))
        .collect())
}

/// Checks a file's `(name, dtype name)` columns against the schema of `kind`.
#[pyfunction]
fn check_columns(
    argument: &str,
    file: &str,
    kind: Wrap<Kind>,
    structure: &PyStructure,
    columns: Vec<(String, String)>,
) -> PyResult<()> {
    let kind = kind.0;
    table::check_columns(kind, &structure.inner, dataset::SCHEMA_VERSION, &columns)
        .map_err(|e| located(argument, file, e).into())
}

/// The metadata `text` with its content fields (counts, digest, schema version) set from
/// the columns, after checking them; `argument` names the data in errors.
#[pyfunction]
fn seal_metadata(
    argument: &str,
    text: &str,
    structure: &PyStructure,
    columns: &Bound<'_, PyDict>,
    valid: &Bound<'_, PyDict>,
) -> PyResult<String> {
    let table = table_from_columns(kind(text)?, structure, columns, valid)?
        .map_err(|e| InputError::new(argument, e))?;
    let mut meta = parse_json("metadata", text)?;
    table::seal(&mut meta, &table);
    Ok(meta.to_string())
}

/// Checks the columns read from `file` and their content against its metadata `text`
/// (counts, digest).
#[pyfunction]
fn verify_content(
    argument: &str,
    file: &str,
    text: &str,
    structure: &PyStructure,
    columns: &Bound<'_, PyDict>,
    valid: &Bound<'_, PyDict>,
) -> PyResult<()> {
    let fail = |e: String| located(argument, file, e);
    let table = table_from_columns(kind(text)?, structure, columns, valid)?.map_err(fail)?;
    Ok(table::verify(&parse_json("metadata", text)?, &table).map_err(fail)?)
}

/// A structure by spec: `six-bar`, `prism:P` or a structure file's path; errors name
/// `argument`.
#[pyfunction]
fn structure_from_spec(argument: &str, spec: &str) -> PyResult<PyStructure> {
    Ok(PyStructure {
        inner: Arc::new(structure_file::from_spec(argument, spec)?),
    })
}

/// Reads a structure file (docs/structure-file.md).
#[pyfunction]
fn read_structure_file(path: PathBuf) -> PyResult<PyStructure> {
    Ok(PyStructure {
        inner: Arc::new(structure_file::read(&path)?),
    })
}

/// Writes a structure file atomically; exclusive unless `overwrite`.
#[pyfunction]
fn write_structure_file(structure: &PyStructure, path: PathBuf, overwrite: bool) -> PyResult<()> {
    Ok(structure_file::write(&structure.inner, &path, overwrite)?)
}

/// Checks a file's metadata text (schema version, kind, structure); returns the
/// structure: the given one, or the one rebuilt from the metadata.
#[pyfunction]
#[pyo3(signature = (argument, file, text, kind, structure=None))]
fn parse_metadata(
    argument: &str,
    file: &str,
    text: &str,
    kind: &str,
    structure: Option<&PyStructure>,
) -> PyResult<PyStructure> {
    let given = structure.map(|s| s.inner.as_ref());
    let meta = dataset::parse_metadata(argument, file, text, kind, given)?;
    Ok(match structure {
        Some(s) => PyStructure {
            inner: s.inner.clone(),
        },
        None => PyStructure {
            inner: Arc::new(dataset::structure_from_json(&meta["structure"])?),
        },
    })
}

fn parse_json(argument: &str, text: &str) -> Result<serde_json::Value, InputError> {
    serde_json::from_str(text)
        .map_err(|e| InputError::new(argument, format!("metadata is not valid JSON ({e})")))
}

/// Checks that the labels metadata `labels` names the pool whose metadata is `pool`.
#[pyfunction]
fn check_pool_identity(argument: &str, labels: &str, pool: &str) -> PyResult<()> {
    let (labels, pool) = (parse_json(argument, labels)?, parse_json(argument, pool)?);
    Ok(dataset::metadata::check_pool_identity(
        argument, &labels, &pool,
    )?)
}

/// Reads a width range written `LO,HI` and checks it.
#[pyfunction]
fn parse_width_range(text: &str) -> PyResult<(f64, f64)> {
    Ok(dataset::labels::parse_width_range(text)?)
}

/// What a job hands to Python: `(columns, valid, metadata)`, the columns as numpy arrays
/// (list columns 2-D, strings as lists), for the columns with nulls which rows are present,
/// and the sealed metadata JSON.
type Made<'py> = (Bound<'py, PyDict>, Bound<'py, PyDict>, String);

fn to_python<'py>(py: Python<'py>, made: Dataset) -> PyResult<Made<'py>> {
    let (columns, valid) = (PyDict::new(py), PyDict::new(py));
    let rows = made.table.rows();
    let specs: Vec<_> = made.table.columns().map(|(spec, _)| *spec).collect();
    for (spec, column) in specs.iter().zip(made.table.into_columns()) {
        let values = match (column.values, spec.ty) {
            (Values::U64(v), _) => PyArray1::from_vec(py, v).into_any(),
            (Values::U32(v), _) => PyArray1::from_vec(py, v).into_any(),
            (Values::Bool(v), _) => PyArray1::from_vec(py, v).into_any(),
            (Values::F64(v), _) => PyArray1::from_vec(py, v).into_any(),
            (Values::F64List(v), ColumnType::F64List(k)) => array(py, v, &[rows, k])?,
            (Values::F64List(v), _) => array(py, v, &[rows])?,
            (Values::BoolList(v), ColumnType::BoolList(k)) => {
                PyArray1::from_vec(py, v).reshape([rows, k])?.into_any()
            }
            (Values::BoolList(v), _) => PyArray1::from_vec(py, v).into_any(),
            (Values::Str(v), _) => v.into_pyobject(py)?.into_any(),
        };
        columns.set_item(spec.name, values)?;
        if let Some(present) = column.valid {
            valid.set_item(spec.name, PyArray1::from_vec(py, present))?;
        }
    }
    Ok((columns, valid, made.metadata.to_string()))
}

/// Runs `job` with the GIL released and hands back what it made. Between chunks the job
/// calls `progress(done, total)` (a Python callable, may be None) and checks for signals:
/// Ctrl-C stops it (also inside a chunk of solves, through the `Cancel` given to `job`),
/// and an exception raised by either is raised here. `effort` is [`interruptible`]'s.
fn run_job<'py, F>(
    py: Python<'py>,
    effort: usize,
    progress: Option<PyObject>,
    job: F,
) -> PyResult<Made<'py>>
where
    F: Fn(&Cancel, &mut jobs::Progress<'_>) -> crate::Result<Option<Dataset>> + Send + Sync,
{
    let raised: Mutex<Option<PyErr>> = Mutex::new(None);
    let made = interruptible(py, effort, |cancel| {
        let mut report = |done: usize, total: usize| {
            if cancel.is_cancelled() {
                return ControlFlow::Break(());
            }
            let called = Python::with_gil(|py| {
                if let Some(callback) = &progress {
                    callback.call1(py, (done, total))?;
                }
                py.check_signals()
            });
            match called {
                Ok(()) => ControlFlow::Continue(()),
                Err(e) => {
                    if let Ok(mut slot) = raised.lock() {
                        *slot = Some(e);
                    }
                    ControlFlow::Break(())
                }
            }
        };
        job(cancel, &mut report)
    })?;
    if let Some(e) = raised.into_inner().ok().flatten() {
        return Err(e);
    }
    match made? {
        Some(made) => to_python(py, made),
        // Only a Ctrl-C stops a job, and it raised above.
        None => Err(InputError::new("progress", "the job was stopped before it finished").into()),
    }
}

/// The pool a labelling job reads: its checked columns (`Pool._columns`) and metadata.
fn pool_input(
    structure: &PyStructure,
    columns: &Bound<'_, PyDict>,
    valid: &Bound<'_, PyDict>,
    metadata: &str,
) -> PyResult<(PoolData, serde_json::Value)> {
    let table = table_from_columns(Kind::Pool, structure, columns, valid)?
        .map_err(|e| InputError::new("pool", e))?;
    let meta = parse_json("pool", metadata)?;
    Ok((PoolData::from_table(table, table::keep_slack(&meta))?, meta))
}

/// Samples and solves shard `shard` of a pool job of `count` samples: `(columns, valid,
/// metadata)`.
#[pyfunction]
#[pyo3(signature = (structure, count, spread, seed, shard, tol, max_iter, threads, keep_slack, progress=None))]
#[allow(clippy::too_many_arguments)]
fn pool_job<'py>(
    py: Python<'py>,
    structure: &PyStructure,
    count: usize,
    spread: f64,
    seed: u64,
    shard: Option<&str>,
    tol: f64,
    max_iter: usize,
    threads: Option<usize>,
    keep_slack: bool,
    progress: Option<PyObject>,
) -> PyResult<Made<'py>> {
    let s = &structure.inner;
    let (threads, shard) = (thread_count(threads)?, self::shard(shard)?);
    let settings = PoolSettings {
        spread,
        seed,
        count,
        solver: SolverSettings {
            tol,
            max_iter,
            ..SolverSettings::default()
        },
        keep_slack,
    };
    let effort = count.saturating_mul(max_iter.saturating_mul(s.dof()));
    run_job(py, effort, progress, |cancel, progress| {
        let settings = PoolSettings {
            solver: SolverSettings {
                cancel: cancel.clone(),
                ..settings.solver.clone()
            },
            ..settings.clone()
        };
        jobs::pool_job(s, &settings, shard, threads, progress)
    })
}

/// Direct fitting against a pool (its checked columns and metadata): shard `shard` of
/// `count` sampled openings of `distribution`, or the given `directions` (K, 3) and
/// `widths` (K,). Returns `(columns, valid, metadata)`.
#[pyfunction]
#[pyo3(signature = (structure, pool_columns, pool_valid, pool_metadata, count, seed, distribution, width_range, max_draws, criterion, clearance, shard, directions, widths, threads, progress=None))]
#[allow(clippy::too_many_arguments)]
fn openings_job<'py>(
    py: Python<'py>,
    structure: &PyStructure,
    pool_columns: &Bound<'py, PyDict>,
    pool_valid: &Bound<'py, PyDict>,
    pool_metadata: &str,
    count: usize,
    seed: u64,
    distribution: Wrap<Distribution>,
    width_range: Option<(f64, f64)>,
    max_draws: Option<u64>,
    criterion: Wrap<Criterion>,
    clearance: f64,
    shard: Option<&str>,
    directions: Option<PyReadonlyArrayDyn<'py, f64>>,
    widths: Option<PyReadonlyArrayDyn<'py, f64>>,
    threads: Option<usize>,
    progress: Option<PyObject>,
) -> PyResult<Made<'py>> {
    let s = &structure.inner;
    let given = match (&directions, &widths) {
        (Some(d), Some(w)) => Some((flat("directions", d)?.to_vec(), flat("widths", w)?.to_vec())),
        (None, None) => None,
        _ => {
            let problem = "directions and widths must be given together";
            return Err(InputError::new("directions", problem).into());
        }
    };
    let distribution = distribution.0;
    let settings = OpeningsSettings {
        sampling: Sampling::new(distribution, count, width_range, max_draws, given)?,
        seed,
        criterion: criterion.0,
        clearance,
    };
    let (threads, shard) = (thread_count(threads)?, self::shard(shard)?);
    let (pool, pool_meta) = pool_input(structure, pool_columns, pool_valid, pool_metadata)?;
    let effort = settings.sampling.count().saturating_mul(s.dof());
    run_job(py, effort, progress, |_, progress| {
        jobs::openings_job(s, &pool, &pool_meta, &settings, shard, threads, progress)
    })
}

/// Inverse fitting of every usable configuration of a pool (its checked columns and
/// metadata): `(columns, valid, metadata)`.
#[pyfunction]
#[pyo3(signature = (structure, pool_columns, pool_valid, pool_metadata, method, threads, progress=None))]
#[allow(clippy::too_many_arguments)]
fn inverse_job<'py>(
    py: Python<'py>,
    structure: &PyStructure,
    pool_columns: &Bound<'py, PyDict>,
    pool_valid: &Bound<'py, PyDict>,
    pool_metadata: &str,
    method: Wrap<InverseMethod>,
    threads: Option<usize>,
    progress: Option<PyObject>,
) -> PyResult<Made<'py>> {
    let s = &structure.inner;
    let (method, threads) = (method.0, thread_count(threads)?);
    let (pool, pool_meta) = pool_input(structure, pool_columns, pool_valid, pool_metadata)?;
    let effort = pool.len().saturating_mul(s.dof());
    run_job(py, effort, progress, |_, progress| {
        jobs::inverse_job(s, &pool, &pool_meta, method, threads, progress)
    })
}

/// Checks that `path` can be written (its directory exists; unless `overwrite`, it does not).
/// Reads and checks a dataset file of one of `kinds` with the one Rust reader
/// (`dataset::parquet::read_table`): `(structure, (columns, valid, metadata))`.
#[pyfunction]
#[pyo3(signature = (argument, path, kinds, structure=None))]
fn read_dataset<'py>(
    py: Python<'py>,
    argument: &str,
    path: PathBuf,
    kinds: Vec<Wrap<Kind>>,
    structure: Option<&PyStructure>,
) -> PyResult<(PyStructure, Made<'py>)> {
    let kinds: Vec<Kind> = kinds.into_iter().map(|k| k.0).collect();
    let given = structure.map(|s| s.inner.as_ref());
    let (s, table, metadata) =
        py.allow_threads(|| crate::dataset::parquet::read_table(argument, &path, &kinds, given))?;
    let made = to_python(py, Dataset { table, metadata })?;
    Ok((PyStructure { inner: Arc::new(s) }, made))
}

#[pyfunction]
fn check_destination(argument: &str, path: PathBuf, overwrite: bool) -> PyResult<()> {
    Ok(files::check_destination(argument, &path, overwrite)?)
}

/// Checks that `path` is a regular file before it is opened (a FIFO would block).
#[pyfunction]
fn check_regular_file(argument: &str, path: PathBuf) -> PyResult<()> {
    Ok(files::check_regular_file(argument, &path)?)
}

/// Creates a new empty temporary file beside `path`; returns its path.
#[pyfunction]
fn create_temp(argument: &str, path: PathBuf) -> PyResult<PathBuf> {
    Ok(files::create_temp(argument, &path)?.0)
}

/// Moves the complete temporary file `tmp` to `path`: exclusively (fails if `path` exists)
/// unless `overwrite`; removes `tmp` either way.
#[pyfunction]
fn publish(argument: &str, tmp: PathBuf, path: PathBuf, overwrite: bool) -> PyResult<()> {
    Ok(files::publish(argument, &tmp, &path, overwrite)?)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(read_dataset, m)?)?;
    m.add_function(wrap_pyfunction!(check_destination, m)?)?;
    m.add_function(wrap_pyfunction!(check_regular_file, m)?)?;
    m.add_function(wrap_pyfunction!(create_temp, m)?)?;
    m.add_function(wrap_pyfunction!(publish, m)?)?;
    m.add_function(wrap_pyfunction!(structure_from_spec, m)?)?;
    m.add_function(wrap_pyfunction!(read_structure_file, m)?)?;
    m.add_function(wrap_pyfunction!(write_structure_file, m)?)?;
    m.add_function(wrap_pyfunction!(pool_job, m)?)?;
    m.add_function(wrap_pyfunction!(openings_job, m)?)?;
    m.add_function(wrap_pyfunction!(inverse_job, m)?)?;
    m.add_function(wrap_pyfunction!(dataset_schema, m)?)?;
    m.add_function(wrap_pyfunction!(check_columns, m)?)?;
    m.add_function(wrap_pyfunction!(seal_metadata, m)?)?;
    m.add_function(wrap_pyfunction!(verify_content, m)?)?;
    m.add_function(wrap_pyfunction!(parse_metadata, m)?)?;
    m.add_function(wrap_pyfunction!(check_pool_identity, m)?)?;
    m.add_function(wrap_pyfunction!(parse_width_range, m)?)?;
    Ok(())
}
