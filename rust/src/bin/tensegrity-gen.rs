//! `tensegrity-gen`: dataset generation without Python, writing the same Parquet schema
//! and metadata as `tensegrity_rs.datasets` (see docs/dataset-schema.md).

use clap::{Parser, Subcommand};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;
use tensegrity::dataset::{self, parquet as pq, PoolJob, Shard};
use tensegrity::equilibrium::SolverSettings;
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
}

/// Options every subcommand shares.
#[derive(clap::Args)]
struct Common {
    /// Seed of the job; the same seed gives the same file whatever the threads or shards.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Write only shard I of N (0-based, contiguous ranges of the job's indices).
    #[arg(long, value_name = "I/N")]
    shard: Option<String>,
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
    common: Common,
}

/// Items per progress step.
const CHUNK: usize = 2048;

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

impl Common {
    fn threads(&self) -> Result<usize> {
        match self.threads {
            None => Ok(tensegrity::batch::default_threads()),
            Some(0) => Err(InputError::new("threads", "must be at least 1")),
            Some(t) => Ok(t),
        }
    }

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

fn pool(args: &PoolArgs) -> Result<()> {
    let c = &args.common;
    let structure = dataset::preset(&args.structure)?;
    dataset::check_spread(&structure, args.spread)?;
    let settings = SolverSettings {
        tol: args.tol,
        max_iter: args.max_iter,
        ..SolverSettings::default()
    };
    dataset::check_settings(&settings)?;
    let (threads, shard, range) = (c.threads()?, c.shard()?, c.range(args.count)?);
    pq::check_destination("out", &c.out, c.force)?;
    let progress = Progress::new("pool", range.len(), c.quiet);
    let mut data = dataset::PoolData::default();
    let mut lo = range.start;
    while lo < range.end {
        let hi = (lo + CHUNK).min(range.end);
        data.extend(dataset::generate_pool(
            &structure,
            args.spread,
            c.seed,
            lo..hi,
            &settings,
            threads,
        )?);
        progress.show(hi - range.start);
        lo = hi;
    }
    let job = PoolJob {
        spread: args.spread,
        seed: c.seed,
        count: args.count,
        shard,
    };
    let meta = dataset::pool_metadata(&structure, &job, &settings, &data);
    pq::write_pool(&c.out, &data, &structure, &meta, c.force)?;
    report(&c.out, &meta["counts"]);
    Ok(())
}

fn report(path: &Path, counts: &serde_json::Value) {
    eprintln!("wrote {}: {counts}", path.display());
}

fn main() {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Pool(args) => pool(args),
    };
    if let Err(e) = result {
        eprintln!("tensegrity-gen: error: {e}");
        std::process::exit(2);
    }
}
