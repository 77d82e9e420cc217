//! The narrowest passable gap: along a direction `a`, the smallest width that a valid
//! (converged, stable, taut, rods clear, within the actuator limits) equilibrium reaches,
//! stated as a certificate (a rest-length path from nominal, replayed).
//!
//! A local optimisation over the actuated rest lengths: from each start (the best pool
//! configurations along `a`, and the nominal shape) certified morphing is asked for a gap a
//! few percent narrower than the width reached so far, until it cannot fit. Each request
//! is the morph repair (Levenberg-Marquardt on the slab violations with the implicit
//! sensitivities), so every accepted step is valid and narrower; the result is an upper
//! bound of the true narrowest width, and at most the best start's width.

use crate::equilibrium::Workspace;
use crate::morph::{certify, MorphOutcome, MorphSettings};

/// Each round asks for a gap this share narrower than the width reached.
const SHRINK: f64 = 0.03;
/// Rounds per start: the first ones gain most; then the repair stalls on its own.
pub const MAX_ROUNDS: usize = 30;

/// The narrowest certified configuration along `a` (unit) from `starts` (full rest-length
/// vectors, K * m; the nominal rest lengths are always tried too) and the index of the
/// start it came from (K for nominal). None when no start is valid.
pub fn narrowest_reachable(
    structure: &crate::structure::Structure,
    a: &[f64; 3],
    starts: &[f64],
    settings: &MorphSettings,
    ws: &mut Workspace,
) -> Option<(MorphOutcome, usize)> {
    let m = structure.num_members();
    let nominal = structure.rest_lengths();
    let all = starts
        .chunks_exact(m)
        .chain(std::iter::once(nominal.as_slice()));
    let mut best: Option<(MorphOutcome, usize)> = None;
    for (k, start) in all.enumerate() {
        // A gap no configuration fits: the outcome is the narrowest valid one reached.
        let mut reached = certify(structure, start, None, a, f64::MIN_POSITIVE, settings, ws);
        if !reached.stable {
            continue;
        }
        for _ in 0..MAX_ROUNDS {
            let h = (1.0 - SHRINK) * reached.measure;
            let next = certify(structure, &reached.rest_lengths, None, a, h, settings, ws);
            if !(next.stable && next.measure < reached.measure) {
                break;
            }
            reached = next;
        }
        if best
            .as_ref()
            .is_none_or(|(b, _)| reached.measure < b.measure)
        {
            best = Some((reached, k));
        }
    }
    best
}

/// [`narrowest_reachable`] over B directions (B * 3, unit) with K starts each (B * K * m)
/// on std threads.
pub fn narrowest_reachable_batch(
    structure: &crate::structure::Structure,
    directions: &[f64],
    starts: &[f64],
    settings: &MorphSettings,
    threads: usize,
) -> Vec<Option<(MorphOutcome, usize)>> {
    let count = directions.len() / 3;
    let per = starts.len() / count.max(1);
    crate::batch::map_batch(
        count,
        threads,
        || Workspace::with_settings(structure, &settings.solver),
        |ws, b| {
            let a = [
                directions[3 * b],
                directions[3 * b + 1],
                directions[3 * b + 2],
            ];
            let mine = &starts[b * per..(b + 1) * per];
            narrowest_reachable(structure, &a, mine, settings, ws)
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::equilibrium::SolverSettings;
    use crate::geometry::width;
    use crate::morph::replay;
    use crate::presets::six_bar;

    #[test]
    fn the_narrowest_reachable_width_is_certified_and_below_the_nominal_one() {
        let s = six_bar();
        let settings = MorphSettings::for_structure(&s);
        let mut ws = Workspace::new(&s);
        for a in [[0.0, 0.0, 1.0], [0.6, 0.0, 0.8]] {
            let (out, start) = narrowest_reachable(&s, &a, &[], &settings, &mut ws).unwrap();
            assert_eq!(start, 0, "only the nominal start");
            let w0 = width(s.nominal_positions(), &a);
            assert!(out.measure < 0.8 * w0, "{} vs nominal {w0}", out.measure);
            let again = replay(
                &s,
                &out.path,
                &a,
                s.actuator_limits(),
                &SolverSettings::default(),
                &mut ws,
            );
            assert!(again.valid() && (again.final_measure() - out.measure).abs() < 1e-12);
        }
    }
}
