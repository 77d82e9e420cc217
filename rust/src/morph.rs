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
//!
//! Windows (`Passage::Window`, a prism of faces parallel to the travel direction, see
//! `window`) are certified by the same search on every face at once: the measure is the
//! prism's excess instead of the width, the free slab centre becomes the free in-plane
//! translation (the centre of the translations of least excess, which for a slab is the
//! slab centre), and every node outside every face of the goal prism (offsets less
//! `margin` times the inradius, as a slab's goal is `h` less `margin h / 2` on each side)
//! is a residual.

use crate::equilibrium::{solve, SolverSettings, Workspace};
use crate::error::{InputError, Result};
use crate::geometry::{dot, width};
use crate::lm::{check_iterations, minimise, LmProblem};
use crate::sensitivity::equilibrium_jacobian;
use crate::structure::Structure;
use crate::validity::{
    actuatable, cables_taut, check_limits, project_actuatable, rod_gap_gradient, rod_gaps,
    rods_clear,
};
use crate::window::Prism;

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
        check_limits(structure, "bounds", self.bounds)?;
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

/// What the last step of a certificate must pass.
#[derive(Clone, Copy, Debug)]
pub enum Passage<'a> {
    /// Two parallel planes of unit normal `a`, `h` apart: the width along `a` at most `h`.
    Slab { a: [f64; 3], h: f64 },
    /// A window: every node inside the prism after some in-plane translation (excess <= 0).
    Window(&'a Prism),
}

impl Passage<'_> {
    /// What a configuration is judged by: its width along `a` (slab), its excess (window).
    pub fn measure(&self, x: &[f64]) -> f64 {
        match self {
            Passage::Slab { a, .. } => width(x, a),
            Passage::Window(prism) => prism.excess(x).excess,
        }
    }

    /// The largest measure that passes: `h` (slab), 0 (window).
    pub fn limit(&self) -> f64 {
        match self {
            Passage::Slab { h, .. } => *h,
            Passage::Window(_) => 0.0,
        }
    }

    /// The measure a repair aims at, leaving clearance.
    fn goal(&self, margin: f64) -> f64 {
        match self {
            Passage::Slab { h, .. } => (1.0 - margin) * h,
            Passage::Window(prism) => -margin * prism.inradius(),
        }
    }
}

#[derive(Clone, Debug)]
pub struct MorphOutcome {
    /// The last step of `path`.
    pub rest_lengths: Vec<f64>,
    /// Body-frame equilibrium at the end of `path`, replayed from the nominal shape.
    pub positions: Vec<f64>,
    /// The passage's measure of `positions` (see [`Passage::measure`]).
    pub measure: f64,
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
    /// The passage's measure at every step (K): the width along the direction of a slab.
    pub measures: Vec<f64>,
    pub checks: Vec<StepCheck>,
}

impl Replay {
    /// Every step is valid.
    pub fn valid(&self) -> bool {
        self.checks.iter().all(StepCheck::valid)
    }

    /// Valid, and the last step's measure at most `limit` (a slab's `h`): what a
    /// certificate states.
    pub fn fits(&self, limit: f64) -> bool {
        self.valid() && self.final_measure() <= limit
    }

    pub fn final_measure(&self) -> f64 {
        self.measures.last().copied().unwrap_or(f64::NAN)
    }

    pub fn final_positions(&self) -> &[f64] {
        let dof = self.positions.len() / self.measures.len().max(1);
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
/// solved warm-started from step k-1's equilibrium. `a` is a unit direction; the measures
/// are the widths along it.
pub fn replay(
    structure: &Structure,
    path: &[f64],
    a: &[f64; 3],
    bounds: (f64, f64),
    solver: &SolverSettings,
    ws: &mut Workspace,
) -> Replay {
    let slab = Passage::Slab { a: *a, h: f64::NAN };
    replay_through(structure, path, &slab, bounds, solver, ws)
}

/// [`replay`] measured by any passage (see [`Passage::measure`]).
pub fn replay_through(
    structure: &Structure,
    path: &[f64],
    passage: &Passage,
    bounds: (f64, f64),
    solver: &SolverSettings,
    ws: &mut Workspace,
) -> Replay {
    let m = structure.num_members();
    let mut x = structure.nominal_positions().to_vec();
    let mut out = Replay {
        positions: Vec::with_capacity(path.len() / m * x.len()),
        measures: Vec::new(),
        checks: Vec::new(),
    };
    for rest in path.chunks_exact(m) {
        out.checks
            .push(advance(structure, rest, &mut x, bounds, solver, ws));
        out.measures.push(passage.measure(&x));
        out.positions.extend_from_slice(&x);
    }
    out
}

/// An accepted repair step: rest lengths, their equilibrium and its measure.
struct Candidate {
    rest: Vec<f64>,
    x: Vec<f64>,
    measure: f64,
}

/// Narrowing to the passage's `goal` measure by its violations (see the module notes).
struct Repair<'a> {
    structure: &'a Structure,
    passage: &'a Passage<'a>,
    goal: f64,
    actuated: Vec<usize>,
    settings: &'a MorphSettings,
    ws: &'a mut Workspace,
}

impl Repair<'_> {
    /// Appends one row per rod pair closer than `2 r (1 + ROD_BAND)`: residual the missing
    /// distance, Jacobian the distance's gradient through `d r / d u` (`jac`, column-major).
    /// The passage's rows with one more per rod pair closer than `2 r (1 + ROD_BAND)`,
    /// pushing it apart (zero in the passage's own free columns beyond the actuated ones).
    fn with_rod_rows(
        &self,
        c: &Candidate,
        jac: &[f64],
        (jm, residual): (DMatrix<f64>, DVector<f64>),
    ) -> (DMatrix<f64>, DVector<f64>) {
        let want = 2.0 * self.structure.rod_radius() * (1.0 + ROD_BAND);
        if want == 0.0 {
            return (jm, residual); // no clearance rule: no rows, no distances to compute
        }
        let (k, dof) = (self.actuated.len(), self.structure.dof());
        let mut extra: Vec<(Vec<f64>, f64)> = Vec::new();
        for rod in rod_gaps(self.structure, &c.x) {
            if rod.gap.distance >= want {
                continue;
            }
            let Some(grad) = rod_gap_gradient(self.structure, &c.x, &rod) else {
                continue;
            };
            let row = (0..k)
                .map(|col| {
                    grad.iter()
                        .map(|(node, g)| {
                            (0..3)
                                .map(|ax| g[ax] * jac[col * dof + 3 * node + ax])
                                .sum::<f64>()
                        })
                        .sum()
                })
                .collect();
            extra.push((row, want - rod.gap.distance));
        }
        let rows = jm.nrows();
        let mut out = jm.resize_vertically(rows + extra.len(), 0.0);
        let mut residual = residual.resize_vertically(rows + extra.len(), 0.0);
        for (r, (row, value)) in extra.iter().enumerate() {
            for (col, v) in row.iter().enumerate() {
                out[(rows + r, col)] = *v;
            }
            residual[rows + r] = *value;
        }
        (out, residual)
    }
}

impl LmProblem for Repair<'_> {
    type State = Candidate;

    fn rest<'s>(&self, c: &'s Candidate) -> &'s [f64] {
        &c.rest
    }

    fn cost(&self, c: &Candidate) -> f64 {
        c.measure
    }

    fn done(&self, c: &Candidate) -> bool {
        c.measure <= self.goal
    }

    fn linearise(&mut self, c: &Candidate) -> Option<(DMatrix<f64>, DVector<f64>)> {
        let jac = equilibrium_jacobian(self.structure, &c.rest, &c.x, &self.actuated, self.ws)?;
        let passage = match self.passage {
            Passage::Slab { a, .. } => self.slab_rows(a, c, &jac),
            Passage::Window(prism) => self.window_rows(prism, c, &jac),
        };
        Some(self.with_rod_rows(c, &jac, passage))
    }

    fn trial(&mut self, from: &Candidate, rest: Vec<f64>) -> Option<Candidate> {
        let mut x = from.x.clone();
        let (bounds, solver) = (self.settings.bounds, &self.settings.solver);
        let check = advance(self.structure, &rest, &mut x, bounds, solver, self.ws);
        check.valid().then(|| Candidate {
            measure: self.passage.measure(&x),
            rest,
            x,
        })
    }
}

impl Repair<'_> {
    /// Slab violations along `a` with the slab centre free (one column of -1).
    fn slab_rows(&self, a: &[f64; 3], c: &Candidate, jac: &[f64]) -> (DMatrix<f64>, DVector<f64>) {
        let goal = self.goal;
        let (k, dof) = (self.actuated.len(), self.structure.dof());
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
        let residual = DVector::from_iterator(rows.len(), rows.iter().map(|r| r.1));
        (jm, residual)
    }

    /// Every node outside every face of the goal prism (offsets less `-goal`), at the
    /// translation of least excess, with that translation free (two in-plane columns).
    fn window_rows(
        &self,
        prism: &Prism,
        c: &Candidate,
        jac: &[f64],
    ) -> (DMatrix<f64>, DVector<f64>) {
        let (k, dof) = (self.actuated.len(), self.structure.dof());
        let t = prism.excess(&c.x).translation;
        let basis = prism.basis();
        // (node, face normal, residual goal offset - e.(r + t)).
        let mut rows: Vec<(usize, [f64; 3], f64)> = Vec::new();
        for (e, b) in prism.faces() {
            let bound = b + self.goal;
            for (node, p) in c.x.chunks_exact(3).enumerate() {
                let q = dot(&e, p) + dot(&e, &t);
                if q > bound {
                    rows.push((node, e, bound - q));
                }
            }
        }
        let jm = DMatrix::from_fn(rows.len(), k + 2, |r, col| {
            let (node, e, _) = rows[r];
            if col >= k {
                return dot(&e, &basis[col - k]);
            }
            (0..3)
                .map(|ax| e[ax] * jac[col * dof + 3 * node + ax])
                .sum()
        });
        let residual = DVector::from_iterator(rows.len(), rows.iter().map(|r| r.2));
        (jm, residual)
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
        measure: replayed.final_measure(),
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
    let slab = Passage::Slab { a: *a, h };
    certify_passage(structure, proposal, fallback, &slab, settings, ws)
}

/// [`certify`] for any passage: a slab or a window.
pub fn certify_passage(
    structure: &Structure,
    proposal: &[f64],
    fallback: Option<&[f64]>,
    passage: &Passage,
    settings: &MorphSettings,
    ws: &mut Workspace,
) -> MorphOutcome {
    let (bounds, solver) = (settings.bounds, &settings.solver);
    let limit = passage.limit();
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
        let first = replay_through(structure, &path, passage, bounds, solver, ws);
        if !first.valid() {
            continue;
        }
        if first.fits(limit) {
            return outcome(structure, path, &first, as_is, iterations);
        }
        let start = Candidate {
            x: first.final_positions().to_vec(),
            measure: first.final_measure(),
            rest,
        };
        let mut problem = Repair {
            structure,
            passage,
            goal: passage.goal(settings.margin),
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
        let checked = replay_through(structure, &path, passage, bounds, solver, ws);
        if checked.fits(limit) {
            return outcome(structure, path, &checked, repaired, iterations);
        }
        let narrower = best
            .as_ref()
            .is_none_or(|(_, b)| checked.final_measure() < b.final_measure());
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
            let stay = replay_through(structure, &nominal, passage, bounds, solver, ws);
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
    let slab = |b: usize| Passage::Slab {
        a: [
            directions[3 * b],
            directions[3 * b + 1],
            directions[3 * b + 2],
        ],
        h: widths[b],
    };
    certify_passages(
        structure,
        proposals,
        fallbacks,
        widths.len(),
        slab,
        settings,
        threads,
    )
}

/// `certify_passage` over windows (one per proposal) on std threads.
pub fn certify_windows_batch(
    structure: &Structure,
    proposals: &[f64],
    fallbacks: Option<&[f64]>,
    windows: &[Prism],
    settings: &MorphSettings,
    threads: usize,
) -> Vec<MorphOutcome> {
    let window = |b: usize| Passage::Window(&windows[b]);
    let count = windows.len();
    certify_passages(
        structure, proposals, fallbacks, count, window, settings, threads,
    )
}

/// The one batch loop of both: passage `b` for proposal `b`.
fn certify_passages<'p>(
    structure: &Structure,
    proposals: &[f64],
    fallbacks: Option<&[f64]>,
    count: usize,
    passage: impl Fn(usize) -> Passage<'p> + Sync,
    settings: &MorphSettings,
    threads: usize,
) -> Vec<MorphOutcome> {
    let m = structure.num_members();
    crate::batch::map_batch(
        count,
        threads,
        || Workspace::with_settings(structure, &settings.solver),
        |ws, b| {
            let fallback = fallbacks.map(|f| &f[b * m..(b + 1) * m]);
            let proposal = &proposals[b * m..(b + 1) * m];
            certify_passage(structure, proposal, fallback, &passage(b), settings, ws)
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
        assert_eq!(again.final_measure(), out.measure);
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
            assert!(out.measure <= h && out.path.len() > 2 * s.num_members());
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
            assert!(out.stable && (out.measure <= 1e-6) == out.fitted, "{out:?}");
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
            assert!(!out.fitted && !out.stable && out.measure.is_finite());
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
            assert!(gap <= 1e-9 && (again.final_measure() - out.measure).abs() <= 1e-12);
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

    /// A regular polygon of `sides` around the travel direction `n`, inradius `r`.
    fn polygon(n: [f64; 3], sides: usize, r: f64, turn: f64) -> Prism {
        let h = if n[0].abs() < 0.9 {
            [1.0, 0.0, 0.0]
        } else {
            [0.0, 1.0, 0.0]
        };
        let u = unit([
            n[1] * h[2] - n[2] * h[1],
            n[2] * h[0] - n[0] * h[2],
            n[0] * h[1] - n[1] * h[0],
        ]);
        let v = [
            n[1] * u[2] - n[2] * u[1],
            n[2] * u[0] - n[0] * u[2],
            n[0] * u[1] - n[1] * u[0],
        ];
        let faces: Vec<f64> = (0..sides)
            .flat_map(|k| {
                let t = turn + k as f64 * std::f64::consts::TAU / sides as f64;
                (0..3).map(move |ax| t.cos() * u[ax] + t.sin() * v[ax])
            })
            .collect();
        Prism::new(&n, &faces, &vec![r; sides]).unwrap()
    }

    #[test]
    fn windows_are_certified_on_every_face_at_once() {
        let s = six_bar();
        let mut ws = Workspace::new(&s);
        let settings = MorphSettings {
            bounds: (0.15, 0.35),
            ..MorphSettings::default()
        };
        let nominal = s.nominal_positions();
        let mut repaired = 0;
        for (k, (n, sides)) in [
            ([1.0, 0.0, 0.0], 4),
            ([0.3, 1.0, -0.2], 3),
            ([0.0, 0.4, 1.0], 6),
            ([1.0, 1.0, 1.0], 5),
        ]
        .into_iter()
        .enumerate()
        {
            let n = unit(n);
            // Just too small for the nominal shape: its excess is 5% of the inradius.
            let probe = polygon(n, sides, 1.0, 0.3 * k as f64);
            let r = 1.0 + probe.excess(nominal).excess;
            let window = polygon(n, sides, r / 1.05, 0.3 * k as f64);
            assert!(window.excess(nominal).excess > 0.0);
            let passage = Passage::Window(&window);
            let out = certify_passage(&s, &s.rest_lengths(), None, &passage, &settings, &mut ws);
            assert!(out.fitted && out.stable, "window {k}: {out:?}");
            repaired += usize::from(out.source == MorphSource::Repaired);
            // The replay from nominal reproduces it, and every node is inside every face.
            let again = replay_through(
                &s,
                &out.path,
                &passage,
                settings.bounds,
                &settings.solver,
                &mut ws,
            );
            assert!(again.fits(0.0) && max_gap(again.final_positions(), &out.positions) <= 1e-9);
            let e = window.excess(&out.positions);
            assert!(e.excess <= -0.5 * settings.margin * window.inradius());
            for (f, b) in window.faces() {
                for p in out.positions.chunks_exact(3) {
                    let q: f64 = (0..3).map(|ax| f[ax] * (p[ax] + e.translation[ax])).sum();
                    assert!(q <= b, "window {k}: a node {} outside", q - b);
                }
            }
        }
        assert_eq!(repaired, 4);
    }

    #[test]
    fn a_rectangular_window_certifies_both_of_its_slabs() {
        let s = six_bar();
        let mut ws = Workspace::new(&s);
        let settings = MorphSettings::default();
        let (ay, az) = ([0.0, 1.0, 0.0], [0.0, 0.0, 1.0]);
        let (hy, hz) = (
            0.93 * width(s.nominal_positions(), &ay),
            0.95 * width(s.nominal_positions(), &az),
        );
        let faces = [0.0, 1.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, -1.0];
        let window = Prism::new(
            &[1.0, 0.0, 0.0],
            &faces,
            &[hy / 2.0, hy / 2.0, hz / 2.0, hz / 2.0],
        )
        .unwrap();
        let out = certify_passage(
            &s,
            &s.rest_lengths(),
            None,
            &Passage::Window(&window),
            &settings,
            &mut ws,
        );
        assert!(out.fitted);
        let (wy, wz) = (width(&out.positions, &ay), width(&out.positions, &az));
        assert!(wy <= hy && wz <= hz, "{wy} <= {hy}, {wz} <= {hz}");
        // The excess is the larger slab excess, so the clearance is the smaller slab's.
        let slab_excess = f64::max((wy - hy) / 2.0, (wz - hz) / 2.0);
        assert!((out.measure - slab_excess).abs() < 1e-12);
        // One slab alone is narrowed along its own direction only.
        let one = certify(&s, &s.rest_lengths(), None, &ay, hy, &settings, &mut ws);
        assert!(one.fitted && width(&one.positions, &az) > hz);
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
        assert!(out.measure < width(s.nominal_positions(), &a));
        assert!(out.rest_lengths[..24]
            .iter()
            .all(|&r| (0.2..=0.3).contains(&r)));
        assert_replays(&s, &out, &a, settings.bounds);
    }
}
