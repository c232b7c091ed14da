//! LaTeX tables (booktabs), ready to `\input` in a paper.

use std::fmt::Write;

use super::{ClosedLoopGroup, OpenLoop, PairedGroup};

/// Escapes LaTeX special characters of a label.
pub fn escape(s: &str) -> String {
    let mut o = String::new();
    for c in s.chars() {
        match c {
            '_' | '%' | '&' | '#' | '$' | '{' | '}' => {
                o.push('\\');
                o.push(c);
            }
            '\\' => o.push_str("\\textbackslash{}"),
            '~' => o.push_str("\\textasciitilde{}"),
            '^' => o.push_str("\\textasciicircum{}"),
            c => o.push(c),
        }
    }
    o
}

fn f(x: f64, d: usize) -> String {
    if x.is_finite() {
        format!("{x:.d$}")
    } else {
        "--".into()
    }
}

/// The ranking table under profile `k`.
pub(super) fn ranking(ol: &OpenLoop, k: usize) -> String {
    let mut o = String::new();
    let p = &ol.profiles[k];
    let _ = writeln!(
        o,
        "% lcv report: ranking under profile `{}`; SGM shift {:.3e} s; failures charged at {} s",
        p.name, ol.shift_s, ol.time_limit_s
    );
    let _ = writeln!(o, "\\begin{{tabular}}{{lrrrrr}}\n\\toprule");
    let _ =
        writeln!(o, "Solver & Success (\\%) & SGM time (ms) & SGM / best & Median gap (\\%) & Median cert.\\ gap (\\%) \\\\\n\\midrule");
    for r in ol.ranking(k) {
        let _ = writeln!(
            o,
            "{} & {} & {} & {} & {} & {} \\\\",
            escape(&r.solver),
            f(100.0 * r.success_rate, 1),
            f(1e3 * r.sgm_s, 3),
            f(r.sgm_norm, 2),
            f(100.0 * r.median_gap, 3),
            r.median_bound_gap.map(|g| f(100.0 * g, 3)).unwrap_or_else(|| "--".into())
        );
    }
    let _ = writeln!(o, "\\bottomrule\n\\end{{tabular}}");
    o
}

/// The closed-loop table: profit rate and improvements, mean ± sd over seeds.
pub(super) fn closed_loop(groups: &[ClosedLoopGroup]) -> String {
    let mut o = String::new();
    let _ = writeln!(o, "\\begin{{tabular}}{{llrrrr}}\n\\toprule");
    let _ = writeln!(o, "Controller & Formulation & Runs & Profit rate (\\$/h) & vs twin (\\%) & vs best-constant (\\%) \\\\\n\\midrule");
    for g in groups {
        let _ = writeln!(
            o,
            "{} & {} & {} & ${} \\pm {}$ & ${} \\pm {}$ & ${} \\pm {}$ \\\\",
            escape(&g.controller),
            escape(&g.formulation),
            g.runs,
            f(g.profit.0, 2),
            f(g.profit.1, 2),
            f(100.0 * g.vs_twin.0, 1),
            f(100.0 * g.vs_twin.1, 1),
            f(100.0 * g.vs_best.0, 1),
            f(100.0 * g.vs_best.1, 1)
        );
    }
    let _ = writeln!(o, "\\bottomrule\n\\end{{tabular}}");
    o
}

/// The paired table of a closed-loop suite: each controller against the reference, the
/// per-seed relative difference of the profit rate, mean ± standard error, and the wins.
pub(super) fn paired(rows: &[PairedGroup]) -> String {
    let mut o = String::new();
    let Some(p0) = rows.first() else { return o };
    let _ = writeln!(o, "\\begin{{tabular}}{{llrrr}}\n\\toprule");
    let _ = writeln!(o, "Controller & Formulation & Seeds & vs {} (\\%) & Wins \\\\\n\\midrule", escape(&p0.reference));
    for p in rows {
        let (c, fm) = (escape(&p.controller), escape(&p.formulation));
        let _ =
            writeln!(o, "{c} & {fm} & {} & ${} \\pm {}$ & {}/{} \\\\", p.seeds, f(100.0 * p.mean, 2), f(100.0 * p.se, 2), p.wins, p.seeds);
    }
    let _ = writeln!(o, "\\bottomrule\n\\end{{tabular}}");
    o
}
