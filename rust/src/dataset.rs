//! Datasets: deterministic sampling, pools of equilibria, direct and inverse fitting
//! labels, shards, and the provenance metadata every dataset file carries.
//!
//! Determinism: sample `i` of a job with seed `s` draws from its own generator, seeded
//! from `(s, stream, i)` (see [`Rng::for_sample`]), so results do not depend on the thread
//! count, the chunking, or the sharding of the job.
//!
//! The Parquet reader and writer used by the CLI live in [`parquet`] (feature `cli`);
//! the Python package writes the same schema with polars and uses the metadata built here.

#[cfg(feature = "cli")]
pub mod parquet;

use crate::batch::map_batch;
use crate::equilibrium::{solve_batch, SolverSettings, Start};
use crate::error::{check_finite, check_len, InputError, Result};
use crate::fitting::{best_fit, check_openings, criterion_costs, narrowest_along, Criterion};
use crate::geometry::{min_width_opening, svd_opening, width};
use crate::structure::{Member, MemberKind, Structure};
use serde_json::{json, Value};
use std::ops::Range;

/// The version of the file layout and metadata described in `docs/dataset-schema.md`.
pub const SCHEMA_VERSION: u64 = 1;
/// The Parquet key-value metadata key holding the provenance JSON.
pub const METADATA_KEY: &str = "tensegrity_rs";

/// Random streams: one per kind of draw, so adding one kind never shifts another.
pub mod stream {
    pub const REST_LENGTHS: u64 = 1;
    pub const OPENINGS: u64 = 2;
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
        return Ok(crate::structure::six_bar());
    }
    match name.strip_prefix("prism-").map(str::parse::<usize>) {
        Some(Ok(p)) => crate::structure::prism(p),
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

    /// Checks the column lengths agree with each other and with `structure`.
    pub fn check(&self, structure: &Structure) -> Result<()> {
        let n = self.len();
        let columns = [
            (
                "rest_lengths",
                self.rest_lengths.len(),
                n * structure.num_members(),
            ),
            ("positions", self.positions.len(), n * structure.dof()),
            ("converged", self.converged.len(), n),
            ("stable", self.stable.len(), n),
            ("iterations", self.iterations.len(), n),
            ("residual", self.residual.len(), n),
            ("energy", self.energy.len(), n),
        ];
        for (name, got, want) in columns {
            if got != want {
                return Err(InputError::new(
                    name,
                    format!("has {got} values, expected {want} for {n} samples"),
                ));
            }
        }
        Ok(())
    }

    /// A content digest of every column (FNV-1a, 64 bit, over little-endian bytes).
    ///
    /// Stored in the pool's metadata, checked when the pool is read, and copied into
    /// every labels file made from the pool, so labels cannot silently meet another pool.
    pub fn digest(&self) -> String {
        let mut h = Fnv::new();
        h.write(&(self.len() as u64).to_le_bytes());
        self.sample_id
            .iter()
            .for_each(|v| h.write(&v.to_le_bytes()));
        for col in [&self.rest_lengths, &self.positions] {
            col.iter().for_each(|v| h.write(&v.to_bits().to_le_bytes()));
        }
        for col in [&self.converged, &self.stable] {
            col.iter().for_each(|&v| h.write(&[v as u8]));
        }
        self.iterations
            .iter()
            .for_each(|v| h.write(&v.to_le_bytes()));
        for col in [&self.residual, &self.energy] {
            col.iter().for_each(|v| h.write(&v.to_bits().to_le_bytes()));
        }
        format!("fnv1a64:{:016x}", h.0)
    }

    /// Sample counts for the metadata and for reports.
    pub fn counts(&self) -> Value {
        let count = |flags: &[bool]| flags.iter().filter(|&&f| f).count();
        let usable = self.usable();
        json!({
            "samples": self.len(),
            "converged": count(&self.converged),
            "stable": count(&self.stable),
            "usable": count(&usable),
            "excluded": self.len() - count(&usable),
        })
    }
}

struct Fnv(u64);

impl Fnv {
    fn new() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }

    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 ^ b as u64).wrapping_mul(0x0000_0100_0000_01B3);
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
    if settings.max_iter == 0 {
        return Err(InputError::new("max_iter", "must be at least 1"));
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

    pub fn fitted(&self) -> usize {
        self.sample_id.iter().filter(|s| s.is_some()).count()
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
    let mut directions = Vec::with_capacity(3 * range.len());
    let mut draws = Vec::with_capacity(range.len());
    for i in range {
        let mut rng = Rng::for_sample(seed, stream::OPENINGS, i as u64);
        directions.extend(rng.unit_vector());
        draws.push(rng.uniform());
    }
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

/// The metadata of a pool file.
pub fn pool_metadata(
    structure: &Structure,
    job: &PoolJob,
    settings: &SolverSettings,
    pool: &PoolData,
) -> Value {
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
    map.insert("counts".into(), pool.counts());
    map.insert("digest".into(), json!(pool.digest()));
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
    /// The openings were given by the caller rather than sampled.
    pub given: bool,
}

/// The metadata of a direct-fitting openings file made from the pool `pool_meta`.
pub fn openings_metadata(
    structure: &Structure,
    pool_meta: &Value,
    job: &OpeningsJob,
    openings: usize,
    fitted: usize,
) -> Value {
    let range = job_range(job.count, job.shard);
    let mut map = common_metadata("openings", structure);
    let sampling = if job.given {
        json!({"distribution": "given by the caller", "count": job.count})
    } else {
        json!({
            "distribution": "directions uniform on the sphere; widths uniform between the \
                narrowest width of any usable pool configuration along the direction and the \
                nominal configuration's width along it",
            "seed": job.seed,
            "count": job.count,
            "shard": job.shard.map(|s| s.spec()),
            "start": range.start,
            "stop": range.end,
        })
    };
    map.insert("sampling".into(), sampling);
    map.insert(
        "labelling".into(),
        json!({"criterion": job.criterion, "clearance": job.clearance}),
    );
    map.insert("solver".into(), pool_meta["solver"].clone());
    map.insert("pool".into(), pool_identity(pool_meta));
    map.insert(
        "counts".into(),
        json!({"openings": openings, "fitted": fitted, "unfitted": openings - fitted}),
    );
    Value::Object(map)
}

/// The metadata of an inverse-fitting file made from the pool `pool_meta`.
pub fn inverse_metadata(
    structure: &Structure,
    pool_meta: &Value,
    method: &str,
    count: usize,
) -> Value {
    let mut map = common_metadata("inverse", structure);
    map.insert("sampling".into(), json!({"method": method}));
    map.insert("solver".into(), pool_meta["solver"].clone());
    map.insert("pool".into(), pool_identity(pool_meta));
    map.insert("counts".into(), json!({"openings": count}));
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
    if version != Some(SCHEMA_VERSION) {
        return Err(fail(format!(
            "has schema_version {}, this version of tensegrity_rs reads {SCHEMA_VERSION}",
            meta["schema_version"]
        )));
    }
    if meta["kind"].as_str() != Some(kind) {
        return Err(fail(format!(
            "is a {} file, expected a {kind:?} file",
            meta["kind"]
        )));
    }
    if let Some(s) = structure {
        compare_structures(&structure_json(s), &meta["structure"]).map_err(|field| {
            fail(format!(
                "was made for another structure (its {field:?} differs from the given structure's)"
            ))
        })?;
    } else {
        structure_from_json(&meta["structure"]).map_err(|e| fail(e.to_string()))?;
    }
    Ok(meta)
}

/// The first field where two structure JSONs differ; positions compare to 1e-9.
fn compare_structures(ours: &Value, theirs: &Value) -> std::result::Result<(), String> {
    for field in [
        "num_nodes",
        "members",
        "is_rod",
        "stiffness",
        "rest_lengths",
        "actuated",
    ] {
        if ours[field] != theirs[field] {
            return Err(field.to_string());
        }
    }
    let close = match (
        ours["nominal_positions"].as_array(),
        theirs["nominal_positions"].as_array(),
    ) {
        (Some(a), Some(b)) => {
            a.len() == b.len()
                && a.iter()
                    .zip(b)
                    .all(|(x, y)| match (x.as_f64(), y.as_f64()) {
                        (Some(x), Some(y)) => (x - y).abs() <= 1e-9,
                        _ => false,
                    })
        }
        _ => false,
    };
    if close {
        Ok(())
    } else {
        Err("nominal_positions".to_string())
    }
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
    use crate::structure::six_bar;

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
        assert_eq!(one.digest(), two.digest());
        one.check(&s).unwrap();
        let counts = one.counts();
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
        assert_ne!(changed.digest(), one.digest());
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
        let text = pool_metadata(&s, &job, &settings, &pool).to_string();
        let meta = parse_metadata("pool", "p.parquet", &text, "pool", Some(&s)).unwrap();
        assert_eq!(meta["sampling"]["shard"], "0/2");
        assert_eq!(meta["digest"], json!(pool.digest()));
        let rebuilt = structure_from_json(&meta["structure"]).unwrap();
        assert_eq!(structure_json(&rebuilt), structure_json(&s));

        let e = parse_metadata("pool", "p.parquet", &text, "openings", Some(&s)).unwrap_err();
        assert!(e.problem.contains("p.parquet") && e.problem.contains("openings"));
        let other = s.with_actuated(&[true; 30]).unwrap();
        let e = parse_metadata("pool", "p.parquet", &text, "pool", Some(&other)).unwrap_err();
        assert!(e.problem.contains("actuated"), "{e}");
        let v2 = text.replace("\"schema_version\":1", "\"schema_version\":2");
        let e = parse_metadata("pool", "p.parquet", &v2, "pool", None).unwrap_err();
        assert!(e.problem.contains("schema_version 2"), "{e}");
        let e = parse_metadata("pool", "p.parquet", "{not json", "pool", None).unwrap_err();
        assert!(e.problem.contains("not valid JSON"));
    }
}
