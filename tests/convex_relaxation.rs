//! `relaxation`: soundness of the certified bound (property test on random small
//! instances) and exactness where the relaxation has nothing to relax.

mod convex_util;

use convex_util::{budget, grid_search, random_instance, random_metered_instance, random_plans};
use lcv::instance::Instance;
use lcv::mpc::{Problem, Solver};
use lcv::rng::Stream;
use lcv::solvers::relaxation::{metered_share, state_bounds, Relaxation};
use lcv::solvers::scp::{Scp, ScpSettings, Variant};
use proptest::prelude::*;

/// Checks that the relaxation's bound of `inst` dominates the value of a grid of
/// piecewise-constant plans, random plans, both SCP plans and its own plan.
fn check_bound_dominates(inst: Instance, seed: u64) -> Result<(), TestCaseError> {
    let p = Problem::new(inst);
    let hold = vec![0.0; p.n_vars()];
    let mut relax = Relaxation::default();
    let rep = relax.solve(&p, &hold, &budget());
    let bound = rep.bound.unwrap_or_else(|| {
        panic!(
            "the relaxation solves: {:?} r_min {} r_max {} r0 {}",
            rep.status, p.instance.model.belt.r_min, p.instance.model.belt.r_max, p.instance.start.r
        )
    });
    prop_assert!(rep.plan.iter().all(|v| v.is_finite()));
    p.instance.check_plan(&rep.plan).unwrap();
    let mut best = rep.value;
    let (grid_best, _, all) = grid_search(&p, 5);
    best = best.max(grid_best);
    let mut ws = p.workspace();
    for u in random_plans(&p, &mut Stream::new(seed, "plans"), 40) {
        let v = p.value(&u, &mut ws);
        prop_assert!(v <= bound, "random plan {v} above bound {bound}");
    }
    for v in all {
        prop_assert!(v <= bound, "grid plan {v} above bound {bound}");
    }
    for variant in [Variant::Qp, Variant::Socp] {
        let r = Scp::new(variant, ScpSettings::default()).solve(&p, &hold, &budget());
        best = best.max(r.value);
        prop_assert!(r.value <= bound, "{variant:?} {} above bound {bound}", r.value);
    }
    prop_assert!(rep.value <= bound);
    prop_assert!(best <= bound);
    Ok(())
}

/// The shape and the belt of a random instance, drawn field by field (so proptest
/// shrinks towards small belts, short horizons and simple speeds): `n` materials, `m`
/// volumes, horizon `t`; the speed range `r_min .. r_min + span` (capped at `m`), the rate
/// limit `du`, where the start speed sits in the range, a factor on every station's
/// capacity (tight to never binding), and whether what is left at the end is priced.
/// The rest (stations, prices, start, forecast) comes from `seed`.
#[derive(Clone, Debug)]
struct Shape {
    n: usize,
    m: usize,
    t: usize,
    r_min: f64,
    span: f64,
    du: f64,
    start: f64,
    capacity: f64,
    terminal: bool,
    seed: u64,
}

fn shapes() -> impl Strategy<Value = Shape> {
    (
        1usize..=3,
        3usize..=9,
        1usize..=10,
        0.05f64..1.2,
        0.0f64..2.5,
        0.05f64..0.8,
        0.0f64..=1.0,
        0.1f64..4.0,
        any::<bool>(),
        0u64..1_000_000,
    )
        .prop_map(|(n, m, t, r_min, span, du, start, capacity, terminal, seed)| Shape {
            n,
            m,
            t,
            r_min,
            span,
            du,
            start,
            capacity,
            terminal,
            seed,
        })
}

/// The instance of `shape`; `stop` lets the belt stop (`r_min = 0`, metered only: a
/// hopper belt at rest takes nothing in).
fn build(shape: &Shape, metered: bool, stop: bool) -> Instance {
    let Shape { n, m, t, seed, .. } = *shape;
    let mut inst = if metered { random_metered_instance(seed, n, m, t) } else { random_instance(seed, n, m, t) };
    let b = &mut inst.model.belt;
    b.r_min = if stop { 0.0 } else { shape.r_min.min(m as f64) };
    b.r_max = (b.r_min + shape.span).min(m as f64);
    b.u_min = -shape.du;
    b.u_max = shape.du;
    b.stations.iter_mut().for_each(|s| s.capacity *= shape.capacity);
    inst.start.r = (b.r_min + shape.start * (b.r_max - b.r_min)).clamp(b.r_min, b.r_max);
    if !shape.terminal {
        inst.terminal = None;
    } else if inst.terminal.is_none() {
        inst.terminal = Some((0..n * m).map(|k| 0.1 * (k % 5) as f64 - 0.2).collect());
    }
    inst.validate().expect("the drawn instance is valid");
    inst
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, failure_persistence: None, ..ProptestConfig::default() })]

    /// A bound below a feasible value is a bug: the bound must dominate the value of every
    /// plan tried (hopper infeed), over belts of 1-3 materials, 3-9 volumes, horizons of
    /// 1-10 steps, fixed to wide speed ranges, slack to binding stations.
    #[test]
    fn bound_dominates_every_plan(shape in shapes()) {
        check_bound_dominates(build(&shape, false, false), shape.seed)?;
    }

    /// The same with a metered feeder, whose share of the feed per volume (`q / r` over
    /// the first `r` volumes) is relaxed by McCormick envelopes on `share * r`; the belt
    /// may stop (at r = 0 all of the feed lands in volume 0).
    #[test]
    fn metered_bound_dominates_every_plan(shape in shapes(), stop in any::<bool>()) {
        check_bound_dominates(build(&shape, true, stop), shape.seed)?;
    }
}

/// The metered share of the feed per volume is what the model's step puts there: a step
/// of an empty belt with only material fed.
#[test]
fn metered_share_matches_the_step() {
    use lcv::model::{InfeedMode, Workspace};
    let mut inst = random_metered_instance(42, 1, 6, 4);
    inst.model.belt.stations.clear();
    inst.model.belt.r_min = 0.0;
    inst.model.belt.infeed_mode = InfeedMode::Metered;
    let model = &inst.model;
    for r in [0.0, 0.3, 1.0, 1.25, 2.0, 2.7, 3.0, 5.5] {
        let mut ws = Workspace::new(model);
        ws.x.fill(0.0);
        ws.step(model, r, &[2.0]);
        let total: f64 = (0..6).map(|j| metered_share(j, r)).sum();
        assert!((total - 1.0).abs() < 1e-12, "r = {r}: shares sum to {total}");
        for j in 0..6 {
            let want = 2.0 * metered_share(j, r);
            assert!((ws.x[j] - want).abs() < 1e-12, "r = {r}, volume {j}: step {} vs share {want}", ws.x[j]);
        }
    }
}

/// Interval propagation contains the true trajectory of random plans.
#[test]
fn state_bounds_contain_true_trajectories() {
    for seed in 0..20 {
        let mut inst = if seed % 2 == 0 { random_instance(500 + seed, 2, 8, 10) } else { random_metered_instance(500 + seed, 2, 8, 10) };
        if seed % 4 == 3 {
            inst.model.belt.r_min = 0.0;
        }
        let p = Problem::new(inst);
        let sb = state_bounds(&p);
        let nm = p.instance.model.state_len();
        for u in random_plans(&p, &mut Stream::new(seed, "plans"), 10) {
            let tr = p.instance.score_traced(&u);
            let mut ws = p.workspace();
            ws.x.copy_from_slice(&p.instance.start.x);
            let n = p.instance.model.n_materials();
            for (l, r) in tr.r.iter().enumerate() {
                assert!(*r >= sb.r[l].0 - 1e-12 && *r <= sb.r[l].1 + 1e-12);
                ws.step(&p.instance.model, *r, &p.inflow()[l * n..(l + 1) * n]);
                for k in 0..nm {
                    let (lo, hi) = (sb.lo[(l + 1) * nm + k], sb.hi[(l + 1) * nm + k]);
                    assert!(
                        ws.x[k] >= lo - 1e-9 && ws.x[k] <= hi + 1e-9,
                        "seed {seed} step {l} entry {k}: {} not in [{lo}, {hi}]",
                        ws.x[k]
                    );
                }
            }
        }
    }
}

/// At a fixed integer speed with stations that never saturate, nothing is relaxed: the
/// bound equals the value of the only plan (hold), computed by the rollout.
#[test]
fn bound_is_exact_without_freedom() {
    for seed in 0..6 {
        // Hopper at r = 1; metered at r = 1 and r = 2 (shares 1, and 1/2 + 1/2).
        let (mut inst, r) = match seed % 3 {
            0 => (random_instance(700 + seed, 2, 8, 10), 1.0),
            1 => (random_metered_instance(700 + seed, 2, 8, 10), 1.0),
            _ => (random_metered_instance(700 + seed, 2, 8, 10), 2.0),
        };
        let b = &mut inst.model.belt;
        b.r_min = r;
        b.r_max = r;
        for s in &mut b.stations {
            s.capacity = 1e3;
        }
        inst.start.r = r;
        let p = Problem::new(inst);
        let hold = vec![0.0; p.n_vars()];
        let mut ws = p.workspace();
        let v = p.value(&hold, &mut ws);
        let rep = Relaxation::default().solve(&p, &hold, &budget());
        let bound = rep.bound.unwrap();
        assert!(bound >= v, "seed {seed}: bound {bound} below {v}");
        assert!(bound - v < 1e-5 * (1.0 + v.abs()), "seed {seed}: bound {bound} vs exact {v}");
    }
}

/// Degenerate shapes never panic and return valid plans: horizon 1 and 2, a fixed speed,
/// a station covering the last volume.
#[test]
fn degenerate_instances_are_handled() {
    for (t, fixed) in [(1, false), (2, false), (6, true)] {
        let mut inst = random_instance(900 + t as u64, 2, 6, t);
        if fixed {
            inst.model.belt.r_max = inst.model.belt.r_min;
            inst.start.r = inst.model.belt.r_min;
        }
        inst.model.belt.stations[0].end = 6;
        inst.validate().unwrap();
        let p = Problem::new(inst.clone());
        let hold = vec![0.0; p.n_vars()];
        let mut ws = p.workspace();
        let v = p.value(&hold, &mut ws);
        for mut s in [
            lcv::solvers::by_name("scp-qp").unwrap(),
            lcv::solvers::by_name("scp-socp").unwrap(),
            lcv::solvers::by_name("relaxation").unwrap(),
        ] {
            let rep = s.solve(&p, &hold, &budget());
            inst.check_plan(&rep.plan).unwrap();
            assert!(rep.value.is_finite());
            assert!(rep.status.is_ok() || rep.value == v, "{}: {:?}", s.name(), rep.status);
            if let Some(b) = rep.bound {
                assert!(b >= rep.value, "{}: bound {b} below {}", s.name(), rep.value);
            }
        }
    }
}
