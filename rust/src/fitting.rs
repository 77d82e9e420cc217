//! Fitting configurations to openings: the fit test, the best-fit search over a pool
//! (direct fitting, eq. 10), the narrowest width a pool reaches along a direction, and the
//! smallest translation that places a configuration inside a convex polytope (eq. 8).
//!
//! Pools are flat: `N * 3n` positions (body frame), `N` costs and usable flags; directions
//! are `K * 3` unit vectors and widths `K` gaps.

use crate::batch::map_batch;
use crate::error::{check_finite, check_len, InputError, Result};
use crate::geometry::{min_width_opening, width, width_up_to};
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

impl Criterion {
    /// `"rest_lengths"` or `"shape"`; anything else is an error naming `criterion`.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "rest_lengths" => Ok(Self::RestLengths),
            "shape" => Ok(Self::Shape),
            other => Err(InputError::new(
                "criterion",
                format!("must be 'rest_lengths' or 'shape', got {other:?}"),
            )),
        }
    }
}

impl std::str::FromStr for Criterion {
    type Err = InputError;
    fn from_str(s: &str) -> Result<Self> {
        Self::parse(s)
    }
}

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

/// Relative slack when an exact minimum width (computed along other directions) is used as
/// a bound for a width computed directly: rounding must never prune a true answer.
const BOUND_SLACK: f64 = 1e-9;

/// A copy of the chosen pool configurations, contiguous in scan order, with their exact
/// minimum widths.
struct Scan {
    order: Vec<usize>,
    positions: Vec<f64>,
    min_width: Vec<f64>,
    dof: usize,
}

impl Scan {
    fn new(pool_positions: &[f64], dof: usize, order: Vec<usize>, threads: usize) -> Self {
        let positions: Vec<f64> = order
            .iter()
            .flat_map(|&i| pool_positions[i * dof..(i + 1) * dof].iter().copied())
            .collect();
        let min_width = map_batch(
            order.len(),
            threads,
            || (),
            |_, j| min_width_opening(&positions[j * dof..(j + 1) * dof]).1,
        );
        Self {
            order,
            positions,
            min_width,
            dof,
        }
    }

    fn config(&self, j: usize) -> &[f64] {
        &self.positions[j * self.dof..(j + 1) * self.dof]
    }

    /// `min_width[j]` lowered by the slack: a bound that rounding cannot push above a width.
    fn bound(&self, j: usize) -> f64 {
        self.min_width[j] * (1.0 - BOUND_SLACK)
    }

    /// Reorders the scan by ascending minimum width (ties by pool index).
    fn by_min_width(self) -> Self {
        let mut perm: Vec<usize> = (0..self.order.len()).collect();
        perm.sort_by(|&p, &q| {
            self.min_width[p]
                .total_cmp(&self.min_width[q])
                .then(self.order[p].cmp(&self.order[q]))
        });
        let dof = self.dof;
        Self {
            order: perm.iter().map(|&p| self.order[p]).collect(),
            positions: perm
                .iter()
                .flat_map(|&p| self.config(p).iter().copied())
                .collect(),
            min_width: perm.iter().map(|&p| self.min_width[p]).collect(),
            dof,
        }
    }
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
/// The pool is sorted by cost once; each opening scans it in that order and stops at the
/// first fit. A configuration whose exact minimum width exceeds the gap cannot fit along
/// any direction and is skipped without touching its positions, and a gap below every
/// minimum width returns `None` at once. The result does not depend on `threads`.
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
    let scan = Scan::new(pool_positions, dof, order, threads);
    let floor = (0..scan.order.len())
        .map(|j| scan.bound(j))
        .fold(f64::INFINITY, f64::min);
    map_batch(
        widths.len(),
        threads,
        || (),
        |_, k| {
            let (a, h) = (direction(directions, k), widths[k]);
            if h.is_nan() || h < floor {
                return None;
            }
            (0..scan.order.len()).find_map(|j| {
                if scan.bound(j) > h {
                    return None;
                }
                let w = width_up_to(scan.config(j), &a, h);
                (w <= h).then_some((scan.order[j], w))
            })
        },
    )
}

/// For every unit direction, the smallest width any usable pool configuration reaches
/// along it (NaN when no configuration is usable).
///
/// Exact pruning: a configuration's exact minimum width is a lower bound of its width along
/// every direction, so the configurations are scanned in ascending order of minimum width
/// (computed once per call) and the scan stops once that bound reaches the best width
/// found.
pub fn narrowest_along(
    pool_positions: &[f64],
    usable: &[bool],
    directions: &[f64],
    threads: usize,
) -> Vec<f64> {
    let count = usable.len();
    let k_count = directions.len() / 3;
    if count == 0 || pool_positions.is_empty() {
        return vec![f64::NAN; k_count];
    }
    let dof = pool_positions.len() / count;
    let order: Vec<usize> = (0..count).filter(|&i| usable[i]).collect();
    if order.is_empty() {
        return vec![f64::NAN; k_count];
    }
    let scan = Scan::new(pool_positions, dof, order, threads).by_min_width();
    map_batch(
        k_count,
        threads,
        || (),
        |_, k| {
            let a = direction(directions, k);
            let mut best = f64::INFINITY;
            for j in 0..scan.order.len() {
                if scan.bound(j) >= best {
                    break;
                }
                best = best.min(width_up_to(scan.config(j), &a, best));
            }
            best
        },
    )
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
        assert_eq!(Criterion::parse("shape").unwrap(), Criterion::Shape);
        assert_eq!(
            "rest_lengths".parse::<Criterion>().unwrap(),
            Criterion::RestLengths
        );
        assert_eq!(
            Criterion::parse("energy").unwrap_err().argument,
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
        let (count, n, k) = (60, 7, 80);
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
        let (count, n, k) = (50, 8, 40);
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
