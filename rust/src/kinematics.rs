//! Inverse kinematics (paper eq. 4-6): actuated rest lengths `u = B rho` (the others held,
//! `N rho` constant) whose stable equilibrium brings the output `y = C r` to a target.
//!
//! Levenberg-Marquardt (`lm`) on `|target - C r(u)|^2` with the implicit-function Jacobian
//! of `sensitivity`. Each trial is solved warm-started from the last accepted equilibrium,
//! so the robot stays on one equilibrium branch; a trial that is unstable, unconverged or
//! no better raises the damping. An unreachable target ends at the closest stable result.

use crate::equilibrium::{SolverSettings, Workspace};
use crate::error::{check_finite, InputError, Result};
use crate::lm::{check_iterations, minimise, LmProblem};
use crate::morph::advance;
use crate::sensitivity::equilibrium_jacobian;
use crate::structure::Structure;
use crate::validity::check_bounds;
use nalgebra::{DMatrix, DVector};

#[derive(Clone, Debug)]
pub struct IkSettings {
    /// Stop when `|target - y|` (Euclidean) is at most `tol`.
    pub tol: f64,
    pub max_iter: usize,
    /// Actuated rest lengths are kept at or above this.
    pub min_rest_length: f64,
    /// Actuated rest lengths are kept within this range (actuator limits);
    /// [`IkSettings::for_structure`] takes the structure's.
    pub bounds: (f64, f64),
    pub solver: SolverSettings,
}

impl Default for IkSettings {
    fn default() -> Self {
        Self {
            tol: 1e-8,
            max_iter: 50,
            min_rest_length: 1e-3,
            bounds: (0.0, f64::INFINITY),
            solver: SolverSettings::default(),
        }
    }
}

impl IkSettings {
    /// The defaults with the structure's actuator limits as bounds.
    pub fn for_structure(structure: &Structure) -> Self {
        Self {
            bounds: structure.actuator_limits(),
            ..Self::default()
        }
    }

    /// The range every actuated rest length is kept in: the bounds, raised to the minimum.
    fn range(&self) -> (f64, f64) {
        (self.bounds.0.max(self.min_rest_length), self.bounds.1)
    }

    /// The one check of IK settings, called by every entry point before any solve.
    pub fn validate(&self, structure: &Structure) -> Result<()> {
        if !(self.tol.is_finite() && self.tol > 0.0) {
            return Err(InputError::new(
                "tol",
                format!("must be finite and > 0, got {}", self.tol),
            ));
        }
        if !(self.min_rest_length.is_finite() && self.min_rest_length >= 0.0) {
            return Err(InputError::new(
                "min_rest_length",
                format!("must be finite and >= 0, got {}", self.min_rest_length),
            ));
        }
        check_bounds("bounds", self.bounds)?;
        if self.range().0 >= self.range().1 {
            return Err(InputError::new(
                "min_rest_length",
                format!(
                    "{} is at or above the upper bound {}",
                    self.min_rest_length, self.bounds.1
                ),
            ));
        }
        check_iterations(self.max_iter)?;
        self.solver.validate(structure)
    }
}

#[derive(Clone, Debug)]
pub struct IkResult {
    pub rest_lengths: Vec<f64>,
    /// Body-frame equilibrium at `rest_lengths`.
    pub positions: Vec<f64>,
    pub output: Vec<f64>,
    pub residual: f64,
    pub iterations: usize,
    /// `residual <= tol` at a valid configuration (`stable`).
    pub converged: bool,
    /// The start, and so every accepted step, is converged, stable, taut and rods clear.
    pub stable: bool,
}

fn apply(c: &[f64], x: &[f64]) -> Vec<f64> {
    c.chunks_exact(x.len())
        .map(|row| row.iter().zip(x).map(|(a, b)| a * b).sum())
        .collect()
}

fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| (p - q).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// Checks the output matrix (p x 3n, row-major) and the target (p).
pub fn check_ik_input(
    structure: &Structure,
    target: &[f64],
    output_matrix: &[f64],
    initial_rest: &[f64],
) -> Result<()> {
    let dof = structure.dof();
    if target.is_empty() || output_matrix.len() != target.len() * dof {
        return Err(InputError::new(
            "output_matrix",
            format!(
                "must have shape ({}, {dof}) for a target of {} values, got {} entries",
                target.len(),
                target.len(),
                output_matrix.len()
            ),
        ));
    }
    check_finite("target", target)?;
    check_finite("output_matrix", output_matrix)?;
    structure.check_rest_lengths("initial_rest_lengths", initial_rest)?;
    if initial_rest.len() != structure.num_members() {
        return Err(InputError::new(
            "initial_rest_lengths",
            "must hold one sample",
        ));
    }
    if structure.actuated_indices().is_empty() {
        return Err(InputError::new("structure", "has no actuated members"));
    }
    Ok(())
}

/// An accepted IK iterate.
struct IkState {
    rest: Vec<f64>,
    x: Vec<f64>,
    output: Vec<f64>,
    residual: f64,
}

/// `|target - C r(u)|` over the actuated rest lengths.
struct IkProblem<'a> {
    structure: &'a Structure,
    target: &'a [f64],
    output_matrix: &'a [f64],
    actuated: Vec<usize>,
    settings: &'a IkSettings,
    ws: &'a mut Workspace,
}

impl LmProblem for IkProblem<'_> {
    type State = IkState;

    fn rest<'s>(&self, state: &'s IkState) -> &'s [f64] {
        &state.rest
    }

    fn cost(&self, state: &IkState) -> f64 {
        state.residual
    }

    fn done(&self, state: &IkState) -> bool {
        state.residual <= self.settings.tol
    }

    fn linearise(&mut self, state: &IkState) -> Option<(DMatrix<f64>, DVector<f64>)> {
        let (s, dof) = (self.structure, self.structure.dof());
        let jac = equilibrium_jacobian(s, &state.rest, &state.x, &self.actuated, self.ws)?;
        // J = C * d r / d u  (p x k)
        let p = self.target.len();
        let j = DMatrix::from_fn(p, self.actuated.len(), |row, col| {
            let c = &self.output_matrix[row * dof..(row + 1) * dof];
            c.iter()
                .zip(&jac[col * dof..(col + 1) * dof])
                .map(|(a, b)| a * b)
                .sum::<f64>()
        });
        let error =
            DVector::from_iterator(p, self.target.iter().zip(&state.output).map(|(t, y)| t - y));
        Some((j, error))
    }

    fn trial(&mut self, from: &IkState, rest: Vec<f64>) -> Option<IkState> {
        let mut x = from.x.clone();
        let (bounds, solver) = (self.settings.range(), &self.settings.solver);
        let check = advance(self.structure, &rest, &mut x, bounds, solver, self.ws);
        let output = apply(self.output_matrix, &x);
        let residual = distance(self.target, &output);
        check.physical().then_some(IkState {
            rest,
            x,
            output,
            residual,
        })
    }
}

/// Inverse kinematics from `initial_rest` (validated with `check_ik_input`).
pub fn inverse_kinematics(
    structure: &Structure,
    target: &[f64],
    output_matrix: &[f64],
    initial_rest: &[f64],
    settings: &IkSettings,
    ws: &mut Workspace,
) -> IkResult {
    // The start obeys the same range as every step: actuated rest lengths within it.
    let bounds = settings.range();
    let mut rest = initial_rest.to_vec();
    for i in structure.actuated_indices() {
        rest[i] = rest[i].clamp(bounds.0, bounds.1);
    }
    let mut x = structure.nominal_positions().to_vec();
    let stable = advance(structure, &rest, &mut x, bounds, &settings.solver, ws).physical();
    let output = apply(output_matrix, &x);
    let start = IkState {
        residual: distance(target, &output),
        rest,
        x,
        output,
    };
    let mut problem = IkProblem {
        structure,
        target,
        output_matrix,
        actuated: structure.actuated_indices(),
        settings,
        ws,
    };
    // An invalid start has no valid branch to follow: it is returned as it is.
    let max_iter = if stable { settings.max_iter } else { 0 };
    let run = minimise(structure, &mut problem, start, bounds, max_iter, |_| {});
    let end = run.state;
    IkResult {
        converged: stable && end.residual <= settings.tol,
        rest_lengths: end.rest,
        positions: end.x,
        output: end.output,
        residual: end.residual,
        iterations: run.iterations,
        stable,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::equilibrium::solve;
    use crate::presets::six_bar;

    #[test]
    fn a_start_below_the_minimum_rest_length_is_moved_up_to_it() {
        let s = six_bar();
        let mut ws = Workspace::new(&s);
        let c: Vec<f64> = (0..s.dof()).map(|k| f64::from(u8::from(k == 2))).collect();
        let target = [s.nominal_positions()[2] - 0.02];
        let mut start = s.rest_lengths();
        start[..24].fill(0.0);
        let settings = IkSettings::default();
        let out = inverse_kinematics(&s, &target, &c, &start, &settings, &mut ws);
        for i in s.actuated_indices() {
            assert!(
                out.rest_lengths[i] >= settings.min_rest_length,
                "{i}: {}",
                out.rest_lengths[i]
            );
        }
    }

    #[test]
    fn settings_validate_names_the_bad_field() {
        let s = six_bar();
        assert!(IkSettings::default().validate(&s).is_ok());
        let bad = |settings: IkSettings| settings.validate(&s).unwrap_err().argument;
        let d = IkSettings::default;
        assert_eq!(bad(IkSettings { tol: 0.0, ..d() }), "tol");
        assert_eq!(
            bad(IkSettings {
                tol: f64::NAN,
                ..d()
            }),
            "tol"
        );
        let negative = IkSettings {
            min_rest_length: -1e-3,
            ..d()
        };
        assert_eq!(bad(negative), "min_rest_length");
        let many = IkSettings {
            max_iter: u32::MAX as usize + 1,
            ..d()
        };
        assert_eq!(bad(many), "max_iter");
        let mut solver = IkSettings::default();
        solver.solver.max_iter = 0;
        assert_eq!(bad(solver), "max_iter");
    }

    fn selector(s: &Structure, nodes: &[usize]) -> Vec<f64> {
        let mut c = vec![0.0; nodes.len() * 3 * s.dof()];
        for (r, &n) in nodes.iter().enumerate() {
            for a in 0..3 {
                c[(3 * r + a) * s.dof() + 3 * n + a] = 1.0;
            }
        }
        c
    }

    #[test]
    fn reaches_a_target_made_from_known_rest_lengths() {
        let s = six_bar();
        let mut ws = Workspace::new(&s);
        let mut known = s.rest_lengths();
        for (k, r) in known.iter_mut().take(24).enumerate() {
            *r += 0.04 * ((k as f64) * 0.7).cos();
        }
        let mut x = s.nominal_positions().to_vec();
        solve(&s, &known, &mut x, &SolverSettings::default(), &mut ws);
        let c = selector(&s, &[0, 3, 7]);
        let target = apply(&c, &x);
        let result = inverse_kinematics(
            &s,
            &target,
            &c,
            &s.rest_lengths(),
            &IkSettings::default(),
            &mut ws,
        );
        assert!(result.converged && result.stable, "{result:?}");
        assert!(distance(&apply(&c, &result.positions), &target) <= 1e-8);
    }

    #[test]
    fn an_unreachable_target_returns_the_closest_stable_result() {
        let s = six_bar();
        let mut ws = Workspace::new(&s);
        let c = selector(&s, &[0]);
        let target = [5.0, 5.0, 5.0];
        let start = distance(&target, &apply(&c, s.nominal_positions()));
        let result = inverse_kinematics(
            &s,
            &target,
            &c,
            &s.rest_lengths(),
            &IkSettings::default(),
            &mut ws,
        );
        assert!(!result.converged && result.stable);
        assert!(result.residual < start);
    }
}
