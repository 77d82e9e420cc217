//! Factorisations of the pinned, shifted tangent stiffness used by the Newton solver.

use crate::energy::hessian_dense;
use crate::structure::Structure;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt;
use faer::{MatMut, MatRef, Par};

/// The tangent system `H + shift I` with six gauge coordinates pinned.
pub enum Tangent {
    Dense(DenseTangent),
}

impl Tangent {
    pub fn new(structure: &Structure, _sparse: bool) -> Self {
        Tangent::Dense(DenseTangent::new(structure.dof()))
    }

    /// Assembles and factors; false when the pinned, shifted Hessian is not positive definite.
    pub fn factor(
        &mut self,
        structure: &Structure,
        x: &[f64],
        rest: &[f64],
        pins: &[usize; 6],
        shift: f64,
        scale: f64,
    ) -> bool {
        match self {
            Tangent::Dense(d) => d.factor(structure, x, rest, pins, shift, scale),
        }
    }

    /// Overwrites `rhs` with the solution of the last factored system.
    pub fn solve_in_place(&mut self, rhs: &mut [f64]) {
        match self {
            Tangent::Dense(d) => d.solve_in_place(rhs),
        }
    }
}

/// Dense Cholesky (faer, in place, preallocated scratch).
pub struct DenseTangent {
    dof: usize,
    matrix: Vec<f64>,
    scratch: MemBuffer,
}

impl DenseTangent {
    pub fn new(dof: usize) -> Self {
        let req = llt::factor::cholesky_in_place_scratch::<f64>(dof, Par::Seq, Default::default())
            .or(llt::solve::solve_in_place_scratch::<f64>(dof, 1, Par::Seq));
        Self {
            dof,
            matrix: vec![0.0; dof * dof],
            scratch: MemBuffer::new(req),
        }
    }

    fn factor(
        &mut self,
        structure: &Structure,
        x: &[f64],
        rest: &[f64],
        pins: &[usize; 6],
        shift: f64,
        scale: f64,
    ) -> bool {
        let n = self.dof;
        hessian_dense(structure, x, rest, &mut self.matrix);
        for k in 0..n {
            self.matrix[k * n + k] += shift;
        }
        for &p in pins {
            for k in 0..n {
                self.matrix[p * n + k] = 0.0;
                self.matrix[k * n + p] = 0.0;
            }
            self.matrix[p * n + p] = scale;
        }
        let a = MatMut::from_column_major_slice_mut(&mut self.matrix, n, n);
        let stack = MemStack::new(&mut self.scratch);
        llt::factor::cholesky_in_place(a, Default::default(), Par::Seq, stack, Default::default())
            .is_ok()
    }

    fn solve_in_place(&mut self, rhs: &mut [f64]) {
        let n = self.dof;
        let l = MatRef::from_column_major_slice(&self.matrix, n, n);
        let b = MatMut::from_column_major_slice_mut(rhs, n, 1);
        let stack = MemStack::new(&mut self.scratch);
        llt::solve::solve_in_place(l, b, Par::Seq, stack);
    }
}
