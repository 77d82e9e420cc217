//! One error type for every bad input the crate can see.

use std::fmt;

/// A problem with an argument, named so the caller can fix it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct InputError {
    /// The argument at fault, as the caller spelled it (`rest_lengths`, `members`, ...).
    pub argument: String,
    /// What is wrong with it.
    pub problem: String,
}

impl InputError {
    pub fn new(argument: impl Into<String>, problem: impl Into<String>) -> Self {
        Self {
            argument: argument.into(),
            problem: problem.into(),
        }
    }
}

impl fmt::Display for InputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.argument, self.problem)
    }
}

impl std::error::Error for InputError {}

pub type Result<T> = std::result::Result<T, InputError>;

/// Checks that every value is finite; names the first offending index.
pub fn check_finite(argument: &str, values: &[f64]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(k) => Err(InputError::new(
            argument,
            format!("value at flat index {k} is {} (must be finite)", values[k]),
        )),
    }
}

/// Checks a flat buffer holds `count` records of `stride` values.
pub fn check_len(argument: &str, values: &[f64], stride: usize, what: &str) -> Result<usize> {
    if stride == 0 || !values.len().is_multiple_of(stride) {
        return Err(InputError::new(
            argument,
            format!(
                "has {} values, not a multiple of {stride} ({what})",
                values.len()
            ),
        ));
    }
    Ok(values.len() / stride)
}
