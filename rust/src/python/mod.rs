//! pyo3 bindings: conversion and errors only, no logic. Compiled as `tensegrity_rs._core`.

mod convert;
mod dataset;
mod equilibrium;
mod geometry;
mod kinematics;
mod morph;
mod reachable;
mod settings;
mod structure;

use crate::error::InputError;
use numpy::{PyArray1, PyArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

pyo3::create_exception!(
    tensegrity_rs._core,
    TensegrityInputError,
    PyValueError,
    "Bad input: the message names the argument and what is wrong with it."
);

impl From<InputError> for PyErr {
    fn from(e: InputError) -> PyErr {
        TensegrityInputError::new_err(e.to_string())
    }
}

pub(crate) use crate::batch::thread_count;
use crate::batch::Cancel;
use std::sync::atomic::{AtomicBool, Ordering};

/// How often a call that released the GIL looks for Ctrl-C.
const SIGNAL_POLL: std::time::Duration = std::time::Duration::from_millis(50);
/// Work estimated below this (about a millisecond at most) runs without signal checks.
const INLINE_EFFORT: usize = 1 << 20;

/// Runs `work` on a worker thread with the GIL released while this thread checks for
/// pending Python signals every 50 ms. On Ctrl-C (or any signal handler that raises) the
/// `Cancel` handed to `work` is set, the work stops at its next check, and the handler's
/// exception (KeyboardInterrupt) is returned instead of the result. `effort` estimates the
/// work (samples x iterations x coordinates, say): below [`INLINE_EFFORT`], or when no
/// thread can be started, `work` runs here without the checks, which would cost more
/// (a thread start, tens of microseconds) than it saves.
pub(crate) fn interruptible<T, F>(py: Python<'_>, effort: usize, work: F) -> PyResult<T>
where
    T: Send,
    F: Fn(&Cancel) -> T + Send + Sync,
{
    if effort < INLINE_EFFORT {
        return Ok(py.allow_threads(|| work(&Cancel::default())));
    }
    let (cancel, caller, work) = (Cancel::new(), std::thread::current(), &work);
    let done = AtomicBool::new(false);
    std::thread::scope(|scope| {
        let spawned = std::thread::Builder::new().spawn_scoped(scope, || {
            let out = work(&cancel);
            done.store(true, Ordering::Release);
            caller.unpark();
            out
        });
        let Ok(handle) = spawned else {
            return Ok(py.allow_threads(|| work(&cancel)));
        };
        let mut raised = None;
        // `done` wakes us at once; `is_finished` ends the wait if `work` panicked.
        while !done.load(Ordering::Acquire) && !handle.is_finished() {
            py.allow_threads(|| std::thread::park_timeout(SIGNAL_POLL));
            if raised.is_none() {
                if let Err(e) = py.check_signals() {
                    cancel.cancel();
                    raised = Some(e);
                }
            }
        }
        let out = handle
            .join()
            .unwrap_or_else(|e| std::panic::resume_unwind(e));
        raised.map_or(Ok(out), Err)
    })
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
    m.add("MAX_THREADS", crate::batch::MAX_THREADS)?;
    m.add("MAX_PRISM_STRUTS", crate::presets::MAX_PRISM_STRUTS)?;
    m.add("SPREAD_FRACTION", crate::structure::SPREAD_FRACTION)?;
    structure::register(m)?;
    equilibrium::register(m)?;
    dataset::register(m)?;
    kinematics::register(m)?;
    morph::register(m)?;
    reachable::register(m)?;
    geometry::register(m)?;
    settings::register(m)?;
    Ok(())
}
