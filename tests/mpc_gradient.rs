//! The adjoint gradient against central differences on random instances, and against
//! one-sided differences at each kind of kink (the rule of `lcv::mpc::gradient`'s doc).

mod tiny_problem;

use lcv::formulation::{Forecast, Formulation, Terminal};
use lcv::instance::snapshot;
use lcv::model::rollout_traced;
use lcv::mpc::gradient::{value_and_gradient, GradWorkspace};
use lcv::mpc::Problem;
use lcv::rng::Stream;

use approx::assert_relative_eq;
use tiny_problem::tiny;

fn random_problem(name: &str, seed: u64, terminal: bool, metered: bool) -> Problem {
    let mut f = Formulation::load(name).unwrap();
    if terminal {
        f.mpc.terminal = Terminal::Expected;
    }
    if metered {
        f.infeed.mode = lcv::model::InfeedMode::Metered;
        for m in &mut f.materials {
            m.infeed_per_min = m.infeed_per_m.take().map(|d| d * 18.0);
        }
        f.infeed.tipping_fee = 0.001;
    }
    let mut s = Stream::new(seed, "grad-instance");
    let at = 50 + s.below(400);
    let speed = f.belt.speed_min_m_s + (f.belt.speed_max_m_s - f.belt.speed_min_m_s) * s.uniform();
    Problem::new(snapshot(&f, at, speed, seed, Forecast::Oracle).unwrap())
}

/// Checks every component where the central differences at `h` and `h/4` agree (no kink
/// crossed inside the stencil): relative error at most 1e-6 of the gradient's scale.
fn check(p: &Problem, seed: u64) -> (usize, usize) {
    let t = p.n_vars();
    let b = &p.instance.model.belt;
    let mut s = Stream::new(seed, "grad-plan");
    // Small random plans that keep the speed inside its limits most of the time.
    let u: Vec<f64> = (0..t).map(|_| 0.4 * (b.u_min + (b.u_max - b.u_min) * s.uniform())).collect();
    let mut gw = GradWorkspace::new(p);
    let mut g = vec![0.0; t];
    let v = value_and_gradient(p, &u, &mut gw, &mut g);
    let mut ws = p.workspace();
    assert!((v - p.value(&u, &mut ws)).abs() <= 1e-10 * v.abs().max(1.0));
    let scale = g.iter().fold(0.0f64, |a, x| a.max(x.abs())).max(1e-12);
    let cd = |k: usize, h: f64, ws: &mut lcv::model::Workspace| {
        let mut up = u.clone();
        up[k] += h;
        let mut dn = u.clone();
        dn[k] -= h;
        (p.value(&up, ws) - p.value(&dn, ws)) / (2.0 * h)
    };
    let (mut checked, mut smooth) = (0, 0);
    for (k, gk) in g.iter().enumerate() {
        let h = 1e-6;
        let (a, c) = (cd(k, h, &mut ws), cd(k, h / 4.0, &mut ws));
        checked += 1;
        if (a - c).abs() > 1e-7 * scale {
            continue; // a kink inside the stencil
        }
        smooth += 1;
        let err = (gk - a).abs() / scale;
        assert!(err <= 1e-6, "component {k}: adjoint {gk} vs central difference {a} (rel. err {err:.2e})");
    }
    (checked, smooth)
}

#[test]
fn adjoint_matches_central_differences() {
    let mut total = (0, 0);
    for (i, (name, term, metered)) in [
        ("paper-2mat", false, false),
        ("paper-3mat", false, false),
        ("paper-3mat", true, false),
        ("paper-4mat", false, false),
        ("lab-2mat", true, false),
        ("paper-3mat", false, true),
    ]
    .into_iter()
    .enumerate()
    {
        for seed in 0..3u64 {
            let p = random_problem(name, 100 * i as u64 + seed, term, metered);
            let (c, s) = check(&p, seed);
            total.0 += c;
            total.1 += s;
        }
    }
    // Kinks are rare: almost every component must have been checked.
    assert!(total.1 as f64 >= 0.9 * total.0 as f64, "only {} of {} components were smooth", total.1, total.0);
}

#[test]
fn recorded_pass_then_sweep_equals_the_one_call_gradient() {
    use lcv::mpc::gradient::{gradient_of_recorded, value_recorded};
    for seed in 1..4 {
        let p = random_problem("paper-3mat", seed, seed == 2, seed == 3);
        let t = p.n_vars();
        let b = &p.instance.model.belt;
        let mut s = Stream::new(seed, "recorded-plan");
        let u: Vec<f64> = (0..t).map(|_| b.u_min + (b.u_max - b.u_min) * s.uniform()).collect();
        let other: Vec<f64> = u.iter().map(|v| 0.5 * v).collect();
        let mut gw = GradWorkspace::new(&p);
        let (mut g1, mut g2) = (vec![0.0; t], vec![0.0; t]);
        let v1 = value_and_gradient(&p, &u, &mut gw, &mut g1);
        // Another plan's pass in between, then the recorded pass of `u` and its sweep.
        let _ = value_recorded(&p, &other, &mut gw);
        let v2 = value_recorded(&p, &u, &mut gw);
        gradient_of_recorded(&p, &mut gw, &mut g2);
        assert_eq!(v1, v2);
        assert_eq!(g1, g2);
        // And the value is the core rollout's.
        let v0 = p.value(&u, &mut p.workspace());
        assert!((v2 - v0).abs() <= 1e-10 * v0.abs().max(1.0), "{v2} vs {v0}");
    }
}

/// The documented rule for a component with right derivative `rise` and left derivative
/// `fall` (module doc of `lcv::mpc::gradient`), written out again here.
fn rule(rise: f64, fall: f64) -> f64 {
    if rise > 0.0 && rise >= -fall {
        rise
    } else if fall < 0.0 {
        fall
    } else {
        0.0
    }
}

/// One-sided differences of `J` in `u_k`: `(right, left)`, or `None` when the differences at
/// `h` and `h/4` disagree on either side (a second kink within `h = 1e-7`).
fn one_sided(p: &Problem, u: &[f64], k: usize, scale: f64) -> Option<(f64, f64)> {
    let mut ws = p.workspace();
    let j0 = p.value(u, &mut ws);
    let mut at = |d: f64| {
        let mut v = u.to_vec();
        v[k] += d;
        p.value(&v, &mut ws)
    };
    let h = 1e-7;
    let (r1, r4) = ((at(h) - j0) / h, (at(h / 4.0) - j0) / (h / 4.0));
    let (l1, l4) = ((j0 - at(-h)) / h, (j0 - at(-h / 4.0)) / (h / 4.0));
    ((r1 - r4).abs() <= 1e-6 * scale && (l1 - l4).abs() <= 1e-6 * scale).then_some((r4, l4))
}

/// The adjoint gradient of `u` and its scale (largest magnitude, at least 1e-12).
fn adjoint(p: &Problem, u: &[f64]) -> (Vec<f64>, f64) {
    let mut gw = GradWorkspace::new(p);
    let mut g = vec![0.0; u.len()];
    value_and_gradient(p, u, &mut gw, &mut g);
    let scale = g.iter().fold(0.0f64, |a, x| a.max(x.abs())).max(1e-12);
    (g, scale)
}

/// Asserts the rule on every component whose one-sided differences are clean; returns the
/// components checked and those among them where the two sides differ (genuine kinks).
fn assert_rule(p: &Problem, u: &[f64], what: &str) -> (usize, usize) {
    let (g, scale) = adjoint(p, u);
    let (mut checked, mut kinks) = (0, 0);
    for (k, gk) in g.iter().enumerate() {
        let Some((right, left)) = one_sided(p, u, k, scale) else { continue };
        checked += 1;
        if (right - left).abs() > 1e-4 * scale {
            kinks += 1;
        }
        let want = rule(right, left);
        assert!((gk - want).abs() <= 1e-5 * scale, "{what}, component {k}: adjoint {gk}, right {right}, left {left}, rule {want}");
    }
    (checked, kinks)
}

/// The speeds `r_1..` a plan of targets reaches as fast as the rate limits allow, as speed
/// changes (the last one 0).
fn plan_to(p: &Problem, targets: impl Fn(usize) -> f64) -> Vec<f64> {
    let b = &p.instance.model.belt;
    let t = p.n_vars();
    let mut r = p.instance.start.r;
    (0..t)
        .map(|k| {
            let u = if k + 1 == t { 0.0 } else { (targets(k) - r).clamp(b.u_min, b.u_max) };
            r = b.next_speed(r, u);
            u
        })
        .collect()
}

/// A ramp to `r_max` and a hold there (the case of issue 24): a fall of `u_k` moves every
/// later clamped speed, so the left derivative is the sum along the whole run; a rise does
/// nothing (right derivative 0). The component is the left derivative where slowing pays.
#[test]
fn a_run_of_steps_on_the_top_speed_gives_the_left_derivative_of_the_run() {
    let p = tiny(2.25, 1.0);
    let u = plan_to(&p, |_| 2.5);
    assert_eq!(u[0], 0.25);
    let (g, scale) = adjoint(&p, &u);
    let (right, left) = one_sided(&p, &u, 0, scale).expect("one kink at u_0");
    assert!(right.abs() <= 1e-9 * scale, "a rise is clamped: right derivative {right}");
    assert!(left < -0.1 * scale, "slowing down pays on this surge: left derivative {left}");
    assert_relative_eq!(g[0], left, max_relative = 1e-5);
    let (checked, kinks) = assert_rule(&p, &u, "run on r_max");
    assert!(checked >= u.len() - 1 && kinks >= 5, "{checked} checked, {kinks} kinks");
}

/// One step on `r_max`, then a slow-down: only `u_0`'s clamp binds.
#[test]
fn a_single_step_on_the_top_speed() {
    let p = tiny(2.25, 1.0);
    let mut u = plan_to(&p, |k| if k == 0 { 2.5 } else { 1.2 });
    u[0] = 0.25;
    let (checked, kinks) = assert_rule(&p, &u, "one step on r_max");
    assert!(checked >= u.len() - 1 && kinks >= 1, "{checked} checked, {kinks} kinks");
}

/// A fall to `r_min` and a hold there, then a rise: on the run a fall is clamped (left
/// derivative 0) and a rise moves every clamped speed.
#[test]
fn a_run_of_steps_on_the_slowest_speed() {
    for surge in [0.0, 1.0] {
        let p = tiny(0.75, surge);
        let u = plan_to(&p, |k| if k < 7 { 0.5 } else { 1.5 });
        let (g, scale) = adjoint(&p, &u);
        let (right, left) = one_sided(&p, &u, 0, scale).expect("one kink at u_0");
        assert!(left.abs() <= 1e-9 * scale, "a fall is clamped: left derivative {left}");
        assert_relative_eq!(g[0], rule(right, left), epsilon = 1e-5 * scale);
        let (checked, kinks) = assert_rule(&p, &u, "run on r_min");
        assert!(checked >= u.len() - 2 && kinks >= 3, "surge {surge}: {checked} checked, {kinks} kinks");
    }
}

/// A speed exactly on an integer inside the limits (`1.75 + 0.25 = 2`): the interpolation's
/// kink makes the two sides of `u_0` differ; the rule holds on each.
#[test]
fn an_integer_speed() {
    let p = tiny(1.75, 1.0);
    let mut u = plan_to(&p, |_| 1.9);
    u[0] = 0.25;
    u[1] = -0.1;
    assert_eq!(p.speeds(&u)[1], 2.0);
    let (_, scale) = adjoint(&p, &u);
    let (right, left) = one_sided(&p, &u, 0, scale).expect("one kink at u_0");
    assert!((right - left).abs() > 1e-4 * scale, "an integer speed is a kink: {right} vs {left}");
    assert_rule(&p, &u, "integer speed");
}

/// A load exactly at capacity: the gradient is the derivative of the side on which the
/// load is below capacity (the station picks everything).
#[test]
fn a_load_exactly_at_capacity_takes_the_picks_everything_side() {
    let mut p = tiny(1.3, 1.0);
    // Little gold on the belt at the start: the loads rise when the forecast surge arrives.
    p.instance.start.x[..16].fill(0.01);
    let u = plan_to(&p, |_| 1.3);
    let t = p.n_vars();
    let loads = |p: &Problem, u: &[f64]| -> Vec<f64> {
        let i = &p.instance;
        let tr = rollout_traced(&i.model, &i.start, u, p.inflow(), None, &mut p.workspace());
        tr.steps.iter().map(|s| s.load[0]).collect()
    };
    // With an unlimited station, find a step j >= 1 whose load is at least every earlier
    // one: capacity = load_j then leaves steps 0..j unchanged and puts step j on the kink.
    p.instance.model.belt.stations[0].capacity = 1e9;
    let l = loads(&p, &u);
    let j = (1..t).find(|&j| l[j] > 0.0 && l[..j].iter().all(|&a| a <= l[j])).expect("a rising load");
    p.instance.model.belt.stations[0].capacity = l[j];
    assert_eq!(loads(&p, &u)[j], p.instance.model.belt.stations[0].capacity);
    let k = j - 1;
    let (g, scale) = adjoint(&p, &u);
    let (right, left) = one_sided(&p, &u, k, scale).expect("one kink at u_k");
    assert!((right - left).abs() > 1e-4 * scale, "at capacity the sides differ: {right} vs {left}");
    let mut up = u.clone();
    up[k] += 1e-6;
    let below_on_the_right = loads(&p, &up)[j] < l[j];
    let want = if below_on_the_right { right } else { left };
    assert_relative_eq!(g[k], want, epsilon = 1e-5 * scale);
}

/// Random plans over the whole box (clamps bind often): every component whose one-sided
/// differences are clean obeys the rule, and many of them sit on kinks.
#[test]
fn random_plans_on_the_bounds_obey_the_rule() {
    let (mut checked, mut kinks, mut total) = (0, 0, 0);
    for (i, (name, term, metered)) in
        [("paper-2mat", false, false), ("paper-3mat", true, false), ("lab-2mat", false, false), ("paper-3mat", false, true)]
            .into_iter()
            .enumerate()
    {
        for seed in 0..2u64 {
            let p = random_problem(name, 700 + 10 * i as u64 + seed, term, metered);
            let b = &p.instance.model.belt;
            let mut s = Stream::new(seed, "grad-bounds-plan");
            // Targets held for a while, each the slowest, the top or a random speed: the plan
            // reaches them as fast as the rate limits allow and holds, so runs of steps
            // exactly on a bound form.
            let t = p.n_vars();
            let targets: Vec<f64> = (0..t / 8 + 1)
                .map(|_| match s.below(3) {
                    0 => b.r_min,
                    1 => b.r_max,
                    _ => b.r_min + (b.r_max - b.r_min) * s.uniform(),
                })
                .collect();
            let u = plan_to(&p, |k| targets[k / 8]);
            let (c, kk) = assert_rule(&p, &u, &format!("{name} seed {seed}"));
            checked += c;
            kinks += kk;
            total += u.len();
        }
    }
    assert!(checked as f64 >= 0.8 * total as f64 && kinks >= 20, "{checked} of {total} checked, {kinks} kinks");
}

/// The speed-space derivatives `dJ/dr_k` against central differences of `J` as a function of
/// the speeds (moving `r_k` alone changes `u_{k-1}` by `+h` and `u_k` by `-h`), on plans whose
/// speeds stay strictly inside their limits.
#[test]
fn speed_derivatives_match_central_differences_in_the_speeds() {
    for (i, (name, term, metered)) in
        [("paper-3mat", false, false), ("lab-2mat", true, false), ("paper-3mat", false, true)].into_iter().enumerate()
    {
        let p = random_problem(name, 900 + i as u64, term, metered);
        let b = &p.instance.model.belt;
        let t = p.n_vars();
        let mid = 0.5 * (b.r_min + b.r_max);
        let u = plan_to(&p, |k| mid + 0.3 * (b.r_max - b.r_min) * (0.2 * k as f64).sin());
        let mut gw = GradWorkspace::new(&p);
        let mut g = vec![0.0; t];
        value_and_gradient(&p, &u, &mut gw, &mut g);
        let dr = gw.speed_derivatives().to_vec();
        let scale = dr.iter().fold(0.0f64, |a, x| a.max(x.abs())).max(1e-12);
        let mut ws = p.workspace();
        let at = |k: usize, h: f64, ws: &mut lcv::model::Workspace| {
            let mut v = u.clone();
            v[k - 1] += h;
            v[k] -= h;
            p.value(&v, ws)
        };
        let mut checked = 0;
        for (k, dk) in dr.iter().enumerate().skip(1) {
            let h = 1e-6;
            let (a, c) =
                ((at(k, h, &mut ws) - at(k, -h, &mut ws)) / (2.0 * h), (at(k, h / 4.0, &mut ws) - at(k, -h / 4.0, &mut ws)) / (h / 2.0));
            if (a - c).abs() > 1e-7 * scale {
                continue; // a kink inside the stencil
            }
            checked += 1;
            assert!((dk - a).abs() <= 1e-6 * scale, "{name}, speed {k}: {dk} vs central difference {a}");
        }
        assert!(checked >= t * 9 / 10, "{name}: only {checked} of {t} checked");
    }
}
