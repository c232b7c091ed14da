//! Tables, figures and README of the lab study ([`super::lab`]), written from its numbers.

use std::fmt::Write;
use std::path::Path;

use super::figures::{category_error_bars, line_chart, smooth};
use super::lab::{LabSummary, MIX_CAN_SHARE, MIX_HOLD_S, MIX_TOTAL_PER_M};
use super::Triple;
use crate::error::Result;
use crate::formulation::Formulation;

/// The paper's physical result: the MPC earned about two times its constant-speed twin.
pub const PAPER_LAB_RATIO: f64 = 2.0;

/// The command that writes the published study.
pub const LAB_COMMAND: &str = "lcv paper --lab --out paper/lab/";

/// The table in Markdown.
pub fn table_markdown(s: &LabSummary) -> String {
    let mut md = format!(
        "`lab-2mat`, camera + Kalman filter, MPC solver `{}`; profit rate ($/h), mean ± standard deviation over seeds; gains paired per seed (mean ± sd of the per-seed gain). Runs of {} min.\n\n",
        s.solver, s.minutes
    );
    md.push_str("| plant | case | runs | MPC | constant twin | best constant | MPC / twin | MPC vs twin (paired) | MPC vs best constant (paired) | MPC speed (m/s) | best speed (m/s) |\n");
    md.push_str("|---|---|---|---|---|---|---|---|---|---|---|\n");
    for r in &s.rows {
        let w = &r.row;
        let _ = writeln!(
            md,
            "| {} | {} | {} | {:.2} ± {:.2} | {:.2} ± {:.2} | {:.2} ± {:.2} | {:.2} | {:+.1} ± {:.1} % | {:+.1} ± {:.1} % | {:.3} | {:.3} |",
            r.plant,
            r.variant,
            w.runs,
            w.mpc_mean,
            w.mpc_sd,
            w.twin_mean,
            w.twin_sd,
            w.best_mean,
            w.best_sd,
            r.ratio_vs_twin,
            r.paired_gain_vs_twin_pct.0,
            r.paired_gain_vs_twin_pct.1,
            r.paired_gain_vs_best_pct.0,
            r.paired_gain_vs_best_pct.1,
            w.mpc_speed_m_s,
            w.best_speed_m_s
        );
    }
    for t in [&s.step_times, &s.whole_step_times] {
        let _ = writeln!(
            md,
            "\nStep time on the item plant, {} ({} steps of {} runs, one at a time): median {:.3} ms, p99 {:.3} ms, worst {:.3} ms, against a step of {:.0} ms.",
            t.what, t.steps, s.timed_runs, t.p50_ms, t.p99_ms, t.max_ms, t.step_ms
        );
    }
    md
}

/// The table as CSV.
pub fn table_csv(s: &LabSummary) -> String {
    let mut csv = String::from("plant,case,runs,mpc_mean,mpc_sd,twin_mean,twin_sd,best_mean,best_sd,ratio_vs_twin,paired_gain_vs_twin_pct,paired_gain_vs_twin_sd,paired_gain_vs_best_pct,paired_gain_vs_best_sd,mpc_speed_m_s,best_speed_m_s,solve_median_ms,solve_p95_ms,solve_max_ms\n");
    for r in &s.rows {
        let w = &r.row;
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            r.plant,
            crate::csvio::record([r.variant.as_str()]).trim_end(),
            w.runs,
            w.mpc_mean,
            w.mpc_sd,
            w.twin_mean,
            w.twin_sd,
            w.best_mean,
            w.best_sd,
            r.ratio_vs_twin,
            r.paired_gain_vs_twin_pct.0,
            r.paired_gain_vs_twin_pct.1,
            r.paired_gain_vs_best_pct.0,
            r.paired_gain_vs_best_pct.1,
            w.mpc_speed_m_s,
            w.best_speed_m_s,
            w.solve_median_ms,
            w.solve_p95_ms,
            w.solve_max_ms
        );
    }
    csv
}

/// The table in LaTeX.
pub fn table_latex(s: &LabSummary) -> String {
    let mut tex = String::from(
        "\\begin{tabular}{llrrrrr}\n\\hline\nplant & case & MPC (\\$/h) & twin (\\$/h) & best constant (\\$/h) & MPC / twin & vs best \\\\\n\\hline\n",
    );
    for r in &s.rows {
        let w = &r.row;
        let _ = writeln!(
            tex,
            "{} & {} & ${:.2} \\pm {:.2}$ & ${:.2} \\pm {:.2}$ & ${:.2} \\pm {:.2}$ & ${:.2}$ & ${:+.1}\\,\\%$ \\\\",
            crate::report::latex::escape(&r.plant),
            crate::report::latex::escape(&r.variant),
            w.mpc_mean,
            w.mpc_sd,
            w.twin_mean,
            w.twin_sd,
            w.best_mean,
            w.best_sd,
            r.ratio_vs_twin,
            r.paired_gain_vs_best_pct.0
        );
    }
    tex.push_str("\\hline\n\\end{tabular}\n");
    tex
}

/// The three figures: profit rates with spread per case (the paper's panel (b)); speed
/// against time for the first item-plant run; the can load at the sorter in that run.
pub fn figures(f: &Formulation, s: &LabSummary, first: &Triple, out: &Path) -> Result<()> {
    let cases: Vec<(String, Vec<(f64, f64)>)> = s
        .rows
        .iter()
        .map(|r| {
            let w = &r.row;
            (format!("{}: {}", r.plant, r.variant), vec![(w.mpc_mean, w.mpc_sd), (w.twin_mean, w.twin_sd), (w.best_mean, w.best_sd)])
        })
        .collect();
    category_error_bars(
        &out.join("fig_profit_rate.svg"),
        "lab-2mat: profit rate, mean ± standard deviation",
        "profit rate ($/h)",
        &["MPC", "constant twin", "best constant"],
        &cases,
    )?;
    let model = f.model();
    let dt = model.dt_s;
    let speed = |l: &crate::control::RunLog| l.steps.iter().map(|st| (st.step as f64 * dt, st.speed_m_s)).collect::<Vec<_>>();
    line_chart(
        &out.join("fig_speed.svg"),
        &format!("lab-2mat on the item plant, seed {}: belt speed", first.mpc.seed),
        "time (s)",
        "speed (m/s)",
        &[("MPC".into(), speed(&first.mpc)), ("constant twin".into(), speed(&first.twin)), ("best constant".into(), speed(&first.best))],
    )?;
    let cap = model.belt.stations.first().map_or(0.0, |st| st.capacity);
    let load = |l: &crate::control::RunLog| {
        let v: Vec<f64> = l.steps.iter().map(|st| st.loads.first().copied().unwrap_or(0.0)).collect();
        smooth(&v, 10).into_iter().enumerate().map(|(k, y)| (k as f64 * dt, y)).collect::<Vec<_>>()
    };
    let n = first.mpc.steps.len();
    line_chart(
        &out.join("fig_can_load.svg"),
        &format!("lab-2mat on the item plant, seed {}: cans in front of the sorter (5 s mean)", first.mpc.seed),
        "time (s)",
        "cans per step",
        &[
            ("MPC".into(), load(&first.mpc)),
            ("constant twin".into(), load(&first.twin)),
            ("sorter capacity".into(), vec![(0.0, cap), (n as f64 * dt, cap)]),
        ],
    )
}

/// The README of the study's directory.
pub fn readme(s: &LabSummary, f: &Formulation) -> String {
    let mut md = String::from("# The paper's physical experiment on the digital twin\n\n");
    let _ = writeln!(
        md,
        "Regenerate with `{LAB_COMMAND}` ({:.0} s wall time on this machine). The rig is `formulations/lab-2mat.toml`: {}.\n",
        s.wall_time_s, f.description
    );
    let _ = writeln!(
        md,
        "**Protocol.** {} runs of {} min per plant, seeds {}..{}. Each run has its own hopper schedule drawn from its seed (`schedules.csv`): a new mix every {:.0}-{:.0} s, {:.0}-{:.0} items per metre, a can share of {:.0}-{:.0} %. \
Per run: the MPC (`{}`) on the camera and the Kalman filter; its constant twin (the MPC run's average speed from the start, the paper's baseline); the best constant speed in hindsight. \
The **item plant** moves items of real sizes with slip and camera misses: the MPC plans on the LCV model, which is not the plant. The **LCV plant** is the model itself, so the difference between the two rows is the cost of model mismatch. \
The conditions study ({} runs each, item plant) holds the mix fixed, or halves or doubles the sorter's rate. Source: `src/paper/lab.rs`.\n",
        s.runs,
        s.minutes,
        f.seed,
        f.seed + s.runs as u64 - 1,
        MIX_HOLD_S.0,
        MIX_HOLD_S.1,
        MIX_TOTAL_PER_M.0,
        MIX_TOTAL_PER_M.1,
        100.0 * MIX_CAN_SHARE.0,
        100.0 * MIX_CAN_SHARE.1,
        s.solver,
        s.variant_runs
    );
    md.push_str("## Results\n\n");
    md.push_str(&table_markdown(s));
    md.push_str("\n![profit rates](fig_profit_rate.svg)\n\n![speed](fig_speed.svg)\n\n![can load](fig_can_load.svg)\n\n");
    md.push_str("## Against the paper\n\n");
    if let Some(items) = s.rows.iter().find(|r| r.plant == "items" && r.variant == "rig") {
        let _ = writeln!(
            md,
            "The paper reports that the MPC earned about {PAPER_LAB_RATIO:.0} times the constant speed on the rig. On the digital twin the MPC earns {:.2} times its twin (ratio of mean profit rates; per seed {:+.1} ± {:.1} %), and {:+.1} ± {:.1} % over the best constant speed, a baseline the paper did not run.",
            items.ratio_vs_twin,
            items.paired_gain_vs_twin_pct.0,
            items.paired_gain_vs_twin_pct.1,
            items.paired_gain_vs_best_pct.0,
            items.paired_gain_vs_best_pct.1
        );
    }
    if let Some(lcv) = s.rows.iter().find(|r| r.plant == "lcv" && r.variant == "rig") {
        let _ = writeln!(
            md,
            "On the LCV plant (no mismatch) the ratio is {:.2} ({:+.1} ± {:.1} % per seed).",
            lcv.ratio_vs_twin, lcv.paired_gain_vs_twin_pct.0, lcv.paired_gain_vs_twin_pct.1
        );
    }
    md.push_str("\n**What drives the gain.** ");
    let gain = |v: &str| s.rows.iter().find(|r| r.plant == "items" && r.variant == v).map(|r| r.paired_gain_vs_twin_pct.0);
    match (gain("rig"), gain("mix held"), gain("sorter x0.5"), gain("sorter x2")) {
        (Some(rig), Some(held), Some(half), Some(double)) => {
            let _ = writeln!(
                md,
                "Against the twin, per seed: {rig:+.1} % with the mix changing and {held:+.1} % with the mix held ({}); {half:+.1} % with the sorter at half its rate and {double:+.1} % at twice its rate ({}). \
The MPC can slow the belt when cans are dense (the sorter cannot keep up and cans pass unsorted) and speed it up when they are sparse (bringing cans to an idle sorter sooner); a constant speed can do neither, so the gain should grow with how much the mix changes and with how often the sorter is the bottleneck. The rows above are the test of that reading.",
                if held < rig { "holding the mix lowers the gain" } else { "holding the mix does not lower the gain" },
                if half > rig && rig > double { "the gain falls as the sorter gets faster" } else { "the gain does not fall steadily as the sorter gets faster" }
            );
        }
        _ => md.push_str("(the conditions study was not run: `--lab-variant-runs 0`).\n"),
    }
    let (c, w) = (&s.step_times, &s.whole_step_times);
    let _ = writeln!(
        md,
        "\n## Real time\n\nThe rig's loop ran at the camera's frame rate on one computer. Here {} item-plant runs were run again one at a time, {} steps: the controller's step (filter and solve) took a median {:.3} ms, p99 {:.3} ms, worst {:.3} ms; the whole simulated step (plant, camera frame, filter, solve) a median {:.3} ms, p99 {:.3} ms, worst {:.3} ms; the formulation's step is {:.0} ms.",
        s.timed_runs, c.steps, c.p50_ms, c.p99_ms, c.max_ms, w.p50_ms, w.p99_ms, w.max_ms, c.step_ms
    );
    md
}
