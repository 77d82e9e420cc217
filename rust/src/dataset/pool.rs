//! Pools of equilibria: sampled rest lengths, solved from the nominal configuration.

use super::rng::{stream, Rng};
use super::table::{Column, Kind, Table, Values};
use crate::equilibrium::{solve_batch, SolverSettings, Start};
use crate::error::{check_finite, InputError, Result};
use crate::structure::Structure;
use std::ops::Range;

/// Checks that `spread` is usable for `structure`: finite, >= 0, smaller than every
/// actuated nominal rest length (so no sampled rest length can be negative).
pub fn check_spread(structure: &Structure, spread: f64) -> Result<()> {
    if !(spread.is_finite() && spread >= 0.0) {
        return Err(InputError::new(
            "spread",
            format!("must be finite and >= 0, got {spread}"),
        ));
    }
    let actuated = structure.actuated_indices();
    if actuated.is_empty() {
        return Err(InputError::new(
            "structure",
            "has no actuated members to sample",
        ));
    }
    let shortest = actuated
        .iter()
        .map(|&k| structure.members()[k].rest_length)
        .fold(f64::INFINITY, f64::min);
    if spread >= shortest {
        return Err(InputError::new(
            "spread",
            format!(
                "{spread} is not below the shortest actuated rest length {shortest} \
                 (sampled rest lengths must stay positive)"
            ),
        ));
    }
    Ok(())
}

/// Full rest-length vectors (member order) for the global samples in `range`: actuated
/// members uniform in `nominal +/- spread`, the others nominal. Call [`check_spread`] first.
pub fn sample_rest_lengths(
    structure: &Structure,
    spread: f64,
    seed: u64,
    range: Range<usize>,
) -> Vec<f64> {
    let nominal = structure.rest_lengths();
    let actuated = structure.actuated_indices();
    let mut out = Vec::with_capacity(range.len() * nominal.len());
    for i in range {
        let mut rng = Rng::for_sample(seed, stream::REST_LENGTHS, i as u64);
        let start = out.len();
        out.extend_from_slice(&nominal);
        for &k in &actuated {
            out[start + k] += spread * (2.0 * rng.uniform() - 1.0);
        }
    }
    out
}

/// A pool of equilibria: one row per sample, columns as in `docs/dataset-schema.md`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PoolData {
    pub sample_id: Vec<u64>,
    /// Full rest-length vectors, `len * m`.
    pub rest_lengths: Vec<f64>,
    /// Body-frame positions, node-major, `len * 3n`.
    pub positions: Vec<f64>,
    pub converged: Vec<bool>,
    pub stable: Vec<bool>,
    pub iterations: Vec<u32>,
    pub residual: Vec<f64>,
    pub energy: Vec<f64>,
    /// Per sample and member, a cable shorter than its rest length
    /// (`validity::slack_flags`), `len * m`.
    pub slack: Vec<bool>,
    /// Whether [`PoolData::usable`] keeps samples with a slack cable (the pool's
    /// `keep_slack`, [`super::table::keep_slack`]).
    pub keep_slack: bool,
}

impl PoolData {
    pub fn len(&self) -> usize {
        self.sample_id.len()
    }

    pub fn is_empty(&self) -> bool {
        self.sample_id.is_empty()
    }

    /// Converged, stable and, unless `keep_slack`, no cable slack: the samples that
    /// labelling may use.
    pub fn usable(&self) -> Vec<bool> {
        let m = self.slack.len() / self.len().max(1);
        (0..self.len())
            .map(|b| {
                let taut = self.keep_slack || !self.slack[b * m..(b + 1) * m].contains(&true);
                self.converged[b] && self.stable[b] && taut
            })
            .collect()
    }

    /// Appends the rows of `other`.
    pub fn extend(&mut self, other: PoolData) {
        self.sample_id.extend(other.sample_id);
        self.rest_lengths.extend(other.rest_lengths);
        self.positions.extend(other.positions);
        self.converged.extend(other.converged);
        self.stable.extend(other.stable);
        self.iterations.extend(other.iterations);
        self.residual.extend(other.residual);
        self.energy.extend(other.energy);
        self.slack.extend(other.slack);
    }

    /// The pool as a [`Table`], checked against `structure` (column lengths).
    pub fn table(&self, structure: &Structure) -> Result<Table> {
        let columns = vec![
            Column::new(Values::U64(self.sample_id.clone())),
            Column::new(Values::F64List(self.rest_lengths.clone())),
            Column::new(Values::F64List(self.positions.clone())),
            Column::new(Values::Bool(self.converged.clone())),
            Column::new(Values::Bool(self.stable.clone())),
            Column::new(Values::U32(self.iterations.clone())),
            Column::new(Values::F64(self.residual.clone())),
            Column::new(Values::F64(self.energy.clone())),
            Column::new(Values::BoolList(self.slack.clone())),
        ];
        Table::new(Kind::Pool, structure, columns).map_err(|e| InputError::new("pool", e))
    }

    /// The pool held by a pool [`Table`] (of the current schema), `usable` by the
    /// `keep_slack` rule of its metadata.
    pub fn from_table(table: Table, keep_slack: bool) -> Result<Self> {
        let kind = table.kind();
        let values: Vec<Values> = table.into_columns().into_iter().map(|c| c.values).collect();
        match <[Values; 9]>::try_from(values) {
            Ok(
                [Values::U64(sample_id), Values::F64List(rest_lengths), Values::F64List(positions), Values::Bool(converged), Values::Bool(stable), Values::U32(iterations), Values::F64(residual), Values::F64(energy), Values::BoolList(slack)],
            ) => Ok(Self {
                sample_id,
                rest_lengths,
                positions,
                converged,
                stable,
                iterations,
                residual,
                energy,
                slack,
                keep_slack,
            }),
            _ => Err(InputError::new(
                "pool",
                format!("is a {} table, not a pool", kind.as_str()),
            )),
        }
    }
}

/// What a pool job samples and how it solves (the job, not only one shard).
#[derive(Clone, Debug)]
pub struct PoolSettings {
    /// Half-width of the uniform range of actuated rest lengths around nominal.
    pub spread: f64,
    pub seed: u64,
    /// Samples in the whole job (all shards together).
    pub count: usize,
    /// Tolerance, iterations and cancellation; datasets use the body frame (the default).
    pub solver: SolverSettings,
    /// Count samples with a slack cable usable (they are kept in the pool either way).
    pub keep_slack: bool,
}

impl PoolSettings {
    /// Checks the spread against `structure` and the solver settings.
    pub fn check(&self, structure: &Structure) -> Result<()> {
        check_spread(structure, self.spread)?;
        self.solver.validate(structure)
    }
}

/// Samples and solves the global samples in `range`, from the nominal configuration,
/// positions in the frame of `settings` (the body frame for datasets).
pub fn generate_pool(
    structure: &Structure,
    spread: f64,
    seed: u64,
    range: Range<usize>,
    settings: &SolverSettings,
    threads: usize,
) -> Result<PoolData> {
    check_spread(structure, spread)?;
    settings.validate(structure)?;
    let sample_id = range.clone().map(|i| i as u64).collect();
    let rest = sample_rest_lengths(structure, spread, seed, range);
    let (positions, reports) = solve_batch(structure, &rest, Start::Nominal, settings, threads);
    let slack = crate::validity::slack_flags_batch(structure, &rest, &positions);
    Ok(PoolData {
        sample_id,
        rest_lengths: rest,
        positions,
        converged: reports.iter().map(|r| r.converged).collect(),
        stable: reports.iter().map(|r| r.stable).collect(),
        iterations: reports.iter().map(|r| r.iterations as u32).collect(),
        residual: reports.iter().map(|r| r.residual).collect(),
        energy: reports.iter().map(|r| r.energy).collect(),
        slack,
        keep_slack: false,
    })
}

/// Checks a flat pool (`N * 3n` positions, `N` usable flags, optional `N * m` rest
/// lengths) against `structure`; returns `N`. An empty pool or one with no usable
/// configuration is an error.
pub fn check_pool_arrays(
    structure: &Structure,
    rest: Option<&[f64]>,
    positions: &[f64],
    usable: &[bool],
) -> Result<usize> {
    let n = usable.len();
    if n == 0 {
        return Err(InputError::new("pool", "is empty (no configurations)"));
    }
    if positions.len() != n * structure.dof() {
        return Err(InputError::new(
            "pool_positions",
            format!(
                "has {} values, expected {n} configurations x {} = {}",
                positions.len(),
                structure.dof(),
                n * structure.dof()
            ),
        ));
    }
    if let Some(rest) = rest {
        if rest.len() != n * structure.num_members() {
            return Err(InputError::new(
                "pool_rest_lengths",
                format!(
                    "has {} values, expected {n} configurations x {} members",
                    rest.len(),
                    structure.num_members()
                ),
            ));
        }
    }
    if !usable.iter().any(|&u| u) {
        return Err(InputError::new(
            "pool",
            format!("has no usable configurations ({n} samples, none converged and stable)"),
        ));
    }
    // Unusable samples may hold NaN positions (diverged solves); usable ones may not.
    for (b, x) in positions.chunks_exact(structure.dof()).enumerate() {
        if usable[b] {
            check_finite("pool_positions", x)?;
        }
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::equilibrium::Method;
    use crate::presets::six_bar;

    #[test]
    fn sample_streams_are_independent_of_how_the_job_is_cut() {
        let s = six_bar();
        let whole = sample_rest_lengths(&s, 0.05, 3, 0..40);
        let m = s.num_members();
        let parts: Vec<f64> = [0..7, 7..8, 8..40]
            .into_iter()
            .flat_map(|r| sample_rest_lengths(&s, 0.05, 3, r))
            .collect();
        assert_eq!(whole, parts);
        let other_seed = sample_rest_lengths(&s, 0.05, 4, 0..40);
        assert_ne!(whole, other_seed);
        let nominal = s.rest_lengths();
        for row in whole.chunks_exact(m) {
            for (k, (r, r0)) in row.iter().zip(&nominal).enumerate() {
                if s.members()[k].actuated {
                    assert!((r - r0).abs() <= 0.05 && r != r0);
                } else {
                    assert_eq!(r, r0);
                }
            }
        }
    }

    #[test]
    fn pools_are_independent_of_threads_and_report_counts() {
        let s = six_bar();
        let settings = SolverSettings::default();
        let one = generate_pool(&s, 0.05, 11, 0..24, &settings, 1).unwrap();
        let mut two = generate_pool(&s, 0.05, 11, 0..10, &settings, 2).unwrap();
        two.extend(generate_pool(&s, 0.05, 11, 10..24, &settings, 3).unwrap());
        assert_eq!(one, two);
        let table = one.table(&s).unwrap();
        assert_eq!(table.digest(), two.table(&s).unwrap().digest());
        let counts = table.counts(false);
        assert_eq!(counts["samples"], 24);
        assert_eq!(
            counts["usable"].as_u64().unwrap() + counts["excluded"].as_u64().unwrap(),
            24
        );
        // Every usable sample is a real equilibrium of its own rest lengths.
        let (m, dof) = (s.num_members(), s.dof());
        for b in 0..one.len() {
            if one.usable()[b] {
                let mut g = vec![0.0; dof];
                crate::energy::energy_gradient(
                    &s,
                    &one.positions[b * dof..(b + 1) * dof],
                    &one.rest_lengths[b * m..(b + 1) * m],
                    &mut g,
                );
                assert!(crate::energy::max_node_force(&g) <= settings.tol);
            }
        }
        let mut changed = one.clone();
        changed.positions[5] += 1e-15;
        assert_ne!(changed.table(&s).unwrap().digest(), table.digest());
        assert_eq!(PoolData::from_table(table, false).unwrap(), one);
        changed.energy.pop();
        let e = changed.table(&s).unwrap_err();
        assert!(
            e.problem.contains("\"energy\" has 23 values, expected 24"),
            "{e}"
        );
    }

    #[test]
    fn lockstep_pools_equal_reference_pools_within_the_answer_tolerance() {
        // Pools of the default (lock-step) solver are not bit-equal to those of the
        // reference solver (round-off in the factorisation), so file digests differ; their
        // answers agree: the same usable samples, positions within 1e-10.
        let s = six_bar();
        for spread in [0.05, 0.1, 0.2] {
            let [new, old] = [Method::Lockstep, Method::Reference].map(|method| {
                let settings = SolverSettings {
                    method,
                    ..SolverSettings::default()
                };
                generate_pool(&s, spread, 5, 0..200, &settings, 2).unwrap()
            });
            assert_eq!(new.rest_lengths, old.rest_lengths);
            assert_eq!(new.converged, old.converged, "spread {spread}");
            assert_eq!(new.stable, old.stable, "spread {spread}");
            let dof = s.dof();
            for b in 0..new.len() {
                if old.stable[b] {
                    let gap = new.positions[b * dof..(b + 1) * dof]
                        .iter()
                        .zip(&old.positions[b * dof..(b + 1) * dof])
                        .fold(0.0f64, |m, (u, v)| m.max((u - v).abs()));
                    assert!(gap <= 1e-10, "spread {spread} sample {b}: {gap}");
                }
            }
        }
    }

    #[test]
    fn bad_spreads_are_named() {
        let s = six_bar();
        for spread in [f64::NAN, -0.1, 0.25, f64::INFINITY] {
            assert_eq!(check_spread(&s, spread).unwrap_err().argument, "spread");
        }
        let none = s.with_actuated(&[false; 30]).unwrap();
        assert_eq!(check_spread(&none, 0.01).unwrap_err().argument, "structure");
    }
}
