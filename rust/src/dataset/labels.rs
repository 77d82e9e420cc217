//! Labels: direct-fitting openings (sampled tight or by the authors' distribution, or
//! given) with their best-fitting pool configuration, and inverse fitting.

use super::pool::check_pool_arrays;
use super::rng::{stream, Rng};
use super::table::{Column, Kind, Table, Values};
use crate::batch::map_batch;
use crate::error::{check_finite, check_len, InputError, Result};
use crate::fitting::{best_fit, check_openings, criterion_costs, narrowest_along, Criterion};
use crate::geometry::{min_width_opening, svd_opening, width};
use crate::structure::Structure;
use std::ops::Range;

/// Direct-fitting openings: one row per opening, its label if a configuration fits.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct OpeningsData {
    pub opening_id: Vec<u64>,
    /// Unit directions, `len * 3`.
    pub directions: Vec<f64>,
    /// The opening's gap h.
    pub widths: Vec<f64>,
    /// The pool `sample_id` of the label; `None` when nothing fits.
    pub sample_id: Vec<Option<u64>>,
    /// The label's width along the direction; `None` when nothing fits.
    pub label_width: Vec<Option<f64>>,
}

impl OpeningsData {
    pub fn len(&self) -> usize {
        self.opening_id.len()
    }

    pub fn is_empty(&self) -> bool {
        self.opening_id.is_empty()
    }

    /// The openings as a [`Table`] (`fitted` where a label is present).
    pub fn table(&self, structure: &Structure) -> Result<Table> {
        let fitted: Vec<bool> = self.sample_id.iter().map(Option::is_some).collect();
        let columns = vec![
            Column::new(Values::U64(self.opening_id.clone())),
            Column::new(Values::F64List(self.directions.clone())),
            Column::new(Values::F64(self.widths.clone())),
            Column::new(Values::Bool(fitted.clone())),
            Column {
                values: Values::U64(self.sample_id.iter().map(|v| v.unwrap_or(0)).collect()),
                valid: Some(fitted),
            },
            Column {
                values: Values::F64(self.label_width.iter().map(|v| v.unwrap_or(0.0)).collect()),
                valid: Some(self.label_width.iter().map(Option::is_some).collect()),
            },
        ];
        Table::new(Kind::Openings, structure, columns).map_err(|e| InputError::new("openings", e))
    }
}

/// Inverse fitting: each usable pool configuration with its tightest opening.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct InverseData {
    pub sample_id: Vec<u64>,
    pub directions: Vec<f64>,
    pub widths: Vec<f64>,
    /// `svd` or `exact`.
    pub method: String,
}

impl InverseData {
    pub fn len(&self) -> usize {
        self.sample_id.len()
    }

    pub fn is_empty(&self) -> bool {
        self.sample_id.is_empty()
    }

    /// The openings as a [`Table`].
    pub fn table(&self, structure: &Structure) -> Result<Table> {
        let columns = vec![
            Column::new(Values::U64(self.sample_id.clone())),
            Column::new(Values::F64List(self.directions.clone())),
            Column::new(Values::F64(self.widths.clone())),
            Column::new(Values::Str(vec![self.method.clone(); self.len()])),
        ];
        Table::new(Kind::Inverse, structure, columns).map_err(|e| InputError::new("inverse", e))
    }
}

/// Draws candidate openings `range` of `stream`: for each, a direction uniform on the
/// sphere, then a uniform fraction in [0, 1). Returns `(directions (len*3), fractions)`.
pub(super) fn draw_openings(seed: u64, stream: u64, range: Range<u64>) -> (Vec<f64>, Vec<f64>) {
    let len = range.end.saturating_sub(range.start) as usize;
    let mut directions = Vec::with_capacity(3 * len);
    let mut fractions = Vec::with_capacity(len);
    for i in range {
        let mut rng = Rng::for_sample(seed, stream, i);
        directions.extend(rng.unit_vector());
        fractions.push(rng.uniform());
    }
    (directions, fractions)
}

/// Samples the global openings in `range`: directions uniform on the sphere, widths
/// uniform between the narrowest width any usable pool configuration reaches along the
/// direction and the nominal configuration's width along it (the nearer bound first when
/// the nominal is the narrower). Returns `(directions (len*3), widths (len))`.
pub fn sample_openings(
    structure: &Structure,
    positions: &[f64],
    usable: &[bool],
    seed: u64,
    range: Range<usize>,
    threads: usize,
) -> Result<(Vec<f64>, Vec<f64>)> {
    check_pool_arrays(structure, None, positions, usable)?;
    let (directions, draws) =
        draw_openings(seed, stream::OPENINGS, range.start as u64..range.end as u64);
    let narrowest = narrowest_along(positions, usable, &directions, threads);
    let nominal = structure.nominal_positions();
    let widths = draws
        .iter()
        .zip(&narrowest)
        .zip(directions.chunks_exact(3))
        .map(|((&u, &lo), a)| {
            let hi = width(nominal, &[a[0], a[1], a[2]]);
            let (lo, hi) = (lo.min(hi), lo.max(hi));
            lo + u * (hi - lo)
        })
        .collect();
    Ok((directions, widths))
}

/// The default width range of the authors' distribution, in the six-bar's units (rods 0.5).
pub const AUTHORS_WIDTH_RANGE: (f64, f64) = (0.05, 1.05);

/// Candidates the authors' distribution may draw before it gives up on a job of `count`
/// openings when no `max_draws` is given: `max(10_000, 100 count)`.
pub fn default_max_draws(count: usize) -> u64 {
    (count as u64).saturating_mul(100).max(10_000)
}

/// How sampled openings are distributed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Distribution {
    /// Widths between the pool's narrowest width along the direction and the nominal
    /// width ([`sample_openings`]); every opening is kept.
    Tight,
    /// The paper's authors' distribution (their MATLAB code): widths uniform in a range,
    /// only openings some usable pool configuration fits kept ([`sample_authors_openings`]).
    Authors,
}

crate::names::named_enum!(Distribution, "distribution", { Tight => "tight", Authors => "authors" });

impl Distribution {
    /// Checks a sampled job's options and fills in the defaults: the authors' settings,
    /// or `None` for tight, where giving `width_range` or `max_draws` is an error.
    pub fn settings(
        self,
        count: usize,
        width_range: Option<(f64, f64)>,
        max_draws: Option<u64>,
    ) -> Result<Option<AuthorsSettings>> {
        if self == Self::Authors {
            return AuthorsSettings::new(count, width_range, max_draws).map(Some);
        }
        for (argument, given) in [
            ("width_range", width_range.is_some()),
            ("max_draws", max_draws.is_some()),
        ] {
            if given {
                return Err(InputError::new(
                    argument,
                    "only applies to distribution 'authors' (this job is 'tight')",
                ));
            }
        }
        Ok(None)
    }
}

/// Checks a width range: both ends finite, `0 <= lo < hi`.
pub fn check_width_range((lo, hi): (f64, f64)) -> Result<()> {
    if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo < hi) {
        return Err(InputError::new(
            "width_range",
            format!("must be finite with 0 <= lo < hi, got ({lo}, {hi})"),
        ));
    }
    Ok(())
}

/// Reads a width range written `LO,HI` (as on the command lines) and checks it.
pub fn parse_width_range(text: &str) -> Result<(f64, f64)> {
    let bad = || {
        InputError::new(
            "width_range",
            format!("expected LO,HI (two numbers, e.g. 0.05,1.05), got {text:?}"),
        )
    };
    let (lo, hi) = text.split_once(',').ok_or_else(bad)?;
    let number = |v: &str| v.trim().parse::<f64>().map_err(|_| bad());
    let range = (number(lo)?, number(hi)?);
    check_width_range(range)?;
    Ok(range)
}

/// The settings of the authors' distribution for one job.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AuthorsSettings {
    /// Widths are uniform in `[lo, hi)`.
    pub width_range: (f64, f64),
    /// Candidates the whole job may draw before it fails.
    pub max_draws: u64,
}

impl AuthorsSettings {
    /// Checked settings for a job of `count` openings, defaults filled in
    /// ([`AUTHORS_WIDTH_RANGE`], [`default_max_draws`]).
    pub fn new(
        count: usize,
        width_range: Option<(f64, f64)>,
        max_draws: Option<u64>,
    ) -> Result<Self> {
        let width_range = width_range.unwrap_or(AUTHORS_WIDTH_RANGE);
        check_width_range(width_range)?;
        let max_draws = max_draws.unwrap_or_else(|| default_max_draws(count));
        if max_draws < count as u64 {
            return Err(InputError::new(
                "max_draws",
                format!("must be at least count ({count}), got {max_draws}"),
            ));
        }
        Ok(Self {
            width_range,
            max_draws,
        })
    }
}

/// How far a job of the authors' openings has got: every candidate before `candidate` is
/// decided, and `kept` of them were kept.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Cursor {
    pub candidate: u64,
    pub kept: u64,
}

/// The kept openings of one [`sample_authors_openings`] call.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct AuthorsOpenings {
    /// Unit directions, `len * 3`.
    pub directions: Vec<f64>,
    pub widths: Vec<f64>,
    /// The candidate where the requested range begins: the one after the last kept
    /// opening before it (0 for the first opening of the job).
    pub start: u64,
    /// Just past the last kept opening: pass it to the next call.
    pub cursor: Cursor,
}

/// Candidates with no fit at all that make a job fail at once.
const HOPELESS_DRAWS: u64 = 10_000;

/// The authors' openings with kept index in `range`, continuing from `cursor` (start a
/// job with `Cursor::default()`; a shard skips the kept openings before its range).
///
/// Candidate `j` of the job draws from `Rng::for_sample(seed, AUTHORS_OPENINGS, j)` a
/// direction uniform on the sphere (the same distribution as the authors' normalised
/// Gaussian vector), then the width `lo + u (hi - lo)` with `u` uniform in [0, 1). It is
/// kept when some usable pool configuration fits it at the labelling limit: narrowest
/// width along it `<= (1 - clearance) h`, so labelling fits every kept opening. Kept
/// candidates, in candidate order, are the job's openings 0, 1, 2, ... Candidates are
/// judged in blocks; nothing depends on the threads, the blocks or the chunking. Fails
/// (naming `count`) when the job would need more than `max_draws` candidates, or at
/// once when none of the first `min(10_000, max_draws)` fits.
#[allow(clippy::too_many_arguments)]
pub fn sample_authors_openings(
    structure: &Structure,
    positions: &[f64],
    usable: &[bool],
    seed: u64,
    settings: &AuthorsSettings,
    clearance: f64,
    cursor: Cursor,
    range: Range<usize>,
    threads: usize,
) -> Result<AuthorsOpenings> {
    check_pool_arrays(structure, None, positions, usable)?;
    check_clearance(clearance)?;
    check_width_range(settings.width_range)?;
    let (lo, hi) = (range.start as u64, range.end.max(range.start) as u64);
    if cursor.kept > lo {
        return Err(InputError::new(
            "cursor",
            format!(
                "has {} openings kept, past the range start {lo}",
                cursor.kept
            ),
        ));
    }
    let (w_lo, w_hi) = settings.width_range;
    let mut out = AuthorsOpenings {
        start: cursor.candidate,
        cursor,
        ..AuthorsOpenings::default()
    };
    while out.cursor.kept < hi {
        let Cursor { candidate, kept } = out.cursor;
        let limit = if kept == 0 {
            settings.max_draws.min(HOPELESS_DRAWS)
        } else {
            settings.max_draws
        };
        if candidate >= limit {
            return Err(InputError::new(
                "count",
                format!(
                    "only {kept} of the {candidate} openings drawn so far fit the pool \
                     (width_range [{w_lo}, {w_hi}], clearance {clearance}) and {hi} are \
                     needed; widen width_range or raise max_draws ({})",
                    settings.max_draws
                ),
            ));
        }
        // Enough candidates for the openings still needed at the rate seen so far.
        let rate = (candidate + 1) as f64 / (kept + 1) as f64;
        let block = ((hi - kept) as f64 * rate * 1.1) as u64 + 64;
        let block = block.clamp(256, 1 << 16).min(limit - candidate);
        let (raw, fractions) =
            draw_openings(seed, stream::AUTHORS_OPENINGS, candidate..candidate + block);
        // Judged along the unit normals that labelling uses, bit for bit.
        let unit = crate::geometry::unit_directions("directions", &raw)?;
        let narrowest = narrowest_along(positions, usable, &unit, threads);
        for (k, (&u, &w)) in fractions.iter().zip(&narrowest).enumerate() {
            let h = w_lo + u * (w_hi - w_lo);
            out.cursor.candidate = candidate + k as u64 + 1;
            if w <= h * (1.0 - clearance) {
                if out.cursor.kept >= lo {
                    out.directions.extend_from_slice(&raw[3 * k..3 * k + 3]);
                    out.widths.push(h);
                }
                out.cursor.kept += 1;
                if out.cursor.kept == lo {
                    out.start = out.cursor.candidate;
                }
                if out.cursor.kept == hi {
                    break;
                }
            }
        }
    }
    Ok(out)
}

/// Where a job's direct-fitting openings come from.
#[derive(Clone, Debug, PartialEq)]
pub enum Sampling {
    /// Given by the caller: unit-normalised when labelled.
    Given {
        /// `K * 3`.
        directions: Vec<f64>,
        widths: Vec<f64>,
    },
    /// [`Distribution::Tight`], `count` openings in the whole job.
    Tight { count: usize },
    /// [`Distribution::Authors`], `count` kept openings in the whole job.
    Authors {
        count: usize,
        authors: AuthorsSettings,
    },
}

impl Sampling {
    /// The sampling of a job from the user's options: `given` openings `(directions,
    /// widths)`, or `count` openings of `distribution`, its options checked and its
    /// defaults filled in ([`Distribution::settings`]).
    pub fn new(
        distribution: Distribution,
        count: usize,
        width_range: Option<(f64, f64)>,
        max_draws: Option<u64>,
        given: Option<(Vec<f64>, Vec<f64>)>,
    ) -> Result<Self> {
        match (distribution.settings(count, width_range, max_draws)?, given) {
            (None, None) => Ok(Self::Tight { count }),
            (Some(authors), None) => Ok(Self::Authors { count, authors }),
            (None, Some((directions, widths))) => Ok(Self::Given { directions, widths }),
            (Some(_), Some(_)) => Err(InputError::new(
                "distribution",
                "does not apply to given openings (directions, widths)",
            )),
        }
    }

    /// Openings in the whole job.
    pub fn count(&self) -> usize {
        match self {
            Self::Given { widths, .. } => widths.len(),
            Self::Tight { count } | Self::Authors { count, .. } => *count,
        }
    }
}

/// What a direct-fitting job labels and how (the job, not only one shard).
#[derive(Clone, Debug, PartialEq)]
pub struct OpeningsSettings {
    pub sampling: Sampling,
    /// Seed of the sampled openings (unused by given ones).
    pub seed: u64,
    pub criterion: Criterion,
    /// Labels fit `(1 - clearance)` times the opening's width.
    pub clearance: f64,
}

/// Checks `clearance`: finite, in [0, 1).
pub fn check_clearance(clearance: f64) -> Result<()> {
    if !(clearance.is_finite() && (0.0..1.0).contains(&clearance)) {
        return Err(InputError::new(
            "clearance",
            format!("must be finite and in [0, 1), got {clearance}"),
        ));
    }
    Ok(())
}

/// A direct-fitting label: `(pool row, its width along the normal)`, `None` if nothing fits.
pub type Label = Option<(usize, f64)>;

/// Direct fitting of openings `(directions, widths)` against a pool: for each, the usable
/// configuration best by `criterion` with width at most `(1 - clearance) h`, as `(pool
/// row, its width along the direction)`, or `None`. Returns the normalised directions too.
#[allow(clippy::too_many_arguments)]
pub fn label_openings(
    structure: &Structure,
    rest: &[f64],
    positions: &[f64],
    usable: &[bool],
    directions: &[f64],
    widths: &[f64],
    criterion: Criterion,
    clearance: f64,
    threads: usize,
) -> Result<(Vec<f64>, Vec<Label>)> {
    check_pool_arrays(structure, Some(rest), positions, usable)?;
    check_clearance(clearance)?;
    let directions = check_openings(directions, widths)?;
    let limits: Vec<f64> = widths.iter().map(|h| h * (1.0 - clearance)).collect();
    let costs = criterion_costs(structure, rest, positions, criterion);
    let labels = best_fit(positions, &costs, usable, &directions, &limits, threads);
    Ok((directions, labels))
}

/// How inverse fitting finds a configuration's tightest opening.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InverseMethod {
    /// The direction of least spread (SVD of the centred nodes, eq. 11).
    Svd,
    /// The exact minimum width of the convex hull.
    Exact,
}

crate::names::named_enum!(InverseMethod, "method", { Svd => "svd", Exact => "exact" });

/// Inverse fitting of `N * 3n` positions: each configuration's tightest opening as
/// `(directions (N*3), widths (N))`.
pub fn inverse_openings(
    structure: &Structure,
    positions: &[f64],
    method: InverseMethod,
    threads: usize,
) -> Result<(Vec<f64>, Vec<f64>)> {
    let dof = structure.dof();
    let n = check_len("positions", positions, dof, "3n values per configuration")?;
    check_finite("positions", positions)?;
    let found = map_batch(
        n,
        threads,
        || (),
        |_, b| {
            let x = &positions[b * dof..(b + 1) * dof];
            match method {
                InverseMethod::Svd => svd_opening(x),
                InverseMethod::Exact => min_width_opening(x),
            }
        },
    );
    let directions = found.iter().flat_map(|(a, _)| *a).collect();
    let widths = found.iter().map(|(_, w)| *w).collect();
    Ok((directions, widths))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::pool::generate_pool;
    use crate::dataset::Shard;
    use crate::equilibrium::SolverSettings;
    use crate::presets::six_bar;

    /// A usable pool of `count` six-bar equilibria: `(structure, rest, positions, usable)`.
    fn small_pool(count: usize) -> (Structure, Vec<f64>, Vec<f64>, Vec<bool>) {
        let s = six_bar();
        let p = generate_pool(&s, 0.05, 2, 0..count, &SolverSettings::default(), 2).unwrap();
        let usable = p.usable();
        (s, p.rest_lengths, p.positions, usable)
    }

    /// Openings `range` of an authors' job, in `chunk`-sized calls from a fresh cursor.
    fn authors(
        pool: &(Structure, Vec<f64>, Vec<f64>, Vec<bool>),
        settings: &AuthorsSettings,
        range: Range<usize>,
        chunk: usize,
        threads: usize,
    ) -> Result<AuthorsOpenings> {
        let (s, _, x, ok) = pool;
        let mut all = AuthorsOpenings::default();
        let mut lo = range.start;
        while lo < range.end {
            let hi = (lo + chunk).min(range.end);
            let part =
                sample_authors_openings(s, x, ok, 9, settings, 0.05, all.cursor, lo..hi, threads)?;
            if lo == range.start {
                all.start = part.start;
            }
            all.directions.extend(part.directions);
            all.widths.extend(part.widths);
            all.cursor = part.cursor;
            lo = hi;
        }
        Ok(all)
    }

    #[test]
    fn authors_openings_are_deterministic_fitted_and_shardable() {
        let pool = small_pool(40);
        let settings = AuthorsSettings::new(300, None, None).unwrap();
        let whole = authors(&pool, &settings, 0..300, 300, 1).unwrap();
        assert_eq!(whole.widths.len(), 300);
        assert_eq!(whole.start, 0);
        assert_eq!(whole.cursor.kept, 300);
        assert!(whole.cursor.candidate > 300, "some candidates are rejected");
        for (chunk, threads) in [(1, 2), (7, 3), (128, 2)] {
            assert_eq!(
                authors(&pool, &settings, 0..300, chunk, threads).unwrap(),
                whole
            );
        }
        // Shards from fresh cursors concatenate to the whole job, their candidates tile it.
        let mut joined = AuthorsOpenings::default();
        for index in 0..3 {
            let r = Shard { index, count: 3 }.range(300);
            let part = authors(&pool, &settings, r, 64, 2).unwrap();
            assert_eq!(part.start, joined.cursor.candidate);
            joined.directions.extend(part.directions);
            joined.widths.extend(part.widths);
            joined.cursor = part.cursor;
        }
        assert_eq!(
            (joined.directions, joined.widths),
            (whole.directions.clone(), whole.widths.clone())
        );
        assert_eq!(joined.cursor, whole.cursor);
        // Every kept opening is fitted at the labelling limit, widths in range.
        let (s, rest, x, ok) = &pool;
        let (_, labels) = label_openings(
            s,
            rest,
            x,
            ok,
            &whole.directions,
            &whole.widths,
            Criterion::RestLengths,
            0.05,
            2,
        )
        .unwrap();
        assert!(labels.iter().all(Option::is_some));
        assert!(whole.widths.iter().all(|h| (0.05..1.05).contains(h)));
        // The kept openings are the fitting candidates of the authors' stream, in order.
        let n = whole.cursor.candidate;
        let (raw, u) = draw_openings(9, stream::AUTHORS_OPENINGS, 0..n);
        let dof = s.dof();
        let (mut dirs, mut widths) = (Vec::new(), Vec::new());
        for (a, u) in raw.chunks_exact(3).zip(u) {
            let h = 0.05 + u * (1.05 - 0.05);
            let unit = crate::geometry::unit_direction("a", a).unwrap();
            let narrowest = (0..ok.len())
                .filter(|&b| ok[b])
                .map(|b| width(&x[b * dof..(b + 1) * dof], &unit))
                .fold(f64::INFINITY, f64::min);
            if narrowest <= h * 0.95 {
                dirs.extend_from_slice(a);
                widths.push(h);
            }
        }
        assert_eq!((dirs, widths), (whole.directions, whole.widths));
    }

    #[test]
    fn authors_jobs_fail_with_named_errors() {
        let pool = small_pool(10);
        let (s, _, x, ok) = &pool;
        for bad in [
            (f64::NAN, 1.0),
            (-0.1, 1.0),
            (0.5, 0.5),
            (1.0, 0.5),
            (0.0, f64::INFINITY),
        ] {
            assert_eq!(check_width_range(bad).unwrap_err().argument, "width_range");
            let e = AuthorsSettings::new(10, Some(bad), None).unwrap_err();
            assert_eq!(e.argument, "width_range");
        }
        for bad in ["1", "a,b", "0.5;1", "", "1,0.5", "nan,1"] {
            assert_eq!(
                parse_width_range(bad).unwrap_err().argument,
                "width_range",
                "{bad}"
            );
        }
        assert_eq!(parse_width_range(" 0.1, 2 "), Ok((0.1, 2.0)));
        assert_eq!(
            "uniform".parse::<Distribution>().unwrap_err().argument,
            "distribution"
        );
        for name in ["tight", "authors"] {
            assert_eq!(name.parse::<Distribution>().unwrap().as_str(), name);
        }
        let tight = Distribution::Tight;
        assert_eq!(tight.settings(5, None, None), Ok(None));
        let e = tight.settings(5, Some((0.1, 1.0)), None).unwrap_err();
        assert_eq!(e.argument, "width_range");
        assert_eq!(
            tight.settings(5, None, Some(9)).unwrap_err().argument,
            "max_draws"
        );
        let e = AuthorsSettings::new(10, None, Some(9)).unwrap_err();
        assert_eq!(e.argument, "max_draws");
        let d = Distribution::Authors
            .settings(5, None, None)
            .unwrap()
            .unwrap();
        assert_eq!((d.width_range, d.max_draws), (AUTHORS_WIDTH_RANGE, 10_000));
        assert_eq!(default_max_draws(1000), 100_000);
        // Nothing fits: fails after the first 10,000 candidates, whatever max_draws.
        let hopeless = AuthorsSettings::new(5, Some((0.01, 0.02)), Some(1 << 40)).unwrap();
        let e = sample_authors_openings(s, x, ok, 1, &hopeless, 0.0, Cursor::default(), 0..5, 2)
            .unwrap_err();
        assert_eq!(e.argument, "count");
        assert!(e.problem.contains("only 0 of the 10000"), "{e}");
        // Too few draws allowed for the count.
        let few = AuthorsSettings::new(50, None, Some(50)).unwrap();
        let e = sample_authors_openings(s, x, ok, 1, &few, 0.0, Cursor::default(), 0..50, 1)
            .unwrap_err();
        assert!(
            e.argument == "count" && e.problem.contains("max_draws"),
            "{e}"
        );
        let ahead = Cursor {
            candidate: 9,
            kept: 3,
        };
        let e = sample_authors_openings(s, x, ok, 1, &few, 0.0, ahead, 0..5, 1).unwrap_err();
        assert_eq!(e.argument, "cursor");
    }
}
