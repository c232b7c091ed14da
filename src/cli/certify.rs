//! `lcv certify`: spatial branch-and-bound on one instance; the incumbent plan, its
//! certified bound and gap (`crate::solvers::bnb`).

use std::time::Duration;

use indicatif::{ProgressBar, ProgressStyle};

use super::common::to_json;
use crate::error::{Error, Result};
use crate::formulation::show;
use crate::instance::Instance;
use crate::mpc::{Budget, Problem};
use crate::solvers::bnb::{certify, BnbSettings, Branching, Progress};

/// Largest instance `lcv certify` takes, in materials x volumes x horizon: the relaxation's
/// LP grows in proportion (each node's LP is allocated whole), and beyond this it would take
/// more memory than a workstation has; the committed hard sets' largest entry is 63,232.
/// (`bnb` itself refuses a problem beyond `crate::solvers::relaxation::MAX_LP_ENTRIES`, a
/// looser limit on one LP's memory; a certificate holds up to three such LPs, the root's
/// and the two children's.)
pub const MAX_CERTIFY_SIZE: usize = 200_000;

/// Arguments of `lcv certify`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Instance JSON (from `lcv snapshot`); or, with `--entry`, a timing set (JSON, as in
    /// `benchmarks/instances/`) whose entry is certified.
    #[arg(long)]
    pub instance: String,
    /// Entry of the timing set `--instance` to certify, from its `best_known` plan (or
    /// its start plan when it has none) as the first incumbent.
    #[arg(long)]
    pub entry: Option<usize>,
    /// Local solvers that propose incumbents, comma-separated (`none`: only the start plan
    /// and the node LPs' plans).
    #[arg(long, default_value = "lbfgs-adjoint,spg-speed")]
    pub local: String,
    /// Relative gap at which to stop (`(bound - value) / max(|bound|, 1e-3)`).
    #[arg(long, default_value_t = 1e-3)]
    pub gap: f64,
    /// Wall-time budget (s).
    #[arg(long, default_value_t = 60.0)]
    pub time_s: f64,
    /// Most nodes branched.
    #[arg(long, default_value_t = 100_000)]
    pub max_nodes: usize,
    /// Rounds of reduced-cost tightening of each node's speeds (0: off).
    #[arg(long, default_value_t = 0)]
    pub tighten_rounds: usize,
    /// Optimization-based bound tightening of the first this many steps' speeds at the
    /// root (two LPs each; 0: off).
    #[arg(long, default_value_t = 0)]
    pub obbt_steps: usize,
    /// Optimization-based bound tightening of this many station loads at the root, the
    /// loosest first (two LPs each; 0: off).
    #[arg(long, default_value_t = 0)]
    pub obbt_loads: usize,
    /// Branching rule: `widest` (the widest speed interval) or `violation` (the step whose
    /// LP solution is furthest from the true products).
    #[arg(long, default_value = "widest")]
    pub branching: String,
    /// Threads solving node LPs: 2 solves the two children of a node at once (the same
    /// tree as 1, sooner).
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Print the certificate (with the plan) as JSON.
    #[arg(long)]
    pub json: bool,
    /// No progress bar on stderr.
    #[arg(long)]
    pub quiet: bool,
}

/// Checks the flags; errors name the flag.
fn check(a: &Args) -> Result<()> {
    if !(a.gap.is_finite() && (0.0..1.0).contains(&a.gap)) {
        return Err(Error::invalid("--gap", format!("{} must be in [0, 1)", show(a.gap))));
    }
    if !(a.time_s.is_finite() && a.time_s > 0.0 && a.time_s <= 86_400.0) {
        return Err(Error::invalid("--time-s", format!("{} must be in (0, 86400]", show(a.time_s))));
    }
    if !(1..=2).contains(&a.threads) {
        return Err(Error::invalid("--threads", format!("{} must be 1 or 2", a.threads)));
    }
    Ok(())
}

/// Certifies the instance and prints value, bound, gap, nodes, time and the plan.
pub fn run(a: Args) -> Result<()> {
    check(&a)?;
    let text = crate::io::read_text(&a.instance)?;
    match (a.entry, crate::instance::schema_of(&text)) {
        (None, Some(s)) if s.starts_with("lcv-timing-set/") => {
            return Err(Error::invalid(
                "--entry",
                format!("{} is a timing set (`{s}`): give --entry K to certify its entry K", a.instance),
            ));
        }
        (Some(_), Some(s)) if s == crate::instance::INSTANCE_SCHEMA => {
            return Err(Error::invalid("--entry", format!("{} is an instance (`{s}`), not a timing set: drop --entry", a.instance)));
        }
        _ => {}
    }
    let (inst, start) = match a.entry {
        None => (Instance::from_json_str(&text, &a.instance)?, None),
        Some(k) => {
            let set = crate::paper::timing_set::TimingSet::from_json_str(&text, &a.instance)?;
            let n = set.entries.len();
            let e =
                set.entries.into_iter().nth(k).ok_or_else(|| Error::invalid("--entry", format!("{k} is past the set's {n} entries")))?;
            let plan = e.best_known.map_or(e.start, |b| b.plan);
            (e.instance, Some(plan))
        }
    };
    let size = inst.model.n_materials().saturating_mul(inst.model.n_volumes()).saturating_mul(inst.horizon);
    if size > MAX_CERTIFY_SIZE {
        return Err(Error::invalid(
            "--instance",
            format!("materials x volumes x horizon = {size} is beyond certify's limit {MAX_CERTIFY_SIZE}: the relaxation's LP would not fit in memory"),
        ));
    }
    let branching = match a.branching.as_str() {
        "widest" => Branching::Widest,
        "violation" => Branching::Violation,
        other => return Err(Error::invalid("--branching", format!("`{other}` is not `widest` or `violation`"))),
    };
    let problem = Problem::new(inst);
    let local = if a.local == "none" { Vec::new() } else { a.local.split(',').map(|s| s.trim().to_string()).collect() };
    let settings = BnbSettings {
        gap: a.gap,
        max_nodes: a.max_nodes,
        tighten_rounds: a.tighten_rounds,
        obbt_steps: a.obbt_steps,
        obbt_loads: a.obbt_loads,
        threads: a.threads,
        branching,
        local,
        ..BnbSettings::default()
    };
    // Name the flag the user typed, not the solver setting it fills.
    const FLAGS: [&str; 7] = ["gap", "max_nodes", "tighten_rounds", "obbt_steps", "obbt_loads", "threads", "local"];
    settings.validate().map_err(|e| {
        e.in_field(|f| match f.strip_prefix("solver.bnb.").filter(|k| FLAGS.contains(k)) {
            Some(k) => format!("--{}", k.replace('_', "-")),
            None => f.to_string(),
        })
    })?;
    let budget = Budget { max_iterations: usize::MAX, max_time: Duration::from_secs_f64(a.time_s) };
    let bar = if a.quiet { ProgressBar::hidden() } else { ProgressBar::new_spinner() };
    if let Ok(style) = ProgressStyle::with_template("certify [{elapsed_precise}] {msg}") {
        bar.set_style(style);
    }
    bar.enable_steady_tick(Duration::from_millis(250));
    let mut report = |pr: &Progress| {
        let gap = crate::solvers::bnb::relative_gap(pr.bound, pr.value);
        bar.set_message(format!(
            "{} nodes, {} open, value {:.6}, bound {:.6}, gap {:.4} %",
            pr.nodes,
            pr.open,
            pr.value,
            pr.bound,
            100.0 * gap
        ));
        bar.tick();
    };
    let start = start.unwrap_or_else(|| vec![0.0; problem.n_vars()]);
    let cert = certify(&problem, &start, &budget, &settings, Some(&mut report));
    bar.finish_and_clear();
    if a.json {
        print!("{}", to_json(&cert));
        return Ok(());
    }
    println!("value       {:.6} $", cert.value);
    match (cert.bound, cert.gap) {
        (Some(b), Some(g)) => println!("bound       {b:.6} $ (gap {:.4} %)", 100.0 * g),
        _ => println!("bound       none (the root relaxation was not solved)"),
    }
    if let Some(rb) = cert.root_bound {
        println!("root bound  {rb:.6} $ ({:.3} s)", cert.root_seconds);
    }
    println!("status      {}", cert.status);
    println!("nodes       {} branched, {} open", cert.nodes, cert.open);
    println!(
        "lp          {} variables, {} rows, {} nonzeros; {} interior-point iterations",
        cert.lp_size.0, cert.lp_size.1, cert.lp_size.2, cert.lp_iterations
    );
    println!("lps         {} solved, of which {} bound tightening; {} loads shrunk", cert.lps, cert.obbt_lps, cert.loads_shrunk);
    println!("time        {:.3} s", cert.seconds);
    let plan: Vec<String> = cert.plan.iter().map(|u| format!("{u:.6}")).collect();
    println!("plan        {}", plan.join(" "));
    Ok(())
}
