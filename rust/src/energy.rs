//! Elastic members: energy, gradient and tangent stiffness (Hessian).
//!
//! Member k between nodes i and j with length l, stiffness mu and rest length rho stores
//! `1/2 mu (l - rho)^2`; under the structure's `CableLaw::TensionOnly` a cable stores
//! `1/2 mu max(0, l - rho)^2`, so a slack cable (`l < rho`, see [`is_slack`]) adds
//! nothing to the energy, gradient or Hessian. The energy is then C1 but not C2 at
//! `l = rho`: Newton on it is semi-smooth, and a cable exactly at its rest length takes
//! the taut branch's Hessian block `mu d d^T` (its force is zero either way). Its gradient on node i is `mu (1 - rho/l) (r_i - r_j)` and its
//! Hessian block is `K = mu [(1 - rho/l) I + (rho/l) d d^T]` with `d = (r_i - r_j)/l`,
//! entering `+K` on the (i,i) and (j,j) blocks and `-K` on (i,j) and (j,i).
//! Positions are flat: node i occupies `x[3i..3i+3]`. Inputs are validated by the caller.

use crate::structure::{CableLaw, Member, MemberKind, Structure};

/// Whether member `m` at length `l` carries nothing under `law`: a cable shorter than its
/// rest length under the tension-only law. Never under the linear law; a NaN length is not
/// slack, so a diverged solve still shows as NaN.
#[inline]
pub fn is_slack(law: CableLaw, m: &Member, l: f64, rho: f64) -> bool {
    law == CableLaw::TensionOnly && m.kind == MemberKind::Cable && l < rho
}

/// Tension of member `m` at length `l` under `law` (negative: it pushes).
#[inline]
pub fn member_tension(law: CableLaw, m: &Member, l: f64, rho: f64) -> f64 {
    if is_slack(law, m, l, rho) {
        0.0
    } else {
        m.stiffness * (l - rho)
    }
}

/// Member vector `r_i - r_j` and its length.
#[inline]
pub(crate) fn member_vector(x: &[f64], i: usize, j: usize) -> ([f64; 3], f64) {
    let d = [
        x[3 * i] - x[3 * j],
        x[3 * i + 1] - x[3 * j + 1],
        x[3 * i + 2] - x[3 * j + 2],
    ];
    let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    (d, l)
}

/// Elastic energy `sum 1/2 mu (l - rho)^2` (slack cables left out, see [`is_slack`]).
pub fn energy(structure: &Structure, x: &[f64], rest: &[f64]) -> f64 {
    let law = structure.cable_law();
    structure
        .members()
        .iter()
        .zip(rest)
        .map(|(m, &rho)| {
            let (_, l) = member_vector(x, m.nodes[0], m.nodes[1]);
            if is_slack(law, m, l, rho) {
                0.0
            } else {
                0.5 * m.stiffness * (l - rho) * (l - rho)
            }
        })
        .sum()
}

/// Energy, with its gradient written into `grad` (3n). The net node force is `-grad`.
pub fn energy_gradient(structure: &Structure, x: &[f64], rest: &[f64], grad: &mut [f64]) -> f64 {
    grad.fill(0.0);
    let law = structure.cable_law();
    let mut e = 0.0;
    for (m, &rho) in structure.members().iter().zip(rest) {
        let [i, j] = m.nodes;
        let (d, l) = member_vector(x, i, j);
        if is_slack(law, m, l, rho) {
            continue;
        }
        e += 0.5 * m.stiffness * (l - rho) * (l - rho);
        let s = m.stiffness * (1.0 - rho / l);
        for a in 0..3 {
            grad[3 * i + a] += s * d[a];
            grad[3 * j + a] -= s * d[a];
        }
    }
    e
}

/// Largest net force over nodes (Euclidean norm per node) for a gradient.
pub fn max_node_force(grad: &[f64]) -> f64 {
    grad.chunks_exact(3)
        .map(|f| (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt())
        .fold(0.0, f64::max)
}

/// The 3x3 block `K` of member `k`, with its node pair (zero for a slack cable).
#[inline]
pub fn member_block(
    structure: &Structure,
    x: &[f64],
    rest: &[f64],
    k: usize,
) -> ([usize; 2], [[f64; 3]; 3]) {
    let m = &structure.members()[k];
    let [i, j] = m.nodes;
    let (d, l) = member_vector(x, i, j);
    let ratio = rest[k] / l;
    let mut block = [[0.0; 3]; 3];
    if is_slack(structure.cable_law(), m, l, rest[k]) {
        return (m.nodes, block);
    }
    for (a, row) in block.iter_mut().enumerate() {
        for (b, v) in row.iter_mut().enumerate() {
            let identity = if a == b { 1.0 - ratio } else { 0.0 };
            // d[a] * d[b] first, so the block is bitwise symmetric.
            *v = m.stiffness * (identity + ratio * (d[a] * d[b]) / (l * l));
        }
    }
    (m.nodes, block)
}

/// Dense Hessian, column-major `3n x 3n`, overwritten.
pub fn hessian_dense(structure: &Structure, x: &[f64], rest: &[f64], h: &mut [f64]) {
    let index: Vec<usize> = (0..structure.dof()).collect();
    hessian_dense_mapped(structure, x, rest, &index, structure.dof(), h);
}

/// Dense Hessian of the coordinates that `index` maps into `0..r` (`usize::MAX` drops a
/// coordinate), column-major `r x r`, overwritten: the solver assembles only the free
/// coordinates of its gauge this way.
pub fn hessian_dense_mapped(
    structure: &Structure,
    x: &[f64],
    rest: &[f64],
    index: &[usize],
    r: usize,
    h: &mut [f64],
) {
    let h = &mut h[..r * r];
    h.fill(0.0);
    let mut add = |row: usize, col: usize, v: f64| {
        if row != usize::MAX && col != usize::MAX {
            h[col * r + row] += v;
        }
    };
    for k in 0..structure.num_members() {
        let ([i, j], block) = member_block(structure, x, rest, k);
        for a in 0..3 {
            for b in 0..3 {
                let v = block[a][b];
                let (ia, ib, ja, jb) = (
                    index[3 * i + a],
                    index[3 * i + b],
                    index[3 * j + a],
                    index[3 * j + b],
                );
                add(ia, ib, v);
                add(ja, jb, v);
                add(ia, jb, -v);
                add(ja, ib, -v);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::presets::six_bar;

    fn perturbed(structure: &Structure) -> (Vec<f64>, Vec<f64>) {
        let x: Vec<f64> = structure
            .nominal_positions()
            .iter()
            .enumerate()
            .map(|(k, v)| v + 0.01 * ((k as f64) * 1.7).sin())
            .collect();
        let rest: Vec<f64> = structure
            .rest_lengths()
            .iter()
            .enumerate()
            .map(|(k, r)| r * (1.0 + 0.1 * ((k as f64) * 0.9).cos()))
            .collect();
        (x, rest)
    }

    /// The dense Hessian against central differences of the gradient, and its symmetry;
    /// the energy gradient against central differences of the energy.
    fn assert_derivatives_match_differences(s: &Structure, x: &[f64], rest: &[f64]) {
        let n = s.dof();
        let mut g = vec![0.0; n];
        energy_gradient(s, x, rest, &mut g);
        let mut h = vec![0.0; n * n];
        hessian_dense(s, x, rest, &mut h);
        let eps = 1e-6;
        let (mut gp, mut gm) = (vec![0.0; n], vec![0.0; n]);
        for c in 0..n {
            let mut xp = x.to_vec();
            let mut xm = x.to_vec();
            xp[c] += eps;
            xm[c] -= eps;
            let fd = (energy(s, &xp, rest) - energy(s, &xm, rest)) / (2.0 * eps);
            assert!((fd - g[c]).abs() < 1e-6 * (1.0 + g[c].abs()), "dof {c}");
            energy_gradient(s, &xp, rest, &mut gp);
            energy_gradient(s, &xm, rest, &mut gm);
            for r in 0..n {
                let fd = (gp[r] - gm[r]) / (2.0 * eps);
                assert!(
                    (fd - h[c * n + r]).abs() < 1e-4 * (1.0 + fd.abs()),
                    "({r},{c})"
                );
                assert_eq!(h[c * n + r], h[r * n + c], "symmetry at ({r},{c})");
            }
        }
    }

    #[test]
    fn gradient_and_hessian_match_central_differences_and_hessian_is_symmetric() {
        let s = six_bar();
        let (x, rest) = perturbed(&s);
        assert_derivatives_match_differences(&s, &x, &rest);
    }

    /// The six-bar under the tension-only law at a perturbed shape where cables 2, 7 and
    /// 13 are 10% shorter than their rest length (slack) and every other cable 5% longer:
    /// no cable within 5% of its kink, so central differences never cross one.
    fn slack_case() -> (Structure, Vec<f64>, Vec<f64>) {
        let s = six_bar()
            .with_cable_law(CableLaw::TensionOnly)
            .expect("taut nominal");
        let (x, mut rest) = perturbed(&s);
        for (k, m) in s.members().iter().enumerate() {
            if m.kind == MemberKind::Cable {
                let (_, l) = member_vector(&x, m.nodes[0], m.nodes[1]);
                rest[k] = l * if [2, 7, 13].contains(&k) { 1.1 } else { 0.95 };
            }
        }
        (s, x, rest)
    }

    #[test]
    fn tension_only_energy_drops_slack_cables_and_its_derivatives_match_differences() {
        let (s, x, rest) = slack_case();
        // The energy written out: cables mu max(0, l - rho)^2 / 2, rods bilateral.
        let expected: f64 = s
            .members()
            .iter()
            .zip(&rest)
            .map(|(m, &rho)| {
                let (_, l) = member_vector(&x, m.nodes[0], m.nodes[1]);
                let stretch = if m.kind == MemberKind::Cable {
                    (l - rho).max(0.0)
                } else {
                    l - rho
                };
                0.5 * m.stiffness * stretch * stretch
            })
            .sum();
        assert!((energy(&s, &x, &rest) - expected).abs() <= 1e-14 * expected);
        assert_derivatives_match_differences(&s, &x, &rest);
        // A slack cable adds nothing: its block is zero, and the linear law's differs.
        for k in [2, 7, 13] {
            let m = &s.members()[k];
            let (_, l) = member_vector(&x, m.nodes[0], m.nodes[1]);
            assert!(
                is_slack(s.cable_law(), m, l, rest[k]),
                "cable {k} at its slack length"
            );
            assert_eq!(member_block(&s, &x, &rest, k).1, [[0.0; 3]; 3]);
            assert_ne!(member_block(&six_bar(), &x, &rest, k).1, [[0.0; 3]; 3]);
        }
        // At the kink a cable counts as taut (its block `mu d d^T`); rods never slacken.
        let (cable, rod) = (&s.members()[0], &s.members()[24]);
        assert!(!is_slack(s.cable_law(), cable, 1.0, 1.0));
        assert!(!is_slack(s.cable_law(), rod, 0.5, 1.0));
        assert!(!is_slack(CableLaw::Linear, cable, 0.5, 1.0));
        assert!(!is_slack(s.cable_law(), cable, f64::NAN, 1.0));
    }

    #[test]
    fn rigid_motions_leave_energy_unchanged() {
        let s = six_bar();
        let (x, rest) = perturbed(&s);
        let (c, sn) = (0.3f64.cos(), 0.3f64.sin());
        let moved: Vec<f64> = x
            .chunks_exact(3)
            .flat_map(|p| {
                [
                    c * p[0] - sn * p[1] + 1.0,
                    sn * p[0] + c * p[1] - 2.0,
                    p[2] + 0.5,
                ]
            })
            .collect();
        let (e0, e1) = (energy(&s, &x, &rest), energy(&s, &moved, &rest));
        assert!((e0 - e1).abs() < 1e-12 * e0.abs().max(1.0));
    }
}
