//! Formulation variants: move blocking (the blocked gradient against differences of the
//! blocked value, one-step blocks against the unblocked solver, block-constant plans) and
//! `[mpc]` overrides of a closed-loop suite's controller (against a formulation edited by
//! hand, and the errors naming the field).

use std::time::Duration;

use approx::assert_relative_eq;
use lcv::formulation::{Forecast, Formulation};
use lcv::harness::closed_loop::control_runner;
use lcv::harness::suite::ControllerSpec;
use lcv::harness::{ClosedLoopJob, Suite};
use lcv::instance::snapshot;
use lcv::mpc::blocking::MoveBlocks;
use lcv::mpc::gradient::{value_and_gradient, GradWorkspace};
use lcv::mpc::{Budget, Problem};
use lcv::solvers::{build, Settings};

fn problem(seed: u64) -> Problem {
    let f = Formulation::load("paper-2mat").unwrap();
    Problem::new(snapshot(&f, 200 + 37 * seed as usize, 0.3, seed, Forecast::Oracle).unwrap())
}

fn budget(iterations: usize) -> Budget {
    Budget { max_iterations: iterations, max_time: Duration::from_secs(3600) }
}

fn settings(json: serde_json::Value) -> Settings {
    json.as_object().unwrap().clone()
}

#[test]
fn the_blocked_gradient_is_the_derivative_of_the_blocked_value() {
    let p = problem(1);
    let t = p.n_vars();
    let blocks = MoveBlocks::new(&[1, 1, 2, 4, 8, 16], t);
    let b = &p.instance.model.belt;
    // A smooth point: small changes that keep the speed inside its limits.
    let v: Vec<f64> = (0..blocks.len()).map(|j| 0.05 * b.u_max * ((j as f64 * 1.7).sin())).collect();
    let (mut u, mut g, mut gv) = (vec![0.0; t], vec![0.0; t], vec![0.0; blocks.len()]);
    let mut gw = GradWorkspace::new(&p);
    blocks.expand(&v, &mut u);
    value_and_gradient(&p, &u, &mut gw, &mut g);
    blocks.reduce(&g, &mut gv);
    let mut ws = p.workspace();
    let mut value_at = |v: &[f64]| {
        let mut u = vec![0.0; t];
        blocks.expand(v, &mut u);
        p.value(&u, &mut ws)
    };
    let scale = gv.iter().fold(0.0f64, |a, x| a.max(x.abs()));
    assert!(scale > 0.0);
    for j in 0..blocks.len() {
        let h = 1e-6;
        let (mut up, mut dn) = (v.clone(), v.clone());
        up[j] += h;
        dn[j] -= h;
        let cd = (value_at(&up) - value_at(&dn)) / (2.0 * h);
        assert_relative_eq!(gv[j], cd, epsilon = 1e-5 * scale);
    }
}

#[test]
fn one_step_blocks_are_the_unblocked_solver_and_blocked_plans_are_held_per_block() {
    for seed in 1..4 {
        let p = problem(seed);
        let t = p.n_vars();
        let start = vec![0.0; t];
        let plain = build("lbfgsb", &Settings::new()).unwrap().solve(&p, &start, &budget(60));
        let ones = build("lbfgsb", &settings(serde_json::json!({"move_blocks": vec![1; t]}))).unwrap().solve(&p, &start, &budget(60));
        assert_eq!(plain.plan, ones.plan, "seed {seed}");
        let lengths = [1, 1, 2, 4, 8, 16];
        let blocked = build("lbfgsb", &settings(serde_json::json!({"move_blocks": lengths}))).unwrap().solve(&p, &start, &budget(60));
        let blocks = MoveBlocks::new(&lengths, t);
        for j in 0..blocks.len() {
            // `u_{T-1}` reaches no step value: the report sets it to 0.
            let r = blocks.steps(j).start..blocks.steps(j).end.min(t - 1);
            assert!(blocked.plan[r.clone()].iter().all(|u| *u == blocked.plan[r.start]), "seed {seed} block {j}");
        }
        // The hold plan is block-constant, so the blocked solve does at least as well.
        let mut ws = p.workspace();
        assert!(blocked.value >= p.value(&start, &mut ws) - 1e-9, "seed {seed}");
        assert!(blocked.plan.iter().all(|u| *u >= p.lower() && *u <= p.upper()));
    }
}

#[test]
fn mpc_overrides_replace_keys_and_name_bad_fields() {
    let f = Formulation::load("paper-2mat").unwrap();
    let table = |s: &str| -> toml::Table { toml::from_str(s).unwrap() };
    let g = f.with_mpc_overrides(&table("horizon_steps = 20\nforecast = \"persistence\"")).unwrap();
    assert_eq!((g.horizon(), g.mpc.forecast), (20, Forecast::Persistence));
    assert_eq!((g.belt.clone(), g.mpc.terminal), (f.belt.clone(), f.mpc.terminal));
    // Overriding a key with its own value changes nothing.
    let same = f.with_mpc_overrides(&table(&format!("forecast = \"{}\"", "mean"))).unwrap();
    assert_eq!(same, f);
    let err = |s: &str| f.with_mpc_overrides(&table(s)).unwrap_err().to_string();
    assert!(err("horizon_steps = 0").starts_with("mpc.horizon_steps"), "{}", err("horizon_steps = 0"));
    assert!(err("nope = 1").contains("mpc") && err("nope = 1").contains("nope"));
    assert!(err("move_blocks = [2, 0]").starts_with("mpc.move_blocks[1]"));
    // A solver without move blocking is refused by the controller, naming the field.
    let blocked = f.with_mpc_overrides(&table("move_blocks = [1, 2, 4]")).unwrap();
    let settings = lcv::control::ControllerSettings::default();
    let e = lcv::control::MpcController::from_name(&blocked, "lbfgs-adjoint", &Settings::new(), &settings).err().unwrap();
    assert!(e.to_string().starts_with("mpc.move_blocks"), "{e}");
    assert!(lcv::control::MpcController::from_name(&blocked, "lbfgsb", &Settings::new(), &settings).is_ok());
}

#[test]
fn a_controller_override_runs_what_the_edited_formulation_runs() {
    let f = Formulation::load("paper-2mat").unwrap();
    let over: toml::Table = toml::from_str("horizon_steps = 30\nforecast = \"persistence\"").unwrap();
    let spec = |mpc: Option<toml::Table>| ControllerSpec {
        name: "mpc".into(),
        solver: Some("lbfgs-adjoint".into()),
        label: None,
        settings: Settings::new(),
        mpc,
        observer: None,
    };
    let mut edited = f.clone();
    edited.mpc.horizon_steps = Some(30);
    edited.mpc.forecast = Forecast::Persistence;
    let job = |f: &Formulation, c: &ControllerSpec| {
        control_runner(&ClosedLoopJob { formulation: f, controller: c, seed: 3, steps: 120, budget: budget(40) }).unwrap()
    };
    let speeds = |l: &lcv::control::RunLog| l.steps.iter().map(|s| (s.speed_m_s, s.value)).collect::<Vec<_>>();
    let by_override = job(&f, &spec(Some(over)));
    let by_hand = job(&edited, &spec(None));
    let plain = job(&f, &spec(None));
    assert_eq!(speeds(&by_override), speeds(&by_hand));
    assert_ne!(speeds(&by_override), speeds(&plain), "the override must change the plans");
}

#[test]
fn an_mpc_on_the_true_state_and_infeed_is_the_oracle_mpc() {
    let f = Formulation::load("paper-2mat").unwrap();
    let spec = |name: &str, mpc: Option<&str>, observer: Option<&str>| ControllerSpec {
        name: name.into(),
        solver: Some("lbfgs-adjoint".into()),
        label: None,
        settings: Settings::new(),
        mpc: mpc.map(|t| toml::from_str(t).unwrap()),
        observer: observer.map(String::from),
    };
    let job = |c: &ControllerSpec| {
        control_runner(&ClosedLoopJob { formulation: &f, controller: c, seed: 3, steps: 120, budget: budget(40) }).unwrap()
    };
    let speeds = |l: &lcv::control::RunLog| l.steps.iter().map(|s| (s.speed_m_s, s.value)).collect::<Vec<_>>();
    let oracle = job(&spec("oracle-mpc", None, None));
    let by_parts = job(&spec("mpc", Some("forecast = \"oracle\""), Some("truth")));
    assert_eq!(speeds(&by_parts), speeds(&oracle));
    // The true state alone (the mean forecast) is neither the oracle nor the camera's MPC.
    let state_only = job(&spec("mpc", None, Some("truth")));
    let camera = job(&spec("mpc", None, None));
    assert_eq!(speeds(&job(&spec("mpc", None, Some("camera")))), speeds(&camera));
    assert_ne!(speeds(&state_only), speeds(&oracle));
    assert_ne!(speeds(&state_only), speeds(&camera));
}

#[test]
fn suites_name_a_bad_override() {
    let suite = |ctl: &str| {
        let text = format!(
            "name = \"s\"\nkind = \"closed-loop\"\ntime_limit_s = 1.0\n[closed_loop]\nformulations = [\"paper-2mat\"]\nhours = 0.01\n[[closed_loop.controllers]]\n{ctl}\n"
        );
        Suite::from_toml_str(&text, "s.toml").and_then(|s| s.closed_loop_formulations().map(|_| s))
    };
    let e = suite("name = \"local\"\nmpc = { horizon_steps = 10 }").err().unwrap().to_string();
    assert!(e.starts_with("closed_loop.controllers[0].mpc"), "{e}");
    let e = suite("name = \"mpc\"\nsolver = \"lbfgs-adjoint\"\nmpc = { move_blocks = [1, 2] }").err().unwrap().to_string();
    assert!(e.starts_with("closed_loop.controllers[0].mpc.move_blocks"), "{e}");
    let e = suite("name = \"mpc\"\nmpc = { horizon_steps = 0 }").err().unwrap().to_string();
    assert!(e.starts_with("closed_loop.controllers[0].mpc.horizon_steps"), "{e}");
    assert!(suite("name = \"mpc\"\nsolver = \"lbfgsb\"\nmpc = { move_blocks = [1, 2], forecast = \"oracle\" }").is_ok());
    let e = suite("name = \"mpc\"\nobserver = \"eyes\"").err().unwrap().to_string();
    assert!(e.starts_with("closed_loop.controllers[0].observer") && e.contains("truth"), "{e}");
    let e = suite("name = \"oracle-mpc\"\nobserver = \"camera\"").err().unwrap().to_string();
    assert!(e.starts_with("closed_loop.controllers[0].observer"), "{e}");
    assert!(suite("name = \"mpc\"\nobserver = \"truth\"").is_ok());
}
