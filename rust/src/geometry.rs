//! Opening geometry and the canonical body frame. Positions are flat `3n` slices.
//!
//! An opening is the slab between two parallel planes with unit normal `a` and gap `h`;
//! a configuration's width along `a` is `max_k a.r_k - min_k a.r_k` (eq. 9).

use crate::error::{check_finite, InputError, Result};
use crate::hull::{convex_hull, cross_of_differences, orient, Hull, Shape};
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
pub(crate) fn dot(a: &[f64; 3], p: &[f64]) -> f64 {
    a[0] * p[0] + a[1] * p[1] + a[2] * p[2]
}

#[inline]
pub(crate) fn sub(p: &[f64], q: &[f64]) -> [f64; 3] {
    [p[0] - q[0], p[1] - q[1], p[2] - q[2]]
}

#[inline]
pub(crate) fn cross(u: &[f64; 3], v: &[f64; 3]) -> [f64; 3] {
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
/// Method: the convex hull first (`hull::convex_hull`: quickhull with exact orientation
/// tests, so it is the exact hull, triangulated), then the two kinds of candidate of
/// Houle & Toussaint (1988) on the hull alone: every face normal with its farthest vertex,
/// and the direction across every pair of antipodal edges. Antipodal edges are found by
/// overlaying the Gaussian map of the hull with its reflection; rather than walking the two
/// maps (rotating calipers), the overlay sweeps bounding caps of the edges' normal arcs
/// sorted along one axis, so that every test can be generous (admitting extra candidates,
/// never dropping one) without case analysis for degenerate hulls, and every candidate
/// that survives is measured.
///
/// Exactness. The width along a unit `a` is `h(a) + h(-a) = h_D(a)`, the support function
/// of the difference body `D = P + (-P)` of the convex hull `P` of the nodes. `D` is a
/// polytope symmetric about the origin, `D = {y : n_F.y <= h_F}` over its facets `F` with
/// unit normals `n_F`. The ball of radius `min_F h_F` lies in `D`, so `h_D(a) >= min_F h_F`
/// for every unit `a`, and `h_D(n_F) = h_F`: the minimum width is `min_F width(n_F)`,
/// attained at a facet normal of `D`. A facet of a Minkowski sum is the sum of faces of
/// the summands with the same outer normal `a`: here a face `G1` of `P` with outer normal
/// `a` plus minus a face `G2` of `P` with outer normal `-a`. For the sum to be
/// two-dimensional, `G1` or `G2` is a facet of `P` (then `a` is a facet normal of `P`), or
/// both are non-parallel edges (then `a` is perpendicular to both: their cross product).
/// In the second case `a` lies in the normal cone of `G1` and `-a` in that of `G2`; an
/// edge's normal cone is the great-circle arc between the unit normals of its two facets,
/// so the edges are antipodal exactly when one arc meets the reflection of the other. The
/// candidates below contain every facet normal of `D`:
/// - the normal of every triangle of the hull (every facet of `P` is a union of them);
/// - the cross product of every pair of hull edges whose arcs, each widened by a bound on
///   the rounding of its end normals and of the cross product, meet antipodally. Skipped
///   are only pairs that cannot span a facet of `D`: edges between two exactly coplanar
///   triangles (not edges of `P`: their arc is one point, a facet normal, which is a
///   candidate already), edges with a common vertex (their arcs cannot meet antipodally:
///   the common vertex would be both highest and lowest) and parallel edges.
///
/// Every candidate is a real direction. Its width is measured by hill-climbing on the
/// hull's vertex graph from the vertices that should be extreme (on a convex polytope a
/// vertex with no higher neighbour is highest; a climb can only stop low, so a climbed
/// width is at most the true one); the winner's climbed width is then checked against a
/// scan of all nodes, and if rounding stopped a climb early everything is measured again
/// by scans. So the result is at most every candidate's width and is attained: it is the
/// minimum over a set of candidates that contains every facet normal of `D`, exactly the
/// minimum width (up to the rounding of the float normals, which the generous tests
/// leave as the only error). If the nodes are exactly coplanar the width is zero along
/// the plane's normal, which is a candidate; if they lie within `1e-12` bounding-box
/// diagonals of a line, the SVD direction (always a candidate) is perpendicular to it and
/// its width is at most twice that.
///
/// Cost, for `h` hull vertices (`2h - 4` triangles, `3h - 6` edges): the hull in
/// `O(n log n)` expected time; each face a short climb (faces visited in depth-first
/// order, each climb starting where the last ended); the edge pairs by a sweep in buckets
/// of similar arc length, about `O(h log h)` plus the pairs whose windows overlap, each
/// candidate first pruned by the bound `width(c) >= |c.(r_k - r_i)|` (the width spans any
/// two nodes) against the best width so far, which starts at the SVD width. Twelve nodes
/// take about 10 microseconds, 2,000 random points a few milliseconds
/// (`docs/benchmarks.md`).
pub fn min_width_opening(x: &[f64]) -> ([f64; 3], f64) {
    let (svd_a, svd) = svd_opening(x);
    let n = x.len() / 3;
    if n < 3 || svd == 0.0 {
        return (svd_a, svd);
    }
    let (a, w) = match convex_hull(x) {
        Shape::Line => (svd_a, svd),
        Shape::Flat([i, j, k]) => {
            let plane = unit(cross(
                &sub(node(x, j), node(x, i)),
                &sub(node(x, k), node(x, i)),
            ));
            let w = width(x, &plane);
            if w < svd {
                (plane, w)
            } else {
                (svd_a, svd)
            }
        }
        Shape::Solid(hull) => {
            // Climbed widths are at most the true ones, so if the winner's climbed width is
            // its true width, no candidate is narrower: the climbs are certified by one scan.
            let (a, climbed) = solid_min_width(x, &hull, (svd_a, svd), false);
            let w = width(x, &a);
            if w <= climbed + 1e-13 * climbed.max(svd) {
                (a, w)
            } else {
                let (a, _) = solid_min_width(x, &hull, (svd_a, svd), true);
                (a, width(x, &a))
            }
        }
    };
    // Flipping the sign leaves the width exactly as it is.
    (canonical_sign(a), w)
}

#[inline]
fn node(x: &[f64], i: usize) -> &[f64] {
    &x[3 * i..3 * i + 3]
}

#[inline]
fn unit(c: [f64; 3]) -> [f64; 3] {
    let norm = dot(&c, &c).sqrt();
    c.map(|v| v / norm)
}

/// The normal arc (Gaussian map) of one hull edge, with a bounding cap.
struct EdgeArc {
    /// Endpoints `from -> to`, counter-clockwise in the face whose normal is `n1`.
    from: usize,
    to: usize,
    /// Unit normals of the faces on either side: the arc runs from `n1` to `n2`, turning
    /// counter-clockwise around the unit edge direction `d`.
    n1: [f64; 3],
    n2: [f64; 3],
    d: [f64; 3],
    /// Cap: centre, a bound on its angular radius (widened by `slack`), and bounds on the
    /// cosine (below) and sine (above) of the radius; radius `pi` for a cap that covers
    /// everything.
    centre: [f64; 3],
    radius: f64,
    cos: f64,
    sin: f64,
    /// Bound on the angular rounding of the arc.
    slack: f64,
}

impl EdgeArc {
    /// Whether the unit `t` (perpendicular to the edge, within `dt` radians) and `-t` lie
    /// on the arc, each within `slack + dt`. With `t` at angle `phi` from `n1` and the arc
    /// `theta < pi` long, `sin(phi) >= 0` and `sin(theta - phi) >= 0` hold exactly on it.
    fn holds(&self, t: &[f64; 3], dt: f64) -> (bool, bool) {
        let s1 = dot(&cross(&self.n1, t), &self.d);
        let s2 = dot(&cross(t, &self.n2), &self.d);
        let eta = self.slack + dt;
        (s1 >= -eta && s2 >= -eta, s1 <= eta && s2 <= eta)
    }
}

/// The arcs of one radius bucket, sorted by key: keys, caps (centre, cosine and sine of the
/// radius, radius), the largest radius and the arcs' indices.
struct Caps {
    key: Vec<f64>,
    cap: Vec<[f64; 6]>,
    widest: f64,
    arc: Vec<usize>,
}

/// How the candidates' widths are measured: by hill-climbing on the hull's vertex graph
/// from a nearby vertex (on a convex polytope a vertex with no higher neighbour is highest),
/// or by scanning every hull vertex.
struct Extremes<'a> {
    x: &'a [f64],
    /// Hull vertex coordinates, for scanning; empty when climbing.
    verts: Vec<f64>,
    /// Neighbours of point `i`: `next[start[i]..start[i + 1]]`.
    start: Vec<usize>,
    next: Vec<usize>,
}

impl Extremes<'_> {
    /// The highest value of `a . r` over the hull, climbing from `from`, and where.
    fn highest(&self, a: &[f64; 3], from: usize) -> (f64, usize) {
        let (mut v, mut h) = (from, dot(a, node(self.x, from)));
        loop {
            let (mut up, mut top) = (v, h);
            for &w in &self.next[self.start[v]..self.start[v + 1]] {
                let hw = dot(a, node(self.x, w));
                if hw > top {
                    (up, top) = (w, hw);
                }
            }
            if up == v {
                return (h, v);
            }
            (v, h) = (up, top);
        }
    }

    /// The width along `a` with the top climbed from `high` and the bottom from `low`
    /// (or scanned, stopping above `bound`), and the lowest vertex.
    fn width(&self, a: &[f64; 3], high: usize, low: usize, bound: f64) -> (f64, usize) {
        if !self.verts.is_empty() {
            return (width_up_to(&self.verts, a, bound), low);
        }
        let (top, _) = self.highest(a, high);
        let (bottom, at) = self.highest(&a.map(|v| -v), low);
        (top + bottom, at)
    }
}

/// The minimum width over the candidates of [`min_width_opening`] on a solid hull, starting
/// from the direction and width `start`: the best direction and its width as measured by
/// climbing (`scan = false`) or by scanning the hull vertices.
fn solid_min_width(x: &[f64], hull: &Hull, start: ([f64; 3], f64), scan: bool) -> ([f64; 3], f64) {
    let (mut best_a, mut best) = start;
    let n = x.len() / 3;
    let mut extremes = Extremes {
        x,
        verts: Vec::new(),
        start: vec![0; n + 1],
        next: vec![0; 3 * hull.faces.len()],
    };
    if scan {
        extremes.verts = hull
            .vertices
            .iter()
            .flat_map(|&i| node(x, i).to_vec())
            .collect();
    } else {
        // Each directed edge i -> j lies in exactly one face: the rows of the graph.
        for f in &hull.faces {
            f.iter().for_each(|&i| extremes.start[i + 1] += 1);
        }
        for i in 0..n {
            extremes.start[i + 1] += extremes.start[i];
        }
        let mut fill = extremes.start.clone();
        for f in &hull.faces {
            for k in 0..3 {
                extremes.next[fill[f[k]]] = f[(k + 1) % 3];
                fill[f[k]] += 1;
            }
        }
    }
    // Face normals, in depth-first order over the faces so that each climb to the bottom
    // starts near the last one's end.
    let mut seen = vec![false; hull.faces.len()];
    let (mut stack, mut low) = (vec![0], hull.faces[0][0]);
    seen[0] = true;
    while let Some(f) = stack.pop() {
        for &g in &hull.neighbours[f] {
            if !seen[g] {
                seen[g] = true;
                stack.push(g);
            }
        }
        let (a, rounding) = hull.normals[f];
        if rounding >= 1.0 {
            continue; // a sliver too thin for its normal to be resolved in floating point
        }
        let w;
        (w, low) = extremes.width(&a, hull.faces[f][0], low, best);
        if w < best {
            (best, best_a) = (w, a);
        }
    }

    let p = |i: usize| [x[3 * i], x[3 * i + 1], x[3 * i + 2]];
    let mut arcs = Vec::with_capacity(3 * hull.vertices.len());
    for (f, v) in hull.faces.iter().enumerate() {
        for k in 0..3 {
            let g = hull.neighbours[f][k];
            let (from, to) = (v[k], v[(k + 1) % 3]);
            let opposite = *hull.faces[g]
                .iter()
                .find(|&&i| i != from && i != to)
                .expect("a triangle has three vertices");
            if g < f || orient(&p(v[0]), &p(v[1]), &p(v[2]), &p(opposite)) == 0.0 {
                continue; // each edge once; none between coplanar triangles
            }
            let ((n1, e1), (n2, e2)) = (hull.normals[f], hull.normals[g]);
            let slack = 4.0 * (e1 + e2) + 1e-12;
            // |n1 + n2| = 2 cos(h) and |n1 - n2| = 2 sin(h) for the half-angle h of the arc;
            // widened by the slack s with cos s >= 1 - s^2 / 2 and sin s <= s, and bounded
            // by h <= min(tan h, (pi / 2) sin h).
            let sum = [n1[0] + n2[0], n1[1] + n2[1], n1[2] + n2[2]];
            let diff = sub(&n1, &n2);
            let (s, dd) = (dot(&sum, &sum).sqrt(), dot(&diff, &diff).sqrt());
            let (cos_h, sin_h) = (s / (s * s + dd * dd).sqrt(), dd / (s * s + dd * dd).sqrt());
            let (cos, sin, radius) = if s > 1e-6 && slack < 0.1 {
                let c = 1.0 - 0.5 * slack * slack;
                (
                    cos_h * c - sin_h * slack,
                    sin_h * c + cos_h * slack,
                    (sin_h / cos_h).min(std::f64::consts::FRAC_PI_2 * sin_h) + slack,
                )
            } else {
                (-1.0, 0.0, std::f64::consts::PI)
            };
            arcs.push(EdgeArc {
                from,
                to,
                n1,
                n2,
                d: unit(sub(node(x, to), node(x, from))),
                centre: if s > 1e-6 { sum.map(|c| c / s) } else { n1 },
                radius,
                cos,
                sin,
                slack,
            });
        }
    }

    let mut consider = |a: &EdgeArc, b: &EdgeArc| {
        if a.from == b.from || a.from == b.to || a.to == b.from || a.to == b.to {
            return; // a common vertex
        }
        let (c, norm, dt) = cross_of_differences(x, [a.from, a.to, b.from, b.to]);
        let c2 = norm * norm;
        if c2.is_nan() || c2 <= 0.0 || dt >= 1.0 {
            return; // parallel edges span no facet of D
        }
        let span = dot(&c, &sub(node(x, b.from), node(x, a.from)));
        if span * span >= best * best * c2 {
            return; // width(c) >= |c.(r_k - r_i)| / |c| >= best
        }
        let t = c.map(|v| v / norm);
        let ((a_plus, a_minus), (b_plus, b_minus)) = (a.holds(&t, dt), b.holds(&t, dt));
        let (high, low) = match (a_plus && b_minus, a_minus && b_plus) {
            (true, _) => (a.from, b.from),
            (_, true) => (b.from, a.from),
            _ => return,
        };
        let (w, _) = extremes.width(&t, high, low, best);
        if w < best {
            (best, best_a) = (w, t);
        }
    };
    // Sweep: caps of radii r_a, r_b whose centres are within r_a + r_b of antipodal have
    // keys (centre . axis) within r_a + r_b of opposite. Bucketed by radius (powers of
    // two) so that each window is set by the radii of the bucket searched, and each bucket
    // sorted by key and stored contiguously.
    let axis = unit([0.6, 0.7, 0.39]);
    let mut buckets: std::collections::BTreeMap<i32, Vec<usize>> = Default::default();
    for (i, arc) in arcs.iter().enumerate() {
        let class = if arcs.len() > 64 {
            arc.radius.log2().ceil().clamp(-60.0, 2.0) as i32
        } else {
            0
        };
        buckets.entry(class).or_default().push(i);
    }
    let caps: Vec<Caps> = buckets
        .into_values()
        .map(|mut members| {
            let key = |i: usize| dot(&arcs[i].centre, &axis);
            members.sort_by(|&i, &j| key(i).total_cmp(&key(j)));
            Caps {
                key: members.iter().map(|&i| key(i)).collect(),
                cap: members
                    .iter()
                    .map(|&i| {
                        let c = &arcs[i];
                        [
                            c.centre[0],
                            c.centre[1],
                            c.centre[2],
                            c.cos,
                            c.sin,
                            c.radius,
                        ]
                    })
                    .collect(),
                widest: members.iter().map(|&i| arcs[i].radius).fold(0.0, f64::max),
                arc: members,
            }
        })
        .collect();
    for (u, first) in caps.iter().enumerate() {
        for (v, second) in caps.iter().enumerate().skip(u) {
            for (s, p) in first.cap.iter().enumerate() {
                let reach = p[5] + second.widest + 1e-9;
                let lo = second.key.partition_point(|&k| k < -first.key[s] - reach);
                let hi = second.key.partition_point(|&k| k <= -first.key[s] + reach);
                let lo = if u == v { lo.max(s + 1) } else { lo };
                for t in lo..hi.max(lo) {
                    let q = &second.cap[t];
                    // The caps of p and -q meet: the angle between p and -q is at most the
                    // sum of the radii.
                    let separation = -(p[0] * q[0] + p[1] * q[1] + p[2] * q[2]);
                    if p[5] + q[5] < std::f64::consts::PI
                        && separation < p[3] * q[3] - p[4] * q[4] - 1e-12
                    {
                        continue;
                    }
                    consider(&arcs[first.arc[s]], &arcs[second.arc[t]]);
                }
            }
        }
    }
    (best_a, best)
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

    /// The previous `O(n^4)` algorithm, the reference: the normals of every node triple with
    /// all nodes on one side of its plane (within a tolerance that only admits extra
    /// candidates) and the cross products of every pair of node pairs from those triples.
    fn reference_min_width(x: &[f64]) -> ([f64; 3], f64) {
        let (mut best_a, mut best) = svd_opening(x);
        let n = x.len() / 3;
        if n < 3 || best == 0.0 {
            return (best_a, best);
        }
        let node = |i: usize| &x[3 * i..3 * i + 3];
        // Length scale for the tolerances: the bounding-box diagonal.
        let scale = bounding_diagonal(x);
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

    fn bounding_diagonal(x: &[f64]) -> f64 {
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for p in x.chunks_exact(3) {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        let d = sub(&hi, &lo);
        dot(&d, &d).sqrt()
    }

    fn random_rotation(rng: &mut Rng) -> nalgebra::Rotation3<f64> {
        let (a, b, c) = (
            rng.uniform(-3.0, 3.0),
            rng.uniform(-1.5, 1.5),
            rng.uniform(-3.0, 3.0),
        );
        nalgebra::Rotation3::from_euler_angles(a, b, c)
    }

    fn on_sphere(rng: &mut Rng, n: usize) -> Vec<f64> {
        let x = random_points(rng, n);
        x.chunks_exact(3)
            .flat_map(|p| unit([p[0], p[1], p[2]]))
            .collect()
    }

    fn cube_corners() -> Vec<f64> {
        (0..8)
            .flat_map(|c| [(c & 1) as f64, ((c >> 1) & 1) as f64, ((c >> 2) & 1) as f64])
            .collect()
    }

    /// Random, near-degenerate and degenerate point sets of 4 to 40 points.
    fn hard_sets(rng: &mut Rng) -> Vec<(String, Vec<f64>)> {
        let mut sets = vec![];
        for n in 4..=40 {
            sets.push((format!("random {n}"), random_points(rng, n)));
            sets.push((format!("sphere {n}"), on_sphere(rng, n)));
            // Points on the faces and edges of the unit cube, and its corners.
            let mut cube = cube_corners();
            for _ in 0..n.saturating_sub(8) {
                let (u, v, axis) = (
                    rng.uniform(0.0, 1.0),
                    rng.uniform(0.0, 1.0),
                    rng.uniform(0.0, 3.0),
                );
                let side = if rng.uniform(0.0, 1.0) < 0.5 {
                    0.0
                } else {
                    1.0
                };
                let u = if rng.uniform(0.0, 1.0) < 0.3 { side } else { u };
                let mut q = [u, v, side];
                q.rotate_right(axis as usize);
                cube.extend(q);
            }
            sets.push((format!("cube surface {n}"), cube.clone()));
            sets.push((
                format!("rotated cube surface {n}"),
                rotate(&cube, &random_rotation(rng)),
            ));
            // Planar sets: exactly in z = 0.25, and a rotated copy (planar up to rounding).
            let flat: Vec<f64> = (0..n)
                .flat_map(|_| [rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0), 0.25])
                .collect();
            sets.push((
                format!("rotated plane {n}"),
                rotate(&flat, &random_rotation(rng)),
            ));
            sets.push((format!("plane {n}"), flat));
            // Duplicated points, in shuffled order.
            let base = random_points(rng, n.div_ceil(3).max(4));
            let mut dup: Vec<f64> = base.iter().chain(&base).chain(&base).copied().collect();
            for i in (1..dup.len() / 3).rev() {
                let j = (rng.uniform(0.0, 1.0) * (i + 1) as f64) as usize;
                for a in 0..3 {
                    dup.swap(3 * i + a, 3 * j + a);
                }
            }
            sets.push((format!("duplicated {n}"), dup));
            // A thin slab and a thin needle.
            let slab: Vec<f64> = random_points(rng, n)
                .iter()
                .enumerate()
                .map(|(i, v)| v * [1.0, 0.7, 1e-6][i % 3])
                .collect();
            sets.push((format!("slab {n}"), rotate(&slab, &random_rotation(rng))));
            let needle: Vec<f64> = random_points(rng, n)
                .iter()
                .enumerate()
                .map(|(i, v)| v * [1.0, 1e-3, 1e-4][i % 3])
                .collect();
            sets.push((format!("needle {n}"), needle));
        }
        let grid: Vec<f64> = (0..27)
            .flat_map(|c| [(c % 3) as f64, ((c / 3) % 3) as f64, (c / 9) as f64])
            .collect();
        sets.push((
            "rotated grid 27".into(),
            rotate(&grid, &random_rotation(rng)),
        ));
        sets.push(("grid 27".into(), grid));
        for p in 3..=8 {
            let x = crate::prism(p).unwrap().nominal_positions().to_vec();
            sets.push((format!("prism {p}"), x));
        }
        sets.push((
            "six-bar".into(),
            crate::six_bar().nominal_positions().to_vec(),
        ));
        sets
    }

    #[test]
    fn hulls_of_hard_sets_are_closed_and_convex() {
        let mut rng = Rng(11);
        for (name, x) in (0..3).flat_map(|_| hard_sets(&mut rng)) {
            if let Shape::Solid(hull) = convex_hull(&x) {
                crate::hull::check_hull(&x, &hull).unwrap_or_else(|e| panic!("{name}: {e}"));
            }
        }
    }

    #[test]
    fn agrees_with_the_quartic_reference_on_hard_sets() {
        let mut rng = Rng(11);
        for (name, x) in (0..3).flat_map(|_| hard_sets(&mut rng)) {
            let (a, w) = min_width_opening(&x);
            let (_, reference) = reference_min_width(&x);
            let scale = bounding_diagonal(&x);
            assert!(
                (w - reference).abs() <= 1e-12 * scale,
                "{name}: {w} against the reference {reference}"
            );
            assert_eq!(width(&x, &a), w, "{name}");
            assert_eq!(a, canonical_sign(a), "{name}");
            assert!((dot(&a, &a) - 1.0).abs() < 1e-12, "{name}");
        }
    }

    #[test]
    fn minimum_width_is_invariant_under_rigid_motions() {
        let mut rng = Rng(12);
        for (name, x) in hard_sets(&mut rng).into_iter().step_by(3) {
            let (a, w) = min_width_opening(&x);
            let rot = random_rotation(&mut rng);
            let shift = [
                rng.uniform(-5.0, 5.0),
                rng.uniform(-5.0, 5.0),
                rng.uniform(-5.0, 5.0),
            ];
            let moved: Vec<f64> = rotate(&x, &rot)
                .iter()
                .enumerate()
                .map(|(i, v)| v + shift[i % 3])
                .collect();
            let (b, wb) = min_width_opening(&moved);
            let scale = bounding_diagonal(&x);
            assert!((w - wb).abs() <= 1e-12 * scale, "{name}: {w} moved to {wb}");
            // The direction moves with the points where the minimum is attained once.
            if name.starts_with("random") && w > 1e-6 {
                let ra = rot * Vector3::new(a[0], a[1], a[2]);
                let cos = ra.dot(&Vector3::new(b[0], b[1], b[2])).abs();
                assert!((cos - 1.0).abs() < 1e-6, "{name}: directions {a:?}, {b:?}");
            }
        }
    }

    #[test]
    fn thousands_of_points_are_exact_against_sampling_and_perturbation() {
        let mut rng = Rng(13);
        let squashed: Vec<f64> = random_points(&mut rng, 2000)
            .iter()
            .enumerate()
            .map(|(i, v)| v * [1.0, 0.6, 0.3][i % 3])
            .collect();
        for x in [
            random_points(&mut rng, 2000),
            on_sphere(&mut rng, 2000),
            rotate(&squashed, &random_rotation(&mut rng)),
        ] {
            let (a, w) = min_width_opening(&x);
            assert!(w <= svd_opening(&x).1 + 1e-15);
            let sampled = (0..2000)
                .map(|_| width(&x, &on_sphere(&mut rng, 1).try_into().unwrap()))
                .fold(f64::INFINITY, f64::min);
            assert!(w <= sampled + 1e-15, "{w} above sampled {sampled}");
            // A local minimum: no nearby direction is narrower.
            for k in 0..600 {
                let step = 10f64.powi(-(k % 6) - 1);
                let q = [
                    a[0] + step * rng.uniform(-1.0, 1.0),
                    a[1] + step * rng.uniform(-1.0, 1.0),
                    a[2] + step * rng.uniform(-1.0, 1.0),
                ];
                assert!(width(&x, &unit(q)) >= w - 1e-13);
            }
        }
    }

    /// Timings against the reference (not a check): run with
    /// `cargo test --release -p tensegrity geometry -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn timings_against_the_reference() {
        let mut rng = Rng(14);
        let time = |f: &dyn Fn() -> f64, x: &[f64]| {
            let (mut reps, mut elapsed, mut out) = (0, 0.0, 0.0);
            let start = std::time::Instant::now();
            while elapsed < 0.5 || reps == 0 {
                out = f();
                reps += 1;
                elapsed = start.elapsed().as_secs_f64();
            }
            let _ = x;
            (elapsed / reps as f64, out)
        };
        let six = crate::six_bar().nominal_positions().to_vec();
        let mut cases: Vec<(String, Vec<f64>)> = vec![("six-bar 12".into(), six)];
        for n in [100, 400, 2000, 10000] {
            cases.push((format!("cube {n}"), random_points(&mut rng, n)));
            cases.push((format!("sphere {n}"), on_sphere(&mut rng, n)));
        }
        for (name, x) in &cases {
            let (new, w) = time(&|| min_width_opening(x).1, x);
            if x.len() / 3 <= 400 {
                let (old, wr) = time(&|| reference_min_width(x).1, x);
                println!(
                    "{name:>12}: new {:>10.1} us, reference {:>12.1} us, ratio {:>8.1}x, widths {w:.15} {wr:.15}",
                    new * 1e6,
                    old * 1e6,
                    old / new
                );
            } else {
                println!("{name:>12}: new {:>10.1} us, width {w:.15}", new * 1e6);
            }
        }
    }
}
