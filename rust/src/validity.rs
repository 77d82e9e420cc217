//! Physical validity of a configuration beyond equilibrium and stability: what a real robot
//! can do that the linear member law alone does not enforce.
//!
//! With the linear law a cable shorter than its rest length pushes; a real cable goes slack.
//! An actuator reaches only its range, and a passive member keeps its rest length. Rods are
//! bars with a radius: two rods closer than two radii would pass through each other.

use crate::energy::member_vector;
use crate::error::{InputError, Result};
use crate::geometry::{dot, sub};
use crate::structure::{Member, MemberKind, Structure};

/// Relative round-off allowed on a cable's length: a cable this close to its rest length
/// carries a force below the solver's tolerance either way.
const TAUT_RTOL: f64 = 1e-12;

/// Per member of `x`, whether it is a cable shorter than its rest length: under the
/// linear law it pushes, under the tension-only law it is slack (a cable cannot push).
/// Rods are never flagged; a NaN length (diverged) counts as slack.
///
/// Not [`crate::energy::is_slack`], the force law's own test (no force in a tension-only
/// cable shorter than its rest length): this one is a check of a result, law-independent,
/// with a round-off allowance.
pub fn slack_flags(structure: &Structure, rest: &[f64], x: &[f64]) -> Vec<bool> {
    let members = structure.members().iter().zip(rest);
    members
        .map(|(m, &rho)| shorter_than_rest(x, m, rho))
        .collect()
}

fn shorter_than_rest(x: &[f64], m: &Member, rho: f64) -> bool {
    let (_, l) = member_vector(x, m.nodes[0], m.nodes[1]);
    let taut = l >= rho * (1.0 - TAUT_RTOL); // false for a NaN length: it counts as slack
    m.kind == MemberKind::Cable && !taut
}

/// The members flagged by [`slack_flags`], in member order.
pub fn slack_cables(structure: &Structure, rest: &[f64], x: &[f64]) -> Vec<usize> {
    let flags = slack_flags(structure, rest, x);
    (0..flags.len()).filter(|&k| flags[k]).collect()
}

/// [`slack_flags`] of every sample of a batch (`B * m` rest lengths, `B * 3n` positions),
/// flat, sample-major.
pub fn slack_flags_batch(structure: &Structure, rest: &[f64], x: &[f64]) -> Vec<bool> {
    let (m, dof) = (structure.num_members(), structure.dof());
    rest.chunks_exact(m)
        .zip(x.chunks_exact(dof))
        .flat_map(|(r, p)| slack_flags(structure, r, p))
        .collect()
}

/// Every cable of `x` at or above its rest length.
pub fn cables_taut(structure: &Structure, rest: &[f64], x: &[f64]) -> bool {
    let mut members = structure.members().iter().zip(rest);
    !members.any(|(m, &rho)| shorter_than_rest(x, m, rho))
}

/// Actuator range `(low, high)` of every actuated rest length: `0 <= low < high`.
pub fn check_bounds(argument: &str, bounds: (f64, f64)) -> Result<()> {
    if bounds.0 >= 0.0 && bounds.0 < bounds.1 {
        return Ok(());
    }
    Err(InputError::new(
        argument,
        format!("must satisfy 0 <= low < high, got {bounds:?}"),
    ))
}

/// `limits` of the actuated rest lengths (`argument` names them), valid bounds that hold
/// every actuated nominal rest length: the nominal shape, where every certificate starts,
/// must be reachable.
pub fn check_limits(structure: &Structure, argument: &str, limits: (f64, f64)) -> Result<()> {
    check_bounds(argument, limits)?;
    let outside = structure
        .members()
        .iter()
        .enumerate()
        .find(|(_, m)| m.actuated && !(limits.0..=limits.1).contains(&m.rest_length));
    match outside {
        Some((k, m)) => Err(InputError::new(
            argument,
            format!(
                "{limits:?} excludes member {k}'s nominal rest length {} (the nominal shape \
                 must be reachable)",
                m.rest_length
            ),
        )),
        None => Ok(()),
    }
}

/// Rest lengths that the actuators can hold: every actuated one within `bounds`, every
/// passive one at the structure's rest length (no actuator changes it).
pub fn actuatable(structure: &Structure, rest: &[f64], bounds: (f64, f64)) -> bool {
    structure.members().iter().zip(rest).all(|(m, &rho)| {
        if m.actuated {
            (bounds.0..=bounds.1).contains(&rho)
        } else {
            rho == m.rest_length
        }
    })
}

/// The nearest rest lengths that the actuators can hold (see [`actuatable`]): actuated
/// ones clamped into `bounds`, passive ones reset to the structure's.
pub fn project_actuatable(structure: &Structure, rest: &mut [f64], bounds: (f64, f64)) {
    for (m, rho) in structure.members().iter().zip(rest.iter_mut()) {
        *rho = if m.actuated {
            rho.clamp(bounds.0, bounds.1)
        } else {
            m.rest_length
        };
    }
}

/// Closest points of two segments `p0 p1` and `q0 q1`: the distance and the parameters
/// `s`, `t` in `[0, 1]` of the points `p0 + s (p1 - p0)` and `q0 + t (q1 - q0)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SegmentGap {
    pub distance: f64,
    pub s: f64,
    pub t: f64,
}

/// Exact distance between segments `p0 p1` and `q0 q1` (3 values each): the minimum of
/// `|p(s) - q(t)|` over the square `[0, 1]^2`, a convex quadratic. Its minimum is the
/// interior stationary point when that lies in the square, else on one of the square's
/// four edges, each a point-to-segment problem solved in closed form; all candidates are
/// compared, so parallel and nearly parallel segments (an ill-conditioned interior point)
/// and zero-length segments come out exact too.
pub fn segment_distance(p0: &[f64], p1: &[f64], q0: &[f64], q1: &[f64]) -> SegmentGap {
    let (d1, d2) = (sub(p1, p0), sub(q1, q0));
    let (a, e) = (dot(&d1, &d1), dot(&d2, &d2));
    let gap2 = |s: f64, t: f64| {
        let g: [f64; 3] = [0, 1, 2].map(|k| p0[k] + s * d1[k] - q0[k] - t * d2[k]);
        dot(&g, &g)
    };
    // Parameter in [0, 1] of the point of `o + u d` nearest to `p` (0 for a point).
    let nearest = |p: &[f64], o: &[f64], d: &[f64; 3], len2: f64| {
        if len2 > 0.0 {
            (dot(&sub(p, o), d) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        }
    };
    let mut candidates = vec![
        (0.0, nearest(p0, q0, &d2, e)),
        (1.0, nearest(p1, q0, &d2, e)),
        (nearest(q0, p0, &d1, a), 0.0),
        (nearest(q1, p0, &d1, a), 1.0),
    ];
    let (r, b) = (sub(p0, q0), dot(&d1, &d2));
    let denom = a * e - b * b;
    if denom > 1e-12 * a * e {
        let (c, f) = (dot(&d1, &r), dot(&d2, &r));
        let (s, t) = ((b * f - c * e) / denom, (a * f - b * c) / denom);
        if (0.0..=1.0).contains(&s) && (0.0..=1.0).contains(&t) {
            candidates.push((s, t));
        }
    }
    let (s, t, d2min) = candidates
        .into_iter()
        .map(|(s, t)| (s, t, gap2(s, t)))
        .min_by(|u, v| u.2.total_cmp(&v.2))
        .unwrap_or((0.0, 0.0, f64::NAN));
    SegmentGap {
        distance: d2min.sqrt(),
        s,
        t,
    }
}

/// The closest pair of rods of a configuration: member indices and their segment gap.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RodGap {
    pub rods: [usize; 2],
    pub gap: SegmentGap,
}

/// The gap of every pair of [`Structure::rod_pairs`] in `x` (3n values).
pub fn rod_gaps(structure: &Structure, x: &[f64]) -> Vec<RodGap> {
    let members = structure.members();
    let node = |i: usize| &x[3 * i..3 * i + 3];
    structure
        .rod_pairs()
        .into_iter()
        .map(|(j, k)| {
            let ([p0, p1], [q0, q1]) = (members[j].nodes, members[k].nodes);
            RodGap {
                rods: [j, k],
                gap: segment_distance(node(p0), node(p1), node(q0), node(q1)),
            }
        })
        .collect()
}

/// The two rods of `x` that come closest; None with fewer than two rods apart.
pub fn closest_rods(structure: &Structure, x: &[f64]) -> Option<RodGap> {
    rod_gaps(structure, x)
        .into_iter()
        .min_by(|u, v| u.gap.distance.total_cmp(&v.gap.distance))
}

/// Gradient of a rod pair's distance in the node positions: `(node, d distance / d node)`
/// for the four end nodes. At the closest points the distance is stationary in `s` and
/// `t`, so only the end points' weights `(1 - s, s)` and `(1 - t, t)` carry the unit
/// vector between the closest points. None when the rods touch (no direction).
pub fn rod_gap_gradient(
    structure: &Structure,
    x: &[f64],
    rod: &RodGap,
) -> Option<[(usize, [f64; 3]); 4]> {
    let members = structure.members();
    let ([p0, p1], [q0, q1]) = (members[rod.rods[0]].nodes, members[rod.rods[1]].nodes);
    let (s, t, d) = (rod.gap.s, rod.gap.t, rod.gap.distance);
    if d.is_nan() || d <= 0.0 {
        return None;
    }
    let at =
        |a: usize, b: usize, u: f64, k: usize| x[3 * a + k] + u * (x[3 * b + k] - x[3 * a + k]);
    let n: [f64; 3] = [0, 1, 2].map(|k| (at(p0, p1, s, k) - at(q0, q1, t, k)) / d);
    let scaled = |w: f64| n.map(|v| w * v);
    Some([
        (p0, scaled(1.0 - s)),
        (p1, scaled(s)),
        (q0, scaled(t - 1.0)),
        (q1, scaled(-t)),
    ])
}

/// Smallest distance between two rods' axes in `x` (infinite with fewer than two rods).
pub fn min_rod_distance(structure: &Structure, x: &[f64]) -> f64 {
    closest_rods(structure, x).map_or(f64::INFINITY, |g| g.gap.distance)
}

/// No two rods of `x` closer than two rod radii (always true for radius 0: no rule).
/// A NaN distance (diverged) is not clear.
pub fn rods_clear(structure: &Structure, x: &[f64]) -> bool {
    let r = structure.rod_radius();
    r == 0.0 || min_rod_distance(structure, x) >= 2.0 * r
}

/// [`min_rod_distance`] of every configuration of `positions` (B * 3n) on std threads.
pub fn min_rod_distances(structure: &Structure, positions: &[f64], threads: usize) -> Vec<f64> {
    let dof = structure.dof();
    crate::batch::map_batch(
        positions.len() / dof,
        threads,
        || (),
        |_, b| min_rod_distance(structure, &positions[b * dof..(b + 1) * dof]),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::presets::six_bar;

    #[test]
    fn the_nominal_shape_is_taut_and_a_cable_longer_than_its_span_is_slack() {
        let s = six_bar();
        let x = s.nominal_positions();
        let mut rest = s.rest_lengths();
        assert!(cables_taut(&s, &rest, x));
        // Cable 3 at 0.2989 in the nominal shape: a rest length of 0.31 makes it push.
        rest[3] = 0.31;
        assert_eq!(slack_cables(&s, &rest, x), vec![3]);
        // Rods are allowed to be shorter than their rest length (they push by design).
        assert!(cables_taut(&s, &s.rest_lengths(), x));
        assert!(s.rest_lengths()[24..].iter().all(|&r| r == 0.5));
    }

    #[test]
    fn projection_lands_in_the_actuator_range_and_keeps_passive_members() {
        let s = six_bar();
        let bounds = (0.2, 0.3);
        let mut rest = s.rest_lengths();
        rest[0] = 0.1;
        rest[1] = 0.4;
        rest[25] = 0.7;
        assert!(!actuatable(&s, &rest, bounds));
        project_actuatable(&s, &mut rest, bounds);
        assert!(actuatable(&s, &rest, bounds));
        assert_eq!((rest[0], rest[1], rest[25]), (0.2, 0.3, 0.5));
        assert!(check_bounds("bounds", (0.3, 0.2)).is_err());
        assert!(check_bounds("bounds", (-0.1, 0.2)).is_err());
        assert!(check_bounds("bounds", (0.0, f64::INFINITY)).is_ok());
    }

    /// Distance of segments by ternary search in s of the exact point-to-segment distance
    /// (convex in s): an independent estimate.
    fn brute(p0: &[f64], p1: &[f64], q0: &[f64], q1: &[f64]) -> f64 {
        let at = |a: &[f64], b: &[f64], u: f64| -> [f64; 3] {
            [
                a[0] + u * (b[0] - a[0]),
                a[1] + u * (b[1] - a[1]),
                a[2] + u * (b[2] - a[2]),
            ]
        };
        // Point to segment written out on its own (not through `segment_distance`).
        let point_seg = |p: [f64; 3]| {
            let d: Vec<f64> = (0..3).map(|i| q1[i] - q0[i]).collect();
            let dd: f64 = d.iter().map(|v| v * v).sum();
            let t = if dd == 0.0 {
                0.0
            } else {
                ((0..3).map(|i| (p[i] - q0[i]) * d[i]).sum::<f64>() / dd).clamp(0.0, 1.0)
            };
            (0..3)
                .map(|i| (p[i] - q0[i] - t * d[i]).powi(2))
                .sum::<f64>()
                .sqrt()
        };
        let f = |s: f64| point_seg(at(p0, p1, s));
        let (mut lo, mut hi) = (0.0, 1.0);
        for _ in 0..200 {
            let (m1, m2) = (lo + (hi - lo) / 3.0, hi - (hi - lo) / 3.0);
            if f(m1) <= f(m2) {
                hi = m2;
            } else {
                lo = m1;
            }
        }
        f(0.5 * (lo + hi))
    }

    #[test]
    fn segment_distance_matches_known_cases() {
        let d = |p0: [f64; 3], p1: [f64; 3], q0: [f64; 3], q1: [f64; 3]| {
            segment_distance(&p0, &p1, &q0, &q1)
        };
        // Crossing perpendicular segments at height 2: distance 2, at both midpoints.
        let g = d(
            [-1.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, -1.0, 2.0],
            [0.0, 1.0, 2.0],
        );
        assert!((g.distance - 2.0).abs() < 1e-15 && g.s == 0.5 && g.t == 0.5);
        // Intersecting: 0.
        let g = d(
            [-1.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.3, -1.0, 0.0],
            [0.3, 1.0, 0.0],
        );
        assert!(g.distance < 1e-15);
        // Parallel, overlapping: the line distance 1; parallel, apart along the axis: the
        // end points' distance sqrt(1 + 1).
        let g = d([0.0; 3], [2.0, 0.0, 0.0], [1.0, 1.0, 0.0], [3.0, 1.0, 0.0]);
        assert!((g.distance - 1.0).abs() < 1e-15);
        let g = d([0.0; 3], [1.0, 0.0, 0.0], [2.0, 1.0, 0.0], [3.0, 1.0, 0.0]);
        assert!((g.distance - 2f64.sqrt()).abs() < 1e-15);
        // Anti-parallel, apart: the same.
        let g = d([0.0; 3], [1.0, 0.0, 0.0], [3.0, 1.0, 0.0], [2.0, 1.0, 0.0]);
        assert!((g.distance - 2f64.sqrt()).abs() < 1e-15);
        // Collinear, apart: the gap between the ends.
        let g = d([0.0; 3], [1.0, 0.0, 0.0], [1.5, 0.0, 0.0], [4.0, 0.0, 0.0]);
        assert!((g.distance - 0.5).abs() < 1e-15);
        // A point and a segment; two points.
        let g = d([0.5, 3.0, 0.0], [0.5, 3.0, 0.0], [0.0; 3], [1.0, 0.0, 0.0]);
        assert!((g.distance - 3.0).abs() < 1e-15 && g.t == 0.5);
        let g = d([1.0, 2.0, 2.0], [1.0, 2.0, 2.0], [0.0; 3], [0.0; 3]);
        assert_eq!(g.distance, 3.0);
    }

    #[test]
    fn segment_distance_matches_an_independent_search_on_random_segments() {
        let mut state = 0x9e37_79b9_7f4a_7c15_u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        for case in 0..3000 {
            let mut v: Vec<[f64; 3]> = (0..4).map(|_| [next(), next(), next()]).collect();
            match case % 4 {
                // Parallel (and sometimes overlapping), nearly parallel, degenerate.
                1 => {
                    let shift = [next() * 0.3, next() * 0.3, next() * 0.3];
                    let k = next();
                    v[2] = [v[0][0] + shift[0], v[0][1] + shift[1], v[0][2] + shift[2]];
                    v[3] = [0, 1, 2].map(|a| v[2][a] + k * (v[1][a] - v[0][a]));
                }
                2 => v[3] = [0, 1, 2].map(|a| v[2][a] + (v[1][a] - v[0][a]) + 1e-9 * next()),
                3 => v[1] = v[0],
                _ => {}
            }
            let g = segment_distance(&v[0], &v[1], &v[2], &v[3]);
            let want = brute(&v[0], &v[1], &v[2], &v[3]);
            assert!(
                (g.distance - want).abs() <= 1e-9,
                "case {case}: {} vs {want}",
                g.distance
            );
            // The stated parameters give the stated distance.
            let p: Vec<f64> = (0..3)
                .map(|a| v[0][a] + g.s * (v[1][a] - v[0][a]))
                .collect();
            let q: Vec<f64> = (0..3)
                .map(|a| v[2][a] + g.t * (v[3][a] - v[2][a]))
                .collect();
            let back = segment_distance(&p, &p, &q, &q).distance;
            assert!((back - g.distance).abs() <= 1e-12);
        }
    }

    #[test]
    fn the_gap_gradient_matches_finite_differences() {
        let s = six_bar();
        let mut x = s.nominal_positions().to_vec();
        for (k, v) in x.iter_mut().enumerate() {
            *v += 0.03 * ((k as f64) * 1.7).sin();
        }
        for rod in rod_gaps(&s, &x) {
            let grad = rod_gap_gradient(&s, &x, &rod).expect("rods apart");
            for (node, g) in grad {
                for axis in 0..3 {
                    let h = 1e-6;
                    let mut moved = x.clone();
                    moved[3 * node + axis] += h;
                    let up = rod_gaps(&s, &moved)
                        .into_iter()
                        .find(|r| r.rods == rod.rods);
                    moved[3 * node + axis] -= 2.0 * h;
                    let down = rod_gaps(&s, &moved)
                        .into_iter()
                        .find(|r| r.rods == rod.rods);
                    let fd = (up.unwrap().gap.distance - down.unwrap().gap.distance) / (2.0 * h);
                    assert!(
                        (fd - g[axis]).abs() < 1e-6,
                        "{:?} node {node}: {fd} vs {}",
                        rod.rods,
                        g[axis]
                    );
                }
            }
        }
    }

    #[test]
    fn the_nominal_six_bar_keeps_its_rods_apart_under_any_rigid_motion() {
        let s = six_bar();
        let x = s.nominal_positions();
        let d = min_rod_distance(&s, x);
        // The independent search over every rod pair (the six rods share no node).
        let rods: Vec<[usize; 2]> = s.members()[24..].iter().map(|m| m.nodes).collect();
        let node = |i: usize| &x[3 * i..3 * i + 3];
        let mut want = f64::INFINITY;
        for (a, p) in rods.iter().enumerate() {
            for q in &rods[a + 1..] {
                want = want.min(brute(node(p[0]), node(p[1]), node(q[0]), node(q[1])));
            }
        }
        assert_eq!(s.rod_pairs().len(), 15);
        assert!((d - want).abs() < 1e-9 && d > 0.1, "{d} vs {want}");
        assert!(rods_clear(&s, x) && d > 2.0 * s.rod_radius());
        let (c, sn) = (0.6_f64.cos(), 0.6_f64.sin());
        let moved: Vec<f64> = x
            .chunks_exact(3)
            .flat_map(|p| {
                [
                    c * p[0] - sn * p[1] + 3.0,
                    sn * p[0] + c * p[1] - 1.0,
                    p[2] + 7.0,
                ]
            })
            .collect();
        assert!((min_rod_distance(&s, &moved) - d).abs() < 1e-12);
        let batch = [x.to_vec(), moved].concat();
        let both = min_rod_distances(&s, &batch, 2);
        assert!(both.len() == 2 && (both[0] - both[1]).abs() < 1e-12);
    }

    fn unit(v: [f64; 3]) -> [f64; 3] {
        let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        v.map(|c| c / n)
    }

    /// Certificates at 70% of the nominal width along `count` directions.
    fn narrow(s: &Structure, count: usize) -> Vec<([f64; 3], f64, crate::morph::MorphOutcome)> {
        use crate::equilibrium::Workspace;
        use crate::morph::{certify, MorphSettings};
        let settings = MorphSettings::for_structure(s);
        let mut ws = Workspace::new(s);
        (0..count)
            .map(|k| {
                let t = k as f64;
                let a = unit([(1.3 * t).sin(), (0.7 * t).cos(), 0.4 + (2.1 * t).sin()]);
                let h = 0.7 * crate::geometry::width(s.nominal_positions(), &a);
                let out = certify(s, &s.rest_lengths(), None, &a, h, &settings, &mut ws);
                (a, h, out)
            })
            .collect()
    }

    #[test]
    fn certificates_keep_rods_two_radii_apart_on_every_step_where_without_the_rule_they_do_not() {
        use crate::equilibrium::{SolverSettings, Workspace};
        use crate::morph::replay;
        let r = 0.05;
        let free = six_bar().with_rules(Some(0.0), None).unwrap();
        let ruled = six_bar().with_rules(Some(r), None).unwrap();
        // Without the rule some certificates bring rods closer than 2r: the rule binds.
        let crossing = narrow(&free, 12)
            .iter()
            .filter(|(_, _, o)| o.fitted && min_rod_distance(&free, &o.positions) < 2.0 * r)
            .count();
        assert!(crossing >= 3, "{crossing} of 12 bring rods within 2r");
        let mut ws = Workspace::new(&ruled);
        let mut fitted = 0;
        for (a, h, out) in narrow(&ruled, 12) {
            assert!(out.stable, "{out:?}");
            fitted += usize::from(out.fitted);
            assert!(!out.fitted || out.measure <= h);
            // Independent replay: every step's rods at least 2r apart.
            let bounds = ruled.actuator_limits();
            let again = replay(
                &ruled,
                &out.path,
                &a,
                bounds,
                &SolverSettings::default(),
                &mut ws,
            );
            assert!(again.valid());
            for x in again.positions.chunks_exact(ruled.dof()) {
                assert!(min_rod_distance(&ruled, x) >= 2.0 * r);
            }
        }
        assert!(fitted >= 2, "{fitted} of 12 fitted with the rule");
    }

    #[test]
    fn inverse_kinematics_refuses_rods_closer_than_two_radii() {
        use crate::equilibrium::Workspace;
        use crate::kinematics::{inverse_kinematics, IkSettings};
        let free = six_bar().with_rules(Some(0.0), None).unwrap();
        let (_, _, close) = narrow(&free, 12)
            .into_iter()
            .min_by(|u, v| {
                let d = |o: &crate::morph::MorphOutcome| min_rod_distance(&free, &o.positions);
                d(&u.2).total_cmp(&d(&v.2))
            })
            .unwrap();
        let d = min_rod_distance(&free, &close.positions);
        let ruled = six_bar().with_rules(Some(0.6 * d), None).unwrap();
        // Target: every node of the close configuration.
        let dof = ruled.dof();
        let c: Vec<f64> = (0..dof * dof)
            .map(|k| f64::from(u8::from(k / dof == k % dof)))
            .collect();
        let mut ws = Workspace::new(&ruled);
        for (model, reachable) in [(&free, true), (&ruled, false)] {
            let settings = IkSettings::for_structure(model);
            let out = inverse_kinematics(
                model,
                &close.positions,
                &c,
                &model.rest_lengths(),
                &settings,
                &mut ws,
            );
            assert!(out.stable);
            assert!(rods_clear(model, &out.positions));
            assert_eq!(out.converged, reachable, "residual {}", out.residual);
            // Started at the close configuration itself, IK with the rule does not move.
            let start = inverse_kinematics(
                model,
                &close.positions,
                &c,
                &close.rest_lengths,
                &settings,
                &mut ws,
            );
            assert_eq!(
                (start.stable, start.iterations > 0 || start.converged),
                (reachable, reachable)
            );
        }
    }
}
