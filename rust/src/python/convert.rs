//! Conversion of named enums across the boundary (polars' `Wrap<T>` pattern): a Python
//! `str` argument becomes the enum through its one `FromStr` (an unknown name raises
//! `TensegrityInputError` naming the argument and the choices); the enum goes back out as
//! its snake_case name.

use crate::error::InputError;
use pyo3::prelude::*;
use std::str::FromStr;

/// A Rust enum as a Python `str` argument.
pub(crate) struct Wrap<T>(pub T);

impl<'py, T: FromStr<Err = InputError>> FromPyObject<'py> for Wrap<T> {
    fn extract_bound(ob: &Bound<'py, PyAny>) -> PyResult<Self> {
        let name: String = ob.extract()?;
        Ok(Wrap(name.parse::<T>()?))
    }
}
