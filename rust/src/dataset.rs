//! Datasets: deterministic sampling, pools of equilibria, direct and inverse fitting
//! labels, shards, and the provenance metadata every dataset file carries.
//!
//! Determinism: sample `i` of a job with seed `s` draws from its own generator, seeded
//! from `(s, stream, i)` (see [`Rng::for_sample`]), so results do not depend on the thread
//! count, the chunking, or the sharding of the job.
//!
//! The Parquet reader and writer used by the CLI live in [`parquet`] (feature `cli`);
//! the Python package writes the same schema with polars and uses the metadata built here,
//! the checks and digest of [`table`] and the file placement of [`files`].

pub mod files;
#[cfg(feature = "cli")]
pub mod parquet;
pub mod table;

use crate::batch::map_batch;
use crate::equilibrium::{solve_batch, SolverSettings, Start};
use crate::error::{check_finite, check_len, InputError, Result};
use crate::fitting::{best_fit, check_openings, criterion_costs, narrowest_along, Criterion};
use crate::geometry::{min_width_opening, svd_opening, width};
use crate::structure::{Member, MemberKind, Structure};
use serde_json::{json, Value};
use std::ops::Range;
pub use table::{Column, Kind, Table, Values};

/// The version of the file layout and metadata described in `docs/dataset-schema.md`,
/// written by both writers.
pub const SCHEMA_VERSION: u64 = 2;
/// The versions both readers read: 2, and 1 (its pools' FNV-1a digest checked, its labels
/// unchecked: version 1 labels carry no digest).
pub const READABLE_SCHEMA_VERSIONS: [u64; 2] = [1, 2];
/// The Parquet key-value metadata key holding the provenance JSON.
pub const METADATA_KEY: &str = "tensegrity_rs";

/// Random streams: one per kind of draw, so adding one kind never shifts another.
pub mod stream {
    pub const REST_LENGTHS: u64 = 1;
    pub const OPENINGS: u64 = 2;
    /// The candidates of the authors' distribution of openings.
    pub const AUTHORS_OPENINGS: u64 = 3;
}

// Random numbers --------------------------------------------------------------------------

/// SplitMix64: advances `state` and returns the next output (Steele, Lea, Flood 2014).
fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// xoshiro256** (Blackman and Vigna 2018), seeded by SplitMix64.
#[derive(Clone, Debug)]
pub struct Rng {
    s: [u64; 4],
}

impl Rng {
    /// A generator whose state is four SplitMix64 outputs from `seed`.
    pub fn from_seed(seed: u64) -> Self {
        let mut sm = seed;
        Self {
            s: [
                splitmix64(&mut sm),
                splitmix64(&mut sm),
                splitmix64(&mut sm),
                splitmix64(&mut sm),
            ],
        }
    }

    /// The generator of sample `index` in `stream` of a job seeded with `seed`.
    ///
    /// The key is `mix(mix(mix(seed) ^ stream) ^ index)` with the SplitMix64 finaliser,
    /// a bijection at each step: different indices of one stream never share a key.
    pub fn for_sample(seed: u64, stream: u64, index: u64) -> Self {
        let mix = |v: u64| {
            let mut st = v;
            splitmix64(&mut st)
        };
        Self::from_seed(mix(mix(mix(seed) ^ stream) ^ index))
    }

    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let result = s[1].wrapping_mul(5).rotate_left(7).wrapping_mul(9);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// Uniform in [0, 1) with 53 random bits.
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform on the unit sphere (Archimedes: z uniform in [-1, 1], azimuth uniform).
    pub fn unit_vector(&mut self) -> [f64; 3] {
        let z = 2.0 * self.uniform() - 1.0;
        let phi = 2.0 * std::f64::consts::PI * self.uniform();
        let r = (1.0 - z * z).max(0.0).sqrt();
        [r * phi.cos(), r * phi.sin(), z]
    }
}

/// A structure preset by name: `six-bar` or `prism-P` (P >= 3).
pub fn preset(name: &str) -> Result<Structure> {
    if name == "six-bar" {
        return Ok(crate::presets::six_bar());
    }
    match name.strip_prefix("prism-").map(str::parse::<usize>) {
        Some(Ok(p)) => crate::presets::prism(p),
        _ => Err(InputError::new(
            "structure",
            format!("unknown preset {name:?} (expected six-bar or prism-P, e.g. prism-3)"),
        )),
    }
}

// Shards ----------------------------------------------------------------------------------

/// Shard `index` of `count` (0-based): a contiguous range of the job's global indices.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// Parses `I/N` with `0 <= I < N`.
    pub fn parse(spec: &str) -> Result<Self> {
        let bad = |why: &str| {
            InputError::new(
                "shard",
                format!("{spec:?} {why} (expected I/N with 0 <= I < N, e.g. 0/4)"),
            )
        };
        let (i, n) = spec.split_once('/').ok_or_else(|| bad("has no '/'"))?;
        let index: usize = i.trim().parse().map_err(|_| bad("has a bad index"))?;
        let count: usize = n.trim().parse().map_err(|_| bad("has a bad shard count"))?;
        if count == 0 {
            return Err(bad("has zero shards"));
        }
        if index >= count {
            return Err(bad("has an index past the last shard"));
        }
        Ok(Self { index, count })
    }

    /// This shard's part of `0..total`: shards are disjoint and together cover it.
    pub fn range(&self, total: usize) -> Range<usize> {
        let edge = |k: usize| ((k as u128 * total as u128) / self.count as u128) as usize;
        edge(self.index)..edge(self.index + 1)
    }

    pub fn spec(&self) -> String {
        format!("{}/{}", self.index, self.count)
    }
}

/// The global indices a job of `total` items covers, sharded or not.
pub fn job_range(total: usize, shard: Option<Shard>) -> Range<usize> {
    shard.map_or(0..total, |s| s.range(total))
}

// Pools -----------------------------------------------------------------------------------

/// Checks that `spread` is usable for `structure`: finite, >= 0, smaller than every
/// actuated nominal rest length (so no sampled rest length can be negative).
pub fn check_spread(structure: &Structure, spread: f64) -> Result<()> {
    if !(spread.is_finite() && spread >= 0.0) {
        return Err(InputError::new(
            "spread",
            format!("must be finite and >= 0, got {spread}"),
        ));
    }
    let actuated = structure.actuated_indices();
    if actuated.is_empty() {
        return Err(InputError::new(
            "structure",
            "has no actuated members to sample",
        ));
    }
    let shortest = actuated
        .iter()
        .map(|&k| structure.members()[k].rest_length)
        .fold(f64::INFINITY, f64::min);
    if spread >= shortest {
        return Err(InputError::new(
            "spread",
            format!(
                "{spread} is not below the shortest actuated rest length {shortest} \
                 (sampled rest lengths must stay positive)"
            ),
        ));
    }
    Ok(())
}

/// Full rest-length vectors (member order) for the global samples in `range`: actuated
/// members uniform in `nominal +/- spread`, the others nominal. Call [`check_spread`] first.
pub fn sample_rest_lengths(
    structure: &Structure,
    spread: f64,
    seed: u64,
    range: Range<usize>,
) -> Vec<f64> {
    let nominal = structure.rest_lengths();
    let actuated = structure.actuated_indices();
    let mut out = Vec::with_capacity(range.len() * nominal.len());
    for i in range {
        let mut rng = Rng::for_sample(seed, stream::REST_LENGTHS, i as u64);
        let start = out.len();
        out.extend_from_slice(&nominal);
        for &k in &actuated {
            out[start + k] += spread * (2.0 * rng.uniform() - 1.0);
        }
    }
    out
}

/// A pool of equilibria: one row per sample, columns as in `docs/dataset-schema.md`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PoolData {
    pub sample_id: Vec<u64>,
    /// Full rest-length vectors, `len * m`.
    pub rest_lengths: Vec<f64>,
    /// Body-frame positions, node-major, `len * 3n`.
    pub positions: Vec<f64>,
    pub converged: Vec<bool>,
    pub stable: Vec<bool>,
    pub iterations: Vec<u32>,
    pub residual: Vec<f64>,
    pub energy: Vec<f64>,
}

impl PoolData {
    pub fn len(&self) -> usize {
        self.sample_id.len()
    }

    pub fn is_empty(&self) -> bool {
        self.sample_id.is_empty()
    }

    /// Converged and stable: the samples that labelling may use.
    pub fn usable(&self) -> Vec<bool> {
        self.converged
            .iter()
            .zip(&self.stable)
            .map(|(c, s)| c & s)
            .collect()
    }

    /// Appends the rows of `other`.
    pub fn extend(&mut self, other: PoolData) {
        self.sample_id.extend(other.sample_id);
        self.rest_lengths.extend(other.rest_lengths);
        self.positions.extend(other.positions);
        self.converged.extend(other.converged);
        self.stable.extend(other.stable);
        self.iterations.extend(other.iterations);
        self.residual.extend(other.residual);
        self.energy.extend(other.energy);
    }

    /// The pool as a [`Table`], checked against `structure` (column lengths).
    pub fn table(&self, structure: &Structure) -> Result<Table> {
        let columns = vec![
            Column::new(Values::U64(self.sample_id.clone())),
            Column::new(Values::F64List(self.rest_lengths.clone())),
            Column::new(Values::F64List(self.positions.clone())),
            Column::new(Values::Bool(self.converged.clone())),
            Column::new(Values::Bool(self.stable.clone())),
            Column::new(Values::U32(self.iterations.clone())),
            Column::new(Values::F64(self.residual.clone())),
            Column::new(Values::F64(self.energy.clone())),
        ];
        Table::new(Kind::Pool, structure, columns).map_err(|e| InputError::new("pool", e))
    }

    /// The pool held by a pool [`Table`].
    pub fn from_table(table: Table) -> Result<Self> {
        let kind = table.kind();
        let values: Vec<Values> = table.into_columns().into_iter().map(|c| c.values).collect();
        match <[Values; 8]>::try_from(values) {
            Ok(
                [Values::U64(sample_id), Values::F64List(rest_lengths), Values::F64List(positions), Values::Bool(converged), Values::Bool(stable), Values::U32(iterations), Values::F64(residual), Values::F64(energy)],
            ) => Ok(Self {
                sample_id,
                rest_lengths,
                positions,
                converged,
                stable,
                iterations,
                residual,
                energy,
            }),
            _ => Err(InputError::new(
                "pool",
                format!("is a {} table, not a pool", kind.name()),
            )),
        }
    }
}

/// Checks the solver settings a pool job uses.
pub fn check_settings(settings: &SolverSettings) -> Result<()> {
    if !(settings.tol.is_finite() && settings.tol > 0.0) {
        return Err(InputError::new(
            "tol",
            format!("must be finite and > 0, got {}", settings.tol),
        ));
    }
    // Pools store iteration counts as uint32.
    if !(1..=u32::MAX as usize).contains(&settings.max_iter) {
        return Err(InputError::new(
            "max_iter",
            format!(
                "must be between 1 and {} (iterations are stored as uint32), got {}",
                u32::MAX,
                settings.max_iter
            ),
        ));
    }
    Ok(())
}

/// Samples and solves the global samples in `range`, from the nominal configuration,
/// positions in the frame of `settings` (the body frame for datasets).
pub fn generate_pool(
    structure: &Structure,
    spread: f64,
    seed: u64,
    range: Range<usize>,
    settings: &SolverSettings,
    threads: usize,
) -> Result<PoolData> {
    check_spread(structure, spread)?;
    check_settings(settings)?;
    let sample_id = range.clone().map(|i| i as u64).collect();
    let rest = sample_rest_lengths(structure, spread, seed, range);
    let (positions, reports) = solve_batch(structure, &rest, Start::Nominal, settings, threads);
    Ok(PoolData {
        sample_id,
        rest_lengths: rest,
        positions,
        converged: reports.iter().map(|r| r.converged).collect(),
        stable: reports.iter().map(|r| r.stable).collect(),
        iterations: reports.iter().map(|r| r.iterations as u32).collect(),
        residual: reports.iter().map(|r| r.residual).collect(),
        energy: reports.iter().map(|r| r.energy).collect(),
    })
}

// Labels ----------------------------------------------------------------------------------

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

// Openings --------------------------------------------------------------------------------

/// Checks a flat pool (`N * 3n` positions, `N` usable flags, optional `N * m` rest
/// lengths) against `structure`; returns `N`. An empty pool or one with no usable
/// configuration is an error.
pub fn check_pool_arrays(
    structure: &Structure,
    rest: Option<&[f64]>,
    positions: &[f64],
    usable: &[bool],
) -> Result<usize> {
    let n = usable.len();
    if n == 0 {
        return Err(InputError::new("pool", "is empty (no configurations)"));
    }
    if positions.len() != n * structure.dof() {
        return Err(InputError::new(
            "pool_positions",
            format!(
                "has {} values, expected {n} configurations x {} = {}",
                positions.len(),
                structure.dof(),
                n * structure.dof()
            ),
        ));
    }
    if let Some(rest) = rest {
        if rest.len() != n * structure.num_members() {
            return Err(InputError::new(
                "pool_rest_lengths",
                format!(
                    "has {} values, expected {n} configurations x {} members",
                    rest.len(),
                    structure.num_members()
                ),
            ));
        }
    }
    if !usable.iter().any(|&u| u) {
        return Err(InputError::new(
            "pool",
            format!("has no usable configurations ({n} samples, none converged and stable)"),
        ));
    }
    // Unusable samples may hold NaN positions (diverged solves); usable ones may not.
    for (b, x) in positions.chunks_exact(structure.dof()).enumerate() {
        if usable[b] {
            check_finite("pool_positions", x)?;
        }
    }
    Ok(n)
}

/// Draws candidate openings `range` of `stream`: for each, a direction uniform on the
/// sphere, then a uniform fraction in [0, 1). Returns `(directions (len*3), fractions)`.
fn draw_openings(seed: u64, stream: u64, range: Range<u64>) -> (Vec<f64>, Vec<f64>) {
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

impl Distribution {
    /// `"tight"` or `"authors"`; anything else is an error naming `distribution`.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "tight" => Ok(Self::Tight),
            "authors" => Ok(Self::Authors),
            other => Err(InputError::new(
                "distribution",
                format!("must be 'tight' or 'authors', got {other:?}"),
            )),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Tight => "tight",
            Self::Authors => "authors",
        }
    }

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

/// The name of a criterion as the files and the CLI spell it.
pub fn criterion_name(criterion: Criterion) -> &'static str {
    match criterion {
        Criterion::RestLengths => "rest_lengths",
        Criterion::Shape => "shape",
    }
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

impl InverseMethod {
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "svd" => Ok(Self::Svd),
            "exact" => Ok(Self::Exact),
            other => Err(InputError::new(
                "method",
                format!("must be 'svd' or 'exact', got {other:?}"),
            )),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Svd => "svd",
            Self::Exact => "exact",
        }
    }
}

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

// Metadata --------------------------------------------------------------------------------

/// The structure as stored in metadata: enough to rebuild it and to compare with another.
pub fn structure_json(structure: &Structure) -> Value {
    let members = structure.members();
    json!({
        "num_nodes": structure.num_nodes(),
        "members": members.iter().map(|m| m.nodes.to_vec()).collect::<Vec<_>>(),
        "is_rod": members.iter().map(|m| m.kind == MemberKind::Rod).collect::<Vec<_>>(),
        "stiffness": members.iter().map(|m| m.stiffness).collect::<Vec<_>>(),
        "rest_lengths": structure.rest_lengths(),
        "actuated": members.iter().map(|m| m.actuated).collect::<Vec<_>>(),
        "nominal_positions": structure.nominal_positions(),
    })
}

fn common_metadata(kind: &str, structure: &Structure) -> serde_json::Map<String, Value> {
    let mut map = serde_json::Map::new();
    map.insert("schema_version".into(), json!(SCHEMA_VERSION));
    map.insert("kind".into(), json!(kind));
    map.insert("package".into(), json!("tensegrity_rs"));
    map.insert("version".into(), json!(env!("CARGO_PKG_VERSION")));
    map.insert("structure".into(), structure_json(structure));
    map
}

/// How a pool was sampled (the job, not only this shard).
#[derive(Clone, Debug)]
pub struct PoolJob {
    pub spread: f64,
    pub seed: u64,
    /// Samples in the whole job.
    pub count: usize,
    pub shard: Option<Shard>,
}

/// The metadata of a pool file, without its content fields: writing a file seals it
/// ([`table::seal`]: counts, digest).
pub fn pool_metadata(structure: &Structure, job: &PoolJob, settings: &SolverSettings) -> Value {
    let range = job_range(job.count, job.shard);
    let mut map = common_metadata("pool", structure);
    map.insert(
        "sampling".into(),
        json!({
            "distribution": "uniform in nominal +/- spread, actuated members only",
            "spread": job.spread,
            "seed": job.seed,
            "count": job.count,
            "shard": job.shard.map(|s| s.spec()),
            "start": range.start,
            "stop": range.end,
        }),
    );
    map.insert(
        "solver".into(),
        json!({
            "tol": settings.tol,
            "max_iter": settings.max_iter,
            "start": "nominal",
            "frame": "body",
        }),
    );
    Value::Object(map)
}

/// The identity of a pool, copied into the labels made from it.
fn pool_identity(pool_meta: &Value) -> Value {
    json!({
        "digest": pool_meta["digest"],
        "samples": pool_meta["counts"]["samples"],
        "usable": pool_meta["counts"]["usable"],
        "sampling": pool_meta["sampling"],
        "solver": pool_meta["solver"],
    })
}

/// Where a file's direct-fitting openings came from.
#[derive(Clone, Debug, PartialEq)]
pub enum OpeningsSampling {
    /// Given by the caller.
    Given,
    /// [`Distribution::Tight`].
    Tight,
    /// [`Distribution::Authors`]; `candidates` is the range of candidates this file's
    /// openings were drawn from ([`AuthorsOpenings::start`] to the last cursor).
    Authors {
        settings: AuthorsSettings,
        candidates: Range<u64>,
    },
}

/// How a set of direct-fitting openings was made (the job, not only this shard).
#[derive(Clone, Debug)]
pub struct OpeningsJob {
    /// Openings in the whole job.
    pub count: usize,
    pub seed: u64,
    pub shard: Option<Shard>,
    /// `rest_lengths` or `shape`.
    pub criterion: String,
    pub clearance: f64,
    pub sampling: OpeningsSampling,
}

/// The metadata of a direct-fitting openings file made from the pool `pool_meta`, without
/// its content fields ([`table::seal`]).
pub fn openings_metadata(structure: &Structure, pool_meta: &Value, job: &OpeningsJob) -> Value {
    let range = job_range(job.count, job.shard);
    let mut map = common_metadata("openings", structure);
    let sampled = |name: &str, description: &str| {
        json!({
            "distribution": name,
            "description": description,
            "seed": job.seed,
            "count": job.count,
            "shard": job.shard.map(|s| s.spec()),
            "start": range.start,
            "stop": range.end,
        })
    };
    let sampling = match &job.sampling {
        OpeningsSampling::Given => json!({
            "distribution": "given",
            "description": "given by the caller",
            "count": job.count,
        }),
        OpeningsSampling::Tight => sampled(
            Distribution::Tight.name(),
            "directions uniform on the sphere; widths uniform between the narrowest width \
             of any usable pool configuration along the direction and the nominal \
             configuration's width along it",
        ),
        OpeningsSampling::Authors {
            settings,
            candidates,
        } => {
            let mut v = sampled(
                Distribution::Authors.name(),
                "the paper's authors' distribution: directions uniform on the sphere; \
                 widths uniform in width_range; a candidate is kept only when some usable \
                 pool configuration fits it at the labelling limit (narrowest width along \
                 the direction <= (1 - clearance) width), and the job's openings are its \
                 first count kept candidates",
            );
            let (lo, hi) = settings.width_range;
            v["width_range"] = json!([lo, hi]);
            v["max_draws"] = json!(settings.max_draws);
            v["drawn"] = json!(candidates.end.saturating_sub(candidates.start));
            v["candidate_start"] = json!(candidates.start);
            v["candidate_stop"] = json!(candidates.end);
            v
        }
    };
    map.insert("sampling".into(), sampling);
    map.insert(
        "labelling".into(),
        json!({"criterion": job.criterion, "clearance": job.clearance}),
    );
    map.insert("solver".into(), pool_meta["solver"].clone());
    map.insert("pool".into(), pool_identity(pool_meta));
    Value::Object(map)
}

/// The metadata of an inverse-fitting file made from the pool `pool_meta`, without its
/// content fields ([`table::seal`]).
pub fn inverse_metadata(structure: &Structure, pool_meta: &Value, method: &str) -> Value {
    let mut map = common_metadata("inverse", structure);
    map.insert("sampling".into(), json!({"method": method}));
    map.insert("solver".into(), pool_meta["solver"].clone());
    map.insert("pool".into(), pool_identity(pool_meta));
    Value::Object(map)
}

/// Checks that a labels file's metadata names the pool whose metadata is `pool_meta`.
pub fn check_pool_identity(argument: &str, labels_meta: &Value, pool_meta: &Value) -> Result<()> {
    let (want, got) = (&pool_meta["digest"], &labels_meta["pool"]["digest"]);
    if want != got {
        return Err(InputError::new(
            argument,
            format!("was made from the pool with digest {got}, not this pool (digest {want})"),
        ));
    }
    Ok(())
}

/// Reads a metadata JSON text and checks its schema version, kind and structure.
///
/// `argument` names what is being read and `file` where it came from, for the message.
pub fn parse_metadata(
    argument: &str,
    file: &str,
    text: &str,
    kind: &str,
    structure: Option<&Structure>,
) -> Result<Value> {
    let fail = |problem: String| InputError::new(argument, format!("{file}: {problem}"));
    let meta: Value = serde_json::from_str(text).map_err(|e| {
        fail(format!(
            "the {METADATA_KEY:?} metadata is not valid JSON ({e})"
        ))
    })?;
    let version = meta["schema_version"].as_u64();
    if !version.is_some_and(|v| READABLE_SCHEMA_VERSIONS.contains(&v)) {
        return Err(fail(format!(
            "has schema_version {}, this version of tensegrity_rs reads {:?}",
            meta["schema_version"], READABLE_SCHEMA_VERSIONS
        )));
    }
    if meta["kind"].as_str() != Some(kind) {
        return Err(fail(format!(
            "is a {} file, expected a {kind:?} file",
            meta["kind"]
        )));
    }
    let stored = structure_from_json(&meta["structure"]).map_err(|e| fail(e.to_string()))?;
    if let Some(field) = structure.and_then(|s| s.difference(&stored)) {
        return Err(fail(format!(
            "was made for another structure (its {field:?} differs from the given structure's)"
        )));
    }
    Ok(meta)
}

/// Rebuilds the structure stored in metadata, its nominal positions kept bit for bit (so
/// that widths along nominal are the same as with the structure that made the file).
pub fn structure_from_json(v: &Value) -> Result<Structure> {
    let bad = |what: &str| {
        InputError::new(
            "structure",
            format!("metadata field {what:?} is missing or malformed"),
        )
    };
    let floats = |key: &str| -> Result<Vec<f64>> {
        v[key]
            .as_array()
            .ok_or_else(|| bad(key))?
            .iter()
            .map(|x| x.as_f64().ok_or_else(|| bad(key)))
            .collect()
    };
    let bools = |key: &str| -> Result<Vec<bool>> {
        v[key]
            .as_array()
            .ok_or_else(|| bad(key))?
            .iter()
            .map(|x| x.as_bool().ok_or_else(|| bad(key)))
            .collect()
    };
    let num_nodes = v["num_nodes"].as_u64().ok_or_else(|| bad("num_nodes"))? as usize;
    let pairs = v["members"].as_array().ok_or_else(|| bad("members"))?;
    let (is_rod, stiffness) = (bools("is_rod")?, floats("stiffness")?);
    let (rest, actuated) = (floats("rest_lengths")?, bools("actuated")?);
    let nominal = floats("nominal_positions")?;
    let m = pairs.len();
    if [is_rod.len(), stiffness.len(), rest.len(), actuated.len()] != [m; 4] {
        return Err(bad("members"));
    }
    let mut members = Vec::with_capacity(m);
    for (k, pair) in pairs.iter().enumerate() {
        let node = |a: usize| pair.get(a).and_then(Value::as_u64).map(|x| x as usize);
        let (Some(i), Some(j)) = (node(0), node(1)) else {
            return Err(bad("members"));
        };
        members.push(Member::from_flags(
            [i, j],
            is_rod[k],
            stiffness[k],
            rest[k],
            actuated[k],
        ));
    }
    check_finite("structure.nominal_positions", &nominal)?;
    Structure::with_nominal(num_nodes, members, &nominal)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::presets::six_bar;

    #[test]
    fn splitmix_matches_its_reference_output() {
        // First output of SplitMix64 from state 0 (Vigna's reference implementation).
        let mut state = 0;
        assert_eq!(splitmix64(&mut state), 0xE220_A839_7B1D_CDAF);
    }

    #[test]
    fn uniforms_and_directions_have_the_right_moments() {
        let n = 200_000;
        let mut rng = Rng::from_seed(7);
        let u: Vec<f64> = (0..n).map(|_| rng.uniform()).collect();
        let mean = u.iter().sum::<f64>() / n as f64;
        let var = u.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(u.iter().all(|&x| (0.0..1.0).contains(&x)));
        assert!((mean - 0.5).abs() < 3e-3, "mean {mean}");
        assert!((var - 1.0 / 12.0).abs() < 2e-3, "var {var}");
        // On the unit sphere E[a] = 0 and E[a a^T] = I/3.
        let mut first = [0.0; 3];
        let mut second = [[0.0; 3]; 3];
        for _ in 0..n {
            let a = rng.unit_vector();
            let norm: f64 = a.iter().map(|x| x * x).sum();
            assert!((norm - 1.0).abs() < 1e-12);
            for (i, row) in second.iter_mut().enumerate() {
                first[i] += a[i] / n as f64;
                for (j, v) in row.iter_mut().enumerate() {
                    *v += a[i] * a[j] / n as f64;
                }
            }
        }
        for (i, row) in second.iter().enumerate() {
            assert!(first[i].abs() < 5e-3);
            for (j, v) in row.iter().enumerate() {
                let expected = if i == j { 1.0 / 3.0 } else { 0.0 };
                assert!((v - expected).abs() < 5e-3);
            }
        }
    }

    #[test]
    fn sample_streams_are_independent_of_how_the_job_is_cut() {
        let s = six_bar();
        let whole = sample_rest_lengths(&s, 0.05, 3, 0..40);
        let m = s.num_members();
        let parts: Vec<f64> = [0..7, 7..8, 8..40]
            .into_iter()
            .flat_map(|r| sample_rest_lengths(&s, 0.05, 3, r))
            .collect();
        assert_eq!(whole, parts);
        let other_seed = sample_rest_lengths(&s, 0.05, 4, 0..40);
        assert_ne!(whole, other_seed);
        let nominal = s.rest_lengths();
        for row in whole.chunks_exact(m) {
            for (k, (r, r0)) in row.iter().zip(&nominal).enumerate() {
                if s.members()[k].actuated {
                    assert!((r - r0).abs() <= 0.05 && r != r0);
                } else {
                    assert_eq!(r, r0);
                }
            }
        }
    }

    #[test]
    fn shards_cover_the_job_disjointly() {
        for total in [0, 1, 7, 100, 101] {
            for count in [1, 2, 3, 8] {
                let mut next = 0;
                for index in 0..count {
                    let r = Shard { index, count }.range(total);
                    assert_eq!(r.start, next);
                    next = r.end;
                }
                assert_eq!(next, total);
            }
        }
        assert_eq!(Shard::parse("1/4"), Ok(Shard { index: 1, count: 4 }));
        for bad in ["3/2", "2/2", "0/0", "x/2", "1", "-1/2", "1/2/3"] {
            let e = Shard::parse(bad).unwrap_err();
            assert_eq!(e.argument, "shard", "{bad}");
        }
    }

    #[test]
    fn pools_are_independent_of_threads_and_report_counts() {
        let s = six_bar();
        let settings = SolverSettings::default();
        let one = generate_pool(&s, 0.05, 11, 0..24, &settings, 1).unwrap();
        let mut two = generate_pool(&s, 0.05, 11, 0..10, &settings, 2).unwrap();
        two.extend(generate_pool(&s, 0.05, 11, 10..24, &settings, 3).unwrap());
        assert_eq!(one, two);
        let table = one.table(&s).unwrap();
        assert_eq!(table.digest(), two.table(&s).unwrap().digest());
        let counts = table.counts();
        assert_eq!(counts["samples"], 24);
        assert_eq!(
            counts["usable"].as_u64().unwrap() + counts["excluded"].as_u64().unwrap(),
            24
        );
        // Every usable sample is a real equilibrium of its own rest lengths.
        let (m, dof) = (s.num_members(), s.dof());
        for b in 0..one.len() {
            if one.usable()[b] {
                let mut g = vec![0.0; dof];
                crate::energy::energy_gradient(
                    &s,
                    &one.positions[b * dof..(b + 1) * dof],
                    &one.rest_lengths[b * m..(b + 1) * m],
                    &mut g,
                );
                assert!(crate::energy::max_node_force(&g) <= settings.tol);
            }
        }
        let mut changed = one.clone();
        changed.positions[5] += 1e-15;
        assert_ne!(changed.table(&s).unwrap().digest(), table.digest());
        assert_eq!(PoolData::from_table(table).unwrap(), one);
        changed.energy.pop();
        let e = changed.table(&s).unwrap_err();
        assert!(
            e.problem.contains("\"energy\" has 23 values, expected 24"),
            "{e}"
        );
    }

    #[test]
    fn bad_spreads_are_named() {
        let s = six_bar();
        for spread in [f64::NAN, -0.1, 0.25, f64::INFINITY] {
            assert_eq!(check_spread(&s, spread).unwrap_err().argument, "spread");
        }
        let none = s.with_actuated(&[false; 30]).unwrap();
        assert_eq!(check_spread(&none, 0.01).unwrap_err().argument, "structure");
    }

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
            Distribution::parse("uniform").unwrap_err().argument,
            "distribution"
        );
        for name in ["tight", "authors"] {
            assert_eq!(Distribution::parse(name).unwrap().name(), name);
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

    #[test]
    fn metadata_round_trips_and_mismatches_are_named() {
        let s = six_bar();
        let settings = SolverSettings::default();
        let pool = generate_pool(&s, 0.05, 1, 0..4, &settings, 1).unwrap();
        let job = PoolJob {
            spread: 0.05,
            seed: 1,
            count: 8,
            shard: Some(Shard { index: 0, count: 2 }),
        };
        let table = pool.table(&s).unwrap();
        let mut meta = pool_metadata(&s, &job, &settings);
        table::seal(&mut meta, &table);
        let text = meta.to_string();
        let meta = parse_metadata("pool", "p.parquet", &text, "pool", Some(&s)).unwrap();
        assert_eq!(meta["sampling"]["shard"], "0/2");
        assert_eq!(meta["digest"], json!(table.digest()));
        assert_eq!(meta["counts"]["samples"], 4);
        table::verify(&meta, &table).unwrap();
        let rebuilt = structure_from_json(&meta["structure"]).unwrap();
        assert_eq!(structure_json(&rebuilt), structure_json(&s));

        let e = parse_metadata("pool", "p.parquet", &text, "openings", Some(&s)).unwrap_err();
        assert!(e.problem.contains("p.parquet") && e.problem.contains("openings"));
        let other = s.with_actuated(&[true; 30]).unwrap();
        let e = parse_metadata("pool", "p.parquet", &text, "pool", Some(&other)).unwrap_err();
        assert!(e.problem.contains("actuated"), "{e}");
        let v1 = text.replace("\"schema_version\":2", "\"schema_version\":1");
        parse_metadata("pool", "p.parquet", &v1, "pool", None).unwrap();
        let v3 = text.replace("\"schema_version\":2", "\"schema_version\":3");
        let e = parse_metadata("pool", "p.parquet", &v3, "pool", None).unwrap_err();
        assert!(e.problem.contains("schema_version 3, this version"), "{e}");
        let e = parse_metadata("pool", "p.parquet", "{not json", "pool", None).unwrap_err();
        assert!(e.problem.contains("not valid JSON"));
    }
}
