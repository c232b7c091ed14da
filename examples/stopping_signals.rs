//! How well can the real-time `pqn-smooth` tell that it is done? Replays each of the 80
//! frozen paper-scale timing solves at budgets of 1..=K iterations (the stall test off, so a
//! budget of `k` is the first `k` iterations of one run), and at each budget reads:
//!
//! - the true `J` of the plan returned, against the entry's `best_known` (within 0.1 %?);
//! - the solve's wall time (the fastest of three runs);
//! - the smooth `J` of the best iterate (what the stall test watches);
//! - the gain a Newton step on the free face would predict: conjugate gradients on
//!   `H_FF p = -g_F` (`F`: the speeds off their bounds and off active rate limits) with
//!   products `H v` by forward differences of the smooth gradient, at most `CG` of them,
//!   predicted gain `-g.p / 2` relative to `|J|`, infinite on negative curvature.
//!
//! It then replays stopping rules on those tables: the stall test (window 5) and tests that
//! stop once the Newton prediction is below `tau`, charged the products they cost or
//! nothing (an oracle of what the signal could give for free). Prints one line per rule:
//! solves within 0.1 % of `best_known` and the median cold and warm times.
//!
//! `cargo run --release --example stopping_signals -- [K] [CG]` (defaults 40 and 5).
//!
//! `cargo run --release --example stopping_signals -- step [CG]` instead takes, after 4, 6
//! and 8 iterations, that Newton step (at most `CG` products, default 10; projected onto the
//! polytope, halved until the smooth `J` gains) and compares it with 8 more quasi-Newton
//! iterations: medians of the gap to `best_known` before, after the step and after the 8
//! iterations, the step's length and the evaluations each spends.
use std::time::{Duration, Instant};

use lcv::mpc::smooth::SmoothWorkspace;
use lcv::mpc::speed_space::SpeedPolytope;
use lcv::mpc::{Budget, Problem};
use lcv::paper::timing_set::{TimingSet, COLD_SET_JSON, WARM_SET_JSON};
use lcv::solvers::pqn::SMOOTH_DEFAULTS;
use lcv::stats::median;

/// One budget of one solve.
struct Point {
    within: bool,
    time_ms: f64,
    smooth_f: f64,
    pred: f64,
    test_ms: f64,
}

/// `f = -J_smooth` at the free speeds `r` and its gradient into `g`.
fn f_and_grad(sw: &mut SmoothWorkspace, p: &Problem, r: &[f64], g: &mut [f64]) -> f64 {
    let v = sw.value(p, r);
    sw.gradient(p);
    for (gi, d) in g.iter_mut().zip(&sw.speed_derivatives()[1..]) {
        *gi = -d;
    }
    -v
}

/// The speeds strictly inside their bounds and both neighbouring rate limits.
fn free_face(poly: &SpeedPolytope, r: &[f64]) -> Vec<bool> {
    let tol = 1e-7;
    let inside = |d: f64| d > poly.u_min + tol && d < poly.u_max - tol;
    (0..r.len())
        .map(|i| {
            let prev = if i == 0 { poly.r0 } else { r[i - 1] };
            let next_ok = i + 1 >= r.len() || inside(r[i + 1] - r[i]);
            r[i] > poly.r_min + tol && r[i] < poly.r_max - tol && inside(r[i] - prev) && next_ok
        })
        .collect()
}

/// Newton's predicted gain (relative to `|J|`) by at most `cg` conjugate-gradient steps
/// from `r`, where `f = f0` and its gradient is `g` (known to the solver already, so not
/// charged to the test), and the step (`None` on negative curvature).
fn newton(
    sw: &mut SmoothWorkspace,
    p: &Problem,
    poly: &SpeedPolytope,
    r: &[f64],
    f0: f64,
    g: &[f64],
    cg: usize,
) -> (f64, Option<Vec<f64>>) {
    let n = r.len();
    let free = free_face(poly, r);
    let (mut x, mut res) = (vec![0.0; n], vec![0.0; n]);
    for i in 0..n {
        res[i] = if free[i] { -g[i] } else { 0.0 };
    }
    let mut d = res.clone();
    let mut rr: f64 = res.iter().map(|a| a * a).sum();
    let (mut ad, mut gp, mut rp) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    for _ in 0..cg {
        if rr <= 1e-20 {
            break;
        }
        let h = 1e-6 / d.iter().map(|a| a * a).sum::<f64>().sqrt();
        for i in 0..n {
            rp[i] = r[i] + h * d[i];
        }
        f_and_grad(sw, p, &rp, &mut gp);
        for i in 0..n {
            ad[i] = if free[i] { (gp[i] - g[i]) / h } else { 0.0 };
        }
        let dad: f64 = d.iter().zip(&ad).map(|(a, b)| a * b).sum();
        if dad <= 0.0 {
            return (f64::INFINITY, None);
        }
        let a = rr / dad;
        for i in 0..n {
            x[i] += a * d[i];
            res[i] -= a * ad[i];
        }
        let rn: f64 = res.iter().map(|a| a * a).sum();
        for i in 0..n {
            d[i] = res[i] + rn / rr * d[i];
        }
        rr = rn;
    }
    (-0.5 * g.iter().zip(&x).map(|(a, b)| a * b).sum::<f64>() / f0.abs(), Some(x))
}

/// Where a rule stops one solve: the budget it stops at and the time it has spent (ms).
type Rule = Box<dyn Fn(&[Point]) -> (usize, f64)>;

/// The `step` mode: one Newton step against 8 more iterations.
fn step_mode(cg: usize) -> lcv::Result<()> {
    let settings: lcv::solvers::Settings = serde_json::from_str(r#"{"polish": false, "stall_tol": 0}"#).expect("settings");
    println!("set | after | full steps | median step | gap before | after the step | after 8 more iterations | values + gradients: step, 8 iterations");
    for (set_name, text) in [("cold", COLD_SET_JSON), ("warm", WARM_SET_JSON)] {
        let set = TimingSet::from_json_str(text, set_name)?;
        let mut solver = lcv::solvers::build("pqn-smooth", &settings)?;
        for k0 in [4usize, 6, 8] {
            let (mut full, mut alphas, mut before, mut after, mut later, mut ev_step, mut ev_it) =
                (0, vec![], vec![], vec![], vec![], vec![], vec![]);
            for e in &set.entries {
                let p = Problem::new(e.instance.clone());
                let best = e.best_known.as_ref().map_or(f64::NAN, |b| b.value);
                let gap = |v: f64| (best - v) / best.abs();
                let poly = SpeedPolytope::of(&p);
                let t = p.n_vars();
                let mut sw = SmoothWorkspace::new(&p, SMOOTH_DEFAULTS.0, SMOOTH_DEFAULTS.1);
                let budget = |k| Budget { max_iterations: k, max_time: Duration::from_secs(10) };
                let rep = solver.solve(&p, &e.start, &budget(k0));
                let more = solver.solve(&p, &e.start, &budget(k0 + 8));
                let mut r = vec![0.0; t - 1];
                poly.speeds_of(&rep.plan[..t - 1], &mut r);
                let mut g = vec![0.0; t - 1];
                let f0 = f_and_grad(&mut sw, &p, &r, &mut g);
                let (pred, x) = newton(&mut sw, &p, &poly, &r, f0, &g, cg);
                // Values plus gradients: a value and a gradient per product (the gradient at
                // `r` is the last iteration's), then the search's values.
                let (mut alpha, mut evals, mut value) = (1.0, 2 * cg, rep.value);
                let mut accepted = 0.0;
                if let Some(x) = x {
                    let (mut y, mut z) = (vec![0.0; t - 1], vec![0.0; t - 1]);
                    let mut pw = Default::default();
                    for _ in 0..8 {
                        for i in 0..t - 1 {
                            y[i] = r[i] + alpha * x[i];
                        }
                        poly.project(&y, &mut z, &mut pw);
                        evals += 1;
                        if -sw.value(&p, &z) < f0 - 1e-4 * alpha * pred * f0.abs() {
                            let mut u = vec![0.0; t];
                            poly.changes_of(&z, &mut u[..t - 1]);
                            value = p.value(&u, &mut p.workspace());
                            accepted = alpha;
                            break;
                        }
                        alpha *= 0.5;
                    }
                }
                full += usize::from(accepted == 1.0);
                alphas.push(accepted);
                before.push(gap(rep.value));
                after.push(gap(value));
                later.push(gap(more.value));
                ev_step.push(evals as f64);
                ev_it.push((more.evaluations + more.gradient_evaluations - rep.evaluations - rep.gradient_evaluations) as f64);
            }
            println!(
                "{set_name} | {k0} | {full} of {} | {:.3} | {:.2e} | {:.2e} | {:.2e} | {}, {}",
                set.entries.len(),
                median(&alphas),
                median(&before),
                median(&after),
                median(&later),
                median(&ev_step),
                median(&ev_it)
            );
        }
    }
    Ok(())
}

fn main() -> lcv::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("step") {
        return step_mode(args.get(2).and_then(|s| s.parse().ok()).unwrap_or(10));
    }
    let k_max: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(40);
    let cg: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(5);
    let settings: lcv::solvers::Settings = serde_json::from_str(r#"{"polish": false, "stall_tol": 0}"#).expect("settings");
    let mut solves: Vec<(&str, Vec<Point>)> = vec![];
    for (set_name, text) in [("cold", COLD_SET_JSON), ("warm", WARM_SET_JSON)] {
        let set = TimingSet::from_json_str(text, set_name)?;
        let mut solver = lcv::solvers::build("pqn-smooth", &settings)?;
        for e in &set.entries {
            let p = Problem::new(e.instance.clone());
            let best = e.best_known.as_ref().map_or(f64::NAN, |b| b.value);
            let poly = SpeedPolytope::of(&p);
            let mut sw = SmoothWorkspace::new(&p, SMOOTH_DEFAULTS.0, SMOOTH_DEFAULTS.1);
            let mut r = vec![0.0; p.n_vars() - 1];
            let mut g = vec![0.0; r.len()];
            let mut points = vec![];
            for k in 1..=k_max {
                let budget = Budget { max_iterations: k, max_time: Duration::from_secs(10) };
                let mut time = f64::INFINITY;
                let mut rep = solver.solve(&p, &e.start, &budget);
                for _ in 0..3 {
                    let t0 = Instant::now();
                    rep = solver.solve(&p, &e.start, &budget);
                    time = time.min(t0.elapsed().as_secs_f64() * 1e3);
                }
                poly.speeds_of(&rep.plan[..r.len()], &mut r);
                let smooth_f = f_and_grad(&mut sw, &p, &r, &mut g);
                let t0 = Instant::now();
                let (pred, _) = newton(&mut sw, &p, &poly, &r, smooth_f, &g, cg);
                let test_ms = t0.elapsed().as_secs_f64() * 1e3;
                points.push(Point { within: (best - rep.value) / best.abs() <= 1e-3, time_ms: time, smooth_f, pred, test_ms });
            }
            solves.push((set_name, points));
        }
    }
    let stall = |w: usize, tol: f64| {
        move |pts: &[Point]| {
            let best: Vec<f64> = pts
                .iter()
                .scan(f64::INFINITY, |b, q| {
                    Some({
                        *b = b.min(q.smooth_f);
                        *b
                    })
                })
                .collect();
            let k = (w + 1..=pts.len()).find(|&k| best[k - 1 - w] - best[k - 1] <= tol * best[k - 1].abs().max(1.0)).unwrap_or(pts.len());
            (k, pts[k - 1].time_ms)
        }
    };
    let newton = |k_min: usize, tau: f64, charged: bool| {
        move |pts: &[Point]| {
            let mut spent = 0.0;
            for k in k_min..=pts.len() {
                spent += if charged { pts[k - 1].test_ms } else { 0.0 };
                if pts[k - 1].pred < tau {
                    return (k, pts[k - 1].time_ms + spent);
                }
            }
            (pts.len(), pts[pts.len() - 1].time_ms + spent)
        }
    };
    let (s1, s2, s3) = (stall(5, 5e-5), stall(5, 2e-5), stall(5, 1e-4));
    let mut rules: Vec<(String, Rule)> = vec![
        ("stall 5 x 5e-5 (the real-time form)".into(), Box::new(s1)),
        ("stall 5 x 2e-5".into(), Box::new(s2)),
        ("stall 5 x 1e-4".into(), Box::new(s3)),
    ];
    for k_min in [6, 8] {
        for tau in [1e-4, 2e-4, 3e-4] {
            for charged in [true, false] {
                let label = format!("Newton gain < {tau:.0e} from {k_min}, {}", if charged { "charged" } else { "free" });
                rules.push((label, Box::new(newton(k_min, tau, charged))));
            }
        }
    }
    println!("rule | within 0.1 % of best_known (of 80) | median cold ms | median warm ms | median warm stop");
    for (label, rule) in &rules {
        let (mut ok, mut cold, mut warm, mut warm_k) = (0, vec![], vec![], vec![]);
        for (set, pts) in &solves {
            let (k, t) = rule(pts);
            ok += usize::from(pts[k - 1].within);
            if *set == "cold" {
                cold.push(t);
            } else {
                warm.push(t);
                warm_k.push(k as f64);
            }
        }
        println!("{label} | {ok} | {:.3} | {:.3} | {}", median(&cold), median(&warm), median(&warm_k));
    }
    // The slow starters (first within 0.1 % at 18 iterations or later, or never): the
    // smallest prediction before they get there, against the others' at their first budget
    // within 0.1 %.
    let mut at_hit = vec![];
    for (j, (set, pts)) in solves.iter().enumerate().filter(|(_, (set, _))| *set == "warm") {
        let hit = pts.iter().position(|q| q.within).map_or(pts.len() + 1, |i| i + 1);
        if hit >= 18 {
            let low = pts[3..(hit - 1).min(20)].iter().map(|q| q.pred).fold(f64::INFINITY, f64::min);
            println!("{set} entry {}: first within 0.1 % at {hit}, smallest predicted gain at 4..{} {low:.2e}", j - 20, (hit - 1).min(20));
        } else {
            at_hit.push(pts[hit - 1].pred);
        }
    }
    println!("the other warm entries: median predicted gain at their first budget within 0.1 % {:.2e}", median(&at_hit));
    Ok(())
}
