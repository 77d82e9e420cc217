//! A window's passage: an opening bounded in several directions, given as the infinite
//! prism `{y : e_i . y <= b_i}` whose faces are parallel to the travel direction (the
//! wall's normal `n`). A robot passes it translating along `n` exactly when, after some
//! translation in the wall's plane, every node lies in the prism (the polytope fit of eq. 8
//! with faces parallel to `n`; the nodes suffice since the prism is convex).
//!
//! The number a configuration is judged by is its *excess*: the least uniform offset `s`
//! such that some in-plane translation puts every node inside `{e_i . y <= b_i + s}`.
//! `s <= 0` is a fit with every node at least `-s` inside every face; for a slab (two
//! opposite faces, `h` apart) it would be `(width - h) / 2`, and its optimal translation
//! the slab centre of `morph`'s slab repair, so it is that repair's measure for windows.

use crate::error::{check_finite, check_len, InputError, Result};
use crate::geometry::{cross, dot, unit_direction};

/// Most faces a window may have: the exact excess enumerates triples of faces, `O(r^4)`.
pub const MAX_FACES: usize = 32;

/// Rows this far from perpendicular to the normal (relative) are refused.
const PERPENDICULAR_TOL: f64 = 1e-9;

/// A window's prism: unit in-plane face normals and offsets around a travel direction.
#[derive(Clone, Debug, PartialEq)]
pub struct Prism {
    normal: [f64; 3],
    /// Orthonormal in-plane axes; `basis[0] x basis[1] = normal`.
    basis: [[f64; 3]; 2],
    /// Unit face normals in `basis` coordinates and their offsets.
    faces: Vec<([f64; 2], f64)>,
    inradius: f64,
}

/// How far a configuration is from passing a [`Prism`], and where it passes best.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Excess {
    /// The least uniform offset of the faces that admits every node (<= 0: it fits).
    pub excess: f64,
    /// An in-plane translation attaining it: the centre of the optimal translations.
    pub translation: [f64; 3],
}

impl Prism {
    /// The prism of travel direction `normal` (3, any nonzero length) and faces `faces`
    /// (r rows of 3, each perpendicular to the normal, any nonzero length) with `offsets`
    /// (r): inside is `faces_i . y <= offsets_i`. It must be bounded (the face normals
    /// surround the normal) and have an interior; 3 to [`MAX_FACES`] faces.
    pub fn new(normal: &[f64], faces: &[f64], offsets: &[f64]) -> Result<Self> {
        let n = unit_direction("normal", normal)?;
        let r = check_len("faces", faces, 3, "3 components per face")?;
        check_finite("faces", faces)?;
        check_finite("offsets", offsets)?;
        if offsets.len() != r {
            return Err(InputError::new(
                "offsets",
                format!("has {} entries for the {r} faces", offsets.len()),
            ));
        }
        if !(3..=MAX_FACES).contains(&r) {
            return Err(InputError::new(
                "faces",
                format!("a window needs 3 to {MAX_FACES} faces, got {r}"),
            ));
        }
        let helper = if n[0].abs() < 0.9 {
            [1.0, 0.0, 0.0]
        } else {
            [0.0, 1.0, 0.0]
        };
        let u = unit_direction("normal", &cross(&n, &helper))?;
        let v = cross(&n, &u);
        let basis = [u, v];
        let mut rows = Vec::with_capacity(r);
        for (i, (row, &b)) in faces.chunks_exact(3).zip(offsets).enumerate() {
            let e = unit_direction("faces", row)
                .map_err(|e| InputError::new("faces", format!("face {i}: {}", e.problem)))?;
            if dot(&e, &n).abs() > PERPENDICULAR_TOL {
                return Err(InputError::new(
                    "faces",
                    format!(
                        "face {i} is not perpendicular to the normal (a window's faces are \
                         parallel to the travel direction)"
                    ),
                ));
            }
            let scale = row.iter().map(|x| x * x).sum::<f64>().sqrt();
            rows.push(([dot(&basis[0], &e), dot(&basis[1], &e)], b / scale));
        }
        // Bounded: no angular gap of pi or more between consecutive face normals.
        let mut angles: Vec<f64> = rows.iter().map(|(e, _)| e[1].atan2(e[0])).collect();
        angles.sort_by(f64::total_cmp);
        let wrap = angles[0] + std::f64::consts::TAU - angles[r - 1];
        let gap = angles.windows(2).map(|w| w[1] - w[0]).fold(wrap, f64::max);
        if gap >= std::f64::consts::PI - 1e-12 {
            return Err(InputError::new(
                "faces",
                "the window is unbounded (the face normals must surround the travel direction)",
            ));
        }
        let mut prism = Self {
            normal: n,
            basis,
            faces: rows,
            inradius: 0.0,
        };
        // The excess of one point is minus the largest inscribed circle's radius.
        let inradius = -prism.excess(&[0.0; 3]).excess;
        let scale = prism.faces.iter().fold(0.0_f64, |m, f| m.max(f.1.abs()));
        if inradius.is_nan() || inradius <= 1e-12 * scale.max(f64::MIN_POSITIVE) {
            return Err(InputError::new(
                "offsets",
                "the window has no interior (its faces leave no area open)",
            ));
        }
        prism.inradius = inradius;
        Ok(prism)
    }

    /// The unit travel direction.
    pub fn normal(&self) -> [f64; 3] {
        self.normal
    }

    /// Radius of the largest circle inside the window (half the gap of a slab).
    pub fn inradius(&self) -> f64 {
        self.inradius
    }

    /// Unit face normals in 3-D with their offsets.
    pub fn faces(&self) -> impl Iterator<Item = ([f64; 3], f64)> + '_ {
        self.faces.iter().map(|&(e, b)| (self.lift(e), b))
    }

    /// In-plane axes (`basis[0] x basis[1] = normal`): the free translation's columns.
    pub fn basis(&self) -> [[f64; 3]; 2] {
        self.basis
    }

    fn lift(&self, e: [f64; 2]) -> [f64; 3] {
        let [u, v] = self.basis;
        [
            e[0] * u[0] + e[1] * v[0],
            e[0] * u[1] + e[1] * v[1],
            e[0] * u[2] + e[1] * v[2],
        ]
    }

    /// The excess of the configuration `x` (3n, n >= 1) and its translation (see the
    /// module notes).
    ///
    /// A linear programme in the in-plane translation `t` and `s`: minimise `s` subject to
    /// `e_i . t - s <= c_i`, `c_i = b_i - max_k e_i . r_k`. It is bounded (the normals
    /// surround the plane), so an optimum sits where three independent constraints are
    /// active; it is found exactly by solving every triple and keeping the feasible one of
    /// least `s`, like `fitting::fit_polytope`. The optimal translations form a convex set
    /// (a point or a segment); the mean of its vertices is returned, so that a direction
    /// with room to spare is centred as the slab repair centres its slab.
    pub fn excess(&self, x: &[f64]) -> Excess {
        if x.iter().any(|v| !v.is_finite()) {
            // A diverged configuration passes nothing (max/min would skip its NaNs).
            return Excess {
                excess: f64::NAN,
                translation: [f64::NAN; 3],
            };
        }
        let lifted: Vec<[f64; 3]> = self.faces.iter().map(|f| self.lift(f.0)).collect();
        let rows: Vec<([f64; 2], f64)> = self
            .faces
            .iter()
            .zip(&lifted)
            .map(|(&(e, b), e3)| {
                let reach = x
                    .chunks_exact(3)
                    .map(|p| dot(e3, p))
                    .fold(f64::NEG_INFINITY, f64::max);
                (e, b - reach)
            })
            .collect();
        let length = rows
            .iter()
            .fold(x.iter().fold(1.0_f64, |m, v| m.max(v.abs())), |m, r| {
                m.max(r.1.abs())
            });
        let tol = 1e-12 * length;
        let worst = |t: [f64; 2]| {
            rows.iter()
                .map(|(e, c)| e[0] * t[0] + e[1] * t[1] - c)
                .fold(f64::NEG_INFINITY, f64::max)
        };
        let mut vertices: Vec<([f64; 2], f64)> = Vec::new();
        let r = rows.len();
        for i in 0..r {
            for j in i + 1..r {
                for k in j + 1..r {
                    let Some((t, s)) = solve_active([rows[i], rows[j], rows[k]]) else {
                        continue;
                    };
                    if worst(t) <= s + tol {
                        vertices.push((t, s));
                    }
                }
            }
        }
        let best = vertices.iter().map(|v| v.1).fold(f64::INFINITY, f64::min);
        // Distinct optimal vertices (several triples meet where more faces are active).
        let mut optimal: Vec<[f64; 2]> = Vec::new();
        for &(t, s) in &vertices {
            let seen = optimal
                .iter()
                .any(|o| (o[0] - t[0]).abs().max((o[1] - t[1]).abs()) <= tol);
            if s <= best + tol && !seen {
                optimal.push(t);
            }
        }
        let count = optimal.len().max(1) as f64;
        let t = optimal
            .iter()
            .fold([0.0; 2], |m, v| [m[0] + v[0] / count, m[1] + v[1] / count]);
        Excess {
            // The exact value at the chosen translation (a mean of optimal vertices).
            excess: worst(t),
            translation: self.lift(t).map(|v| v + 0.0),
        }
    }
}

/// `(t, s)` with `e . t - s = c` for three rows; None when they are (nearly) dependent.
fn solve_active(rows: [([f64; 2], f64); 3]) -> Option<([f64; 2], f64)> {
    // Cramer's rule on [e0 e1 -1] (t0 t1 s) = c.
    let m = rows.map(|(e, _)| [e[0], e[1], -1.0]);
    let c = rows.map(|(_, c)| c);
    let det3 = |m: [[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let det = det3(m);
    if det.is_nan() || det.abs() <= 1e-12 {
        return None;
    }
    let column = |col: usize| {
        let mut a = m;
        (0..3).for_each(|row| a[row][col] = c[row]);
        det3(a) / det
    };
    Some(([column(0), column(1)], column(2)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::width;

    /// The rectangle |y| <= hy/2, |z| <= hz/2 travelled along x.
    fn rectangle(hy: f64, hz: f64) -> Prism {
        let faces = [0.0, 1.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, -1.0];
        let offsets = [hy / 2.0, hy / 2.0, hz / 2.0, hz / 2.0];
        Prism::new(&[1.0, 0.0, 0.0], &faces, &offsets).unwrap()
    }

    #[test]
    fn a_rectangle_is_two_slabs() {
        let p = rectangle(0.4, 0.6);
        assert!((p.inradius() - 0.2).abs() < 1e-15);
        // Deterministic scattered points: the excess is the larger of the slab excesses.
        for seed in 0..20 {
            let x: Vec<f64> = (0..36)
                .map(|i| ((i * 7 + seed * 13) as f64 * 0.618).sin() * 0.3 + 0.1)
                .collect();
            let (wy, wz) = (width(&x, &[0.0, 1.0, 0.0]), width(&x, &[0.0, 0.0, 1.0]));
            let e = p.excess(&x);
            let want = f64::max((wy - 0.4) / 2.0, (wz - 0.6) / 2.0);
            assert!((e.excess - want).abs() < 1e-12, "{} vs {want}", e.excess);
            assert_eq!(e.translation[0], 0.0, "no move along the travel direction");
            // Moved by the translation, every node is within the excess of every face.
            for (f, b) in p.faces() {
                for q in x.chunks_exact(3) {
                    let y = [
                        q[0] + e.translation[0],
                        q[1] + e.translation[1],
                        q[2] + e.translation[2],
                    ];
                    assert!(dot(&f, &y) <= b + e.excess + 1e-12);
                }
            }
        }
    }

    #[test]
    fn the_centre_of_the_optimal_translations_centres_the_loose_direction() {
        // Nodes 0.5 tall (tight in z: excess 0.1 over 0.3) and 0.2 wide in y within 1.0.
        let p = rectangle(1.0, 0.3);
        let x = [0.0, 0.3, 0.1, 0.0, 0.5, -0.4, 0.0, 0.4, 0.1];
        let e = p.excess(&x);
        assert!((e.excess - 0.1).abs() < 1e-12);
        assert!(
            (e.translation[1] + 0.4).abs() < 1e-12,
            "{:?}",
            e.translation
        );
        assert!(
            (e.translation[2] - 0.15).abs() < 1e-12,
            "{:?}",
            e.translation
        );
    }

    #[test]
    fn bad_prisms_name_the_field() {
        let n = [0.0, 0.0, 1.0];
        let square = [1.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, -1.0, 0.0];
        let bad = |normal: &[f64], faces: &[f64], offsets: &[f64]| {
            Prism::new(normal, faces, offsets).unwrap_err().argument
        };
        assert_eq!(bad(&[0.0; 3], &square, &[1.0; 4]), "normal");
        assert_eq!(bad(&n, &square[..9], &[1.0; 3]), "faces"); // unbounded: a half-strip
        assert_eq!(bad(&n, &square[..6], &[1.0; 2]), "faces"); // a slab: too few faces
        assert_eq!(bad(&n, &square, &[1.0; 3]), "offsets");
        assert_eq!(bad(&n, &square, &[1.0, -1.0, 1.0, 1.0]), "offsets"); // zero area
        assert_eq!(bad(&n, &square, &[1.0, -2.0, 1.0, 1.0]), "offsets"); // empty
        let mut tilted = square;
        tilted[2] = 0.1;
        assert_eq!(bad(&n, &tilted, &[1.0; 4]), "faces");
        assert_eq!(bad(&n, &[f64::NAN; 12], &[1.0; 4]), "faces");
        let square_prism = Prism::new(&n, &square, &[1.0; 4]).unwrap();
        assert!(square_prism.excess(&[0.0, f64::NAN, 0.0]).excess.is_nan());
        let many: Vec<f64> = (0..33)
            .flat_map(|k| {
                let t = k as f64 * std::f64::consts::TAU / 33.0;
                [t.cos(), t.sin(), 0.0]
            })
            .collect();
        assert_eq!(bad(&n, &many, &[1.0; 33]), "faces");
        // Offsets of any scale, rows of any length: the same prism.
        let scaled: Vec<f64> = square.iter().map(|v| 2.0 * v).collect();
        let p = Prism::new(&n, &scaled, &[2.0; 4]).unwrap();
        assert_eq!(p, Prism::new(&n, &square, &[1.0; 4]).unwrap());
    }
}
