//! Benchmark reports: from a results directory (see [`crate::harness`]) to a Markdown
//! report with fixed sections, LaTeX booktabs tables and SVG figures. Every number comes
//! from the rows by the functions of [`aggregate`]; `lcv report DIR` regenerates all of it.
//!
//! Usage: [`write_report`] on a results directory writes every file of the report and
//! returns their paths; [`summarise_open_loop`], [`summarise_closed_loop`] and
//! [`paired_closed_loop`] give the aggregates as values.

pub mod aggregate;
pub(crate) mod latex;
mod markdown;
mod plots;

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::harness::suite::{Profile, BEST_CONSTANT};
use crate::harness::{read_meta, results_columns, results_stem, Meta, SuiteKind, Table};
use crate::mpc::StatusKind;
use aggregate::{median, relative_gap};

/// One (instance, solver) pair, its repetitions summarised.
#[derive(Clone, Debug, PartialEq)]
pub struct Cell {
    /// Median over the repetitions of the true-model value ($).
    pub value: f64,
    /// Median wall time of the repetitions (s).
    pub time_s: f64,
    /// The worst finish of the repetitions (by [`StatusKind::severity`]: a failure, else a
    /// budget limit, else stalled, else converged; the first one read among equals). Read
    /// from the status column, which may hold the older `budget-reached` and `failed`.
    pub status: StatusKind,
    /// First failure message, if any.
    pub detail: String,
    /// Median iterations.
    pub iterations: f64,
    /// Median objective evaluations.
    pub evaluations: f64,
    /// Smallest certified upper bound the solver reported ($), if any.
    pub bound: Option<f64>,
    /// Relative gap to the best value any solver found on the instance.
    pub gap_best: f64,
    /// Relative gap to the tightest certified bound on the instance, if any.
    pub gap_bound: Option<f64>,
    /// Relative gap to the instance's best-known value (a frozen set's `best_known`), if any.
    pub gap_known: Option<f64>,
}

/// One instance of an open-loop suite.
#[derive(Clone, Debug, PartialEq)]
pub struct InstanceRow {
    /// Instance id.
    pub id: String,
    /// Size of one rollout: materials x volumes x horizon (material-volume-steps).
    pub size: f64,
    /// Reference value ($): the best any solver found, or the instance's best-known value
    /// when that is higher.
    pub best: f64,
    /// Tightest certified upper bound any solver reported or the instance carries ($), if any.
    pub bound: Option<f64>,
    /// The best-known value the instance carries ($), if any (column `best_known`).
    pub best_known: Option<f64>,
}

/// The open-loop results summarised per (instance, solver).
#[derive(Clone, Debug)]
pub struct OpenLoop {
    /// Solver labels, in suite order.
    pub solvers: Vec<String>,
    /// Instances, in job order.
    pub instances: Vec<InstanceRow>,
    /// `cells[p][s]`: solver `s` on instance `p` (`None` when no row was recorded).
    pub cells: Vec<Vec<Option<Cell>>>,
    /// Time limit of one solve (s).
    pub time_limit_s: f64,
    /// Tolerance profiles.
    pub profiles: Vec<Profile>,
    /// Shift of the geometric means (s), [`aggregate::choose_shift`] of all measured times.
    pub shift_s: f64,
    /// Instances whose best value exceeds a certified bound (a relaxation bug): ids.
    pub bound_violations: Vec<String>,
}

fn parse_f(s: &str) -> Option<f64> {
    s.parse().ok()
}

/// Summarises open-loop rows: medians over repetitions, best values and bounds per
/// instance, gaps (`gap_floor` as in [`aggregate::relative_gap`]). An instance's reference
/// is the best value any solver found, or its best-known value (column `best_known`) when
/// higher; its bound the tightest of the solvers' and its own (`known_bound`).
pub fn summarise_open_loop(
    table: &Table,
    solvers: &[String],
    time_limit_s: f64,
    gap_floor: f64,
    profiles: Vec<Profile>,
) -> Result<OpenLoop> {
    let c = |n: &str| table.col(n);
    let (ci, cs, cst, cd, cv, cb, cit, cev, ct) = (
        c("instance")?,
        c("solver")?,
        c("status")?,
        c("detail")?,
        c("value")?,
        c("bound")?,
        c("iterations")?,
        c("evaluations")?,
        c("time_s")?,
    );
    let (cm, cvol, ch) = (c("materials")?, c("volumes")?, c("horizon")?);
    let (ck, ckb) = (c("best_known")?, c("known_bound")?);
    let mut ids: Vec<String> = Vec::new();
    let mut sizes: Vec<f64> = Vec::new();
    // reps[p][s] = rows
    let mut reps: Vec<Vec<Vec<&Vec<String>>>> = Vec::new();
    for r in table.rows() {
        let p = match ids.iter().position(|i| *i == r[ci]) {
            Some(p) => p,
            None => {
                ids.push(r[ci].clone());
                let size: f64 = [cm, cvol, ch].iter().map(|k| parse_f(&r[*k]).unwrap_or(0.0)).product();
                sizes.push(size);
                reps.push(vec![Vec::new(); solvers.len()]);
                ids.len() - 1
            }
        };
        let s = solvers
            .iter()
            .position(|l| *l == r[cs])
            .ok_or_else(|| Error::invalid("results: solver", format!("`{}` is not a solver of the suite", r[cs])))?;
        reps[p][s].push(r);
    }
    let kind_of =
        |r: &Vec<String>| -> Result<StatusKind> { r[cst].parse::<StatusKind>().map_err(|e| e.in_field(|_| "results: status".into())) };
    for r in table.rows() {
        kind_of(r)?;
    }
    let mut cells: Vec<Vec<Option<Cell>>> = Vec::new();
    let mut instances = Vec::new();
    let mut all_times = Vec::new();
    let mut bound_violations = Vec::new();
    for (p, row) in reps.iter().enumerate() {
        let mut out: Vec<Option<Cell>> = row
            .iter()
            .map(|rs| {
                if rs.is_empty() {
                    return None;
                }
                let vals: Vec<f64> = rs.iter().filter_map(|r| parse_f(&r[cv])).collect();
                let times: Vec<f64> = rs.iter().filter_map(|r| parse_f(&r[ct])).collect();
                // Parsed above: every status column is a kind.
                let kinds = rs.iter().filter_map(|r| kind_of(r).ok());
                let worst = kinds.fold(StatusKind::Converged, |w, k| if k.severity() > w.severity() { k } else { w });
                Some(Cell {
                    value: median(&vals),
                    time_s: median(&times),
                    status: worst,
                    detail: rs.iter().map(|r| r[cd].clone()).find(|d| !d.is_empty()).unwrap_or_default(),
                    iterations: median(&rs.iter().filter_map(|r| parse_f(&r[cit])).collect::<Vec<_>>()),
                    evaluations: median(&rs.iter().filter_map(|r| parse_f(&r[cev])).collect::<Vec<_>>()),
                    bound: rs.iter().filter_map(|r| parse_f(&r[cb])).reduce(f64::min),
                    gap_best: f64::NAN,
                    gap_bound: None,
                    gap_known: None,
                })
            })
            .collect();
        let rows_of = || row.iter().flatten();
        let best_known = rows_of().filter_map(|r| parse_f(&r[ck])).reduce(f64::max);
        let known_bound = rows_of().filter_map(|r| parse_f(&r[ckb])).reduce(f64::min);
        let found = out.iter().flatten().map(|c| c.value).filter(|v| v.is_finite()).fold(f64::NEG_INFINITY, f64::max);
        let best = best_known.map_or(found, |k| found.max(k));
        let bound = out.iter().flatten().filter_map(|c| c.bound).chain(known_bound).reduce(f64::min);
        if let Some(b) = bound {
            if best > b + 1e-9 * b.abs().max(1.0) {
                bound_violations.push(ids[p].clone());
            }
        }
        for c in out.iter_mut().flatten() {
            c.gap_best = relative_gap(best, c.value, gap_floor);
            c.gap_bound = bound.map(|b| relative_gap(b, c.value, gap_floor));
            c.gap_known = best_known.map(|k| relative_gap(k, c.value, gap_floor));
            all_times.push(c.time_s);
        }
        instances.push(InstanceRow { id: ids[p].clone(), size: sizes[p], best, bound, best_known });
        cells.push(out);
    }
    Ok(OpenLoop {
        solvers: solvers.to_vec(),
        instances,
        cells,
        time_limit_s,
        profiles,
        shift_s: aggregate::choose_shift(&all_times),
        bound_violations,
    })
}

/// Whether a cell is a success under a profile: status not a failure, time within the
/// limit (the profile's own `time_limit_s` when it is tighter), gap to the best within
/// `gap_tol`, and (if the profile asks) gap to the certified bound within `bound_gap_tol`
/// (an instance without a bound fails that test).
pub fn is_success(c: &Cell, profile: &Profile, time_limit_s: f64) -> bool {
    let time_limit_s = profile.time_limit_s.map_or(time_limit_s, |t| t.min(time_limit_s));
    let bound_ok = match profile.bound_gap_tol {
        None => true,
        Some(tol) => c.gap_bound.is_some_and(|g| g <= tol),
    };
    c.status.is_ok() && c.time_s <= time_limit_s && c.gap_best <= profile.gap_tol && bound_ok
}

/// One line of the ranking table.
#[derive(Clone, Debug, PartialEq)]
pub struct RankRow {
    /// Solver label.
    pub solver: String,
    /// Success rate under the profile.
    pub success_rate: f64,
    /// Shifted geometric mean of the charged times (s).
    pub sgm_s: f64,
    /// The same, divided by the best solver's.
    pub sgm_norm: f64,
    /// Median gap to the best value.
    pub median_gap: f64,
    /// Largest gap to the best value.
    pub max_gap: f64,
    /// Median gap to the certified bound, when bounds exist.
    pub median_bound_gap: Option<f64>,
    /// Solves whose status is a failure (`StatusKind::is_ok` false).
    pub failures: usize,
    /// Median iterations.
    pub median_iterations: f64,
    /// Median evaluations.
    pub median_evaluations: f64,
}

impl OpenLoop {
    /// Success flags `[p][s]` under profile `k` (a missing cell is a failure).
    pub fn success(&self, k: usize) -> Vec<Vec<bool>> {
        let prof = &self.profiles[k];
        self.cells
            .iter()
            .map(|row| row.iter().map(|c| c.as_ref().is_some_and(|c| is_success(c, prof, self.time_limit_s))).collect())
            .collect()
    }

    /// The ranking under profile `k`: by success rate (descending), then normalised
    /// shifted geometric mean of the charged times (ascending), then label.
    pub fn ranking(&self, k: usize) -> Vec<RankRow> {
        let succ = self.success(k);
        let ns = self.solvers.len();
        let col = |s: usize| -> Vec<&Cell> { self.cells.iter().filter_map(|r| r[s].as_ref()).collect() };
        let sgm: Vec<f64> = (0..ns)
            .map(|s| {
                let t: Vec<f64> = self
                    .cells
                    .iter()
                    .zip(&succ)
                    .map(|(r, ok)| aggregate::charged_time(r[s].as_ref().map_or(self.time_limit_s, |c| c.time_s), ok[s], self.time_limit_s))
                    .collect();
                aggregate::shifted_geometric_mean(&t, self.shift_s)
            })
            .collect();
        let norm = aggregate::normalise_by_best(&sgm);
        let mut rows: Vec<RankRow> = (0..ns)
            .map(|s| {
                let cs = col(s);
                let gaps: Vec<f64> = cs.iter().map(|c| c.gap_best).collect();
                let bgaps: Vec<f64> = cs.iter().filter_map(|c| c.gap_bound).collect();
                RankRow {
                    solver: self.solvers[s].clone(),
                    success_rate: aggregate::success_rate(&succ.iter().map(|r| r[s]).collect::<Vec<_>>()),
                    sgm_s: sgm[s],
                    sgm_norm: norm[s],
                    median_gap: median(&gaps),
                    max_gap: gaps.iter().copied().fold(f64::NAN, f64::max),
                    median_bound_gap: (!bgaps.is_empty()).then(|| median(&bgaps)),
                    failures: cs.iter().filter(|c| !c.status.is_ok()).count(),
                    median_iterations: median(&cs.iter().map(|c| c.iterations).collect::<Vec<_>>()),
                    median_evaluations: median(&cs.iter().map(|c| c.evaluations).collect::<Vec<_>>()),
                }
            })
            .collect();
        rows.sort_by(|a, b| {
            b.success_rate.total_cmp(&a.success_rate).then(a.sgm_norm.total_cmp(&b.sgm_norm)).then(a.solver.cmp(&b.solver))
        });
        rows
    }

    /// Performance ratios `[p][s]` of the times under profile `k` (failures infinite).
    pub fn ratios(&self, k: usize) -> Vec<Vec<f64>> {
        let succ = self.success(k);
        let times: Vec<Vec<Option<f64>>> = self
            .cells
            .iter()
            .zip(&succ)
            .map(|(r, ok)| r.iter().zip(ok).map(|(c, ok)| c.as_ref().filter(|_| *ok).map(|c| c.time_s)).collect())
            .collect();
        aggregate::performance_ratios(&times)
    }

    /// Median time per size for solver `s`: the points of the scaling plot.
    pub fn scaling_points(&self, s: usize) -> Vec<(f64, f64)> {
        let mut sizes: Vec<f64> = self.instances.iter().map(|i| i.size).collect();
        sizes.sort_by(f64::total_cmp);
        sizes.dedup();
        sizes
            .into_iter()
            .filter_map(|size| {
                let t: Vec<f64> = self
                    .instances
                    .iter()
                    .zip(&self.cells)
                    .filter(|(i, _)| i.size == size)
                    .filter_map(|(_, r)| r[s].as_ref().map(|c| c.time_s))
                    .collect();
                (!t.is_empty()).then(|| (size, median(&t)))
            })
            .collect()
    }
}

/// One (controller, formulation) group of a closed-loop suite.
#[derive(Clone, Debug, PartialEq)]
pub struct ClosedLoopGroup {
    /// Controller label.
    pub controller: String,
    /// Formulation.
    pub formulation: String,
    /// Runs (seeds).
    pub runs: usize,
    /// Mean and standard deviation of the profit rate ($/h).
    pub profit: (f64, f64),
    /// Mean and standard deviation of the improvement over the constant twin.
    pub vs_twin: (f64, f64),
    /// Mean and standard deviation of the improvement over best-constant (same seed).
    pub vs_best: (f64, f64),
    /// Median of the per-run median solve times (s).
    pub solve_median_s: f64,
    /// Largest per-run p95 solve time (s).
    pub solve_p95_s: f64,
    /// Largest per-run p99 solve time (s; `NaN` for results written before the column
    /// existed).
    pub solve_p99_s: f64,
    /// Largest solve time (s).
    pub solve_max_s: f64,
    /// Deadline misses summed over runs.
    pub deadline_misses: u64,
    /// Mean over runs of the solver iterations per step (`NaN` for results written before
    /// the column existed).
    pub iterations_per_step: f64,
    /// Step statuses summed over runs (`status=count;...`).
    pub statuses: String,
}

/// Groups closed-loop rows by (controller, formulation), in first-appearance order.
pub fn summarise_closed_loop(table: &Table) -> Result<Vec<ClosedLoopGroup>> {
    let c = |n: &str| table.col(n);
    let (cf, cs, cc, cp, ctw, cmed, cp95, cmax, cdm, cst) = (
        c("formulation")?,
        c("seed")?,
        c("controller")?,
        c("profit_rate")?,
        c("twin_profit_rate")?,
        c("solve_median_s")?,
        c("solve_p95_s")?,
        c("solve_max_s")?,
        c("deadline_misses")?,
        c("statuses")?,
    );
    let cit = c("iterations_per_step")?;
    let cp99 = c("solve_p99_s")?;
    let rows: Vec<&Vec<String>> = table.rows().collect();
    let best_of =
        |f: &str, seed: &str| rows.iter().find(|r| r[cf] == f && r[cs] == seed && r[cc] == BEST_CONSTANT).and_then(|r| parse_f(&r[cp]));
    let mut keys: Vec<(String, String)> = Vec::new();
    for r in &rows {
        let k = (r[cc].clone(), r[cf].clone());
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    Ok(keys
        .into_iter()
        .map(|(ctl, f)| {
            let rs: Vec<&&Vec<String>> = rows.iter().filter(|r| r[cc] == ctl && r[cf] == f).collect();
            let p: Vec<f64> = rs.iter().filter_map(|r| parse_f(&r[cp])).collect();
            let tw: Vec<f64> = rs.iter().filter_map(|r| Some(aggregate::improvement(parse_f(&r[cp])?, parse_f(&r[ctw])?))).collect();
            let vb: Vec<f64> = rs.iter().filter_map(|r| Some(aggregate::improvement(parse_f(&r[cp])?, best_of(&f, &r[cs])?))).collect();
            let mut st = std::collections::BTreeMap::<String, u64>::new();
            for r in &rs {
                for kv in r[cst].split(';').filter(|s| !s.is_empty()) {
                    let (k, v) = kv.split_once('=').unwrap_or((kv, "0"));
                    *st.entry(k.to_string()).or_default() += v.parse::<u64>().unwrap_or(0);
                }
            }
            let col = |k: usize| rs.iter().filter_map(|r| parse_f(&r[k])).collect::<Vec<f64>>();
            ClosedLoopGroup {
                controller: ctl,
                formulation: f,
                runs: rs.len(),
                profit: aggregate::mean_sd(&p),
                vs_twin: aggregate::mean_sd(&tw),
                vs_best: aggregate::mean_sd(&vb),
                solve_median_s: median(&col(cmed)),
                solve_p95_s: col(cp95).into_iter().fold(f64::NAN, f64::max),
                solve_p99_s: {
                    let q = col(cp99);
                    if q.len() == rs.len() {
                        q.into_iter().fold(f64::NAN, f64::max)
                    } else {
                        f64::NAN
                    }
                },
                solve_max_s: col(cmax).into_iter().fold(f64::NAN, f64::max),
                deadline_misses: rs.iter().filter_map(|r| r[cdm].parse::<u64>().ok()).sum(),
                iterations_per_step: {
                    let it = col(cit);
                    if it.len() == rs.len() {
                        aggregate::mean_sd(&it).0
                    } else {
                        f64::NAN
                    }
                },
                statuses: st.iter().map(|(k, v)| format!("{k}={v}")).collect::<Vec<_>>().join(";"),
            }
        })
        .collect())
}

/// One controller against the suite's reference controller on one formulation, seed by
/// seed: the paired comparison of a closed-loop suite.
#[derive(Clone, Debug, PartialEq)]
pub struct PairedGroup {
    /// Controller label.
    pub controller: String,
    /// Formulation.
    pub formulation: String,
    /// The reference controller's label.
    pub reference: String,
    /// Seeds run by both.
    pub seeds: usize,
    /// Mean over those seeds of `(P - P_ref) / |P_ref|` (a fraction; profit rates of the
    /// same seed, so the same infeed and camera noise).
    pub mean: f64,
    /// Standard error of that mean: sample standard deviation over `sqrt(seeds)`.
    pub se: f64,
    /// Seeds on which the controller earned strictly more than the reference.
    pub wins: usize,
}

/// The paired comparison of every controller but `reference` (and best-constant) with
/// `reference`, per formulation, in first-appearance order. Runs of the same seed share
/// the infeed and the noise, so a difference between controllers is measured much more
/// tightly by the per-seed differences than by the spread of the profit rates.
pub fn paired_closed_loop(table: &Table, reference: &str) -> Result<Vec<PairedGroup>> {
    let (cf, cs, cc, cp) = (table.col("formulation")?, table.col("seed")?, table.col("controller")?, table.col("profit_rate")?);
    let rows: Vec<&Vec<String>> = table.rows().collect();
    let mut keys: Vec<(String, String)> = Vec::new();
    for r in &rows {
        let k = (r[cc].clone(), r[cf].clone());
        if r[cc] != reference && r[cc] != BEST_CONSTANT && !keys.contains(&k) {
            keys.push(k);
        }
    }
    let profit =
        |ctl: &str, f: &str, seed: &str| rows.iter().find(|r| r[cc] == ctl && r[cf] == f && r[cs] == seed).and_then(|r| parse_f(&r[cp]));
    Ok(keys
        .into_iter()
        .map(|(ctl, f)| {
            let d: Vec<f64> = rows
                .iter()
                .filter(|r| r[cc] == ctl && r[cf] == f)
                .filter_map(|r| Some(aggregate::improvement(parse_f(&r[cp])?, profit(reference, &f, &r[cs])?)))
                .filter(|x| x.is_finite())
                .collect();
            let (mean, sd) = aggregate::mean_sd(&d);
            PairedGroup {
                controller: ctl,
                formulation: f,
                reference: reference.to_string(),
                seeds: d.len(),
                mean,
                se: sd / (d.len() as f64).sqrt(),
                wins: d.iter().filter(|x| **x > 0.0).count(),
            }
        })
        .collect())
}

/// Loads the results table of a directory.
pub fn load_results(dir: &Path, meta: &Meta) -> Result<Table> {
    let kind = meta.suite.kind;
    let p = dir.join(format!("{}.csv", results_stem(kind)));
    if !p.exists() {
        return Err(Error::invalid("DIR", format!("{} has no {}: run `lcv bench` first", dir.display(), p.display())));
    }
    let mut t = Table::new(results_columns(kind));
    t.load_csv(&crate::io::read_text(&p)?, &p.display().to_string())?;
    Ok(t)
}

/// Writes `report.md`, the LaTeX tables and the SVG figures into `dir` from its results;
/// returns the files written.
pub fn write_report(dir: &Path) -> Result<Vec<PathBuf>> {
    let meta = read_meta(dir)?;
    let table = load_results(dir, &meta)?;
    let mut files: Vec<(String, String)> = Vec::new();
    match meta.suite.kind {
        SuiteKind::OpenLoop => {
            let s = &meta.suite;
            let labels: Vec<String> = s.solvers.iter().map(|e| e.label().to_string()).collect();
            let ol = summarise_open_loop(&table, &labels, s.time_limit_s, s.gap_floor, s.profiles())?;
            for (k, p) in ol.profiles.iter().enumerate() {
                files.push((format!("perf_profile_{}.svg", p.name), plots::performance_profiles(&ol, k)?));
            }
            files.push(("gaps.svg".into(), plots::gaps(&ol)?));
            let scaling = plots::has_scaling(&ol);
            if scaling {
                files.push(("scaling.svg".into(), plots::scaling(&ol)?));
            }
            files.push(("ranking.tex".into(), latex::ranking(&ol, 0)));
            files.push(("report.md".into(), markdown::open_loop(&meta, &ol, table.len(), scaling)));
        }
        SuiteKind::ClosedLoop => {
            let groups = summarise_closed_loop(&table)?;
            let reference = meta.suite.closed_loop.as_ref().and_then(|c| c.controllers.first()).map(|c| c.label());
            let paired = match &reference {
                Some(r) => paired_closed_loop(&table, r)?,
                None => Vec::new(),
            };
            files.push(("closed_loop.tex".into(), latex::closed_loop(&groups)));
            if !paired.is_empty() {
                files.push(("paired.tex".into(), latex::paired(&paired)));
            }
            files.push(("report.md".into(), markdown::closed_loop(&meta, &groups, &paired, &table)));
        }
    }
    let mut out = Vec::new();
    for (name, text) in files {
        let p = dir.join(name);
        crate::io::write_atomic(&p, text.as_bytes())?;
        out.push(p);
    }
    Ok(out)
}
