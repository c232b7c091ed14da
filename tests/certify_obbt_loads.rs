//! Optimization-based bound tightening of the station loads (`RelaxationLp::obbt_loads`,
//! `bnb`'s `obbt_loads`, `lcv certify --obbt-loads`): on random small instances (hopper,
//! metered, a belt that may stop) every plan worth more than the incumbent keeps the true
//! load of every station at every step inside the tightened interval and its states
//! inside the bounds re-propagated from it, and the root bound after tightening stays
//! above its value; with load tightening `certify` still closes tiny instances and agrees
//! with a brute force over a grid of plans.

mod certify_util;
mod convex_util;

use std::time::Duration;

use certify_util::{brute_force, instance, random_and_grid_plans, tightening_case, TighteningCase};

use lcv::mpc::{Budget, Problem, Status};
use lcv::rng::Stream;
use lcv::solvers::bnb::{certify, rank_loads, BnbSettings};
use lcv::solvers::relaxation::{state_bounds_clamped, state_bounds_in, RelaxationLp, SpeedBox, StateBounds};

/// The true trajectory of plan `u` on the model, step by step (an independent route: the
/// model's own step, not the relaxation): each step's station loads (`T * stations`) and
/// the post-pick states before every step (`(T+1) * n*m`, as `StateBounds::lo`).
fn trajectory(p: &Problem, u: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let model = &p.instance.model;
    let n = model.n_materials();
    let mut ws = p.workspace();
    ws.x.copy_from_slice(&p.instance.start.x);
    let mut states = ws.x.clone();
    let mut loads = Vec::new();
    let mut r = p.instance.start.r;
    for (l, q) in p.inflow().chunks_exact(n).enumerate() {
        ws.step(model, r, q);
        loads.extend_from_slice(&ws.acc.load);
        states.extend_from_slice(&ws.x);
        r = model.belt.next_speed(r, u[l]);
    }
    (loads, states)
}

/// Whether `v` lies in `[lo, hi]` up to rounding (`1e-9 (1 + |v|)`).
fn inside(v: f64, lo: f64, hi: f64) -> bool {
    let tol = 1e-9 * (1.0 + v.abs());
    v >= lo - tol && v <= hi + tol
}

/// Load OBBT over every load keeps every plan worth more than the incumbent (the 80th
/// percentile of a set of grid and random plans' values): its true loads lie in the
/// tightened intervals, its true states in the bounds re-propagated from them, and the
/// root LP over those bounds is still at least its value. Some interval does shrink, and
/// on some instance by more than 1 % of its width (the test is not vacuous).
#[test]
fn load_obbt_keeps_every_better_plan() {
    let (mut checked, mut shrunk, mut big) = (0, 0, 0);
    for seed in 0..18u64 {
        let TighteningCase { p, t, root, bounds, mut lp, plans, values, incumbent, .. } =
            tightening_case(500, seed, "obbt-loads-test", (4, 5));
        let n_st = p.instance.model.belt.stations.len();
        let loads: Vec<(usize, usize)> = (0..t).flat_map(|l| (0..n_st).map(move |st| (l, st))).collect();
        let mut cut = bounds.load.clone();
        let out = lp.obbt_loads(&p, &bounds, &loads, &mut cut, incumbent, 60.0);
        let mut tight = StateBounds::default();
        let mut tight_bound = f64::INFINITY;
        if let Some(o) = out {
            assert_eq!(o.lps, 2 * loads.len(), "seed {seed}: two LPs per load");
            shrunk += o.shrunk;
            for (a, b) in cut.iter().zip(&bounds.load) {
                assert!(a.0 >= b.0 && a.1 <= b.1, "seed {seed}: an interval grew: {a:?} from {b:?}");
                if (a.0 - b.0) + (b.1 - a.1) > 0.01 * (b.1 - b.0) {
                    big += 1;
                }
            }
            if state_bounds_clamped(&p, &root, Some(&cut), &mut tight) {
                let mut lp2 = RelaxationLp::new(&p, 1e-8, 1e-6);
                tight_bound = lp2.solve(&p, &tight, 60.0).expect("the tightened root LP solves").bound;
            } else {
                tight_bound = f64::NEG_INFINITY;
            }
        }
        for (u, v) in plans.iter().zip(&values) {
            if *v <= incumbent {
                continue;
            }
            assert!(out.is_some(), "seed {seed}: declared empty, but a plan is worth {v} > {incumbent}");
            let (true_loads, states) = trajectory(&p, u);
            for (k, (&ld, &(lo, hi))) in true_loads.iter().zip(&cut).enumerate() {
                assert!(inside(ld, lo, hi), "seed {seed}: plan worth {v} > {incumbent}: load {k} = {ld} outside [{lo}, {hi}]");
            }
            assert_eq!(states.len(), tight.lo.len(), "seed {seed}: the cut bounds are empty, but a plan is worth {v}");
            for (k, &x) in states.iter().enumerate() {
                assert!(inside(x, tight.lo[k], tight.hi[k]), "seed {seed}: state {k} = {x} outside [{}, {}]", tight.lo[k], tight.hi[k]);
            }
            assert!(tight_bound >= *v, "seed {seed}: tightened root bound {tight_bound} below a plan's value {v}");
            checked += 1;
        }
    }
    assert!(checked > 50, "only {checked} better plans checked");
    assert!(shrunk > 0, "load OBBT shrank no interval on any instance");
    assert!(big > 0, "load OBBT shrank no interval by 1 % of its width");
}

/// [`rank_loads`] orders by the priced excess, then by the width of the part of the
/// load's interval above the station's capacity, then the earlier load, and leaves out
/// loads never above it (intervals and excesses written by hand).
#[test]
fn rank_loads_orders_by_excess_then_width() {
    let p = Problem::new(instance(3, 1, 4, 5, 0));
    let n_st = p.instance.model.belt.stations.len();
    let cap: Vec<f64> = p.instance.model.belt.stations.iter().map(|s| s.capacity).collect();
    let mut bounds = StateBounds::default();
    state_bounds_in(&p, &SpeedBox::reachable(&p), &mut bounds);
    // Step-major: (step, station 0) gets these; other stations never reach capacity.
    let by_step = |g: f64| [(0.0, 0.5 * g), (g - 1.0, g + 3.0), (g + 1.0, g + 2.0), (0.0, g + 3.0), (g + 0.5, g + 2.5)];
    for (l, iv) in by_step(cap[0]).into_iter().enumerate() {
        bounds.load[l * n_st] = iv;
        for (st, c) in cap.iter().enumerate().skip(1) {
            bounds.load[l * n_st + st] = (0.0, 0.9 * c);
        }
    }
    // Widths above capacity: 0, 3, 1, 3, 2. No excess: by width.
    assert_eq!(rank_loads(&p, &bounds, |_, _| 0.0, 10), vec![(1, 0), (3, 0), (4, 0), (2, 0)]);
    assert_eq!(rank_loads(&p, &bounds, |_, _| 0.0, 2), vec![(1, 0), (3, 0)]);
    assert!(rank_loads(&p, &bounds, |_, _| 0.0, 0).is_empty());
    // Excess at steps 2 and 4 (2 the larger), and at step 0 (never above capacity: left
    // out), a rounding-sized one at step 3 and an underpick at step 1 (both count as none).
    let excess = |l: usize, st: usize| match (l, st) {
        (0, 0) => 5.0,
        (1, 0) => -1.0,
        (2, 0) => 0.2,
        (4, 0) => 0.1,
        (3, 0) => 1e-12,
        _ => 0.0,
    };
    assert_eq!(rank_loads(&p, &bounds, excess, 10), vec![(2, 0), (4, 0), (1, 0), (3, 0)]);
    assert_eq!(rank_loads(&p, &bounds, excess, 1), vec![(2, 0)]);
}

/// [`RelaxationLp::pick_excess`] is 0 where the LP is exact, over the point box of one
/// plan's speeds (the bounds pin the true trajectory), and not 0 somewhere at the root of
/// some instance (where the envelopes are loose).
#[test]
fn pick_excess_vanishes_at_a_point_box() {
    let mut positive = 0;
    for seed in 0..12u64 {
        let (n, m, t, mode) = (1 + (seed % 2) as usize, 3 + (seed % 4) as usize, 3 + (seed % 4) as usize, (seed % 3) as u8);
        let p = Problem::new(instance(500 + seed, n, m, t, mode));
        let n_st = p.instance.model.belt.stations.len();
        let mut g = Stream::new(seed, "pick-excess-test");
        let u = &random_and_grid_plans(&p, &mut g)[0];
        let r = p.speeds(u);
        let point = SpeedBox { r: r.iter().map(|&v| (v, v)).collect() };
        let mut bounds = StateBounds::default();
        state_bounds_in(&p, &point, &mut bounds);
        let mut lp = RelaxationLp::new(&p, 1e-8, 1e-6);
        lp.solve(&p, &bounds, 60.0).expect("the point LP solves");
        for l in 0..t {
            for st in 0..n_st {
                let e = lp.pick_excess(l, st);
                assert!(e.abs() < 1e-5, "seed {seed}: excess {e} at step {l}, station {st} of a point box");
            }
        }
        let mut root = SpeedBox::reachable(&p);
        root.propagate(&p);
        state_bounds_in(&p, &root, &mut bounds);
        let mut lp = RelaxationLp::new(&p, 1e-8, 1e-6);
        lp.solve(&p, &bounds, 60.0).expect("the root LP solves");
        positive += (0..t).flat_map(|l| (0..n_st).map(move |st| (l, st))).filter(|&(l, st)| lp.pick_excess(l, st).abs() > 1e-3).count();
    }
    assert!(positive > 0, "no root's picks differ from the rule's anywhere");
}

/// With root load OBBT on every load (the cut used at every node), `certify` still closes
/// the gap to 1e-4 on tiny instances and agrees with the brute force over a grid of plans
/// (an independent route), with one thread and with two (the same tree).
#[test]
fn certify_with_load_obbt_matches_brute_force() {
    for (seed, n, m, t, mode, levels) in [(11u64, 1, 4, 4, 0u8, 21usize), (14, 1, 5, 4, 1, 21), (15, 2, 4, 4, 2, 21)] {
        let p = Problem::new(instance(seed, n, m, t, mode));
        let brute = brute_force(&p, levels);
        let mut nodes = Vec::new();
        for threads in [1, 2] {
            let settings = BnbSettings { gap: 1e-4, obbt_loads: 1000, threads, ..BnbSettings::default() };
            let budget = Budget { max_iterations: usize::MAX, max_time: Duration::from_secs(120) };
            let cert = certify(&p, &vec![0.0; p.n_vars()], &budget, &settings, None);
            let bound = cert.bound.expect("a bound");
            assert_eq!(cert.status, Status::Converged, "case {seed}: {} nodes, gap {:?}", cert.nodes, cert.gap);
            assert!(brute <= bound, "case {seed}: brute force {brute} above the bound {bound}");
            let scale = bound.abs().max(1e-3);
            assert!(cert.value >= brute - 1e-4 * scale, "case {seed}: certified plan {} below the brute force {brute}", cert.value);
            assert!(cert.lps >= cert.obbt_lps, "case {seed}: {} LPs, {} of them OBBT", cert.lps, cert.obbt_lps);
            nodes.push(cert.nodes);
        }
        assert_eq!(nodes[0], nodes[1], "case {seed}: one thread and two branch different trees");
    }
}

/// `obbt_loads` is validated with an error naming the field, and `lcv certify
/// --obbt-loads` runs: the certified bound is at least the plan's value.
#[test]
fn obbt_loads_setting_and_flag() {
    let bad = BnbSettings { obbt_loads: 10_000_000, ..BnbSettings::default() };
    let err = bad.validate().expect_err("too many loads").to_string();
    assert!(err.contains("obbt_loads"), "{err}");
    let inst = concat!(env!("CARGO_MANIFEST_DIR"), "/benchmarks/certify-instances/tiny-1mat-hopper.json");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_lcv"))
        .args(["certify", "--instance", inst, "--time-s", "30", "--obbt-loads", "3", "--json", "--quiet"])
        .output()
        .expect("lcv runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert!(v["bound"].as_f64().unwrap() >= v["value"].as_f64().unwrap());
    assert!(v["obbt_lps"].as_u64().unwrap() > 0, "no load OBBT LP was solved");
}
