//! `lcv bench`: run a benchmark suite (resumable, shardable); `lcv bench merge`: combine
//! shard outputs.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::harness::{self, RunOptions, Shard, Suite};

/// Arguments of `lcv bench`.
#[derive(Debug, clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Args {
    /// `merge`, or nothing to run a suite.
    #[command(subcommand)]
    pub command: Option<Sub>,
    /// Suite file (TOML, see `benchmarks/README.md`).
    #[arg(long)]
    pub suite: Option<String>,
    /// Output directory; an existing one of the same suite and shard is resumed.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Run only shard K of N (1-based), e.g. `--shard 3/8` (Slurm: `$((SLURM_ARRAY_TASK_ID+1))/N`).
    #[arg(long)]
    pub shard: Option<String>,
    /// Stop after this many new rows (a time-boxed run; run again to resume).
    #[arg(long)]
    pub limit: Option<usize>,
    /// Do not write the report at the end of a complete unsharded run.
    #[arg(long)]
    pub no_report: bool,
    /// Print one line per row.
    #[arg(long, short)]
    pub verbose: bool,
    /// Also write every open-loop row's plan to `plans.jsonl` in the output directory.
    #[arg(long)]
    pub keep_plans: bool,
}

/// Subcommands of `lcv bench`.
#[derive(Debug, clap::Subcommand)]
pub enum Sub {
    /// Merge the output directories of every shard of a suite into one.
    Merge(MergeArgs),
}

/// Arguments of `lcv bench merge`.
#[derive(Debug, clap::Args)]
pub struct MergeArgs {
    /// Output directory of the merged results.
    #[arg(long)]
    pub out: PathBuf,
    /// The shard directories.
    #[arg(required = true)]
    pub shards: Vec<PathBuf>,
}

/// Runs the suite or the merge.
pub fn run(a: Args) -> Result<()> {
    if let Some(Sub::Merge(m)) = a.command {
        let dirs: Vec<&Path> = m.shards.iter().map(|p| p.as_path()).collect();
        let meta = harness::merge(&dirs, &m.out)?;
        eprintln!("merged {} shards of `{}` into {}", dirs.len(), meta.suite.name, m.out.display());
        crate::report::write_report(&m.out)?;
        return Ok(());
    }
    let suite_path = a.suite.ok_or_else(|| Error::invalid("--suite", "missing: give the suite file"))?;
    let out = a.out.ok_or_else(|| Error::invalid("--out", "missing: give the output directory"))?;
    let suite = Suite::load(&suite_path)?;
    if a.keep_plans && suite.kind != harness::SuiteKind::OpenLoop {
        return Err(Error::invalid(
            "--keep-plans",
            format!("{suite_path} is a closed-loop suite: only open-loop rows have a plan to keep"),
        ));
    }
    let shard = match &a.shard {
        Some(s) => Shard::parse(s)?,
        None => Shard::default(),
    };
    let opts = RunOptions {
        shard,
        limit: a.limit,
        closed_loop: harness::closed_loop::default_runner(),
        verbose: a.verbose,
        keep_plans: a.keep_plans,
        ..Default::default()
    };
    let stats = harness::run_suite(&suite, &out, &opts)?;
    eprintln!(
        "{}: {} rows written, {} already done, {} in {:.2} s (solves {:.2} s, instances {:.2} s, harness overhead {:.3} s)",
        suite.name,
        stats.rows_written,
        stats.rows_skipped,
        if stats.complete { "complete" } else { "incomplete (run again to resume)" },
        stats.wall_s,
        stats.solve_s,
        stats.instance_s,
        stats.overhead_s
    );
    if stats.complete && shard.n == 1 && !a.no_report {
        for p in crate::report::write_report(&out)? {
            eprintln!("wrote {}", p.display());
        }
    }
    Ok(())
}
