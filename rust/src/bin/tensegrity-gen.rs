//! `tensegrity-gen`: dataset generation without Python, writing the same Parquet schema
//! and metadata as `tensegrity_rs.datasets` (see docs/dataset-schema.md).

use clap::{Parser, Subcommand};
use std::io::Write;
use std::ops::ControlFlow;
use std::path::PathBuf;
use std::time::Instant;
use tensegrity::dataset::labels::parse_width_range;
use tensegrity::dataset::{
    self, jobs, parquet as pq, Dataset, Distribution, InverseMethod, OpeningsSettings,
    PoolSettings, Sampling, Shard,
};
use tensegrity::equilibrium::SolverSettings;
use tensegrity::fitting::Criterion;
use tensegrity::{structure_file, InputError, Result, Structure};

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
    /// The structure: six-bar, prism:P (P >= 3 struts) or a structure file (JSON,
    /// docs/structure-file.md).
    #[arg(long, default_value = "six-bar")]
    structure: String,
    /// Samples in the whole job (all shards together).
    #[arg(long, default_value_t = 50_000)]
    count: usize,
    /// Half-width of the uniform range of actuated rest lengths around nominal.
    #[arg(long, default_value_t = 0.05)]
    spread: f64,
    /// Solver tolerance on the largest net node force.
    #[arg(long, default_value_t = SolverSettings::default().tol)]
    tol: f64,
    /// Newton iterations before a sample counts as not converged.
    #[arg(long, default_value_t = SolverSettings::default().max_iter)]
    max_iter: usize,
    /// Count samples with a slack cable (shorter than its rest length) usable; by
    /// default they stay in the pool, flagged, but labelling does not use them.
    #[arg(long)]
    keep_slack: bool,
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
    /// The structure the pool must be of (six-bar, prism:P or a structure file): a pool
    /// of another structure is refused.
    #[arg(long)]
    structure: Option<String>,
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
    /// The structure the pool must be of (six-bar, prism:P or a structure file): a pool
    /// of another structure is refused.
    #[arg(long)]
    structure: Option<String>,
    /// svd (direction of least spread) or exact (minimum width of the convex hull).
    #[arg(long, default_value = "svd")]
    method: String,
    #[command(flatten)]
    out: Output,
}

/// The progress line on stderr.
struct Progress {
    what: &'static str,
    start: Instant,
    quiet: bool,
}

impl Progress {
    fn new(what: &'static str, quiet: bool) -> Self {
        Self {
            what,
            start: Instant::now(),
            quiet,
        }
    }

    /// Shows `done` of `total`; the job never stops (Ctrl-C ends the process).
    fn show(&self, done: usize, total: usize) -> ControlFlow<()> {
        if self.quiet {
            return ControlFlow::Continue(());
        }
        let secs = self.start.elapsed().as_secs_f64();
        let rate = done as f64 / secs.max(1e-9);
        eprint!(
            "\r{}: {done}/{total} ({:.0}%) {secs:.1} s, {rate:.0}/s   ",
            self.what,
            100.0 * done as f64 / total.max(1) as f64
        );
        if done == total {
            eprintln!();
        }
        let _ = std::io::stderr().flush();
        ControlFlow::Continue(())
    }
}

impl Output {
    fn threads(&self) -> Result<usize> {
        tensegrity::batch::thread_count(self.threads)
    }

    /// Runs `job` with a progress line, then writes what it made.
    fn run(
        &self,
        what: &'static str,
        job: impl FnOnce(usize, &mut jobs::Progress<'_>) -> Result<Option<Dataset>>,
    ) -> Result<()> {
        let threads = self.threads()?;
        dataset::files::check_destination("out", &self.out, self.force)?;
        let progress = Progress::new(what, self.quiet);
        let made = job(threads, &mut |done, total| progress.show(done, total))?;
        // The progress line never stops a job, so it always ends with its table.
        let Some(Dataset { table, metadata }) = made else {
            return Err(InputError::new(what, "was stopped before it finished"));
        };
        let meta = pq::write_table("out", &self.out, self.force, &table, metadata)?;
        eprintln!("wrote {}: {}", self.out.display(), meta["counts"]);
        Ok(())
    }
}

impl Job {
    fn shard(&self) -> Result<Option<Shard>> {
        self.shard.as_deref().map(Shard::parse).transpose()
    }
}

fn pool(args: &PoolArgs) -> Result<()> {
    let structure = structure_file::from_spec("structure", &args.structure)?;
    let settings = PoolSettings {
        spread: args.spread,
        seed: args.job.seed,
        count: args.count,
        solver: SolverSettings {
            tol: args.tol,
            max_iter: args.max_iter,
            ..SolverSettings::default()
        },
        keep_slack: args.keep_slack,
    };
    settings.check(&structure)?;
    let shard = args.job.shard()?;
    args.out.run("pool", |threads, progress| {
        jobs::pool_job(&structure, &settings, shard, threads, progress)
    })
}

fn openings(args: &OpeningsArgs) -> Result<()> {
    let criterion = args.criterion.parse::<Criterion>()?;
    dataset::labels::check_clearance(args.clearance)?;
    let width_range = args.width_range.as_deref();
    let width_range = width_range.map(parse_width_range).transpose()?;
    let distribution = args.distribution.parse::<Distribution>()?;
    let sampling = Sampling::new(distribution, args.count, width_range, args.max_draws, None)?;
    let settings = OpeningsSettings {
        sampling,
        seed: args.job.seed,
        criterion,
        clearance: args.clearance,
    };
    let shard = args.job.shard()?;
    dataset::shard::checked_range(args.count, shard)?;
    let expected = expected_structure(&args.structure)?;
    args.out.run("openings", |threads, progress| {
        let (structure, pool, pool_meta) = pq::read_pool(&args.pool, expected.as_ref())?;
        jobs::openings_job(
            &structure, &pool, &pool_meta, &settings, shard, threads, progress,
        )
    })
}

fn inverse(args: &InverseArgs) -> Result<()> {
    let method = args.method.parse::<InverseMethod>()?;
    let expected = expected_structure(&args.structure)?;
    args.out.run("inverse", |threads, progress| {
        let (structure, pool, pool_meta) = pq::read_pool(&args.pool, expected.as_ref())?;
        jobs::inverse_job(&structure, &pool, &pool_meta, method, threads, progress)
    })
}

/// The structure of `--structure`, when given, that an input pool must be of.
fn expected_structure(spec: &Option<String>) -> Result<Option<Structure>> {
    spec.as_deref()
        .map(|s| structure_file::from_spec("structure", s))
        .transpose()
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
