//! The table of the paper's experiment: mean and standard deviation of the profit rate
//! per controller and material count, gains, solve times; in Markdown, CSV, JSON, LaTeX.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{PaperSummary, Triple};
use crate::error::Result;
use crate::stats::{mean_sd, median, quantile};

/// One material count's row.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Row {
    /// Number of materials.
    pub materials: usize,
    /// Runs.
    pub runs: usize,
    /// MPC profit rate: mean and sample standard deviation ($/h).
    pub mpc_mean: f64,
    /// Standard deviation of the MPC profit rate ($/h).
    pub mpc_sd: f64,
    /// Constant twin (the MPC's average speed): mean ($/h).
    pub twin_mean: f64,
    /// Standard deviation of the twin's profit rate ($/h).
    pub twin_sd: f64,
    /// Best constant speed in hindsight: mean ($/h).
    pub best_mean: f64,
    /// Standard deviation of the best constant's profit rate ($/h).
    pub best_sd: f64,
    /// Oracle MPC (true state, true future infeed; a bound): mean ($/h), when run (`--oracle`).
    #[serde(default)]
    pub oracle_mean: Option<f64>,
    /// Standard deviation of the oracle MPC's profit rate ($/h), when run.
    #[serde(default)]
    pub oracle_sd: Option<f64>,
    /// `100 (mpc_mean / twin_mean - 1)` (%): the paper's relative improvement.
    pub gain_vs_twin_pct: f64,
    /// `100 (mpc_mean / best_mean - 1)` (%).
    pub gain_vs_best_pct: f64,
    /// Mean MPC speed (m/s).
    pub mpc_speed_m_s: f64,
    /// Mean best constant speed (m/s).
    pub best_speed_m_s: f64,
    /// Per-step solve time over every step of every MPC run: median (ms).
    pub solve_median_ms: f64,
    /// 95th percentile (ms).
    pub solve_p95_ms: f64,
    /// Largest (ms).
    pub solve_max_ms: f64,
    /// Steps whose solve took longer than the step.
    pub deadline_misses: usize,
}

/// The row of `n` materials from its runs.
pub fn summarise(n: usize, triples: &[Triple]) -> Row {
    let rate = |f: &dyn Fn(&Triple) -> f64| triples.iter().map(f).collect::<Vec<f64>>();
    let (mpc_mean, mpc_sd) = mean_sd(&rate(&|t| t.mpc.profit_rate()));
    let (twin_mean, twin_sd) = mean_sd(&rate(&|t| t.twin.profit_rate()));
    let (best_mean, best_sd) = mean_sd(&rate(&|t| t.best.profit_rate()));
    let oracle: Option<Vec<f64>> = triples.iter().map(|t| t.oracle.as_ref().map(|o| o.profit_rate())).collect();
    let (oracle_mean, oracle_sd) = match oracle {
        Some(v) if !v.is_empty() => {
            let (m, s) = mean_sd(&v);
            (Some(m), Some(s))
        }
        _ => (None, None),
    };
    let times: Vec<f64> = triples.iter().flat_map(|t| t.mpc.steps.iter().map(|s| s.solve_time_s * 1e3)).collect();
    let pct = |a: f64, b: f64| if b.abs() > 0.0 { 100.0 * (a / b - 1.0) } else { f64::NAN };
    Row {
        materials: n,
        runs: triples.len(),
        mpc_mean,
        mpc_sd,
        twin_mean,
        twin_sd,
        best_mean,
        best_sd,
        oracle_mean,
        oracle_sd,
        gain_vs_twin_pct: pct(mpc_mean, twin_mean),
        gain_vs_best_pct: pct(mpc_mean, best_mean),
        mpc_speed_m_s: mean_sd(&rate(&|t| t.mpc.average_speed_m_s())).0,
        best_speed_m_s: mean_sd(&rate(&|t| t.best.average_speed_m_s())).0,
        solve_median_ms: median(&times),
        solve_p95_ms: quantile(&times, 0.95),
        solve_max_ms: quantile(&times, 1.0),
        deadline_misses: triples.iter().map(|t| t.mpc.deadline_misses()).sum(),
    }
}

/// The table in Markdown.
pub fn markdown(s: &PaperSummary) -> String {
    let mut md =
        format!("Profit rate ($/h), mean ± standard deviation over {} runs of {} h; MPC solver `{}`.\n\n", s.runs, s.hours, s.solver);
    md.push_str("| materials | MPC | constant twin | best constant | oracle MPC (bound) | MPC vs twin | MPC vs best constant | MPC speed (m/s) | best speed (m/s) | solve median / p95 / max (ms) |\n");
    md.push_str("|---|---|---|---|---|---|---|---|---|---|\n");
    for r in &s.rows {
        md.push_str(&format!(
            "| {} | {:.2} ± {:.2} | {:.2} ± {:.2} | {:.2} ± {:.2} | {} | {:+.1} % | {:+.1} % | {:.3} | {:.3} | {:.2} / {:.2} / {:.2} |\n",
            r.materials,
            r.mpc_mean,
            r.mpc_sd,
            r.twin_mean,
            r.twin_sd,
            r.best_mean,
            r.best_sd,
            oracle_cell(r, |m, s| format!("{m:.2} ± {s:.2}"), "not run"),
            r.gain_vs_twin_pct,
            r.gain_vs_best_pct,
            r.mpc_speed_m_s,
            r.best_speed_m_s,
            r.solve_median_ms,
            r.solve_p95_ms,
            r.solve_max_ms
        ));
    }
    md.push_str(&format!("\n{}\n", wall_time_line(s)));
    md
}

/// The run-time sentence of the table: the paper's protocol, then the oracle runs if any.
fn wall_time_line(s: &PaperSummary) -> String {
    match s.oracle_time_s {
        Some(o) => format!(
            "Wall time: {:.1} s on {} threads for the MPC runs, twins and best constants; {:.1} s more for the oracle-MPC runs.",
            s.protocol_time_s, s.threads, o
        ),
        None => format!("Wall time: {:.1} s on {} threads for the MPC runs, twins and best constants.", s.protocol_time_s, s.threads),
    }
}

/// The oracle column's cell: `cell(mean, sd)`, or `missing` when the oracle was not run.
fn oracle_cell(r: &Row, cell: impl Fn(f64, f64) -> String, missing: &str) -> String {
    match (r.oracle_mean, r.oracle_sd) {
        (Some(m), Some(s)) => cell(m, s),
        _ => missing.to_string(),
    }
}

/// Writes `table.md`, `table.csv`, `table.json`, `table.tex` into `dir`.
pub fn write_tables(s: &PaperSummary, dir: &Path) -> Result<()> {
    let w = |name: &str, text: String| crate::io::write_atomic(dir.join(name), text.as_bytes());
    w("table.md", markdown(s))?;
    let mut csv = String::from("materials,runs,mpc_mean,mpc_sd,twin_mean,twin_sd,best_mean,best_sd,oracle_mean,oracle_sd,gain_vs_twin_pct,gain_vs_best_pct,mpc_speed_m_s,best_speed_m_s,solve_median_ms,solve_p95_ms,solve_max_ms,deadline_misses\n");
    for r in &s.rows {
        csv.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            r.materials,
            r.runs,
            r.mpc_mean,
            r.mpc_sd,
            r.twin_mean,
            r.twin_sd,
            r.best_mean,
            r.best_sd,
            r.oracle_mean.map_or(String::new(), |v| v.to_string()),
            r.oracle_sd.map_or(String::new(), |v| v.to_string()),
            r.gain_vs_twin_pct,
            r.gain_vs_best_pct,
            r.mpc_speed_m_s,
            r.best_speed_m_s,
            r.solve_median_ms,
            r.solve_p95_ms,
            r.solve_max_ms,
            r.deadline_misses
        ));
    }
    w("table.csv", csv)?;
    w("table.json", serde_json::to_string_pretty(s).expect("serialisable") + "\n")?;
    let mut tex = String::from(
        "\\begin{tabular}{rrrrrrr}\n\\hline\nmaterials & MPC (\\$/h) & twin (\\$/h) & best constant (\\$/h) & oracle MPC (\\$/h) & vs twin & vs best \\\\\n\\hline\n",
    );
    for r in &s.rows {
        tex.push_str(&format!(
            "{} & ${:.2} \\pm {:.2}$ & ${:.2} \\pm {:.2}$ & ${:.2} \\pm {:.2}$ & {} & ${:+.1}\\,\\%$ & ${:+.1}\\,\\%$ \\\\\n",
            r.materials,
            r.mpc_mean,
            r.mpc_sd,
            r.twin_mean,
            r.twin_sd,
            r.best_mean,
            r.best_sd,
            oracle_cell(r, |m, s| format!("${m:.2} \\pm {s:.2}$"), "--"),
            r.gain_vs_twin_pct,
            r.gain_vs_best_pct
        ));
    }
    tex.push_str("\\hline\n\\end{tabular}\n");
    w("table.tex", tex)
}

/// Checks that every number of the table is finite before anything is written; the error
/// names the row and the field. A gain is only checked where its baseline is non-zero.
pub fn check_finite(rows: &[Row]) -> Result<()> {
    for r in rows {
        let mut fields = vec![
            ("mpc_mean", r.mpc_mean),
            ("mpc_sd", r.mpc_sd),
            ("twin_mean", r.twin_mean),
            ("twin_sd", r.twin_sd),
            ("best_mean", r.best_mean),
            ("best_sd", r.best_sd),
            ("mpc_speed_m_s", r.mpc_speed_m_s),
            ("best_speed_m_s", r.best_speed_m_s),
            ("solve_median_ms", r.solve_median_ms),
            ("solve_p95_ms", r.solve_p95_ms),
            ("solve_max_ms", r.solve_max_ms),
        ];
        if r.twin_mean != 0.0 {
            fields.push(("gain_vs_twin_pct", r.gain_vs_twin_pct));
        }
        if r.best_mean != 0.0 {
            fields.push(("gain_vs_best_pct", r.gain_vs_best_pct));
        }
        fields.extend(r.oracle_mean.map(|v| ("oracle_mean", v)));
        if let Some((name, v)) = fields.into_iter().find(|(_, v)| !v.is_finite()) {
            return Err(crate::Error::Failed(format!("{} materials: {name} = {v}, not finite; nothing written", r.materials)));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row() -> Row {
        Row {
            materials: 3,
            runs: 2,
            mpc_mean: 10.0,
            mpc_sd: 1.0,
            twin_mean: 8.0,
            twin_sd: 1.0,
            best_mean: 9.0,
            best_sd: 1.0,
            oracle_mean: None,
            oracle_sd: None,
            gain_vs_twin_pct: 25.0,
            gain_vs_best_pct: 100.0 / 9.0,
            mpc_speed_m_s: 0.3,
            best_speed_m_s: 0.3,
            solve_median_ms: 1.0,
            solve_p95_ms: 2.0,
            solve_max_ms: 3.0,
            deadline_misses: 0,
        }
    }

    #[test]
    fn a_non_finite_number_stops_the_tables_naming_it() {
        check_finite(&[row()]).unwrap();
        let mut r = row();
        r.mpc_mean = f64::NAN;
        assert!(check_finite(&[r]).unwrap_err().to_string().contains("mpc_mean"));
        let mut r = row();
        r.oracle_mean = Some(f64::INFINITY);
        assert!(check_finite(&[r]).unwrap_err().to_string().contains("oracle_mean"));
        // A gain over a baseline of zero is undefined, not an error.
        let mut r = row();
        (r.twin_mean, r.gain_vs_twin_pct) = (0.0, f64::NAN);
        check_finite(&[r]).unwrap();
    }
}
