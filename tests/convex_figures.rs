//! Paper-scale figures of the convex solvers (n = 3, m = 40, T = 100). Long: run with
//! `cargo test --release --test convex_figures -- --ignored --nocapture`.

use std::time::Duration;

use lcv::formulation::{Forecast, Formulation};
use lcv::instance::snapshot;
use lcv::mpc::{Budget, Problem, Solver};
use lcv::solvers::relaxation::Relaxation;
use lcv::solvers::scp::{Form, Scp, ScpSettings, Variant};

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let k = v.len();
    if k % 2 == 1 {
        v[k / 2]
    } else {
        0.5 * (v[k / 2 - 1] + v[k / 2])
    }
}

fn instances(count: usize) -> Vec<Problem> {
    let f = Formulation::load("paper-3mat").unwrap();
    (0..count).map(|k| Problem::new(snapshot(&f, 120 + 97 * k, 0.3, f.seed + k as u64, Forecast::Mean).unwrap())).collect()
}

#[test]
#[ignore = "paper-scale benchmark, a few minutes"]
fn paper_scale_figures() {
    let count: usize = std::env::var("LCV_FIG_COUNT").ok().and_then(|v| v.parse().ok()).unwrap_or(10);
    let with_relax = std::env::var("LCV_FIG_NO_RELAX").is_err();
    let probs = instances(count);
    let budget = Budget { max_iterations: 200, max_time: Duration::from_secs(5) };
    let mut rows = Vec::new();
    let mut gaps = Vec::new();
    for (k, p) in probs.iter().enumerate() {
        let hold = vec![0.0; p.n_vars()];
        let mut ws = p.workspace();
        let v_hold = p.value(&hold, &mut ws);
        let mut line = format!("inst {k:2} hold {v_hold:9.4}");
        let mut best = v_hold;
        for variant in [Variant::Qp, Variant::Socp] {
            if std::env::var("LCV_FIG_QP_ONLY").is_ok() && variant != Variant::Qp {
                continue;
            }
            let settings: ScpSettings = std::env::var("LCV_FIG_SETTINGS")
                .map_or_else(|_| ScpSettings::default(), |j| serde_json::from_str(&j).expect("settings JSON"));
            let mut s = Scp::new(variant, settings);
            if let Ok(f) = std::env::var("LCV_FIG_FORM") {
                s.form = match f.as_str() {
                    "full" => Form::FullState,
                    "delay" => Form::Delay,
                    _ => Form::Condensed,
                };
            }
            let rep = s.solve(p, &hold, &budget);
            let st = &s.stats;
            best = best.max(rep.value);
            line += &format!(
                " | {} {:9.4} {:6.1} ms it {:2} acc {:2} ipm {:3} clarabel {:4.1}%",
                s.name(),
                rep.value,
                rep.wall_time.as_secs_f64() * 1e3,
                st.iterations,
                st.accepted,
                st.conic_iterations,
                100.0 * st.conic_seconds / st.total_seconds.max(1e-12)
            );
            rows.push((s.name().to_string(), rep.value, rep.wall_time.as_secs_f64(), st.clone()));
            if k == 0 {
                eprintln!("{} subproblem: {:?} (vars, rows, nnz)", s.name(), st.size);
            }
        }
        if with_relax {
            let mut r = Relaxation::default();
            let rep = r.solve(p, &hold, &Budget { max_iterations: 1, max_time: Duration::from_secs(120) });
            best = best.max(rep.value);
            if let Some(b) = rep.bound {
                let gap = (b - best) / b.abs();
                gaps.push(gap);
                line += &format!(
                    " | relaxation plan {:9.4} bound {:9.4} gap {:5.2}% {:6.0} ms {:?}",
                    rep.value,
                    b,
                    100.0 * gap,
                    rep.wall_time.as_secs_f64() * 1e3,
                    r.size
                );
            } else {
                line += &format!(" | relaxation {:?}", rep.status);
            }
        }
        eprintln!("{line}");
    }
    for name in ["scp-qp", "scp-socp"] {
        let mut t: Vec<f64> = rows.iter().filter(|r| r.0 == name).map(|r| r.2 * 1e3).collect();
        let mut it: Vec<f64> = rows.iter().filter(|r| r.0 == name).map(|r| r.3.iterations as f64).collect();
        let share: f64 = rows.iter().filter(|r| r.0 == name).map(|r| r.3.conic_seconds).sum::<f64>()
            / rows.iter().filter(|r| r.0 == name).map(|r| r.3.total_seconds).sum::<f64>();
        eprintln!(
            "{name}: median time {:.1} ms, median iterations {}, clarabel share {:.0}%",
            median(&mut t),
            median(&mut it),
            100.0 * share
        );
    }
    if !gaps.is_empty() {
        eprintln!("relaxation: median certified gap {:.2}%", 100.0 * median(&mut gaps));
    }
}

#[test]
#[ignore = "profiling of single subproblem solves at paper scale"]
fn paper_scale_subproblem_profile() {
    use lcv::solvers::scp::lin::{Layout, Nominal};
    use lcv::solvers::scp::{Subproblem, Trust};
    let p = &instances(1)[0];
    let lay = Layout::new(p);
    let mut nom = Nominal::default();
    let mut ws = p.workspace();
    let r = p.speeds(&vec![0.0; p.n_vars()]);
    nom.compute(p, &lay, &r, &mut ws);
    for form in [Form::Delay, Form::Condensed] {
        for tol in [1e-7, 1e-5] {
            for trust in [Trust::Box { weight: 0.0003 }, Trust::Ball] {
                let mut sub = Subproblem::new(lay.clone(), form, trust, 0, tol, true);
                let t0 = std::time::Instant::now();
                sub.assemble(p, &nom, 0.3, None);
                let ta = t0.elapsed().as_secs_f64() * 1e3;
                for radius in [1e-7, 0.3, 0.3] {
                    sub.set_radius(radius);
                    let r = sub.solve(10.0);
                    eprintln!(
                        "{form:?} tol {tol:e} {trust:?} radius {radius:e}: assemble {ta:.1} ms, solve {:.1} ms, ipm {}, {:?}, value {:.5}",
                        r.conic.seconds * 1e3,
                        r.conic.iterations,
                        r.conic.status,
                        r.value
                    );
                }
            }
        }
    }
}
