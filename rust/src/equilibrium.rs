//! Forward kinematics: the stable static equilibrium for given rest lengths.
//!
//! Damped Newton on the elastic energy. The six rigid-body motions leave the Hessian
//! singular; a gauge pins six coordinates (all of one node, two of a second, one of a
//! third) so that no rigid motion survives, and each Newton step moves only the free ones.
//! At an equilibrium the pinned Hessian is positive definite exactly when the full Hessian
//! is positive definite off the rigid-body modes, so the same factorisation tells stability.
//!
//! The gauge is checked against the current geometry before every step, and re-chosen
//! from it once it holds the rigid motions less than a quarter as firmly as a fresh one
//! (`gauge_quality`, the determinant of the rigid velocities at the pins; both O(n),
//! against an O(n^3) or sparse factorisation). Why: internal forces are central, so the
//! gradient is always orthogonal to the rigid motions, and the forces on the six pinned
//! coordinates are fixed by the free ones through that 6x6 matrix: they vanish with the
//! free ones while it is invertible. A gauge chosen once from the start loses this as the
//! shape deforms: its pins hold the second node on a line and the third on a plane fixed in
//! space, and once the deformed shape no longer fits them (the second node's line misses
//! the first node by more than their new distance, say) the pinned energy has its minimum
//! where the gauge is singular. Newton then converged on the free coordinates (forces at
//! round-off) while the pinned ones kept forces of order one, until `max_iter`: 99 of 2000
//! six-bar pool samples at spread 0.249, all of which converged when restarted
//! (bench/convergence.py, docs/benchmarks.md). A fresh gauge is as well conditioned as the
//! shape is far from collinear, so forces on the free coordinates bound those on the pinned
//! ones. Keeping the start's gauge while it is good leaves small deformations on the
//! Newton path they had; re-choosing at every step converges too, but took 6% more time
//! per six-bar solve (the bench/fk.py workload). The six-bar's own nominal solve, from its
//! rectangles, degraded its start gauge to 1% of a fresh one's firmness before converging
//! in 35 iterations; it now takes 12, and the nominal equilibrium it returns is the same
//! icosahedron turned by a small rigid rotation (coordinates move by up to 0.11), so
//! body-frame positions of new pools are turned by the same rotation.
//!
//! When the Hessian is indefinite a Levenberg shift `lambda I` makes the step a descent
//! direction; a backtracking line search on the energy keeps every step downhill. The
//! shift grows tenfold while small and twofold once it damps the step, and shrinks
//! fourfold after every full step, so it tracks the threshold of positive definiteness
//! within a factor of two (a tenfold schedule locks it up to ten times too high, and
//! Newton crawls through indefinite regions).

use crate::batch::Cancel;
use crate::energy::{energy, energy_gradient, max_node_force};
use crate::error::{InputError, Result};
use crate::geometry::to_body_frame;
use crate::linsolve::{check_dense_size, Tangent};
use crate::structure::{CableLaw, Member, Structure, SAME_NOMINAL_TOLERANCE};

/// Which frame the returned positions are expressed in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Frame {
    /// Centroid at the origin, rotated to best align with the nominal shape (Kabsch).
    Body,
    /// The raw solver output.
    Solver,
}

crate::names::named_enum!(Frame, "frame", { Body => "body", Solver => "solver" });

/// How the dense path factors the tangent systems of a solve.
///
/// Both run the same damped Newton iteration (gauge, Levenberg shift, line search,
/// stability check); they differ in the linear algebra only, so their answers agree to
/// round-off (positions within 1e-10, the same flags: tests compare them).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// A batch's samples in lock-step, four to a SIMD register: one Cholesky instruction
    /// stream serves four samples (`lockstep`), with the Hessian assembled straight into
    /// its packed layout. Batches ([`solve_batch`]) of dense structures of at most
    /// [`crate::lockstep::LOCKSTEP_MAX_NODES`] nodes; larger structures, and single solves
    /// ([`solve`], which has no lanes to share), use `Reference`.
    Lockstep,
    /// One sample at a time, faer's dense Cholesky (the solver before the lock-step path).
    Reference,
}

crate::names::named_enum!(Method, "method", { Lockstep => "lockstep", Reference => "reference" });

/// Solver settings with the defaults users get from Python.
#[derive(Clone, Debug)]
pub struct SolverSettings {
    /// Convergence: largest net node force (Euclidean norm) at most `tol`.
    pub tol: f64,
    /// Newton iterations before giving up.
    pub max_iter: usize,
    pub frame: Frame,
    /// Structures with more nodes than this use the sparse Cholesky.
    pub dense_max_nodes: usize,
    /// How the dense path factors its tangent systems.
    pub method: Method,
    /// Checked before every Newton iteration: once set, solves stop as `Cancelled`.
    pub cancel: Cancel,
}

impl Default for SolverSettings {
    fn default() -> Self {
        Self {
            tol: 1e-9,
            max_iter: 100,
            frame: Frame::Body,
            dense_max_nodes: 100,
            method: Method::Lockstep,
            cancel: Cancel::default(),
        }
    }
}

impl SolverSettings {
    /// The one check of solver settings, called by every entry point (bindings, CLIs,
    /// dataset jobs) before any solve of `structure`.
    pub fn validate(&self, structure: &Structure) -> Result<()> {
        if !(self.tol.is_finite() && self.tol > 0.0) {
            return Err(InputError::new(
                "tol",
                format!("must be finite and > 0, got {}", self.tol),
            ));
        }
        // Reports and pool files store iteration counts as uint32.
        if !(1..=u32::MAX as usize).contains(&self.max_iter) {
            return Err(InputError::new(
                "max_iter",
                format!(
                    "must be between 1 and {} (iterations are stored as uint32), got {}",
                    u32::MAX,
                    self.max_iter
                ),
            ));
        }
        check_dense_size(structure.num_nodes(), self.dense_max_nodes)
    }
}

/// Why a solve stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Status {
    Converged,
    MaxIterations,
    /// The line search found no downhill step (round-off floor reached above `tol`).
    LineSearchFailed,
    /// Non-finite numbers appeared (a member collapsed to zero length).
    Diverged,
    /// `SolverSettings::cancel` was set: the positions are where the solve stopped and
    /// stability was not checked.
    Cancelled,
}

crate::names::named_enum!(Status, "status", {
    Converged => "converged",
    MaxIterations => "max_iterations",
    LineSearchFailed => "line_search_failed",
    Diverged => "diverged",
    Cancelled => "cancelled",
});

/// Per-solve report: failure is data, not an error.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolveReport {
    pub status: Status,
    pub converged: bool,
    /// Hessian positive definite off the rigid-body modes at the returned positions.
    pub stable: bool,
    pub iterations: usize,
    /// Largest net node force at the returned positions.
    pub residual: f64,
    pub energy: f64,
    /// Tangent factorisations run: one per Newton step, one per failed Levenberg shift,
    /// and the stability check.
    pub factorizations: usize,
}

/// Per-thread scratch space, so the Newton loop allocates nothing.
pub struct Workspace {
    bufs: Buffers,
    pub(crate) tangent: Tangent,
}

impl Workspace {
    pub fn new(structure: &Structure) -> Self {
        Self::with_settings(structure, &SolverSettings::default())
    }

    pub fn with_settings(structure: &Structure, settings: &SolverSettings) -> Self {
        Self {
            bufs: Buffers::new(structure.dof()),
            tangent: Tangent::new(structure, structure.num_nodes() > settings.dense_max_nodes),
        }
    }
}

fn point(x: &[f64], k: usize) -> [f64; 3] {
    [x[3 * k], x[3 * k + 1], x[3 * k + 2]]
}

fn sub(p: [f64; 3], q: [f64; 3]) -> [f64; 3] {
    [p[0] - q[0], p[1] - q[1], p[2] - q[2]]
}

fn cross(u: [f64; 3], v: [f64; 3]) -> [f64; 3] {
    [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ]
}

/// Six coordinates whose pinning removes every rigid motion of the configuration `x`.
///
/// All of node a = 0, two coordinates of the node b farthest from it, one of the node c
/// farthest from the line ab; each chosen to maximise [`gauge_quality`] at `x`.
pub fn gauge_pins(x: &[f64]) -> [usize; 6] {
    let n = x.len() / 3;
    let norm2 = |v: [f64; 3]| v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
    let argmax_abs = |v: [f64; 3]| {
        (0..3).fold(
            0,
            |best, k| if v[k].abs() > v[best].abs() { k } else { best },
        )
    };
    // The node with the largest key (the last of equals), each key evaluated once: the
    // solver calls this every iteration.
    let farthest = |key: &dyn Fn([f64; 3]) -> f64| {
        let mut best = (0, f64::NEG_INFINITY);
        for k in 0..n {
            let value = key(point(x, k));
            if value.total_cmp(&best.1).is_ge() {
                best = (k, value);
            }
        }
        best.0
    };
    let a = 0;
    let b = farthest(&|p| norm2(sub(p, point(x, a))));
    let e = sub(point(x, b), point(x, a));
    let c = farthest(&|p| norm2(cross(e, sub(p, point(x, a)))));
    // Node b keeps its coordinate along e's dominant axis; the other two are pinned.
    let along = argmax_abs(e);
    let [b1, b2] = match along {
        0 => [1, 2],
        1 => [0, 2],
        _ => [0, 1],
    };
    // Rotation about e moves c along e x (c - a): pin that coordinate.
    let cz = argmax_abs(cross(e, sub(point(x, c), point(x, a))));
    [
        3 * a,
        3 * a + 1,
        3 * a + 2,
        3 * b + b1,
        3 * b + b2,
        3 * c + cz,
    ]
}

/// How firmly the pins (as [`gauge_pins`] lays them out) hold the rigid motions of `x`:
/// `|det|` of the 6x6 matrix of rigid velocities at the pinned coordinates, zero when a
/// rigid motion leaves every pin in place.
///
/// Node a's pins take the translations; what remains is the 3x3 map from a rotation `w`
/// about a to the pinned velocity components of b and c, `w x e` off e's free axis k and
/// `(w x d)` at c's pinned axis j (e = b - a, d = c - a), whose determinant is
/// `e_k (e x d)_j`.
pub fn gauge_quality(x: &[f64], pins: &[usize; 6]) -> f64 {
    let (a, b, c) = (pins[0] / 3, pins[3] / 3, pins[5] / 3);
    let free_axis = 3 - pins[3] % 3 - pins[4] % 3;
    let e = sub(point(x, b), point(x, a));
    let d = sub(point(x, c), point(x, a));
    (e[free_axis] * cross(e, d)[pins[5] % 3]).abs()
}

/// Keeps `pins` while they hold `x` at least a quarter as firmly as a fresh choice would.
///
/// Internal forces are central, so the forces on the pinned coordinates follow from the
/// free ones through the gauge; a gauge that has degraded as the shape moved lets them
/// stay large while the free ones vanish (see the module). A quarter bounds that
/// amplification at four times a fresh gauge's; the stalling samples fell to 0.10-0.30
/// within four steps on their way to zero, and small deformations (spread 0.05) keep
/// their start gauge, at no cost in iterations.
fn refresh_gauge(x: &[f64], pins: &mut [usize; 6]) {
    let fresh = gauge_pins(x);
    if gauge_quality(x, pins) < 0.25 * gauge_quality(x, &fresh) {
        *pins = fresh;
    }
}

/// Typical diagonal entry of the Hessian: the scale for shifts and the gauge rows.
pub(crate) fn stiffness_scale(structure: &Structure) -> f64 {
    let total: f64 = structure.members().iter().map(|m| 2.0 * m.stiffness).sum();
    total / structure.dof() as f64
}

/// Which stage of a solve a [`Newton`] state is in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Stage {
    /// Damped Newton iterations: factorisations at the Levenberg shift.
    Iterating,
    /// The stability check: one factorisation at a slightly negative shift.
    Stability,
    Finished,
}

/// What a [`Newton`] state needs from its driver next.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Next {
    /// Factor `H + shift I` at the current positions with `pins` (then call `factored`).
    Factor,
    /// Solve the last factor for `step` = -grad, pinned entries zero (then call `stepped`).
    Solve,
    /// Done: call `report`.
    Finished,
}

/// Scratch vectors of one solve (3n each).
pub(crate) struct Buffers {
    pub(crate) grad: Vec<f64>,
    pub(crate) step: Vec<f64>,
    pub(crate) trial: Vec<f64>,
}

impl Buffers {
    pub(crate) fn new(dof: usize) -> Self {
        Self {
            grad: vec![0.0; dof],
            step: vec![0.0; dof],
            trial: vec![0.0; dof],
        }
    }

    /// The Newton right-hand side: `step = -grad` with the pinned coordinates at zero.
    pub(crate) fn newton_rhs(&mut self, pins: &[usize; 6]) {
        for (s, g) in self.step.iter_mut().zip(&self.grad) {
            *s = -g;
        }
        for &p in pins {
            self.step[p] = 0.0;
        }
    }
}

/// One sample's damped Newton solve as a state machine, so that a driver can factor the
/// tangent systems of several samples together (the lock-step path) or one at a time (the
/// reference path) with the same iteration logic. Between `Factor` and `Solve` requests it
/// does everything else itself: gauge, Levenberg shift, line search, convergence tests.
pub(crate) struct Newton<'a> {
    structure: &'a Structure,
    rest: &'a [f64],
    settings: &'a SolverSettings,
    pub(crate) pins: [usize; 6],
    scale: f64,
    min_shift: f64,
    /// The Levenberg shift of the iteration in progress.
    shift: f64,
    status: Status,
    iterations: usize,
    e: f64,
    residual: f64,
    stable: bool,
    stage: Stage,
    factorizations: usize,
}

impl<'a> Newton<'a> {
    /// Starts a solve from `x`; returns the state and its first request.
    pub(crate) fn start(
        structure: &'a Structure,
        rest: &'a [f64],
        settings: &'a SolverSettings,
        x: &[f64],
        bufs: &mut Buffers,
    ) -> (Self, Next) {
        let scale = stiffness_scale(structure);
        let mut state = Self {
            structure,
            rest,
            settings,
            pins: [0; 6],
            scale,
            min_shift: 1e-10 * scale,
            shift: 0.0,
            status: Status::MaxIterations,
            iterations: 0,
            e: f64::NAN,
            residual: f64::NAN,
            stable: false,
            stage: Stage::Finished,
            factorizations: 0,
        };
        // Between the samples of a batch: a cancelled batch skips the rest at no cost.
        if settings.cancel.is_cancelled() {
            state.status = Status::Cancelled;
            return (state, Next::Finished);
        }
        state.pins = gauge_pins(x);
        state.e = energy_gradient(structure, x, rest, &mut bufs.grad);
        state.residual = max_node_force(&bufs.grad);
        state.stage = Stage::Iterating;
        let next = state.head(x);
        (state, next)
    }

    /// The shift of the factorisation requested.
    pub(crate) fn factor_shift(&self) -> f64 {
        if self.stage == Stage::Stability {
            -1e-9 * self.scale
        } else {
            self.shift
        }
    }

    /// The rest lengths being solved for.
    pub(crate) fn rest(&self) -> &'a [f64] {
        self.rest
    }

    /// The stiffness scale of the structure (the sparse path's gauge rows).
    pub(crate) fn scale(&self) -> f64 {
        self.scale
    }

    /// The top of a Newton iteration: stop, or refresh the gauge and ask for a factor.
    fn head(&mut self, x: &[f64]) -> Next {
        if self.iterations >= self.settings.max_iter {
            return self.end_iterations(x);
        }
        if !(self.residual.is_finite() && self.e.is_finite()) {
            self.status = Status::Diverged;
            return self.end_iterations(x);
        }
        if self.residual <= self.settings.tol {
            self.status = Status::Converged;
            return self.end_iterations(x);
        }
        if self.settings.cancel.is_cancelled() {
            self.status = Status::Cancelled;
            self.stage = Stage::Finished;
            return Next::Finished;
        }
        self.iterations += 1;
        // Newton step on the pinned system, shifted until positive definite.
        refresh_gauge(x, &mut self.pins);
        Next::Factor
    }

    /// After the iterations: the stability check at the returned positions.
    fn end_iterations(&mut self, x: &[f64]) -> Next {
        if self.status == Status::MaxIterations && self.residual <= self.settings.tol {
            self.status = Status::Converged;
        }
        refresh_gauge(x, &mut self.pins);
        if self.residual.is_finite() {
            self.stage = Stage::Stability;
            Next::Factor
        } else {
            self.stage = Stage::Finished;
            Next::Finished
        }
    }

    /// The outcome of the requested factorisation: positive definite or not.
    pub(crate) fn factored(&mut self, positive_definite: bool) -> Next {
        self.factorizations += 1;
        if self.stage == Stage::Stability {
            self.stable = positive_definite;
            self.stage = Stage::Finished;
            return Next::Finished;
        }
        if positive_definite {
            return Next::Solve;
        }
        // Small shifts only regularise: find one fast. Large ones damp the step, whose
        // length goes like 1 / (shift - |most negative eigenvalue|): overshooting the
        // threshold tenfold would cut it tenfold, so approach it in factors of two.
        let factor = if self.shift < 1e-2 * self.scale {
            10.0
        } else {
            2.0
        };
        self.shift = (factor * self.shift).max(1e-6 * self.scale);
        if self.shift > 1e12 * self.scale {
            // Give up shifting: step with the last (failed) factor; the line search judges.
            return Next::Solve;
        }
        Next::Factor
    }

    /// Takes the solved step (`bufs.step`): line search, update, next iteration.
    pub(crate) fn stepped(&mut self, x: &mut [f64], bufs: &mut Buffers) -> Next {
        let (structure, rest) = (self.structure, self.rest);
        let slope: f64 = bufs.step.iter().zip(&bufs.grad).map(|(s, g)| s * g).sum();
        // Backtracking on the energy; the slack absorbs round-off once steps are tiny.
        let slack = 1e-13 * (1.0 + self.e.abs());
        let mut alpha = 1.0;
        let mut accepted = false;
        while alpha > 1e-12 {
            for ((t, xi), s) in bufs.trial.iter_mut().zip(x.iter()).zip(&bufs.step) {
                *t = xi + alpha * s;
            }
            let e_trial = energy(structure, &bufs.trial, rest);
            if e_trial.is_finite() && e_trial <= self.e + 1e-4 * alpha * slope.min(0.0) + slack {
                accepted = true;
                break;
            }
            alpha *= 0.5;
        }
        if !accepted {
            self.status = Status::LineSearchFailed;
            return self.end_iterations(x);
        }
        x.copy_from_slice(&bufs.trial);
        self.e = energy_gradient(structure, x, rest, &mut bufs.grad);
        self.residual = max_node_force(&bufs.grad);
        // Relax the shift after a full step so Newton regains quadratic convergence.
        if alpha == 1.0 {
            self.shift = if self.shift * 0.25 < self.min_shift {
                0.0
            } else {
                self.shift * 0.25
            };
        }
        self.head(x)
    }

    /// The report of a finished solve; turns `x` into the requested frame.
    pub(crate) fn report(&self, x: &mut [f64]) -> SolveReport {
        if self.status == Status::Cancelled {
            // Where the solve stopped, in the solver's frame, stability unchecked.
            return SolveReport {
                status: Status::Cancelled,
                converged: false,
                stable: false,
                iterations: self.iterations,
                residual: self.residual,
                energy: self.e,
                factorizations: self.factorizations,
            };
        }
        if self.settings.frame == Frame::Body && self.residual.is_finite() {
            to_body_frame(x, self.structure.nominal_positions());
        }
        SolveReport {
            status: self.status,
            converged: self.status == Status::Converged,
            stable: self.stable,
            iterations: self.iterations,
            residual: self.residual,
            energy: self.e,
            factorizations: self.factorizations,
        }
    }
}

/// The report of a solve stopped before it started.
const CANCELLED_UNSTARTED: SolveReport = SolveReport {
    status: Status::Cancelled,
    converged: false,
    stable: false,
    iterations: 0,
    residual: f64::NAN,
    energy: f64::NAN,
    factorizations: 0,
};

/// Whether `settings` send solves of `structure` down the lock-step dense path.
///
/// The lock-step kernel assembles the linear law's member blocks itself, so structures
/// under the tension-only cable law take the reference path (the law's energy, gradient
/// and Hessian are written once, in `energy`).
fn uses_lockstep(structure: &Structure, settings: &SolverSettings) -> bool {
    settings.method == Method::Lockstep
        && structure.cable_law() == CableLaw::Linear
        && structure.num_nodes() <= settings.dense_max_nodes
        && structure.num_nodes() <= crate::lockstep::LOCKSTEP_MAX_NODES
}

/// Solves one equilibrium in place: `x` holds the start on entry and the answer on exit.
///
/// One sample alone runs the reference factorisation whatever `settings.method` says: the
/// lock-step path pays only when several samples share its lanes (a lone sample there
/// would leave three of four idle and take longer than faer), so it serves batches
/// ([`solve_batch`]). The callers of single solves (morphing, IK, sensitivities, nominal
/// equilibria) thus compute what they computed before the lock-step path, bit for bit.
///
/// Inputs are assumed validated (see `Structure::check_rest_lengths` / `check_positions`).
pub fn solve(
    structure: &Structure,
    rest: &[f64],
    x: &mut [f64],
    settings: &SolverSettings,
    ws: &mut Workspace,
) -> SolveReport {
    let (mut state, mut next) = Newton::start(structure, rest, settings, x, &mut ws.bufs);
    loop {
        next = match next {
            Next::Factor => {
                let ok = ws.tangent.factor(
                    structure,
                    x,
                    rest,
                    &state.pins,
                    state.factor_shift(),
                    state.scale(),
                );
                state.factored(ok)
            }
            Next::Solve => {
                ws.bufs.newton_rhs(&state.pins);
                ws.tangent.solve_in_place(&mut ws.bufs.step);
                state.stepped(x, &mut ws.bufs)
            }
            Next::Finished => return state.report(x),
        };
    }
}

/// Where each sample of a batch starts.
#[derive(Clone, Copy, Debug)]
pub enum Start<'a> {
    /// The structure's nominal equilibrium.
    Nominal,
    /// One configuration (3n values) shared by every sample.
    Shared(&'a [f64]),
    /// One configuration per sample (B * 3n values).
    PerSample(&'a [f64]),
}

impl Start<'_> {
    /// Writes sample `b`'s start into `x`.
    fn write(&self, structure: &Structure, b: usize, x: &mut [f64]) {
        let dof = x.len();
        match self {
            Start::Nominal => x.copy_from_slice(structure.nominal_positions()),
            Start::Shared(x0) => x.copy_from_slice(x0),
            Start::PerSample(xs) => x.copy_from_slice(&xs[b * dof..(b + 1) * dof]),
        }
    }
}

/// One thread's range of a batch for the lock-step driver: samples `lo..lo + out.len()`.
struct BatchJobs<'a> {
    structure: &'a Structure,
    settings: &'a SolverSettings,
    rest: &'a [f64],
    start: Start<'a>,
    lo: usize,
    out: Vec<(Vec<f64>, Option<SolveReport>)>,
}

impl<'a> crate::lockstep::Jobs<'a> for BatchJobs<'a> {
    fn structure(&self) -> &'a Structure {
        self.structure
    }

    fn settings(&self) -> &'a SolverSettings {
        self.settings
    }

    fn count(&self) -> usize {
        self.out.len()
    }

    fn rest(&self, k: usize) -> &'a [f64] {
        let m = self.structure.num_members();
        &self.rest[(self.lo + k) * m..(self.lo + k + 1) * m]
    }

    fn start(&mut self, k: usize, x: &mut [f64]) {
        self.start.write(self.structure, self.lo + k, x);
    }

    fn done(&mut self, k: usize, x: &[f64], report: SolveReport) {
        self.out[k] = (x.to_vec(), Some(report));
    }
}

/// Solves a batch on `threads` std threads. Returns positions (B * 3n) and reports (B).
///
/// Inputs are assumed validated. Results do not depend on `threads`.
pub fn solve_batch(
    structure: &Structure,
    rest: &[f64],
    start: Start<'_>,
    settings: &SolverSettings,
    threads: usize,
) -> (Vec<f64>, Vec<SolveReport>) {
    let m = structure.num_members();
    let dof = structure.dof();
    let count = rest.len() / m;
    let results = if uses_lockstep(structure, settings) {
        // Each thread's contiguous range in lock-step groups, refilled as samples finish.
        crate::batch::map_ranges(
            count,
            threads,
            || crate::lockstep::LaneWorkspace::new(structure),
            |lanes, range| {
                let mut jobs = BatchJobs {
                    structure,
                    settings,
                    rest,
                    start,
                    lo: range.start,
                    out: vec![(Vec::new(), None); range.len()],
                };
                lanes.solve_all(&mut jobs);
                jobs.out
            },
        )
    } else {
        crate::batch::map_batch(
            count,
            threads,
            || Workspace::with_settings(structure, settings),
            |ws, b| {
                let mut x = vec![0.0; dof];
                start.write(structure, b, &mut x);
                let report = solve(structure, &rest[b * m..(b + 1) * m], &mut x, settings, ws);
                (x, Some(report))
            },
        )
    };
    let mut positions = Vec::with_capacity(count * dof);
    let mut reports = Vec::with_capacity(count);
    for (x, r) in results {
        positions.extend_from_slice(&x);
        // Both drivers finish every sample they are given.
        reports.push(r.unwrap_or(CANCELLED_UNSTARTED));
    }
    (positions, reports)
}

// The nominal equilibrium ------------------------------------------------------------------

/// Largest net node force a stored nominal equilibrium may carry when read back: ten times
/// the default solve tolerance, room for the round-off of centring and of other CPUs.
pub const NOMINAL_RESIDUAL_TOL: f64 = 1e-8;

/// Validates the model and solves its nominal equilibrium from `initial_guess` (3n
/// values): the stable equilibrium at the nominal rest lengths, centroid at the origin.
pub fn nominal_equilibrium(
    num_nodes: usize,
    members: Vec<Member>,
    initial_guess: &[f64],
) -> Result<Structure> {
    let model = Structure::checked(num_nodes, members, initial_guess, "initial_guess")?;
    let settings = SolverSettings {
        frame: Frame::Solver,
        max_iter: 500,
        ..SolverSettings::default()
    };
    let mut positions = initial_guess.to_vec();
    let mut workspace = Workspace::with_settings(&model, &settings);
    let report = solve(
        &model,
        &model.rest_lengths(),
        &mut positions,
        &settings,
        &mut workspace,
    );
    if !(report.converged && report.stable) {
        let why = if report.converged {
            "the equilibrium found is not stable".to_string()
        } else {
            format!(
                "the largest net node force is still {:.3e} after {} iterations, above the \
                 absolute tolerance {:.0e} (forces scale with stiffness x length)",
                report.residual, report.iterations, settings.tol
            )
        };
        return Err(InputError::new(
            "rest_lengths",
            format!(
                "the nominal rest lengths have no stable equilibrium near the initial guess: {why}"
            ),
        ));
    }
    // A member solved to (numerically) zero length: the structure collapsed onto itself.
    let length = |x: &[f64], m: &Member| {
        let [i, j] = m.nodes;
        (0..3)
            .map(|a| (x[3 * i + a] - x[3 * j + a]).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    let members = model.members();
    let scale = members
        .iter()
        .map(|m| m.rest_length.max(length(initial_guess, m)))
        .fold(0.0, f64::max);
    let shortest = (0..members.len())
        .map(|k| (length(&positions, &members[k]), k))
        .fold((f64::INFINITY, 0), |a, b| if b.0 < a.0 { b } else { a });
    if shortest.0 <= 1e-9 * scale {
        return Err(InputError::new(
            "rest_lengths",
            format!(
                "the nominal equilibrium collapses member {} to length {:.1e}: the rest \
                 lengths hold no shape",
                shortest.1, shortest.0
            ),
        ));
    }
    crate::geometry::center(&mut positions);
    Structure::new(num_nodes, model.members().to_vec(), &positions)
}

impl Structure {
    /// The model with its nominal equilibrium given (read back from a dataset file or a
    /// checkpoint) and kept bit for bit. Verified, not solved: the positions must be
    /// centred (centroid within `SAME_NOMINAL_TOLERANCE`), carry a net node force of at
    /// most [`NOMINAL_RESIDUAL_TOL`] at the nominal rest lengths (one gradient evaluation)
    /// and be stable (one factorisation, the price of one Newton iteration; without it a
    /// saddle would pass, and every solve from nominal and every morph certificate, a path
    /// from nominal, would start on it).
    pub fn with_nominal(num_nodes: usize, members: Vec<Member>, nominal: &[f64]) -> Result<Self> {
        let structure = Structure::new(num_nodes, members, nominal)?;
        structure.verify_nominal()?;
        Ok(structure)
    }

    /// The same model under the cable law `law`, its nominal positions kept bit for bit
    /// and verified under the new law as [`Structure::with_nominal`] verifies them. A
    /// nominal equilibrium whose cables are all taut is the same equilibrium under both
    /// laws (same forces, same Hessian); one with a pushing cable is not one under the
    /// tension-only law, and is refused naming `cable_law`.
    pub fn with_cable_law(&self, law: CableLaw) -> Result<Self> {
        let structure = self.set_cable_law(law);
        structure.verify_nominal().map_err(|e| {
            let slack =
                crate::validity::slack_cables(self, &self.rest_lengths(), self.nominal_positions());
            InputError::new(
                "cable_law",
                format!(
                    "{law}: the nominal positions {} (slack cables at nominal: {slack:?})",
                    e.problem
                ),
            )
        })?;
        Ok(structure)
    }

    /// The checks of [`Structure::with_nominal`] on this structure's nominal positions.
    fn verify_nominal(&self) -> Result<()> {
        let (structure, num_nodes, nominal) = (self, self.num_nodes(), self.nominal_positions());
        let fail = |problem: String| Err(InputError::new("nominal_positions", problem));
        let off_centre = (0..3)
            .map(|a| nominal.iter().skip(a).step_by(3).sum::<f64>() / num_nodes as f64)
            .fold(0.0_f64, |m, c| m.max(c.abs()));
        if off_centre > SAME_NOMINAL_TOLERANCE {
            return fail(format!(
                "are not centred (the centroid is {off_centre:.3e} from the origin, at most \
                 {SAME_NOMINAL_TOLERANCE:e} allowed)"
            ));
        }
        // No iteration: the residual and the stability at the stored positions, judged by
        // the solver's own rules. (`validate` refuses `max_iter = 0` from users, for whom
        // it would be a mistake; here it is the point.)
        let settings = SolverSettings {
            tol: NOMINAL_RESIDUAL_TOL,
            max_iter: 0,
            frame: Frame::Solver,
            ..SolverSettings::default()
        };
        let mut x = nominal.to_vec();
        let mut workspace = Workspace::with_settings(structure, &settings);
        let rest = structure.rest_lengths();
        let report = solve(structure, &rest, &mut x, &settings, &mut workspace);
        if !(report.converged && report.stable) {
            return fail(format!(
                "are not a stable equilibrium at the nominal rest lengths (net node force \
                 {:.3e}, at most {NOMINAL_RESIDUAL_TOL:e} allowed; stable={})",
                report.residual, report.stable
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::presets::{prism, six_bar};
    use crate::structure::{Member, MemberKind};

    fn lengths(s: &Structure, x: &[f64]) -> Vec<f64> {
        s.members()
            .iter()
            .map(|m| {
                let [i, j] = m.nodes;
                (0..3)
                    .map(|a| (x[3 * i + a] - x[3 * j + a]).powi(2))
                    .sum::<f64>()
                    .sqrt()
            })
            .collect()
    }

    #[test]
    fn settings_validate_names_the_bad_field() {
        let s = six_bar();
        assert!(SolverSettings::default().validate(&s).is_ok());
        let bad = |settings: SolverSettings| settings.validate(&s).unwrap_err().argument;
        for tol in [0.0, -1e-9, f64::NAN, f64::INFINITY] {
            let settings = SolverSettings {
                tol,
                ..SolverSettings::default()
            };
            assert_eq!(bad(settings), "tol");
        }
        for max_iter in [0, u32::MAX as usize + 1] {
            let settings = SolverSettings {
                max_iter,
                ..SolverSettings::default()
            };
            assert_eq!(bad(settings), "max_iter");
        }
        assert_eq!("body".parse::<Frame>().unwrap(), Frame::Body);
        assert_eq!(Status::MaxIterations.as_str(), "max_iterations");
    }

    #[test]
    fn nominal_six_bar_is_the_regular_icosahedron() {
        let s = six_bar();
        let x = s.nominal_positions();
        let l = lengths(&s, x);
        for (m, len) in s.members().iter().zip(&l) {
            let expected = if m.kind == MemberKind::Rod {
                0.4880
            } else {
                0.2989
            };
            assert!((len - expected).abs() < 5e-4, "{:?} length {len}", m.kind);
        }
        let cable = l[0];
        assert!(
            l[..24].iter().all(|v| (v - cable).abs() < 1e-9),
            "cables not all equal"
        );
        let mut g = vec![0.0; s.dof()];
        energy_gradient(&s, x, &s.rest_lengths(), &mut g);
        assert!(max_node_force(&g) < 1e-9);
    }

    #[test]
    fn perturbed_rest_lengths_converge_to_stable_equilibria() {
        let s = six_bar();
        let settings = SolverSettings::default();
        let mut ws = Workspace::new(&s);
        for k in 0..50 {
            let mut rest = s.rest_lengths();
            for (j, r) in rest.iter_mut().take(24).enumerate() {
                *r += 0.05 * ((k * 31 + j * 17) as f64 * 0.37).sin();
            }
            let mut x = s.nominal_positions().to_vec();
            let report = solve(&s, &rest, &mut x, &settings, &mut ws);
            assert!(report.converged && report.stable, "sample {k}: {report:?}");
            let mut g = vec![0.0; s.dof()];
            energy_gradient(&s, &x, &rest, &mut g);
            assert!(max_node_force(&g) <= settings.tol);
        }
    }

    #[test]
    fn prisms_have_stable_nominal_equilibria() {
        for p in [3, 4, 10, 40] {
            let s = prism(p).expect("valid prism");
            assert_eq!(s.num_nodes(), 2 * p);
        }
        assert!(prism(2).is_err());
    }

    #[test]
    fn prisms_past_the_stability_bound_are_refused_without_allocating() {
        use crate::presets::MAX_PRISM_STRUTS;
        assert!(prism(MAX_PRISM_STRUTS).is_ok());
        for p in [MAX_PRISM_STRUTS + 1, 1 << 31, usize::MAX] {
            let e = prism(p).expect_err("beyond the bound");
            assert_eq!(e.argument, "p");
            assert!(e.problem.contains("3 <= p <= 510"), "{e}");
        }
    }

    #[test]
    fn a_cancelled_solve_stops_at_once() {
        let s = six_bar();
        let settings = SolverSettings {
            tol: 1e-300, // unreachable: without the flag this would run to max_iter
            max_iter: usize::MAX,
            cancel: crate::batch::Cancel::new(),
            ..SolverSettings::default()
        };
        settings.cancel.cancel();
        let rest = vec![s.rest_lengths(); 1000].concat();
        let (_, reports) = solve_batch(&s, &rest, Start::Nominal, &settings, 2);
        assert!(reports
            .iter()
            .all(|r| r.status == Status::Cancelled && !r.converged && r.iterations == 0));
    }

    /// Cable rest lengths of six-bar pool samples (spread 0.24, seed 0) that stalled with
    /// the gauge chosen once at the start: free forces at 1e-13, forces of 1.4, 2.0 and 2.6
    /// on the pinned coordinates after 100 iterations, the start's gauge singular there.
    #[rustfmt::skip]
    const START_GAUGE_STALLS: [[f64; 24]; 3] = [
        [
            0.3928032718014181, 0.23483750654530178, 0.3667067868693716, 0.21060948331451332,
            0.08318184910207366, 0.4158705706972333, 0.4435108795236518, 0.018117378848436172,
            0.2389491599215285, 0.3097885965346811, 0.4534666508041524, 0.09875398756026799,
            0.24730378353306962, 0.16315909573026702, 0.38716238603806097, 0.44700873448402045,
            0.05342018865086287, 0.318906787031186, 0.08758153127932708, 0.434521800875438,
            0.41905871118477045, 0.12542569020609964, 0.05045330240898813, 0.2822189620955987,
        ],
        [
            0.4742186405784973, 0.46313627586733197, 0.3285239822244531, 0.1119586836216587,
            0.3781234772286033, 0.4581416734051439, 0.21496598788425442, 0.32124811514532725,
            0.4692139565847368, 0.36727076394504227, 0.22652916148497101, 0.3477756207945193,
            0.3730160135928975, 0.1235583390498774, 0.33464642831111463, 0.4350603412359717,
            0.0989230326344048, 0.07374868032919116, 0.3033389283317991, 0.3465285849575489,
            0.1333876359575708, 0.0648918024142337, 0.041330199760590186, 0.3990304110453462,
        ],
        [
            0.3524948064487479, 0.02981465162612565, 0.1934750218134907, 0.30897184441293285,
            0.444808699952144, 0.4129017071750537, 0.019399211649670012, 0.058813725067467265,
            0.45603634547042776, 0.22368655046474356, 0.135126088159293, 0.43802204771078357,
            0.19139099003912008, 0.17750643170554703, 0.18624049450441243, 0.03765613964727363,
            0.4107080538767198, 0.2653521378419171, 0.05686317508264968, 0.042772853711853964,
            0.23916624507762094, 0.11673555156809984, 0.19576599206116838, 0.4536563457600927,
        ],
    ];

    #[test]
    fn large_deformations_do_not_stall_on_the_gauge() {
        let s = six_bar();
        for (k, cables) in START_GAUGE_STALLS.iter().enumerate() {
            let mut rest = s.rest_lengths();
            rest[..24].copy_from_slice(cables);
            let [(xd, rd), (xs, rs)] = dense_and_sparse(&s, &rest);
            for (path, report, x) in [("dense", rd, &xd), ("sparse", rs, &xs)] {
                assert!(report.converged && report.stable, "{k} {path}: {report:?}");
                // Every node, pinned or not, is in balance.
                let mut g = vec![0.0; s.dof()];
                energy_gradient(&s, x, &rest, &mut g);
                assert!(
                    max_node_force(&g) <= 1e-9,
                    "{k} {path}: {}",
                    max_node_force(&g)
                );
            }
            let gap = xd
                .iter()
                .zip(&xs)
                .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
            assert!(gap < 1e-9, "{k}: dense and sparse differ by {gap}");
        }
    }

    /// The 6x6 matrix of rigid velocities (3 translations, 3 rotations) at the pins.
    fn rigid_velocities_at(x: &[f64], pins: &[usize; 6]) -> nalgebra::Matrix6<f64> {
        nalgebra::Matrix6::from_fn(|row, mode| {
            let (node, axis) = (pins[row] / 3, pins[row] % 3);
            if mode < 3 {
                return f64::from(u8::from(axis == mode));
            }
            // (w x r)[axis] for the unit rotation w about axis `mode - 3`.
            let r = [x[3 * node], x[3 * node + 1], x[3 * node + 2]];
            let w = mode - 3;
            let (p, q) = ((w + 1) % 3, (w + 2) % 3);
            if axis == p {
                -r[q]
            } else if axis == q {
                r[p]
            } else {
                0.0
            }
        })
    }

    /// Random shapes a unit across, from round (flatness 1) to flat (0.1).
    fn random_shapes(count: usize) -> Vec<(f64, Vec<f64>)> {
        let mut state = 0x9e37_79b9_7f4a_7c15_u64;
        let mut uniform = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        (0..count)
            .map(|trial| {
                let flatness = [1.0, 0.3, 0.1][trial % 3];
                let x = (0..12 * 3)
                    .map(|k| uniform() * if k % 3 == 2 { flatness } else { 1.0 })
                    .collect();
                (flatness, x)
            })
            .collect()
    }

    #[test]
    fn the_gauge_of_a_shape_is_well_conditioned_on_it() {
        // The pins chosen from a shape pin down every rigid motion of it, with room to spare.
        for (trial, (flatness, x)) in random_shapes(200).iter().enumerate() {
            let pins = gauge_pins(x);
            let smallest = rigid_velocities_at(x, &pins).singular_values().min();
            assert!(smallest > 0.02 * flatness, "trial {trial}: {smallest}");
        }
    }

    #[test]
    fn gauge_quality_is_the_determinant_of_the_rigid_velocities_at_the_pins() {
        let shapes = random_shapes(60);
        for (trial, pair) in shapes.windows(2).enumerate() {
            let (x, other) = (&pair[0].1, &pair[1].1);
            // Pins of this shape and of another one, which may hold this one poorly.
            for pins in [gauge_pins(x), gauge_pins(other)] {
                let det = rigid_velocities_at(x, &pins).determinant().abs();
                let quality = gauge_quality(x, &pins);
                assert!(
                    (quality - det).abs() <= 1e-12,
                    "trial {trial}: {quality} vs {det}"
                );
            }
        }
        // A rotation about the line ab leaves c's pin in place once c lies on that line.
        let mut x = shapes[0].1.clone();
        let pins = gauge_pins(&x);
        let (a, b, c) = (pins[0] / 3, pins[3] / 3, pins[5] / 3);
        for k in 0..3 {
            x[3 * c + k] = 0.5 * (x[3 * a + k] + x[3 * b + k]);
        }
        assert!(gauge_quality(&x, &pins) < 1e-15);
    }

    /// Solves with the dense and the sparse path from the same start.
    fn dense_and_sparse(s: &Structure, rest: &[f64]) -> [(Vec<f64>, SolveReport); 2] {
        [s.num_nodes(), 0].map(|dense_max_nodes| {
            let settings = SolverSettings {
                dense_max_nodes,
                ..SolverSettings::default()
            };
            let mut ws = Workspace::with_settings(s, &settings);
            let mut x = s.nominal_positions().to_vec();
            let report = solve(s, rest, &mut x, &settings, &mut ws);
            (x, report)
        })
    }

    #[test]
    fn sparse_path_reaches_the_dense_equilibrium() {
        for s in [six_bar(), prism(10).expect("valid prism")] {
            let mut rest = s.rest_lengths();
            for (k, r) in rest.iter_mut().enumerate() {
                *r *= 1.0 + 0.04 * ((k as f64) * 0.61).sin();
            }
            let [(xd, rd), (xs, rs)] = dense_and_sparse(&s, &rest);
            assert!(rd.converged && rd.stable, "dense {rd:?}");
            assert!(rs.converged && rs.stable, "sparse {rs:?}");
            assert_eq!(rd.iterations, rs.iterations);
            let gap = xd
                .iter()
                .zip(&xs)
                .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
            assert!(gap < 1e-9, "positions differ by {gap}");
        }
    }

    #[test]
    fn large_prism_solves_through_the_sparse_path() {
        let s = prism(500).expect("valid prism");
        let settings = SolverSettings::default();
        assert!(s.num_nodes() > settings.dense_max_nodes);
        let mut ws = Workspace::new(&s);
        assert!(matches!(ws.tangent, Tangent::Sparse(_)));
        // Shorten the actuated (vertical) cables by 2%: more prestress, a new stable shape.
        let mut rest = s.rest_lengths();
        let verticals = s.actuated_indices();
        for &k in &verticals {
            rest[k] *= 0.98;
        }
        let mut x = s.nominal_positions().to_vec();
        let report = solve(&s, &rest, &mut x, &settings, &mut ws);
        assert!(report.converged && report.stable, "{report:?}");
        let mut g = vec![0.0; s.dof()];
        energy_gradient(&s, &x, &rest, &mut g);
        assert!(max_node_force(&g) <= settings.tol);
        // Equal verticals keep the p-fold symmetry: every vertical cable has one length.
        let l = lengths(&s, &x);
        let first = l[verticals[0]];
        let spread = verticals
            .iter()
            .fold(0.0f64, |m, &k| m.max((l[k] - first).abs()));
        assert!(spread < 1e-6, "vertical cables differ by {spread}");
    }

    #[test]
    fn prism_without_prestress_relaxes_to_a_stress_free_mechanism() {
        // prism(100) prestrains its verticals by 0.3%; lengthening them by 5% removes the
        // prestress. The energy then relaxes to zero with every member at its rest length,
        // and 400 members cannot stiffen 594 internal freedoms: the state is unstable.
        // The old tenfold shift schedule crawled here and ran out of iterations.
        let s = prism(100).expect("valid prism");
        let mut rest = s.rest_lengths();
        for k in s.actuated_indices() {
            rest[k] *= 1.05;
        }
        let settings = SolverSettings::default();
        let mut ws = Workspace::new(&s);
        let mut x = s.nominal_positions().to_vec();
        let report = solve(&s, &rest, &mut x, &settings, &mut ws);
        assert!(report.converged && !report.stable, "{report:?}");
        for (k, (l, r)) in lengths(&s, &x).iter().zip(&rest).enumerate() {
            assert!((l - r).abs() < 1e-6 * r, "member {k}: length {l} rest {r}");
        }
    }

    /// Six-bar rest lengths with the cables uniform in `0.25 +/- spread` (xorshift).
    fn six_bar_samples(count: usize, spread: f64, seed: u64) -> Vec<f64> {
        let s = six_bar();
        let mut state = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
        let mut uniform = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..count)
            .flat_map(|_| {
                let mut rest = s.rest_lengths();
                for k in s.actuated_indices() {
                    rest[k] += spread * (2.0 * uniform() - 1.0);
                }
                rest
            })
            .collect()
    }

    /// Both methods on the same batch: (positions, reports) of each.
    fn both_methods(
        s: &Structure,
        rest: &[f64],
        threads: usize,
    ) -> [(Vec<f64>, Vec<SolveReport>); 2] {
        [Method::Lockstep, Method::Reference].map(|method| {
            let settings = SolverSettings {
                method,
                ..SolverSettings::default()
            };
            solve_batch(s, rest, Start::Nominal, &settings, threads)
        })
    }

    /// The lock-step answers are the reference's: the same flags, and positions within
    /// 1e-10 where the equilibrium is stable (an unstable one may sit on a continuum of
    /// equilibria, a mechanism, where round-off picks the point).
    fn assert_same_answers(s: &Structure, rest: &[f64], what: &str) {
        let [(xl, rl), (xr, rr)] = both_methods(s, rest, 1);
        let dof = s.dof();
        for (b, (l, r)) in rl.iter().zip(&rr).enumerate() {
            assert_eq!(
                (l.converged, l.stable),
                (r.converged, r.stable),
                "{what} sample {b}: lockstep {l:?}, reference {r:?}"
            );
            let gap = xl[b * dof..(b + 1) * dof]
                .iter()
                .zip(&xr[b * dof..(b + 1) * dof])
                .fold(0.0f64, |m, (u, v)| m.max((u - v).abs()));
            assert!(
                gap <= 1e-10 || !r.stable,
                "{what} sample {b}: positions differ by {gap}"
            );
        }
    }

    #[test]
    fn lockstep_gives_the_reference_answers_on_six_bar_samples() {
        for (spread, seed) in [(0.05, 1), (0.1, 2), (0.2, 3)] {
            let rest = six_bar_samples(300, spread, seed);
            assert_same_answers(&six_bar(), &rest, &format!("spread {spread}"));
        }
        // The gauge-stall samples (large deformations, gauge refreshes along the way).
        let s = six_bar();
        let rest: Vec<f64> = START_GAUGE_STALLS
            .iter()
            .flat_map(|cables| {
                let mut r = s.rest_lengths();
                r[..24].copy_from_slice(cables);
                r
            })
            .collect();
        assert_same_answers(&s, &rest, "gauge stalls");
    }

    #[test]
    fn lockstep_gives_the_reference_answers_on_prisms() {
        for p in [3, 4, 7, 10, 30] {
            let s = prism(p).expect("valid prism");
            // Verticals shortened and lengthened: stable prestressed shapes, and relaxed
            // mechanisms (unstable), side by side in one lock-step group.
            let rest: Vec<f64> = [0.98, 1.0, 1.02, 1.05, 0.95]
                .iter()
                .flat_map(|&f| {
                    let mut r = s.rest_lengths();
                    for k in s.actuated_indices() {
                        r[k] *= f;
                    }
                    r
                })
                .collect();
            assert_same_answers(&s, &rest, &format!("prism({p})"));
        }
    }

    #[test]
    fn lockstep_results_do_not_depend_on_threads_or_neighbours() {
        let s = six_bar();
        let rest = six_bar_samples(37, 0.1, 4);
        let [(x1, r1), _] = both_methods(&s, &rest, 1);
        for threads in [2, 3, 8] {
            let [(x, r), _] = both_methods(&s, &rest, threads);
            assert_eq!(r, r1, "{threads} threads");
            assert!(x.iter().zip(&x1).all(|(a, b)| a.to_bits() == b.to_bits()));
        }
        // A batch of one sample (three idle lanes) gives the bits it gets inside a batch.
        let (m, dof) = (s.num_members(), s.dof());
        for b in [0, 17, 36] {
            let one = &rest[b * m..(b + 1) * m];
            let (x, r) = solve_batch(&s, one, Start::Nominal, &SolverSettings::default(), 1);
            assert_eq!(r[0], r1[b]);
            assert!(x
                .iter()
                .zip(&x1[b * dof..])
                .all(|(a, c)| a.to_bits() == c.to_bits()));
        }
    }

    /// Two cables hinged at node 1, at their rest lengths and centred: in balance, but
    /// free to fold about the hinge.
    fn hinge() -> (Vec<Member>, Vec<f64>) {
        let cable = |i, j| Member::from_flags([i, j], false, 100.0, 1.0, true);
        let mut x = vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 1.0, 0.0];
        crate::geometry::center(&mut x);
        (vec![cable(0, 1), cable(1, 2)], x)
    }

    #[test]
    fn the_nominal_constructor_solves_from_the_guess() {
        let s = six_bar();
        // From a rotated, shifted, distorted start it finds the same icosahedron.
        let guess: Vec<f64> = s
            .nominal_positions()
            .chunks_exact(3)
            .enumerate()
            .flat_map(|(i, p)| [p[1] + 0.3, -p[0], p[2] * (1.0 + 0.02 * (i as f64).sin())])
            .collect();
        let again = nominal_equilibrium(12, s.members().to_vec(), &guess).expect("stable");
        for (a, b) in lengths(&s, s.nominal_positions())
            .iter()
            .zip(lengths(&s, again.nominal_positions()).iter())
        {
            assert!((a - b).abs() < 1e-9, "lengths {a} and {b}");
        }
        let centroid: f64 = again.nominal_positions().iter().step_by(3).sum();
        assert!(centroid.abs() < 1e-12);
        // A mechanism: refused.
        let (members, x) = hinge();
        let e = nominal_equilibrium(3, members, &x).unwrap_err();
        assert_eq!(e.argument, "rest_lengths");
        assert!(e.problem.contains("is not stable"), "{e}");
        let e = nominal_equilibrium(12, s.members().to_vec(), &guess[..30]).unwrap_err();
        assert_eq!(e.argument, "initial_guess");
    }

    #[test]
    fn reading_a_nominal_verifies_it_without_solving() {
        let s = six_bar();
        let read = |members: Vec<Member>, x: &[f64]| Structure::with_nominal(12, members, x);
        let exact = read(s.members().to_vec(), s.nominal_positions()).expect("the preset");
        assert_eq!(exact.nominal_positions(), s.nominal_positions());
        // Tampered: one coordinate moved by 1e-6 (then re-centred), accepted as data by
        // `Structure::new`, refused as a nominal equilibrium.
        let mut tampered = s.nominal_positions().to_vec();
        tampered[4] += 1e-6;
        crate::geometry::center(&mut tampered);
        assert!(Structure::new(12, s.members().to_vec(), &tampered).is_ok());
        let e = read(s.members().to_vec(), &tampered).unwrap_err();
        assert_eq!(e.argument, "nominal_positions");
        assert!(e.problem.contains("net node force"), "{e}");
        // The stiffness changed: the stored shape is no longer in balance.
        let mut stiffer = s.members().to_vec();
        stiffer[0].stiffness *= 1.01;
        assert!(read(stiffer, s.nominal_positions()).is_err());
        // Off centre.
        let shifted: Vec<f64> = s.nominal_positions().iter().map(|v| v + 1e-6).collect();
        let e = read(s.members().to_vec(), &shifted).unwrap_err();
        assert!(e.problem.contains("not centred"), "{e}");
        // In balance but unstable.
        let (members, x) = hinge();
        assert!(Structure::new(3, members.clone(), &x).is_ok());
        let e = Structure::with_nominal(3, members, &x).unwrap_err();
        assert!(e.problem.contains("stable=false"), "{e}");
    }
}

/// The tension-only cable law through the solver (the energy's own derivatives are tested
/// in `energy`): the same equilibrium as the linear law while every cable is taut, another
/// one with no pushing cable where the linear law has one, semi-smooth Newton converging
/// quadratically once the slack set has settled.
#[cfg(test)]
mod tension_only_tests {
    use super::*;
    use crate::dataset::pool::sample_rest_lengths;
    use crate::energy::member_vector;
    use crate::presets::six_bar;
    use crate::structure::MemberKind;
    use crate::validity::slack_cables;

    fn tension_only() -> Structure {
        six_bar()
            .with_cable_law(CableLaw::TensionOnly)
            .expect("the six-bar's nominal cables are taut")
    }

    /// Sample 255 of a spread-0.1 pool (seed 0): under the linear law cable 9 ends 0.0045
    /// shorter than its rest length, pushing.
    fn pushing_sample() -> Vec<f64> {
        sample_rest_lengths(&six_bar(), 0.1, 0, 255..256)
    }

    fn reference() -> SolverSettings {
        SolverSettings {
            method: Method::Reference,
            ..SolverSettings::default()
        }
    }

    fn solved(s: &Structure, rest: &[f64], settings: &SolverSettings) -> (Vec<f64>, SolveReport) {
        let mut x = s.nominal_positions().to_vec();
        let report = solve(s, rest, &mut x, settings, &mut Workspace::new(s));
        (x, report)
    }

    /// Net node forces recomputed member by member with the law written out here
    /// (`mu max(0, l - rho)` for cables, `mu (l - rho)` for rods), not through `energy`.
    fn net_forces(s: &Structure, rest: &[f64], x: &[f64]) -> Vec<f64> {
        let mut f = vec![0.0; x.len()];
        for (m, &rho) in s.members().iter().zip(rest) {
            let [i, j] = m.nodes;
            let (d, l) = member_vector(x, i, j);
            let stretch = l - rho;
            let t = match m.kind {
                MemberKind::Cable => m.stiffness * stretch.max(0.0),
                MemberKind::Rod => m.stiffness * stretch,
            };
            for a in 0..3 {
                f[3 * i + a] -= t * d[a] / l;
                f[3 * j + a] += t * d[a] / l;
            }
        }
        f
    }

    #[test]
    fn with_every_cable_taut_both_laws_give_the_same_equilibrium() {
        let (linear, taut) = (six_bar(), tension_only());
        let rest = sample_rest_lengths(&linear, 0.05, 7, 0..20);
        let m = linear.num_members();
        // Converged to round-off, so that the answers do not depend on the Newton path
        // (a cable may go slack on the way under the tension-only law).
        let tight = SolverSettings {
            tol: 1e-12,
            ..reference()
        };
        for r in rest.chunks_exact(m) {
            let (a, ra) = solved(&linear, r, &tight);
            let (b, rb) = solved(&taut, r, &tight);
            assert!(slack_cables(&linear, r, &a).is_empty());
            assert!(ra.converged && ra.stable && rb.converged && rb.stable);
            let gap = a
                .iter()
                .zip(&b)
                .map(|(p, q)| (p - q).abs())
                .fold(0.0, f64::max);
            assert!(gap <= 1e-12, "gap {gap}");
        }
        // A batch under the tension-only law runs the reference path whatever the method.
        let (xs, reports) =
            solve_batch(&taut, &rest, Start::Nominal, &SolverSettings::default(), 2);
        let (ys, _) = solve_batch(&taut, &rest, Start::Nominal, &reference(), 1);
        assert_eq!(xs, ys);
        assert!(reports.iter().all(|r| r.converged && r.stable));
    }

    #[test]
    fn where_a_linear_cable_pushes_the_tension_only_equilibrium_lets_it_go_slack() {
        let rest = pushing_sample();
        let (linear, taut) = (six_bar(), tension_only());
        let (a, ra) = solved(&linear, &rest, &reference());
        assert!(ra.converged && ra.stable);
        assert_eq!(slack_cables(&linear, &rest, &a), vec![9]);
        let (b, rb) = solved(&taut, &rest, &reference());
        assert!(rb.converged && rb.stable, "{rb:?}");
        // Cable 9 stays slack and carries nothing; every node is in balance (an
        // independent force sum), and no cable pushes.
        assert_eq!(slack_cables(&taut, &rest, &b), vec![9]);
        let f = net_forces(&taut, &rest, &b);
        let worst = f.iter().fold(0.0_f64, |w, v| w.max(v.abs()));
        assert!(worst <= 1e-9, "net force {worst}");
        // The shape moved by more than round-off: the laws disagree here.
        let moved = a
            .iter()
            .zip(&b)
            .map(|(p, q)| (p - q).abs())
            .fold(0.0, f64::max);
        assert!(moved > 1e-3, "moved {moved}");
        // The linear equilibrium is out of balance under the tension-only law by the
        // pushing cable's force mu |l - rho|.
        let (_, l) = member_vector(&a, 4, 11);
        let g = net_forces(&taut, &rest, &a);
        let unbalanced = g.iter().fold(0.0_f64, |w, v| w.max(v.abs()));
        assert!(unbalanced > 0.1 * 100.0 * (rest[9] - l), "{unbalanced}");
    }

    /// The largest net node force after each Newton iteration `k = 1, 2, ...` from `x0`
    /// (a solve with `max_iter = k` stops right after iteration k: solves are
    /// deterministic), until round-off (1e-12).
    fn residual_history(s: &Structure, rest: &[f64], x0: &[f64]) -> Vec<f64> {
        let mut history = Vec::new();
        for k in 1..20 {
            let settings = SolverSettings {
                max_iter: k,
                tol: 1e-15,
                frame: Frame::Solver,
                ..reference()
            };
            let mut x = x0.to_vec();
            let r = solve(s, rest, &mut x, &settings, &mut Workspace::new(s)).residual;
            history.push(r);
            if r <= 1e-12 {
                break;
            }
        }
        history
    }

    #[test]
    fn semi_smooth_newton_converges_quadratically_away_from_the_kink() {
        // Start 1e-3 off the tension-only equilibrium (cable 9 slack by 0.0045 there, so
        // the slack set does not change): pure Newton steps, no Levenberg shift.
        let (s, rest) = (tension_only(), pushing_sample());
        let settings = SolverSettings {
            tol: 1e-13,
            frame: Frame::Solver,
            ..reference()
        };
        let mut x0 = s.nominal_positions().to_vec();
        solve(&s, &rest, &mut x0, &settings, &mut Workspace::new(&s));
        for (k, v) in x0.iter_mut().enumerate() {
            *v += 1e-3 * (1.7 * k as f64).sin();
        }
        assert_eq!(slack_cables(&s, &rest, &x0), vec![9]);
        let history = residual_history(&s, &rest, &x0);
        // 0.024, 8.9e-4, 4.7e-8, 1.2e-13 on this machine: each step squares the residual
        // times at most ~50 (a linearly converging step at rate 1/2 would need 1e7 on the
        // last one), and round-off is reached in four steps, as under the smooth linear
        // law from its own equilibrium perturbed alike (0.024, 7.0e-4, 4.1e-8, 1.0e-13).
        assert!(history.len() <= 4, "{history:?}");
        for w in history.windows(2) {
            assert!(w[1] <= 1e3 * w[0] * w[0], "{history:?}");
        }
    }

    #[test]
    fn rigid_motions_leave_the_tension_only_equilibrium_unchanged() {
        let (s, rest) = (tension_only(), pushing_sample());
        let (body, _) = solved(&s, &rest, &reference());
        // Start from the nominal shape turned and shifted: the same body-frame answer.
        let (c, sn) = (0.7f64.cos(), 0.7f64.sin());
        let mut x: Vec<f64> = s
            .nominal_positions()
            .chunks_exact(3)
            .flat_map(|p| [c * p[0] - sn * p[2] + 0.3, p[1] - 1.0, sn * p[0] + c * p[2]])
            .collect();
        let report = solve(&s, &rest, &mut x, &reference(), &mut Workspace::new(&s));
        assert!(report.converged && report.stable);
        let gap = x
            .iter()
            .zip(&body)
            .map(|(p, q)| (p - q).abs())
            .fold(0.0, f64::max);
        assert!(gap <= 1e-9, "gap {gap}");
        let e = crate::energy::energy(&s, &body, &rest);
        let moved: Vec<f64> = body
            .iter()
            .enumerate()
            .map(|(k, v)| v + [0.3, -1.0, 2.0][k % 3])
            .collect();
        assert!((crate::energy::energy(&s, &moved, &rest) - e).abs() <= 1e-12 * e.max(1.0));
    }

    #[test]
    fn a_nominal_with_a_pushing_cable_is_refused_under_the_tension_only_law() {
        // The six-bar with the pushing sample's rest lengths as its nominal ones: its
        // nominal equilibrium (the linear law's) has cable 9 pushing, so it is no
        // equilibrium of the tension-only law.
        let s = six_bar();
        let rest = pushing_sample();
        let mut members = s.members().to_vec();
        for (m, &rho) in members.iter_mut().zip(&rest) {
            m.rest_length = rho;
        }
        let (x, _) = solved(&s, &rest, &reference());
        let pushing = nominal_equilibrium(12, members, &x).expect("linear nominal");
        assert_eq!(
            slack_cables(&pushing, &rest, pushing.nominal_positions()),
            vec![9]
        );
        let e = pushing.with_cable_law(CableLaw::TensionOnly).unwrap_err();
        assert_eq!(e.argument, "cable_law");
        assert!(e.problem.contains("slack cables at nominal: [9]"), "{e}");
        let t = tension_only();
        assert_eq!(t.nominal_positions(), s.nominal_positions());
        assert_eq!(t.difference(&s), Some("cable_law"));
        assert_ne!(t.digest(), s.digest());
        assert_eq!(
            t.with_cable_law(CableLaw::Linear).unwrap().digest(),
            s.digest()
        );
    }
}
