//! The lock-step driver of the dense Newton solver: up to [`LANES`] samples advance
//! together, each with its own [`Newton`] state, and their tangent systems are factored
//! and solved as one structure-of-arrays Cholesky ([`LaneCholesky`]).
//!
//! A round assembles every live sample's pinned, shifted Hessian straight into its lane of
//! the packed lower triangle, factors all lanes at once, and hands each sample its verdict;
//! samples whose factor succeeded get their Newton step from one lock-step solve, then do
//! their line search and convergence tests on their own. A sample that finishes frees its
//! lane, which takes the next sample of the queue at once, so lanes do not wait for the
//! slowest sample of a group. Nothing crosses lanes, so a sample's result is the same bits
//! whichever lane, group, batch or thread it is solved in.

use crate::energy::member_vector;
use crate::equilibrium::{Buffers, Newton, Next, SolveReport, SolverSettings};
use crate::lanes::{row_start, LaneCholesky, Lanes, LANES};
use crate::structure::Structure;

/// Dense structures up to this many nodes take the lock-step path: its packed storage is
/// `LANES (3n)^2 / 2` doubles per thread (5.8 MB here), and beyond about this size a blocked
/// single-sample factorisation (or the sparse path) uses the cache better.
pub const LOCKSTEP_MAX_NODES: usize = 200;

/// The lower entries of a symmetric 3x3 block in packed order: (0,0) (1,0) (1,1) (2,0)
/// (2,1) (2,2); a member's block `K` is computed as these six values.
const LOWER: [(usize, usize); 6] = [(0, 0), (1, 0), (1, 1), (2, 0), (2, 1), (2, 2)];

/// Entries of a member's assembly: its (i,i) and (j,j) blocks' lower entries (6 each, in
/// [`LOWER`] order), then its (i,j) block's nine entries (row-major).
const MEMBER_ENTRIES: usize = 21;

/// Which of the six block values entry (p, q) of the (i,j) block takes (`K` symmetric).
const OFF_DIAGONAL: [usize; 9] = [0, 1, 3, 1, 2, 4, 3, 4, 5];

/// Which coordinates a lane's gauge leaves free, and where each member's Hessian entries
/// go in the packed triangle, kept while its pins stay the same.
struct FreeSet {
    pins: Option<[usize; 6]>,
    /// The free coordinates, ascending.
    free: Vec<usize>,
    /// Per member, [`MEMBER_ENTRIES`] packed positions; entries of pinned coordinates go
    /// to the factor's sink.
    targets: Vec<usize>,
}

impl FreeSet {
    fn new() -> Self {
        Self {
            pins: None,
            free: Vec::new(),
            targets: Vec::new(),
        }
    }

    fn update(&mut self, structure: &Structure, pins: &[usize; 6], sink: usize) {
        if self.pins.as_ref() == Some(pins) {
            return;
        }
        self.pins = Some(*pins);
        let dof = structure.dof();
        self.free.clear();
        self.free.extend((0..dof).filter(|k| !pins.contains(k)));
        // Each coordinate's place among the free ones (None when pinned).
        let mut place = vec![None; dof];
        for (p, &f) in self.free.iter().enumerate() {
            place[f] = Some(p);
        }
        let slot = |u: usize, v: usize| match (place[u], place[v]) {
            (Some(p), Some(q)) => row_start(p.max(q)) + p.min(q),
            _ => sink,
        };
        self.targets.clear();
        for m in structure.members() {
            let [i, j] = m.nodes;
            for node in [i, j] {
                self.targets
                    .extend(LOWER.iter().map(|&(p, q)| slot(3 * node + p, 3 * node + q)));
            }
            for p in 0..3 {
                self.targets
                    .extend((0..3).map(|q| slot(3 * i + p, 3 * j + q)));
            }
        }
    }
}

/// A sample in a lane: its index in the queue, its Newton state, its pending request.
struct Lane<'a> {
    job: usize,
    state: Newton<'a>,
    next: Next,
}

/// Per-thread storage of the lock-step path.
pub struct LaneWorkspace {
    chol: LaneCholesky,
    x: [Vec<f64>; LANES],
    bufs: [Buffers; LANES],
    sets: [FreeSet; LANES],
    rhs: Vec<Lanes>,
}

impl LaneWorkspace {
    pub fn new(structure: &Structure) -> Self {
        let dof = structure.dof();
        Self {
            chol: LaneCholesky::new(dof),
            x: std::array::from_fn(|_| vec![0.0; dof]),
            bufs: std::array::from_fn(|_| Buffers::new(dof)),
            sets: std::array::from_fn(|_| FreeSet::new()),
            rhs: vec![[0.0; LANES]; dof],
        }
    }

    /// Solves samples `0..count`: `rest_of(k)` gives sample k's rest lengths, `start(k, x)`
    /// writes its start into `x`, and `done(k, x, report)` receives its answer (in the
    /// order samples finish, each exactly once).
    pub fn solve_all<'a>(
        &mut self,
        structure: &'a Structure,
        settings: &'a SolverSettings,
        count: usize,
        rest_of: impl Fn(usize) -> &'a [f64],
        mut start: impl FnMut(usize, &mut [f64]),
        mut done: impl FnMut(usize, &[f64], SolveReport),
    ) {
        let mut lanes: [Option<Lane<'a>>; LANES] = std::array::from_fn(|_| None);
        let mut queue = 0..count;
        loop {
            for (l, lane) in lanes.iter_mut().enumerate() {
                while lane.is_none() {
                    let Some(job) = queue.next() else { break };
                    let x = &mut self.x[l];
                    start(job, x);
                    let (state, next) =
                        Newton::start(structure, rest_of(job), settings, x, &mut self.bufs[l]);
                    if next == Next::Finished {
                        let report = state.report(x);
                        done(job, x, report);
                    } else {
                        *lane = Some(Lane { job, state, next });
                    }
                }
            }
            if lanes.iter().all(Option::is_none) {
                return;
            }
            // Every live lane asks for a factorisation here.
            self.factor_round(structure, &mut lanes);
            if lanes.iter().flatten().any(|lane| lane.next == Next::Solve) {
                self.solve_round(&mut lanes);
            }
            for (l, slot) in lanes.iter_mut().enumerate() {
                if slot
                    .as_ref()
                    .is_some_and(|lane| lane.next == Next::Finished)
                {
                    if let Some(lane) = slot.take() {
                        let x = &mut self.x[l];
                        let report = lane.state.report(x);
                        done(lane.job, x, report);
                    }
                }
            }
        }
    }

    /// Assembles and factors every live lane's system; each lane learns its verdict.
    fn factor_round(&mut self, structure: &Structure, lanes: &mut [Option<Lane<'_>>; LANES]) {
        let sink = self.chol.sink();
        for (set, lane) in self.sets.iter_mut().zip(lanes.iter()) {
            if let Some(lane) = lane {
                set.update(structure, &lane.state.pins, sink);
            }
        }
        // A common size; smaller systems (a gauge with a repeated pin) and idle lanes are
        // padded with identity rows, which leave the rows above them untouched.
        let r = lanes
            .iter()
            .zip(&self.sets)
            .filter_map(|(lane, set)| lane.as_ref().map(|_| set.free.len()))
            .max()
            .unwrap_or(0);
        self.chol.clear(r);
        for (l, lane) in lanes.iter().enumerate() {
            let own = match lane {
                Some(lane) => {
                    let shift = lane.state.factor_shift();
                    let set = &self.sets[l];
                    assemble_lane(
                        structure,
                        &self.x[l],
                        lane.state.rest(),
                        set,
                        shift,
                        &mut self.chol.a,
                        l,
                    );
                    set.free.len()
                }
                None => 0,
            };
            for i in own..r {
                self.chol.a[row_start(i) + i][l] = 1.0;
            }
        }
        let ok = self.chol.factor();
        for (lane, ok) in lanes.iter_mut().zip(ok) {
            if let Some(lane) = lane {
                lane.next = lane.state.factored(ok);
            }
        }
    }

    /// One lock-step solve for the lanes that asked for a step; each then takes its step.
    fn solve_round(&mut self, lanes: &mut [Option<Lane<'_>>; LANES]) {
        let r = self.chol.size();
        self.rhs[..r].fill([0.0; LANES]);
        for (l, lane) in lanes.iter().enumerate() {
            if lane.as_ref().is_some_and(|lane| lane.next == Next::Solve) {
                let grad = &self.bufs[l].grad;
                for (k, &f) in self.sets[l].free.iter().enumerate() {
                    self.rhs[k][l] = -grad[f];
                }
            }
        }
        self.chol.solve(&mut self.rhs);
        for (l, slot) in lanes.iter_mut().enumerate() {
            let Some(lane) = slot.as_mut().filter(|lane| lane.next == Next::Solve) else {
                continue;
            };
            let bufs = &mut self.bufs[l];
            bufs.step.fill(0.0);
            for (k, &f) in self.sets[l].free.iter().enumerate() {
                bufs.step[f] = self.rhs[k][l];
            }
            lane.next = lane.state.stepped(&mut self.x[l], bufs);
        }
    }
}

/// Adds the Hessian of the free coordinates of `set` plus `shift I` into lane `lane` of
/// the packed lower triangle `a`, which holds zeros there (each entry sums its members'
/// contributions in member order, then the shift).
///
/// Member block `K = mu [(1 - rho/l) I + (rho/l) d d^T]` with `d` the unit member vector,
/// computed as its six distinct values with one division by `l^2`.
fn assemble_lane(
    structure: &Structure,
    x: &[f64],
    rest: &[f64],
    set: &FreeSet,
    shift: f64,
    a: &mut [Lanes],
    lane: usize,
) {
    for ((m, &rho), targets) in structure
        .members()
        .iter()
        .zip(rest)
        .zip(set.targets.chunks_exact(MEMBER_ENTRIES))
    {
        let [i, j] = m.nodes;
        let (d, l) = member_vector(x, i, j);
        let ratio = rho / l;
        let along = m.stiffness * ratio / (l * l);
        let across = m.stiffness * (1.0 - ratio);
        let block = LOWER.map(|(p, q)| {
            let v = along * d[p] * d[q];
            if p == q {
                across + v
            } else {
                v
            }
        });
        let (diagonal, off) = targets.split_at(12);
        for (e, &t) in diagonal.iter().enumerate() {
            a[t][lane] += block[e % 6];
        }
        for (&t, &e) in off.iter().zip(&OFF_DIAGONAL) {
            a[t][lane] -= block[e];
        }
    }
    for i in 0..set.free.len() {
        a[row_start(i) + i][lane] += shift;
    }
}
