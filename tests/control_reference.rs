//! The closed loop through the `Controller` seam gives, bit for bit, the step log of the
//! loop it replaced: that loop is kept here as the reference (plant, camera and filter,
//! solver and rules all in one function, the camera inside the estimator), and every
//! controller, observer and plant is compared step by step (speeds, loads, picks, values,
//! statuses, iterations; the solve times are wall times).

use lcv::control::{best_constant_speed, run, ControllerSpec, ObserverKind, RunConfig, RunLog, StepLog};
use lcv::estimation::CameraEstimator;
use lcv::formulation::{Forecast, Formulation, PlantKind};
use lcv::mpc::build::MpcSetup;
use lcv::mpc::Problem;
use lcv::solvers::{self, local_target};

/// The observer of the reference loop: the camera + filter over the plant, or the truth.
enum Seen {
    Camera(Box<CameraEstimator>),
    Truth { x: Vec<f64>, last: Vec<f64>, seen: bool },
}

/// The closed loop as it was before the `Controller` seam (commit fa6cd8c), for the
/// controllers `cfg` names.
fn reference_run(cfg: &RunConfig) -> RunLog {
    let f = &cfg.formulation;
    let model = f.model();
    let belt = model.belt.clone();
    let setup = MpcSetup::from_formulation(f, cfg.steps).unwrap();
    let t = setup.horizon;
    let infeed = f.infeed_series(cfg.steps + t, cfg.seed).unwrap();
    let mut plant = lcv::plant::build(f, cfg.plant, cfg.seed).unwrap();
    let oracle = matches!(cfg.controller, ControllerSpec::OracleMpc(_));
    let kind = if oracle { ObserverKind::Truth } else { cfg.observer };
    let mut seen = match kind {
        ObserverKind::Camera => Seen::Camera(Box::new(CameraEstimator::new(f, cfg.seed).unwrap())),
        ObserverKind::Truth => {
            Seen::Truth { x: vec![0.0; f.materials.len() * f.belt.volumes], last: vec![0.0; f.materials.len()], seen: false }
        }
    };
    let (mut solver, forecast) = match &cfg.controller {
        ControllerSpec::Mpc(s) => (Some(solvers::build(s, &cfg.solver_settings).unwrap()), setup.forecast),
        ControllerSpec::OracleMpc(s) => (Some(solvers::build(s, &cfg.solver_settings).unwrap()), Forecast::Oracle),
        _ => (None, setup.forecast),
    };
    let mut r = match cfg.controller {
        ControllerSpec::Constant(r) => r.clamp(belt.r_min, belt.r_max),
        ControllerSpec::BestConstant => best_constant_speed(cfg).unwrap(),
        _ => f.initial_state().r,
    };
    let fixed = matches!(cfg.controller, ControllerSpec::Constant(_) | ControllerSpec::BestConstant);
    let mut problem = setup.problem(&format!("{}@run", f.name), r);
    let mut x_hat = f.initial_state().x;
    let mut plan = vec![0.0; t];
    let mut fc = vec![0.0; t * model.n_materials()];
    let mut steps = Vec::new();
    for k in 0..cfg.steps {
        let (mut u0, mut status, mut iterations) = (0.0, "none".to_string(), 0);
        if let Some(s) = solver.as_mut() {
            let (last, variance) = match &seen {
                Seen::Camera(e) => (e.last_infeed(), e.variance()),
                Seen::Truth { last, seen, x } => (if *seen { &last[..] } else { &setup.mean[..] }, vec![0.0; x.len()]),
            };
            setup.forecast_into(forecast, last, Some((&infeed, k)), &mut fc);
            problem.set_start(&x_hat, r);
            problem.instance.start_variance = Some(variance);
            problem.set_forecast_flat(&fc);
            let rep = s.solve(&problem, &Problem::shift_plan(&plan), &setup.budget);
            u0 = rep.plan[0];
            plan = rep.plan;
            status = rep.status.to_string();
            iterations = rep.iterations;
        } else if cfg.controller == ControllerSpec::Local {
            u0 = (local_target(&model, &x_hat) - r).clamp(belt.u_min, belt.u_max);
        }
        let acc = plant.step(r, infeed.at(k));
        steps.push(StepLog {
            step: k,
            speed_m_s: model.speed_from_r(r),
            loads: acc.load.clone(),
            picked: acc.picked.clone(),
            value: acc.value,
            operating_cost: 0.0,
            solve_time_s: 0.0,
            status,
            iterations,
            fallback: None,
        });
        match &mut seen {
            Seen::Camera(e) => x_hat.copy_from_slice(e.step(plant.as_ref(), r, &setup.mean)),
            Seen::Truth { x, last, seen } => {
                last.copy_from_slice(infeed.at(k));
                *seen = true;
                plant.binned_state(x);
                x_hat.copy_from_slice(x);
            }
        }
        if !fixed {
            r = belt.next_speed(r, u0);
        }
    }
    RunLog { controller: cfg.controller.label(), formulation: f.name.clone(), seed: cfg.seed, dt_s: model.dt_s, steps }
}

/// Asserts that `cfg` runs to the reference's log, bit for bit, solve times aside.
fn same_as_reference(cfg: &RunConfig) {
    let want = reference_run(cfg);
    let mut got = run(cfg).unwrap();
    got.steps.iter_mut().for_each(|s| s.solve_time_s = 0.0);
    assert_eq!(got.steps.len(), cfg.steps);
    for (g, w) in got.steps.iter().zip(&want.steps) {
        assert_eq!(g, w, "{} on {}: step {} differs", cfg.controller.label(), cfg.formulation.name, w.step);
    }
    assert_eq!(got, want);
    assert_eq!(got.total_value().to_bits(), want.total_value().to_bits());
}

fn untimed(name: &str) -> Formulation {
    let mut f = Formulation::load(name).unwrap();
    // An iteration budget only: neither loop depends on the machine's speed.
    f.mpc.max_time_ms = Some(3_600_000.0);
    f
}

fn cfg(f: &Formulation, c: ControllerSpec, steps: usize, seed: u64, observer: ObserverKind) -> RunConfig {
    let mut cfg = RunConfig::new(f, c, steps, seed);
    cfg.observer = observer;
    cfg
}

#[test]
fn mpc_behind_the_camera_matches_the_old_loop() {
    let f = untimed("paper-3mat");
    same_as_reference(&cfg(&f, ControllerSpec::Mpc("lbfgs-adjoint".into()), 150, 7, ObserverKind::Camera));
}

#[test]
fn mpc_on_items_and_on_the_truth_matches_the_old_loop() {
    let f = untimed("paper-2mat");
    let mut items = cfg(&f, ControllerSpec::Mpc("lbfgs-adjoint".into()), 100, 3, ObserverKind::Camera);
    items.plant = PlantKind::Items;
    same_as_reference(&items);
    let mut persistence = f.clone();
    persistence.mpc.forecast = Forecast::Persistence;
    same_as_reference(&cfg(&persistence, ControllerSpec::Mpc("lbfgs-adjoint".into()), 100, 5, ObserverKind::Truth));
    same_as_reference(&cfg(&f, ControllerSpec::OracleMpc("lbfgs-adjoint".into()), 100, 4, ObserverKind::Camera));
}

#[test]
fn rules_match_the_old_loop() {
    let f = untimed("paper-3mat");
    for observer in [ObserverKind::Camera, ObserverKind::Truth] {
        same_as_reference(&cfg(&f, ControllerSpec::Local, 200, 11, observer));
    }
    same_as_reference(&cfg(&f, ControllerSpec::Constant(f.model().r_from_speed(0.35)), 200, 11, ObserverKind::Camera));
    same_as_reference(&cfg(&f, ControllerSpec::BestConstant, 120, 2, ObserverKind::Camera));
}
