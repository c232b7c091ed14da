//! `README.md` of an `lcv paper` output directory: the reproduction report, written from
//! the numbers of the run (so the file is regenerated with the results).

use std::fmt::Write;
use std::path::Path;

use super::{PaperConfig, PaperSummary, TimingRow};

/// What the README is written from.
pub struct ReadmeInputs<'a> {
    /// The configuration of the run.
    pub cfg: &'a PaperConfig,
    /// The experiment's summary.
    pub summary: &'a PaperSummary,
    /// The solver timing table, if it was measured.
    pub timings: Option<&'a [TimingRow]>,
    /// The sweep table (Markdown), if it was run.
    pub sweep: Option<&'a str>,
}

/// The paper's reported relative improvement for `n` materials (%), as DESIGN.md
/// section 7 quotes it.
fn paper_gain(n: usize) -> Option<f64> {
    match n {
        2 => Some(40.0),
        3 | 4 => Some(100.0),
        _ => None,
    }
}

/// Another run's protocol time (s; the whole wall time for files written before the split),
/// runs per material count, material counts and gains, from its `table.json`.
fn other_run(dir: &Path) -> Option<(f64, usize, usize, String)> {
    let text = crate::io::read_text(dir.join("table.json")).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    let mut gains = String::new();
    let rows = v["rows"].as_array()?;
    for r in rows {
        let _ = write!(gains, "{} materials {:+.1} %; ", r["materials"].as_u64()?, r["gain_vs_twin_pct"].as_f64()?);
    }
    let t = v.get("protocol_time_s").and_then(|t| t.as_f64()).filter(|t| *t > 0.0).or_else(|| v["wall_time_s"].as_f64())?;
    Some((t, v["runs"].as_u64()? as usize, rows.len(), gains.trim_end_matches("; ").to_string()))
}

/// The README text.
pub fn readme(inp: &ReadmeInputs<'_>, out: &Path) -> String {
    let s = inp.summary;
    let cfg = inp.cfg;
    let mut md = String::new();
    let _ = writeln!(md, "# Reproduction of the paper's simulated experiment\n");
    let _ = writeln!(
        md,
        "This directory is written by one command, `lcv paper --out {}{}{}` (this file, the tables \
         and the figures; rerun it to regenerate everything). The paper is Maier, Sriganesh, \
         Travers, \"Longitudinal Control Volumes\"; the model and every reading of it are fixed \
         in DESIGN.md. Settings of this run: {} runs of {} h per material count, MPC solver \
         `{}`, observer `{:?}`{}.\n",
        out.display(),
        if cfg.oracle { " --oracle" } else { "" },
        if cfg.sweep { " --sweep" } else { "" },
        cfg.runs,
        cfg.hours,
        cfg.solver,
        cfg.observer,
        match cfg.plant {
            Some(p) => format!(", plant `{p:?}`"),
            None => ", each formulation's plant (the LCV model)".into(),
        }
    );
    let _ = writeln!(md, "## Table\n\n{}", super::tables_markdown(s));
    let _ = writeln!(
        md,
        "Each run: the closed-loop MPC for the whole run; its *constant twin* runs the same \
         infeed realisation (same seed) at the MPC run's average speed from the first step (the \
         paper's baseline); *best constant* is the best fixed speed for that run in hindsight \
         (17-point grid and golden section over the speed range, scored by open-loop runs). \
         Profit rate = total step value (sorted material at its price, minus the opportunity \
         cost of targeted material leaving unsorted) per hour. Files: `table.md`, `table.csv`, \
         `table.json`, `table.tex`, per run `runs.csv`.\n"
    );
    let _ = writeln!(md, "## Comparison with the paper\n");
    let _ = writeln!(md, "| materials | paper: MPC vs constant | here: MPC vs twin | here: MPC vs best constant |\n|---|---|---|---|");
    for r in &s.rows {
        let p = paper_gain(r.materials).map_or("-".to_string(), |g| format!("about +{g:.0} %"));
        let _ = writeln!(md, "| {} | {p} | {:+.1} % | {:+.1} % |", r.materials, r.gain_vs_twin_pct, r.gain_vs_best_pct);
    }
    let near: Vec<String> = s
        .rows
        .iter()
        .filter(|r| paper_gain(r.materials).is_some_and(|g| r.gain_vs_twin_pct >= 0.5 * g))
        .map(|r| r.materials.to_string())
        .collect();
    let _ = writeln!(
        md,
        "\n{}\n",
        if near.len() == s.rows.len() {
            "The gains over the twin are of the order the paper reports.".to_string()
        } else if near.is_empty() {
            "The gains over the twin are well below the paper's at every material count. The \
             formulations were not tuned to reach them (their parameters are cited in \
             `formulations/*.toml`)."
                .to_string()
        } else {
            format!(
                "The gain over the twin reaches at least half the paper's figure only for {} \
                 materials; elsewhere it is well below. The formulations were not tuned to reach \
                 the paper's numbers (their parameters are cited in `formulations/*.toml`).",
                near.join(", ")
            )
        }
    );
    for r in &s.rows {
        let oracle = match r.oracle_mean {
            Some(o) => format!(
                "; the oracle MPC (true state and true future infeed) earns {o:.2} $/h, {:+.1} % over the MPC",
                100.0 * (o / r.mpc_mean - 1.0)
            ),
            None => String::new(),
        };
        let _ = writeln!(
            md,
            "- {} materials: the MPC runs at {:.3} m/s on average, the best constant speed is {:.3} m/s{oracle}.",
            r.materials, r.mpc_speed_m_s, r.best_speed_m_s,
        );
    }
    let _ = writeln!(
        md,
        "\nReading: the twin runs at the MPC run's own average speed, so it is only as strong as \
that choice; the best constant speed in hindsight is the stronger baseline, and both are \
in the table. The oracle MPC (true state and true future infeed, run with `--oracle`) bounds \
what knowing the surges ahead is worth: with the `mean` forecast the MPC reacts to a surge once the camera \
has seen it, and the rate limits (0.02 m/s^2, 20 s from the slowest to the top speed) bound \
how fast it can slow down for it. The sweep below (if run) shows how the gain depends on \
surge intensity, price spread and station capacity."
    );
    let _ = writeln!(
        md,
        "\nThe paper's other result, the physical experiment (a bench-top belt, a hopper of bottles \
and cans, one human sorter; the MPC earned about two times its constant twin), is reproduced on the \
digital twin in [`lab/`](lab/README.md) (`{}`).\n",
        super::lab_report::LAB_COMMAND
    );
    let _ = writeln!(md, "## Figures\n");
    for r in &s.rows {
        let n = r.materials;
        let _ = writeln!(
            md,
            "- {n} materials, first run: [material in front of each station, with its price](fig_stations_{n}mat.svg), \
             [MPC speed vs constant speeds](fig_speed_{n}mat.svg), [accumulated value](fig_value_{n}mat.svg)"
        );
    }
    let _ = writeln!(md, "- [profit rates, mean ± standard deviation](fig_profit_rates.svg)\n");
    let _ = writeln!(md, "![profit rates](fig_profit_rates.svg)\n");
    let _ = writeln!(md, "## Run time\n");
    let _ = writeln!(
        md,
        "This run: {:.1} s of wall time on {} threads for the paper's protocol ({n} closed-loop MPC \
         runs and {} twin and best-constant runs; solver `{}`; per-step solve times in the \
         table){}; the sweep and the timing table are not included. Measured on this 2-core \
         machine; other jobs running at the same time would inflate it. Target (the issue): at \
         most 600 s for the protocol with the default solver{}.",
        s.protocol_time_s,
        s.threads,
        2 * s.rows.iter().map(|r| r.runs).sum::<usize>(),
        s.solver,
        match s.oracle_time_s {
            Some(o) =>
                format!(", then {o:.1} s for the {n} oracle-MPC runs (`--oracle`)", n = s.rows.iter().map(|r| r.runs).sum::<usize>()),
            None => String::new(),
        },
        if cfg.runs == 30 && cfg.hours == 1.0 && cfg.solver == crate::solvers::DEFAULT_SOLVER && s.rows.len() == 3 {
            if s.protocol_time_s <= 600.0 {
                ": met"
            } else {
                ": not met"
            }
        } else {
            " (this run is not the full protocol, so the target does not apply)"
        },
        n = s.rows.iter().map(|r| r.runs).sum::<usize>(),
    );
    let fd_dir = out.join("bfgs-fd");
    if cfg.solver != "bfgs-fd" {
        match other_run(&fd_dir) {
            Some((t, runs, counts, gains)) => {
                let full = t * cfg.runs as f64 / runs.max(1) as f64;
                let _ = writeln!(
                    md,
                    "\nWith the paper's solver, `lcv paper --solver bfgs-fd --runs {runs} --no-timings --out {}`: \
                     {t:.1} s for the protocol at {runs} runs per material count ({} MPC runs; gains over \
                     the twin: {gains}; tables in [bfgs-fd/](bfgs-fd/table.md)). The runs are independent, so \
                     at {} runs it would take about {full:.0} s ({:.1} h): a linear extrapolation, not a \
                     measurement.",
                    fd_dir.display(),
                    runs * counts,
                    cfg.runs,
                    full / 3600.0,
                );
            }
            None => {
                let _ = writeln!(md, "\nThe `bfgs-fd` run time is not in this directory: run `lcv paper --solver bfgs-fd --out {}` first, then this command.", fd_dir.display());
            }
        }
    }
    if let Some(t) = inp.timings {
        let _ = writeln!(md, "\n## Solvers at paper scale\n");
        let _ = writeln!(
            md,
            "One solve each, every solver on the same instances of `paper-3mat` (n = 3, m = 40, \
             T = 100), one thread, the fastest of 3 repetitions, budget 200 iterations; also \
             `cargo bench --bench solvers`. Two protocols: *cold*, 20 snapshots at steps 60, 180, \
             ..., 2340 of constant-speed runs (mean forecast), every solver from the hold plan \
             `u = 0`; *warm*, the 60 solves the closed-loop MPC (`lbfgs-adjoint`, camera + filter, \
             seed 1) posed at steps 30, 90, ..., 3570, every solver from the start that closed \
             loop handed its solver (its previous plan shifted), which is how an MPC solver is \
             used. Both sets are frozen as data, problems and start plans, in \
             `benchmarks/instances/` (format in `src/paper/timing_set.rs`), so a change of any \
             solver leaves them as they are; `lcv paper --freeze-timing-sets benchmarks/instances` \
             captures them again. `bfgs-adjoint` and `lbfgs-adjoint` seed a solve from the hold plan with \
             the best plan of a coarse constant-speed search (15 rollouts, counted in their time; \
             `seed` in `src/solvers/quasi_newton/mod.rs`), so in the cold protocol they start from \
             that plan when it is worth more; the row `{}` is the paper's solver with the same \
             seed, which separates the two savings. A warm start is seeded only when it is all \
             zero (the previous plan held the speed throughout). `panoc` (OpEn) and `lbfgsb` (crate `rcompat-lbfgsb`, R's L-BFGS-B) are \
             the outside peers on the same cost and adjoint gradient as `lbfgs-adjoint`; \
             `lbfgsb` stops earlier, and in closed loop that cost profit against \
             `lbfgs-adjoint` on every seed we ran (the runs are listed in \
             `src/solvers/lbfgsb.rs`), so `lbfgs-adjoint` stays the MPC's solver.\n\n{}",
            super::timing::SEEDED_REFERENCE,
            super::timing_markdown(t)
        );
        md.push_str(&timing_verdicts(t));
        let _ = writeln!(
            md,
            "\nTargets (the issue): the fastest exact-gradient solver at least 30x faster than `bfgs-fd` \
             at a value within 0.1 %, median at most 2 ms. Our readings: the speed-up is the ratio of \
             medians (the table also gives the ratio of the means, i.e. of the total times, and \
             the geometric mean of the per-instance ratios; the three differ because easy \
             instances, where both methods spend their time in the line search, are many and \
             hard ones, where the difference gradient dominates, are few); the value is the mean gap over the instances, because single instances are \
             not reproducible to 0.1 % by the reference itself (the row `{}` is `bfgs-fd` with its \
             difference step times {}; its worst gap, in the lines above, is how far an arbitrary \
             constant of the reference moves it on one instance); the MPC's per-solve time is the warm \
             protocol's, since the closed loop re-solves from its previous plan, and the cold \
             protocol is the start-up solve.\n",
            super::timing::PERTURBED_REFERENCE,
            super::timing::REFERENCE_STEP_FACTOR
        );
    }
    if let Some(sw) = inp.sweep {
        let _ = writeln!(md, "## Sensitivity (DESIGN.md section 7)\n\n{sw}");
    }
    md.push_str(READINGS);
    md
}

const READINGS: &str = "\n## Our readings of the paper\n\n\
Where the paper is ambiguous, DESIGN.md fixes one reading; this reproduction uses it.\n\n\
- Stations pick what is in front of them *after* the belt moved and the infeed entered \
(the paper writes the loads before transport).\n\
- The value of a step is the sorted material at its price minus the opportunity cost of \
targeted material that leaves unsorted; the paper's `V` and `O` as printed price the \
remaining fraction, which would reward leaving material on the belt.\n\
- A fractional speed interpolates between the two neighbouring integer shifts; at an \
integer speed this is the integer shift (the paper's formula divides by zero there).\n\
- The horizon is the transit time at the slowest speed, `ceil(m / r_min)` = 100 steps \
here; `u_{T-1}` reaches no step value and is held at 0.\n\
- \"Terminated based on the Armijo condition\": each backtracking line search ends when \
the Armijo condition holds (c1 = 1e-4, halving); the outer loop ends when the projected \
gradient vanishes, when an iteration improves the objective by less than 1e-10 relative, \
or on the budget (120 iterations, 500 ms per solve). `bfgs-fd` takes forward differences \
with step sqrt(machine epsilon) times the rate range (one rollout per variable), the \
first step moves at most half the rate range, the inverse Hessian starts as \
(s.y / y.y) I at the first update and an update is skipped when s.y <= 1e-10 |s||y|.\n\
- The constant-speed baseline runs at the MPC run's average speed from the first step, \
on the same infeed realisation (same seed).\n\
- The MPC plans with the `mean` forecast and no terminal value (the paper); the other \
forecasts and the `expected` terminal value are options (`lcv run --forecast \
--terminal`).\n\
- The MPC sees only what the camera and the Kalman filter make of the belt \
(`--observer camera`, the default), as in the paper; `--observer truth` hands it the true \
binned state instead. The oracle MPC always sees the true state and the true future \
infeed.\n";

/// Whether a timing row's solver works on the exact (adjoint) gradient: ours and the two
/// external ones (`panoc`, `lbfgsb`).
fn exact_gradient(solver: &str) -> bool {
    solver.ends_with("-adjoint") || solver == "panoc" || solver == "lbfgsb"
}

/// One line per protocol: the fastest exact-gradient solver (by the ratio of medians) and
/// whether it meets the targets: at least 30x `bfgs-fd`, a median of at most 2 ms,
/// and a mean value gap to `bfgs-fd` of at least -0.1 %.
fn timing_verdicts(t: &[TimingRow]) -> String {
    let mut out = String::new();
    for protocol in ["cold", "warm"] {
        let exact: Vec<&TimingRow> = t.iter().filter(|r| r.protocol == protocol && exact_gradient(&r.solver)).collect();
        let spread = t.iter().find(|r| r.protocol == protocol && r.solver == super::timing::PERTURBED_REFERENCE);
        if let Some(best) = exact.iter().max_by(|a, b| a.speedup_vs_bfgs_fd.total_cmp(&b.speedup_vs_bfgs_fd)) {
            let met = best.speedup_vs_bfgs_fd >= 30.0 && best.median_ms <= 2.0 && best.mean_gap_pct >= -0.1;
            // The ratio of medians is the reading; when the other two statistics fall short
            // of 30x the verdict says so, since a median of bimodal times can jump between
            // instance draws.
            let others = if best.speedup_vs_bfgs_fd >= 30.0 && (best.speedup_means < 30.0 || best.speedup_geomean < 30.0) {
                format!(
                    " The 30x holds by the ratio of medians only: {:.1}x by the means, {:.1}x by the per-instance geometric mean.",
                    best.speedup_means, best.speedup_geomean
                )
            } else {
                String::new()
            };
            let _ = writeln!(
                out,
                "- {protocol}: fastest exact-gradient solver `{}`, {:.1}x `bfgs-fd` (medians), median {:.3} ms, \
                 mean value gap {:+.3} % (worst instance {:+.3} %; the perturbed reference's worst: {}): targets {}.{others}",
                best.solver,
                best.speedup_vs_bfgs_fd,
                best.median_ms,
                best.mean_gap_pct,
                best.worst_gap_pct,
                spread.map_or("not run".to_string(), |r| format!("{:+.3} %", r.worst_gap_pct)),
                if met { "met" } else { "not met" }
            );
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(protocol: &str, solver: &str, median_ms: f64, speedup: f64, mean_gap: f64, worst_gap: f64) -> TimingRow {
        TimingRow {
            protocol: protocol.into(),
            solver: solver.into(),
            median_ms,
            p95_ms: median_ms,
            speedup_vs_bfgs_fd: speedup,
            mean_ms: median_ms,
            speedup_means: speedup,
            speedup_geomean: speedup,
            mean_gap_pct: mean_gap,
            worst_gap_pct: worst_gap,
        }
    }

    #[test]
    fn verdict_reads_the_mean_gap_and_both_speed_targets() {
        let rows = [
            row("cold", "bfgs-fd", 150.0, 1.0, 0.0, 0.0),
            row("cold", super::super::timing::PERTURBED_REFERENCE, 140.0, 1.1, -0.02, -0.3),
            // Fast enough, mean gap inside 0.1 % though one instance is outside: met.
            row("cold", "lbfgs-adjoint", 1.5, 100.0, -0.05, -0.3),
            row("cold", "bfgs-adjoint", 5.0, 30.0, 0.0, 0.0),
            row("warm", "bfgs-fd", 30.0, 1.0, 0.0, 0.0),
            // 30x but a median above 2 ms: not met.
            row("warm", "bfgs-adjoint", 2.5, 31.0, 0.0, 0.0),
        ];
        let v = timing_verdicts(&rows);
        let lines: Vec<&str> = v.lines().collect();
        assert_eq!(lines.len(), 2, "{v}");
        assert!(lines[0].starts_with("- cold: fastest exact-gradient solver `lbfgs-adjoint`") && lines[0].ends_with("targets met."), "{v}");
        assert!(lines[0].contains("the perturbed reference's worst: -0.300 %"), "{v}");
        assert!(lines[1].contains("`bfgs-adjoint`") && lines[1].ends_with("targets not met."), "{v}");
        assert!(lines[1].contains("not run"), "{v}");
        // A mean gap below -0.1 % fails the value target.
        let bad = [row("cold", "bfgs-fd", 150.0, 1.0, 0.0, 0.0), row("cold", "lbfgs-adjoint", 1.0, 150.0, -0.2, -0.2)];
        assert!(timing_verdicts(&bad).ends_with("targets not met.\n"));
        // The outside peers on the adjoint gradient count; baselines do not.
        let peers = [
            row("cold", "bfgs-fd", 150.0, 1.0, 0.0, 0.0),
            row("cold", "lbfgs-adjoint", 4.0, 37.0, 0.0, 0.0),
            row("cold", "lbfgsb", 3.0, 50.0, 0.0, 0.0),
            row("cold", "best-constant", 0.3, 500.0, -0.5, -5.0),
        ];
        assert!(timing_verdicts(&peers).starts_with("- cold: fastest exact-gradient solver `lbfgsb`"), "{}", timing_verdicts(&peers));
        // Met by the medians while the per-instance statistic falls short: said.
        let mut skew = row("warm", "lbfgsb", 1.0, 46.4, -0.04, -0.5);
        skew.speedup_means = 39.3;
        skew.speedup_geomean = 21.9;
        let v = timing_verdicts(&[row("warm", "bfgs-fd", 46.0, 1.0, 0.0, 0.0), skew]);
        assert!(
            v.contains(
                "targets met. The 30x holds by the ratio of medians only: 39.3x by the means, 21.9x by the per-instance geometric mean."
            ),
            "{v}"
        );
        assert!(!lines[0].contains("medians only"), "{}", lines[0]);
    }
}
