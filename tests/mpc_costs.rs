//! Operating costs (energy, wear) in the single-belt MPC objective: their value computed by
//! hand on a tiny empty belt, the adjoint gradient with them on against central
//! differences, off by default, checked fields, and their effect on a solve.

use lcv::formulation::{Forecast, Formulation};
use lcv::instance::snapshot;
use lcv::mpc::build::MpcSetup;
use lcv::mpc::gradient::{value_and_gradient, value_recorded, GradWorkspace};
use lcv::mpc::{Budget, OperatingCosts, Problem};
use lcv::rng::Stream;

/// A 10 m belt in `volumes` volumes stepped every `step_s` s, fed nothing, horizon 3 steps,
/// initial speed 0.5 m/s, with `extra` appended (a `[costs]` section).
fn tiny(volumes: usize, step_s: f64, energy: &str, extra: &str) -> Formulation {
    Formulation::from_toml_str(&tiny_text(volumes, step_s, energy, extra), "tiny").unwrap()
}

fn tiny_text(volumes: usize, step_s: f64, energy: &str, extra: &str) -> String {
    format!(
        r#"
name = "tiny"
[belt]
length_m = 10.0
volumes = {volumes}
step_s = {step_s}
speed_min_m_s = 0.2
speed_max_m_s = 1.0
speed_initial_m_s = 0.5
accel_max_m_s2 = 0.2
{energy}
[[materials]]
name = "a"
price = 1.0
infeed_per_m = 0.0
[[stations]]
material = "a"
start_m = 5.0
end_m = 6.0
capacity_per_min = 30.0
[infeed]
[mpc]
horizon_steps = 3
{extra}
"#
    )
}

const ENERGY: &str = "energy = { kw_idle = 2.0, kw_per_m_s = 3.0, kw_per_m_s2 = 4.0 }";
const COSTS: &str = "[costs]\nelectricity_per_kwh = 0.1\nwear_per_m_s2 = 2.0";

fn problem_of(f: &Formulation) -> Problem {
    let setup = MpcSetup::from_formulation(f, 100).unwrap();
    setup.problem("tiny", f.initial_state().r)
}

#[test]
fn the_costs_of_a_plan_on_an_empty_belt_by_hand() {
    // Speeds 0.5, 0.6, 0.55 m/s (the last change reaches no step): drive power 2 + 3 v +
    // 4 v^2 = 4.5, 5.24, 4.86 kW, 14.6 kW-steps in all; wear 2 x (0.1^2 + 0.05^2) = 0.025 $.
    // Nothing is on the belt or enters it, so the value is minus the costs.
    // 1 m volumes, 1 s steps: r is in m/s; energy 0.1 $/kWh x 14.6 kW x 1 s / 3600.
    let f = tiny(10, 1.0, ENERGY, COSTS);
    let p = problem_of(&f);
    let v = p.value(&[0.1, -0.05, 0.3], &mut p.workspace());
    let want = -(0.1 * 14.6 / 3600.0 + 0.025);
    assert!((v - want).abs() < 1e-15, "{v} vs {want}");
    // 0.5 m volumes and 2 s steps: r = v dt / dx = 4 v, so the same speeds take changes of
    // 0.4 and -0.2 volumes per step; each step now lasts 2 s.
    let f = tiny(20, 2.0, ENERGY, COSTS);
    let p = problem_of(&f);
    assert!((p.instance.start.r - 2.0).abs() < 1e-15);
    let v = p.value(&[0.4, -0.2, 0.0], &mut p.workspace());
    let want = -(0.1 * 14.6 * 2.0 / 3600.0 + 0.025);
    assert!((v - want).abs() < 1e-15, "{v} vs {want}");
    // The recording forward pass of the gradient gives the same value.
    let mut gw = GradWorkspace::new(&p);
    let vr = value_recorded(&p, &[0.4, -0.2, 0.0], &mut gw);
    assert!((vr - want).abs() < 1e-15, "{vr} vs {want}");
    // And the derivative in u_0 by hand: raising u_0 raises v_1 and v_2 alike, by dv =
    // 0.25 m/s per volume per step; the power rises by (3 + 8 v) dv kW at each of the two
    // steps, the wear of the first change by 2 x 2 (v_1 - v_0) dv, the second is the same.
    let mut g = vec![0.0; 3];
    value_and_gradient(&p, &[0.4, -0.2, 0.0], &mut gw, &mut g);
    let dv = 0.25;
    let want_g0 = -dv * (0.1 * ((3.0 + 8.0 * 0.6) + (3.0 + 8.0 * 0.55)) * 2.0 / 3600.0 + 4.0 * 0.1);
    assert!((g[0] - want_g0).abs() < 1e-14, "{} vs {want_g0}", g[0]);
    assert_eq!(g[2], 0.0, "the last change reaches nothing");
}

#[test]
fn the_costs_are_off_by_default() {
    assert!(tiny(10, 1.0, "", "").costs.is_none());
    assert!(OperatingCosts::from_formulation(&tiny(10, 1.0, "", "")).is_none());
    // A price without a drive power, or a drive power without a price, costs nothing.
    assert!(OperatingCosts::from_formulation(&tiny(10, 1.0, "", "[costs]\nelectricity_per_kwh = 0.1")).is_none());
    assert!(OperatingCosts::from_formulation(&tiny(10, 1.0, ENERGY, "")).is_none());
    for name in ["paper-3mat", "paper-2mat", "paper-4mat", "lab-2mat", "mrf-line", "paper-2mat-metered"] {
        let f = Formulation::load(name).unwrap();
        assert!(problem_of(&f).costs().is_none(), "{name}");
    }
}

#[test]
fn the_cost_fields_are_checked_naming_the_field() {
    let field = |energy: &str, extra: &str| match Formulation::from_toml_str(&tiny_text(10, 1.0, energy, extra), "t") {
        Err(lcv::Error::Invalid { field, .. }) => field,
        other => panic!("expected an invalid field, got {other:?}"),
    };
    assert_eq!(field("", "\n[costs]\nelectricity_per_kwh = -1.0\n"), "costs.electricity_per_kwh");
    assert_eq!(field("", "\n[costs]\nwear_per_m_s2 = nan\n"), "costs.wear_per_m_s2");
    assert_eq!(field("energy = { kw_idle = -1.0 }", ""), "belt.energy.kw_idle");
    assert_eq!(field("energy = { kw_per_m_s2 = 1e9 }", ""), "belt.energy.kw_per_m_s2");
}

/// A paper-3mat instance with energy and wear costs large enough to matter.
fn costly() -> Problem {
    let f = Formulation::load("paper-3mat").unwrap();
    let mut p = Problem::new(snapshot(&f, 200, f.initial_speed_m_s(), 3, Forecast::Mean).unwrap());
    let m = &p.instance.model;
    p.set_costs(OperatingCosts::new(5.0, [1.0, 20.0, 30.0], 50.0, m.dx_m, m.dt_s));
    p
}

#[test]
fn the_gradient_with_costs_matches_central_differences() {
    let p = costly();
    let b = p.instance.model.belt.clone();
    let t = p.n_vars();
    let mut rng = Stream::new(11, "costs-grad");
    let mut gw = GradWorkspace::new(&p);
    let mut g = vec![0.0; t];
    let mut ws = p.workspace();
    for trial in 0..3 {
        // Small changes around zero: the speeds stay inside their limits.
        let u: Vec<f64> = (0..t).map(|_| 0.2 * (b.u_min + (b.u_max - b.u_min) * rng.uniform())).collect();
        let v = value_and_gradient(&p, &u, &mut gw, &mut g);
        let v0 = p.value(&u, &mut ws);
        assert!((v - v0).abs() <= 1e-12 * v0.abs().max(1.0), "trial {trial}: {v} vs {v0}");
        let h = 1e-7;
        let mut worst: f64 = 0.0;
        let scale = g.iter().fold(0.0f64, |a, x| a.max(x.abs()));
        for k in 0..t {
            let mut up = u.clone();
            up[k] += h;
            let mut dn = u.clone();
            dn[k] -= h;
            let fd = (p.value(&up, &mut ws) - p.value(&dn, &mut ws)) / (2.0 * h);
            worst = worst.max((fd - g[k]).abs());
        }
        assert!(worst <= 1e-5 * scale, "trial {trial}: worst error {worst:e} against |g| {scale:e}");
    }
    // The costs are a visible part of the gradient: without them it is another vector.
    let mut plain = p.clone();
    plain.set_costs(None);
    let u = vec![0.0; t];
    let mut g0 = vec![0.0; t];
    value_and_gradient(&plain, &u, &mut GradWorkspace::new(&plain), &mut g0);
    value_and_gradient(&p, &u, &mut gw, &mut g);
    let diff = g.iter().zip(&g0).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(diff > 1e-3 * g0.iter().fold(0.0f64, |a, x| a.max(x.abs())), "costs change the gradient: {diff:e}");
}

#[test]
fn costly_energy_slows_the_planned_belt() {
    let p = costly();
    let mut plain = p.clone();
    plain.set_costs(None);
    let budget = Budget { max_iterations: 100, max_time: std::time::Duration::from_secs(600) };
    let start = vec![0.0; p.n_vars()];
    let mean_speed = |q: &Problem| {
        let rep = lcv::solvers::build("lbfgs-adjoint", &Default::default()).unwrap().solve(q, &start, &budget);
        let r = q.speeds(&rep.plan);
        r.iter().sum::<f64>() / r.len() as f64
    };
    let (with, without) = (mean_speed(&p), mean_speed(&plain));
    assert!(with < without - 0.01, "with costs {with} vs without {without} (volumes per step)");
}

#[test]
fn a_closed_loop_pays_its_operating_costs() {
    // The MPC on the empty tiny belt (10 m in 10 volumes, steps of 1 s), which earns
    // nothing: with costs on, the run's total is minus what it paid, step by step from the
    // speeds it logged: price x (2 + 3 v + 4 v^2) kW x 1 s / 3600, plus 2 $ per (m/s)^2 of
    // each change from the step before. Off, it pays nothing.
    use lcv::control::{run, ControllerSpec, RunConfig};
    let on = tiny(10, 1.0, ENERGY, COSTS);
    let off = tiny(10, 1.0, "", "");
    let mpc = || ControllerSpec::Mpc("lbfgs-adjoint".into());
    let log_on = run(&RunConfig::new(&on, mpc(), 12, 3)).unwrap();
    let log_off = run(&RunConfig::new(&off, mpc(), 12, 3)).unwrap();
    let speeds: Vec<f64> = log_on.steps.iter().map(|s| s.speed_m_s).collect();
    assert!(speeds.windows(2).any(|w| w[1] != w[0]), "the belt changes speed, so some step pays wear: {speeds:?}");
    let mut paid = 0.0;
    for (k, v) in speeds.iter().enumerate() {
        paid += 0.1 * (2.0 + 3.0 * v + 4.0 * v * v) / 3600.0;
        if k > 0 {
            paid += 2.0 * (v - speeds[k - 1]).powi(2);
        }
    }
    assert!(log_on.steps.iter().all(|s| s.value == 0.0), "the empty belt sorts nothing");
    approx::assert_relative_eq!(log_on.total_value(), -paid, max_relative = 1e-9);
    approx::assert_relative_eq!(log_on.profit_rate(), -paid / (12.0 / 3600.0), max_relative = 1e-9);
    assert_eq!(log_off.total_value(), 0.0);
    assert!(log_off.steps.iter().all(|s| s.operating_cost == 0.0));
}
