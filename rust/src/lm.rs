//! One Levenberg-Marquardt loop over the actuated rest lengths, shared by inverse kinematics
//! and morph repair.
//!
//! Each iteration linearises the problem's residual `r` in the actuated rest lengths (plus
//! optional free columns, e.g. a slab centre, that are re-estimated at every linearisation
//! and so not carried over), solves `(J^T J + lambda s I) d = J^T r` with `s` the largest
//! diagonal entry of `J^T J`, projects the new rest lengths into the actuator range and
//! asks the problem for the trial (a warm-started equilibrium). A trial is accepted only
//! when the problem admits it and its cost is lower; then `lambda` shrinks threefold,
//! otherwise it grows tenfold. The loop stops when the problem is done, after `max_iter`
//! iterations, when no Jacobian exists, or when no damping up to `MAX_DAMPING` helps.

use crate::structure::Structure;
use nalgebra::{DMatrix, DVector};

/// Damping of the first iteration, relative to the largest diagonal entry of `J^T J`.
const INITIAL_DAMPING: f64 = 1e-4;
/// Floor after accepted steps: near the solution the step is plain Gauss-Newton.
const MIN_DAMPING: f64 = 1e-9;
/// Above this the step is shorter than round-off can tell: no step helps.
const MAX_DAMPING: f64 = 1e12;

/// What the loop needs from a problem over rest lengths.
pub trait LmProblem {
    /// An accepted iterate: rest lengths with their equilibrium and whatever the cost needs.
    type State;
    /// Full rest lengths of a state.
    fn rest<'s>(&self, state: &'s Self::State) -> &'s [f64];
    /// The objective that an accepted step must lower.
    fn cost(&self, state: &Self::State) -> f64;
    /// Stop: the state is good enough.
    fn done(&self, state: &Self::State) -> bool;
    /// Residual `r` and its Jacobian in the actuated rest lengths (first columns, in
    /// `Structure::actuated_indices` order) and any free columns after them; the step
    /// minimises `|r - J d|^2`. None when no Jacobian exists (e.g. an unstable state).
    fn linearise(&mut self, state: &Self::State) -> Option<(DMatrix<f64>, DVector<f64>)>;
    /// The trial at `rest`, continued from `from`; None when not admissible.
    fn trial(&mut self, from: &Self::State, rest: Vec<f64>) -> Option<Self::State>;
}

/// Where the loop stopped: the last accepted state and the iterations spent.
pub struct LmRun<S> {
    pub state: S,
    pub iterations: usize,
}

/// Minimises the problem from `state`. Only actuated rest lengths change, each clamped into
/// `bounds`; every accepted state is passed to `on_accept` in order.
pub fn minimise<P: LmProblem>(
    structure: &Structure,
    problem: &mut P,
    mut state: P::State,
    bounds: (f64, f64),
    max_iter: usize,
    mut on_accept: impl FnMut(&P::State),
) -> LmRun<P::State> {
    let actuated = structure.actuated_indices();
    let mut damping = INITIAL_DAMPING;
    let mut iterations = 0;
    while !problem.done(&state) && iterations < max_iter {
        iterations += 1;
        let Some((jacobian, residual)) = problem.linearise(&state) else {
            break;
        };
        let columns = jacobian.ncols();
        let jtj = jacobian.transpose() * &jacobian;
        let jtr = jacobian.transpose() * residual;
        let scale = jtj.diagonal().max().max(f64::MIN_POSITIVE);
        let cost = problem.cost(&state);
        let mut accepted = None;
        while damping < MAX_DAMPING {
            let system = &jtj + DMatrix::identity(columns, columns) * (damping * scale);
            let Some(step) = system.cholesky().map(|f| f.solve(&jtr)) else {
                damping *= 10.0;
                continue;
            };
            let mut rest = problem.rest(&state).to_vec();
            for (d, &m) in step.iter().zip(&actuated) {
                rest[m] = (rest[m] + d).clamp(bounds.0, bounds.1);
            }
            match problem.trial(&state, rest) {
                Some(trial) if problem.cost(&trial) < cost => {
                    damping = (damping / 3.0).max(MIN_DAMPING);
                    accepted = Some(trial);
                    break;
                }
                _ => damping *= 10.0,
            }
        }
        let Some(trial) = accepted else {
            break;
        };
        on_accept(&trial);
        state = trial;
    }
    LmRun { state, iterations }
}

/// Iteration limits of the loop (morph repair, IK): `[0, u32::MAX]` (0: check only, no repair).
pub(crate) fn check_iterations(max_iter: usize) -> crate::Result<()> {
    if max_iter > u32::MAX as usize {
        return Err(crate::InputError::new(
            "max_iter",
            format!("must be between 0 and {}, got {max_iter}", u32::MAX),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::presets::six_bar;

    /// Least squares `|u - target|` over the actuated rest lengths, with trials above
    /// `forbidden` refused: a problem whose answer is known without any solver.
    struct Nearest {
        target: Vec<f64>,
        actuated: Vec<usize>,
        forbidden: f64,
    }

    fn misfit(p: &Nearest, rest: &[f64]) -> f64 {
        p.actuated
            .iter()
            .zip(&p.target)
            .map(|(&m, t)| (rest[m] - t).powi(2))
            .sum::<f64>()
            .sqrt()
    }

    impl LmProblem for Nearest {
        type State = Vec<f64>;
        fn rest<'s>(&self, state: &'s Vec<f64>) -> &'s [f64] {
            state
        }
        fn cost(&self, state: &Vec<f64>) -> f64 {
            misfit(self, state)
        }
        fn done(&self, state: &Vec<f64>) -> bool {
            misfit(self, state) <= 1e-12
        }
        fn linearise(&mut self, state: &Vec<f64>) -> Option<(DMatrix<f64>, DVector<f64>)> {
            let k = self.actuated.len();
            let r = self.actuated.iter().zip(&self.target);
            let r = DVector::from_iterator(k, r.map(|(&m, t)| t - state[m]));
            Some((DMatrix::identity(k, k), r))
        }
        fn trial(&mut self, _: &Vec<f64>, rest: Vec<f64>) -> Option<Vec<f64>> {
            let refused = self.actuated.iter().any(|&m| rest[m] > self.forbidden);
            (!refused).then_some(rest)
        }
    }

    #[test]
    fn reaches_the_clamped_answer_and_never_accepts_a_refused_trial() {
        let s = six_bar();
        let actuated = s.actuated_indices();
        let target: Vec<f64> = (0..actuated.len()).map(|k| 0.1 + 0.01 * k as f64).collect();
        let mut problem = Nearest {
            target,
            actuated,
            forbidden: f64::INFINITY,
        };
        let mut accepted = Vec::new();
        let run = minimise(&s, &mut problem, s.rest_lengths(), (0.15, 0.3), 50, |r| {
            accepted.push(r.clone())
        });
        // The answer is the target clamped into the bounds; rods (passive) untouched.
        for (k, &m) in problem.actuated.iter().enumerate() {
            let want = problem.target[k].clamp(0.15, 0.3);
            assert!((run.state[m] - want).abs() < 1e-6, "member {m}");
        }
        assert!(run.state[24..].iter().all(|&r| r == 0.5));
        assert!(!accepted.is_empty() && accepted.len() <= run.iterations);
        let costs: Vec<f64> = accepted.iter().map(|r| misfit(&problem, r)).collect();
        assert!(costs.windows(2).all(|w| w[1] < w[0]), "cost falls");
        // Trials beyond 0.3 are refused: damping shortens the steps until they stay below.
        problem.forbidden = 0.3;
        problem.target.fill(0.5);
        let start = misfit(&problem, &s.rest_lengths());
        let run = minimise(&s, &mut problem, s.rest_lengths(), (0.0, 1.0), 50, |_| {});
        assert!(problem.actuated.iter().all(|&m| run.state[m] <= 0.3));
        assert!(misfit(&problem, &run.state) < start);
    }
}
