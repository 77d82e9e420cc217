//! Dense Cholesky of several small systems in lock-step, one system per SIMD lane.
//!
//! The matrices are stored structure-of-arrays: entry `(i, j)` of the packed lower triangle
//! (row-major, row `i` holding columns `0..=i`) is one `[f64; LANES]`, lane `l` belonging to
//! system `l`. Every operation is elementwise across lanes, so one instruction stream of
//! the factorisation serves all systems, and no lane ever reads another: each system's
//! result is the same bits whichever lane it sits in and whatever the other lanes hold.
//!
//! The code is plain arrays that LLVM vectorises; on x86-64 the same code is also compiled
//! with AVX and FMA enabled and picked at run time. Every `acc - u v` is an explicit
//! `mul_add` (one rounding): a fused multiply-add instruction in the AVX + FMA build, the
//! correctly rounded `fma` of the C library in the portable one; with sqrt, division and
//! multiplication correctly rounded in every width, both builds give identical bits (a
//! test checks it) and only their speed differs.

/// Systems per lock-step group: one AVX register of doubles.
pub const LANES: usize = 4;

/// One value per lane.
pub type Lanes = [f64; LANES];

/// Where row `i` starts in the packed lower triangle: `i (i + 1) / 2`.
#[inline]
pub fn row_start(i: usize) -> usize {
    i * (i + 1) / 2
}

/// `v *= s`, lane by lane.
#[inline(always)]
fn times(v: &mut Lanes, s: &Lanes) {
    for (a, b) in v.iter_mut().zip(s) {
        *a *= b;
    }
}

/// `-v`, lane by lane (exact).
#[inline(always)]
fn neg(v: Lanes) -> Lanes {
    v.map(|x| -x)
}

/// `acc + u v` lane by lane, one rounding each (see [`minus_product`]).
#[inline(always)]
fn plus_product(acc: Lanes, u: Lanes, v: Lanes) -> Lanes {
    [
        u[0].mul_add(v[0], acc[0]),
        u[1].mul_add(v[1], acc[1]),
        u[2].mul_add(v[2], acc[2]),
        u[3].mul_add(v[3], acc[3]),
    ]
}

/// Rows that the factorisation sums together, for two columns at once.
const ROWS: usize = 4;

// `plus_product` and `pair_sums` are written out for four lanes and four rows.
const _: () = assert!(LANES == 4 && ROWS == 4);

/// `acc - u v`, rounded once (a fused multiply-add where the CPU has one, the correctly
/// rounded `fma` of the C library otherwise: the same bits either way).
#[inline(always)]
fn minus_product(acc: f64, u: f64, v: f64) -> f64 {
    (-u).mul_add(v, acc)
}

/// The sums of columns `j` and `j + 1` for rows `i0..i0 + rows` (`rows <= ROWS`, `i0 >= j`)
/// of the packed lower triangle `a` over `k < j`, each in ascending `k`:
/// `(a[i][j] - sum a[i][k] a[j][k], a[i][j + 1] - sum a[i][k] a[j + 1][k])`, the second
/// starting from zero for row `j` (which has no entry `j + 1`). Row loads are shared by
/// the two columns, and the `2 ROWS` sums are independent chains kept in registers; a
/// short block repeats its first row in the unused slots, whose sums are dropped.
#[inline(always)]
fn pair_sums(a: &[Lanes], j: usize, i0: usize, rows: usize, pair: bool) -> [[Lanes; ROWS]; 2] {
    let pivot_a = &a[row_start(j)..][..j];
    // Without a column j + 1 the second sums are dropped: any row serves.
    let pivot_b = if pair {
        &a[row_start(j + 1)..][..j]
    } else {
        pivot_a
    };
    let mut sums = [[[0.0; LANES]; ROWS]; 2];
    let mut row: [&[Lanes]; ROWS] = [&[]; ROWS];
    for t in 0..ROWS {
        let i = if t < rows { i0 + t } else { i0 };
        let start = row_start(i);
        row[t] = &a[start..][..j];
        sums[0][t] = a[start + j];
        if i > j {
            sums[1][t] = a[start + j + 1];
        }
    }
    // Eight named accumulators, one register each. (LLVM 22 still splits one of them
    // across half registers with shuffles, in this form and as an indexed array alike: a
    // known cost of this kernel, about a tenth of its inner loop.)
    let [[mut a0, mut a1, mut a2, mut a3], [mut b0, mut b1, mut b2, mut b3]] = sums;
    let [r0, r1, r2, r3] = row;
    for k in 0..j {
        // acc - u v = acc + u (-v): the pivots negated once, not each product.
        let (va, vb) = (neg(pivot_a[k]), neg(pivot_b[k]));
        let (u0, u1, u2, u3) = (r0[k], r1[k], r2[k], r3[k]);
        a0 = plus_product(a0, u0, va);
        b0 = plus_product(b0, u0, vb);
        a1 = plus_product(a1, u1, va);
        b1 = plus_product(b1, u1, vb);
        a2 = plus_product(a2, u2, va);
        b2 = plus_product(b2, u2, vb);
        a3 = plus_product(a3, u3, va);
        b3 = plus_product(b3, u3, vb);
    }
    [[a0, a1, a2, a3], [b0, b1, b2, b3]]
}

/// Whether this CPU runs the AVX + FMA build of the kernels (detected once, then cached by
/// the standard library).
#[cfg(target_arch = "x86_64")]
pub(crate) fn has_avx_fma() -> bool {
    std::arch::is_x86_feature_detected!("avx") && std::arch::is_x86_feature_detected!("fma")
}

/// The machine's rate for the arithmetic of the kernels: `CHAINS` independent chains of
/// `acc - u acc` on [`Lanes`] (fused where the CPU has FMA, as the kernels are), run `steps`
/// times; returns the chains so the work cannot be optimised away. Each step of each
/// chain is `2 LANES` flops. For the benchmark of the kernels (bench/fk_kernels.rs).
#[doc(hidden)]
pub fn peak_chains(steps: usize, u: Lanes) -> [Lanes; CHAINS] {
    #[cfg(target_arch = "x86_64")]
    if has_avx_fma() {
        // SAFETY: `peak_chains_avx` only requires AVX and FMA, which `has_avx_fma` found.
        return unsafe { peak_chains_avx(steps, u) };
    }
    peak_chains_portable(steps, u)
}

/// Independent chains in [`peak_chains`]: enough to cover the FMA latency (4 cycles) on
/// two units, with registers to spare.
pub const CHAINS: usize = 12;

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx,fma")]
fn peak_chains_avx(steps: usize, u: Lanes) -> [Lanes; CHAINS] {
    peak_chains_portable(steps, u)
}

#[inline(always)]
fn peak_chains_portable(steps: usize, u: Lanes) -> [Lanes; CHAINS] {
    let mut acc = [[1.0; LANES]; CHAINS];
    for _ in 0..steps {
        for a in acc.iter_mut() {
            for l in 0..LANES {
                a[l] = minus_product(a[l], u[l], a[l]);
            }
        }
    }
    acc
}

/// Packed lower-triangular storage of `LANES` symmetric `r x r` systems and their factors.
pub struct LaneCholesky {
    r: usize,
    /// The packed lower triangle: the matrices before [`LaneCholesky::factor`], then `L`.
    pub(crate) a: Vec<Lanes>,
    /// `1 / L[i][i]`.
    inv_diag: Vec<Lanes>,
}

impl LaneCholesky {
    /// Storage for systems of up to `max_r` unknowns.
    pub fn new(max_r: usize) -> Self {
        Self {
            r: 0,
            // One more entry than the triangle: the sink of [`LaneCholesky::sink`].
            a: vec![[0.0; LANES]; row_start(max_r) + 1],
            inv_diag: vec![[0.0; LANES]; max_r],
        }
    }

    /// Sets the size to `r` unknowns, keeping the stored values (the caller writes every
    /// entry of the first `r` rows before factoring).
    pub fn resize(&mut self, r: usize) {
        self.r = r;
    }

    /// Zeroes the first `r` rows for a new set of systems of `r` unknowns.
    pub fn clear(&mut self, r: usize) {
        self.r = r;
        self.a[..row_start(r)].fill([0.0; LANES]);
    }

    /// An entry past the triangle that assembly may add to freely (it is never read):
    /// contributions to pinned coordinates go there, so that assembly needs no branch.
    pub fn sink(&self) -> usize {
        self.a.len() - 1
    }

    /// Sets one packed entry (all lanes): `row_start(i) + j` for entry `(i, j)`, `j <= i`.
    pub fn set(&mut self, entry: usize, value: Lanes) {
        self.a[entry] = value;
    }

    pub fn size(&self) -> usize {
        self.r
    }

    /// Factors `A = L L^T` in place, per lane; a lane is true when its matrix is positive
    /// definite (every pivot > 0). A failed lane's factor is garbage (possibly NaN). Lanes
    /// not in `wanted` are computed but not waited for: once every wanted lane has failed,
    /// the factorisation stops (their results would not be read).
    pub fn factor(&mut self, wanted: [bool; LANES]) -> [bool; LANES] {
        #[cfg(target_arch = "x86_64")]
        if has_avx_fma() {
            // SAFETY: `factor_avx` only requires the AVX and FMA instructions, and
            // `has_avx_fma` just established that this CPU has both.
            return unsafe { self.factor_avx(wanted) };
        }
        self.factor_portable(wanted)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx,fma")]
    fn factor_avx(&mut self, wanted: [bool; LANES]) -> [bool; LANES] {
        self.factor_portable(wanted)
    }

    /// Left-looking (Crout), two columns at a time: for columns `j` and `j + 1`, every row
    /// `i >= j` sums `A[i][c] - sum_{k<j} L[i][k] L[c][k]` ([`pair_sums`]); then
    /// `L[j][j] = sqrt`, `L[i][j] = sum / L[j][j]` (times the stored reciprocal), and
    /// column `j + 1` takes its last term `- L[i][j] L[j + 1][j]` before its own pivot.
    /// Every entry is thus summed in ascending `k`, one rounding per term.
    #[inline(always)]
    fn factor_portable(&mut self, wanted: [bool; LANES]) -> [bool; LANES] {
        let mut ok = [true; LANES];
        let r = self.r;
        let mut j = 0;
        while j < r {
            // The last column of an odd size has no partner.
            let pair = j + 1 < r;
            let mut i0 = j;
            while i0 < r {
                let rows = ROWS.min(r - i0);
                let [sa, sb] = pair_sums(&self.a, j, i0, rows, pair);
                let mut t0 = 0;
                if i0 == j {
                    self.pivot(j, sa[0], &mut ok);
                    t0 = 1;
                    if pair {
                        let lj = self.scaled(j, 1, sa[1]);
                        let d = std::array::from_fn(|l| minus_product(sb[1][l], lj[l], lj[l]));
                        self.pivot(j + 1, d, &mut ok);
                        t0 = 2;
                    }
                    if !(0..LANES).any(|l| ok[l] && wanted[l]) {
                        return ok;
                    }
                }
                let link = if pair {
                    self.a[row_start(j + 1) + j]
                } else {
                    [0.0; LANES]
                };
                for t in t0..rows {
                    let i = i0 + t;
                    let lij = self.scaled(j, i - j, sa[t]);
                    if pair {
                        let s = std::array::from_fn(|l| minus_product(sb[t][l], lij[l], link[l]));
                        self.scaled(j + 1, i - j - 1, s);
                    }
                }
                i0 += rows;
            }
            j += if pair { 2 } else { 1 };
        }
        ok
    }

    /// `L[j][j] = sqrt(d)` and its reciprocal; a lane with `!(d > 0)` (NaN too) fails.
    #[inline(always)]
    fn pivot(&mut self, j: usize, d: Lanes, ok: &mut [bool; LANES]) {
        for l in 0..LANES {
            ok[l] &= d[l] > 0.0;
            let root = d[l].sqrt();
            self.a[row_start(j) + j][l] = root;
            self.inv_diag[j][l] = 1.0 / root;
        }
    }

    /// Stores `L[j + below][j] = sum / L[j][j]` and returns it.
    #[inline(always)]
    fn scaled(&mut self, j: usize, below: usize, sum: Lanes) -> Lanes {
        let inv = self.inv_diag[j];
        let v = std::array::from_fn(|l| sum[l] * inv[l]);
        self.a[row_start(j + below) + j] = v;
        v
    }

    /// Overwrites `b` (`r` values per lane) with `(L L^T)^-1 b` for the last factor.
    pub fn solve(&self, b: &mut [Lanes]) {
        #[cfg(target_arch = "x86_64")]
        if has_avx_fma() {
            // SAFETY: as in `factor`: AVX and FMA are present, checked just above.
            return unsafe { self.solve_avx(b) };
        }
        self.solve_portable(b);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx,fma")]
    fn solve_avx(&self, b: &mut [Lanes]) {
        self.solve_portable(b);
    }

    /// Forward substitution by row blocks, backward by columns of `L^T` (rows of `L`), so
    /// that the updates in flight are independent.
    #[inline(always)]
    fn solve_portable(&self, b: &mut [Lanes]) {
        let r = self.r;
        let b = &mut b[..r];
        // Forward: L y = b, rows in blocks of ROWS: each row's sum over the solved part
        // `b[i] - sum_{k<i0} L[i][k] y[k]` as independent chains, then the block's own
        // triangle; every y[i] summed in ascending k.
        let mut i0 = 0;
        while i0 < r {
            let rows = ROWS.min(r - i0);
            let row: [&[Lanes]; ROWS] = std::array::from_fn(|t| {
                let i = if t < rows { i0 + t } else { i0 };
                &self.a[row_start(i)..][..=i]
            });
            let [mut s0, mut s1, mut s2, mut s3] =
                std::array::from_fn(|t| b[if t < rows { i0 + t } else { i0 }]);
            for (k, yk) in b[..i0].iter().enumerate() {
                let y = neg(*yk);
                s0 = plus_product(s0, row[0][k], y);
                s1 = plus_product(s1, row[1][k], y);
                s2 = plus_product(s2, row[2][k], y);
                s3 = plus_product(s3, row[3][k], y);
            }
            let sums = [s0, s1, s2, s3];
            for t in 0..rows {
                let i = i0 + t;
                let mut sum = sums[t];
                for u in 0..t {
                    sum = plus_product(sum, row[t][i0 + u], neg(b[i0 + u]));
                }
                times(&mut sum, &self.inv_diag[i]);
                b[i] = sum;
            }
            i0 += rows;
        }
        // Backward: L^T x = y, row by row of L from the bottom.
        for i in (0..r).rev() {
            times(&mut b[i], &self.inv_diag[i]);
            let xi = b[i];
            let row = &self.a[row_start(i)..row_start(i) + i];
            for (bk, lik) in b[..i].iter_mut().zip(row) {
                for l in 0..LANES {
                    bk[l] = minus_product(bk[l], lik[l], xi[l]);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A symmetric matrix per lane, `M M^T + shift I` from a fixed pseudo-random `M`.
    fn systems(r: usize, shifts: Lanes) -> Vec<Vec<f64>> {
        (0..LANES)
            .map(|l| {
                let m: Vec<f64> = (0..r * r)
                    .map(|k| ((k * 7 + l * 13) as f64 * 0.37).sin())
                    .collect();
                let mut a = vec![0.0; r * r];
                for i in 0..r {
                    for j in 0..r {
                        a[i * r + j] = (0..r).map(|k| m[i * r + k] * m[j * r + k]).sum::<f64>();
                    }
                    a[i * r + i] += shifts[l];
                }
                a
            })
            .collect()
    }

    fn load(chol: &mut LaneCholesky, a: &[Vec<f64>], r: usize) {
        chol.clear(r);
        for (l, m) in a.iter().enumerate() {
            for i in 0..r {
                for j in 0..=i {
                    chol.a[row_start(i) + j][l] = m[i * r + j];
                }
            }
        }
    }

    #[test]
    fn lanes_solve_their_own_systems_and_report_definiteness() {
        let r = 30;
        // Lane 2 is shifted far below zero: indefinite, and must not disturb the others.
        let a = systems(r, [1.0, 0.5, -1e3, 2.0]);
        let mut chol = LaneCholesky::new(r);
        load(&mut chol, &a, r);
        assert_eq!(chol.factor([true; LANES]), [true, true, false, true]);
        let mut b: Vec<Lanes> = (0..r).map(|i| [i as f64, 1.0, 2.0, -(i as f64)]).collect();
        let rhs = b.clone();
        chol.solve(&mut b);
        for l in [0, 1, 3] {
            for i in 0..r {
                let ax: f64 = (0..r).map(|j| a[l][i * r + j] * b[j][l]).sum();
                assert!((ax - rhs[i][l]).abs() < 1e-9, "lane {l} row {i}: {ax}");
            }
        }
        // The same system in another lane, beside other neighbours: the same bits.
        let mut moved = vec![a[3].clone(), a[0].clone(), a[1].clone(), a[3].clone()];
        moved[1][0] = f64::NAN;
        load(&mut chol, &moved, r);
        assert!(chol.factor([true; LANES])[0]);
        let mut b2: Vec<Lanes> = rhs.iter().map(|v| [v[3], 0.0, 0.0, v[3]]).collect();
        chol.solve(&mut b2);
        for i in 0..r {
            assert_eq!(b2[i][0].to_bits(), b[i][3].to_bits());
            assert_eq!(b2[i][3].to_bits(), b[i][3].to_bits());
        }
    }

    #[test]
    fn the_portable_and_dispatched_factorisations_agree_bit_for_bit() {
        let r = 17;
        let a = systems(r, [0.1, 1.0, 3.0, 0.01]);
        let (mut p, mut d) = (LaneCholesky::new(r), LaneCholesky::new(r));
        load(&mut p, &a, r);
        load(&mut d, &a, r);
        assert_eq!(p.factor_portable([true; LANES]), d.factor([true; LANES]));
        let mut bp: Vec<Lanes> = (0..r).map(|i| [1.0, i as f64, 0.5, -1.0]).collect();
        let mut bd = bp.clone();
        p.solve_portable(&mut bp);
        d.solve(&mut bd);
        assert_eq!(p.a, d.a);
        assert_eq!(bp, bd);
    }
}
