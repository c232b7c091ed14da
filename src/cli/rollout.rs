//! `lcv rollout`: score a speed-change sequence on an instance with the true model.

use serde::Serialize;

use super::common::to_json;
use crate::error::Result;
use crate::instance::Instance;

/// Arguments of `lcv rollout`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Instance JSON (from `lcv snapshot`).
    #[arg(long)]
    pub instance: String,
    /// Controls CSV: header `u`, one speed change per step (volumes per step per step).
    #[arg(long)]
    pub controls: String,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct Scored {
    instance: String,
    steps: Vec<StepRow>,
    terminal: f64,
    total: f64,
}

#[derive(Serialize)]
struct StepRow {
    step: usize,
    r: f64,
    value: f64,
}

/// Reads a controls CSV: a header with a `u` column, then one finite number per row (read
/// by [`crate::csvio::read_column`]: byte-order mark, quoted fields and `#` comments accepted).
pub fn read_controls(text: &str, origin: &str) -> Result<Vec<f64>> {
    crate::csvio::read_column(text, origin, "u", "with a `u` column")
}

/// Scores the controls and prints per-step values and `J`.
pub fn run(a: Args) -> Result<()> {
    let inst = Instance::from_json_str(&crate::io::read_text(&a.instance)?, &a.instance)?;
    let u = read_controls(&crate::io::read_text(&a.controls)?, &a.controls)?;
    inst.check_plan(&u)?;
    let tr = inst.score_traced(&u);
    let out = Scored {
        instance: inst.name.clone(),
        steps: tr.steps.iter().zip(&tr.r).enumerate().map(|(k, (s, r))| StepRow { step: k, r: *r, value: s.value }).collect(),
        terminal: tr.terminal,
        total: tr.total,
    };
    if a.json {
        print!("{}", to_json(&out));
    } else {
        println!("{:>6} {:>10} {:>12}", "step", "r", "value");
        for s in &out.steps {
            println!("{:>6} {:>10.4} {:>12.6}", s.step, s.r, s.value);
        }
        println!("terminal {:.6}\nJ {:.6}", out.terminal, out.total);
    }
    Ok(())
}
