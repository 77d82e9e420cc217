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

use crate::equilibrium::{Buffers, Newton, Next, SolveReport, SolverSettings};
use crate::lanes::{row_start, LaneCholesky, Lanes, LANES};
use crate::structure::Structure;

/// Dense structures up to this many nodes take the lock-step path. Its kernels are not
/// blocked for the cache, and its packed storage is `LANES (3n)^2 / 2` doubles per thread:
/// per sample of a batch it beats faer's factorisation 2.2x at 20 nodes (prism(10)), 1.3x
/// at 40, and loses from 60 (bench/fk.py, scaling); a batch of one sample, three lanes
/// idle, costs about twice the reference at 20 nodes.
pub const LOCKSTEP_MAX_NODES: usize = 24;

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

/// The samples of a lock-step run and where their answers go.
pub trait Jobs<'a> {
    fn structure(&self) -> &'a Structure;
    fn settings(&self) -> &'a SolverSettings;
    /// How many samples: they are `0..count()`.
    fn count(&self) -> usize;
    /// Sample `k`'s rest lengths.
    fn rest(&self, k: usize) -> &'a [f64];
    /// Writes sample `k`'s start into `x`.
    fn start(&mut self, k: usize, x: &mut [f64]);
    /// Receives sample `k`'s answer; samples finish in any order, each exactly once.
    fn done(&mut self, k: usize, x: &[f64], report: SolveReport);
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
    /// Every member's six block values, per lane.
    values: Vec<Lanes>,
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
            values: vec![[0.0; LANES]; 6 * structure.num_members()],
        }
    }

    /// Solves the samples `0..jobs.count()` of `jobs`, each answer handed to `jobs.done`.
    pub fn solve_all<'a>(&mut self, jobs: &mut impl Jobs<'a>) {
        #[cfg(target_arch = "x86_64")]
        if crate::lanes::has_avx_fma() {
            // SAFETY: `solve_all_avx` only requires AVX and FMA, which `has_avx_fma` found.
            return unsafe { self.solve_all_avx(jobs) };
        }
        self.solve_all_portable(jobs);
    }

    /// [`LaneWorkspace::solve_all`] compiled for AVX + FMA: the assembly and the lane
    /// bookkeeping inlined here use 4-wide registers too. No code in it asks for fused
    /// operations except the kernels' explicit `mul_add`, so it computes the same bits as
    /// the portable build.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx,fma")]
    fn solve_all_avx<'a>(&mut self, jobs: &mut impl Jobs<'a>) {
        self.solve_all_portable(jobs);
    }

    #[inline(always)]
    fn solve_all_portable<'a>(&mut self, jobs: &mut impl Jobs<'a>) {
        let (structure, settings) = (jobs.structure(), jobs.settings());
        let mut lanes: [Option<Lane<'a>>; LANES] = std::array::from_fn(|_| None);
        let mut queue = 0..jobs.count();
        loop {
            for (l, lane) in lanes.iter_mut().enumerate() {
                while lane.is_none() {
                    let Some(job) = queue.next() else { break };
                    let x = &mut self.x[l];
                    jobs.start(job, x);
                    let (state, next) =
                        Newton::start(structure, jobs.rest(job), settings, x, &mut self.bufs[l]);
                    if next == Next::Finished {
                        let report = state.report(x);
                        jobs.done(job, x, report);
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
                        jobs.done(lane.job, x, report);
                    }
                }
            }
        }
    }

    /// Assembles and factors every live lane's system; each lane learns its verdict.
    #[inline(always)]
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
        let mut rests = [&[][..]; LANES];
        let mut shifts = [0.0; LANES];
        for (l, lane) in lanes.iter().enumerate() {
            if let Some(lane) = lane {
                rests[l] = lane.state.rest();
                shifts[l] = lane.state.factor_shift();
            }
        }
        // Idle lanes compute with any live lane's rest lengths; their rows are reset below.
        let live = rests.iter().find(|r| !r.is_empty()).copied().unwrap_or(&[]);
        for r in rests.iter_mut().filter(|r| r.is_empty()) {
            *r = live;
        }
        member_values(structure, &self.x, &rests, &mut self.values);
        // Lanes whose gauges agree (the usual case) share their targets: one scatter of
        // whole lane vectors. Each lane's entries get the same sums either way.
        let first_live = lanes.iter().position(Option::is_some);
        let shared = first_live.is_some_and(|f| {
            lanes
                .iter()
                .zip(&self.sets)
                .all(|(lane, set)| lane.is_none() || set.pins == self.sets[f].pins)
        });
        if let (true, Some(f)) = (shared, first_live) {
            scatter(&self.sets[f], &self.values, &mut self.chol.a, 0..LANES);
            for i in 0..r {
                let d = &mut self.chol.a[row_start(i) + i];
                for l in 0..LANES {
                    d[l] += shifts[l];
                }
            }
        } else {
            for (l, lane) in lanes.iter().enumerate() {
                if lane.is_some() {
                    let set = &self.sets[l];
                    scatter(set, &self.values, &mut self.chol.a, l..l + 1);
                    for i in 0..set.free.len() {
                        self.chol.a[row_start(i) + i][l] += shifts[l];
                    }
                }
            }
        }
        // Identity rows: for idle lanes throughout, and below a lane's own size.
        for (l, lane) in lanes.iter().enumerate() {
            let own = if lane.is_some() {
                self.sets[l].free.len()
            } else {
                0
            };
            for i in own..r {
                for entry in &mut self.chol.a[row_start(i)..=row_start(i) + i] {
                    entry[l] = 0.0;
                }
                self.chol.a[row_start(i) + i][l] = 1.0;
            }
        }
        let ok = self
            .chol
            .factor(std::array::from_fn(|l| lanes[l].is_some()));
        for (lane, ok) in lanes.iter_mut().zip(ok) {
            if let Some(lane) = lane {
                lane.next = lane.state.factored(ok);
            }
        }
    }

    /// One lock-step solve for the lanes that asked for a step; each then takes its step.
    #[inline(always)]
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

/// The six distinct values (in [`LOWER`] order) of every member's block
/// `K = mu [(1 - rho/l) I + (rho/l) d d^T]` (`d` the unit member vector), for every lane at
/// once: `values[6 k + e]` holds value `e` of member `k` in each lane.
#[inline(always)]
fn member_values(
    structure: &Structure,
    x: &[Vec<f64>; LANES],
    rest: &[&[f64]; LANES],
    values: &mut [Lanes],
) {
    for ((k, m), block) in structure
        .members()
        .iter()
        .enumerate()
        .zip(values.chunks_exact_mut(6))
    {
        let [i, j] = m.nodes;
        let d: [Lanes; 3] =
            std::array::from_fn(|a| std::array::from_fn(|l| x[l][3 * i + a] - x[l][3 * j + a]));
        let mut along = [0.0; LANES];
        let mut across = [0.0; LANES];
        for l in 0..LANES {
            let len = (d[0][l] * d[0][l] + d[1][l] * d[1][l] + d[2][l] * d[2][l]).sqrt();
            let ratio = rest[l][k] / len;
            along[l] = m.stiffness * ratio / (len * len);
            across[l] = m.stiffness * (1.0 - ratio);
        }
        for (v, &(p, q)) in block.iter_mut().zip(&LOWER) {
            for l in 0..LANES {
                v[l] = along[l] * d[p][l] * d[q][l];
                if p == q {
                    v[l] += across[l];
                }
            }
        }
    }
}

/// Adds every member's block values into the packed triangle `a` at the targets of `set`,
/// for the lanes in `lanes` (the (i,i) and (j,j) blocks added, the (i,j) block subtracted;
/// pinned entries go to the sink), members in order.
#[inline(always)]
fn scatter(set: &FreeSet, values: &[Lanes], a: &mut [Lanes], lanes: std::ops::Range<usize>) {
    for (block, targets) in values
        .chunks_exact(6)
        .zip(set.targets.chunks_exact(MEMBER_ENTRIES))
    {
        let (diagonal, off) = targets.split_at(12);
        for (e, &t) in diagonal.iter().enumerate() {
            let v = &block[e % 6];
            for l in lanes.clone() {
                a[t][l] += v[l];
            }
        }
        for (&t, &e) in off.iter().zip(&OFF_DIAGONAL) {
            let v = &block[e];
            for l in lanes.clone() {
                a[t][l] -= v[l];
            }
        }
    }
}
