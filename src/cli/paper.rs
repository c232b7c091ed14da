//! `lcv paper`: the paper's experiment on the built-in formulations.

use crate::control::ObserverKind;
use crate::error::Result;
use crate::formulation::PlantKind;
use crate::paper::{run as run_paper, PaperConfig};

use super::simulate::parse_plant;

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
    /// Runs per variant of the sweep.
    #[arg(long, default_value_t = 5)]
    pub sweep_runs: usize,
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
}

/// Runs the experiment and prints the table.
pub fn run(a: Args) -> Result<()> {
    if let Some(dir) = &a.freeze_timing_sets {
        for path in crate::paper::freeze_timing_sets(std::path::Path::new(dir))? {
            println!("written {}", path.display());
        }
        println!("rebuild (cargo build --release) to embed them");
        return Ok(());
    }
    crate::solvers::by_name(&a.solver)?;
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
        sweep_runs: a.sweep_runs,
        timings: !a.no_timings,
        readme_only: a.readme_only,
        oracle: a.oracle,
    };
    let s = run_paper(&cfg)?;
    print!("{}", crate::paper::tables_markdown(&s));
    println!("written to {}", a.out);
    Ok(())
}
