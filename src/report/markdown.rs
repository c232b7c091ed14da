//! The Markdown report: fixed sections and columns, so two reports diff line by line.

use std::fmt::Write;

use super::aggregate::{median, quantile, SHIFT_FRACTION};
use super::{ClosedLoopGroup, OpenLoop, PairedGroup};
use crate::harness::{Meta, Table};

fn pct(x: f64) -> String {
    if x.is_finite() {
        format!("{:.3} %", 100.0 * x)
    } else {
        "-".into()
    }
}

fn num(x: f64, digits: usize) -> String {
    if x.is_finite() {
        format!("{x:.digits$}")
    } else {
        "-".into()
    }
}

/// Seconds with three significant digits and a unit prefix.
pub(super) fn secs(t: f64) -> String {
    if !t.is_finite() {
        "-".into()
    } else if t >= 1.0 {
        format!("{t:.3} s")
    } else if t >= 1e-3 {
        format!("{:.3} ms", t * 1e3)
    } else {
        format!("{:.3} µs", t * 1e6)
    }
}

fn header(out: &mut String, meta: &Meta, rows: usize) {
    let m = &meta.machine;
    let s = &meta.suite;
    let _ = writeln!(out, "# Benchmark report: {}\n", s.name);
    if !s.description.is_empty() {
        let _ = writeln!(out, "{}\n", s.description);
    }
    let _ = writeln!(out, "## Run\n");
    let _ = writeln!(out, "| | |\n| --- | --- |");
    let _ = writeln!(out, "| date (UTC, first invocation) | {} |", m.date);
    let _ = writeln!(out, "| host | {} |", m.host);
    let _ = writeln!(out, "| CPU | {} |", m.cpu);
    let _ = writeln!(out, "| cores | {} |", m.cores);
    let _ = writeln!(out, "| rustc | {} |", m.rustc);
    let _ = writeln!(out, "| lcv | {} |", m.lcv);
    let crates: Vec<String> = m.crates.iter().map(|(n, v)| format!("{n} {v}")).collect();
    let _ = writeln!(out, "| crates | {} |", crates.join(", "));
    let _ = writeln!(out, "| git commit | {} |", m.git_commit);
    let _ = writeln!(out, "| suite hash | {} |", meta.suite_hash);
    let merged = if meta.merged_from.is_empty() {
        format!("shard {}", meta.shard)
    } else {
        format!("merged from {} shards", meta.merged_from.len())
    };
    let _ = writeln!(out, "| shards | {merged} |");
    let _ = writeln!(out, "| rows | {rows} |");
    let complete = meta.runs.last().is_some_and(|r| r.complete);
    let _ = writeln!(out, "| complete | {} |", if complete { "yes" } else { "no: resume the run before publishing" });
    let wall: f64 = meta.runs.iter().map(|r| r.wall_s).sum();
    let over: f64 = meta.runs.iter().map(|r| r.overhead_s).sum();
    let inst: f64 = meta.runs.iter().map(|r| r.instance_s).sum();
    let written: usize = meta.runs.iter().map(|r| r.rows_written).sum();
    let _ = writeln!(
        out,
        "| wall time (all invocations{}) | {} |",
        if meta.merged_from.is_empty() { "" } else { ", summed over shards" },
        secs(wall)
    );
    let _ = writeln!(out, "| instance generation | {} |", secs(inst));
    let per_row = if written > 0 { over / written as f64 } else { f64::NAN };
    let _ = writeln!(out, "| harness overhead | {} ({} per row) |", secs(over), secs(per_row));
    let _ = writeln!(out, "| kind | {:?} |", s.kind);
    let _ = writeln!(out, "| seed | {} |", s.seed);
    let _ = writeln!(out, "| repetitions | {} |", s.repetitions);
    let _ = writeln!(out, "| time limit per solve | {} |", secs(s.time_limit_s));
    let _ = writeln!(out, "| iteration budget | {} |", s.max_iterations);
    let _ = writeln!(out, "| gap floor | {} $ |", s.gap_floor);
    let _ = writeln!(out);
}

/// The report of an open-loop suite.
pub(super) fn open_loop(meta: &Meta, ol: &OpenLoop, rows: usize, scaling: bool) -> String {
    let mut out = String::new();
    header(&mut out, meta, rows);
    let s = &meta.suite;
    let _ = writeln!(
        out,
        "Solvers: {}.\n",
        s.solvers
            .iter()
            .map(|e| format!("`{}` = {} {}", e.label(), e.name, serde_json::Value::Object(e.settings.clone())))
            .collect::<Vec<_>>()
            .join("; ")
    );
    let _ = writeln!(out, "Instances: {}. Gaps are relative: `(reference - value) / max(|reference|, gap floor)`; the reference is the best value any solver found, or the tightest certified bound.\n", ol.instances.len());
    let _ = writeln!(
        out,
        "Times: median over repetitions of the wall time of one solve. Shifted geometric mean with shift {} = {} x the median measured time; failures charged at the time limit.\n",
        secs(ol.shift_s),
        SHIFT_FRACTION
    );
    let _ = writeln!(out, "## Ranking\n");
    let p0 = &ol.profiles[0];
    let _ = writeln!(
        out,
        "Profile `{}` (gap to best <= {}{}{}).\n",
        p0.name,
        p0.gap_tol,
        p0.bound_gap_tol.map(|b| format!(", certified gap <= {b}")).unwrap_or_default(),
        p0.time_limit_s.map(|t| format!(", time <= {}", secs(t))).unwrap_or_default()
    );
    let _ = writeln!(out, "| rank | solver | success | SGM time | SGM / best | median gap | max gap | median certified gap | failed | median iterations | median evaluations |");
    let _ = writeln!(out, "| ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |");
    for (k, r) in ol.ranking(0).iter().enumerate() {
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            k + 1,
            r.solver,
            pct(r.success_rate),
            secs(r.sgm_s),
            num(r.sgm_norm, 2),
            pct(r.median_gap),
            pct(r.max_gap),
            r.median_bound_gap.map(pct).unwrap_or_else(|| "-".into()),
            r.failures,
            num(r.median_iterations, 0),
            num(r.median_evaluations, 0)
        );
    }
    let _ = writeln!(out, "\n## Success rate by profile\n");
    for p in &ol.profiles {
        let _ = writeln!(
            out,
            "- `{}`: gap to best <= {}{}{}",
            p.name,
            p.gap_tol,
            p.bound_gap_tol.map(|b| format!(", certified gap <= {b}")).unwrap_or_default(),
            p.time_limit_s.map(|t| format!(", time <= {}", secs(t))).unwrap_or_default()
        );
    }
    let _ = writeln!(out);
    let _ = writeln!(out, "| solver | {} |", ol.profiles.iter().map(|p| p.name.as_str()).collect::<Vec<_>>().join(" | "));
    let _ = writeln!(out, "| --- |{}", " ---: |".repeat(ol.profiles.len()));
    let per: Vec<Vec<super::RankRow>> = (0..ol.profiles.len()).map(|k| ol.ranking(k)).collect();
    for label in &ol.solvers {
        let cells: Vec<String> =
            per.iter().map(|rows| rows.iter().find(|r| r.solver == *label).map(|r| pct(r.success_rate)).unwrap_or_default()).collect();
        let _ = writeln!(out, "| {label} | {} |", cells.join(" | "));
    }
    let _ = writeln!(out, "\n## Time\n");
    let _ = writeln!(out, "Shifted geometric mean of the charged times per profile (normalised by the best solver in brackets).\n");
    let _ = writeln!(out, "| solver | {} |", ol.profiles.iter().map(|p| p.name.as_str()).collect::<Vec<_>>().join(" | "));
    let _ = writeln!(out, "| --- |{}", " ---: |".repeat(ol.profiles.len()));
    for label in &ol.solvers {
        let cells: Vec<String> = per
            .iter()
            .map(|rows| {
                rows.iter().find(|r| r.solver == *label).map(|r| format!("{} ({})", secs(r.sgm_s), num(r.sgm_norm, 2))).unwrap_or_default()
            })
            .collect();
        let _ = writeln!(out, "| {label} | {} |", cells.join(" | "));
    }
    let _ = writeln!(out, "\nPer-solve wall time over the instances (each instance's median over the repetitions, failures included).\n");
    let _ = writeln!(out, "| solver | median | p95 | max |");
    let _ = writeln!(out, "| --- | ---: | ---: | ---: |");
    for (s, label) in ol.solvers.iter().enumerate() {
        let t: Vec<f64> = ol.cells.iter().filter_map(|r| r[s].as_ref().map(|c| c.time_s)).collect();
        let _ = writeln!(out, "| {label} | {} | {} | {} |", secs(median(&t)), secs(quantile(&t, 0.95)), secs(quantile(&t, 1.0)));
    }
    by_set(&mut out, ol);
    let _ = writeln!(out, "\n## Value gaps\n");
    let _ = writeln!(out, "Gap to the best value found, over the instances. Figure: [gaps.svg](gaps.svg).\n");
    let _ = writeln!(out, "| solver | min | median | p90 | max |");
    let _ = writeln!(out, "| --- | ---: | ---: | ---: | ---: |");
    for (s, label) in ol.solvers.iter().enumerate() {
        let g: Vec<f64> = ol.cells.iter().filter_map(|r| r[s].as_ref().map(|c| c.gap_best)).collect();
        let _ = writeln!(
            out,
            "| {label} | {} | {} | {} | {} |",
            pct(quantile(&g, 0.0)),
            pct(median(&g)),
            pct(quantile(&g, 0.9)),
            pct(quantile(&g, 1.0))
        );
    }
    best_known(&mut out, ol);
    let _ = writeln!(out, "\n## Certified gaps\n");
    let certified = ol.instances.iter().filter(|i| i.bound.is_some()).count();
    if certified == 0 {
        let _ = writeln!(out, "No solver of this suite reports a certified bound.");
    } else {
        let _ = writeln!(
            out,
            "Gap to the tightest certified upper bound, on the {certified} of {} instances with a bound.\n",
            ol.instances.len()
        );
        let _ = writeln!(out, "| solver | min | median | p90 | max |");
        let _ = writeln!(out, "| --- | ---: | ---: | ---: | ---: |");
        for (s, label) in ol.solvers.iter().enumerate() {
            let g: Vec<f64> = ol.cells.iter().filter_map(|r| r[s].as_ref().and_then(|c| c.gap_bound)).collect();
            let _ = writeln!(
                out,
                "| {label} | {} | {} | {} | {} |",
                pct(quantile(&g, 0.0)),
                pct(median(&g)),
                pct(quantile(&g, 0.9)),
                pct(quantile(&g, 1.0))
            );
        }
        if !ol.bound_violations.is_empty() {
            let _ = writeln!(
                out,
                "\n**Warning**: on {} instances a solver's value exceeds the certified bound (a bound is wrong): {}.",
                ol.bound_violations.len(),
                ol.bound_violations.join(", ")
            );
        }
    }
    let _ = writeln!(out, "\n## Performance profiles\n");
    for p in &ol.profiles {
        let _ = writeln!(out, "- `{}`: [perf_profile_{}.svg](perf_profile_{}.svg)", p.name, p.name, p.name);
    }
    let _ = writeln!(out, "\n## Scaling\n");
    if scaling {
        let _ = writeln!(out, "Median time against rollout size (materials x volumes x horizon); slope of the least-squares line in log-log. Figure: [scaling.svg](scaling.svg).\n");
        let _ = writeln!(out, "| solver | sizes | slope |");
        let _ = writeln!(out, "| --- | ---: | ---: |");
        for (s, label) in ol.solvers.iter().enumerate() {
            let pts = ol.scaling_points(s);
            let slope = super::aggregate::loglog_fit(&pts).map(|f| num(f.0, 2)).unwrap_or_else(|| "-".into());
            let _ = writeln!(out, "| {label} | {} | {slope} |", pts.len());
        }
    } else {
        let _ = writeln!(out, "All instances have one size.");
    }
    let _ = writeln!(out, "\n## Failures\n");
    let p0 = &ol.profiles[0];
    let mut lines = Vec::new();
    for (i, row) in ol.instances.iter().zip(&ol.cells) {
        for (label, c) in ol.solvers.iter().zip(row) {
            match c {
                None => lines.push(format!("| {} | {label} | missing | | | |", i.id)),
                Some(c) if !super::is_success(c, p0, ol.time_limit_s) => lines.push(format!(
                    "| {} | {label} | {} | {} | {} | {} |",
                    i.id,
                    c.status,
                    pct(c.gap_best),
                    secs(c.time_s),
                    c.detail.replace('|', "/")
                )),
                _ => {}
            }
        }
    }
    if lines.is_empty() {
        let _ = writeln!(out, "None under profile `{}`.", p0.name);
    } else {
        let _ = writeln!(out, "Under profile `{}` ({} solves; first 100 listed).\n", p0.name, lines.len());
        let _ = writeln!(out, "| instance | solver | status | gap | time | detail |\n| --- | --- | --- | ---: | ---: | --- |");
        for l in lines.iter().take(100) {
            let _ = writeln!(out, "{l}");
        }
    }
    out
}

/// The section on the instances' best-known values (frozen sets with `best_known`), only
/// when some instance has one: per solver, the gap to it and the share of instances whose
/// value reaches 99.9 % and 99.5 % of it (`gap_known <= 1e-3`, `<= 5e-3`), with the solve
/// time beside.
fn best_known(out: &mut String, ol: &OpenLoop) {
    let known = ol.instances.iter().filter(|i| i.best_known.is_some()).count();
    if known == 0 {
        return;
    }
    let _ = writeln!(out, "\n## Gaps to the best known\n");
    let _ = writeln!(
        out,
        "On the {known} of {} instances whose set carries a best-known value (a long search's, recorded in the set): the gap `(best_known - value) / max(|best_known|, gap floor)`, negative where a solver beat it; a share counts the instances with a best-known value on which the solver reached 99.9 % (gap <= 0.1 %) or 99.5 % (gap <= 0.5 %) of it, whatever its time (the profiles above add time limits).\n",
        ol.instances.len()
    );
    let _ = writeln!(out, "| solver | median time | max time | min gap | median gap | max gap | >= 99.9 % | >= 99.5 % | beat it |");
    let _ = writeln!(out, "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |");
    for (s, label) in ol.solvers.iter().enumerate() {
        let cells: Vec<&super::Cell> = ol.cells.iter().filter_map(|r| r[s].as_ref()).filter(|c| c.gap_known.is_some()).collect();
        let g: Vec<f64> = cells.iter().filter_map(|c| c.gap_known).collect();
        let t: Vec<f64> = cells.iter().map(|c| c.time_s).collect();
        let share = |tol: f64| format!("{}/{}", g.iter().filter(|x| **x <= tol).count(), known);
        let _ = writeln!(
            out,
            "| {label} | {} | {} | {} | {} | {} | {} | {} | {} |",
            secs(median(&t)),
            secs(quantile(&t, 1.0)),
            pct(quantile(&g, 0.0)),
            pct(median(&g)),
            pct(quantile(&g, 1.0)),
            share(1e-3),
            share(5e-3),
            g.iter().filter(|x| **x < 0.0).count()
        );
    }
}

/// One Markdown table row: `| a | b | ... |`.
fn row(out: &mut String, cells: &[String]) {
    let _ = writeln!(out, "| {} |", cells.join(" | "));
}

/// The report of a closed-loop suite.
pub(super) fn closed_loop(meta: &Meta, groups: &[ClosedLoopGroup], paired: &[PairedGroup], table: &Table) -> String {
    let mut out = String::new();
    header(&mut out, meta, table.len());
    let c = meta.suite.closed_loop.as_ref();
    if let Some(c) = c {
        let _ = writeln!(out, "Protocol: {} h per run; formulations {}; improvements relative to the constant twin (the run's average speed, same infeed) and to best-constant (same seed).\n", c.hours, c.formulations.join(", "));
    }
    let _ = writeln!(out, "## Profit rate\n");
    let _ = writeln!(out, "| controller | formulation | runs | profit rate ($/h) | vs constant twin | vs best-constant |");
    let _ = writeln!(out, "| --- | --- | ---: | ---: | ---: | ---: |");
    for g in groups {
        let pm = |(m, sd): (f64, f64)| format!("{} ± {}", pct(m), pct(sd));
        let profit = format!("{} ± {}", num(g.profit.0, 2), num(g.profit.1, 2));
        row(&mut out, &[g.controller.clone(), g.formulation.clone(), g.runs.to_string(), profit, pm(g.vs_twin), pm(g.vs_best)]);
    }
    if let Some(p0) = paired.first() {
        let _ = writeln!(out, "\n## Paired against {}\n", p0.reference);
        let _ = writeln!(
            out,
            "Per seed, `(P - P_ref) / |P_ref|` with `P_ref` the profit rate of {} on the same seed (same infeed, same camera noise): mean ± standard error over the seeds, and the seeds on which the controller earned more.\n",
            p0.reference
        );
        let _ = writeln!(out, "| controller | formulation | seeds | vs {} | wins |", p0.reference);
        let _ = writeln!(out, "| --- | --- | ---: | ---: | ---: |");
        for p in paired {
            let cells = [
                p.controller.clone(),
                p.formulation.clone(),
                p.seeds.to_string(),
                format!("{} ± {}", pct(p.mean), pct(p.se)),
                format!("{}/{}", p.wins, p.seeds),
            ];
            row(&mut out, &cells);
        }
    }
    let _ = writeln!(out, "\n## Solve times\n");
    let _ = writeln!(out, "Iterations per step (the mean over the runs) measure the solve effort independently of the machine; the times depend on it, and on what else ran beside.\n");
    let _ = writeln!(
        out,
        "| controller | formulation | median | p95 (worst run) | p99 (worst run) | max | deadline misses | iterations per step |"
    );
    let _ = writeln!(out, "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |");
    for g in groups {
        let cells = [
            g.controller.clone(),
            g.formulation.clone(),
            secs(g.solve_median_s),
            secs(g.solve_p95_s),
            if g.solve_p99_s.is_nan() { "-".to_string() } else { secs(g.solve_p99_s) },
            secs(g.solve_max_s),
            g.deadline_misses.to_string(),
            num(g.iterations_per_step, 2),
        ];
        row(&mut out, &cells);
    }
    let _ = writeln!(out, "\n## Statuses\n");
    let _ = writeln!(out, "| controller | formulation | step statuses |\n| --- | --- | --- |");
    for g in groups {
        let _ = writeln!(out, "| {} | {} | {} |", g.controller, g.formulation, g.statuses);
    }
    let _ = writeln!(out, "\n## Runs\n");
    let _ = writeln!(
        out,
        "| formulation | seed | controller | profit rate ($/h) | average speed (m/s) | twin ($/h) | vs twin | deadline misses |"
    );
    let _ = writeln!(out, "| --- | ---: | --- | ---: | ---: | ---: | ---: | ---: |");
    let col = |n: &str| table.col(n).expect("closed-loop column");
    let (cf, cs, cc, cp, cv, ct, cd) = (
        col("formulation"),
        col("seed"),
        col("controller"),
        col("profit_rate"),
        col("average_speed_m_s"),
        col("twin_profit_rate"),
        col("deadline_misses"),
    );
    for r in table.rows() {
        let f = |k: usize| r[k].parse::<f64>().unwrap_or(f64::NAN);
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} | {} | {} | {} |",
            r[cf],
            r[cs],
            r[cc],
            num(f(cp), 2),
            num(f(cv), 3),
            num(f(ct), 2),
            pct(super::aggregate::improvement(f(cp), f(ct))),
            r[cd]
        );
    }
    out
}

/// The set of an instance id (`set/...`).
fn set_of(id: &str) -> &str {
    id.split('/').next().unwrap_or("")
}

/// When the suite has more than one instance set, times, gaps and success per set and
/// solver (sets differ in kind, as the cold and warm starts of the timing sets do, and
/// pooled medians hide that).
fn by_set(out: &mut String, ol: &OpenLoop) {
    let mut sets: Vec<&str> = Vec::new();
    for i in &ol.instances {
        if !sets.contains(&set_of(&i.id)) {
            sets.push(set_of(&i.id));
        }
    }
    if sets.len() < 2 || ol.profiles.is_empty() {
        return;
    }
    let succ = ol.success(0);
    let _ = writeln!(out, "\n## By instance set\n");
    let _ = writeln!(
        out,
        "Per set: each instance's median time over the repetitions, then the median and p95 over the set; \
         gaps to the best value found on each instance; success under profile `{}`.\n",
        ol.profiles[0].name
    );
    let _ = writeln!(out, "| set | instances | solver | median time | p95 time | median gap | max gap | success |");
    let _ = writeln!(out, "| --- | ---: | --- | ---: | ---: | ---: | ---: | ---: |");
    for set in &sets {
        let rows: Vec<usize> = (0..ol.instances.len()).filter(|p| set_of(&ol.instances[*p].id) == *set).collect();
        for (s, label) in ol.solvers.iter().enumerate() {
            let cells: Vec<&super::Cell> = rows.iter().filter_map(|p| ol.cells[*p][s].as_ref()).collect();
            let t: Vec<f64> = cells.iter().map(|c| c.time_s).collect();
            let g: Vec<f64> = cells.iter().map(|c| c.gap_best).collect();
            let ok = rows.iter().filter(|p| succ[**p][s]).count() as f64 / rows.len().max(1) as f64;
            let _ = writeln!(
                out,
                "| {set} | {} | {label} | {} | {} | {} | {} | {} |",
                rows.len(),
                secs(median(&t)),
                secs(quantile(&t, 0.95)),
                pct(median(&g)),
                pct(quantile(&g, 1.0)),
                pct(ok)
            );
        }
    }
}
