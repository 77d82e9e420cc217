//! Factorisations of the pinned, shifted tangent stiffness used by the Newton solver.
//!
//! Both paths solve the same system: `H + shift I` on the free coordinates, the six pinned
//! gauge coordinates held at zero (the sparse path keeps them as rows and columns of
//! `scale I` to keep its pattern fixed; the dense path drops them).

use crate::energy::{hessian_dense_mapped, member_block};
use crate::structure::Structure;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, LltRef, SymbolicCholesky, SymmetricOrdering,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, MatRef, Par, Side};

/// The most nodes the dense path takes: its matrix is `(3n)^2` values per thread (300 MB
/// at this size), and the sparse path is far faster long before.
pub const MAX_DENSE_NODES: usize = 2048;

/// Refuses settings that would factor more than [`MAX_DENSE_NODES`] nodes densely.
pub fn check_dense_size(num_nodes: usize, dense_max_nodes: usize) -> crate::Result<()> {
    if num_nodes <= dense_max_nodes && num_nodes > MAX_DENSE_NODES {
        return Err(crate::InputError::new(
            "dense_max_nodes",
            format!(
                "would factor {num_nodes} nodes densely; the dense path takes at most \
                 {MAX_DENSE_NODES} nodes (use dense_max_nodes < {num_nodes} for the sparse path)"
            ),
        ));
    }
    Ok(())
}

/// The tangent system `H + shift I` with six gauge coordinates pinned.
pub enum Tangent {
    Dense(DenseTangent),
    Sparse(Box<SparseTangent>),
}

impl Tangent {
    pub fn new(structure: &Structure, sparse: bool) -> Self {
        if sparse {
            Tangent::Sparse(Box::new(SparseTangent::new(structure)))
        } else {
            Tangent::Dense(DenseTangent::new(structure.dof()))
        }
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
            Tangent::Sparse(t) => t.factor(structure, x, rest, pins, shift, scale),
        }
    }

    /// Overwrites `rhs` with the solution of the last factored system.
    pub fn solve_in_place(&mut self, rhs: &mut [f64]) {
        match self {
            Tangent::Dense(d) => d.solve_in_place(rhs),
            Tangent::Sparse(t) => t.solve_in_place(rhs),
        }
    }
}

/// Dense Cholesky (faer, in place, preallocated scratch) of the free coordinates only.
///
/// The pinned rows and columns are identity rows, so dropping them gives the same solution
/// and the same positive-definiteness verdict; the factor is then `(dof - 6)^3 / 3` flops
/// instead of `dof^3 / 3` (0.58 of it for the six-bar).
pub struct DenseTangent {
    dof: usize,
    /// The free-coordinate block of the Hessian, column-major, factored in place.
    reduced: Vec<f64>,
    /// Coordinates that the last factor call left free, in order.
    free: Vec<usize>,
    /// Each coordinate's place among the free ones (`usize::MAX` when pinned).
    index: Vec<usize>,
    /// The free part of a right-hand side.
    rhs: Vec<f64>,
    scratch: MemBuffer,
}

impl DenseTangent {
    pub fn new(dof: usize) -> Self {
        let req = llt::factor::cholesky_in_place_scratch::<f64>(dof, Par::Seq, Default::default())
            .or(llt::solve::solve_in_place_scratch::<f64>(dof, 1, Par::Seq));
        Self {
            dof,
            reduced: vec![0.0; dof * dof],
            free: Vec::with_capacity(dof),
            index: vec![0; dof],
            rhs: vec![0.0; dof],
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
        _scale: f64,
    ) -> bool {
        self.free.clear();
        self.free
            .extend((0..self.dof).filter(|k| !pins.contains(k)));
        self.index.fill(usize::MAX);
        for (place, &f) in self.free.iter().enumerate() {
            self.index[f] = place;
        }
        let r = self.free.len();
        hessian_dense_mapped(structure, x, rest, &self.index, r, &mut self.reduced);
        for c in 0..r {
            self.reduced[c * r + c] += shift;
        }
        let a = MatMut::from_column_major_slice_mut(&mut self.reduced[..r * r], r, r);
        let stack = MemStack::new(&mut self.scratch);
        llt::factor::cholesky_in_place(a, Default::default(), Par::Seq, stack, Default::default())
            .is_ok()
    }

    /// Solves for the free coordinates; pinned entries of `rhs` come back zero.
    fn solve_in_place(&mut self, rhs: &mut [f64]) {
        let r = self.free.len();
        for (k, &f) in self.free.iter().enumerate() {
            self.rhs[k] = rhs[f];
        }
        let l = MatRef::from_column_major_slice(&self.reduced[..r * r], r, r);
        let b = MatMut::from_column_major_slice_mut(&mut self.rhs[..r], r, 1);
        let stack = MemStack::new(&mut self.scratch);
        llt::solve::solve_in_place(l, b, Par::Seq, stack);
        rhs.fill(0.0);
        for (k, &f) in self.free.iter().enumerate() {
            rhs[f] = self.rhs[k];
        }
    }
}

/// Marks entries of the lower triangle that a member block does not reach.
const SKIP: usize = usize::MAX;

/// Sparse Cholesky (faer, AMD ordering) on the fixed pattern of the structure.
///
/// The lower triangle is stored column-major (CSC). The symbolic analysis runs once, here;
/// `factor` only scatters the member blocks into the stored values and refactors
/// numerically into preallocated storage.
pub struct SparseTangent {
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    values: Vec<f64>,
    /// Per member, 27 value slots: its (i,i), (j,j) and (i,j) blocks, row-major, entry
    /// (a,b) of the (i,j) block at global (3i+a, 3j+b); `SKIP` where that lies above
    /// the diagonal (its mirror image is stored instead).
    slots: Vec<usize>,
    /// Which coordinates the current factor call pins.
    pinned: Vec<bool>,
    symbolic: SymbolicCholesky<usize>,
    factor_values: Vec<f64>,
    scratch: MemBuffer,
}

impl SparseTangent {
    pub fn new(structure: &Structure) -> Self {
        let n = structure.num_nodes();
        let dof = structure.dof();
        // Node adjacency of the lower triangle: for node column c, the nodes r >= c it touches.
        let mut below: Vec<Vec<usize>> = (0..n).map(|c| vec![c]).collect();
        for m in structure.members() {
            let [i, j] = m.nodes;
            below[i.min(j)].push(i.max(j));
        }
        let mut col_ptr = Vec::with_capacity(dof + 1);
        let mut row_idx = Vec::new();
        col_ptr.push(0);
        for (c, rows) in below.iter_mut().enumerate() {
            rows.sort_unstable();
            rows.dedup();
            for b in 0..3 {
                for &r in rows.iter() {
                    let first = if r == c { b } else { 0 };
                    row_idx.extend((first..3).map(|a| 3 * r + a));
                }
                col_ptr.push(row_idx.len());
            }
        }
        let position = |row: usize, col: usize| -> usize {
            if row < col {
                return SKIP;
            }
            let (lo, hi) = (col_ptr[col], col_ptr[col + 1]);
            // The pattern holds every member block, so the search cannot miss.
            lo + row_idx[lo..hi].partition_point(|&r| r < row)
        };
        let mut slots = Vec::with_capacity(27 * structure.num_members());
        for m in structure.members() {
            let [i, j] = m.nodes;
            for (p, q) in [(i, i), (j, j), (i, j)] {
                for a in 0..3 {
                    for b in 0..3 {
                        let (row, col) = (3 * p + a, 3 * q + b);
                        // An upper (i,j) entry is the lower (j,i) entry with a and b swapped,
                        // which holds the same value because K is symmetric.
                        let slot = if p != q && row < col {
                            position(col, row)
                        } else {
                            position(row, col)
                        };
                        slots.push(slot);
                    }
                }
            }
        }
        let pattern = SymbolicSparseColMatRef::new_checked(dof, dof, &col_ptr, None, &row_idx);
        let symbolic = factorize_symbolic_cholesky(
            pattern,
            Side::Lower,
            SymmetricOrdering::Amd,
            Default::default(),
        )
        .expect("the symbolic analysis of a small sparse pattern fits in memory");
        let req = symbolic
            .factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default())
            .or(symbolic.solve_in_place_scratch::<f64>(1, Par::Seq));
        Self {
            values: vec![0.0; row_idx.len()],
            col_ptr,
            row_idx,
            slots,
            pinned: vec![false; dof],
            factor_values: vec![0.0; symbolic.len_val()],
            symbolic,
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
        self.values.fill(0.0);
        for (k, slots) in self.slots.chunks_exact(27).enumerate() {
            let (_, block) = member_block(structure, x, rest, k);
            let (ii, rest_slots) = slots.split_at(9);
            let (jj, ij) = rest_slots.split_at(9);
            for (e, v) in block.iter().flatten().enumerate() {
                // Diagonal blocks have upper entries that are skipped; (i,j) never skips.
                if ii[e] != SKIP {
                    self.values[ii[e]] += v;
                }
                if jj[e] != SKIP {
                    self.values[jj[e]] += v;
                }
                if ij[e] != SKIP {
                    self.values[ij[e]] -= v;
                }
            }
        }
        for &p in pins {
            self.pinned[p] = true;
        }
        for col in 0..self.pinned.len() {
            for idx in self.col_ptr[col]..self.col_ptr[col + 1] {
                let row = self.row_idx[idx];
                if self.pinned[row] || self.pinned[col] {
                    self.values[idx] = if row == col { scale } else { 0.0 };
                } else if row == col {
                    self.values[idx] += shift;
                }
            }
        }
        for &p in pins {
            self.pinned[p] = false;
        }
        let dof = self.pinned.len();
        let pattern =
            SymbolicSparseColMatRef::new_checked(dof, dof, &self.col_ptr, None, &self.row_idx);
        let matrix = SparseColMatRef::new(pattern, &self.values);
        self.symbolic
            .factorize_numeric_llt(
                &mut self.factor_values,
                matrix,
                Side::Lower,
                Default::default(),
                Par::Seq,
                MemStack::new(&mut self.scratch),
                Default::default(),
            )
            .is_ok()
    }

    fn solve_in_place(&mut self, rhs: &mut [f64]) {
        let n = rhs.len();
        let llt = LltRef::new(&self.symbolic, &self.factor_values);
        let b = MatMut::from_column_major_slice_mut(rhs, n, 1);
        llt.solve_in_place_with_conj(Conj::No, b, Par::Seq, MemStack::new(&mut self.scratch));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::equilibrium::gauge_pins;
    use crate::presets::{prism, six_bar};

    #[test]
    fn the_dense_path_refuses_huge_structures() {
        assert!(check_dense_size(MAX_DENSE_NODES, usize::MAX).is_ok());
        assert!(check_dense_size(100_000, 99_999).is_ok()); // sparse
        let e = check_dense_size(100_000, usize::MAX).unwrap_err();
        assert_eq!(e.argument, "dense_max_nodes");
    }

    /// Factors dense and sparse at the same point and compares their steps.
    fn same_step(structure: &Structure, x: &[f64], rest: &[f64], shift: f64) -> bool {
        let pins = gauge_pins(x);
        let scale = 100.0;
        let mut dense = Tangent::new(structure, false);
        let mut sparse = Tangent::new(structure, true);
        let ok_dense = dense.factor(structure, x, rest, &pins, shift, scale);
        let ok_sparse = sparse.factor(structure, x, rest, &pins, shift, scale);
        assert_eq!(ok_dense, ok_sparse, "definiteness verdicts differ");
        if ok_dense {
            // Callers zero the pinned entries (the gauge keeps them at zero).
            let rhs: Vec<f64> = (0..x.len())
                .map(|k| {
                    if pins.contains(&k) {
                        0.0
                    } else {
                        ((k * 7) as f64).sin()
                    }
                })
                .collect();
            let (mut a, mut b) = (rhs.clone(), rhs);
            dense.solve_in_place(&mut a);
            sparse.solve_in_place(&mut b);
            let size = a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            for (k, (u, v)) in a.iter().zip(&b).enumerate() {
                assert!((u - v).abs() <= 1e-10 * size, "dof {k}: {u} vs {v}");
            }
        }
        ok_dense
    }

    fn perturbed(structure: &Structure, amount: f64) -> (Vec<f64>, Vec<f64>) {
        let x = structure
            .nominal_positions()
            .iter()
            .enumerate()
            .map(|(k, v)| v + amount * ((k as f64) * 1.3).sin())
            .collect();
        let rest = structure
            .rest_lengths()
            .iter()
            .enumerate()
            .map(|(k, r)| r * (1.0 + 0.1 * ((k as f64) * 0.7).cos()))
            .collect();
        (x, rest)
    }

    #[test]
    fn sparse_and_dense_give_the_same_step() {
        for s in [six_bar(), prism(10).expect("valid prism")] {
            let (x, rest) = perturbed(&s, 0.01);
            // Positive definite once the shift exceeds the most negative eigenvalue.
            assert!(same_step(&s, &x, &rest, 1e3));
            // At the nominal equilibrium the unshifted pinned Hessian is positive definite.
            assert!(same_step(&s, s.nominal_positions(), &s.rest_lengths(), 0.0));
            // A negative shift beyond the largest eigenvalue makes both fail.
            assert!(!same_step(&s, &x, &rest, -1e6));
        }
    }
}
