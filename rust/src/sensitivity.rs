//! Sensitivity of the equilibrium to rest lengths (implicit function theorem).
//!
//! At an equilibrium `g(r, rho) = 0`, so `H dr = -(dg/drho) drho`. The right-hand side
//! carries no net force or torque (a member pulls its two nodes equally along its own
//! line), so the pinned system has a solution and fixes the rigid-motion gauge. The
//! solution is then moved into the body frame: centroid removed, and the infinitesimal
//! rotation `w` added that keeps the Kabsch optimality condition `sum p_k x q_k = 0`
//! (q: nominal shape), i.e. `sum (p_k q_k^T - (p_k . q_k) I) w = -sum dp_k x q_k`.

use crate::energy::{energy_gradient, is_slack, max_node_force, member_tension, member_vector};
use crate::equilibrium::{gauge_pins, stiffness_scale, Workspace};
use crate::error::{InputError, Result};
use crate::structure::Structure;
use nalgebra::{Matrix3, Vector3};

/// Relative tolerance of [`check_equilibrium`]: the largest net node force may be this
/// fraction of the largest member force `mu |l - rho|`.
pub const EQUILIBRIUM_RTOL: f64 = 1e-6;
/// Absolute floor of [`check_equilibrium`]: the solver's default tolerance, so that
/// every default solve passes, stress-free ones included.
pub const EQUILIBRIUM_ATOL: f64 = 1e-9;

/// Checks that `x` is an equilibrium of `rest`: largest net node force at most
/// `max(EQUILIBRIUM_RTOL * largest member force, EQUILIBRIUM_ATOL)`. The error names
/// `argument` (the positions).
pub fn check_equilibrium(
    structure: &Structure,
    rest: &[f64],
    x: &[f64],
    argument: &str,
) -> Result<()> {
    let mut grad = vec![0.0; x.len()];
    energy_gradient(structure, x, rest, &mut grad);
    let residual = max_node_force(&grad);
    let largest = structure
        .members()
        .iter()
        .zip(rest)
        .map(|(m, &rho)| {
            let l = member_vector(x, m.nodes[0], m.nodes[1]).1;
            member_tension(structure.cable_law(), m, l, rho).abs()
        })
        .fold(0.0, f64::max);
    if residual <= (EQUILIBRIUM_RTOL * largest).max(EQUILIBRIUM_ATOL) {
        return Ok(());
    }
    Err(InputError::new(
        argument,
        format!(
            "is not an equilibrium of the rest lengths: the largest net node force is \
             {residual:.3e}, more than {EQUILIBRIUM_RTOL:e} of the largest member force \
             {largest:.3e} (solve it first with solve_equilibrium)"
        ),
    ))
}

/// Columns `d p / d rho_k` (body frame, 3n each) for the members `members`, column-major.
///
/// `x` must be a stable equilibrium in the body frame (as `solve` returns it with
/// `Frame::Body`); returns None when its Hessian is not positive definite.
pub fn equilibrium_jacobian(
    structure: &Structure,
    rest: &[f64],
    x: &[f64],
    members: &[usize],
    ws: &mut Workspace,
) -> Option<Vec<f64>> {
    let dof = structure.dof();
    let pins = gauge_pins(x);
    if !ws
        .tangent
        .factor(structure, x, rest, &pins, 0.0, stiffness_scale(structure))
    {
        return None;
    }
    let q = structure.nominal_positions();
    let node = |v: &[f64], k: usize| Vector3::new(v[3 * k], v[3 * k + 1], v[3 * k + 2]);
    let n = structure.num_nodes();
    let mut a = Matrix3::zeros();
    for k in 0..n {
        let (p, qk) = (node(x, k), node(q, k));
        a += p * qk.transpose() - Matrix3::identity() * p.dot(&qk);
    }
    let a_inv = a.try_inverse()?;
    let mut jac = vec![0.0; dof * members.len()];
    for (c, &k) in members.iter().enumerate() {
        let col = &mut jac[c * dof..(c + 1) * dof];
        let m = &structure.members()[k];
        let [i, j] = m.nodes;
        let d = node(x, i) - node(x, j);
        // A slack cable (tension-only law) pulls with nothing, whatever its rest length.
        let pull = if is_slack(structure.cable_law(), m, d.norm(), rest[k]) {
            Vector3::zeros()
        } else {
            d * (m.stiffness / d.norm())
        };
        for ax in 0..3 {
            col[3 * i + ax] = pull[ax];
            col[3 * j + ax] = -pull[ax];
        }
        for &p in &pins {
            col[p] = 0.0;
        }
        ws.tangent.solve_in_place(col);
        let mean = (0..n).map(|k| node(col, k)).sum::<Vector3<f64>>() / n as f64;
        let torque: Vector3<f64> = (0..n).map(|k| node(col, k).cross(&node(q, k))).sum();
        let w = a_inv * (-torque);
        for k in 0..n {
            let v = node(col, k) - mean + w.cross(&node(x, k));
            col[3 * k..3 * k + 3].copy_from_slice(v.as_slice());
        }
    }
    Some(jac)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::equilibrium::{solve, SolverSettings};
    use crate::presets::six_bar;

    #[test]
    fn only_equilibria_pass_the_check() {
        let s = six_bar();
        let (rest, mut x) = (s.rest_lengths(), s.nominal_positions().to_vec());
        assert!(check_equilibrium(&s, &rest, &x, "positions").is_ok());
        x[0] += 1e-3;
        let e = check_equilibrium(&s, &rest, &x, "positions").unwrap_err();
        assert_eq!(e.argument, "positions");
        assert!(e.problem.contains("not an equilibrium"), "{e}");
    }

    #[test]
    fn jacobian_matches_finite_differences_of_the_body_frame_solution() {
        let s = six_bar();
        let settings = SolverSettings {
            tol: 1e-12,
            ..SolverSettings::default()
        };
        let mut ws = Workspace::new(&s);
        let mut rest = s.rest_lengths();
        for (k, r) in rest.iter_mut().take(24).enumerate() {
            *r += 0.03 * ((k as f64) * 1.3).sin();
        }
        let solved = |rest: &[f64], ws: &mut Workspace| {
            let mut x = s.nominal_positions().to_vec();
            let report = solve(&s, rest, &mut x, &settings, ws);
            assert!(report.converged && report.stable);
            x
        };
        let x = solved(&rest, &mut ws);
        let members = [0, 5, 17, 24];
        let jac = equilibrium_jacobian(&s, &rest, &x, &members, &mut ws).expect("stable");
        let eps = 1e-6;
        for (c, &k) in members.iter().enumerate() {
            let (mut up, mut down) = (rest.clone(), rest.clone());
            up[k] += eps;
            down[k] -= eps;
            let (xu, xd) = (solved(&up, &mut ws), solved(&down, &mut ws));
            for r in 0..s.dof() {
                let fd = (xu[r] - xd[r]) / (2.0 * eps);
                let an = jac[c * s.dof() + r];
                assert!(
                    (fd - an).abs() < 1e-6,
                    "member {k}, dof {r}: fd {fd} vs {an}"
                );
            }
        }
    }
}
