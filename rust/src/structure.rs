//! The immutable tensegrity model: nodes, members and the nominal equilibrium.

use crate::equilibrium::{solve, Frame, SolverSettings, Workspace};
use crate::error::{check_finite, check_len, InputError, Result};
use std::collections::HashSet;

/// Whether a member pushes (rod) or pulls (cable) at the nominal state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MemberKind {
    Cable,
    Rod,
}

/// A linear elastic member between two nodes.
#[derive(Clone, Debug, PartialEq)]
pub struct Member {
    pub nodes: [usize; 2],
    pub kind: MemberKind,
    pub stiffness: f64,
    pub rest_length: f64,
    pub actuated: bool,
}

impl Member {
    /// A member from the flat arrays that files and Python use (`is_rod` as a flag).
    pub fn from_flags(
        nodes: [usize; 2],
        is_rod: bool,
        stiffness: f64,
        rest_length: f64,
        actuated: bool,
    ) -> Self {
        let kind = if is_rod {
            MemberKind::Rod
        } else {
            MemberKind::Cable
        };
        Self {
            nodes,
            kind,
            stiffness,
            rest_length,
            actuated,
        }
    }
}

/// A validated tensegrity and its nominal equilibrium (centroid at the origin).
#[derive(Clone, Debug)]
pub struct Structure {
    num_nodes: usize,
    members: Vec<Member>,
    nominal_positions: Vec<f64>,
}

impl Structure {
    /// Validates the model and solves its nominal equilibrium from `initial_guess` (3n values).
    pub fn new(num_nodes: usize, members: Vec<Member>, initial_guess: &[f64]) -> Result<Self> {
        if num_nodes < 2 {
            return Err(InputError::new("num_nodes", "needs at least 2 nodes"));
        }
        if members.is_empty() {
            return Err(InputError::new("members", "needs at least one member"));
        }
        let mut seen = HashSet::new();
        for (k, m) in members.iter().enumerate() {
            let [i, j] = m.nodes;
            if i >= num_nodes || j >= num_nodes {
                return Err(InputError::new(
                    "members",
                    format!("member {k} ({i}, {j}) names a node outside 0..{num_nodes}"),
                ));
            }
            if i == j {
                return Err(InputError::new(
                    "members",
                    format!("member {k} joins node {i} to itself"),
                ));
            }
            if !seen.insert((i.min(j), i.max(j))) {
                return Err(InputError::new(
                    "members",
                    format!("member {k} ({i}, {j}) duplicates an earlier member"),
                ));
            }
            if !(m.stiffness.is_finite() && m.stiffness > 0.0) {
                return Err(InputError::new(
                    "stiffness",
                    format!(
                        "member {k} has stiffness {} (must be finite and > 0)",
                        m.stiffness
                    ),
                ));
            }
            if !(m.rest_length.is_finite() && m.rest_length >= 0.0) {
                return Err(InputError::new(
                    "rest_lengths",
                    format!(
                        "member {k} has rest length {} (must be finite and >= 0)",
                        m.rest_length
                    ),
                ));
            }
        }
        let mut structure = Structure {
            num_nodes,
            members,
            nominal_positions: Vec::new(),
        };
        structure.check_positions("initial_guess", initial_guess)?;
        let rest = structure.rest_lengths();
        let settings = SolverSettings {
            frame: Frame::Solver,
            max_iter: 500,
            ..SolverSettings::default()
        };
        let mut workspace = Workspace::new(&structure);
        let mut positions = initial_guess.to_vec();
        let report = solve(&structure, &rest, &mut positions, &settings, &mut workspace);
        if !(report.converged && report.stable) {
            return Err(InputError::new(
                "rest_lengths",
                format!(
                    "the nominal rest lengths have no stable equilibrium near the initial guess \
                     (converged={}, stable={}, residual={:.3e} after {} iterations)",
                    report.converged, report.stable, report.residual, report.iterations
                ),
            ));
        }
        crate::geometry::center(&mut positions);
        structure.nominal_positions = positions;
        Ok(structure)
    }

    /// Like [`Structure::new`], with the nominal equilibrium given (for example read back
    /// from a dataset file) and kept bit for bit: the solve from it must converge to a
    /// stable equilibrium within 1e-9 of it in every coordinate.
    pub fn with_nominal(num_nodes: usize, members: Vec<Member>, nominal: &[f64]) -> Result<Self> {
        let mut structure = Self::new(num_nodes, members, nominal)?;
        let moved = structure
            .nominal_positions
            .iter()
            .zip(nominal)
            .fold(0.0_f64, |m, (a, b)| m.max((a - b).abs()));
        if moved > 1e-9 {
            return Err(InputError::new(
                "nominal_positions",
                format!(
                    "are not the centred nominal equilibrium (the solve moves them by {moved:.3e})"
                ),
            ));
        }
        structure.nominal_positions = nominal.to_vec();
        Ok(structure)
    }

    pub fn num_nodes(&self) -> usize {
        self.num_nodes
    }

    pub fn num_members(&self) -> usize {
        self.members.len()
    }

    /// Degrees of freedom: three per node.
    pub fn dof(&self) -> usize {
        3 * self.num_nodes
    }

    pub fn members(&self) -> &[Member] {
        &self.members
    }

    /// The nominal rest lengths in member order.
    pub fn rest_lengths(&self) -> Vec<f64> {
        self.members.iter().map(|m| m.rest_length).collect()
    }

    /// Indices of the actuated members, in member order.
    pub fn actuated_indices(&self) -> Vec<usize> {
        (0..self.members.len())
            .filter(|&k| self.members[k].actuated)
            .collect()
    }

    /// The nominal equilibrium, centroid at the origin, as 3n values.
    pub fn nominal_positions(&self) -> &[f64] {
        &self.nominal_positions
    }

    /// Same members and nominal shape, another actuated set.
    pub fn with_actuated(&self, actuated: &[bool]) -> Result<Self> {
        if actuated.len() != self.members.len() {
            return Err(InputError::new(
                "actuated",
                format!(
                    "has {} flags for {} members",
                    actuated.len(),
                    self.members.len()
                ),
            ));
        }
        let mut out = self.clone();
        for (m, &a) in out.members.iter_mut().zip(actuated) {
            m.actuated = a;
        }
        Ok(out)
    }

    /// Rejects a rest-length vector of the wrong length, with non-finite or negative entries.
    pub fn check_rest_lengths(&self, argument: &str, rest: &[f64]) -> Result<()> {
        let m = self.members.len();
        check_len(argument, rest, m, &format!("{m} members per sample"))?;
        check_finite(argument, rest)?;
        if let Some(k) = rest.iter().position(|&r| r < 0.0) {
            return Err(InputError::new(
                argument,
                format!("entry {k} (member {}) is negative: {}", k % m, rest[k]),
            ));
        }
        Ok(())
    }

    /// Rejects positions of the wrong length, non-finite, or with a zero-length member.
    pub fn check_positions(&self, argument: &str, positions: &[f64]) -> Result<()> {
        let dof = self.dof();
        check_len(
            argument,
            positions,
            dof,
            &format!("{} nodes x 3 per sample", self.num_nodes),
        )?;
        check_finite(argument, positions)?;
        for (b, sample) in positions.chunks_exact(dof).enumerate() {
            for (k, m) in self.members.iter().enumerate() {
                let [i, j] = m.nodes;
                let d2: f64 = (0..3)
                    .map(|a| (sample[3 * i + a] - sample[3 * j + a]).powi(2))
                    .sum();
                if d2 <= f64::MIN_POSITIVE {
                    return Err(InputError::new(
                        argument,
                        format!("sample {b}: member {k} ({i}, {j}) has zero length"),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// Cables of the six-bar robot, in the order of published datasets.
pub const SIX_BAR_CABLES: [[usize; 2]; 24] = [
    [0, 4],
    [0, 5],
    [0, 8],
    [0, 10],
    [1, 6],
    [1, 7],
    [1, 8],
    [1, 10],
    [2, 4],
    [2, 5],
    [2, 9],
    [2, 11],
    [3, 6],
    [3, 7],
    [3, 9],
    [3, 11],
    [4, 8],
    [4, 9],
    [5, 10],
    [5, 11],
    [6, 8],
    [6, 9],
    [7, 10],
    [7, 11],
];

/// Rods of the six-bar robot.
pub const SIX_BAR_RODS: [[usize; 2]; 6] = [[0, 1], [2, 3], [4, 5], [6, 7], [8, 9], [10, 11]];

/// The six-bar (icosahedral) robot of ARCHITECTURE.md: 24 actuated cables then 6 rods.
pub fn six_bar() -> Structure {
    let member = |nodes: [usize; 2], kind| Member {
        nodes,
        kind,
        stiffness: if kind == MemberKind::Rod {
            1000.0
        } else {
            100.0
        },
        rest_length: if kind == MemberKind::Rod { 0.5 } else { 0.25 },
        actuated: kind == MemberKind::Cable,
    };
    let members = SIX_BAR_CABLES
        .iter()
        .map(|&c| member(c, MemberKind::Cable))
        .chain(SIX_BAR_RODS.iter().map(|&r| member(r, MemberKind::Rod)))
        .collect();
    // Three orthogonal rectangles, scaled by 0.5.
    let guess: [[f64; 3]; 12] = [
        [-0.5, 0.0, -1.0],
        [-0.5, 0.0, 1.0],
        [0.5, 0.0, -1.0],
        [0.5, 0.0, 1.0],
        [0.0, -1.0, -0.5],
        [0.0, 1.0, -0.5],
        [0.0, -1.0, 0.5],
        [0.0, 1.0, 0.5],
        [-1.0, -0.5, 0.0],
        [1.0, -0.5, 0.0],
        [-1.0, 0.5, 0.0],
        [1.0, 0.5, 0.0],
    ];
    let guess: Vec<f64> = guess.iter().flatten().map(|v| 0.5 * v).collect();
    Structure::new(12, members, &guess).expect("the six-bar preset is a valid stable structure")
}

/// The most struts [`prism`] builds. The prism's softest deformation (the rings twisting
/// against each other) stiffens like `p^-4`: from p = 511 on it is below the solver's
/// stability threshold (1e-9 of the typical stiffness) and the nominal state no longer
/// counts as stable.
pub const MAX_PRISM_STRUTS: usize = 510;

/// The p-strut tensegrity prism: two p-gon cable rings, p rods, p vertical cables,
/// `3 <= p <= MAX_PRISM_STRUTS`.
///
/// Nodes 0..p are the bottom ring, p..2p the top ring twisted by pi/2 - pi/p, the twist
/// at which the prism carries a self-stress. Members: p bottom ring cables, p top ring
/// cables, p vertical cables (i, p+i) (actuated), then p rods (i, p+i+1). Rest lengths
/// come from that self-stress (force densities q, `rho = l (1 - q / mu)`), scaled so the
/// most strained cable stretches 5%: the initial geometry is the exact equilibrium.
pub fn prism(p: usize) -> Result<Structure> {
    if !(3..=MAX_PRISM_STRUTS).contains(&p) {
        return Err(InputError::new(
            "p",
            format!(
                "a prism needs 3 <= p <= {MAX_PRISM_STRUTS} struts, got {p} (from 511 on \
                 its softest mode is too soft for the solver to call it stable)"
            ),
        ));
    }
    let (cable_mu, rod_mu) = (100.0, 1000.0);
    let pf = p as f64;
    let tau = 2.0 * std::f64::consts::PI;
    // Ring radius grows with p so that ring cables keep a length of 1.
    let radius = 0.5 / (std::f64::consts::PI / pf).sin();
    let height = 2.0;
    let twist = std::f64::consts::FRAC_PI_2 - std::f64::consts::PI / pf;
    let mut guess = Vec::with_capacity(6 * p);
    for (z, offset) in [(0.0, 0.0), (height, twist)] {
        for i in 0..p {
            let t = tau * i as f64 / pf + offset;
            guess.extend([radius * t.cos(), radius * t.sin(), z]);
        }
    }
    // Force densities from node 0's balance: vertical +1, rod -1 (their z parts cancel);
    // the ring cables balance the radial pull of the top pair.
    let (t0, t1) = (twist, tau / pf + twist);
    let q_ring = -(t1.cos() - t0.cos()) / (2.0 * (1.0 - (tau / pf).cos()));
    let q_scale = 0.05 * cable_mu / q_ring.max(1.0);
    let length = |i: usize, j: usize| -> f64 {
        (0..3)
            .map(|a| (guess[3 * i + a] - guess[3 * j + a]).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    let mut members = Vec::with_capacity(4 * p);
    let mut add = |i: usize, j: usize, kind: MemberKind, q: f64, actuated: bool| {
        let stiffness = if kind == MemberKind::Rod {
            rod_mu
        } else {
            cable_mu
        };
        members.push(Member {
            nodes: [i, j],
            kind,
            stiffness,
            rest_length: length(i, j) * (1.0 - q_scale * q / stiffness),
            actuated,
        });
    };
    for i in 0..p {
        add(i, (i + 1) % p, MemberKind::Cable, q_ring, false);
    }
    for i in 0..p {
        add(p + i, p + (i + 1) % p, MemberKind::Cable, q_ring, false);
    }
    for i in 0..p {
        add(i, p + i, MemberKind::Cable, 1.0, true);
    }
    for i in 0..p {
        add(i, p + (i + 1) % p, MemberKind::Rod, -1.0, false);
    }
    Structure::new(2 * p, members, &guess)
}
