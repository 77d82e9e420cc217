//! The preset structures: the six-bar robot of ARCHITECTURE.md and the p-strut prism.
//! Each builds through `equilibrium::nominal_equilibrium`, so it holds a solved, stable,
//! centred nominal equilibrium.

use crate::equilibrium::nominal_equilibrium;
use crate::error::{InputError, Result};
use crate::structure::{Member, MemberKind, Structure};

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
    nominal_equilibrium(12, members, &guess)
        .expect("the six-bar preset is a valid stable structure")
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
    nominal_equilibrium(2 * p, members, &guess)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_hold_centred_stable_nominal_equilibria_that_read_back() {
        for s in [six_bar(), prism(3).unwrap(), prism(40).unwrap()] {
            let back =
                Structure::with_nominal(s.num_nodes(), s.members().to_vec(), s.nominal_positions())
                    .expect("a preset's nominal passes the reading check");
            assert_eq!(back.nominal_positions(), s.nominal_positions());
            assert_eq!(s.difference(&back), None);
        }
    }
}
