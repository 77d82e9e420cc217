//! Physical validity of a configuration beyond equilibrium and stability: what a real robot
//! can do that the linear member law alone does not enforce.
//!
//! With the linear law a cable shorter than its rest length pushes; a real cable goes slack.
//! An actuator reaches only its range, and a passive member keeps its rest length.

use crate::energy::member_vector;
use crate::error::{InputError, Result};
use crate::structure::{MemberKind, Structure};

/// Relative round-off allowed on a cable's length: a cable this close to its rest length
/// carries a force below the solver's tolerance either way.
const TAUT_RTOL: f64 = 1e-12;

/// Per member of `x`, whether it is a cable shorter than its rest length: under the
/// linear law it pushes, under the tension-only law it is slack (a cable cannot push).
/// Rods are never flagged; a NaN length (diverged) counts as slack.
pub fn slack_flags(structure: &Structure, rest: &[f64], x: &[f64]) -> Vec<bool> {
    structure
        .members()
        .iter()
        .zip(rest)
        .map(|(m, &rho)| {
            let (_, l) = member_vector(x, m.nodes[0], m.nodes[1]);
            let taut = l >= rho * (1.0 - TAUT_RTOL);
            m.kind == MemberKind::Cable && !taut
        })
        .collect()
}

/// The members flagged by [`slack_flags`], in member order.
pub fn slack_cables(structure: &Structure, rest: &[f64], x: &[f64]) -> Vec<usize> {
    let flags = slack_flags(structure, rest, x);
    (0..flags.len()).filter(|&k| flags[k]).collect()
}

/// [`slack_flags`] of every sample of a batch (`B * m` rest lengths, `B * 3n` positions),
/// flat, sample-major.
pub fn slack_flags_batch(structure: &Structure, rest: &[f64], x: &[f64]) -> Vec<bool> {
    let (m, dof) = (structure.num_members(), structure.dof());
    rest.chunks_exact(m)
        .zip(x.chunks_exact(dof))
        .flat_map(|(r, p)| slack_flags(structure, r, p))
        .collect()
}

/// Every cable of `x` at or above its rest length.
pub fn cables_taut(structure: &Structure, rest: &[f64], x: &[f64]) -> bool {
    slack_cables(structure, rest, x).is_empty()
}

/// Actuator range `(low, high)` of every actuated rest length: `0 <= low < high`.
pub fn check_bounds(argument: &str, bounds: (f64, f64)) -> Result<()> {
    if bounds.0 >= 0.0 && bounds.0 < bounds.1 {
        return Ok(());
    }
    Err(InputError::new(
        argument,
        format!("must satisfy 0 <= low < high, got {bounds:?}"),
    ))
}

/// Rest lengths that the actuators can hold: every actuated one within `bounds`, every
/// passive one at the structure's rest length (no actuator changes it).
pub fn actuatable(structure: &Structure, rest: &[f64], bounds: (f64, f64)) -> bool {
    structure.members().iter().zip(rest).all(|(m, &rho)| {
        if m.actuated {
            (bounds.0..=bounds.1).contains(&rho)
        } else {
            rho == m.rest_length
        }
    })
}

/// The nearest rest lengths that the actuators can hold (see [`actuatable`]): actuated
/// ones clamped into `bounds`, passive ones reset to the structure's.
pub fn project_actuatable(structure: &Structure, rest: &mut [f64], bounds: (f64, f64)) {
    for (m, rho) in structure.members().iter().zip(rest.iter_mut()) {
        *rho = if m.actuated {
            rho.clamp(bounds.0, bounds.1)
        } else {
            m.rest_length
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::presets::six_bar;

    #[test]
    fn the_nominal_shape_is_taut_and_a_cable_longer_than_its_span_is_slack() {
        let s = six_bar();
        let x = s.nominal_positions();
        let mut rest = s.rest_lengths();
        assert!(cables_taut(&s, &rest, x));
        // Cable 3 at 0.2989 in the nominal shape: a rest length of 0.31 makes it push.
        rest[3] = 0.31;
        assert_eq!(slack_cables(&s, &rest, x), vec![3]);
        // Rods are allowed to be shorter than their rest length (they push by design).
        assert!(cables_taut(&s, &s.rest_lengths(), x));
        assert!(s.rest_lengths()[24..].iter().all(|&r| r == 0.5));
    }

    #[test]
    fn projection_lands_in_the_actuator_range_and_keeps_passive_members() {
        let s = six_bar();
        let bounds = (0.2, 0.3);
        let mut rest = s.rest_lengths();
        rest[0] = 0.1;
        rest[1] = 0.4;
        rest[25] = 0.7;
        assert!(!actuatable(&s, &rest, bounds));
        project_actuatable(&s, &mut rest, bounds);
        assert!(actuatable(&s, &rest, bounds));
        assert_eq!((rest[0], rest[1], rest[25]), (0.2, 0.3, 0.5));
        assert!(check_bounds("bounds", (0.3, 0.2)).is_err());
        assert!(check_bounds("bounds", (-0.1, 0.2)).is_err());
        assert!(check_bounds("bounds", (0.0, f64::INFINITY)).is_ok());
    }
}
