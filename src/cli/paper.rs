//! `lcv paper`: the paper's experiment on the built-in formulations.

use crate::control::ObserverKind;
use crate::error::{Error, Result};
use crate::formulation::PlantKind;
use crate::paper::{run as run_paper, PaperConfig};

use super::simulate::parse_plant;

/// Largest `--runs` and `--sweep-runs`: runs per material count or per sweep variant.
pub const MAX_RUNS: usize = 10_000;
/// Largest `--hours` per run.
pub const MAX_HOURS: f64 = 1000.0;
/// Runs per sweep variant when `--sweep-runs` is not given.
pub const DEFAULT_SWEEP_RUNS: usize = 5;

/// Arguments of `lcv paper`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Output directory.
    #[arg(long, default_value = "results/paper/")]
    pub out: String,
    /// Runs per material count.
    #[arg(long, default_value_t = 30)]
    pub runs: usize,
    /// Hours per run.
    #[arg(long, default_value_t = 1.0)]
    pub hours: f64,
    /// Material counts, comma separated (formulations `paper-<n>mat`).
    #[arg(long, default_value = "2,3,4", value_delimiter = ',')]
    pub materials: Vec<usize>,
    /// The MPC's solver.
    #[arg(long, default_value = crate::solvers::DEFAULT_SOLVER)]
    pub solver: String,
    /// Plant (`lcv` or `items`); default each formulation's.
    #[arg(long, value_parser = parse_plant)]
    pub plant: Option<PlantKind>,
    /// What the MPC sees: `camera` (camera + Kalman filter, the default) or `truth`.
    #[arg(long, default_value = "camera")]
    pub observer: ObserverKind,
    /// Also run the sensitivity sweep (surge intensity, price spread, capacity) on paper-3mat.
    #[arg(long)]
    pub sweep: bool,
    /// Also run the oracle MPC (true state and true future infeed) per seed: a bound on what
    /// perfect knowledge is worth, timed apart from the paper's protocol.
    #[arg(long)]
    pub oracle: bool,
    /// Runs per variant of the sweep (with `--sweep`); default 5.
    #[arg(long, requires = "sweep")]
    pub sweep_runs: Option<usize>,
    /// Skip the per-solve timing table of every solver.
    #[arg(long)]
    pub no_timings: bool,
    /// Only rewrite README.md from the tables already in --out (no runs).
    #[arg(long)]
    pub readme_only: bool,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
    /// Only capture the per-solve timing sets afresh and write them to this directory
    /// (`benchmarks/instances` is the one the build embeds; see
    /// `src/paper/timing_set.rs`), then stop.
    #[arg(long, value_name = "DIR")]
    pub freeze_timing_sets: Option<String>,
    /// Run the paper's physical experiment on the digital twin instead (`lab-2mat` on the
    /// item plant through the camera and filter; `src/paper/lab.rs`), writing into --out
    /// (the published one: `--out paper/lab/`); --runs is its runs per plant.
    #[arg(long, conflicts_with_all = ["sweep", "oracle", "readme_only", "freeze_timing_sets", "materials", "hours", "plant", "no_timings", "freeze_hard_sets", "fold_best_known"])]
    pub lab: bool,
    /// Minutes per lab run (with --lab).
    #[arg(long, requires = "lab", default_value_t = crate::paper::lab::DEFAULT_LAB_MINUTES)]
    pub lab_minutes: f64,
    /// Runs per variant of the lab's conditions study (mix held, sorter at half and twice
    /// its rate; with --lab; 0 skips it).
    #[arg(long, requires = "lab", default_value_t = crate::paper::lab::DEFAULT_VARIANT_RUNS)]
    pub lab_variant_runs: usize,
    /// Only draw the hard instance sets, search each entry for its best-known plan and write
    /// them to this directory (`benchmarks/instances`; see `src/paper/hard_sets.rs`), then stop.
    #[arg(long, value_name = "DIR")]
    pub freeze_hard_sets: Option<String>,
    /// Only fold the plans kept by benchmark runs (`--plans`) into these timing-set files
    /// (repeat for several) where they are better than an entry's best-known plan (see
    /// `src/paper/fold.rs`), then stop.
    #[arg(long, value_name = "SET.json", conflicts_with = "freeze_hard_sets", requires = "plans")]
    pub fold_best_known: Vec<std::path::PathBuf>,
    /// A results directory of `lcv bench --keep-plans` (with `--fold-best-known`; repeat for several).
    #[arg(long, value_name = "RESULTS")]
    pub plans: Vec<std::path::PathBuf>,
    /// Seconds of `global` search per hard instance (with `--freeze-hard-sets`).
    #[arg(long, default_value_t = 25.0, requires = "freeze_hard_sets")]
    pub hard_search_seconds: f64,
}

/// Runs the experiment and prints the table.
pub fn run(a: Args) -> Result<()> {
    // The files a freeze writes must be writable before its long search starts.
    for (flag, dir, files) in [
        ("--freeze-timing-sets", &a.freeze_timing_sets, &crate::paper::timing_set::SET_FILES),
        ("--freeze-hard-sets", &a.freeze_hard_sets, &crate::paper::hard_sets::HARD_SET_FILES),
    ] {
        for f in dir.iter().flat_map(|d| files.iter().map(move |f| std::path::Path::new(d).join(f))) {
            crate::io::check_writable_file(flag, &f)?;
        }
    }
    if let Some(dir) = &a.freeze_timing_sets {
        for path in crate::paper::freeze_timing_sets(std::path::Path::new(dir))? {
            println!("written {}", path.display());
        }
        println!("rebuild (cargo build --release) to embed them");
        return Ok(());
    }
    if !a.plans.is_empty() && a.fold_best_known.is_empty() {
        return Err(Error::invalid("--plans", "only with --fold-best-known"));
    }
    if !a.fold_best_known.is_empty() {
        let changed = crate::paper::fold::fold_best_known(&a.fold_best_known, &a.plans)?;
        for f in &changed {
            match f.before {
                Some(b) => {
                    println!("{}: {b:.9} -> {:.9} ({:+.4} %) by {}", f.entry, f.after, 100.0 * (f.after - b) / b.abs().max(1e-12), f.method)
                }
                None => println!("{}: (none) -> {:.9} by {}", f.entry, f.after, f.method),
            }
        }
        println!("{} entries folded; rebuild (cargo build --release) to embed a folded paper-3mat set", changed.len());
        return Ok(());
    }
    if let Some(dir) = &a.freeze_hard_sets {
        let s = a.hard_search_seconds;
        if !(s.is_finite() && s > 0.0 && s <= 86_400.0) {
            return Err(Error::invalid("--hard-search-seconds", format!("{s} must be in (0, 86400]")));
        }
        let seed = crate::paper::hard_sets::HARD_SET_SEED;
        for path in crate::paper::hard_sets::freeze_hard_sets(std::path::Path::new(dir), seed, s)? {
            println!("written {}", path.display());
        }
        return Ok(());
    }
    crate::solvers::by_name(&a.solver)?;
    super::common::check_out_dir("--out", &a.out)?;
    if a.lab {
        let cfg = crate::paper::lab::LabConfig {
            runs: a.runs,
            minutes: a.lab_minutes,
            variant_runs: a.lab_variant_runs,
            solver: a.solver,
            out: a.out.clone().into(),
            quiet: a.quiet,
        };
        let s = crate::paper::lab::run_lab(&cfg)?;
        print!("{}", crate::paper::lab_table_markdown(&s));
        println!("written to {}", a.out);
        return Ok(());
    }
    check(&a)?;
    let cfg = PaperConfig {
        runs: a.runs,
        hours: a.hours,
        materials: a.materials,
        solver: a.solver,
        plant: a.plant,
        observer: a.observer,
        out: a.out.clone().into(),
        quiet: a.quiet,
        sweep: a.sweep,
        sweep_runs: a.sweep_runs.unwrap_or(DEFAULT_SWEEP_RUNS),
        timings: !a.no_timings,
        readme_only: a.readme_only,
        oracle: a.oracle,
    };
    let s = run_paper(&cfg)?;
    print!("{}", crate::paper::tables_markdown(&s));
    println!("written to {}", a.out);
    Ok(())
}

/// Checks the sizes and lists of the arguments before anything runs; errors name the option.
fn check(a: &Args) -> Result<()> {
    if a.readme_only {
        return Ok(());
    }
    if !(1..=MAX_RUNS).contains(&a.runs) {
        return Err(Error::invalid("--runs", format!("{} is outside 1..={MAX_RUNS}", a.runs)));
    }
    if let Some(n) = a.sweep_runs {
        if !(1..=MAX_RUNS).contains(&n) {
            return Err(Error::invalid("--sweep-runs", format!("{n} is outside 1..={MAX_RUNS}")));
        }
    }
    if !(a.hours.is_finite() && a.hours > 0.0 && a.hours <= MAX_HOURS) {
        return Err(Error::invalid("--hours", format!("{} must be in (0, {MAX_HOURS}]", a.hours)));
    }
    for (j, n) in a.materials.iter().enumerate() {
        if crate::formulation::builtin(&format!("paper-{n}mat")).is_none() {
            return Err(Error::invalid("--materials", format!("{n}: no built-in formulation `paper-{n}mat` (2, 3 or 4)")));
        }
        if a.materials[..j].contains(n) {
            return Err(Error::invalid("--materials", format!("{n} is listed twice (it would give duplicated rows)")));
        }
    }
    Ok(())
}
