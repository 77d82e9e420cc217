//! Fitting configurations to openings: the fit test, the best-fit search over a pool
//! (direct fitting, eq. 10), the narrowest width a pool reaches along a direction, and the
//! smallest translation that places a configuration inside a convex polytope (eq. 8).
//!
//! Pools are flat: `N * 3n` positions (body frame), `N` costs and usable flags; directions
//! are `K * 3` unit vectors and widths `K` gaps.

use crate::batch::map_batch;
use crate::error::{check_finite, check_len, InputError, Result};
use crate::geometry::{width, width_up_to};
use crate::structure::Structure;

/// Whether `x` passes through the opening of unit normal `a` and gap `h`: width <= h.
pub fn fits(x: &[f64], a: &[f64; 3], h: f64) -> bool {
    width(x, a) <= h
}

/// What "best" means when several configurations fit an opening (eq. 10).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Criterion {
    /// Euclidean distance of the actuated rest lengths to the nominal ones (the authors'
    /// published code).
    RestLengths,
    /// Frobenius distance of the body-frame positions to the nominal shape (the paper's
    /// text).
    Shape,
}

crate::names::named_enum!(Criterion, "criterion", {
    RestLengths => "rest_lengths",
    Shape => "shape",
});

/// The cost of every pool configuration under `criterion` (lower is better).
///
/// `pool_rest` holds `N * m` full rest lengths and `pool_positions` `N * 3n` body-frame
/// positions; `N` is taken from `pool_positions`.
pub fn criterion_costs(
    structure: &Structure,
    pool_rest: &[f64],
    pool_positions: &[f64],
    criterion: Criterion,
) -> Vec<f64> {
    let distance = |u: &[f64], v: &[f64]| -> f64 {
        u.iter()
            .zip(v)
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f64>()
            .sqrt()
    };
    match criterion {
        Criterion::RestLengths => {
            let nominal = structure.rest_lengths();
            let actuated = structure.actuated_indices();
            let nominal: Vec<f64> = actuated.iter().map(|&k| nominal[k]).collect();
            pool_rest
                .chunks_exact(structure.num_members())
                .map(|rest| {
                    let u: Vec<f64> = actuated.iter().map(|&k| rest[k]).collect();
                    distance(&u, &nominal)
                })
                .collect()
        }
        Criterion::Shape => pool_positions
            .chunks_exact(structure.dof())
            .map(|x| distance(x, structure.nominal_positions()))
            .collect(),
    }
}

/// Checks openings given as `K * 3` normals (any nonzero length) and `K` gaps (finite and
/// > 0); returns the unit normals.
pub fn check_openings(directions: &[f64], widths: &[f64]) -> Result<Vec<f64>> {
    let unit = crate::geometry::unit_directions("directions", directions)?;
    let k = unit.len() / 3;
    if widths.len() != k {
        return Err(InputError::new(
            "widths",
            format!("has {} entries for {k} directions", widths.len()),
        ));
    }
    if let Some(i) = widths.iter().position(|h| !(h.is_finite() && *h > 0.0)) {
        return Err(InputError::new(
            "widths",
            format!("entry {i} is {} (must be finite and > 0)", widths[i]),
        ));
    }
    Ok(unit)
}

/// Relative slack on the Lipschitz bounds below, so that rounding never prunes a true
/// answer.
const BOUND_SLACK: f64 = 1e-12;

/// The chosen pool configurations, copied contiguously in scan order, with their
/// diameters (largest node distance). The diameter `D` is a Lipschitz constant of the
/// width over directions: if `r_i, r_j` span the width along `a`, then
/// `w(a) - w(c) <= (a - c).(r_i - r_j) <= D |a - c|`, and the same with `a, c` swapped.
struct Pool {
    order: Vec<usize>,
    positions: Vec<f64>,
    diameter: Vec<f64>,
    dof: usize,
}

impl Pool {
    fn new(pool_positions: &[f64], dof: usize, order: Vec<usize>) -> Self {
        let positions: Vec<f64> = order
            .iter()
            .flat_map(|&i| pool_positions[i * dof..(i + 1) * dof].iter().copied())
            .collect();
        let diameter = positions
            .chunks_exact(dof)
            .map(|x| {
                let mut d2 = 0.0_f64;
                for (i, p) in x.chunks_exact(3).enumerate() {
                    for q in x.chunks_exact(3).skip(i + 1) {
                        d2 = d2.max((0..3).map(|a| (p[a] - q[a]).powi(2)).sum());
                    }
                }
                d2.sqrt()
            })
            .collect();
        Self {
            order,
            positions,
            diameter,
            dof,
        }
    }

    fn len(&self) -> usize {
        self.order.len()
    }

    fn config(&self, j: usize) -> &[f64] {
        &self.positions[j * self.dof..(j + 1) * self.dof]
    }
}

/// Nearby opening normals: all within `radius` (chord length) of the unit `center`.
struct Cell {
    center: [f64; 3],
    radius: f64,
}

/// A pool configuration's standing in a cell: `lo <= w_j(a) <= hi` for every normal `a` of
/// the cell, and `span`, the difference of the two nodes that span the width at the
/// centre, so that `|a.span| <= w_j(a)` is a cheap bound (tight near the centre).
#[derive(Clone, Copy)]
struct Candidate {
    j: usize,
    lo: f64,
    hi: f64,
    span: [f64; 3],
}

impl Candidate {
    /// Whether the width along `a` is certainly above `bound` (cheap test).
    #[inline]
    fn above(&self, a: &[f64; 3], bound: f64) -> bool {
        (a[0] * self.span[0] + a[1] * self.span[1] + a[2] * self.span[2]).abs() > bound
    }
}

impl Pool {
    fn candidate(&self, j: usize, cell: &Cell) -> Candidate {
        let x = self.config(j);
        let c = &cell.center;
        let (mut lo, mut hi, mut i_lo, mut i_hi) = (f64::INFINITY, f64::NEG_INFINITY, 0, 0);
        for (i, p) in x.chunks_exact(3).enumerate() {
            let d = c[0] * p[0] + c[1] * p[1] + c[2] * p[2];
            if d < lo {
                (lo, i_lo) = (d, i);
            }
            if d > hi {
                (hi, i_hi) = (d, i);
            }
        }
        let w = hi - lo;
        let reach = self.diameter[j] * cell.radius;
        let slack = BOUND_SLACK * (w + reach);
        let span = [0, 1, 2].map(|a| x[3 * i_hi + a] - x[3 * i_lo + a]);
        Candidate {
            j,
            lo: w - reach - slack,
            hi: w + reach + slack,
            span,
        }
    }
}

/// Openings grouped by normal into the cells of a cube map, about 30 a cell, after
/// flipping each normal into the hemisphere where its largest component is positive (the
/// width is even in the direction). Returns the cells and their opening indices.
fn direction_cells(directions: &[f64]) -> Vec<(Cell, Vec<usize>)> {
    let count = directions.len() / 3;
    let grid = ((count as f64 / 90.0).sqrt().ceil() as usize).clamp(1, 128);
    let flip = |a: [f64; 3]| {
        let f = (0..3).fold(0, |f, i| if a[i].abs() > a[f].abs() { i } else { f });
        (f, if a[f] < 0.0 { a.map(|v| -v) } else { a })
    };
    let bin = |v: f64| (((v + 1.0) * 0.5 * grid as f64) as usize).min(grid - 1);
    let mut groups: std::collections::BTreeMap<(usize, usize, usize), Vec<usize>> =
        Default::default();
    for k in 0..count {
        let (f, a) = flip(direction(directions, k));
        let (u, v) = (a[(f + 1) % 3] / a[f], a[(f + 2) % 3] / a[f]);
        groups.entry((f, bin(u), bin(v))).or_default().push(k);
    }
    groups
        .into_values()
        .map(|openings| {
            let flipped: Vec<[f64; 3]> = openings
                .iter()
                .map(|&k| flip(direction(directions, k)).1)
                .collect();
            let mut sum = [0.0; 3];
            for a in &flipped {
                (0..3).for_each(|i| sum[i] += a[i]);
            }
            let norm = sum.iter().map(|v| v * v).sum::<f64>().sqrt();
            let center = sum.map(|v| v / norm);
            let radius = flipped
                .iter()
                .map(|a| {
                    (0..3)
                        .map(|i| (a[i] - center[i]).powi(2))
                        .sum::<f64>()
                        .sqrt()
                })
                .fold(0.0, f64::max);
            (Cell { center, radius }, openings)
        })
        .collect()
}

/// For every cell of normals, `filter` picks the pool candidates that can still be the
/// answer for some opening in it (judged by the cell's width bounds), and `answer` answers
/// each opening from them. Cells fan out over threads; results come back in opening order,
/// the same for every thread count.
fn over_cells<R, F, A>(directions: &[f64], threads: usize, empty: R, filter: F, answer: A) -> Vec<R>
where
    R: Clone + Send,
    F: Fn(&Cell, &[usize]) -> Vec<Candidate> + Sync,
    A: Fn(&[Candidate], usize) -> R + Sync,
{
    let cells = direction_cells(directions);
    let results = map_batch(
        cells.len(),
        threads,
        || (),
        |_, m| {
            let (cell, openings) = &cells[m];
            let candidates = filter(cell, openings);
            openings
                .iter()
                .map(|&k| (k, answer(&candidates, k)))
                .collect::<Vec<_>>()
        },
    );
    let mut out = vec![empty; directions.len() / 3];
    for (k, r) in results.into_iter().flatten() {
        out[k] = r;
    }
    out
}

fn direction(directions: &[f64], k: usize) -> [f64; 3] {
    [
        directions[3 * k],
        directions[3 * k + 1],
        directions[3 * k + 2],
    ]
}

/// Direct fitting (eq. 10): for every opening `k` (unit normal `directions[3k..3k+3]`, gap
/// `widths[k]`) the usable pool configuration of lowest cost whose width is at most the
/// gap, as `(pool index, its width along the normal)`; `None` when nothing fits. Ties in
/// cost go to the lower index; configurations with a non-finite cost are never chosen.
///
/// The pool is sorted by cost once. Openings are grouped into cells of nearby normals; in
/// a cell every configuration's width lies within bounds `lo_j <= w_j(a) <= hi_j` (its
/// width at the cell centre and the Lipschitz bound of [`Pool`]). A configuration `k` can
/// only be the first fit in cost order if `lo_k < min_{j<k} hi_j` (otherwise an earlier
/// `j` with `w_j(a) <= hi_j <= lo_k <= w_k(a) <= h` fits too) and `lo_k <= h` for some gap
/// `h` of the cell, so each cell keeps just those candidates, and each opening scans them
/// in cost order, skipping those with `lo_k > h` or whose centre-spanning node pair is
/// already wider than `h`, until the first true fit. Exact: every decision is the width
/// itself. The result does not depend on `threads`.
pub fn best_fit(
    pool_positions: &[f64],
    costs: &[f64],
    usable: &[bool],
    directions: &[f64],
    widths: &[f64],
    threads: usize,
) -> Vec<Option<(usize, f64)>> {
    let count = costs.len().min(usable.len());
    if count == 0 || pool_positions.is_empty() {
        return vec![None; widths.len()];
    }
    let dof = pool_positions.len() / count;
    let mut order: Vec<usize> = (0..count)
        .filter(|&i| usable[i] && costs[i].is_finite())
        .collect();
    order.sort_by(|&p, &q| costs[p].total_cmp(&costs[q]).then(p.cmp(&q)));
    let pool = Pool::new(pool_positions, dof, order);
    let filter = |cell: &Cell, openings: &[usize]| {
        let widest = openings
            .iter()
            .map(|&k| widths[k])
            .fold(f64::NEG_INFINITY, f64::max);
        let mut running = f64::INFINITY;
        let mut keep = Vec::new();
        for j in 0..pool.len() {
            let c = pool.candidate(j, cell);
            if c.lo < running && c.lo <= widest {
                keep.push(c);
            }
            running = running.min(c.hi);
        }
        keep
    };
    over_cells(directions, threads, None, filter, |candidates, k| {
        let (a, h) = (direction(directions, k), widths[k]);
        candidates.iter().find_map(|c| {
            if c.lo > h || c.above(&a, h) {
                return None;
            }
            let w = width_up_to(pool.config(c.j), &a, h);
            (w <= h).then_some((pool.order[c.j], w))
        })
    })
}

/// For every unit direction, the smallest width any usable pool configuration reaches
/// along it (NaN when no configuration is usable).
///
/// Exact pruning: directions are grouped into cells as in [`best_fit`]; with a cell's
/// bounds `lo_j <= w_j(a) <= hi_j`, only configurations with `lo_j <= min_i hi_i` can be
/// the narrowest anywhere in it. They are scanned in ascending `lo_j`, stopping once `lo_j`
/// reaches the best width found, and skipping those whose centre-spanning node pair is
/// already wider. (The exact minimum width over all directions is also a lower bound, but a
/// weak one here: on a six-bar pool it still left about half the pool to scan per
/// direction.)
pub fn narrowest_along(
    pool_positions: &[f64],
    usable: &[bool],
    directions: &[f64],
    threads: usize,
) -> Vec<f64> {
    let count = usable.len();
    let order: Vec<usize> = (0..count).filter(|&i| usable[i]).collect();
    if order.is_empty() || pool_positions.is_empty() {
        return vec![f64::NAN; directions.len() / 3];
    }
    let pool = Pool::new(pool_positions, pool_positions.len() / count, order);
    let filter = |cell: &Cell, _: &[usize]| {
        let all: Vec<Candidate> = (0..pool.len()).map(|j| pool.candidate(j, cell)).collect();
        let ceiling = all.iter().map(|c| c.hi).fold(f64::INFINITY, f64::min);
        let mut keep: Vec<Candidate> = all.into_iter().filter(|c| c.lo <= ceiling).collect();
        keep.sort_by(|p, q| p.lo.total_cmp(&q.lo).then(p.j.cmp(&q.j)));
        keep
    };
    over_cells(directions, threads, f64::NAN, filter, |candidates, k| {
        let a = direction(directions, k);
        let mut best = f64::INFINITY;
        for c in candidates {
            if c.lo >= best {
                break;
            }
            if !c.above(&a, best) {
                best = best.min(width_up_to(pool.config(c.j), &a, best));
            }
        }
        best
    })
}

/// The smallest translation `t` (Euclidean norm) that puts every node of `x` inside the
/// polytope `{y : A y <= b}` with the orientation kept (eq. 8); `Ok(None)` when no
/// translation does (the configuration does not fit). `a` holds `r` rows of 3, `b` `r`
/// values.
///
/// Every node fits iff `A t <= c` with `c_i = b_i - max_k A_i.r_k`, so `t` is the
/// projection of the origin onto that polyhedron, a strictly convex QP in three variables.
/// It is solved exactly by enumeration rather than by an iterative solver (such as
/// Clarabel): by the KKT conditions the optimum is `t = -A_S^T lambda` with `A_S t = c_S`
/// for some set `S` of active rows, which can be taken linearly independent, so `|S| <= 3`
/// and `t` is the minimum-norm point of the affine set `{A_S t = c_S}`. The answer is thus
/// the shortest feasible point among those `1 + r + C(r,2) + C(r,3)` projections (each
/// feasible candidate is a feasible point, so none is shorter than the optimum), and the
/// problem is infeasible iff none is feasible. This is exact up to rounding, needs no
/// dependency, has no iteration tolerance, and the `O(r^4)` cost is nothing for the few
/// faces of an opening or a box. Feasibility is tested on unit-normalised rows with a
/// tolerance of `1e-12` times the problem's length scale.
pub fn fit_polytope(x: &[f64], a: &[f64], b: &[f64]) -> Result<Option<[f64; 3]>> {
    let n = check_len("positions", x, 3, "3 coordinates per node")?;
    if n == 0 {
        return Err(InputError::new("positions", "needs at least one node"));
    }
    check_finite("positions", x)?;
    let r = check_len("A", a, 3, "3 columns per face")?;
    check_finite("A", a)?;
    check_finite("b", b)?;
    if b.len() != r {
        return Err(InputError::new(
            "b",
            format!("has {} entries for the {r} rows of A", b.len()),
        ));
    }
    // Unit rows and the matching right-hand sides c_i = b_i - max_k A_i.r_k.
    let mut rows: Vec<([f64; 3], f64)> = Vec::with_capacity(r);
    let mut length = x.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    for i in 0..r {
        let row = &a[3 * i..3 * i + 3];
        let norm = row.iter().map(|v| v * v).sum::<f64>().sqrt();
        let reach = x
            .chunks_exact(3)
            .map(|p| row[0] * p[0] + row[1] * p[1] + row[2] * p[2])
            .fold(f64::NEG_INFINITY, f64::max);
        let c = b[i] - reach;
        if norm == 0.0 {
            if b[i] < 0.0 {
                return Ok(None); // 0 <= b_i fails for every translation
            }
            continue;
        }
        let unit = [row[0] / norm, row[1] / norm, row[2] / norm];
        length = length.max((c / norm).abs());
        rows.push((unit, c / norm));
    }
    let tol = 1e-12 * length.max(1e-300);
    let feasible = |t: &[f64; 3]| {
        rows.iter()
            .all(|(u, c)| u[0] * t[0] + u[1] * t[1] + u[2] * t[2] <= c + tol)
    };
    let mut best: Option<([f64; 3], f64)> = None;
    let mut offer = |t: [f64; 3]| {
        let t = t.map(|v| v + 0.0); // no negative zeros
        let norm2 = t[0] * t[0] + t[1] * t[1] + t[2] * t[2];
        if norm2.is_finite() && best.is_none_or(|(_, b)| norm2 < b) && feasible(&t) {
            best = Some((t, norm2));
        }
    };
    offer([0.0; 3]);
    let m = rows.len();
    for i in 0..m {
        offer(project(&[rows[i]]));
        for j in i + 1..m {
            if let Some(t) = project_checked(&[rows[i], rows[j]]) {
                offer(t);
            }
            for k in j + 1..m {
                if let Some(t) = project_checked(&[rows[i], rows[j], rows[k]]) {
                    offer(t);
                }
            }
        }
    }
    Ok(best.map(|(t, _)| t))
}

/// Minimum-norm point of `{t : u.t = c}` for one unit row.
fn project(rows: &[([f64; 3], f64)]) -> [f64; 3] {
    let (u, c) = rows[0];
    [u[0] * c, u[1] * c, u[2] * c]
}

/// Minimum-norm point `A_S^T (A_S A_S^T)^{-1} c_S` of `{t : A_S t = c_S}` for 2 or 3 unit
/// rows; `None` when the rows are (nearly) linearly dependent.
fn project_checked(rows: &[([f64; 3], f64)]) -> Option<[f64; 3]> {
    let s = rows.len();
    let mut gram = nalgebra::DMatrix::<f64>::zeros(s, s);
    let mut c = nalgebra::DVector::<f64>::zeros(s);
    for p in 0..s {
        c[p] = rows[p].1;
        for q in 0..s {
            let (u, v) = (rows[p].0, rows[q].0);
            gram[(p, q)] = u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
        }
    }
    // Unit rows: the Gram determinant is the squared volume they span.
    if gram.determinant().is_nan() || gram.determinant() <= 1e-20 {
        return None;
    }
    let mu = gram.lu().solve(&c)?;
    let mut t = [0.0; 3];
    for p in 0..s {
        (0..3).for_each(|a| t[a] += rows[p].0[a] * mu[p]);
    }
    Some(t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::unit_direction;

    /// A small deterministic generator (splitmix64) for test data.
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        }
        fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
            lo + (hi - lo) * self.next()
        }
    }

    fn random_pool(rng: &mut Rng, count: usize, n: usize) -> Vec<f64> {
        (0..count * 3 * n).map(|_| rng.uniform(-0.5, 0.5)).collect()
    }

    fn random_directions(rng: &mut Rng, count: usize) -> Vec<f64> {
        (0..count)
            .flat_map(|_| {
                let v = [
                    rng.uniform(-1.0, 1.0),
                    rng.uniform(-1.0, 1.0),
                    rng.uniform(-1.0, 1.0),
                ];
                unit_direction("d", &v).unwrap()
            })
            .collect()
    }

    #[test]
    fn criterion_parses_and_rejects() {
        assert_eq!("shape".parse::<Criterion>().unwrap(), Criterion::Shape);
        assert_eq!(
            "rest_lengths".parse::<Criterion>().unwrap(),
            Criterion::RestLengths
        );
        assert_eq!(
            "energy".parse::<Criterion>().unwrap_err().argument,
            "criterion"
        );
    }

    #[test]
    fn costs_measure_distance_to_nominal() {
        let s = crate::six_bar();
        let mut rest = s.rest_lengths();
        let nominal = rest.clone();
        rest[0] += 0.03;
        rest[5] -= 0.04;
        // A rod is not actuated: changing it does not count under rest_lengths.
        rest[27] += 1.0;
        let pool_rest: Vec<f64> = nominal.iter().chain(&rest).copied().collect();
        let mut moved = s.nominal_positions().to_vec();
        moved[0] += 0.3;
        moved[4] -= 0.4;
        let pool_x: Vec<f64> = s
            .nominal_positions()
            .iter()
            .chain(&moved)
            .copied()
            .collect();
        let rl = criterion_costs(&s, &pool_rest, &pool_x, Criterion::RestLengths);
        assert!(rl[0].abs() < 1e-15 && (rl[1] - 0.05).abs() < 1e-12);
        let sh = criterion_costs(&s, &pool_rest, &pool_x, Criterion::Shape);
        assert!(sh[0].abs() < 1e-15 && (sh[1] - 0.5).abs() < 1e-12);
    }

    #[test]
    fn best_fit_matches_brute_force_for_every_thread_count() {
        let mut rng = Rng(7);
        let (count, n, k) = (60, 7, 1500); // enough openings for cells of several sizes
        let pool = random_pool(&mut rng, count, n);
        let mut costs: Vec<f64> = (0..count).map(|_| rng.uniform(0.0, 1.0)).collect();
        costs[3] = costs[10]; // a tie: the lower index must win
        costs[11] = f64::NAN; // never chosen
        let usable: Vec<bool> = (0..count).map(|i| i % 7 != 2).collect();
        let dirs = random_directions(&mut rng, k);
        let widths: Vec<f64> = (0..k).map(|_| rng.uniform(0.3, 1.2)).collect();
        let dof = 3 * n;
        let brute: Vec<Option<(usize, f64)>> = (0..k)
            .map(|o| {
                let a = direction(&dirs, o);
                (0..count)
                    .filter(|&i| usable[i] && costs[i].is_finite())
                    .filter(|&i| fits(&pool[i * dof..(i + 1) * dof], &a, widths[o]))
                    .min_by(|&p, &q| costs[p].total_cmp(&costs[q]).then(p.cmp(&q)))
                    .map(|i| (i, width(&pool[i * dof..(i + 1) * dof], &a)))
            })
            .collect();
        let fitted = brute.iter().filter(|b| b.is_some()).count();
        assert!(
            fitted > 10 && fitted < k,
            "the data must mix fits and misses"
        );
        for threads in [1, 2, 5] {
            assert_eq!(
                best_fit(&pool, &costs, &usable, &dirs, &widths, threads),
                brute
            );
        }
        // A configuration's own width along a direction fits an opening of that gap.
        let a = direction(&dirs, 0);
        let own = width(&pool[..dof], &a);
        let got = best_fit(&pool[..dof], &[0.0], &[true], &dirs[..3], &[own], 1);
        assert_eq!(got, vec![Some((0, own))]);
    }

    #[test]
    fn narrowest_along_matches_brute_force() {
        let mut rng = Rng(11);
        let (count, n, k) = (50, 8, 1500);
        let pool = random_pool(&mut rng, count, n);
        let usable: Vec<bool> = (0..count).map(|i| i % 5 != 0).collect();
        let dirs = random_directions(&mut rng, k);
        let dof = 3 * n;
        let got = narrowest_along(&pool, &usable, &dirs, 2);
        for (o, g) in got.iter().enumerate() {
            let a = direction(&dirs, o);
            let brute = (0..count)
                .filter(|&i| usable[i])
                .map(|i| width(&pool[i * dof..(i + 1) * dof], &a))
                .fold(f64::INFINITY, f64::min);
            assert_eq!(*g, brute);
        }
        assert!(narrowest_along(&pool, &vec![false; count], &dirs, 1)[0].is_nan());
    }

    fn box_rows() -> (Vec<f64>, Vec<f64>) {
        // The box [-1, 1] x [-2, 2] x [0, 3].
        let a = vec![
            1.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0,
            -1.0,
        ];
        (a, vec![1.0, 1.0, 2.0, 2.0, 3.0, 0.0])
    }

    #[test]
    fn polytope_fit_in_a_box() {
        let (a, b) = box_rows();
        // Already inside: no translation.
        let inside = [0.0, 0.0, 1.0, 0.5, 1.0, 2.0];
        assert_eq!(fit_polytope(&inside, &a, &b).unwrap(), Some([0.0; 3]));
        // Two points sticking out along +x and -z: the shortest move is (-0.5, 0, +0.25).
        let out = [1.5, 0.0, 1.0, 0.0, 0.0, -0.25];
        let t = fit_polytope(&out, &a, &b).unwrap().unwrap();
        for (got, want) in t.iter().zip([-0.5, 0.0, 0.25]) {
            assert!((got - want).abs() < 1e-12, "{t:?}");
        }
        // Wider than the box along x: no translation fits.
        let wide = [-1.2, 0.0, 1.0, 1.2, 0.0, 1.0];
        assert_eq!(fit_polytope(&wide, &a, &b).unwrap(), None);
    }

    #[test]
    fn polytope_fit_projects_onto_a_wedge_edge() {
        // Half-spaces x + y <= -1 and x - y <= -1: the nearest point to the origin is the
        // wedge's edge at (-1, 0, z), so a node at the origin moves by (-1, 0, 0).
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let a = [s, s, 0.0, s, -s, 0.0];
        let b = [-s, -s];
        let t = fit_polytope(&[0.0, 0.0, 5.0], &a, &b).unwrap().unwrap();
        assert!((t[0] + 1.0).abs() < 1e-12 && t[1].abs() < 1e-12 && t[2].abs() < 1e-12);
        // A single slab face: the projection is along its normal.
        let t = fit_polytope(&[0.0, 0.0, 0.0, 0.0, 0.0, 2.0], &[0.0, 0.0, 2.0], &[2.0])
            .unwrap()
            .unwrap();
        assert!((t[2] + 1.0).abs() < 1e-12);
        // Contradictory parallel faces: infeasible.
        assert_eq!(
            fit_polytope(&[0.0; 3], &[1.0, 0.0, 0.0, -1.0, 0.0, 0.0], &[-1.0, -1.0]).unwrap(),
            None
        );
    }

    #[test]
    fn polytope_fit_is_optimal_against_sampling() {
        // Random polytopes containing a ball: the answer is feasible and no sampled
        // feasible translation is shorter.
        let mut rng = Rng(5);
        for _ in 0..20 {
            let r = 8;
            let dirs = random_directions(&mut rng, r);
            let b: Vec<f64> = (0..r).map(|_| rng.uniform(0.8, 1.5)).collect();
            let x: Vec<f64> = (0..12).map(|_| rng.uniform(-0.2, 0.5) + 0.7).collect();
            let t = fit_polytope(&x, &dirs, &b).unwrap().unwrap();
            let reach = |t: &[f64; 3]| {
                (0..r)
                    .map(|i| {
                        let u = direction(&dirs, i);
                        x.chunks_exact(3)
                            .map(|p| (0..3).map(|a| u[a] * (p[a] + t[a])).sum::<f64>())
                            .fold(f64::NEG_INFINITY, f64::max)
                            - b[i]
                    })
                    .fold(f64::NEG_INFINITY, f64::max)
            };
            assert!(reach(&t) < 1e-12);
            let norm = (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt();
            for _ in 0..2000 {
                let s = [
                    rng.uniform(-1.5, 1.5),
                    rng.uniform(-1.5, 1.5),
                    rng.uniform(-1.5, 1.5),
                ];
                if reach(&s) <= 0.0 {
                    assert!((s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt() >= norm - 1e-12);
                }
            }
        }
    }

    #[test]
    fn polytope_fit_rejects_bad_input() {
        let (a, b) = box_rows();
        assert_eq!(
            fit_polytope(&[0.0; 4], &a, &b).unwrap_err().argument,
            "positions"
        );
        assert_eq!(
            fit_polytope(&[f64::NAN, 0.0, 0.0], &a, &b)
                .unwrap_err()
                .argument,
            "positions"
        );
        assert_eq!(
            fit_polytope(&[0.0; 3], &a[..5], &b).unwrap_err().argument,
            "A"
        );
        assert_eq!(
            fit_polytope(&[0.0; 3], &a, &b[..5]).unwrap_err().argument,
            "b"
        );
        assert_eq!(
            fit_polytope(&[0.0; 3], &a, &[f64::INFINITY; 6])
                .unwrap_err()
                .argument,
            "b"
        );
    }
}
