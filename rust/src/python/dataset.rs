use super::equilibrium::flat;
use super::structure::PyStructure;
use super::{array, interruptible, thread_count};
use crate::dataset::files;
use crate::dataset::table::{self, Column, ColumnType, Kind, Table, Values};
use crate::dataset::{
    self, AuthorsSettings, Cursor, Distribution, OpeningsSampling, PoolJob, Shard,
};
use crate::equilibrium::SolverSettings;
use crate::error::InputError;
use crate::fitting::Criterion;
use numpy::{PyArray1, PyReadonlyArray1, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use std::sync::Arc;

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
    Kind::parse(meta["kind"].as_str().unwrap_or("")).map_err(|e| InputError::new("metadata", e))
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
fn dataset_schema(kind: &str, structure: &PyStructure) -> PyResult<Vec<(String, String, bool)>> {
    let kind = Kind::parse(kind).map_err(|e| InputError::new("kind", e))?;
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
    kind: &str,
    structure: &PyStructure,
    columns: Vec<(String, String)>,
) -> PyResult<()> {
    let kind = Kind::parse(kind).map_err(|e| InputError::new("kind", e))?;
    table::check_columns(kind, &structure.inner, &columns)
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

/// A structure preset by name (`six-bar`, `prism-P`).
#[pyfunction]
fn structure_preset(name: &str) -> PyResult<PyStructure> {
    Ok(PyStructure {
        inner: Arc::new(dataset::preset(name)?),
    })
}

/// The `(start, stop)` global indices of a job of `count` that shard `spec` covers.
#[pyfunction]
#[pyo3(signature = (count, spec=None))]
fn shard_range(count: usize, spec: Option<&str>) -> PyResult<(usize, usize)> {
    let r = dataset::job_range(count, shard(spec)?);
    Ok((r.start, r.end))
}

/// Samples and solves global samples `start..stop`: a dict of numpy columns.
#[pyfunction]
#[pyo3(signature = (structure, spread, seed, start, stop, tol, max_iter, threads))]
#[allow(clippy::too_many_arguments)]
fn generate_pool_chunk<'py>(
    py: Python<'py>,
    structure: &PyStructure,
    spread: f64,
    seed: u64,
    start: usize,
    stop: usize,
    tol: f64,
    max_iter: usize,
    threads: Option<usize>,
) -> PyResult<Bound<'py, PyDict>> {
    let s = &structure.inner;
    let threads = thread_count(threads)?;
    let settings = SolverSettings {
        tol,
        max_iter,
        ..SolverSettings::default()
    };
    let effort = (stop.saturating_sub(start)).saturating_mul(max_iter.saturating_mul(s.dof()));
    let p = interruptible(py, effort, |cancel| {
        let settings = SolverSettings {
            cancel: cancel.clone(),
            ..settings.clone()
        };
        dataset::generate_pool(s, spread, seed, start..stop.max(start), &settings, threads)
    })??;
    let b = p.len();
    let out = PyDict::new(py);
    out.set_item("sample_id", PyArray1::from_vec(py, p.sample_id))?;
    out.set_item(
        "rest_lengths",
        array(py, p.rest_lengths, &[b, s.num_members()])?,
    )?;
    out.set_item("positions", array(py, p.positions, &[b, s.dof()])?)?;
    out.set_item("converged", PyArray1::from_vec(py, p.converged))?;
    out.set_item("stable", PyArray1::from_vec(py, p.stable))?;
    out.set_item("iterations", PyArray1::from_vec(py, p.iterations))?;
    out.set_item("residual", PyArray1::from_vec(py, p.residual))?;
    out.set_item("energy", PyArray1::from_vec(py, p.energy))?;
    Ok(out)
}

/// The metadata JSON of a pool file (the same text the CLI writes), without its content
/// fields: `seal_metadata` adds them.
#[pyfunction]
#[pyo3(signature = (structure, spread, seed, count, shard_spec, tol, max_iter))]
fn pool_metadata(
    structure: &PyStructure,
    spread: f64,
    seed: u64,
    count: usize,
    shard_spec: Option<&str>,
    tol: f64,
    max_iter: usize,
) -> PyResult<String> {
    let job = PoolJob {
        spread,
        seed,
        count,
        shard: shard(shard_spec)?,
    };
    let settings = SolverSettings {
        tol,
        max_iter,
        ..SolverSettings::default()
    };
    Ok(dataset::pool_metadata(&structure.inner, &job, &settings).to_string())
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
    Ok(dataset::check_pool_identity(argument, &labels, &pool)?)
}

fn bools<'a>(name: &str, a: &'a PyReadonlyArray1<'_, bool>) -> Result<&'a [bool], InputError> {
    a.as_slice()
        .map_err(|_| InputError::new(name, "must be a contiguous 1-D bool array"))
}

/// Samples global openings `start..stop` against a pool: `(directions (K, 3), widths (K,))`.
#[pyfunction]
#[pyo3(signature = (structure, pool_positions, usable, seed, start, stop, threads))]
#[allow(clippy::too_many_arguments)]
fn sample_openings<'py>(
    py: Python<'py>,
    structure: &PyStructure,
    pool_positions: PyReadonlyArrayDyn<'_, f64>,
    usable: PyReadonlyArray1<'_, bool>,
    seed: u64,
    start: usize,
    stop: usize,
    threads: Option<usize>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let (x, ok) = (
        flat("pool_positions", &pool_positions)?,
        bools("usable", &usable)?,
    );
    let threads = thread_count(threads)?;
    let (d, w) = py.allow_threads(|| {
        dataset::sample_openings(
            &structure.inner,
            x,
            ok,
            seed,
            start..stop.max(start),
            threads,
        )
    })?;
    let k = w.len();
    Ok((array(py, d, &[k, 3])?, array(py, w, &[k])?))
}

/// Checks a sampled openings job's options: `None` for `tight`, `(width_range, max_draws)`
/// with the defaults filled in for `authors`.
#[pyfunction]
#[pyo3(signature = (distribution, count, width_range=None, max_draws=None))]
fn openings_settings(
    distribution: &str,
    count: usize,
    width_range: Option<(f64, f64)>,
    max_draws: Option<u64>,
) -> PyResult<Option<((f64, f64), u64)>> {
    let settings = Distribution::parse(distribution)?.settings(count, width_range, max_draws)?;
    Ok(settings.map(|s| (s.width_range, s.max_draws)))
}

/// Reads a width range written `LO,HI` and checks it.
#[pyfunction]
fn parse_width_range(text: &str) -> PyResult<(f64, f64)> {
    Ok(dataset::parse_width_range(text)?)
}

/// The authors' openings with kept index `start..stop`, from `cursor = (candidate, kept)`:
/// `(directions (K, 3), widths (K,), first candidate, cursor after)`.
#[pyfunction]
#[pyo3(signature = (structure, pool_positions, usable, seed, width_range, max_draws, clearance, cursor, start, stop, threads))]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
fn sample_authors_openings<'py>(
    py: Python<'py>,
    structure: &PyStructure,
    pool_positions: PyReadonlyArrayDyn<'_, f64>,
    usable: PyReadonlyArray1<'_, bool>,
    seed: u64,
    width_range: (f64, f64),
    max_draws: u64,
    clearance: f64,
    cursor: (u64, u64),
    start: usize,
    stop: usize,
    threads: Option<usize>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>, u64, (u64, u64))> {
    let (x, ok) = (
        flat("pool_positions", &pool_positions)?,
        bools("usable", &usable)?,
    );
    let threads = thread_count(threads)?;
    let settings = AuthorsSettings {
        width_range,
        max_draws,
    };
    let cursor = Cursor {
        candidate: cursor.0,
        kept: cursor.1,
    };
    let out = py.allow_threads(|| {
        dataset::sample_authors_openings(
            &structure.inner,
            x,
            ok,
            seed,
            &settings,
            clearance,
            cursor,
            start..stop.max(start),
            threads,
        )
    })?;
    let k = out.widths.len();
    Ok((
        array(py, out.directions, &[k, 3])?,
        array(py, out.widths, &[k])?,
        out.start,
        (out.cursor.candidate, out.cursor.kept),
    ))
}

/// Direct fitting: `(directions (K, 3) normalised, pool row (K,) or -1, label width (K,) or
/// NaN)`.
#[pyfunction]
#[pyo3(signature = (structure, pool_rest_lengths, pool_positions, usable, directions, widths, criterion, clearance, threads))]
#[allow(clippy::too_many_arguments)]
fn label_openings<'py>(
    py: Python<'py>,
    structure: &PyStructure,
    pool_rest_lengths: PyReadonlyArrayDyn<'_, f64>,
    pool_positions: PyReadonlyArrayDyn<'_, f64>,
    usable: PyReadonlyArray1<'_, bool>,
    directions: PyReadonlyArrayDyn<'_, f64>,
    widths: PyReadonlyArrayDyn<'_, f64>,
    criterion: &str,
    clearance: f64,
    threads: Option<usize>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let criterion = criterion.parse::<Criterion>()?;
    let rest = flat("pool_rest_lengths", &pool_rest_lengths)?;
    let x = flat("pool_positions", &pool_positions)?;
    let ok = bools("usable", &usable)?;
    let (d, w) = (flat("directions", &directions)?, flat("widths", &widths)?);
    let threads = thread_count(threads)?;
    let (d, labels) = py.allow_threads(|| {
        dataset::label_openings(
            &structure.inner,
            rest,
            x,
            ok,
            d,
            w,
            criterion,
            clearance,
            threads,
        )
    })?;
    let k = labels.len();
    let index: Vec<i64> = labels
        .iter()
        .map(|l| l.map_or(-1, |(i, _)| i as i64))
        .collect();
    let label_width: Vec<f64> = labels
        .iter()
        .map(|l| l.map_or(f64::NAN, |(_, w)| w))
        .collect();
    Ok((
        array(py, d, &[k, 3])?,
        PyArray1::from_vec(py, index).into_any(),
        array(py, label_width, &[k])?,
    ))
}

/// Inverse fitting of (B, 3n) positions: `(directions (B, 3), widths (B,))`.
#[pyfunction]
fn inverse_openings<'py>(
    py: Python<'py>,
    structure: &PyStructure,
    positions: PyReadonlyArrayDyn<'_, f64>,
    method: &str,
    threads: Option<usize>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let method = dataset::InverseMethod::parse(method)?;
    let x = flat("positions", &positions)?;
    let threads = thread_count(threads)?;
    let (d, w) =
        py.allow_threads(|| dataset::inverse_openings(&structure.inner, x, method, threads))?;
    let k = w.len();
    Ok((array(py, d, &[k, 3])?, array(py, w, &[k])?))
}

/// The metadata JSON of a direct-fitting openings file made from the pool `pool_metadata`,
/// without its content fields (`seal_metadata`). `distribution` is `given`, `tight` or `authors`; `authors` also takes `width_range`,
/// `max_draws` and `candidates = (start, stop)`.
#[pyfunction]
#[pyo3(signature = (structure, pool_metadata, count, seed, shard_spec, criterion, clearance, distribution, width_range=None, max_draws=None, candidates=None))]
#[allow(clippy::too_many_arguments)]
fn openings_metadata(
    structure: &PyStructure,
    pool_metadata: &str,
    count: usize,
    seed: u64,
    shard_spec: Option<&str>,
    criterion: &str,
    clearance: f64,
    distribution: &str,
    width_range: Option<(f64, f64)>,
    max_draws: Option<u64>,
    candidates: Option<(u64, u64)>,
) -> PyResult<String> {
    let criterion = criterion.parse::<Criterion>()?;
    let sampling = match distribution {
        "given" => OpeningsSampling::Given,
        name => match Distribution::parse(name)?.settings(count, width_range, max_draws)? {
            None => OpeningsSampling::Tight,
            Some(settings) => {
                let (lo, hi) = candidates
                    .ok_or_else(|| InputError::new("candidates", "is required for 'authors'"))?;
                OpeningsSampling::Authors {
                    settings,
                    candidates: lo..hi,
                }
            }
        },
    };
    let job = dataset::OpeningsJob {
        count,
        seed,
        shard: shard(shard_spec)?,
        criterion: dataset::criterion_name(criterion).to_string(),
        clearance,
        sampling,
    };
    let pool = parse_json("pool", pool_metadata)?;
    Ok(dataset::openings_metadata(&structure.inner, &pool, &job).to_string())
}

/// The metadata JSON of an inverse-fitting file made from the pool `pool_metadata`, without
/// its content fields (`seal_metadata`).
#[pyfunction]
fn inverse_metadata(
    structure: &PyStructure,
    pool_metadata: &str,
    method: &str,
) -> PyResult<String> {
    let method = dataset::InverseMethod::parse(method)?;
    let pool = parse_json("pool", pool_metadata)?;
    Ok(dataset::inverse_metadata(&structure.inner, &pool, method.name()).to_string())
}

/// Checks that `path` can be written (its directory exists; unless `overwrite`, it does not).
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
    m.add_function(wrap_pyfunction!(check_destination, m)?)?;
    m.add_function(wrap_pyfunction!(check_regular_file, m)?)?;
    m.add_function(wrap_pyfunction!(create_temp, m)?)?;
    m.add_function(wrap_pyfunction!(publish, m)?)?;
    m.add_function(wrap_pyfunction!(structure_preset, m)?)?;
    m.add_function(wrap_pyfunction!(shard_range, m)?)?;
    m.add_function(wrap_pyfunction!(generate_pool_chunk, m)?)?;
    m.add_function(wrap_pyfunction!(dataset_schema, m)?)?;
    m.add_function(wrap_pyfunction!(check_columns, m)?)?;
    m.add_function(wrap_pyfunction!(seal_metadata, m)?)?;
    m.add_function(wrap_pyfunction!(verify_content, m)?)?;
    m.add_function(wrap_pyfunction!(pool_metadata, m)?)?;
    m.add_function(wrap_pyfunction!(parse_metadata, m)?)?;
    m.add_function(wrap_pyfunction!(check_pool_identity, m)?)?;
    m.add_function(wrap_pyfunction!(sample_openings, m)?)?;
    m.add_function(wrap_pyfunction!(openings_settings, m)?)?;
    m.add_function(wrap_pyfunction!(parse_width_range, m)?)?;
    m.add_function(wrap_pyfunction!(sample_authors_openings, m)?)?;
    m.add_function(wrap_pyfunction!(label_openings, m)?)?;
    m.add_function(wrap_pyfunction!(inverse_openings, m)?)?;
    m.add_function(wrap_pyfunction!(openings_metadata, m)?)?;
    m.add_function(wrap_pyfunction!(inverse_metadata, m)?)?;
    Ok(())
}
