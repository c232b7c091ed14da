//! SCP: the condensed subproblem against the full-state reference, the nominal point,
//! and the SCP solvers against reference searches.

mod convex_util;

use convex_util::{budget, grid_search, random_instance, reference_multistart};
use lcv::mpc::{Budget, Problem, Solver};
use lcv::solvers::scp::lin::{Layout, Nominal};
use lcv::solvers::scp::{Form, Scp, ScpSettings, Subproblem, Trust, Variant, Warmup};

fn nominal(p: &Problem) -> (Layout, Nominal) {
    let lay = Layout::new(p);
    let mut nom = Nominal::default();
    let mut ws = p.workspace();
    let u = vec![0.0; p.n_vars()];
    let r = p.speeds(&u);
    nom.compute(p, &lay, &r, &mut ws);
    (lay, nom)
}

/// At d = 0 with the true proportional picks, both forms satisfy their equalities and
/// their linear value is the true J (computed by the rollout, an independent route).
#[test]
fn nominal_point_is_feasible_and_scores_true_value() {
    for seed in 0..12 {
        let inst = random_instance(seed, 2, 9, 12);
        let p = Problem::new(inst);
        let (lay, nom) = nominal(&p);
        for picks in [false, true] {
            for form in [Form::Condensed, Form::FullState, Form::Delay] {
                let mut sub = Subproblem::new(lay.clone(), form, Trust::Box { weight: 0.0 }, 0, 1e-8, picks);
                sub.assemble(&p, &nom, 0.5, None);
                let z = sub.nominal_point(&p, &nom);
                let (res, val) = sub.check_point(&z);
                assert!(res < 1e-9, "seed {seed} {form:?} station picks {picks}: equality residual {res}");
                assert!(
                    (val - nom.value).abs() < 1e-9 * (1.0 + nom.value.abs()),
                    "seed {seed} {form:?} station picks {picks}: {val} vs J {}",
                    nom.value
                );
            }
        }
    }
}

/// The condensed subproblem has the same optimum as the full-state one, box and ball,
/// on random instances (also at a nominal away from the start plan).
#[test]
fn condensed_equals_full_state() {
    for seed in 0..10 {
        let inst = random_instance(100 + seed, 2, 10, 14);
        let p = Problem::new(inst);
        let (lay, mut nom) = nominal(&p);
        // a non-trivial nominal: speeds ramping up then down
        let b = &p.instance.model.belt;
        let mut u = vec![0.0; p.n_vars()];
        for (l, v) in u.iter_mut().enumerate() {
            *v = if l < p.n_vars() / 2 { b.u_max } else { b.u_min * 0.5 };
        }
        let r = p.speeds(&u);
        let mut ws = p.workspace();
        nom.compute(&p, &lay, &r, &mut ws);
        for (trust, picks) in
            [(Trust::Box { weight: 0.01 }, false), (Trust::Ball, false), (Trust::Box { weight: 0.01 }, true), (Trust::Ball, true)]
        {
            let mut vals = Vec::new();
            for form in [Form::Condensed, Form::FullState] {
                let mut sub = Subproblem::new(lay.clone(), form, trust, 0, 1e-9, picks);
                sub.assemble(&p, &nom, 0.4, None);
                let res = sub.solve(10.0);
                assert!(res.conic.usable(), "seed {seed} {form:?} {trust:?}: {:?}", res.conic.status);
                vals.push((res.value, res.objective, sub.n_vars()));
            }
            let (c, f) = (vals[0], vals[1]);
            assert!(c.2 < f.2, "condensed has fewer variables");
            let tol = 1e-6 * (1.0 + f.0.abs());
            assert!((c.1 - f.1).abs() < tol, "seed {seed} {trust:?}: objective condensed {} vs full {}", c.1, f.1);
            assert!((c.0 - f.0).abs() < 1e-4 * (1.0 + f.0.abs()), "seed {seed} {trust:?}: value condensed {} vs full {}", c.0, f.0);
        }
    }
}

/// First-order consistency: in a tiny box the exact subproblems (condensed and full
/// state, station picks) predict the true improvement of their own step, `J(r_bar + d*) -
/// J(r_bar)` from two rollouts, to 0.1 %. Saturated stations split their pick over their
/// volumes by the proportional rule; the linearised split (the default) has the rule's
/// derivatives, the frozen nominal shares do not (they fail this test on these seeds).
#[test]
fn subproblem_predicts_the_true_first_order_change() {
    let mut checked = 0;
    for seed in 0..12 {
        let inst = random_instance(500 + seed, 2, 10, 14);
        let p = Problem::new(inst);
        let (lay, mut nom) = nominal(&p);
        // a nominal with non-integer speeds away from the bounds: a gentle ramp
        let b = &p.instance.model.belt;
        let mut u: Vec<f64> = (0..p.n_vars()).map(|l| if l < p.n_vars() / 2 { 0.3 * b.u_max } else { 0.2 * b.u_min }).collect();
        p.sanitize(&mut u);
        let r = p.speeds(&u);
        if r.iter().any(|v| (v - v.round()).abs() < 1e-3 || *v < b.r_min + 1e-3 || *v > b.r_max - 1e-3) {
            continue; // a speed at a kink of the interpolation or at a bound
        }
        let mut ws = p.workspace();
        nom.compute(&p, &lay, &r, &mut ws);
        for form in [Form::Condensed, Form::FullState] {
            let mut sub = Subproblem::new(lay.clone(), form, Trust::Box { weight: 0.0 }, 0, 1e-10, true);
            sub.assemble(&p, &nom, 1e-6, None);
            let res = sub.solve(10.0);
            assert!(res.conic.usable(), "seed {seed} {form:?}: {:?}", res.conic.status);
            let pred = res.value - nom.value;
            let mut rt = nom.r.clone();
            rt[1..].iter_mut().zip(&res.d).for_each(|(a, d)| *a += d);
            let plan = lcv::solvers::scp::lin::plan_of(&p, &rt);
            let act = p.value(&plan, &mut ws) - nom.value;
            assert!((pred - act).abs() <= 1e-3 * pred.abs() + 1e-11, "seed {seed} {form:?}: predicted {pred:e}, true {act:e}");
            checked += 1;
        }
    }
    assert!(checked >= 12, "only {checked} cases checked");
}

/// The SCP loop alone (no warm-up): most tests here check its own properties.
fn core() -> ScpSettings {
    ScpSettings { warmup: Warmup::None, ..ScpSettings::default() }
}

fn scp(variant: Variant) -> Scp {
    Scp::new(variant, core())
}

/// Every SCP plan is finite, inside the bounds, scored on the true model, and never worse
/// than its start plan.
#[test]
fn scp_plans_are_valid_and_monotone() {
    for seed in 0..8 {
        let inst = random_instance(200 + seed, 2, 10, 14);
        let p = Problem::new(inst.clone());
        let start = vec![0.0; p.n_vars()];
        let mut ws = p.workspace();
        let v0 = p.value(&start, &mut ws);
        for variant in [Variant::Qp, Variant::Socp] {
            let rep = scp(variant).solve(&p, &start, &budget());
            assert!(rep.plan.iter().all(|v| v.is_finite()));
            inst.check_plan(&rep.plan).expect("plan within the rate limits");
            assert_eq!(*rep.plan.last().unwrap(), 0.0);
            assert!((p.value(&rep.plan, &mut ws) - rep.value).abs() < 1e-12);
            assert!(rep.value >= v0 - 1e-12, "seed {seed} {variant:?}: {} < start {v0}", rep.value);
        }
    }
}

/// `scp-qp` as registered (with its `lbfgs-adjoint` warm-up) reaches at least the value of
/// the paper's solver `bfgs-fd` and of a finite-difference multistart reference from the
/// same start, minus 1 %. The SCP loop alone falls short here: on seed 5 it stops 0.011
/// below an integer speed, where the interpolation has a kink its linearisation cannot
/// see past, 4.6 % below `bfgs-fd` (`formulations/CONVEX.md`, known limitation); that
/// case is checked too, so the test shows what the warm-up adds.
#[test]
fn scp_at_least_bfgs_fd_reference() {
    let mut core_short = 0;
    for seed in 0..6 {
        let inst = random_instance(300 + seed, 2, 8, 10);
        let p = Problem::new(inst);
        let (_, grid_plan, _) = grid_search(&p, 5);
        let hold = vec![0.0; p.n_vars()];
        let multistart = reference_multistart(&p, &[hold.clone(), grid_plan.clone()], 60);
        let bfgs_fd = lcv::solvers::by_name("bfgs-fd").unwrap().solve(&p, &hold, &budget()).value;
        let reference = multistart.max(bfgs_fd);
        let registered = lcv::solvers::by_name("scp-qp").unwrap().solve(&p, &hold, &budget()).value;
        assert!(
            registered >= reference - 0.01 * reference.abs().max(1.0),
            "seed {seed}: scp-qp {registered} more than 1 % below the reference {reference}"
        );
        let alone = scp(Variant::Qp).solve(&p, &hold, &budget()).value;
        core_short += usize::from(alone < reference - 0.01 * reference.abs().max(1.0));
    }
    assert!(core_short >= 1, "the SCP loop alone met the reference everywhere: the known shortfall is gone, update the docs");
}

/// With `warmup = "lbfgs-adjoint"` SCP starts from the shooting solver's plan and only
/// accepts steps that raise the true value, so it ends at least at what `lbfgs-adjoint`
/// alone reaches from the same start; the report counts both solvers' work.
#[test]
fn scp_after_warmup_is_at_least_the_warmup() {
    for seed in 0..6 {
        let p = Problem::new(random_instance(300 + seed, 2, 8, 10));
        let hold = vec![0.0; p.n_vars()];
        let alone = lcv::solvers::by_name("lbfgs-adjoint").unwrap().solve(&p, &hold, &budget());
        let mut s = Scp::new(Variant::Qp, ScpSettings { warmup: Warmup::LbfgsAdjoint, ..ScpSettings::default() });
        let both = s.solve(&p, &hold, &budget());
        assert!(both.status.is_ok(), "seed {seed}: {:?}", both.status);
        assert!(both.value >= alone.value - 1e-12 * alone.value.abs().max(1.0), "seed {seed}: {} < {}", both.value, alone.value);
        assert!(
            both.iterations >= alone.iterations && both.evaluations > alone.evaluations,
            "seed {seed}: counts must include the warm-up"
        );
        // No wall-clock assertion on the warm-up's time; without a warm-up it is exactly 0.
        let mut cold = Scp::new(Variant::Qp, ScpSettings { warmup: Warmup::None, ..ScpSettings::default() });
        cold.solve(&p, &hold, &budget());
        assert_eq!(cold.stats.warmup_seconds, 0.0);
    }
    let bad = serde_json::from_str(r#"{"warmup": "newton"}"#).unwrap();
    let e = lcv::solvers::build("scp-qp", &bad).err().unwrap().to_string();
    assert!(e.contains("scp-qp") && e.contains("newton"), "{e}");
}

/// With `kappa = 0` the risk-aware solver is `scp-socp` with an inert cone: same value.
/// With `kappa > 0` its plan is valid and its first-order standard deviation is not
/// larger than the risk-neutral plan's by more than a tolerance on these instances.
#[test]
fn scp_risk_reduces_to_socp_and_is_valid() {
    use lcv::solvers::scp::risk::std_of;
    for seed in 0..4 {
        let mut inst = random_instance(400 + seed, 2, 8, 10);
        inst.start_variance = Some(inst.start.x.iter().map(|x| (0.5 * x).powi(2)).collect());
        let p = Problem::new(inst.clone());
        let hold = vec![0.0; p.n_vars()];
        let neutral = scp(Variant::Socp).solve(&p, &hold, &budget());
        let zero = Scp::new(Variant::Risk, ScpSettings { kappa: 0.0, ..core() }).solve(&p, &hold, &budget());
        assert!(
            (zero.value - neutral.value).abs() < 1e-3 * (1.0 + neutral.value.abs()),
            "seed {seed}: {} vs {}",
            zero.value,
            neutral.value
        );
        let risky = Scp::new(Variant::Risk, ScpSettings { kappa: 2.0, ..core() }).solve(&p, &neutral.plan, &budget());
        inst.check_plan(&risky.plan).unwrap();
        let mut ws = p.workspace();
        let (sn, sr) = (std_of(&p, &p.speeds(&neutral.plan), &mut ws), std_of(&p, &p.speeds(&risky.plan), &mut ws));
        // started from the neutral plan and accepting only improvements of value - 2 std:
        assert!(risky.value - 2.0 * sr >= neutral.value - 2.0 * sn - 1e-9, "seed {seed}: risk objective decreased");
    }
}

/// Clarabel stopping early (iteration limit 1) shrinks the region down to the minimum and
/// returns the start plan with a status saying so; never NaN, never out of bounds.
#[test]
fn clarabel_failure_returns_best_plan_with_status() {
    let inst = random_instance(600, 2, 8, 10);
    let p = Problem::new(inst.clone());
    let start: Vec<f64> = (0..p.n_vars()).map(|l| if l % 2 == 0 { 0.1 } else { -0.1 }).collect();
    let mut ws = p.workspace();
    let mut s0 = start.clone();
    p.sanitize(&mut s0);
    let v0 = p.value(&s0, &mut ws);
    for variant in [Variant::Qp, Variant::Socp] {
        let mut s = Scp::new(variant, ScpSettings { ipm_max_iter: 1, ..core() });
        let rep = s.solve(&p, &start, &budget());
        assert!(matches!(rep.status, lcv::mpc::Status::NumericalFailure(_)), "{variant:?}: {:?}", rep.status);
        assert!(rep.plan.iter().all(|v| v.is_finite()));
        inst.check_plan(&rep.plan).unwrap();
        assert!((rep.value - v0).abs() < 1e-12, "the start plan comes back");
    }
}

/// The registry builds every convex solver and rejects bad settings naming the field.
#[test]
fn registry_builds_convex_solvers_and_rejects_bad_settings() {
    for name in ["scp-qp", "scp-socp", "scp-risk", "relaxation"] {
        let s = lcv::solvers::by_name(name).unwrap();
        assert_eq!(s.name(), name);
        assert!(lcv::solvers::SOLVERS.iter().any(|(n, _)| *n == name));
    }
    let mut bad = lcv::solvers::Settings::new();
    bad.insert("radius".into(), serde_json::json!(-1.0));
    let e = lcv::solvers::build("scp-qp", &bad).err().expect("negative radius rejected");
    assert!(e.to_string().contains("solver.scp-qp.radius"), "{e}");
    assert_eq!(e.exit_code(), 2);
    let mut unknown = lcv::solvers::Settings::new();
    unknown.insert("radious".into(), serde_json::json!(1.0));
    assert!(lcv::solvers::build("scp-socp", &unknown).is_err());
    let mut picks = lcv::solvers::Settings::new();
    picks.insert("picks".into(), serde_json::json!("volume"));
    picks.insert("form".into(), serde_json::json!("full-state"));
    assert!(lcv::solvers::build("scp-qp", &picks).is_ok());
    // The settings take effect: parsed into the solver, and its subproblem carries the
    // full state (the states and per-volume picks as variables, not only the speeds).
    let mut full = Scp::from_settings("scp-qp", Variant::Qp, &picks).unwrap();
    assert_eq!(full.settings.picks, lcv::solvers::scp::Picks::Volume);
    assert_eq!(full.settings.form, lcv::solvers::scp::FormName::FullState);
    assert_eq!(full.form, Form::FullState);
    let mut plain = Scp::from_settings("scp-qp", Variant::Qp, &lcv::solvers::Settings::new()).unwrap();
    assert_eq!(plain.settings.picks, lcv::solvers::scp::Picks::Station);
    assert_eq!(plain.form, Form::Delay);
    let p = Problem::new(random_instance(77, 2, 6, 5));
    let hold = vec![0.0; p.n_vars()];
    let budget = Budget { max_iterations: 3, max_time: std::time::Duration::from_secs(3600) };
    full.solve(&p, &hold, &budget);
    plain.solve(&p, &hold, &budget);
    let (vf, vp) = (full.stats.size.0, plain.stats.size.0);
    // The full state carries the n m states of every step as variables besides the speeds.
    let nm = p.instance.model.state_len();
    assert!(vf >= nm * p.n_vars() && vf > vp, "full-state {vf} variables vs delay form {vp}");
}

/// Extra constant-speed starts never return a worse plan than the given start alone, and
/// the plan stays valid.
#[test]
fn extra_starts_keep_the_best_plan() {
    for seed in 0..4 {
        let inst = random_instance(800 + seed, 2, 8, 10);
        let p = Problem::new(inst.clone());
        let hold = vec![0.0; p.n_vars()];
        let one = scp(Variant::Qp).solve(&p, &hold, &budget());
        let many = Scp::new(Variant::Qp, ScpSettings { extra_starts: 3, ..core() }).solve(&p, &hold, &budget());
        inst.check_plan(&many.plan).unwrap();
        let mut ws = p.workspace();
        assert!((p.value(&many.plan, &mut ws) - many.value).abs() < 1e-12);
        assert!(many.value >= one.value - 1e-12, "seed {seed}: {} < {}", many.value, one.value);
        assert!(many.iterations >= one.iterations);
    }
}

/// `gain_stop`: negative is rejected naming the field; a huge value stops every solve
/// after its first accepted step, with a valid plan no worse than the start; off (0), the
/// same solve takes at least as many accepted steps and ends at least as well.
#[test]
fn gain_stop_ends_after_a_small_accepted_step() {
    let mut bad = lcv::solvers::Settings::new();
    bad.insert("gain_stop".into(), serde_json::json!(-1.0));
    let e = lcv::solvers::build("scp-qp", &bad).err().expect("negative gain_stop rejected");
    assert!(e.to_string().contains("solver.scp-qp.gain_stop"), "{e}");
    let (mut checked, mut longer) = (0, 0);
    for seed in 0..6 {
        let inst = random_instance(400 + seed, 2, 10, 14);
        let p = Problem::new(inst.clone());
        let start = vec![0.0; p.n_vars()];
        let v0 = p.value(&start, &mut p.workspace());
        let mut eager = Scp::new(Variant::Qp, ScpSettings { gain_stop: 1e9, ..core() });
        let a = eager.solve(&p, &start, &budget());
        let mut free = Scp::new(Variant::Qp, ScpSettings { gain_stop: 0.0, ..core() });
        let b = free.solve(&p, &start, &budget());
        inst.check_plan(&a.plan).expect("plan within the rate limits");
        assert!(a.value >= v0 - 1e-12);
        assert!(eager.stats.accepted <= 1, "seed {seed}: {} accepted steps", eager.stats.accepted);
        if eager.stats.accepted == 1 {
            checked += 1;
            assert!(free.stats.accepted >= 1);
            longer += usize::from(free.stats.accepted > 1);
            // The first iterations are identical, so the free run's plan is at least as good.
            assert!(b.value >= a.value - 1e-12, "seed {seed}: {} < {}", b.value, a.value);
        }
    }
    assert!(checked >= 3, "only {checked} seeds took a step");
    // Without the stop some solve goes on: the setting is what ended the eager ones.
    assert!(longer >= 1, "no free solve took a second step");
}
