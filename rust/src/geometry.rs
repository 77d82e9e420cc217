//! Opening geometry and the canonical body frame. Positions are flat `3n` slices.
//!
//! An opening is the slab between two parallel planes with unit normal `a` and gap `h`;
//! a configuration's width along `a` is `max_k a.r_k - min_k a.r_k` (eq. 9).

use crate::error::{check_finite, InputError, Result};
use nalgebra::{Matrix3, SymmetricEigen, Vector3};

/// Moves the centroid of `x` to the origin.
pub fn center(x: &mut [f64]) {
    let n = (x.len() / 3) as f64;
    for a in 0..3 {
        let mean = x.iter().skip(a).step_by(3).sum::<f64>() / n;
        x.iter_mut().skip(a).step_by(3).for_each(|v| *v -= mean);
    }
}

/// The rotation `R` minimising `sum |R p_k - q_k|^2` for centred `p` and `q` (Kabsch).
pub fn kabsch_rotation(p: &[f64], q: &[f64]) -> Matrix3<f64> {
    let mut cov = Matrix3::zeros();
    for (pk, qk) in p.chunks_exact(3).zip(q.chunks_exact(3)) {
        cov += Vector3::new(qk[0], qk[1], qk[2]) * Vector3::new(pk[0], pk[1], pk[2]).transpose();
    }
    let svd = cov.svd(true, true);
    let (u, v_t) = match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => (u, v_t),
        _ => return Matrix3::identity(),
    };
    // Flip the weakest axis if needed so that R is a proper rotation.
    let d = (u * v_t).determinant().signum();
    u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * v_t
}

/// Centres `x` and rotates it onto the centred `reference` (the body frame).
pub fn to_body_frame(x: &mut [f64], reference: &[f64]) {
    center(x);
    let r = kabsch_rotation(x, reference);
    for p in x.chunks_exact_mut(3) {
        let v = r * Vector3::new(p[0], p[1], p[2]);
        p.copy_from_slice(v.as_slice());
    }
}

/// `a` scaled to unit length; a wrong length, non-finite values or the zero vector is an
/// error naming `argument`.
pub fn unit_direction(argument: &str, a: &[f64]) -> Result<[f64; 3]> {
    if a.len() != 3 {
        return Err(InputError::new(
            argument,
            format!("a direction needs 3 components, got {}", a.len()),
        ));
    }
    check_finite(argument, a)?;
    // Scale by the largest entry first so that the norm neither overflows nor underflows.
    let scale = a.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    if scale == 0.0 {
        return Err(InputError::new(
            argument,
            "is the zero vector (a direction must be nonzero)",
        ));
    }
    let b = [a[0] / scale, a[1] / scale, a[2] / scale];
    let norm = dot(&b, &b).sqrt();
    Ok([b[0] / norm, b[1] / norm, b[2] / norm])
}

/// Every row of a flat `K * 3` buffer scaled to unit length (see [`unit_direction`]); the
/// error names `argument` and the offending row.
pub fn unit_directions(argument: &str, directions: &[f64]) -> Result<Vec<f64>> {
    crate::error::check_len(argument, directions, 3, "3 components per direction")?;
    let mut out = Vec::with_capacity(directions.len());
    for (k, d) in directions.chunks_exact(3).enumerate() {
        let a = unit_direction(argument, d)
            .map_err(|e| InputError::new(argument, format!("direction {k}: {}", e.problem)))?;
        out.extend(a);
    }
    Ok(out)
}

#[inline]
fn dot(a: &[f64; 3], p: &[f64]) -> f64 {
    a[0] * p[0] + a[1] * p[1] + a[2] * p[2]
}

#[inline]
fn sub(p: &[f64], q: &[f64]) -> [f64; 3] {
    [p[0] - q[0], p[1] - q[1], p[2] - q[2]]
}

#[inline]
fn cross(u: &[f64; 3], v: &[f64; 3]) -> [f64; 3] {
    [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ]
}

/// Width of the configuration `x` along the unit direction `a` (eq. 9):
/// `max_k a.r_k - min_k a.r_k`; zero for an empty configuration.
pub fn width(x: &[f64], a: &[f64; 3]) -> f64 {
    if x.len() < 3 {
        return 0.0;
    }
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in x.chunks_exact(3) {
        let d = dot(a, p);
        lo = lo.min(d);
        hi = hi.max(d);
    }
    hi - lo
}

/// The width along `a` if it is at most `bound`; otherwise some value above `bound` (the
/// scan stops as soon as the running width passes it).
#[inline]
pub(crate) fn width_up_to(x: &[f64], a: &[f64; 3], bound: f64) -> f64 {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in x.chunks_exact(3) {
        let d = dot(a, p);
        lo = lo.min(d);
        hi = hi.max(d);
        if hi - lo > bound {
            return hi - lo;
        }
    }
    hi - lo
}

/// `a` with its sign fixed so that its first clearly nonzero component is positive, which
/// makes an opening's normal (defined only up to sign) deterministic.
pub fn canonical_sign(a: [f64; 3]) -> [f64; 3] {
    let first = a.iter().copied().find(|v| v.abs() > 1e-12).unwrap_or(0.0);
    if first < 0.0 {
        [-a[0], -a[1], -a[2]]
    } else {
        a
    }
}

/// The SVD opening (eq. 11): the direction of least spread of the centred positions (the
/// right singular vector of the smallest singular value, i.e. the eigenvector of the
/// smallest eigenvalue of the 3x3 scatter matrix), sign-canonical, and the width along it.
pub fn svd_opening(x: &[f64]) -> ([f64; 3], f64) {
    let n = (x.len() / 3).max(1) as f64;
    let mut mean = [0.0; 3];
    for p in x.chunks_exact(3) {
        (0..3).for_each(|i| mean[i] += p[i] / n);
    }
    let mut scatter = Matrix3::zeros();
    for p in x.chunks_exact(3) {
        let d = Vector3::new(p[0] - mean[0], p[1] - mean[1], p[2] - mean[2]);
        scatter += d * d.transpose();
    }
    let eig = SymmetricEigen::new(scatter);
    let k = eig.eigenvalues.imin();
    let v = eig.eigenvectors.column(k);
    let norm = v.norm();
    let a = if norm > 0.0 && norm.is_finite() {
        canonical_sign([v[0] / norm, v[1] / norm, v[2] / norm])
    } else {
        [0.0, 0.0, 1.0]
    };
    (a, width(x, &a))
}

/// The exact minimum width over all directions and a direction attaining it
/// (sign-canonical).
///
/// Exactness. The width along a unit `a` is `h(a) + h(-a) = h_D(a)`, the support function
/// of the difference body `D = P + (-P)` of the convex hull `P` of the nodes. `D` is a
/// polytope symmetric about the origin, `D = {y : n_F.y <= h_F}` over its facets `F` with
/// unit normals `n_F`. The ball of radius `min_F h_F` lies in `D`, so `h_D(a) >= min_F h_F`
/// for every unit `a`, and `h_D(n_F) = h_F`: the minimum width is `min_F width(n_F)`,
/// attained at a facet normal of `D`. A facet of a Minkowski sum is the sum of faces of
/// the summands with the same outer normal, so its normal is a facet normal of `P` (or of
/// `-P`, the same lines), or is perpendicular to an edge of `P` and an edge of `-P` (whose
/// edges are those of `P`): the cross product of two edge directions of `P`. The
/// candidates below contain every such normal:
/// - the normals of all node triples with every node on one side of their plane (within
///   a tolerance that only admits extra candidates): every facet of `P` is spanned by a
///   non-collinear triple of its vertices, which passes this test;
/// - the cross products of all pairs of node pairs taken from those triples: every edge
///   of `P` lies in a facet of `P` and so appears as a pair of some passing triple.
///
/// Every candidate is a real direction, so its width is at least the minimum; the
/// minimum over a set of candidates that contains every facet normal of `D` is therefore
/// exactly the minimum width. If `D` is flat (coplanar nodes) the width is zero along the
/// plane's normal, a triple normal; if the nodes are collinear the SVD direction (always
/// a candidate) is perpendicular to their line and also gives zero.
///
/// Cost: `O(n^4)` in the worst case (`C(n,3) n` for the triple test plus the edge pairs),
/// each edge-pair candidate first pruned by the cheap bound `width(c) >= |c.(r_k - r_i)|`
/// (the width spans any two nodes) against the best width so far, which starts at the
/// SVD width. Twelve nodes take a few microseconds.
pub fn min_width_opening(x: &[f64]) -> ([f64; 3], f64) {
    let (mut best_a, mut best) = svd_opening(x);
    let n = x.len() / 3;
    if n < 3 || best == 0.0 {
        return (best_a, best);
    }
    let node = |i: usize| &x[3 * i..3 * i + 3];
    // Length scale for the tolerances: the bounding-box diagonal.
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for p in x.chunks_exact(3) {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let scale = sub(&hi, &lo);
    let scale = dot(&scale, &scale).sqrt();
    let mut edge = vec![false; n * n];
    for i in 0..n {
        for j in i + 1..n {
            let u = sub(node(j), node(i));
            for k in j + 1..n {
                let c = cross(&u, &sub(node(k), node(i)));
                let norm = dot(&c, &c).sqrt();
                if norm.is_nan() || norm <= 1e-14 * scale * scale {
                    continue; // collinear triple: no plane
                }
                let a = [c[0] / norm, c[1] / norm, c[2] / norm];
                // Rounding in a sliver triangle's normal grows like scale^2 / |c|.
                let tol = scale * (1e-9 + 1e-13 * scale * scale / norm);
                let base = dot(&a, node(i));
                let (mut below, mut above) = (0.0_f64, 0.0_f64);
                for p in x.chunks_exact(3) {
                    let s = dot(&a, p) - base;
                    below = below.min(s);
                    above = above.max(s);
                }
                if below < -tol && above > tol {
                    continue; // nodes on both sides: not a hull face
                }
                for (p, q) in [(i, j), (i, k), (j, k)] {
                    edge[p * n + q] = true;
                }
                if above - below < best {
                    best = above - below;
                    best_a = a;
                }
            }
        }
    }
    let edges: Vec<(usize, usize)> = (0..n * n)
        .filter(|&e| edge[e])
        .map(|e| (e / n, e % n))
        .collect();
    for (e, &(i, j)) in edges.iter().enumerate() {
        let u = sub(node(j), node(i));
        for &(k, l) in &edges[e + 1..] {
            if k == i || k == j || l == i || l == j {
                continue; // a shared node: the plane of a triple, handled above
            }
            let c = cross(&u, &sub(node(l), node(k)));
            let c2 = dot(&c, &c);
            if c2.is_nan() || c2 <= 1e-28 * scale.powi(4) {
                continue; // parallel edges span no facet of D
            }
            let span = dot(&c, &sub(node(k), node(i)));
            if span * span >= best * best * c2 {
                continue; // width(c) >= |c.(r_k - r_i)| / |c| >= best
            }
            let norm = c2.sqrt();
            let a = [c[0] / norm, c[1] / norm, c[2] / norm];
            let w = width_up_to(x, &a, best);
            if w < best {
                best = w;
                best_a = a;
            }
        }
    }
    (canonical_sign(best_a), best)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn body_frame_undoes_a_rigid_motion() {
        let reference: Vec<f64> = vec![
            1.0, 0.0, 0.0, -1.0, 0.2, 0.0, 0.0, 1.0, -0.3, 0.0, -1.2, 0.3,
        ];
        let mut reference_c = reference.clone();
        center(&mut reference_c);
        let rot = nalgebra::Rotation3::from_euler_angles(0.4, -1.1, 2.0);
        let mut moved: Vec<f64> = reference_c
            .chunks_exact(3)
            .flat_map(|p| {
                let v = rot * Vector3::new(p[0], p[1], p[2]) + Vector3::new(3.0, -2.0, 1.0);
                [v.x, v.y, v.z]
            })
            .collect();
        to_body_frame(&mut moved, &reference_c);
        for (a, b) in moved.iter().zip(&reference_c) {
            assert!((a - b).abs() < 1e-12);
        }
    }

    /// A small deterministic generator (splitmix64) for test data.
    struct Rng(u64);
    impl Rng {
        fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            lo + (hi - lo) * (((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64)
        }
    }

    fn random_points(rng: &mut Rng, n: usize) -> Vec<f64> {
        (0..3 * n).map(|_| rng.uniform(-1.0, 1.0)).collect()
    }

    fn rotate(x: &[f64], rot: &nalgebra::Rotation3<f64>) -> Vec<f64> {
        x.chunks_exact(3)
            .flat_map(|p| {
                let v = rot * Vector3::new(p[0], p[1], p[2]);
                [v.x, v.y, v.z]
            })
            .collect()
    }

    fn from_angles(theta: f64, phi: f64) -> [f64; 3] {
        [
            theta.sin() * phi.cos(),
            theta.sin() * phi.sin(),
            theta.cos(),
        ]
    }

    /// Minimum width over a dense Fibonacci sampling of the sphere, then the best of pattern
    /// searches in (theta, phi) (32 search directions, shrinking steps) started from the
    /// 40 best samples, since the width has several local minima.
    fn sampled_and_refined(x: &[f64]) -> (f64, f64) {
        let count = 20_000;
        let golden = std::f64::consts::PI * (3.0 - 5.0_f64.sqrt());
        let mut samples: Vec<(f64, (f64, f64))> = (0..count)
            .map(|i| {
                let z = 1.0 - (i as f64 + 0.5) / count as f64; // upper hemisphere suffices
                let (theta, phi) = (z.acos(), golden * i as f64);
                (width(x, &from_angles(theta, phi)), (theta, phi))
            })
            .collect();
        samples.sort_by(|p, q| p.0.total_cmp(&q.0));
        // Zooming grid: a 21 x 21 grid around the best point, shrunk 4-fold per level.
        let refine = |(mut best, mut at): (f64, (f64, f64))| {
            let mut step = 2e-3;
            while step > 1e-13 {
                let centre = at;
                for i in -10..=10 {
                    for j in -10..=10 {
                        let cand = (centre.0 + step * i as f64, centre.1 + step * j as f64);
                        let w = width(x, &from_angles(cand.0, cand.1));
                        if w < best {
                            (best, at) = (w, cand);
                        }
                    }
                }
                step *= 0.25;
            }
            best
        };
        let refined = samples[..40]
            .iter()
            .map(|&s| refine(s))
            .fold(f64::INFINITY, f64::min);
        (samples[0].0, refined)
    }

    #[test]
    fn unit_direction_normalises_and_names_bad_input() {
        let a = unit_direction("direction", &[0.0, 3.0, -4.0]).unwrap();
        assert_eq!(a, [0.0, 0.6, -0.8]);
        let tiny = unit_direction("d", &[1e-310, 0.0, 0.0]).unwrap();
        assert_eq!(tiny, [1.0, 0.0, 0.0]);
        let huge = unit_direction("d", &[1e308, 1e308, 0.0]).unwrap();
        assert!((huge[0] - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-15);
        for bad in [&[0.0, 0.0, 0.0][..], &[1.0, f64::NAN, 0.0], &[1.0, 2.0]] {
            assert_eq!(
                unit_direction("direction", bad).unwrap_err().argument,
                "direction"
            );
        }
    }

    #[test]
    fn width_is_translation_invariant_and_rotation_covariant() {
        let mut rng = Rng(1);
        let x = random_points(&mut rng, 9);
        let a = unit_direction("a", &[0.3, -0.2, 0.9]).unwrap();
        let shifted: Vec<f64> = x
            .iter()
            .enumerate()
            .map(|(i, v)| v + [2.0, -1.0, 0.5][i % 3])
            .collect();
        assert!((width(&shifted, &a) - width(&x, &a)).abs() < 1e-12);
        let rot = nalgebra::Rotation3::from_euler_angles(0.3, 1.2, -0.7);
        let ra = rot * Vector3::new(a[0], a[1], a[2]);
        let rx = rotate(&x, &rot);
        assert!((width(&rx, &[ra.x, ra.y, ra.z]) - width(&x, &a)).abs() < 1e-12);
        // Width is the spread of the projections: check one by hand.
        let line = [0.0, 0.0, 0.0, 1.0, 2.0, 3.0, -1.0, 0.0, 0.5];
        assert_eq!(width(&line, &[0.0, 0.0, 1.0]), 3.0);
        // And the exact minimum moves with the points.
        let (da, wa) = min_width_opening(&x);
        let (db, wb) = min_width_opening(&rx);
        assert!((wa - wb).abs() < 1e-12);
        let rda = rot * Vector3::new(da[0], da[1], da[2]);
        assert!((rda.dot(&Vector3::new(db[0], db[1], db[2])).abs() - 1.0).abs() < 1e-9);
        assert!((min_width_opening(&shifted).1 - wa).abs() < 1e-12);
    }

    #[test]
    fn exact_minimum_of_known_shapes() {
        let cube: Vec<f64> = (0..8)
            .flat_map(|c| [(c & 1) as f64, ((c >> 1) & 1) as f64, ((c >> 2) & 1) as f64])
            .collect();
        let (a, w) = min_width_opening(&cube);
        assert!((w - 1.0).abs() < 1e-12);
        assert!((width(&cube, &a) - w).abs() < 1e-15);
        // Regular tetrahedron of edge 1 (alternate cube corners scaled by 1/sqrt 2): its
        // minimum width is the distance between opposite edges, 1/sqrt 2.
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let tet = [0.0, 0.0, 0.0, s, s, 0.0, s, 0.0, s, 0.0, s, s];
        let rot = nalgebra::Rotation3::from_euler_angles(0.2, -0.4, 1.1);
        let (a, w) = min_width_opening(&rotate(&tet, &rot));
        assert!((w - s).abs() < 1e-12, "{w}");
        assert!(a[0] > 0.0 || (a[0] == 0.0 && a[1] >= 0.0), "canonical sign");
        // Degenerate sets have width zero.
        assert!(min_width_opening(&[0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 2.0, 2.0, 2.0]).1 < 1e-15);
        let flat = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0];
        assert!(min_width_opening(&flat).1.abs() < 1e-15);
        assert_eq!(min_width_opening(&[1.0, 2.0, 3.0]).1, 0.0);
    }

    #[test]
    fn six_bar_nominal_widths() {
        let s = crate::six_bar();
        let x = s.nominal_positions();
        let (a, w) = min_width_opening(x);
        assert!((w - 0.4226).abs() < 1e-4, "{w}");
        assert!((width(x, &a) - w).abs() < 1e-15);
        let (sampled, refined) = sampled_and_refined(x);
        assert!(w <= sampled + 1e-15 && (refined - w).abs() < 1e-9);
        // The widest direction is about 0.55 (sampled maximum).
        let widest = (0..4000)
            .map(|i| width(x, &from_angles(0.001 * i as f64, 2.4 * i as f64)))
            .fold(0.0, f64::max);
        assert!((widest - 0.55).abs() < 0.01, "{widest}");
        let (_, svd) = svd_opening(x);
        assert!(w <= svd + 1e-15);
    }

    #[test]
    fn exact_minimum_beats_dense_sampling_and_matches_refinement() {
        let mut rng = Rng(3);
        let mut sets: Vec<Vec<f64>> = [4, 5, 6, 8, 12, 20, 30]
            .iter()
            .map(|&n| random_points(&mut rng, n))
            .collect();
        // Flattened and elongated sets: the minimum is far from the axes.
        let rot = nalgebra::Rotation3::from_euler_angles(0.7, 0.3, -1.3);
        let squashed: Vec<f64> = random_points(&mut rng, 15)
            .iter()
            .enumerate()
            .map(|(i, v)| v * [1.0, 0.6, 0.15][i % 3])
            .collect();
        sets.push(rotate(&squashed, &rot));
        for p in [3, 4, 6] {
            sets.push(crate::prism(p).unwrap().nominal_positions().to_vec());
        }
        for x in &sets {
            let (a, exact) = min_width_opening(x);
            let (sampled, refined) = sampled_and_refined(x);
            assert!(
                exact <= sampled + 1e-15,
                "exact {exact} above sampled {sampled}"
            );
            assert!(
                (refined - exact).abs() < 1e-9,
                "exact {exact}, refined {refined}"
            );
            assert!((width(x, &a) - exact).abs() < 1e-15);
            let (_, svd) = svd_opening(x);
            assert!(exact <= svd + 1e-15);
        }
    }

    #[test]
    fn svd_opening_finds_the_thin_axis() {
        let mut rng = Rng(9);
        // A slab thin along z, rotated: the SVD direction is the rotated z axis.
        let slab: Vec<f64> = (0..60)
            .map(|i| rng.uniform(-1.0, 1.0) * [1.0, 0.8, 0.05][i % 3])
            .collect();
        let rot = nalgebra::Rotation3::from_euler_angles(0.5, -0.2, 0.9);
        let (a, w) = svd_opening(&rotate(&slab, &rot));
        let z = rot * Vector3::z();
        assert!((Vector3::new(a[0], a[1], a[2]).dot(&z).abs() - 1.0).abs() < 1e-3);
        assert!(w < 0.15 && w > 0.0);
        assert_eq!(a, canonical_sign(a));
        assert!(a.iter().find(|v| v.abs() > 1e-12).is_some_and(|v| *v > 0.0));
    }
}
