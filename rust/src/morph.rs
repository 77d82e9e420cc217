//! Certified morphing: a configuration verified to fit an opening, or a clear "cannot fit".
//!
//! A proposal (e.g. the network's rest lengths) is solved from the nominal configuration
//! and checked: converged, stable, width along `a` at most `h`. When the check fails the
//! actuated rest lengths are repaired by Levenberg-Marquardt on the slab violations: with
//! `s_k = a . r_k` and the slab centre `c` free, every node outside `[c - h'/2, c + h'/2]`
//! (`h' = (1 - margin) h`) contributes a residual, linearised with the implicit-function
//! Jacobian of `sensitivity`. Each trial is solved warm-started from the last accepted
//! equilibrium (one branch, quasi-static) and accepted only when stable and narrower. If
//! the proposal cannot be repaired, the same is tried from a fallback (the nearest fitting
//! pool configuration).

use crate::equilibrium::{solve, SolverSettings, Workspace};
use crate::geometry::width;
use crate::sensitivity::equilibrium_jacobian;
use crate::structure::Structure;
use nalgebra::{DMatrix, DVector};

#[derive(Clone, Debug)]
pub struct MorphSettings {
    /// Repairs aim at a width of `(1 - margin) h`, leaving clearance.
    pub margin: f64,
    /// Repair iterations per start.
    pub max_iter: usize,
    /// Bounds of every actuated rest length (actuator range).
    pub bounds: (f64, f64),
    pub solver: SolverSettings,
}

impl Default for MorphSettings {
    fn default() -> Self {
        Self {
            margin: 0.01,
            max_iter: 40,
            bounds: (1e-3, f64::INFINITY),
            solver: SolverSettings::default(),
        }
    }
}

/// Where a verified configuration came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MorphSource {
    /// The proposal fitted as it was.
    Proposal,
    /// The proposal, repaired.
    Repaired,
    /// The fallback fitted as it was.
    Fallback,
    /// The fallback, repaired.
    FallbackRepaired,
    /// Nothing fitted; the result is the narrowest stable configuration reached.
    CannotFit,
}

impl MorphSource {
    /// The snake_case name that crosses into Python.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Proposal => "proposal",
            Self::Repaired => "repaired",
            Self::Fallback => "fallback",
            Self::FallbackRepaired => "fallback_repaired",
            Self::CannotFit => "cannot_fit",
        }
    }
}

#[derive(Clone, Debug)]
pub struct MorphOutcome {
    pub rest_lengths: Vec<f64>,
    /// Body-frame equilibrium.
    pub positions: Vec<f64>,
    pub width: f64,
    pub fitted: bool,
    pub stable: bool,
    pub source: MorphSource,
    /// Repair iterations spent in total.
    pub iterations: usize,
}

struct Candidate {
    rest: Vec<f64>,
    x: Vec<f64>,
    width: f64,
}

/// Solves `rest` from `start`; None unless converged and stable.
fn equilibrium(
    structure: &Structure,
    rest: Vec<f64>,
    start: &[f64],
    a: &[f64; 3],
    settings: &SolverSettings,
    ws: &mut Workspace,
) -> Option<Candidate> {
    let mut x = start.to_vec();
    let report = solve(structure, &rest, &mut x, settings, ws);
    (report.converged && report.stable).then(|| Candidate {
        width: width(&x, a),
        rest,
        x,
    })
}

/// Narrows `c` along `a` until its width is at most `(1 - margin) h` or no step helps.
fn repair(
    structure: &Structure,
    mut c: Candidate,
    a: &[f64; 3],
    h: f64,
    settings: &MorphSettings,
    ws: &mut Workspace,
) -> (Candidate, usize) {
    let actuated = structure.actuated_indices();
    let (k, dof) = (actuated.len(), structure.dof());
    let goal = (1.0 - settings.margin) * h;
    let mut damping: f64 = 1e-4;
    let mut iterations = 0;
    while c.width > goal && iterations < settings.max_iter {
        iterations += 1;
        let Some(jac) = equilibrium_jacobian(structure, &c.rest, &c.x, &actuated, ws) else {
            break;
        };
        let s: Vec<f64> =
            c.x.chunks_exact(3)
                .map(|p| a[0] * p[0] + a[1] * p[1] + a[2] * p[2])
                .collect();
        let (lo, hi) = s
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, u), &v| {
                (l.min(v), u.max(v))
            });
        let centre = 0.5 * (lo + hi);
        // Rows: d s_node / d u (k entries), then -1 for the free slab centre.
        let mut rows: Vec<(usize, f64)> = Vec::new();
        for (node, &v) in s.iter().enumerate() {
            if v > centre + 0.5 * goal {
                rows.push((node, centre + 0.5 * goal - v));
            } else if v < centre - 0.5 * goal {
                rows.push((node, centre - 0.5 * goal - v));
            }
        }
        let jm = DMatrix::from_fn(rows.len(), k + 1, |r, col| {
            if col == k {
                return -1.0;
            }
            let node = rows[r].0;
            (0..3)
                .map(|ax| a[ax] * jac[col * dof + 3 * node + ax])
                .sum()
        });
        let residual = DVector::from_iterator(rows.len(), rows.iter().map(|r| r.1));
        let jtj = jm.transpose() * &jm;
        let jtr = jm.transpose() * residual;
        let scale = jtj.diagonal().max().max(f64::MIN_POSITIVE);
        let mut accepted = false;
        while damping < 1e8 {
            let system = &jtj + DMatrix::identity(k + 1, k + 1) * (damping * scale);
            let Some(step) = system.cholesky().map(|f| f.solve(&jtr)) else {
                damping *= 10.0;
                continue;
            };
            let mut rest = c.rest.clone();
            for (col, &m) in actuated.iter().enumerate() {
                rest[m] = (rest[m] + step[col]).clamp(settings.bounds.0, settings.bounds.1);
            }
            match equilibrium(structure, rest, &c.x, a, &settings.solver, ws) {
                Some(trial) if trial.width < c.width => {
                    c = trial;
                    damping = (damping / 3.0).max(1e-9);
                    accepted = true;
                    break;
                }
                _ => damping *= 10.0,
            }
        }
        if !accepted {
            break;
        }
    }
    (c, iterations)
}

/// Certifies one opening: proposal first, then its repair, then the fallback and its repair.
pub fn certify(
    structure: &Structure,
    proposal: &[f64],
    fallback: Option<&[f64]>,
    a: &[f64; 3],
    h: f64,
    settings: &MorphSettings,
    ws: &mut Workspace,
) -> MorphOutcome {
    let nominal = structure.nominal_positions();
    let mut best: Option<Candidate> = None;
    let mut iterations = 0;
    let starts = [Some(proposal), fallback];
    let sources = [
        (MorphSource::Proposal, MorphSource::Repaired),
        (MorphSource::Fallback, MorphSource::FallbackRepaired),
    ];
    for (start, (as_is, repaired)) in starts.iter().zip(sources) {
        let Some(rest) = start else { continue };
        let Some(c) = equilibrium(structure, rest.to_vec(), nominal, a, &settings.solver, ws)
        else {
            continue;
        };
        let outcome = |c: Candidate, source, iterations| MorphOutcome {
            fitted: true,
            stable: true,
            width: c.width,
            rest_lengths: c.rest,
            positions: c.x,
            source,
            iterations,
        };
        if c.width <= h {
            return outcome(c, as_is, iterations);
        }
        let (c, spent) = repair(structure, c, a, h, settings, ws);
        iterations += spent;
        if c.width <= h {
            return outcome(c, repaired, iterations);
        }
        if best.as_ref().is_none_or(|b| c.width < b.width) {
            best = Some(c);
        }
    }
    match best {
        Some(c) => MorphOutcome {
            fitted: false,
            stable: true,
            width: c.width,
            rest_lengths: c.rest,
            positions: c.x,
            source: MorphSource::CannotFit,
            iterations,
        },
        None => MorphOutcome {
            fitted: false,
            stable: false,
            width: f64::NAN,
            rest_lengths: proposal.to_vec(),
            positions: nominal.to_vec(),
            source: MorphSource::CannotFit,
            iterations,
        },
    }
}

/// `certify` over a batch on std threads: proposals and fallbacks (B * m), directions
/// (B * 3, unit), widths (B). Inputs are assumed validated.
pub fn certify_batch(
    structure: &Structure,
    proposals: &[f64],
    fallbacks: Option<&[f64]>,
    directions: &[f64],
    widths: &[f64],
    settings: &MorphSettings,
    threads: usize,
) -> Vec<MorphOutcome> {
    let m = structure.num_members();
    crate::batch::map_batch(
        widths.len(),
        threads,
        || Workspace::with_settings(structure, &settings.solver),
        |ws, b| {
            let a = [
                directions[3 * b],
                directions[3 * b + 1],
                directions[3 * b + 2],
            ];
            let fallback = fallbacks.map(|f| &f[b * m..(b + 1) * m]);
            certify(
                structure,
                &proposals[b * m..(b + 1) * m],
                fallback,
                &a,
                widths[b],
                settings,
                ws,
            )
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::presets::six_bar;

    fn unit(v: [f64; 3]) -> [f64; 3] {
        let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        [v[0] / n, v[1] / n, v[2] / n]
    }

    #[test]
    fn repairs_the_nominal_shape_into_a_narrower_opening() {
        let s = six_bar();
        let mut ws = Workspace::new(&s);
        let settings = MorphSettings::default();
        for (k, dir) in [[0.0, 0.0, 1.0], [1.0, 2.0, -0.5], [0.3, -0.2, 0.9]]
            .into_iter()
            .enumerate()
        {
            let a = unit(dir);
            let w0 = width(s.nominal_positions(), &a);
            let h = 0.9 * w0;
            let out = certify(&s, &s.rest_lengths(), None, &a, h, &settings, &mut ws);
            assert!(out.fitted && out.stable, "direction {k}: {out:?}");
            assert_eq!(out.source, MorphSource::Repaired);
            // The certificate is real: solving its rest lengths again gives the same fit.
            let mut x = s.nominal_positions().to_vec();
            let r = solve(&s, &out.rest_lengths, &mut x, &settings.solver, &mut ws);
            assert!(r.converged && r.stable);
            assert!(width(&out.positions, &a) <= h && width(&x, &a) <= h * (1.0 + 1e-9));
            // The passive rods keep their rest length.
            assert!(out.rest_lengths[24..].iter().all(|&r| r == 0.5));
        }
    }

    #[test]
    fn an_impossible_opening_reports_cannot_fit_with_the_narrowest_width() {
        let s = six_bar();
        let mut ws = Workspace::new(&s);
        let settings = MorphSettings {
            bounds: (0.2, 0.3),
            ..MorphSettings::default()
        };
        let a = unit([0.0, 0.0, 1.0]);
        let out = certify(&s, &s.rest_lengths(), None, &a, 0.05, &settings, &mut ws);
        assert!(!out.fitted && out.stable);
        assert_eq!(out.source, MorphSource::CannotFit);
        assert!(out.width < width(s.nominal_positions(), &a));
        assert!(out.rest_lengths[..24]
            .iter()
            .all(|&r| (0.2..=0.3).contains(&r)));
    }
}
