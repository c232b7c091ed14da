//! Paper-scale figures of the convex solvers (n = 3, m = 40, T = 100): a plain
//! (`harness = false`) bench that prints the figures of `formulations/CONVEX.md` and
//! asserts what must hold whatever the timing (the certified gap is `>= 0`).
//!
//! `cargo bench --bench convex_figures -- NAME` runs the figure `NAME` (several names: each
//! in turn); without a name it lists them. Each takes seconds to minutes. Environment:
//! `LCV_FIG_COUNT`, `LCV_FIG_FORECAST`, `LCV_FIG_SETTINGS`, `LCV_FIG_FORM`, `LCV_FIG_QP_ONLY`,
//! `LCV_FIG_NO_RELAX`, `LCV_FIG_KAPPA`, `LCV_FIG_SOLVER` as documented on each figure.

use std::time::Duration;

use lcv::formulation::{Forecast, Formulation};
use lcv::instance::snapshot;
use lcv::mpc::{Budget, Problem, Solver};
use lcv::solvers::relaxation::Relaxation;
use lcv::solvers::scp::{Form, Scp, ScpSettings, Variant};
use lcv::stats::median;

fn instances(count: usize) -> Vec<Problem> {
    let f = Formulation::load("paper-3mat").unwrap();
    let kind = match std::env::var("LCV_FIG_FORECAST").as_deref() {
        Ok("oracle") => Forecast::Oracle,
        Ok("persistence") => Forecast::Persistence,
        _ => Forecast::Mean,
    };
    (0..count).map(|k| Problem::new(snapshot(&f, 120 + 97 * k, 0.3, f.seed + k as u64, kind).unwrap())).collect()
}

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
                // A certified bound below a feasible value is a bug.
                assert!(b >= best - 1e-9 * (1.0 + best.abs()), "instance {k}: bound {b} below the best plan {best}");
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
        let t: Vec<f64> = rows.iter().filter(|r| r.0 == name).map(|r| r.2 * 1e3).collect();
        let it: Vec<f64> = rows.iter().filter(|r| r.0 == name).map(|r| r.3.iterations as f64).collect();
        let share: f64 = rows.iter().filter(|r| r.0 == name).map(|r| r.3.conic_seconds).sum::<f64>()
            / rows.iter().filter(|r| r.0 == name).map(|r| r.3.total_seconds).sum::<f64>();
        eprintln!("{name}: median time {:.1} ms, median iterations {}, clarabel share {:.0}%", median(&t), median(&it), 100.0 * share);
    }
    if !gaps.is_empty() {
        eprintln!("relaxation: median certified gap {:.2}%", 100.0 * median(&gaps));
    }
}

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

/// Open-loop Monte Carlo of the risk-aware plan against the risk-neutral one: true starts
/// are sampled from the estimate's variance (`v = (0.3 x)^2 + 0.01`, truncated at 0),
/// both plans are scored on each sampled start.
fn risk_open_loop_monte_carlo() {
    use lcv::instance::Instance;
    use lcv::rng::Stream;
    let count: usize = std::env::var("LCV_FIG_COUNT").ok().and_then(|v| v.parse().ok()).unwrap_or(6);
    let kappa: f64 = std::env::var("LCV_FIG_KAPPA").ok().and_then(|v| v.parse().ok()).unwrap_or(1.0);
    let samples = 200;
    let budget = Budget { max_iterations: 100, max_time: Duration::from_secs(10) };
    let (mut d_mean, mut d_p10) = (Vec::new(), Vec::new());
    for (k, p) in instances(count).into_iter().enumerate() {
        let mut inst: Instance = p.instance.clone();
        inst.start_variance = Some(inst.start.x.iter().map(|x| (0.3 * x).powi(2) + 0.01).collect());
        let p = Problem::new(inst.clone());
        let hold = vec![0.0; p.n_vars()];
        let first = Scp::new(Variant::Socp, ScpSettings::default()).solve(&p, &hold, &budget);
        // Both continue from the same converged neutral plan (a restart alone can improve).
        let neutral = Scp::new(Variant::Socp, ScpSettings::default()).solve(&p, &first.plan, &budget);
        let risk = Scp::new(Variant::Risk, ScpSettings { kappa, ..ScpSettings::default() }).solve(&p, &neutral.plan, &budget);
        let mut g = Stream::new(k as u64, "risk-mc");
        let (mut vn, mut vr) = (Vec::new(), Vec::new());
        for _ in 0..samples {
            let mut s = inst.clone();
            for (x, v) in s.start.x.iter_mut().zip(inst.start_variance.as_ref().unwrap()) {
                *x = (*x + v.sqrt() * g.normal()).max(0.0);
            }
            let mut ws = lcv::model::Workspace::new(&s.model);
            vn.push(s.score(&neutral.plan, &mut ws));
            vr.push(s.score(&risk.plan, &mut ws));
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let sd = |v: &[f64]| (v.iter().map(|x| (x - mean(v)).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt();
        let p10 = |v: &mut Vec<f64>| {
            v.sort_by(|a, b| a.partial_cmp(b).unwrap());
            v[v.len() / 10]
        };
        let (mn, mr, sn, sr) = (mean(&vn), mean(&vr), sd(&vn), sd(&vr));
        let (pn, pr) = (p10(&mut vn), p10(&mut vr));
        d_mean.push(mr - mn);
        d_p10.push(pr - pn);
        let sp = |u: &[f64]| {
            let r = p.speeds(u);
            (r.iter().sum::<f64>() / r.len() as f64, r.iter().cloned().fold(f64::INFINITY, f64::min), r.iter().cloned().fold(0.0, f64::max))
        };
        eprintln!("inst {k}: speeds (mean, min, max) neutral {:?} risk {:?}", sp(&neutral.plan), sp(&risk.plan));
        eprintln!(
            "inst {k}: neutral mean {mn:.4} sd {sn:.4} p10 {pn:.4} ({:.0} ms) | risk(kappa {kappa}) mean {mr:.4} sd {sr:.4} p10 {pr:.4} ({:.0} ms, {:?})",
            neutral.wall_time.as_secs_f64() * 1e3,
            risk.wall_time.as_secs_f64() * 1e3,
            risk.status
        );
    }
    eprintln!("risk - neutral: median mean {:.4}, median p10 {:.4}", median(&d_mean), median(&d_p10));
}

/// Warm start as in a closed loop: solve the instance at step K from holding the speed,
/// then the instance at step K+1 from the shifted plan; report the second solve.
fn warm_start_figures() {
    let count: usize = std::env::var("LCV_FIG_COUNT").ok().and_then(|v| v.parse().ok()).unwrap_or(10);
    let f = Formulation::load("paper-3mat").unwrap();
    let budget = Budget { max_iterations: 200, max_time: Duration::from_secs(5) };
    let kind = match std::env::var("LCV_FIG_FORECAST").as_deref() {
        Ok("oracle") => Forecast::Oracle,
        _ => Forecast::Mean,
    };
    for variant in [Variant::Qp, Variant::Socp] {
        let (mut times, mut its) = (Vec::new(), Vec::new());
        let settings: ScpSettings =
            std::env::var("LCV_FIG_SETTINGS").map_or_else(|_| ScpSettings::default(), |j| serde_json::from_str(&j).expect("settings JSON"));
        let mut s = Scp::new(variant, settings);
        for k in 0..count {
            let at = 120 + 97 * k;
            let p0 = Problem::new(snapshot(&f, at, 0.3, f.seed + k as u64, kind).unwrap());
            let p1 = Problem::new(snapshot(&f, at + 1, 0.3, f.seed + k as u64, kind).unwrap());
            let r0 = s.solve(&p0, &vec![0.0; p0.n_vars()], &budget);
            let r1 = s.solve(&p1, &Problem::shift_plan(&r0.plan), &budget);
            times.push(r1.wall_time.as_secs_f64() * 1e3);
            its.push(r1.iterations as f64);
        }
        eprintln!("{} warm-started: median time {:.1} ms, median iterations {}", s.name(), median(&times), median(&its));
    }
}

/// The SCP rows of the tolerance table in `formulations/CONVEX.md`: median time (best of
/// 3 per instance) and value gap to `bfgs-fd` from the same start on the paper's timing
/// instances, cold (20 snapshots, hold start) and warm (60 closed-loop solves with the
/// closed loop's start plans). Solver `LCV_FIG_SOLVER` (default `scp-qp`) with settings
/// `LCV_FIG_SETTINGS` (JSON).
fn scp_protocol_figures() {
    let name = std::env::var("LCV_FIG_SOLVER").unwrap_or_else(|_| "scp-qp".into());
    let settings: lcv::solvers::Settings =
        std::env::var("LCV_FIG_SETTINGS").map_or_else(|_| Default::default(), |j| serde_json::from_str(&j).expect("settings JSON"));
    let budget = Budget { max_iterations: 200, max_time: Duration::from_secs(10) };
    let cold: Vec<(Problem, Vec<f64>)> = lcv::paper::instances()
        .unwrap()
        .into_iter()
        .map(|p| {
            let hold = vec![0.0; p.n_vars()];
            (p, hold)
        })
        .collect();
    for (label, set) in [("cold", cold), ("warm", lcv::paper::warm_instances().unwrap())] {
        let mut fd = lcv::solvers::build("bfgs-fd", &Default::default()).unwrap();
        let mut s = lcv::solvers::build(&name, &settings).unwrap();
        let (mut times, mut gaps) = (Vec::new(), Vec::new());
        for (p, start) in &set {
            let reference = fd.solve(p, start, &budget).value;
            let mut best = f64::INFINITY;
            let mut value = f64::NAN;
            for _ in 0..3 {
                let rep = s.solve(p, start, &budget);
                best = best.min(rep.wall_time.as_secs_f64());
                value = rep.value;
            }
            times.push(best);
            gaps.push(100.0 * (value - reference) / reference.abs());
        }
        let mean = gaps.iter().sum::<f64>() / gaps.len() as f64;
        let worst = gaps.iter().copied().fold(f64::INFINITY, f64::min);
        println!(
            "{name} {label}: median {:.2} ms, mean gap to bfgs-fd {mean:+.3} %, worst {worst:+.3} % ({} instances)",
            1e3 * median(&times),
            set.len()
        );
    }
}

/// The figures by name.
const FIGURES: [(&str, fn()); 5] = [
    ("paper_scale_figures", paper_scale_figures),
    ("paper_scale_subproblem_profile", paper_scale_subproblem_profile),
    ("risk_open_loop_monte_carlo", risk_open_loop_monte_carlo),
    ("warm_start_figures", warm_start_figures),
    ("scp_protocol_figures", scp_protocol_figures),
];

fn main() {
    // `cargo bench` passes `--bench`; every other argument names a figure.
    let names: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with("--")).collect();
    if names.is_empty() {
        eprintln!("convex_figures: name one or more figures: cargo bench --bench convex_figures -- NAME");
        for (name, _) in FIGURES {
            eprintln!("  {name}");
        }
        return;
    }
    for name in &names {
        match FIGURES.iter().find(|(n, _)| n == name) {
            Some((_, run)) => run(),
            None => {
                eprintln!("convex_figures: no figure {name:?}");
                std::process::exit(2);
            }
        }
    }
}
