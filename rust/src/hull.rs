//! The convex hull of a point set in 3-D, for the exact minimum width in `geometry`.
//!
//! Quickhull (Barber, Dobkin & Huhdanpaa 1996): start from a large tetrahedron, give every
//! remaining point to a face it lies strictly outside of, and repeatedly add the farthest
//! point of some face, replacing the faces it sees by a cone from it to their horizon.
//!
//! Robustness. Every decision that shapes the hull ("is `p` strictly outside the plane of
//! face `abc`?") is exact on the input doubles: a floating-point distance or determinant
//! where its error bound settles the sign (Shewchuk's bound for the determinant), else
//! exact expansion arithmetic. So the faces a point sees always form a disc, the horizon is
//! one simple cycle and the result is exactly the convex hull of the input, triangulated:
//! a planar facet with more than three vertices is split into coplanar triangles, and
//! points on the boundary but not at a corner (duplicates, points inside an edge or a
//! facet) are not vertices. Beyond that, floating point only picks which point to add
//! next. The one tolerance, `1e-12` times the bounding-box diagonal, only decides that a
//! set is a point or a line ([`Shape::Line`]); a set counts as planar ([`Shape::Flat`])
//! only when it is exactly planar, and a nearly planar or nearly collinear set gets its
//! (thin) solid hull.

/// What the hull of a point set is.
pub(crate) enum Shape {
    /// All points within `1e-12` diagonals of one line (or of one point), or non-finite.
    Line,
    /// All points exactly in the plane of the three (non-collinear) points named.
    Flat([usize; 3]),
    /// A solid hull.
    Solid(Hull),
}

/// A triangulated convex polytope with outward-facing faces.
pub(crate) struct Hull {
    /// Indices of the hull vertices into the input.
    pub vertices: Vec<usize>,
    /// Triangles of point indices, counter-clockwise seen from outside.
    pub faces: Vec<[usize; 3]>,
    /// `neighbours[f][k]`: the face across the edge from `faces[f][k]` to `faces[f][k+1]`.
    pub neighbours: Vec<[usize; 3]>,
    /// Unit outward normals and bounds on their angular rounding ([`face_normal`]).
    pub normals: Vec<([f64; 3], f64)>,
}

use std::ops::Range;

#[inline]
fn point(x: &[f64], i: usize) -> [f64; 3] {
    [x[3 * i], x[3 * i + 1], x[3 * i + 2]]
}

#[inline]
fn two_sum(a: f64, b: f64) -> (f64, f64) {
    let s = a + b;
    let bv = s - a;
    (s, (a - (s - bv)) + (b - bv))
}

/// Adds `b` to the nonoverlapping expansion `e` (Shewchuk's Grow-Expansion, dropping zeros).
fn grow(e: &mut Vec<f64>, b: f64) {
    let mut q = b;
    let mut k = 0;
    for i in 0..e.len() {
        let (s, h) = two_sum(q, e[i]);
        q = s;
        if h != 0.0 {
            e[k] = h;
            k += 1;
        }
    }
    e.truncate(k);
    if q != 0.0 {
        e.push(q);
    }
}

/// `((b - a) x (c - a)) . (p - a)` with its sign exact (the value itself is approximate, or
/// just the sign when that needs exact arithmetic): positive when `p` lies on the side of
/// the plane `abc` that `abc` turns counter-clockwise around.
pub(crate) fn orient(a: &[f64; 3], b: &[f64; 3], c: &[f64; 3], p: &[f64; 3]) -> f64 {
    // Shewchuk's orient3d(a, b, c, p) = det[a - p; b - p; c - p] = -(the value above).
    let d = |q: &[f64; 3]| [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
    let (ad, bd, cd) = (d(a), d(b), d(c));
    let (bxcy, cxby) = (bd[0] * cd[1], cd[0] * bd[1]);
    let (cxay, axcy) = (cd[0] * ad[1], ad[0] * cd[1]);
    let (axby, bxay) = (ad[0] * bd[1], bd[0] * ad[1]);
    let det = ad[2] * (bxcy - cxby) + bd[2] * (cxay - axcy) + cd[2] * (axby - bxay);
    let permanent = (bxcy.abs() + cxby.abs()) * ad[2].abs()
        + (cxay.abs() + axcy.abs()) * bd[2].abs()
        + (axby.abs() + bxay.abs()) * cd[2].abs();
    // Shewchuk's bound (7 + 56 eps) eps with eps = 2^-53, rounded up generously.
    if det.abs() > 8.0 * f64::EPSILON * permanent {
        return -det;
    }
    orient_exact(a, b, c, p)
}

/// The sign (+1, 0 or -1) of [`orient`] by exact expansion arithmetic.
fn orient_exact(a: &[f64; 3], b: &[f64; 3], c: &[f64; 3], p: &[f64; 3]) -> f64 {
    // Exactly: ((b-a) x (c-a)).(p-a) = [b c p] - [a c p] + [a b p] - [a b c], where each
    // triple product is six signed products of three doubles, each an exact sum of four.
    let mut e = Vec::with_capacity(96);
    for (u, v, w, sign) in [
        (b, c, p, 1.0),
        (a, c, p, -1.0),
        (a, b, p, 1.0),
        (a, b, c, -1.0),
    ] {
        for (i, j, k, s) in [
            (0, 1, 2, 1.0),
            (1, 2, 0, 1.0),
            (2, 0, 1, 1.0),
            (0, 2, 1, -1.0),
            (1, 0, 2, -1.0),
            (2, 1, 0, -1.0),
        ] {
            let (x, y, z) = (sign * s * u[i], v[j], w[k]);
            let hi = x * y;
            let lo = x.mul_add(y, -hi);
            for t in [hi, lo] {
                let r = t * z;
                grow(&mut e, r);
                grow(&mut e, t.mul_add(z, -r));
            }
        }
    }
    e.last().map_or(0.0, |v| v.signum())
}

/// `(q - p) x (s - r)` for points of `x` and a bound on the angular rounding of its
/// direction. Plainly computed, the bound is `16 eps |q - p| |s - r| / |cross| + 4 eps`
/// (the relative error of a cross product grows as its factors turn parallel); where that
/// passes `1e-13` (thin triangles, nearly parallel edges) it is recomputed from the exact
/// differences (each split into two doubles) with every component summed from its exact
/// products in twice the working precision (Ogita, Rump & Oishi's Dot2), which brings the
/// bound down to `4 eps + 256 eps^2 |q - p| |s - r| / |cross|`.
pub(crate) fn cross_of_differences(x: &[f64], [p, q, r, s]: [usize; 4]) -> ([f64; 3], f64, f64) {
    refined_cross(x, [p, q, r, s], true)
}

/// [`cross_of_differences`], recomputed accurately only if `refine`: the vector, its
/// length and the bound.
fn refined_cross(x: &[f64], [p, q, r, s]: [usize; 4], refine: bool) -> ([f64; 3], f64, f64) {
    let eps = f64::EPSILON;
    let (pp, qq, rr, ss) = (point(x, p), point(x, q), point(x, r), point(x, s));
    let u = [0, 1, 2].map(|k| qq[k] - pp[k]);
    let v = [0, 1, 2].map(|k| ss[k] - rr[k]);
    let c = [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ];
    let square = |w: &[f64; 3]| w[0] * w[0] + w[1] * w[1] + w[2] * w[2];
    let norm = square(&c).sqrt();
    let plain = 16.0 * eps * (square(&u) * square(&v)).sqrt() / norm + 4.0 * eps;
    if plain <= 1e-13 || !refine {
        return (c, norm, plain);
    }
    let split = |a: &[f64; 3], b: &[f64; 3]| [0, 1, 2].map(|k| two_sum(b[k], -a[k]));
    let (u, v) = (split(&pp, &qq), split(&rr, &ss));
    let component = |i: usize, j: usize| {
        let (mut sum, mut err) = (0.0, 0.0);
        for (a, b) in [
            (u[i].0, v[j].0),
            (u[i].0, v[j].1),
            (u[i].1, v[j].0),
            (u[i].1, v[j].1),
            (-u[j].0, v[i].0),
            (-u[j].0, v[i].1),
            (-u[j].1, v[i].0),
            (-u[j].1, v[i].1),
        ] {
            let prod = a * b;
            let (t, e) = two_sum(sum, prod);
            sum = t;
            err += e + a.mul_add(b, -prod);
        }
        sum + err
    };
    let c = [component(1, 2), component(2, 0), component(0, 1)];
    let norm = square(&c).sqrt();
    let lengths = (square(&u.map(|d| d.0)) * square(&v.map(|d| d.0))).sqrt();
    (c, norm, 4.0 * eps + 256.0 * eps * eps * lengths / norm)
}

/// The unit normal of the triangle `v` of `x` (zero if it cannot be resolved in floating
/// point) and a bound on its angular rounding (`4` if unresolved); accurate as
/// [`cross_of_differences`] if `refine`, else plainly computed.
fn face_normal(x: &[f64], v: [usize; 3], refine: bool) -> ([f64; 3], f64) {
    let (c, norm, err) = refined_cross(x, [v[0], v[1], v[0], v[2]], refine);
    if norm > 0.0 && norm.is_finite() && err < 1.0 {
        let inverse = 1.0 / norm;
        (c.map(|w| w * inverse), err)
    } else {
        ([0.0; 3], 4.0)
    }
}

struct Face {
    v: [usize; 3],
    nb: [usize; 3],
    normal: [f64; 3],
    rounding: f64,
    offset: f64,
    /// Beyond this, the sign of `distance` is certain.
    margin: f64,
    outside: Vec<usize>,
    alive: bool,
}

impl Face {
    /// The face `v` of `x`; `scale` is the bounding-box diagonal and the largest norm of a
    /// point, which bound the rounding of [`Face::distance`].
    fn new(x: &[f64], v: [usize; 3], scale: (f64, f64)) -> Self {
        let (normal, rounding) = face_normal(x, v, false);
        let a = point(x, v[0]);
        let offset = normal[0] * a[0] + normal[1] * a[1] + normal[2] * a[2];
        // |distance - true distance| <= rounding |p - a| + 6 eps max(|p|, |a|) + eps |d|.
        let margin = 2.0 * (rounding * scale.0 + 8.0 * f64::EPSILON * scale.1);
        Face {
            v,
            nb: [usize::MAX; 3],
            normal,
            rounding,
            offset,
            margin,
            outside: Vec::new(),
            alive: true,
        }
    }

    /// Floating-point distance above the face plane: only used to pick points.
    fn distance(&self, p: &[f64; 3]) -> f64 {
        self.normal[0] * p[0] + self.normal[1] * p[1] + self.normal[2] * p[2] - self.offset
    }

    fn sees(&self, x: &[f64], p: &[f64; 3]) -> bool {
        let [a, b, c] = self.v.map(|i| point(x, i));
        orient(&a, &b, &c, p) > 0.0
    }

    /// The index `k` of the edge from `a` to `b`.
    fn edge(&self, a: usize, b: usize) -> usize {
        (0..3)
            .find(|&k| self.v[k] == a && self.v[(k + 1) % 3] == b)
            .expect("the neighbour shares the edge")
    }
}

/// Gives each point of `points` to the face of `candidates` that it lies strictly outside of
/// and farthest from; points outside none are inside the hull and are dropped.
fn assign(x: &[f64], faces: &mut [Face], candidates: Range<usize>, points: &[usize]) {
    for &i in points {
        let p = point(x, i);
        let mut best: Option<(f64, usize)> = None;
        for f in candidates.clone() {
            let face = &faces[f];
            let d = face.distance(&p);
            if best.is_some_and(|(bd, _)| d <= bd) || d < -face.margin {
                continue;
            }
            if d > face.margin || face.sees(x, &p) {
                best = Some((d, f));
            }
        }
        if let Some((_, f)) = best {
            faces[f].outside.push(i);
        }
    }
}

/// The convex hull of the flat `3n` point slice `x`.
pub(crate) fn convex_hull(x: &[f64]) -> Shape {
    let n = x.len() / 3;
    if n < 3 || x.iter().any(|v| !v.is_finite()) {
        return Shape::Line;
    }
    let p = |i: usize| point(x, i);
    let sub = |a: &[f64; 3], b: &[f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let dot = |a: &[f64; 3], b: &[f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let cross = |u: &[f64; 3], v: &[f64; 3]| {
        [
            u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0],
        ]
    };
    // The extreme points along the axes; the farthest pair of them starts the simplex.
    let mut extremes = [0usize; 6];
    for i in 0..n {
        for a in 0..3 {
            if x[3 * i + a] < x[3 * extremes[2 * a] + a] {
                extremes[2 * a] = i;
            }
            if x[3 * i + a] > x[3 * extremes[2 * a + 1] + a] {
                extremes[2 * a + 1] = i;
            }
        }
    }
    let diagonal = (0..3)
        .map(|a| (x[3 * extremes[2 * a + 1] + a] - x[3 * extremes[2 * a] + a]).powi(2))
        .sum::<f64>()
        .sqrt();
    let tol = 1e-12 * diagonal;
    let largest = (0..n)
        .map(|i| x[3 * i..3 * i + 3].iter().map(|v| v * v).sum::<f64>())
        .fold(0.0, f64::max)
        .sqrt();
    let scale = (diagonal, largest);
    let argmax = |f: &dyn Fn(usize) -> f64| {
        (0..n)
            .map(|i| (f(i), i))
            .fold((f64::NEG_INFINITY, 0), |m, c| if c.0 > m.0 { c } else { m })
    };
    let (_, (i0, i1)) = extremes
        .iter()
        .flat_map(|&i| extremes.iter().map(move |&j| (i, j)))
        .map(|(i, j)| (dot(&sub(&p(i), &p(j)), &sub(&p(i), &p(j))), (i, j)))
        .fold((0.0, (0, 0)), |m, c| if c.0 > m.0 { c } else { m });
    let line = sub(&p(i1), &p(i0));
    let length = dot(&line, &line).sqrt();
    if length.is_nan() || length <= tol {
        return Shape::Line;
    }
    let (off_line, i2) = argmax(&|i| {
        let c = cross(&line, &sub(&p(i), &p(i0)));
        dot(&c, &c).sqrt() / length
    });
    if off_line.is_nan() || off_line <= tol {
        return Shape::Line;
    }
    let normal = cross(&line, &sub(&p(i2), &p(i0)));
    let (_, far) = argmax(&|i| dot(&normal, &sub(&p(i), &p(i0))).abs());
    let (a, b, c) = (p(i0), p(i1), p(i2));
    let Some((side, i3)) = std::iter::once(far)
        .chain(0..n)
        .map(|i| (orient(&a, &b, &c, &p(i)), i))
        .find(|&(s, _)| s != 0.0)
    else {
        return Shape::Flat([i0, i1, i2]);
    };
    // Orient the base so that the fourth point lies below it, then close the tetrahedron.
    let (i1, i2) = if side > 0.0 { (i2, i1) } else { (i1, i2) };
    let mut faces: Vec<Face> = Vec::with_capacity(8 * n);
    for v in [[i0, i1, i2], [i0, i3, i1], [i1, i3, i2], [i2, i3, i0]] {
        faces.push(Face::new(x, v, scale));
    }
    for f in 0..4 {
        for k in 0..3 {
            let (a, b) = (faces[f].v[k], faces[f].v[(k + 1) % 3]);
            let g = (0..4)
                .find(|&g| g != f && faces[g].v.contains(&a) && faces[g].v.contains(&b))
                .expect("a tetrahedron's faces meet in pairs");
            faces[f].nb[k] = g;
        }
    }
    let rest: Vec<usize> = (0..n).filter(|i| ![i0, i1, i2, i3].contains(i)).collect();
    assign(x, &mut faces, 0..4, &rest);

    let mut pending: Vec<usize> = (0..4).collect();
    let mut state: Vec<u32> = Vec::with_capacity(8 * n);
    state.resize(4, 0); // 2 s: seen from the eye of step s, 2 s + 1: not
    let mut start_of = vec![usize::MAX; n]; // new face by the first vertex of its horizon edge
    let (mut visible, mut horizon, mut stack, mut orphans) = (vec![], vec![], vec![], vec![]);
    let mut step = 0u32;
    while let Some(f) = pending.pop() {
        if !faces[f].alive || faces[f].outside.is_empty() {
            continue;
        }
        step += 1;
        let (seen, unseen) = (2 * step, 2 * step + 1);
        let eye = faces[f]
            .outside
            .iter()
            .map(|&i| (faces[f].distance(&p(i)), i))
            .max_by(|s, t| s.0.total_cmp(&t.0))
            .expect("a face with outside points")
            .1;
        let e = p(eye);
        // The faces the eye sees (a disc, since the tests are exact) and their boundary.
        visible.clear();
        horizon.clear();
        state[f] = seen;
        visible.push(f);
        stack.push(f);
        while let Some(g) = stack.pop() {
            for k in 0..3 {
                let h = faces[g].nb[k];
                if state[h] != seen && state[h] != unseen {
                    if faces[h].sees(x, &e) {
                        state[h] = seen;
                        visible.push(h);
                        stack.push(h);
                    } else {
                        state[h] = unseen;
                    }
                }
                if state[h] == unseen {
                    horizon.push((g, k));
                }
            }
        }
        // The cone from the eye to the horizon.
        let first = faces.len();
        for &(g, k) in &horizon {
            let (a, b) = (faces[g].v[k], faces[g].v[(k + 1) % 3]);
            let out = faces[g].nb[k];
            let new = faces.len();
            let mut face = Face::new(x, [a, b, eye], scale);
            face.nb[0] = out;
            faces.push(face);
            state.push(0);
            let kk = faces[out].edge(b, a);
            faces[out].nb[kk] = new;
            start_of[a] = new;
        }
        for new in first..faces.len() {
            let next = start_of[faces[new].v[1]];
            faces[new].nb[1] = next;
            faces[next].nb[2] = new;
        }
        for &(g, k) in &horizon {
            start_of[faces[g].v[k]] = usize::MAX;
        }
        orphans.clear();
        for &g in &visible {
            faces[g].alive = false;
            orphans.extend(faces[g].outside.drain(..).filter(|&i| i != eye));
        }
        let created = first..faces.len();
        assign(x, &mut faces, created.clone(), &orphans);
        pending.extend(created.filter(|&g| !faces[g].outside.is_empty()));
    }

    // Compact the live faces.
    let mut index = vec![usize::MAX; faces.len()];
    let live: Vec<usize> = (0..faces.len()).filter(|&f| faces[f].alive).collect();
    for (new, &f) in live.iter().enumerate() {
        index[f] = new;
    }
    let mut is_vertex = vec![false; n];
    for &f in &live {
        faces[f].v.iter().for_each(|&i| is_vertex[i] = true);
    }
    Shape::Solid(Hull {
        vertices: (0..n).filter(|&i| is_vertex[i]).collect(),
        faces: live.iter().map(|&f| faces[f].v).collect(),
        neighbours: live
            .iter()
            .map(|&f| faces[f].nb.map(|g| index[g]))
            .collect(),
        normals: live
            .iter()
            .map(|&f| match faces[f].rounding {
                r if r <= 1e-13 => (faces[f].normal, r),
                _ => face_normal(x, faces[f].v, true),
            })
            .collect(),
    })
}

/// Checks that `hull` is a closed, consistently linked triangulation with every point of
/// `x` on or inside every face (exact tests); for tests.
#[cfg(test)]
pub(crate) fn check_hull(x: &[f64], hull: &Hull) -> Result<(), String> {
    for (f, v) in hull.faces.iter().enumerate() {
        for k in 0..3 {
            let g = hull.neighbours[f][k];
            let (a, b) = (v[k], v[(k + 1) % 3]);
            let back = (0..3).find(|&j| hull.faces[g][j] == b && hull.faces[g][(j + 1) % 3] == a);
            if back.is_none_or(|j| hull.neighbours[g][j] != f) {
                return Err(format!(
                    "face {f} {v:?} edge {k}: neighbour {g} {:?}",
                    hull.faces[g]
                ));
            }
        }
        let [a, b, c] = v.map(|i| point(x, i));
        if let Some(i) = (0..x.len() / 3).find(|&i| orient(&a, &b, &c, &point(x, i)) > 0.0) {
            return Err(format!("point {i} outside face {f} {v:?}"));
        }
    }
    // Euler: a closed triangulated sphere has F = 2V - 4 faces.
    if hull.faces.len() != 2 * hull.vertices.len() - 4 {
        return Err(format!(
            "{} faces, {} vertices",
            hull.faces.len(),
            hull.vertices.len()
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_orientation_against_integer_arithmetic() {
        // Integer points up to 2^40 near a common plane: the determinant's products reach
        // 2^123, far beyond a double's 53 bits, while i128 holds them exactly.
        let mut state = 7u64;
        let mut next = |m: i64| {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 20) as i64).rem_euclid(2 * m + 1) - m
        };
        let big = 1i64 << 38;
        let (mut zeros, mut disagreements) = (0, 0);
        for trial in 0..20_000 {
            let a: [i64; 3] = [next(big), next(big), next(big)];
            let u: [i64; 3] = [next(1 << 30), next(1 << 30), next(1 << 30)];
            let v: [i64; 3] = [next(1 << 30), next(1 << 30), next(1 << 30)];
            let (s, t) = (next(4), next(4));
            let wiggle = if trial % 3 == 0 { 0 } else { next(1) };
            let b = [0, 1, 2].map(|k| a[k] + u[k]);
            let c = [0, 1, 2].map(|k| a[k] + v[k]);
            let p = [0, 1, 2].map(|k| a[k] + s * u[k] + t * v[k] + if k == 2 { wiggle } else { 0 });
            let d = |q: [i64; 3]| [0, 1, 2].map(|k| (q[k] - a[k]) as i128);
            let (x, y, z) = (d(b), d(c), d(p));
            let exact = (x[1] * y[2] - x[2] * y[1]) * z[0]
                + (x[2] * y[0] - x[0] * y[2]) * z[1]
                + (x[0] * y[1] - x[1] * y[0]) * z[2];
            let f = |q: [i64; 3]| q.map(|v| v as f64);
            let got = orient(&f(a), &f(b), &f(c), &f(p));
            zeros += (exact == 0) as usize;
            let sign = (got > 0.0) as i128 - (got < 0.0) as i128;
            disagreements += (sign != exact.signum()) as usize;
            let slow = orient_exact(&f(a), &f(b), &f(c), &f(p));
            disagreements += (slow != exact.signum() as f64) as usize;
        }
        assert!(zeros > 5000);
        assert_eq!(disagreements, 0);
    }

    #[test]
    fn hulls_of_a_cube_grid_and_a_sphere_are_closed_and_convex() {
        let grid: Vec<f64> = (0..125)
            .flat_map(|c| [(c % 5) as f64, ((c / 5) % 5) as f64, (c / 25) as f64])
            .collect();
        let Shape::Solid(hull) = convex_hull(&grid) else {
            panic!("solid")
        };
        check_hull(&grid, &hull).unwrap();
        // Only the 8 corners are vertices (the rest lie on edges or facets).
        assert_eq!(hull.vertices.len(), 8);
        let sphere: Vec<f64> = (0..300)
            .flat_map(|i| {
                let z = 1.0 - (i as f64 + 0.5) / 150.0;
                let phi = 2.399963 * i as f64;
                let r = (1.0 - z * z).sqrt();
                [r * phi.cos(), r * phi.sin(), z]
            })
            .collect();
        let Shape::Solid(hull) = convex_hull(&sphere) else {
            panic!("solid")
        };
        check_hull(&sphere, &hull).unwrap();
        assert_eq!(hull.vertices.len(), 300);
        let flat = [
            0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 0.5, 0.2, 0.0,
        ];
        assert!(matches!(convex_hull(&flat), Shape::Flat(_)));
        let line = [0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0];
        assert!(matches!(convex_hull(&line), Shape::Line));
        assert!(matches!(convex_hull(&[1.0, 2.0, 3.0]), Shape::Line));
    }
}
