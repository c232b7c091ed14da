//! The benchmark harness: runs a suite (instances x solvers x repetitions, or closed-loop
//! runs of controllers) and records one long-format row per measurement, resumable,
//! shardable and mergeable. Tables and figures come from [`crate::report`].
//!
//! Output directory of a run: `meta.json` (the suite as run, its hash, the shard, the
//! number of rows of the suite, the machine, run statistics), `results.csv` +
//! `results.json` (open loop) or `closed_loop.csv` + `closed_loop.json` (closed loop),
//! and, when asked ([`RunOptions::keep_plans`]), `plans.jsonl`: one [`PlanRecord`] per
//! open-loop row, the plan the solver returned (so a better plan than an instance set's
//! `best_known` can be folded into it, [`crate::paper::fold`]).
//!
//! `meta.json` is written before the first row, so a directory holding rows always says
//! which suite they belong to: a run into a directory of another suite, or into one
//! holding results without a `meta.json`, is refused. A merge counts each shard's rows
//! against the shard's share of the suite instead of trusting its `complete` flag.
//!
//! Usage: [`Suite::load`] a suite file, [`run_suite`] it into a directory (run it again to
//! resume; [`RunOptions`] selects a shard), [`merge`] shard directories, then
//! [`crate::report::write_report`] on the result (`lcv bench`, `lcv bench merge`,
//! `lcv report`).

pub mod closed_loop;
pub mod machine;
pub mod suite;
pub mod table;

use std::path::Path;
use std::time::Instant;

use serde::{Deserialize, Serialize};

pub use closed_loop::{ClosedLoopJob, ClosedLoopRunner};
pub use machine::Machine;
pub use suite::{Suite, SuiteKind};
pub use table::{Kind, Table};

use crate::error::{Error, Result};
use crate::mpc::{Problem, SolveReport, Status};
use table::float_cell;

/// Version tag of `meta.json`.
pub const META_SCHEMA: &str = "lcv-bench/1";

/// Columns of the open-loop results: one row per (instance, solver, repetition).
pub const OPEN_LOOP_COLUMNS: table::Columns = &[
    ("job", Kind::Int),
    ("instance", Kind::Text),
    ("set", Kind::Text),
    ("formulation", Kind::Text),
    ("seed", Kind::Int),
    ("step", Kind::Int),
    ("materials", Kind::Int),
    ("volumes", Kind::Int),
    ("horizon", Kind::Int),
    ("solver", Kind::Text),
    ("solver_name", Kind::Text),
    ("rep", Kind::Int),
    ("status", Kind::Text),
    ("detail", Kind::Text),
    ("value", Kind::Float),
    ("bound", Kind::Float),
    ("iterations", Kind::Int),
    ("evaluations", Kind::Int),
    ("gradient_evaluations", Kind::Int),
    ("time_s", Kind::Float),
    ("solver_time_s", Kind::Float),
    ("best_known", Kind::Float),
    ("known_bound", Kind::Float),
];

/// Columns that hold measured times (the only ones that differ between two runs of a
/// deterministic suite).
pub const TIMING_COLUMNS: &[&str] =
    &["time_s", "solver_time_s", "solve_median_s", "solve_p95_s", "solve_max_s", "deadline_misses", "solve_p99_s"];

/// A deterministic slice of a suite: shard `k` of `n` (1-based).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// This shard, `1..=n`.
    pub k: usize,
    /// Number of shards.
    pub n: usize,
}

impl Default for Shard {
    fn default() -> Self {
        Shard { k: 1, n: 1 }
    }
}

impl Shard {
    /// Parses `K/N` with `1 <= K <= N` (1-based: a Slurm array index is 0-based, so pass
    /// `$((SLURM_ARRAY_TASK_ID+1))/N`).
    pub fn parse(s: &str) -> Result<Self> {
        let bad = || Error::invalid("--shard", format!("`{s}`: expected K/N with 1 <= K <= N (e.g. 2/8)"));
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let (k, n): (usize, usize) = (k.trim().parse().map_err(|_| bad())?, n.trim().parse().map_err(|_| bad())?);
        if n == 0 || k == 0 || k > n {
            return Err(bad());
        }
        Ok(Shard { k, n })
    }

    /// Whether unit `index` (an (instance, solver) pair, or a closed-loop run) belongs to
    /// this shard: round robin, `index mod n == k - 1`.
    pub fn owns(&self, index: usize) -> bool {
        index % self.n == self.k - 1
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.k, self.n)
    }
}

/// Statistics of one invocation of `lcv bench` on a directory.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RunStats {
    /// UTC start time.
    pub started: String,
    /// Rows this invocation added.
    pub rows_written: usize,
    /// Rows found already done and skipped.
    pub rows_skipped: usize,
    /// Whether every row of the shard is present at the end.
    pub complete: bool,
    /// Wall time of the invocation (s).
    pub wall_s: f64,
    /// Of which inside solver calls (or closed-loop runs) (s).
    pub solve_s: f64,
    /// Of which generating or reading instances (s).
    pub instance_s: f64,
    /// The rest: the harness's own overhead (solver construction, re-scoring, writing rows) (s).
    pub overhead_s: f64,
}

/// `meta.json` of an output directory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Meta {
    /// Always [`META_SCHEMA`].
    pub schema: String,
    /// Hash of the suite as run (hex FNV-1a of its canonical JSON).
    pub suite_hash: String,
    /// The shard this directory holds (`1/1` for a whole or merged run).
    pub shard: Shard,
    /// Rows of the whole suite (every shard); `None` in directories written before it was
    /// recorded (resuming one with `lcv bench` records it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub jobs: Option<usize>,
    /// Shard directories merged into this one, if merged.
    #[serde(default)]
    pub merged_from: Vec<String>,
    /// The machine of the first invocation.
    pub machine: Machine,
    /// Every invocation on this directory.
    pub runs: Vec<RunStats>,
    /// The suite.
    pub suite: Suite,
}

/// Hex FNV-1a 64 of the suite's canonical JSON: equal suites give equal hashes.
pub fn suite_hash(s: &Suite) -> String {
    fnv_hex(&serde_json::to_string(s).expect("serialisable"))
}

/// Hex FNV-1a 64 of an instance's JSON: the key a kept plan is matched to its instance by.
pub fn instance_hash(i: &crate::instance::Instance) -> String {
    fnv_hex(&serde_json::to_string(i).expect("serialisable"))
}

fn fnv_hex(text: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// Builds a solver from its name and settings: [`crate::solvers::build`] unless a test
/// or an embedding program supplies its own registry.
pub type SolverFactory = fn(&str, &crate::solvers::Settings) -> Result<Box<dyn crate::mpc::Solver>>;

/// Options of a run.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// The slice of the suite to run.
    pub shard: Shard,
    /// Stop after this many new rows (a time-boxed run; the next invocation resumes).
    pub limit: Option<usize>,
    /// The closed-loop runner; `None` makes closed-loop suites an error.
    pub closed_loop: Option<ClosedLoopRunner>,
    /// Print one line per row on stderr.
    pub verbose: bool,
    /// The solver registry.
    pub solvers: SolverFactory,
    /// Append every open-loop row's plan to `plans.jsonl` ([`PLANS_FILE`]). A directory
    /// with rows is resumed only with the setting it was run with.
    pub keep_plans: bool,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            shard: Shard::default(),
            limit: None,
            closed_loop: None,
            verbose: false,
            solvers: crate::solvers::build,
            keep_plans: false,
        }
    }
}

/// File of the kept plans in a results directory (JSON Lines, one [`PlanRecord`] each).
pub const PLANS_FILE: &str = "plans.jsonl";

/// One kept plan: the row it belongs to and the plan the solver returned.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanRecord {
    /// The row's job number.
    pub job: u64,
    /// The row's instance id.
    pub instance: String,
    /// The instance's own name (for a timing-set entry, the name of its instance).
    pub formulation: String,
    /// [`instance_hash`] of the instance solved (absent in files written before it was
    /// recorded, which are matched by `formulation` alone).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instance_hash: Option<String>,
    /// The solver's label.
    pub solver: String,
    /// The repetition.
    pub rep: usize,
    /// The plan's value on the true model, as the harness scored it ($).
    pub value: f64,
    /// Wall time of the solve that returned it (s).
    pub time_s: f64,
    /// The plan as returned (speed changes, volumes per step per step).
    pub plan: Vec<f64>,
}

/// Reads the kept plans of a results directory. A last line cut short (a run killed while
/// writing it) is skipped; any other line that does not parse is an error naming it.
pub fn read_plans(dir: &Path) -> Result<Vec<PlanRecord>> {
    let p = dir.join(PLANS_FILE);
    let text = crate::io::read_text(&p)?;
    let lines: Vec<&str> = text.lines().collect();
    let mut out = Vec::with_capacity(lines.len());
    for (i, line) in lines.iter().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        match serde_json::from_str::<PlanRecord>(line) {
            Ok(r) => out.push(r),
            Err(_) if i + 1 == lines.len() && !text.ends_with('\n') => {}
            Err(e) => return Err(Error::parse(format!("{} line {}", p.display(), i + 1), e)),
        }
    }
    Ok(out)
}

/// Cuts a last line left short by a killed run off `plans.jsonl`, so that the records a
/// resumed run appends start on a line of their own.
fn repair_plans(dir: &Path) -> Result<()> {
    let p = dir.join(PLANS_FILE);
    if !p.is_file() {
        return Ok(());
    }
    let text = crate::io::read_text(&p)?;
    if text.is_empty() || text.ends_with('\n') {
        return Ok(());
    }
    let keep = text.rfind('\n').map_or(0, |i| i + 1);
    crate::io::write_atomic(&p, &text.as_bytes()[..keep])
}

fn append_plan(dir: &Path, rec: &PlanRecord) -> Result<()> {
    use std::io::Write;
    let p = dir.join(PLANS_FILE);
    let mut f = std::fs::OpenOptions::new().create(true).append(true).open(&p).map_err(|e| Error::io(p.display().to_string(), e))?;
    let line = serde_json::to_string(rec).expect("serialisable") + "\n";
    f.write_all(line.as_bytes()).map_err(|e| Error::io(p.display().to_string(), e))
}

/// Reads `meta.json` of `dir`: its schema, its shard (`1 <= k <= n`) and its row count (at
/// most [`suite::MAX_JOBS`]) are checked, so an edited file is bad input, not a panic.
pub fn read_meta(dir: &Path) -> Result<Meta> {
    let p = dir.join("meta.json");
    let text = crate::io::read_text(&p)?;
    let meta: Meta = serde_json::from_str(&text).map_err(|e| Error::parse(p.display().to_string(), e))?;
    if meta.schema != META_SCHEMA {
        return Err(Error::invalid("meta.json: schema", format!("`{}`, expected `{META_SCHEMA}`", meta.schema)));
    }
    let Shard { k, n } = meta.shard;
    if n == 0 || k == 0 || k > n || n > suite::MAX_JOBS {
        return Err(Error::invalid(
            format!("{}: shard", p.display()),
            format!("{k}/{n}: expected K/N with 1 <= K <= N <= {}", suite::MAX_JOBS),
        ));
    }
    if let Some(j) = meta.jobs.filter(|&j| j > suite::MAX_JOBS) {
        return Err(Error::invalid(format!("{}: jobs", p.display()), format!("{j} rows is beyond the limit {}", suite::MAX_JOBS)));
    }
    Ok(meta)
}

fn write_meta(dir: &Path, meta: &Meta) -> Result<()> {
    crate::io::write_atomic(dir.join("meta.json"), (serde_json::to_string_pretty(meta).expect("serialisable") + "\n").as_bytes())
}

/// Files of a results directory that only `lcv bench` writes.
const RESULT_FILES: &[&str] = &["meta.json", "results.csv", "results.json", "closed_loop.csv", "closed_loop.json", PLANS_FILE];

/// The meta of `dir` for `suite` and `shard` (`jobs` rows in the whole suite): the
/// existing one when resuming (it must be the same suite, shard and row count), or a new
/// one. A directory holding results but no `meta.json` (written by an older build killed
/// before its end) is refused: nothing says which suite its rows belong to; so is any
/// other non-empty directory without one (only temporaries of a killed run may be there).
fn open_meta(dir: &Path, suite: &Suite, shard: Shard, jobs: usize) -> Result<Meta> {
    let hash = suite_hash(suite);
    if dir.join("meta.json").exists() {
        let mut meta = read_meta(dir)?;
        if meta.suite_hash != hash {
            return Err(Error::invalid(
                "--out",
                format!("{} holds results of another suite (or an edited one); use a new directory", dir.display()),
            ));
        }
        if meta.shard != shard {
            return Err(Error::invalid("--shard", format!("{} holds shard {}, not {shard}", dir.display(), meta.shard)));
        }
        if meta.jobs.is_some_and(|j| j != jobs) {
            return Err(Error::invalid(
                "--out",
                format!(
                    "{} was run when the suite had {} rows, it now has {jobs} (an instance file changed?); use a new directory",
                    dir.display(),
                    meta.jobs.unwrap_or(0)
                ),
            ));
        }
        meta.jobs = Some(jobs);
        return Ok(meta);
    }
    if let Some(f) = RESULT_FILES[1..].iter().find(|f| dir.join(f).exists()) {
        return Err(Error::invalid(
            "--out",
            format!("{} holds {f} but no meta.json: nothing says which suite its rows belong to; use a new directory", dir.display()),
        ));
    }
    // Anything else (bar the temporaries of a killed first run) is not ours: results and
    // the report would be written among unrelated files (`--out .`).
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir.display().to_string(), e))?;
    for e in entries {
        let name = e.map_err(|e| Error::io(dir.display().to_string(), e))?.file_name().to_string_lossy().into_owned();
        if !RESULT_FILES.iter().any(|f| crate::io::is_temp_of(&name, f)) {
            return Err(Error::invalid(
                "--out",
                format!(
                    "{} is not empty (it holds `{name}`) and holds no meta.json of a run to resume; give a new or empty directory",
                    dir.display()
                ),
            ));
        }
    }
    Ok(Meta {
        schema: META_SCHEMA.into(),
        suite_hash: hash,
        shard,
        jobs: Some(jobs),
        merged_from: vec![],
        machine: Machine::detect(),
        runs: vec![],
        suite: suite.clone(),
    })
}

/// File stem of the results table of a suite kind.
pub fn results_stem(kind: SuiteKind) -> &'static str {
    match kind {
        SuiteKind::OpenLoop => "results",
        SuiteKind::ClosedLoop => "closed_loop",
    }
}

/// Columns of the results table of a suite kind.
pub fn results_columns(kind: SuiteKind) -> table::Columns {
    match kind {
        SuiteKind::OpenLoop => OPEN_LOOP_COLUMNS,
        SuiteKind::ClosedLoop => closed_loop::CLOSED_LOOP_COLUMNS,
    }
}

/// The unit a row of a suite of `kind` belongs to, which [`Shard::owns`] assigns: the
/// (instance, solver) pair of open-loop job `job` (`repetitions` rows each), or the
/// closed-loop run itself.
pub fn job_unit(kind: SuiteKind, repetitions: usize, job: u64) -> usize {
    match kind {
        SuiteKind::OpenLoop => job as usize / repetitions.max(1),
        SuiteKind::ClosedLoop => job as usize,
    }
}

/// Number of rows of `shard` in a suite of `kind` with `jobs` rows in all.
pub fn shard_rows(kind: SuiteKind, repetitions: usize, jobs: usize, shard: Shard) -> usize {
    (0..jobs as u64).filter(|&j| shard.owns(job_unit(kind, repetitions, j))).count()
}

/// Checks that every row of `table` is one of `shard`'s rows of a suite of `jobs` rows
/// (`what` names the directory in the error).
fn check_rows_belong(table: &Table, suite: &Suite, jobs: usize, shard: Shard, field: &str, what: &str) -> Result<()> {
    for r in table.rows() {
        let job: u64 = r[0].parse().expect("checked on load");
        if job >= jobs as u64 || !shard.owns(job_unit(suite.kind, suite.repetitions, job)) {
            return Err(Error::invalid(
                field,
                format!("{what}: row of job {job} is not a row of shard {shard} of this suite ({jobs} rows); use a new directory"),
            ));
        }
    }
    Ok(())
}

/// Number of closed-loop runs of a closed-loop suite (formulations x seeds x controllers,
/// with `best-constant`).
fn closed_loop_jobs(suite: &Suite) -> usize {
    let c = suite.closed_loop.as_ref().expect("validated closed-loop suite");
    c.formulations.len() * suite.closed_loop_seeds().len() * (c.controllers.len() + usize::from(c.best_constant))
}

/// Runs (or resumes) `suite` into `dir`: every row of the shard not yet present is
/// measured and written at once. `meta.json` is written before the first row and again
/// at the end. Returns this invocation's statistics.
pub fn run_suite(suite: &Suite, dir: &Path, opts: &RunOptions) -> Result<RunStats> {
    let t0 = Instant::now();
    if suite.kind == SuiteKind::OpenLoop {
        suite.check_solvers(opts.solvers)?;
    }
    let runner = match suite.kind {
        SuiteKind::ClosedLoop => Some(opts.closed_loop.ok_or_else(|| {
            Error::Failed(
                "closed-loop suites need the closed-loop runner, which is not available in this build \
                 (see harness::closed_loop::default_runner)"
                    .into(),
            )
        })?),
        SuiteKind::OpenLoop => None,
    };
    let mut stats = RunStats { started: machine::now_utc(), ..Default::default() };
    let t_inst = Instant::now();
    let (instance_jobs, jobs) = match suite.kind {
        SuiteKind::OpenLoop => {
            let ij = suite.instance_jobs()?;
            let n = ij.len() * suite.solvers.len() * suite.repetitions;
            (ij, n)
        }
        SuiteKind::ClosedLoop => (Vec::new(), closed_loop_jobs(suite)),
    };
    stats.instance_s += t_inst.elapsed().as_secs_f64();
    if dir.exists() && !dir.is_dir() {
        return Err(Error::invalid("--out", format!("{} exists and is not a directory", dir.display())));
    }
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir.display().to_string(), e))?;
    let mut meta = open_meta(dir, suite, opts.shard, jobs)?;
    crate::io::remove_stale_temps(dir, RESULT_FILES);
    let mut table = Table::open(dir, results_stem(suite.kind), results_columns(suite.kind))?;
    check_rows_belong(&table, suite, jobs, opts.shard, "--out", &dir.display().to_string())?;
    // Every row keeps its plan, or none does: a resume may not switch --keep-plans.
    let kept = dir.join(PLANS_FILE).exists();
    if !table.is_empty() && opts.keep_plans != kept {
        let shown = dir.display();
        return Err(Error::invalid(
            "--keep-plans",
            if kept {
                format!("{shown} keeps its rows' plans: resume it with --keep-plans")
            } else {
                format!("{shown} holds rows run without --keep-plans ({}), whose plans are lost: use a new directory", table.len())
            },
        ));
    }
    // Recorded before the first row: a kill from here on leaves a directory that names its
    // suite, and an invocation marked incomplete until it ends.
    meta.runs.push(stats.clone());
    write_meta(dir, &meta)?;
    if opts.keep_plans {
        repair_plans(dir)?;
    }
    let complete = match runner {
        None => run_open_loop(suite, &instance_jobs, &mut table, opts, &mut stats, dir)?,
        Some(r) => closed_loop::run_closed_loop(suite, r, &mut table, opts, &mut stats)?,
    };
    stats.complete = complete && table.len() == shard_rows(suite.kind, suite.repetitions, jobs, opts.shard);
    stats.wall_s = t0.elapsed().as_secs_f64();
    stats.overhead_s = (stats.wall_s - stats.solve_s - stats.instance_s).max(0.0);
    table.save()?;
    *meta.runs.last_mut().expect("pushed above") = stats.clone();
    write_meta(dir, &meta)?;
    Ok(stats)
}

/// Checks a solver's report against the problem and scores its plan on the true model
/// independently: returns the status to record (the solver's, or `Rejected` with the reason
/// when the plan has the wrong length or leaves the rate limits, the reported value differs
/// from the true score, or a bound is below the plan's own value) and the true value ($).
pub fn verify_report(problem: &Problem, rep: &SolveReport) -> (Status, f64) {
    let mut plan = rep.plan.clone();
    let mut ws = problem.workspace();
    if plan.len() != problem.n_vars() {
        return (Status::Rejected(format!("plan of {} entries for {} variables", plan.len(), problem.n_vars())), f64::NAN);
    }
    let in_bounds = problem.instance.check_plan(&plan).is_ok();
    problem.sanitize(&mut plan);
    let value = problem.value(&plan, &mut ws);
    if !in_bounds {
        return (Status::Rejected("plan outside the rate limits (scored after projection)".into()), value);
    }
    if !(rep.value - value).abs().le(&(1e-9 * value.abs().max(1.0))) {
        return (Status::Rejected(format!("reported value {} differs from the true-model score {value}", rep.value)), value);
    }
    if let Some(b) = rep.bound {
        if b.is_nan() || b < value - 1e-9 * value.abs().max(1.0) {
            return (Status::Rejected(format!("certified bound {b} is below the true value {value} of its own plan")), value);
        }
    }
    (rep.status.clone(), value)
}

/// The status column and detail of a status (see [`crate::mpc::status`]).
pub fn status_cells(s: &Status) -> (String, String) {
    (s.as_str().to_string(), s.detail())
}

fn run_open_loop(
    suite: &Suite,
    jobs: &[suite::InstanceJob],
    table: &mut Table,
    opts: &RunOptions,
    stats: &mut RunStats,
    dir: &Path,
) -> Result<bool> {
    let (ns, reps) = (suite.solvers.len(), suite.repetitions);
    let mut complete = true;
    for (i, ij) in jobs.iter().enumerate() {
        let mut problem: Option<Problem> = None;
        for (s, entry) in suite.solvers.iter().enumerate() {
            let pair = i * ns + s;
            if !opts.shard.owns(pair) {
                continue;
            }
            for rep in 0..reps {
                let job = (pair * reps + rep) as u64;
                if table.has(job) {
                    stats.rows_skipped += 1;
                    continue;
                }
                if opts.limit.is_some_and(|l| stats.rows_written >= l) {
                    complete = false;
                    continue;
                }
                if problem.is_none() {
                    let t = Instant::now();
                    let inst = ij.build().map_err(|e| e.in_field(|field| format!("instance {}: {field}", ij.id)))?;
                    problem = Some(Problem::new(inst));
                    stats.instance_s += t.elapsed().as_secs_f64();
                }
                let p = problem.as_ref().expect("built above");
                let mut solver = (opts.solvers)(&entry.name, &entry.settings)?;
                let start = ij.start_plan(p.n_vars());
                let t = Instant::now();
                let rep_out = solver.solve(p, &start, &suite.budget_of(entry));
                let elapsed = t.elapsed().as_secs_f64();
                stats.solve_s += elapsed;
                let (status, value) = verify_report(p, &rep_out);
                let (st, detail) = status_cells(&status);
                let m = &p.instance.model;
                let cells = vec![
                    job.to_string(),
                    ij.id.clone(),
                    ij.set.clone(),
                    ij.formulation.clone(),
                    ij.seed.to_string(),
                    ij.step.to_string(),
                    m.n_materials().to_string(),
                    m.n_volumes().to_string(),
                    p.n_vars().to_string(),
                    entry.label().to_string(),
                    entry.name.clone(),
                    rep.to_string(),
                    st.clone(),
                    detail,
                    float_cell(Some(value)),
                    float_cell(rep_out.bound),
                    rep_out.iterations.to_string(),
                    rep_out.evaluations.to_string(),
                    rep_out.gradient_evaluations.to_string(),
                    float_cell(Some(elapsed)),
                    float_cell(Some(rep_out.wall_time.as_secs_f64())),
                    float_cell(ij.known().0),
                    float_cell(ij.known().1),
                ];
                // The plan goes first: a run killed between the two writes repeats the
                // row on resume, and a repeated plan is harmless where a lost one is not.
                if opts.keep_plans {
                    let rec = PlanRecord {
                        job,
                        instance: ij.id.clone(),
                        formulation: ij.formulation.clone(),
                        instance_hash: Some(instance_hash(&p.instance)),
                        solver: entry.label().to_string(),
                        rep,
                        value,
                        time_s: elapsed,
                        plan: rep_out.plan.clone(),
                    };
                    append_plan(dir, &rec)?;
                }
                table.push(cells)?;
                stats.rows_written += 1;
                if opts.verbose {
                    eprintln!("[{}] {} {} rep {rep}: {st} value {value:.6} in {elapsed:.4} s", job, ij.id, entry.label());
                }
            }
        }
    }
    Ok(complete)
}

/// Checks the output directory of a merge before any work: it does not exist, is empty, or
/// holds an earlier merge of the same suite (`meta.json` with `merged_from`), so a merge
/// never writes its results over a run, another suite's results or unrelated files.
fn check_merge_out(out: &Path, suite_hash: &str) -> Result<()> {
    let shown = out.display();
    let Ok(mut entries) = std::fs::read_dir(out) else { return Ok(()) };
    if entries.next().is_none() {
        return Ok(());
    }
    if !out.join("meta.json").is_file() {
        return Err(Error::invalid("--out", format!("{shown} is not empty and holds no results; give a new directory")));
    }
    let meta = read_meta(out).map_err(|e| Error::invalid("--out", format!("{shown} holds a meta.json that does not read ({e})")))?;
    if meta.merged_from.is_empty() || meta.suite_hash != suite_hash {
        return Err(Error::invalid(
            "--out",
            format!(
                "{shown} holds results that are not an earlier merge of this suite; merging would overwrite them; give a new directory"
            ),
        ));
    }
    Ok(())
}

/// Merges shard directories into `out`: every shard `1..=N` of one suite exactly once,
/// each holding exactly its rows (counted against the suite, not taken from its
/// `complete` flag); the merged rows equal those of an unsharded run (in job order).
/// `out` must not be one of the shards, and must be new, empty or an earlier merge of
/// the same suite.
pub fn merge(inputs: &[&Path], out: &Path) -> Result<Meta> {
    if inputs.is_empty() {
        return Err(Error::invalid("merge", "give the shard directories to merge"));
    }
    if let Some(d) = inputs.iter().find(|d| crate::io::same_file(out, d)) {
        return Err(Error::invalid("--out", format!("{} is also the shard {}; merging would overwrite it", out.display(), d.display())));
    }
    if out.exists() && !out.is_dir() {
        return Err(Error::invalid("--out", format!("{} exists and is not a directory", out.display())));
    }
    let metas: Vec<Meta> = inputs.iter().map(|d| read_meta(d)).collect::<Result<_>>()?;
    let first = &metas[0];
    check_merge_out(out, &first.suite_hash)?;
    let n = first.shard.n;
    let mut seen = vec![false; n];
    for (d, m) in inputs.iter().zip(&metas) {
        if m.suite_hash != first.suite_hash {
            return Err(Error::invalid("merge", format!("{} holds another suite than {}", d.display(), inputs[0].display())));
        }
        if m.shard.n != n || seen[m.shard.k - 1] {
            return Err(Error::invalid("merge", format!("{}: shard {} repeats or does not fit {n} shards", d.display(), m.shard)));
        }
        seen[m.shard.k - 1] = true;
        // Every shard kept its rows' plans, or none did: else plans.jsonl would lack rows.
        let (kept, first_kept) = (d.join(PLANS_FILE).exists(), inputs[0].join(PLANS_FILE).exists());
        if kept != first_kept {
            let (with, without) = if kept { (*d, inputs[0]) } else { (inputs[0], *d) };
            return Err(Error::invalid(
                "merge",
                format!(
                    "{}: shard {} was run without --keep-plans but {} kept its plans: the merged {PLANS_FILE} would lack its rows; rerun it with --keep-plans into a new directory",
                    without.display(),
                    if kept { metas[0].shard } else { m.shard },
                    with.display()
                ),
            ));
        }
        if !m.runs.last().is_some_and(|r| r.complete) {
            return Err(Error::invalid("merge", format!("{}: shard {} is not complete; resume it first", d.display(), m.shard)));
        }
    }
    if let Some(k) = seen.iter().position(|s| !s) {
        return Err(Error::invalid("merge", format!("shard {}/{n} is missing", k + 1)));
    }
    let kind = first.suite.kind;
    let reps = first.suite.repetitions;
    let jobs = first.jobs.ok_or_else(|| {
        Error::invalid(
            "merge",
            format!(
                "{}: written before shards recorded their row count; resume each shard once with this build \
                 (`lcv bench --suite FILE --out DIR --shard K/N`, nothing is rerun) to record it",
                inputs[0].display()
            ),
        )
    })?;
    let mut table = Table::new(results_columns(kind));
    for (d, m) in inputs.iter().zip(&metas) {
        if m.jobs != Some(jobs) {
            return Err(Error::invalid(
                "merge",
                format!("{} records {:?} rows for the suite, {} records {jobs}", d.display(), m.jobs, inputs[0].display()),
            ));
        }
        let p = d.join(format!("{}.csv", results_stem(kind)));
        let mut shard = Table::new(results_columns(kind));
        shard.load_csv(&crate::io::read_text(&p)?, &p.display().to_string())?;
        check_rows_belong(&shard, &first.suite, jobs, m.shard, "merge", &d.display().to_string())?;
        let want = shard_rows(kind, reps, jobs, m.shard);
        if shard.len() != want {
            return Err(Error::invalid(
                "merge",
                format!("{}: shard {} holds {} rows of its {want}; resume it first", d.display(), m.shard, shard.len()),
            ));
        }
        for r in shard.rows() {
            table.insert(r.clone())?;
        }
    }
    std::fs::create_dir_all(out).map_err(|e| Error::io(out.display().to_string(), e))?;
    table.set_files(out, results_stem(kind));
    table.save()?;
    // Kept plans: every shard's, in job order.
    if inputs.iter().any(|d| d.join(PLANS_FILE).exists()) {
        let mut plans = Vec::new();
        for d in inputs.iter().filter(|d| d.join(PLANS_FILE).exists()) {
            plans.extend(read_plans(d)?);
        }
        plans.sort_by_key(|r| r.job);
        let text: String = plans.iter().map(|r| serde_json::to_string(r).expect("serialisable") + "\n").collect();
        crate::io::write_atomic(out.join(PLANS_FILE), text.as_bytes())?;
    }
    let meta = Meta {
        schema: META_SCHEMA.into(),
        suite_hash: first.suite_hash.clone(),
        shard: Shard::default(),
        jobs: Some(jobs),
        merged_from: inputs.iter().map(|d| d.display().to_string()).collect(),
        machine: first.machine.clone(),
        runs: metas.iter().flat_map(|m| m.runs.iter().cloned()).collect(),
        suite: first.suite.clone(),
    };
    write_meta(out, &meta)?;
    Ok(meta)
}
