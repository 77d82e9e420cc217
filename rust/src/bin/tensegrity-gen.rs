//! `tensegrity-gen`: dataset generation without Python, writing the same Parquet schema
//! and metadata as `tensegrity_rs.datasets` (see docs/dataset-schema.md).

use clap::{Parser, Subcommand};
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;
use tensegrity::dataset::{
    self, parquet as pq, Cursor, Distribution, InverseData, InverseMethod, OpeningsData,
    OpeningsJob, OpeningsSampling, PoolJob, Shard,
};
use tensegrity::equilibrium::SolverSettings;
use tensegrity::fitting::Criterion;
use tensegrity::{InputError, Result};

#[derive(Parser)]
#[command(
    name = "tensegrity-gen",
    version,
    about = "Generate tensegrity datasets as Parquet files: pools of equilibria and \
             labelled openings",
    long_about = None
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Sample actuated rest lengths (nominal +/- spread) and solve their equilibria.
    Pool(PoolArgs),
    /// Direct fitting: random openings, each labelled with the best pool configuration
    /// that fits it.
    Openings(OpeningsArgs),
    /// Inverse fitting: each usable pool configuration with its tightest opening.
    Inverse(InverseArgs),
}

/// Options of sampled jobs.
#[derive(clap::Args)]
struct Job {
    /// Seed of the job; the same seed gives the same file whatever the threads or shards.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Write only shard I of N (0-based, contiguous ranges of the job's indices).
    #[arg(long, value_name = "I/N")]
    shard: Option<String>,
}

/// Options every subcommand shares.
#[derive(clap::Args)]
struct Output {
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Replace OUT if it exists.
    #[arg(long)]
    force: bool,
    /// No progress line on stderr.
    #[arg(long)]
    quiet: bool,
    /// Output Parquet file.
    out: PathBuf,
}

#[derive(clap::Args)]
struct PoolArgs {
    /// Structure preset: six-bar or prism-P (P >= 3 struts).
    #[arg(long, default_value = "six-bar")]
    structure: String,
    /// Samples in the whole job (all shards together).
    #[arg(long, default_value_t = 50_000)]
    count: usize,
    /// Half-width of the uniform range of actuated rest lengths around nominal.
    #[arg(long, default_value_t = 0.05)]
    spread: f64,
    /// Solver tolerance on the largest net node force.
    #[arg(long, default_value_t = 1e-9)]
    tol: f64,
    /// Newton iterations before a sample counts as not converged.
    #[arg(long, default_value_t = 100)]
    max_iter: usize,
    #[command(flatten)]
    job: Job,
    #[command(flatten)]
    out: Output,
}

#[derive(clap::Args)]
struct OpeningsArgs {
    /// The pool file to label against (from `tensegrity-gen pool` or the Python API).
    #[arg(long)]
    pool: PathBuf,
    /// Openings in the whole job (all shards together); with --distribution authors, the
    /// kept (fitted) openings.
    #[arg(long, default_value_t = 50_000)]
    count: usize,
    /// tight: widths between the pool's narrowest width along the direction and the nominal
    /// width, every opening kept; authors (the paper's authors' code): widths uniform in
    /// --width-range, only openings some pool configuration fits kept.
    #[arg(long, default_value = "tight")]
    distribution: String,
    /// Widths of --distribution authors [default: 0.05,1.05].
    #[arg(long, value_name = "LO,HI", allow_hyphen_values = true)]
    width_range: Option<String>,
    /// Candidates --distribution authors may draw for the whole job before it fails
    /// [default: max(10000, 100 x count)].
    #[arg(long)]
    max_draws: Option<u64>,
    /// Best fit by actuated rest lengths closest to nominal (rest_lengths) or by body-frame
    /// shape closest to nominal (shape).
    #[arg(long, default_value = "rest_lengths")]
    criterion: String,
    /// Label with the best configuration fitting (1 - clearance) times the width.
    #[arg(long, default_value_t = 0.0)]
    clearance: f64,
    #[command(flatten)]
    job: Job,
    #[command(flatten)]
    out: Output,
}

#[derive(clap::Args)]
struct InverseArgs {
    /// The pool file.
    #[arg(long)]
    pool: PathBuf,
    /// svd (direction of least spread) or exact (minimum width of the convex hull).
    #[arg(long, default_value = "svd")]
    method: String,
    #[command(flatten)]
    out: Output,
}

/// Items per progress step.
const CHUNK: usize = 2048;

/// Openings per labelling call: every call prepares the pool once (minimum widths of all
/// usable configurations), so labelling goes in at most four steps, of at most 2^20
/// openings so that a huge job never allocates all of them at once.
fn label_chunk(count: usize) -> usize {
    CHUNK.max(count.div_ceil(4).min(1 << 20))
}

struct Progress {
    what: &'static str,
    total: usize,
    start: Instant,
    quiet: bool,
}

impl Progress {
    fn new(what: &'static str, total: usize, quiet: bool) -> Self {
        Self {
            what,
            total,
            start: Instant::now(),
            quiet,
        }
    }

    fn show(&self, done: usize) {
        if self.quiet {
            return;
        }
        let secs = self.start.elapsed().as_secs_f64();
        let rate = done as f64 / secs.max(1e-9);
        eprint!(
            "\r{}: {done}/{} ({:.0}%) {secs:.1} s, {rate:.0}/s   ",
            self.what,
            self.total,
            100.0 * done as f64 / self.total.max(1) as f64
        );
        if done == self.total {
            eprintln!();
        }
        let _ = std::io::stderr().flush();
    }
}

impl Output {
    fn threads(&self) -> Result<usize> {
        tensegrity::batch::thread_count(self.threads)
    }
}

impl Job {
    fn shard(&self) -> Result<Option<Shard>> {
        self.shard.as_deref().map(Shard::parse).transpose()
    }

    /// The part of a job of `count` items this run does; an error if it is empty.
    fn range(&self, count: usize) -> Result<std::ops::Range<usize>> {
        if count == 0 {
            return Err(InputError::new("count", "must be at least 1"));
        }
        let range = dataset::job_range(count, self.shard()?);
        if range.is_empty() {
            return Err(InputError::new(
                "shard",
                format!("{:?} of a job of {count} is empty", self.shard),
            ));
        }
        Ok(range)
    }
}

/// Runs `step` over `range` in chunks, with a progress line.
fn chunked(
    what: &'static str,
    range: std::ops::Range<usize>,
    chunk: usize,
    quiet: bool,
    mut step: impl FnMut(std::ops::Range<usize>) -> Result<()>,
) -> Result<()> {
    let progress = Progress::new(what, range.len(), quiet);
    let mut lo = range.start;
    while lo < range.end {
        let hi = (lo + chunk).min(range.end);
        step(lo..hi)?;
        progress.show(hi - range.start);
        lo = hi;
    }
    Ok(())
}

fn pool(args: &PoolArgs) -> Result<()> {
    let (job, out) = (&args.job, &args.out);
    let structure = dataset::preset(&args.structure)?;
    dataset::check_spread(&structure, args.spread)?;
    let settings = SolverSettings {
        tol: args.tol,
        max_iter: args.max_iter,
        ..SolverSettings::default()
    };
    dataset::check_settings(&settings)?;
    let (threads, shard, range) = (out.threads()?, job.shard()?, job.range(args.count)?);
    dataset::files::check_destination("out", &out.out, out.force)?;
    let mut data = dataset::PoolData::default();
    chunked("pool", range, CHUNK, out.quiet, |r| {
        let part =
            dataset::generate_pool(&structure, args.spread, job.seed, r, &settings, threads)?;
        data.extend(part);
        Ok(())
    })?;
    let meta = dataset::pool_metadata(
        &structure,
        &PoolJob {
            spread: args.spread,
            seed: job.seed,
            count: args.count,
            shard,
        },
        &settings,
    );
    write(out, &data.table(&structure)?, meta)
}

fn openings(args: &OpeningsArgs) -> Result<()> {
    let (job, out) = (&args.job, &args.out);
    let criterion = args.criterion.parse::<Criterion>()?;
    dataset::check_clearance(args.clearance)?;
    let width_range = args.width_range.as_deref();
    let width_range = width_range.map(dataset::parse_width_range).transpose()?;
    let authors = Distribution::parse(&args.distribution)?.settings(
        args.count,
        width_range,
        args.max_draws,
    )?;
    let (threads, shard, range) = (out.threads()?, job.shard()?, job.range(args.count)?);
    dataset::files::check_destination("out", &out.out, out.force)?;
    let (structure, pool, pool_meta) = pq::read_pool(&args.pool, None)?;
    let usable = pool.usable();
    dataset::check_pool_arrays(
        &structure,
        Some(&pool.rest_lengths),
        &pool.positions,
        &usable,
    )?;
    let mut data = OpeningsData::default();
    let (mut cursor, mut first) = (Cursor::default(), None);
    let chunk = label_chunk(range.len());
    chunked("openings", range, chunk, out.quiet, |r| {
        let (directions, widths) = match &authors {
            None => dataset::sample_openings(
                &structure,
                &pool.positions,
                &usable,
                job.seed,
                r.clone(),
                threads,
            )?,
            Some(settings) => {
                let part = dataset::sample_authors_openings(
                    &structure,
                    &pool.positions,
                    &usable,
                    job.seed,
                    settings,
                    args.clearance,
                    cursor,
                    r.clone(),
                    threads,
                )?;
                first.get_or_insert(part.start);
                cursor = part.cursor;
                (part.directions, part.widths)
            }
        };
        let (directions, labels) = dataset::label_openings(
            &structure,
            &pool.rest_lengths,
            &pool.positions,
            &usable,
            &directions,
            &widths,
            criterion,
            args.clearance,
            threads,
        )?;
        data.opening_id.extend(r.map(|i| i as u64));
        data.directions.extend(directions);
        data.widths.extend(widths);
        for label in labels {
            data.sample_id
                .push(label.map(|(row, _)| pool.sample_id[row]));
            data.label_width.push(label.map(|(_, w)| w));
        }
        Ok(())
    })?;
    let sampling = match authors {
        None => OpeningsSampling::Tight,
        Some(settings) => OpeningsSampling::Authors {
            settings,
            candidates: first.unwrap_or(0)..cursor.candidate,
        },
    };
    let meta = dataset::openings_metadata(
        &structure,
        &pool_meta,
        &OpeningsJob {
            count: args.count,
            seed: job.seed,
            shard,
            criterion: dataset::criterion_name(criterion).to_string(),
            clearance: args.clearance,
            sampling,
        },
    );
    write(out, &data.table(&structure)?, meta)
}

fn inverse(args: &InverseArgs) -> Result<()> {
    let out = &args.out;
    let method = InverseMethod::parse(&args.method)?;
    let threads = out.threads()?;
    dataset::files::check_destination("out", &out.out, out.force)?;
    let (structure, pool, pool_meta) = pq::read_pool(&args.pool, None)?;
    let usable = pool.usable();
    dataset::check_pool_arrays(&structure, None, &pool.positions, &usable)?;
    let rows: Vec<usize> = (0..pool.len()).filter(|&b| usable[b]).collect();
    let dof = structure.dof();
    let mut data = InverseData {
        method: method.name().to_string(),
        ..InverseData::default()
    };
    chunked("inverse", 0..rows.len(), CHUNK, out.quiet, |r| {
        let x: Vec<f64> = rows[r.clone()]
            .iter()
            .flat_map(|&b| pool.positions[b * dof..(b + 1) * dof].iter().copied())
            .collect();
        let (directions, widths) = dataset::inverse_openings(&structure, &x, method, threads)?;
        data.sample_id
            .extend(rows[r].iter().map(|&b| pool.sample_id[b]));
        data.directions.extend(directions);
        data.widths.extend(widths);
        Ok(())
    })?;
    let meta = dataset::inverse_metadata(&structure, &pool_meta, method.name());
    write(out, &data.table(&structure)?, meta)
}

/// Writes the table with its metadata sealed, and reports its counts.
fn write(out: &Output, table: &dataset::Table, meta: serde_json::Value) -> Result<()> {
    let meta = pq::write_table("out", &out.out, out.force, table, meta)?;
    eprintln!("wrote {}: {}", out.out.display(), meta["counts"]);
    Ok(())
}

fn main() {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Pool(args) => pool(args),
        Command::Openings(args) => openings(args),
        Command::Inverse(args) => inverse(args),
    };
    if let Err(e) = result {
        eprintln!("tensegrity-gen: error: {e}");
        std::process::exit(2);
    }
}
