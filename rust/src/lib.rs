//! Tensegrity statics: model, energy, damped-Newton equilibrium, opening geometry and
//! dataset generation. Pure Rust; the Python bindings live in `python` (feature `python`).

pub mod batch;
pub mod dataset;
pub mod energy;
pub mod equilibrium;
pub mod error;
pub mod fitting;
pub mod geometry;
pub(crate) mod hull;
pub mod kinematics;
pub mod lanes;
pub mod linsolve;
pub mod lm;
pub mod lockstep;
pub mod morph;
mod names;
pub mod presets;
pub mod reachable;
pub mod sensitivity;
pub mod structure;
pub mod structure_file;
pub mod validity;
pub mod window;

#[cfg(feature = "python")]
mod python;

pub use error::{InputError, Result};
pub use presets::{prism, six_bar};
pub use structure::{Member, MemberKind, Structure};
