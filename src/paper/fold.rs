//! Folding kept plans into a timing set's best-known plans: a benchmark run with
//! `lcv bench --keep-plans` writes every solver's plan to `plans.jsonl`; [`fold_best_known`]
//! (`lcv paper --fold-best-known SET.json --plans RESULTS`) makes the best of them an
//! entry's best-known plan where it scores higher on the true model than the entry's
//! current one (or where the entry has none), polished by `pqn-speed`. So the reference of
//! a set is the best plan any recorded run found, the IPOPT peer's included, and a value is
//! never taken on trust: every kept plan is checked against the rate limits and scored
//! afresh.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use super::timing_set::{BestKnown, TimingSet};
use crate::error::{Error, Result};
use crate::harness::PlanRecord;
use crate::mpc::{Budget, Problem};
use crate::solvers::{build, Settings};

/// Iterations of the `pqn-speed` polish of a folded plan (its stall test off: the polish
/// runs until it converges, finds no gain, or uses them all).
pub const FOLD_POLISH_ITERATIONS: usize = 1000;

/// What [`fold_best_known`] changed in one entry.
#[derive(Clone, Debug, PartialEq)]
pub struct Folded {
    /// The entry's instance name (`hard-hopper/3`, `paper-3mat/T100/...`).
    pub entry: String,
    /// Its best-known value before ($); `None` where it had none.
    pub before: Option<f64>,
    /// And after ($).
    pub after: f64,
    /// The new best-known plan's `method`.
    pub method: String,
}

/// Folds the plans kept by benchmark runs (each of `runs` a results directory holding
/// `plans.jsonl`) into the timing sets `sets` (files, rewritten in place). Every set is
/// read and checked before any is rewritten; a set given twice, or a results directory
/// without `plans.jsonl`, is bad input.
///
/// Per entry, the kept plans of its instance are those matched by
/// [`crate::harness::instance_hash`] (the same instance to the bit, not just the same
/// name; a record without a hash, from an older build, by the instance's name) and inside
/// the rate limits; each is scored on the true model. When the best of them scores above
/// the entry's best-known value, or the entry has none, it is polished by `pqn-speed`
/// ([`FOLD_POLISH_ITERATIONS`]) and the better of the two becomes the best-known plan: its
/// `method` names the solver and the run, its `seconds` adds the solve's and the polish's
/// wall time to the entry's earlier search, its `seed` is kept (0 for an entry that had
/// none). A set is written back (temporary file, then rename) only if an entry changed,
/// with a note of the fold in its description. Returns what changed, in the order of the
/// sets and entries.
pub fn fold_best_known(sets: &[PathBuf], runs: &[PathBuf]) -> Result<Vec<Folded>> {
    if sets.is_empty() {
        return Err(Error::invalid("--fold-best-known", "give the timing-set files to fold into"));
    }
    if runs.is_empty() {
        return Err(Error::invalid("--plans", "give the results directories whose kept plans to fold"));
    }
    // Every set is read and checked before any is folded, so a bad one rewrites none.
    let mut parsed: Vec<(&Path, TimingSet)> = Vec::with_capacity(sets.len());
    for (j, path) in sets.iter().enumerate() {
        if let Some(earlier) = sets[..j].iter().find(|e| crate::io::same_file(e, path)) {
            return Err(Error::invalid("--fold-best-known", format!("{} is given twice (also as {})", path.display(), earlier.display())));
        }
        let text = crate::io::read_text(path)?;
        let set = TimingSet::from_json_str(&text, &path.display().to_string()).map_err(|e| match crate::instance::schema_of(&text) {
            Some(s) if !s.starts_with("lcv-timing-set/") => {
                Error::invalid("--fold-best-known", format!("{} is a `{s}` document, not a timing set", path.display()))
            }
            _ => e,
        })?;
        parsed.push((path.as_path(), set));
    }
    let mut kept: Vec<(String, PlanRecord)> = Vec::new();
    for run in runs {
        if !run.join(crate::harness::PLANS_FILE).is_file() {
            return Err(Error::invalid(
                "--plans",
                format!("{} holds no {}: give a results directory of `lcv bench --keep-plans`", run.display(), crate::harness::PLANS_FILE),
            ));
        }
        let plans = crate::harness::read_plans(run)?;
        if plans.is_empty() {
            return Err(Error::invalid("--plans", format!("{} holds no kept plans", run.display())));
        }
        kept.extend(plans.into_iter().map(|p| (run.display().to_string(), p)));
    }
    let runs_text = runs.iter().map(|r| r.display().to_string()).collect::<Vec<_>>().join(" --plans ");
    let mut changed = Vec::new();
    for (path, set) in parsed {
        fold_into(path, set, &kept, &runs_text, &mut changed)?;
    }
    Ok(changed)
}

/// Folds `kept` into `set`, read from `path`, appending what changed to `changed`.
fn fold_into(path: &Path, mut set: TimingSet, kept: &[(String, PlanRecord)], runs_text: &str, changed: &mut Vec<Folded>) -> Result<()> {
    let mut folded_here = 0;
    for e in set.entries.iter_mut() {
        let mut ws = crate::model::Workspace::new(&e.instance.model);
        let mut best: Option<(f64, &str, &PlanRecord)> = None;
        let hash = crate::harness::instance_hash(&e.instance);
        let mine = |r: &PlanRecord| r.instance_hash.as_ref().map_or(r.formulation == e.instance.name, |h| *h == hash);
        for (run, rec) in kept.iter().filter(|(_, r)| mine(r)) {
            if e.instance.check_plan(&rec.plan).is_err() {
                continue;
            }
            let v = e.instance.score(&rec.plan, &mut ws);
            if v.is_finite() && best.as_ref().is_none_or(|b| v > b.0) {
                best = Some((v, run.as_str(), rec));
            }
        }
        let Some((value, run, rec)) = best else { continue };
        let before = e.best_known.as_ref().map(|k| k.value);
        if before.is_some_and(|b| value <= b) {
            continue;
        }
        let t0 = Instant::now();
        let problem = Problem::new(e.instance.clone());
        let budget = Budget { max_iterations: FOLD_POLISH_ITERATIONS, max_time: Duration::from_secs(60) };
        let mut settings = Settings::new();
        settings.insert("stall_window".into(), 0.into());
        let polish = build("pqn-speed", &settings)?.solve(&problem, &rec.plan, &budget);
        let mut method = format!("{} (rep {}) in {run}, kept plan", rec.solver, rec.rep);
        let mut next = (value, rec.plan.clone());
        if e.instance.check_plan(&polish.plan).is_ok() {
            let v = e.instance.score(&polish.plan, &mut ws);
            if v > value {
                next = (v, polish.plan);
                method.push_str(&format!(", then pqn-speed (stall test off, at most {FOLD_POLISH_ITERATIONS} iterations) from it"));
            }
        }
        let (earlier, seed) = e.best_known.as_ref().map_or((0.0, 0), |k| (k.seconds, k.seed));
        let seconds = earlier + rec.time_s.max(0.0) + t0.elapsed().as_secs_f64();
        changed.push(Folded { entry: e.instance.name.clone(), before, after: next.0, method: method.clone() });
        e.best_known = Some(BestKnown { value: next.0, plan: next.1, method, seconds, seed });
        folded_here += 1;
    }
    if folded_here > 0 {
        set.description.push_str(&format!(
            "; folded with `lcv paper --fold-best-known FILE --plans {runs_text}`: {folded_here} entries took a better kept plan"
        ));
        // Entries with a best-known plan need the `/2` schema.
        let set = TimingSet::new(&set.name, &set.description, set.entries);
        set.validate()?;
        crate::io::write_atomic(path, set.to_json().as_bytes())?;
    }
    Ok(())
}
