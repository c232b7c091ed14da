//! Budgets the solvers honour: the budget meter on an injected clock (no wall-clock
//! timing anywhere), the typed statuses and their edge strings, zero-time and iteration
//! budgets on every solver, and the range checks of every solver's settings.

use std::cell::Cell;
use std::time::Duration;

use lcv::formulation::{Forecast, Formulation};
use lcv::instance::{snapshot, Instance};
use lcv::mpc::status::STATUS_KINDS;
use lcv::mpc::{Budget, Problem, Status, StatusKind};
use lcv::solvers::budget::{Limit, Meter, StallTest};
use lcv::solvers::{build, QuasiNewton, Settings, SOLVERS};

fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

fn instance() -> Instance {
    let f = Formulation::load("paper-3mat").unwrap();
    snapshot(&f, 600, 0.3, 2, Forecast::Mean).unwrap()
}

fn settings(json: &str) -> Settings {
    serde_json::from_str(json).unwrap()
}

/// A plan every solver must return: the horizon's length, finite, inside the rate limits,
/// scored at its true value.
fn assert_valid(inst: &Instance, p: &Problem, rep: &lcv::mpc::SolveReport, who: &str) {
    inst.check_plan(&rep.plan).unwrap_or_else(|e| panic!("{who}: {e}"));
    assert!(rep.plan.iter().all(|v| v.is_finite()), "{who}: a non-finite change");
    let v = p.value(&rep.plan, &mut p.workspace());
    assert!(v.is_finite() && v == rep.value, "{who}: reported {} but scores {v}", rep.value);
}

#[test]
fn meter_counts_iterations_up_to_the_budget_without_reading_the_clock_past_it() {
    let reads = Cell::new(0usize);
    let clock = || {
        reads.set(reads.get() + 1);
        Duration::ZERO
    };
    let mut m = Meter::with_clock(&Budget { max_iterations: 3, max_time: ms(5) }, clock);
    for k in 1..=3 {
        assert_eq!(m.next_iteration(), Ok(()));
        assert_eq!(m.iterations(), k);
        assert_eq!(m.iterations_left(), 3 - k);
    }
    assert_eq!(reads.get(), 3, "one clock read per iteration started");
    assert_eq!(m.next_iteration(), Err(Limit::Iterations));
    assert_eq!(m.next_iteration(), Err(Limit::Iterations));
    assert_eq!(m.iterations(), 3, "a refused iteration is not counted");
    assert_eq!(reads.get(), 3, "the iteration limit is decided without the clock");
}

#[test]
fn meter_deadline_on_an_injected_clock() {
    let now = Cell::new(Duration::ZERO);
    let budget = Budget { max_iterations: 100, max_time: ms(5) };
    let mut m = Meter::with_clock(&budget, || now.get());
    assert_eq!(m.time_left(), ms(5));
    assert!(!m.out_of_time());
    now.set(Duration::from_micros(4999));
    assert_eq!(m.check_time(), Ok(()));
    assert_eq!(m.next_iteration(), Ok(()));
    assert_eq!(m.time_left(), Duration::from_micros(1));
    assert_eq!(m.remaining(7), Budget { max_iterations: 7, max_time: Duration::from_micros(1) });
    // The deadline itself has passed (>=), and the time left saturates at zero.
    now.set(ms(5));
    assert!(m.out_of_time());
    assert_eq!(m.check_time(), Err(Limit::Time));
    assert_eq!(m.next_iteration(), Err(Limit::Time));
    assert_eq!(m.iterations(), 1);
    now.set(ms(60));
    assert_eq!(m.time_left(), Duration::ZERO);
    assert_eq!(m.remaining(7).max_time, Duration::ZERO);
    // A zero budget is out of time from the start.
    let z = Meter::with_clock(&Budget { max_iterations: 100, max_time: Duration::ZERO }, || Duration::ZERO);
    assert!(z.out_of_time());
    assert_eq!(Status::from(Limit::Time), Status::TimeLimit);
    assert_eq!(Status::from(Limit::Iterations), Status::IterationLimit);
}

/// The stall test by hand: window 2, tolerance 0.01 relative to `max(1, |f|)`.
#[test]
fn stall_test_compares_with_the_value_a_window_ago() {
    let mut s = StallTest::new(2, 0.01);
    // f after iterations 1, 2, 3, 4: 10, 9, 8.5 (1.5 below f(1) = 10: not stalled),
    // 8.45 (0.55 below f(2) = 9 > 0.0845: not stalled), 8.44 (0.06 below f(3) = 8.5, under
    // 0.01 * 8.44 = 0.0844: stalled).
    assert!(!s.stalled(1, 10.0));
    assert!(!s.stalled(2, 9.0));
    assert!(!s.stalled(3, 8.5));
    assert!(!s.stalled(4, 8.45));
    assert!(s.stalled(5, 8.44));
    // Reset: the ring starts over, nothing stalls before the window is full.
    s.reset(2, 0.01);
    assert!(!s.stalled(1, 1.0));
    assert!(!s.stalled(2, 1.0));
    assert!(s.stalled(3, 1.0));
    // Window 0: off.
    let mut off = StallTest::new(0, 1e9);
    assert!((1..10).all(|it| !off.stalled(it, 1.0)));
}

#[test]
fn statuses_round_trip_through_their_edge_strings() {
    let cases = [
        (Status::Converged, "converged"),
        (Status::Stalled, "stalled"),
        (Status::IterationLimit, "iteration-limit"),
        (Status::TimeLimit, "time-limit"),
        (Status::NumericalFailure("clarabel: MaxIterations".into()), "numerical-failure: clarabel: MaxIterations"),
        (Status::InvalidInput("start plan of 3 entries".into()), "invalid-input: start plan of 3 entries"),
        (Status::Rejected("plan outside the rate limits".into()), "rejected: plan outside the rate limits"),
    ];
    for (st, text) in &cases {
        assert_eq!(st.to_string(), *text);
        assert_eq!(text.parse::<Status>().unwrap(), *st, "{text}");
        assert_eq!(st.kind().as_str().parse::<StatusKind>().unwrap(), st.kind());
        assert_eq!(serde_json::to_value(st).unwrap(), serde_json::Value::String(text.to_string()));
    }
    let good = [Status::Converged, Status::Stalled, Status::IterationLimit, Status::TimeLimit];
    assert!(good.iter().all(|s| s.is_ok() && s.detail().is_empty()));
    assert!(cases[4..].iter().all(|(s, _)| !s.is_ok()));
    // The detail column holds the reason on one line.
    assert_eq!(Status::NumericalFailure("a\nb".into()).detail(), "a b");
    // Every kind reads back from its string; the older kinds read as kinds only.
    for k in STATUS_KINDS {
        assert_eq!(k.as_str().parse::<StatusKind>().unwrap(), k);
    }
    assert_eq!("budget-reached".parse::<StatusKind>().unwrap(), StatusKind::BudgetReached);
    assert!(StatusKind::BudgetReached.is_ok());
    assert!(!"failed".parse::<StatusKind>().unwrap().is_ok());
    assert!("budget-reached".parse::<Status>().is_err());
    assert!("converged: but why".parse::<Status>().is_err());
    let e = "finished".parse::<StatusKind>().unwrap_err().to_string();
    assert!(e.contains("status") && e.contains("finished"), "{e}");
}

/// With no time at all, every solver returns at once with a valid plan; the iterative
/// ones say `TimeLimit`.
#[test]
fn a_zero_time_budget_gives_time_limit_and_a_valid_plan() {
    let inst = instance();
    let p = Problem::new(inst.clone());
    let hold = vec![0.0; p.n_vars()];
    let v_hold = p.value(&hold, &mut p.workspace());
    let budget = Budget { max_iterations: 200, max_time: Duration::ZERO };
    // `external` needs a command; its timeout is tested in tests/external_solver.rs.
    for (name, _) in SOLVERS.iter().filter(|(n, _)| *n != "external") {
        let mut s = build(name, &Settings::new()).unwrap();
        let rep = s.solve(&p, &hold, &budget);
        assert_valid(&inst, &p, &rep, name);
        match *name {
            "constant" | "local" => assert_eq!(rep.status, Status::Converged, "{name}"),
            // Clarabel gets at least a millisecond and may solve a small LP in it.
            "relaxation" => assert!(matches!(rep.status, Status::TimeLimit | Status::Converged), "{name}: {:?}", rep.status),
            _ => assert_eq!(rep.status, Status::TimeLimit, "{name}"),
        }
        match *name {
            // No iteration: the start plan itself.
            "bfgs-fd" | "lbfgsb" | "scp-qp" | "scp-socp" | "scp-risk" => {
                assert_eq!(rep.iterations, 0, "{name}");
            }
            _ => {}
        }
        if *name == "bfgs-fd" || *name == "lbfgsb" {
            assert_eq!(rep.value, v_hold, "{name}: the start plan comes back");
        }
    }
    // Multi-start: the extra starts are skipped, and the status says why.
    let mut ms = build("lbfgs-adjoint", &settings(r#"{"starts": 3}"#)).unwrap();
    let rep = ms.solve(&p, &hold, &budget);
    assert_eq!(rep.status, Status::TimeLimit);
    assert_valid(&inst, &p, &rep, "lbfgs-adjoint starts 3");
}

/// The iteration budget ends a solve with `IterationLimit` after exactly that many
/// iterations (none of these solves converges in 3).
#[test]
fn an_iteration_budget_gives_iteration_limit_after_exactly_that_many() {
    let inst = instance();
    let p = Problem::new(inst.clone());
    let hold = vec![0.0; p.n_vars()];
    let v_hold = p.value(&hold, &mut p.workspace());
    for name in ["bfgs-fd", "bfgs-adjoint", "lbfgs-adjoint", "panoc"] {
        for k in [1usize, 3] {
            let budget = Budget { max_iterations: k, max_time: Duration::from_secs(600) };
            let rep = build(name, &Settings::new()).unwrap().solve(&p, &hold, &budget);
            assert_eq!(rep.status, Status::IterationLimit, "{name} at {k}");
            assert_eq!(rep.iterations, k, "{name} at {k}");
            assert_valid(&inst, &p, &rep, name);
            if name != "panoc" {
                // The quasi-Newton solvers only accept improving steps.
                assert!(rep.value >= v_hold, "{name} at {k}: {} below the hold plan's {v_hold}", rep.value);
            }
        }
    }
    // With restarts the budget is shared: 3 in all, not 3 per restart.
    let budget = Budget { max_iterations: 3, max_time: Duration::from_secs(600) };
    let rep = build("lbfgs-adjoint", &settings(r#"{"restarts": 4}"#)).unwrap().solve(&p, &hold, &budget);
    assert_eq!((rep.status, rep.iterations), (Status::IterationLimit, 3));
}

/// The deadline reached at a chosen clock read, by a clock that counts its reads: every
/// check inside the solve (iteration starts, line-search trials, the seeding grid) stops
/// it at the first read past the deadline (no read after it), with a valid plan at least
/// as good as the start. Over a range of reads the deadline falls at iteration starts and
/// inside line searches alike (there are more reads than iterations).
#[test]
fn the_deadline_stops_a_quasi_newton_solve_at_the_first_check_past_it() {
    let inst = instance();
    let p = Problem::new(inst.clone());
    let hold = vec![0.0; p.n_vars()];
    let v_hold = p.value(&hold, &mut p.workspace());
    let budget = Budget { max_iterations: 200, max_time: ms(100) };
    for name in ["lbfgs-adjoint", "bfgs-fd"] {
        let make = || match name {
            "lbfgs-adjoint" => QuasiNewton::lbfgs_adjoint(&Settings::new()).unwrap(),
            _ => QuasiNewton::bfgs_fd(&Settings::new()).unwrap(),
        };
        // Unlimited (the clock never moves): how many reads a whole solve makes.
        let reads = Cell::new(0usize);
        let free = make().solve_metered(
            &p,
            &hold,
            &mut Meter::with_clock(&budget, || {
                reads.set(reads.get() + 1);
                Duration::ZERO
            }),
        );
        let total = reads.get();
        assert!(total > free.iterations + 1, "{name}: {total} reads for {} iterations", free.iterations);
        for expire_after in [0, 1, 2, 3, 5, 8, 13, 21, 34, total / 3, total / 2, total - 2] {
            let reads = Cell::new(0usize);
            let clock = || {
                reads.set(reads.get() + 1);
                if reads.get() > expire_after {
                    ms(100)
                } else {
                    Duration::ZERO
                }
            };
            let rep = make().solve_metered(&p, &hold, &mut Meter::with_clock(&budget, clock));
            let who = format!("{name}, deadline at read {}", expire_after + 1);
            assert_eq!(rep.status, Status::TimeLimit, "{who}");
            assert_eq!(reads.get(), expire_after + 1, "{who}: read the clock again after the deadline");
            assert_valid(&inst, &p, &rep, &who);
            assert!(rep.value >= v_hold, "{who}: {} below the start's {v_hold}", rep.value);
        }
    }
}

#[test]
fn constant_speed_outside_the_belt_is_invalid_input() {
    let inst = instance();
    let p = Problem::new(inst.clone());
    let b = &inst.model.belt;
    let hold = vec![0.0; p.n_vars()];
    let budget = Budget::default();
    for r in [99.0, b.r_max * 1.01 + 0.01] {
        let mut s = build("constant", &settings(&format!(r#"{{"speed_r": {r}}}"#))).unwrap();
        let rep = s.solve(&p, &hold, &budget);
        match &rep.status {
            Status::InvalidInput(why) => assert!(why.contains("solver.constant.speed_r"), "{why}"),
            other => panic!("speed_r {r}: {other:?}"),
        }
        assert_valid(&inst, &p, &rep, "constant");
    }
    let inside = 0.5 * (b.r_min + b.r_max);
    let rep = build("constant", &settings(&format!(r#"{{"speed_r": {inside}}}"#))).unwrap().solve(&p, &hold, &budget);
    assert_eq!(rep.status, Status::Converged);
    let at_max = build("constant", &settings(&format!(r#"{{"speed_r": {}}}"#, b.r_max))).unwrap().solve(&p, &hold, &budget);
    assert_eq!(at_max.status, Status::Converged);
}

/// A start plan with one entry too few or too many is refused, not read past or padded:
/// every solver answers `InvalidInput` naming both lengths, with a valid plan (the held
/// speed, scored).
#[test]
fn a_start_of_the_wrong_length_is_invalid_input() {
    let inst = instance();
    let p = Problem::new(inst.clone());
    let t = p.n_vars();
    let v_hold = p.value(&vec![0.0; t], &mut p.workspace());
    for (name, _) in SOLVERS.iter().filter(|(n, _)| *n != "external") {
        for len in [t - 1, t + 1] {
            let mut s = build(name, &Settings::new()).unwrap();
            let rep = s.solve(&p, &vec![0.01; len], &Budget::default());
            match &rep.status {
                Status::InvalidInput(why) => {
                    assert!(why.contains(&format!("{len} entries for {t} variables")), "{name}, {len}: {why}");
                }
                other => panic!("{name}, a start of {len} for {t}: {other:?}"),
            }
            assert_valid(&inst, &p, &rep, name);
            assert_eq!(rep.value, v_hold, "{name}: the held speed");
        }
    }
}

/// A start plan with non-finite or out-of-bounds entries (an embedder's corrupted warm
/// start) never reaches the model as it is: every solver returns a valid plan, scored,
/// at least as good as the sanitized start (non-finite entries read as holds, the rest
/// clamped to the rate limits).
#[test]
fn a_start_with_nan_infinite_and_huge_entries_is_sanitized() {
    let inst = instance();
    let p = Problem::new(inst.clone());
    let t = p.n_vars();
    let mut start = vec![0.02; t];
    for (k, v) in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e300, -1e300].into_iter().enumerate() {
        start[3 * k + 1] = v;
    }
    let mut clean = start.clone();
    p.sanitize(&mut clean);
    let v_clean = p.value(&clean, &mut p.workspace());
    let budget = Budget { max_iterations: 30, max_time: Duration::from_secs(1) };
    for (name, _) in SOLVERS.iter().filter(|(n, _)| *n != "external") {
        let mut s = build(name, &Settings::new()).unwrap();
        let rep = s.solve(&p, &start, &budget);
        assert_valid(&inst, &p, &rep, name);
        assert!(!matches!(rep.status, Status::InvalidInput(_) | Status::NumericalFailure(_)), "{name}: {:?}", rep.status);
        match *name {
            // Solvers that do not read the start.
            "constant" | "best-constant" | "local" => {}
            _ => assert!(rep.value >= v_clean - 1e-9 * v_clean.abs(), "{name}: {} below the start's {v_clean}", rep.value),
        }
    }
}

/// Every numeric setting of every solver is range-checked when the solver is built; the
/// error names `solver.NAME.FIELD` and is a bad-input error (exit status 2).
#[test]
fn out_of_range_settings_are_rejected_naming_the_field() {
    let qn = [
        ("armijo_c1", "0.0"),
        ("armijo_c1", "1.0"),
        ("backtrack", "2.0"),
        ("backtrack", "0.0"),
        ("max_backtracks", "0"),
        ("max_backtracks", "1000000"),
        ("pg_tol", "-1e-9"),
        ("ftol", "-1.0"),
        ("fd_step", "0.0"),
        ("fd_step", "5.0"),
        ("stall_window", "100000000"),
        ("stall_tol", "-1e-6"),
        ("memory", "1000000000"),
        ("restarts", "1000000"),
    ];
    let mut cases: Vec<(String, String, String)> = Vec::new();
    for solver in ["bfgs-fd", "bfgs-adjoint", "lbfgs-adjoint"] {
        for (f, v) in qn {
            cases.push((solver.into(), f.into(), v.into()));
        }
    }
    cases.push(("lbfgs-adjoint".into(), "memory".into(), "0".into()));
    for (f, v) in [("memory", "0"), ("memory", "1000000000"), ("factr", "-1.0"), ("pgtol", "-1.0")] {
        cases.push(("lbfgsb".into(), f.into(), v.into()));
    }
    for (f, v) in [("tolerance", "0.0"), ("tolerance", "2.0"), ("memory", "0"), ("memory", "1000000000")] {
        cases.push(("panoc".into(), f.into(), v.into()));
    }
    for (f, v) in [("grid", "1"), ("grid", "1000000000"), ("refine", "1000000000")] {
        cases.push(("best-constant".into(), f.into(), v.into()));
    }
    cases.push(("constant".into(), "speed_r".into(), "-1.0".into()));
    let scp = [
        ("radius", "0.0"),
        ("radius_max", "-1.0"),
        ("radius_min", "0.0"),
        ("prox", "-1.0"),
        ("tol", "0.5"),
        ("accept", "1.0"),
        ("rel_tol", "-1.0"),
        ("kappa", "-1.0"),
        ("extra_starts", "1000000"),
        ("ipm_max_iter", "0"),
        ("ipm_max_iter", "1000000000"),
        ("gain_stop", "-1.0"),
        ("e_factor", "-1.0"),
    ];
    for solver in ["scp-qp", "scp-socp", "scp-risk"] {
        for (f, v) in scp {
            cases.push((solver.into(), f.into(), v.into()));
        }
    }
    for (f, v) in [("tol", "0.0"), ("tol", "0.5"), ("margin", "-1.0"), ("min_time_s", "-1.0"), ("min_time_s", "1e12")] {
        cases.push(("relaxation".into(), f.into(), v.into()));
    }
    for (solver, field, value) in &cases {
        let s = settings(&format!(r#"{{"{field}": {value}}}"#));
        let e = match build(solver, &s) {
            Ok(_) => panic!("{solver}: {field} = {value} accepted"),
            Err(e) => e,
        };
        let text = e.to_string();
        assert!(text.starts_with(&format!("solver.{solver}.{field}:")), "{solver} {field} = {value}: {text}");
        assert_eq!(e.exit_code(), 2, "{text}");
    }
    // The defaults and the values just inside the ranges pass.
    for (name, _) in SOLVERS.iter().filter(|(n, _)| *n != "external") {
        assert!(build(name, &Settings::new()).is_ok(), "{name}: defaults rejected");
    }
    for (solver, json) in [
        ("lbfgs-adjoint", r#"{"memory": 1000, "backtrack": 0.9, "max_backtracks": 1000, "stall_window": 0}"#),
        ("panoc", r#"{"memory": 1000}"#),
        ("lbfgsb", r#"{"memory": 1000}"#),
        ("best-constant", r#"{"grid": 2, "refine": 0}"#),
        ("constant", r#"{"speed_r": 0.0}"#),
        ("relaxation", r#"{"min_time_s": 600.0}"#),
    ] {
        assert!(build(solver, &settings(json)).is_ok(), "{solver} {json}");
    }
}
