//! Closed loop: determinism, the MPC against its constant twin on a designed surge, and
//! the three closed-loop effects of DESIGN.md section 5 (forecast, terminal value, kinks).

use std::time::Duration;

use lcv::control::{run, run_capturing, ControllerSpec, RunConfig, RunLog};
use lcv::formulation::{Forecast, Formulation, Terminal};
use lcv::instance::snapshot;
use lcv::mpc::{Budget, Problem};
use lcv::solvers::{build, Settings};

fn surge() -> Formulation {
    Formulation::from_toml_str(include_str!("data/designed-surge.toml"), "designed-surge").unwrap()
}

/// `f` with an iteration budget only (the formulation's default 200 iterations, no
/// effective time limit): a run never depends on the machine's speed.
fn untimed(f: &Formulation) -> Formulation {
    let mut f = f.clone();
    f.mpc.max_time_ms = Some(3_600_000.0);
    f
}

fn run_of(f: &Formulation, c: ControllerSpec, steps: usize, seed: u64) -> RunLog {
    run(&RunConfig::new(&untimed(f), c, steps, seed)).unwrap()
}

fn mpc() -> ControllerSpec {
    ControllerSpec::Mpc("lbfgs-adjoint".into())
}

#[test]
fn same_seed_same_numbers() {
    let f = Formulation::load("paper-2mat").unwrap();
    let a = run_of(&f, mpc(), 240, 9);
    let b = run_of(&f, mpc(), 240, 9);
    let c = run_of(&f, mpc(), 240, 10);
    let key =
        |l: &RunLog| l.steps.iter().map(|s| (s.speed_m_s, s.value, s.loads.clone(), s.picked.clone(), s.iterations)).collect::<Vec<_>>();
    assert_eq!(key(&a), key(&b));
    assert_ne!(key(&a), key(&c), "another seed must give another infeed");
}

#[test]
fn captured_solves_are_the_ones_the_loop_posed() {
    let f = Formulation::load("paper-2mat").unwrap();
    let cfg = RunConfig::new(&untimed(&f), mpc(), 60, 4);
    let (log, caps) = run_capturing(&cfg, &[10, 30, 500]).unwrap();
    // Capturing changes nothing (but the wall times), and steps past the run are skipped.
    let key = |l: &RunLog| l.steps.iter().map(|s| (s.speed_m_s, s.value, s.iterations)).collect::<Vec<_>>();
    assert_eq!(key(&log), key(&run(&cfg).unwrap()));
    assert_eq!(caps.iter().map(|c| c.step).collect::<Vec<_>>(), vec![10, 30]);
    let model = f.model();
    let mut solver = build("lbfgs-adjoint", &Settings::new()).unwrap();
    for c in &caps {
        // The start speed is the speed the plant ran at that step.
        assert!((model.speed_from_r(c.problem.instance.start.r) - log.steps[c.step].speed_m_s).abs() < 1e-12);
        // Re-solving from the captured start reproduces the loop's next speed.
        let rep = solver.solve(&c.problem, &c.start, &Budget { max_iterations: 200, max_time: Duration::from_secs(3600) });
        let next = model.belt.next_speed(c.problem.instance.start.r, rep.plan[0]);
        assert!((model.speed_from_r(next) - log.steps[c.step + 1].speed_m_s).abs() < 1e-12);
    }
}

#[test]
fn mpc_beats_its_constant_twin_on_a_designed_surge() {
    let f = surge();
    let steps = 900;
    let m = run_of(&f, mpc(), steps, 5);
    let r_avg = f.model().r_from_speed(m.average_speed_m_s());
    let twin = run_of(&f, ControllerSpec::Constant(r_avg), steps, 5);
    let hold = run_of(&f, ControllerSpec::Constant(f.initial_state().r), steps, 5);
    // The MPC must move the belt: slow for the surges of the valuable material.
    let (lo, hi) = m.steps.iter().fold((f64::INFINITY, 0.0f64), |(a, b), s| (a.min(s.speed_m_s), b.max(s.speed_m_s)));
    assert!(hi - lo > 0.2, "speed range {lo}..{hi}: the MPC did not act");
    assert!(m.profit_rate() > 1.3 * twin.profit_rate(), "MPC {} $/h vs twin {} $/h", m.profit_rate(), twin.profit_rate());
    assert!(m.profit_rate() > 1.3 * hold.profit_rate(), "MPC {} $/h vs hold {} $/h", m.profit_rate(), hold.profit_rate());
}

#[test]
fn forecast_choice_matters() {
    let steps = 720;
    let mut rates = Vec::new();
    for fc in [Forecast::Zero, Forecast::Mean, Forecast::Oracle] {
        let mut f = Formulation::load("paper-3mat").unwrap();
        f.mpc.forecast = fc;
        rates.push(run_of(&f, mpc(), steps, f.seed).profit_rate());
    }
    let (zero, mean, oracle) = (rates[0], rates[1], rates[2]);
    // Planning for an empty hopper runs the belt slowly and loses much of the value; the
    // true future does better than the mean (measured 58 / 107 / 116 $/h).
    assert!(zero < 0.8 * mean, "zero {zero} vs mean {mean}");
    assert!(oracle > 1.02 * mean, "oracle {oracle} vs mean {mean}");
}

/// Mean planned speed over the last `k` steps of the plan.
fn tail_speed(p: &Problem, plan: &[f64], k: usize) -> f64 {
    let r = p.speeds(plan);
    r[r.len() - k..].iter().sum::<f64>() / k as f64
}

#[test]
fn terminal_value_removes_the_end_of_horizon_ramp() {
    // On the designed surge the plan slows for the surge, then, without a terminal value,
    // speeds up towards the horizon's end (what is left on the belt counts for nothing);
    // the `expected` terminal value removes most of that ramp (measured: mean speed of the
    // last 15 steps 1.53 against 1.44 volumes per step).
    let budget = Budget { max_iterations: 300, max_time: Duration::from_secs(5) };
    let (mut without, mut with) = (0.0, 0.0);
    for at in [100, 250, 560] {
        let mut f = surge();
        for (term, acc) in [(Terminal::None, &mut without), (Terminal::Expected, &mut with)] {
            f.mpc.terminal = term;
            let p = Problem::new(snapshot(&f, at, 0.25, 3, Forecast::Mean).unwrap());
            let mut s = build("lbfgs-adjoint", &Settings::new()).unwrap();
            let rep = s.solve(&p, &vec![0.0; p.n_vars()], &budget);
            *acc += tail_speed(&p, &rep.plan, 15) / 3.0;
        }
    }
    assert!(with < without - 0.05, "the terminal value must slow the end of the plan ({with} vs {without})");
}

#[test]
fn restarts_get_out_of_capacity_kinks() {
    // Solves along a closed loop of paper-2mat; restarts from nearby plans must find a
    // strictly better plan on some of them (the gradient method alone holds at a kink).
    let budget = Budget { max_iterations: 200, max_time: Duration::from_secs(5) };
    let f = Formulation::load("paper-2mat").unwrap();
    let mut plain = build("lbfgs-adjoint", &Settings::new()).unwrap();
    let mut s = Settings::new();
    s.insert("restarts".into(), serde_json::json!(2));
    let mut restarted = build("lbfgs-adjoint", &s).unwrap();
    let (mut better, mut worse) = (0, 0);
    for at in (60..1200).step_by(60) {
        let p = Problem::new(snapshot(&f, at, 0.3, 2, Forecast::Mean).unwrap());
        let start = vec![0.0; p.n_vars()];
        let a = plain.solve(&p, &start, &budget).value;
        let b = restarted.solve(&p, &start, &budget).value;
        if b > a + 1e-6 * a.abs() {
            better += 1;
        }
        if b < a - 1e-9 * a.abs() {
            worse += 1;
        }
    }
    assert_eq!(worse, 0, "restarts keep the best plan");
    assert!(better >= 2, "restarts improved only {better} of 19 solves");
}
