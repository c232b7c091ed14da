//! Per-solve time of every solver at paper scale (n = 3, m = 40, T = 100) on the same
//! instances, and the ratio to `bfgs-fd` (the table of the README and of
//! `cargo bench --bench solvers`), under two protocols: *cold* (snapshots of constant-speed
//! runs, every solver from the hold plan) and *warm* (the solves a closed-loop MPC posed,
//! every solver from the start the closed loop gave: the previous plan shifted). Both sets
//! are frozen as data in `benchmarks/instances/` ([`super::timing_set`]): [`instances`] and
//! [`warm_instances`] read them, [`capture_cold`] and [`capture_warm`] draw them afresh.
//!
//! What bounds the speed-up: every quasi-Newton solver here shares the step kernel and the
//! line search; only the gradient differs. A `bfgs-fd` gradient costs `T` rollouts, the
//! adjoint's value and gradient about two and a half; but an iteration also pays its
//! line-search trials, one rollout each, for both methods alike, so at equal iterations the
//! speed-up falls as the trials per iteration grow.
//!
//! What this protocol does not see: a closed-loop solve continues the last one from its
//! shifted plan, so work a solve leaves undone is carried into the next step; the
//! closed-loop suites of `benchmarks/` measure that. The measurements behind both remarks
//! are in `benchmarks/README.md` (section "Measurement notes").

use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::control::{run_capturing, ControllerSpec, ObserverKind, RunConfig};
use crate::error::Result;
use crate::formulation::{Forecast, Formulation};
use crate::instance::snapshot;
use crate::mpc::{Budget, Problem};
use crate::solvers::{build, Settings};
use crate::stats::{mean, median, quantile};

use super::timing_set::{TimingEntry, TimingSet, COLD_SET_JSON, SET_FILES, WARM_SET_JSON};

/// One solver's line.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TimingRow {
    /// `cold` (from the hold plan) or `warm` (from the closed loop's shifted plan).
    #[serde(default = "cold")]
    pub protocol: String,
    /// Solver name.
    pub solver: String,
    /// Median wall time of one solve (ms).
    pub median_ms: f64,
    /// 95th percentile (nearest rank) of the wall time (ms).
    pub p95_ms: f64,
    /// `bfgs-fd`'s median over this solver's median.
    pub speedup_vs_bfgs_fd: f64,
    /// Mean wall time of one solve (ms).
    #[serde(default)]
    pub mean_ms: f64,
    /// `bfgs-fd`'s total time over this solver's (the ratio of the means).
    #[serde(default)]
    pub speedup_means: f64,
    /// Geometric mean over the instances of `bfgs-fd`'s time over this solver's, instance
    /// by instance.
    #[serde(default)]
    pub speedup_geomean: f64,
    /// Mean of `100 (J - J_bfgs-fd) / |J_bfgs-fd|` over the instances (%).
    pub mean_gap_pct: f64,
    /// Smallest such gap (%): the worst instance.
    pub worst_gap_pct: f64,
}

/// The cold instances, as frozen in `benchmarks/instances/paper-3mat-cold.json` (see
/// [`capture_cold`] for how they are drawn).
pub fn instances() -> Result<Vec<Problem>> {
    Ok(TimingSet::from_json_str(COLD_SET_JSON, SET_FILES[0])?.problems().into_iter().map(|(p, _)| p).collect())
}

/// How the cold set is drawn: `paper-3mat` snapshots at steps 60, 180, ..., 2340 of
/// constant-speed runs at 0.15, 0.3, 0.45 m/s in turn, seed 1, mean forecast; every solver
/// starts from the hold plan.
pub const COLD_DESCRIPTION: &str = "paper-3mat snapshots at steps 60, 180, ..., 2340 of constant-speed runs at 0.15, 0.3, \
     0.45 m/s in turn, seed 1, mean forecast; start: the hold plan u = 0";

/// Draws the cold set afresh (what `COLD_DESCRIPTION` says).
pub fn capture_cold() -> Result<TimingSet> {
    let f = Formulation::load("paper-3mat")?;
    let entries = (0..20)
        .map(|k| {
            let instance = snapshot(&f, 60 + 120 * k, [0.15, 0.3, 0.45][k % 3], 1, Forecast::Mean)?;
            let start = vec![0.0; instance.horizon];
            Ok(TimingEntry::new(instance, start))
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(TimingSet::new("paper-3mat-cold", COLD_DESCRIPTION, entries))
}

/// The label of the perturbed reference: `bfgs-fd` with its forward-difference step
/// multiplied by [`REFERENCE_STEP_FACTOR`]. Its gap to `bfgs-fd` is the reference method's
/// own spread: what an arbitrary constant of the method (or, as measured, the summation
/// order of its matrix products) moves its value by on each instance.
pub const PERTURBED_REFERENCE: &str = "bfgs-fd (h x 1.05)";

/// The factor applied to `bfgs-fd`'s forward-difference step in [`PERTURBED_REFERENCE`].
pub const REFERENCE_STEP_FACTOR: f64 = 1.05;

/// The label of `bfgs-fd` with the seeding of `bfgs-adjoint` and `lbfgs-adjoint` (a
/// coarse constant-speed search before a solve from the hold plan, see
/// [`crate::solvers::quasi_newton::Seed`]): the row that separates what the seed saves from
/// what the exact gradient saves.
pub const SEEDED_REFERENCE: &str = "bfgs-fd (seeded)";

fn cold() -> String {
    "cold".into()
}

/// The warm instances with their start plans, as frozen in
/// `benchmarks/instances/paper-3mat-warm.json` (see [`capture_warm`]).
pub fn warm_instances() -> Result<Vec<(Problem, Vec<f64>)>> {
    Ok(TimingSet::from_json_str(WARM_SET_JSON, SET_FILES[1])?.problems())
}

/// How the warm set is drawn: the solves a closed-loop MPC (`lbfgs-adjoint`, camera +
/// filter, `paper-3mat`, seed 1) posed at steps 30, 90, ..., 3570 of one hour (60
/// instances: their difficulty varies with what the belt carries, so fewer make a noisy
/// median), each with the start plan the closed loop handed its solver.
pub const WARM_DESCRIPTION: &str = "the solves a closed-loop MPC (lbfgs-adjoint, camera + filter, paper-3mat, seed 1) posed at \
     steps 30, 90, ..., 3570 of one hour; start: the plan the closed loop handed its solver (its previous plan shifted)";

/// Draws the warm set afresh (what `WARM_DESCRIPTION` says) by running the closed loop
/// with the current default solver, so a change of its numerics, even of rounding, draws
/// other instances; hence the frozen set. Warm times are bimodal (easy solves and hard ones
/// near a capacity kink), so read the warm speed-ups with all three statistics.
pub fn capture_warm() -> Result<TimingSet> {
    let f = Formulation::load("paper-3mat")?;
    let steps: Vec<usize> = (0..60).map(|k| 30 + 60 * k).collect();
    let mut cfg = RunConfig::new(&f, ControllerSpec::Mpc(crate::solvers::DEFAULT_SOLVER.into()), steps[59] + 1, 1);
    cfg.observer = ObserverKind::Camera;
    let (_, caps) = run_capturing(&cfg, &steps)?;
    let entries = caps
        .into_iter()
        .map(|c| {
            let mut instance = c.problem.instance;
            instance.name = format!("{}@closed-loop-step{}", f.name, c.step);
            TimingEntry::new(instance, c.start)
        })
        .collect();
    Ok(TimingSet::new("paper-3mat-warm", WARM_DESCRIPTION, entries))
}

/// Captures both sets afresh and writes them to `dir` (as [`SET_FILES`], each to a
/// temporary file first, then renamed); returns the paths written.
pub fn freeze_timing_sets(dir: &std::path::Path) -> Result<Vec<std::path::PathBuf>> {
    let sets = [capture_cold()?, capture_warm()?];
    let mut written = Vec::new();
    for (set, file) in sets.iter().zip(SET_FILES) {
        set.validate()?;
        let path = dir.join(file);
        crate::io::write_atomic(&path, set.to_json().as_bytes())?;
        written.push(path);
    }
    Ok(written)
}

/// The solvers of the paper's timing table (`bfgs-fd`, the reference, is always timed).
pub const TIMED_SOLVERS: &[&str] = &["bfgs-fd", "bfgs-adjoint", "lbfgs-adjoint", "panoc", "lbfgsb", "spg-speed", "best-constant", "local"];

/// Solves every instance of both protocols with every solver, budget 200 iterations and
/// 10 s, one thread, the fastest of 3 repetitions; `bfgs-fd` first (the reference). Rows:
/// the cold protocol's, then the warm one's.
pub fn solver_timings(solvers: &[&str]) -> Result<Vec<TimingRow>> {
    let cold: Vec<(Problem, Vec<f64>)> = instances()?
        .into_iter()
        .map(|p| {
            let hold = vec![0.0; p.n_vars()];
            (p, hold)
        })
        .collect();
    let mut rows = protocol_timings("cold", &cold, solvers)?;
    rows.extend(protocol_timings("warm", &warm_instances()?, solvers)?);
    Ok(rows)
}

fn protocol_timings(protocol: &str, probs: &[(Problem, Vec<f64>)], solvers: &[&str]) -> Result<Vec<TimingRow>> {
    let budget = Budget { max_iterations: 200, max_time: Duration::from_secs(10) };
    let mut raw: Vec<(String, Vec<f64>, Vec<f64>)> = Vec::new();
    let mut lines: Vec<(String, &str, Settings)> = vec![("bfgs-fd".into(), "bfgs-fd", Settings::new())];
    let mut perturbed = Settings::new();
    perturbed.insert("fd_step".into(), (REFERENCE_STEP_FACTOR * f64::EPSILON.sqrt()).into());
    lines.push((PERTURBED_REFERENCE.into(), "bfgs-fd", perturbed));
    let mut seeded = Settings::new();
    seeded.insert("seed".into(), "auto".into());
    lines.push((SEEDED_REFERENCE.into(), "bfgs-fd", seeded));
    lines.extend(solvers.iter().filter(|s| **s != "bfgs-fd").map(|s| (s.to_string(), *s, Settings::new())));
    let mut built = Vec::with_capacity(lines.len());
    for (label, name, settings) in &lines {
        built.push(build(name, settings)?);
        raw.push((label.clone(), Vec::with_capacity(probs.len()), Vec::with_capacity(probs.len())));
    }
    // Instance by instance, every solver in turn: a slow spell of the shared machine then
    // hits all solvers of that instance alike instead of a whole solver's run, which keeps
    // the ratios to `bfgs-fd` steadier between runs than solver-by-solver timing.
    for (p, start) in probs {
        for (s, (_, t, v)) in built.iter_mut().zip(raw.iter_mut()) {
            // The fastest of 3 identical solves: the machine is shared, the solvers are
            // deterministic, so the minimum is the least disturbed measurement.
            let mut best = f64::INFINITY;
            let mut value = 0.0;
            for _ in 0..3 {
                let rep = s.solve(p, start, &budget);
                best = best.min(rep.wall_time.as_secs_f64() * 1e3);
                value = rep.value;
            }
            t.push(best);
            v.push(value);
        }
    }
    Ok(rows_of(protocol, raw))
}

/// The rows of one protocol from `(label, times in ms, values)` per solver, the reference
/// (`bfgs-fd`) first: medians, means, the three speed-up statistics and the value gaps.
fn rows_of(protocol: &str, raw: Vec<(String, Vec<f64>, Vec<f64>)>) -> Vec<TimingRow> {
    let ref_median = median(&raw[0].1);
    let ref_mean = mean(&raw[0].1);
    let ref_values = raw[0].2.clone();
    let ref_times = raw[0].1.clone();
    raw.into_iter()
        .map(|(solver, t, v)| {
            let gaps: Vec<f64> = v.iter().zip(&ref_values).map(|(a, r)| 100.0 * (a - r) / r.abs().max(1e-12)).collect();
            let log_ratios: Vec<f64> = ref_times.iter().zip(&t).map(|(r, x)| (r.max(1e-6) / x.max(1e-6)).ln()).collect();
            let speedup_geomean = mean(&log_ratios).exp();
            let median_ms = median(&t);
            let mean_ms = mean(&t);
            TimingRow {
                speedup_geomean,
                mean_ms,
                speedup_means: ref_mean / mean_ms.max(1e-9),
                protocol: protocol.to_string(),
                solver,
                median_ms,
                p95_ms: quantile(&t, 0.95),
                speedup_vs_bfgs_fd: ref_median / median_ms.max(1e-9),
                mean_gap_pct: mean(&gaps),
                worst_gap_pct: gaps.iter().cloned().fold(f64::INFINITY, f64::min),
            }
        })
        .collect()
}

/// The timing table in Markdown.
pub fn timing_markdown(rows: &[TimingRow]) -> String {
    let mut s = String::from("| start | solver | median (ms) | p95 (ms) | mean (ms) | speed-up vs bfgs-fd (medians) | (means) | (geometric mean per instance) | mean value gap to bfgs-fd | worst gap |\n|---|---|---|---|---|---|---|---|---|---|\n");
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {:.3} | {:.3} | {:.3} | {:.1}x | {:.1}x | {:.1}x | {:+.3} % | {:+.3} % |\n",
            r.protocol,
            r.solver,
            r.median_ms,
            r.p95_ms,
            r.mean_ms,
            r.speedup_vs_bfgs_fd,
            r.speedup_means,
            r.speedup_geomean,
            r.mean_gap_pct,
            r.worst_gap_pct
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::rows_of;

    #[test]
    fn speed_up_statistics_by_hand() {
        let raw = vec![("bfgs-fd".to_string(), vec![1.0, 4.0], vec![10.0, 20.0]), ("fast".to_string(), vec![0.5, 1.0], vec![9.9, 20.0])];
        let rows = rows_of("cold", raw);
        let (r, f) = (&rows[0], &rows[1]);
        assert_eq!((r.speedup_vs_bfgs_fd, r.speedup_means, r.speedup_geomean, r.mean_gap_pct), (1.0, 1.0, 1.0, 0.0));
        // The median of two values is their mean: 2.5 / 0.75 (not the lower middle, 1 / 0.5).
        assert!((f.speedup_vs_bfgs_fd - 2.5 / 0.75).abs() < 1e-12);
        assert!((r.median_ms - 2.5).abs() < 1e-12 && (f.median_ms - 0.75).abs() < 1e-12);
        // Means 2.5 / 0.75; per instance 2 and 4, geometric mean sqrt(8).
        assert!((f.speedup_means - 2.5 / 0.75).abs() < 1e-12);
        assert!((f.speedup_geomean - 8f64.sqrt()).abs() < 1e-12);
        // Gaps -1 % and 0 %.
        assert!((f.mean_gap_pct + 0.5).abs() < 1e-9 && (f.worst_gap_pct + 1.0).abs() < 1e-9);
    }
}
