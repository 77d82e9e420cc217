//! Certified morphing: a configuration verified to fit an opening, or a clear "cannot fit".
//!
//! A certificate is a rest-length *path from nominal*: step 0 is solved from the nominal
//! positions, step k warm-started from step k-1's equilibrium (what a controller replays
//! quasi-statically). It certifies that every step converged, is stable, has every cable
//! taut and every rest length within the actuator range (`validity`), and that the last
//! step's width along `a` is at most `h`. The path is always replayed from the nominal shape
//! (`replay`) before it is returned, so the certificate never rests on the search's state.
//!
//! The search: the proposal (e.g. the network's rest lengths), projected into the actuator
//! range, is the path `[nominal, proposal]`. When it does not fit, the actuated rest lengths
//! are repaired by Levenberg-Marquardt (`lm`) on the slab violations: with `s_k = a . r_k`
//! and the slab centre `c` free, every node outside `[c - h'/2, c + h'/2]`
//! (`h' = (1 - margin) h`) contributes a residual, linearised with the implicit-function
//! Jacobian of `sensitivity`. Each trial is the next step of the path and is accepted only
//! when valid and narrower. If the proposal cannot be repaired, the same is tried from a
//! fallback (the nearest fitting pool configuration).

use crate::equilibrium::{solve, SolverSettings, Workspace};
use crate::error::{InputError, Result};
use crate::geometry::width;
use crate::lm::{check_iterations, minimise, LmProblem};
use crate::sensitivity::equilibrium_jacobian;
use crate::structure::Structure;
use crate::validity::{
    actuatable, cables_taut, check_bounds, project_actuatable, rod_gap_gradient, rod_gaps,
    rods_clear,
};

/// Repair keeps rods this share of their two radii beyond `2 r` apart: rod pairs closer
/// than `2 r (1 + ROD_BAND)` are residuals pushing them apart, so that steps do not end on
/// the clearance rule (which refuses them) but turn along it.
const ROD_BAND: f64 = 0.5;
use nalgebra::{DMatrix, DVector};

#[derive(Clone, Debug)]
pub struct MorphSettings {
    /// Repairs aim at a width of `(1 - margin) h`, leaving clearance.
    pub margin: f64,
    /// Repair iterations per start.
    pub max_iter: usize,
    /// Bounds of every actuated rest length (actuator range), checked on every path step;
    /// [`MorphSettings::for_structure`] takes the structure's actuator limits.
    pub bounds: (f64, f64),
    pub solver: SolverSettings,
}

impl Default for MorphSettings {
    fn default() -> Self {
        Self {
            margin: 0.01,
            max_iter: 40,
            bounds: (1e-3, f64::INFINITY),
            solver: SolverSettings::default(),
        }
    }
}

impl MorphSettings {
    /// The defaults with the structure's actuator limits as bounds: what certified
    /// morphing uses unless bounds are given.
    pub fn for_structure(structure: &Structure) -> Self {
        Self {
            bounds: structure.actuator_limits(),
            ..Self::default()
        }
    }

    /// The one check of morph settings, called by every entry point before any solve.
    pub fn validate(&self, structure: &Structure) -> Result<()> {
        if !(0.0..1.0).contains(&self.margin) {
            return Err(InputError::new(
                "margin",
                format!("must be in [0, 1), got {}", self.margin),
            ));
        }
        check_iterations(self.max_iter)?;
        check_bounds("bounds", self.bounds)?;
        self.solver.validate(structure)
    }
}

/// Where a verified configuration came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MorphSource {
    /// The proposal fitted as it was.
    Proposal,
    /// The proposal, repaired (moving it into the actuator range counts as a repair).
    Repaired,
    /// The fallback fitted as it was.
    Fallback,
    /// The fallback, repaired.
    FallbackRepaired,
    /// Nothing fitted; the result is the narrowest valid configuration reached.
    CannotFit,
}

crate::names::named_enum!(MorphSource, "source", {
    Proposal => "proposal",
    Repaired => "repaired",
    Fallback => "fallback",
    FallbackRepaired => "fallback_repaired",
    CannotFit => "cannot_fit",
});

#[derive(Clone, Debug)]
pub struct MorphOutcome {
    /// The last step of `path`.
    pub rest_lengths: Vec<f64>,
    /// Body-frame equilibrium at the end of `path`, replayed from the nominal shape.
    pub positions: Vec<f64>,
    pub width: f64,
    pub fitted: bool,
    /// Every step of `path` is valid (see [`StepCheck`]).
    pub stable: bool,
    pub source: MorphSource,
    /// Repair iterations spent in total.
    pub iterations: usize,
    /// The certificate: K full rest-length vectors (K * m, step-major), starting at the
    /// nominal rest lengths; replaying it with [`replay`] gives `positions`.
    pub path: Vec<f64>,
}

/// What one step of a replayed path satisfies.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StepCheck {
    pub converged: bool,
    pub stable: bool,
    /// Every cable at or above its rest length (see [`cables_taut`]).
    pub taut: bool,
    /// Actuated rest lengths within the bounds, passive ones at the structure's.
    pub actuatable: bool,
    /// No two rods closer than two rod radii (see [`rods_clear`]).
    pub clear: bool,
}

impl StepCheck {
    /// Every rule holds.
    pub fn valid(&self) -> bool {
        self.physical() && self.actuatable
    }

    /// Every rule of the configuration itself holds (converged, stable, taut, clear),
    /// whatever its rest lengths: what inverse kinematics, free in passive members, asks.
    pub fn physical(&self) -> bool {
        self.converged && self.stable && self.taut && self.clear
    }
}

/// A rest-length path replayed from the nominal shape, step by step.
#[derive(Clone, Debug)]
pub struct Replay {
    /// Body-frame equilibrium of every step (K * 3n).
    pub positions: Vec<f64>,
    /// Width along the direction at every step (K).
    pub widths: Vec<f64>,
    pub checks: Vec<StepCheck>,
}

impl Replay {
    /// Every step is valid.
    pub fn valid(&self) -> bool {
        self.checks.iter().all(StepCheck::valid)
    }

    /// Valid, and the last step is at most `h` wide: what a certificate states.
    pub fn fits(&self, h: f64) -> bool {
        self.valid() && self.final_width() <= h
    }

    pub fn final_width(&self) -> f64 {
        self.widths.last().copied().unwrap_or(f64::NAN)
    }

    pub fn final_positions(&self) -> &[f64] {
        let dof = self.positions.len() / self.widths.len().max(1);
        &self.positions[self.positions.len() - dof..]
    }
}

/// Checks a path of full rest-length vectors (K * m, K >= 1); returns K.
pub fn check_path(structure: &Structure, argument: &str, path: &[f64]) -> Result<usize> {
    structure.check_rest_lengths(argument, path)?;
    if path.is_empty() {
        return Err(InputError::new(argument, "needs at least one step"));
    }
    Ok(path.len() / structure.num_members())
}

/// Solves `rest` warm-started from `x` (in place) and checks the equilibrium reached: the
/// one definition of a valid step, also used by inverse kinematics.
pub(crate) fn advance(
    structure: &Structure,
    rest: &[f64],
    x: &mut [f64],
    bounds: (f64, f64),
    solver: &SolverSettings,
    ws: &mut Workspace,
) -> StepCheck {
    let report = solve(structure, rest, x, solver, ws);
    StepCheck {
        converged: report.converged,
        stable: report.stable,
        taut: report.converged && cables_taut(structure, rest, x),
        actuatable: actuatable(structure, rest, bounds),
        clear: report.converged && rods_clear(structure, x),
    }
}

/// Replays `path` (validated with [`check_path`]) from the nominal positions: step k is
/// solved warm-started from step k-1's equilibrium. `a` is a unit direction.
pub fn replay(
    structure: &Structure,
    path: &[f64],
    a: &[f64; 3],
    bounds: (f64, f64),
    solver: &SolverSettings,
    ws: &mut Workspace,
) -> Replay {
    let m = structure.num_members();
    let mut x = structure.nominal_positions().to_vec();
    let mut out = Replay {
        positions: Vec::with_capacity(path.len() / m * x.len()),
        widths: Vec::new(),
        checks: Vec::new(),
    };
    for rest in path.chunks_exact(m) {
        out.checks
            .push(advance(structure, rest, &mut x, bounds, solver, ws));
        out.widths.push(width(&x, a));
        out.positions.extend_from_slice(&x);
    }
    out
}

/// An accepted repair step: rest lengths, their equilibrium and its width.
struct Candidate {
    rest: Vec<f64>,
    x: Vec<f64>,
    width: f64,
}

/// Narrowing along `a` to `goal` by slab violations (see the module notes).
struct Repair<'a> {
    structure: &'a Structure,
    a: &'a [f64; 3],
    goal: f64,
    actuated: Vec<usize>,
    settings: &'a MorphSettings,
    ws: &'a mut Workspace,
}

impl Repair<'_> {
    /// Appends one row per rod pair closer than `2 r (1 + ROD_BAND)`: residual the missing
    /// distance, Jacobian the distance's gradient through `d r / d u` (`jac`, column-major).
    fn with_rod_rows(
        &self,
        c: &Candidate,
        jac: &[f64],
        jm: DMatrix<f64>,
        residual: &mut Vec<f64>,
    ) -> (DMatrix<f64>, DVector<f64>) {
        let want = 2.0 * self.structure.rod_radius() * (1.0 + ROD_BAND);
        let (k, dof) = (self.actuated.len(), self.structure.dof());
        let mut extra: Vec<Vec<f64>> = Vec::new();
        for rod in rod_gaps(self.structure, &c.x) {
            if rod.gap.distance >= want {
                continue;
            }
            let Some(grad) = rod_gap_gradient(self.structure, &c.x, &rod) else {
                continue;
            };
            let row = (0..=k)
                .map(|col| {
                    let column = |node: usize, ax: usize| {
                        if col == k {
                            0.0
                        } else {
                            jac[col * dof + 3 * node + ax]
                        }
                    };
                    grad.iter()
                        .map(|(node, g)| (0..3).map(|ax| g[ax] * column(*node, ax)).sum::<f64>())
                        .sum()
                })
                .collect();
            extra.push(row);
            residual.push(want - rod.gap.distance);
        }
        let rows = jm.nrows();
        let mut out = jm.resize_vertically(rows + extra.len(), 0.0);
        for (r, row) in extra.iter().enumerate() {
            for (col, v) in row.iter().enumerate() {
                out[(rows + r, col)] = *v;
            }
        }
        (out, DVector::from_vec(residual.clone()))
    }
}

impl LmProblem for Repair<'_> {
    type State = Candidate;

    fn rest<'s>(&self, c: &'s Candidate) -> &'s [f64] {
        &c.rest
    }

    fn cost(&self, c: &Candidate) -> f64 {
        c.width
    }

    fn done(&self, c: &Candidate) -> bool {
        c.width <= self.goal
    }

    fn linearise(&mut self, c: &Candidate) -> Option<(DMatrix<f64>, DVector<f64>)> {
        let (a, goal) = (self.a, self.goal);
        let (k, dof) = (self.actuated.len(), self.structure.dof());
        let jac = equilibrium_jacobian(self.structure, &c.rest, &c.x, &self.actuated, self.ws)?;
        let s: Vec<f64> =
            c.x.chunks_exact(3)
                .map(|p| a[0] * p[0] + a[1] * p[1] + a[2] * p[2])
                .collect();
        let (lo, hi) = s
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, u), &v| {
                (l.min(v), u.max(v))
            });
        let centre = 0.5 * (lo + hi);
        // Rows: d s_node / d u (k entries), then -1 for the free slab centre.
        let mut rows: Vec<(usize, f64)> = Vec::new();
        for (node, &v) in s.iter().enumerate() {
            if v > centre + 0.5 * goal {
                rows.push((node, centre + 0.5 * goal - v));
            } else if v < centre - 0.5 * goal {
                rows.push((node, centre - 0.5 * goal - v));
            }
        }
        let jm = DMatrix::from_fn(rows.len(), k + 1, |r, col| {
            if col == k {
                return -1.0;
            }
            let node = rows[r].0;
            (0..3)
                .map(|ax| a[ax] * jac[col * dof + 3 * node + ax])
                .sum()
        });
        let mut residual: Vec<f64> = rows.iter().map(|r| r.1).collect();
        let (jm, residual) = self.with_rod_rows(c, &jac, jm, &mut residual);
        Some((jm, residual))
    }

    fn trial(&mut self, from: &Candidate, rest: Vec<f64>) -> Option<Candidate> {
        let mut x = from.x.clone();
        let (bounds, solver) = (self.settings.bounds, &self.settings.solver);
        let check = advance(self.structure, &rest, &mut x, bounds, solver, self.ws);
        check.valid().then(|| Candidate {
            width: width(&x, self.a),
            rest,
            x,
        })
    }
}

/// The outcome that `path` and its replay from nominal certify.
fn outcome(
    structure: &Structure,
    path: Vec<f64>,
    replayed: &Replay,
    source: MorphSource,
    iterations: usize,
) -> MorphOutcome {
    let m = structure.num_members();
    MorphOutcome {
        rest_lengths: path[path.len() - m..].to_vec(),
        positions: replayed.final_positions().to_vec(),
        width: replayed.final_width(),
        fitted: source != MorphSource::CannotFit,
        stable: replayed.valid(),
        source,
        iterations,
        path,
    }
}

/// Certifies one opening: proposal first, then its repair, then the fallback and its repair.
pub fn certify(
    structure: &Structure,
    proposal: &[f64],
    fallback: Option<&[f64]>,
    a: &[f64; 3],
    h: f64,
    settings: &MorphSettings,
    ws: &mut Workspace,
) -> MorphOutcome {
    let (bounds, solver) = (settings.bounds, &settings.solver);
    let nominal = structure.rest_lengths();
    let mut best: Option<(Vec<f64>, Replay)> = None;
    let mut iterations = 0;
    let starts = [Some(proposal), fallback];
    let sources = [
        (MorphSource::Proposal, MorphSource::Repaired),
        (MorphSource::Fallback, MorphSource::FallbackRepaired),
    ];
    for (start, (as_is, repaired)) in starts.iter().zip(sources) {
        let Some(start) = start else { continue };
        let mut rest = start.to_vec();
        project_actuatable(structure, &mut rest, bounds);
        // Outside the actuator range the start itself is already a repair.
        let as_is = if rest.as_slice() == *start {
            as_is
        } else {
            repaired
        };
        let mut path = [nominal.as_slice(), &rest].concat();
        let first = replay(structure, &path, a, bounds, solver, ws);
        if !first.valid() {
            continue;
        }
        if first.fits(h) {
            return outcome(structure, path, &first, as_is, iterations);
        }
        let start = Candidate {
            x: first.final_positions().to_vec(),
            width: first.final_width(),
            rest,
        };
        let mut problem = Repair {
            structure,
            a,
            goal: (1.0 - settings.margin) * h,
            actuated: structure.actuated_indices(),
            settings,
            ws,
        };
        let run = minimise(
            structure,
            &mut problem,
            start,
            bounds,
            settings.max_iter,
            |c| path.extend_from_slice(&c.rest),
        );
        iterations += run.iterations;
        // The certificate is the path alone: replayed from nominal, not the repair's state.
        let checked = replay(structure, &path, a, bounds, solver, ws);
        if checked.fits(h) {
            return outcome(structure, path, &checked, repaired, iterations);
        }
        let narrower = best
            .as_ref()
            .is_none_or(|(_, b)| checked.final_width() < b.final_width());
        if checked.valid() && narrower {
            best = Some((path, checked));
        }
    }
    match best {
        Some((path, checked)) => outcome(
            structure,
            path,
            &checked,
            MorphSource::CannotFit,
            iterations,
        ),
        // No start was valid: the nominal shape, stated as the empty path from nominal.
        None => {
            let stay = replay(structure, &nominal, a, bounds, solver, ws);
            outcome(
                structure,
                nominal,
                &stay,
                MorphSource::CannotFit,
                iterations,
            )
        }
    }
}

/// `certify` over a batch on std threads: proposals and fallbacks (B * m), directions
/// (B * 3, unit), widths (B). Inputs are assumed validated.
pub fn certify_batch(
    structure: &Structure,
    proposals: &[f64],
    fallbacks: Option<&[f64]>,
    directions: &[f64],
    widths: &[f64],
    settings: &MorphSettings,
    threads: usize,
) -> Vec<MorphOutcome> {
    let m = structure.num_members();
    crate::batch::map_batch(
        widths.len(),
        threads,
        || Workspace::with_settings(structure, &settings.solver),
        |ws, b| {
            let a = [
                directions[3 * b],
                directions[3 * b + 1],
                directions[3 * b + 2],
            ];
            let fallback = fallbacks.map(|f| &f[b * m..(b + 1) * m]);
            certify(
                structure,
                &proposals[b * m..(b + 1) * m],
                fallback,
                &a,
                widths[b],
                settings,
                ws,
            )
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::presets::six_bar;

    #[test]
    fn settings_validate_names_the_bad_field() {
        let s = six_bar();
        assert!(MorphSettings::default().validate(&s).is_ok());
        let bad = |settings: MorphSettings| settings.validate(&s).unwrap_err().argument;
        let d = MorphSettings::default;
        for margin in [-0.1, 1.0, f64::NAN] {
            assert_eq!(bad(MorphSettings { margin, ..d() }), "margin");
        }
        for bounds in [(0.3, 0.2), (-1.0, 1.0), (f64::NAN, 1.0), (0.1, 0.1)] {
            assert_eq!(bad(MorphSettings { bounds, ..d() }), "bounds");
        }
        let many = MorphSettings {
            max_iter: u32::MAX as usize + 1,
            ..d()
        };
        assert_eq!(bad(many), "max_iter");
        let mut solver = d();
        solver.solver.tol = -1.0;
        assert_eq!(bad(solver), "tol");
    }
    use crate::validity::slack_cables;

    fn unit(v: [f64; 3]) -> [f64; 3] {
        let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        [v[0] / n, v[1] / n, v[2] / n]
    }

    /// Replays the certificate with a fresh workspace: it must reproduce the outcome.
    /// Largest coordinate difference of two configurations.
    fn max_gap(x: &[f64], y: &[f64]) -> f64 {
        x.iter()
            .zip(y)
            .map(|(p, q)| (p - q).abs())
            .fold(0.0, f64::max)
    }

    fn assert_replays(s: &Structure, out: &MorphOutcome, a: &[f64; 3], bounds: (f64, f64)) {
        let m = s.num_members();
        assert_eq!(
            &out.path[..m],
            s.rest_lengths().as_slice(),
            "starts at nominal"
        );
        assert_eq!(&out.path[out.path.len() - m..], out.rest_lengths.as_slice());
        let mut ws = Workspace::new(s);
        let again = replay(s, &out.path, a, bounds, &SolverSettings::default(), &mut ws);
        assert!(again.valid(), "every step valid: {:?}", again.checks);
        for rest in out.path.chunks_exact(m) {
            assert!(actuatable(s, rest, bounds));
        }
        let gap = max_gap(again.final_positions(), &out.positions);
        assert!(gap <= 1e-9, "replay moved {gap}");
        assert_eq!(again.final_width(), out.width);
    }

    #[test]
    fn repairs_the_nominal_shape_into_a_narrower_opening() {
        let s = six_bar();
        let mut ws = Workspace::new(&s);
        let settings = MorphSettings::default();
        for (k, dir) in [[0.0, 0.0, 1.0], [1.0, 2.0, -0.5], [0.3, -0.2, 0.9]]
            .into_iter()
            .enumerate()
        {
            let a = unit(dir);
            let w0 = width(s.nominal_positions(), &a);
            let h = 0.9 * w0;
            let out = certify(&s, &s.rest_lengths(), None, &a, h, &settings, &mut ws);
            assert!(out.fitted && out.stable, "direction {k}: {out:?}");
            assert_eq!(out.source, MorphSource::Repaired);
            assert!(out.width <= h && out.path.len() > 2 * s.num_members());
            assert_replays(&s, &out, &a, settings.bounds);
            // The passive rods keep their rest length.
            assert!(out.rest_lengths[24..].iter().all(|&r| r == 0.5));
        }
    }

    #[test]
    fn certificates_replay_from_nominal_with_bounds_on_every_step() {
        let s = six_bar();
        let mut ws = Workspace::new(&s);
        let settings = MorphSettings {
            bounds: (0.15, 0.35),
            ..MorphSettings::default()
        };
        let mut repaired = 0;
        for k in 0..24 {
            let t = k as f64;
            let a = unit([(1.3 * t).sin(), (0.7 * t).cos(), 0.4 + (2.1 * t).sin()]);
            let h = (0.78 + 0.01 * (k % 8) as f64) * width(s.nominal_positions(), &a);
            let out = certify(&s, &s.rest_lengths(), None, &a, h, &settings, &mut ws);
            if out.fitted {
                assert_replays(&s, &out, &a, settings.bounds);
                repaired += usize::from(out.source == MorphSource::Repaired);
            }
        }
        assert!(repaired >= 20, "{repaired} of 24 repaired");
    }

    #[test]
    fn a_proposal_outside_the_bounds_is_projected_before_it_is_checked() {
        let s = six_bar();
        let mut ws = Workspace::new(&s);
        let settings = MorphSettings {
            bounds: (0.2, 0.25),
            ..MorphSettings::default()
        };
        let mut proposal = s.rest_lengths();
        proposal[..24].fill(0.26);
        proposal[24] = 0.55; // a rod: passive, no actuator can change it
        let a = unit([0.0, 0.0, 1.0]);
        // Any configuration fits a gap of 1: only the bounds are in question.
        let out = certify(&s, &proposal, None, &a, 1.0, &settings, &mut ws);
        assert!(out.fitted);
        assert_eq!(
            out.source,
            MorphSource::Repaired,
            "not the proposal as proposed"
        );
        assert!(out.rest_lengths[..24].iter().all(|&r| r == 0.25));
        assert_eq!(out.rest_lengths[24], 0.5);
        assert_eq!(
            out.path.len(),
            2 * s.num_members(),
            "no repair iteration needed"
        );
        assert_replays(&s, &out, &a, settings.bounds);
    }

    #[test]
    fn a_fitting_proposal_is_one_step_from_nominal() {
        let s = six_bar();
        let mut ws = Workspace::new(&s);
        let settings = MorphSettings::default();
        let a = unit([0.0, 1.0, 0.0]);
        let mut proposal = s.rest_lengths();
        proposal[..24].fill(0.26);
        let out = certify(&s, &proposal, None, &a, 1.0, &settings, &mut ws);
        assert_eq!((out.source, out.iterations), (MorphSource::Proposal, 0));
        assert_eq!(out.path, [s.rest_lengths(), proposal].concat());
        assert_replays(&s, &out, &a, settings.bounds);
    }

    #[test]
    fn a_vanishing_gap_certifies_no_pushing_cable() {
        let s = six_bar();
        let mut ws = Workspace::new(&s);
        let settings = MorphSettings::default();
        for dir in [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.3, -0.2, 0.9]] {
            let a = unit(dir);
            let out = certify(&s, &s.rest_lengths(), None, &a, 1e-6, &settings, &mut ws);
            // Either no certificate, or one whose cables all pull (a flat net in tension
            // is a stable equilibrium of the linear law).
            assert!(out.stable && (out.width <= 1e-6) == out.fitted, "{out:?}");
            let slack = slack_cables(&s, &out.rest_lengths, &out.positions);
            assert!(slack.is_empty(), "slack cables {slack:?}");
            assert_replays(&s, &out, &a, settings.bounds);
        }
    }

    #[test]
    fn without_a_valid_start_the_outcome_is_the_nominal_pair() {
        // Bounds that exclude the nominal rest lengths: neither start is valid.
        let s = six_bar();
        let mut ws = Workspace::new(&s);
        let settings = MorphSettings {
            bounds: (0.2, 0.21),
            ..MorphSettings::default()
        };
        let a = unit([0.0, 0.0, 1.0]);
        let h = 0.9 * width(s.nominal_positions(), &a);
        for proposal in [
            s.rest_lengths(),
            s.rest_lengths().iter().map(|r| 1e300 * r).collect(),
        ] {
            let out = certify(&s, &proposal, None, &a, h, &settings, &mut ws);
            assert_eq!(out.source, MorphSource::CannotFit);
            assert!(!out.fitted && !out.stable && out.width.is_finite());
            assert_eq!(
                (out.path.clone(), out.rest_lengths.clone()),
                (s.rest_lengths(), s.rest_lengths())
            );
            let again = replay(
                &s,
                &out.path,
                &a,
                settings.bounds,
                &settings.solver,
                &mut ws,
            );
            let gap = max_gap(again.final_positions(), &out.positions);
            assert!(gap <= 1e-9 && (again.final_width() - out.width).abs() <= 1e-12);
        }
    }

    #[test]
    fn replay_flags_the_step_that_breaks_a_rule() {
        let s = six_bar();
        let mut ws = Workspace::new(&s);
        let (bounds, solver) = ((0.2, 0.3), SolverSettings::default());
        let a = unit([0.0, 0.0, 1.0]);
        let nominal = s.rest_lengths();
        let mut out_of_range = nominal.clone();
        out_of_range[5] = 0.31;
        // Cable 3 far longer than its span: the equilibrium has it pushing.
        let mut slack = nominal.clone();
        slack[3] = 0.6;
        let path = [nominal.clone(), out_of_range, slack, nominal].concat();
        let r = replay(&s, &path, &a, bounds, &solver, &mut ws);
        let flags: Vec<(bool, bool)> = r.checks.iter().map(|c| (c.taut, c.actuatable)).collect();
        assert_eq!(flags[..3], [(true, true), (true, false), (false, false)]);
        assert!(r.checks.iter().all(|c| c.converged && c.stable));
        assert!(!r.valid() && !r.fits(10.0));
        assert!(check_path(&s, "path", &[]).is_err());
        assert!(check_path(&s, "path", &[0.25; 29]).is_err());
    }

    #[test]
    fn an_impossible_opening_reports_cannot_fit_with_the_narrowest_width() {
        let s = six_bar();
        let mut ws = Workspace::new(&s);
        let settings = MorphSettings {
            bounds: (0.2, 0.3),
            ..MorphSettings::default()
        };
        let a = unit([0.0, 0.0, 1.0]);
        let out = certify(&s, &s.rest_lengths(), None, &a, 0.05, &settings, &mut ws);
        assert!(!out.fitted && out.stable);
        assert_eq!(out.source, MorphSource::CannotFit);
        assert!(out.width < width(s.nominal_positions(), &a));
        assert!(out.rest_lengths[..24]
            .iter()
            .all(|&r| (0.2..=0.3).contains(&r)));
        assert_replays(&s, &out, &a, settings.bounds);
    }
}
