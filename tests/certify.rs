//! `bnb` and `lcv certify`: soundness of every node's bound (property tests on random
//! small instances: hopper, metered, a belt that may stop), monotonicity down the tree,
//! and exactness on tiny instances against an independent brute force over a grid of
//! plans.

mod certify_util;
mod convex_util;

use std::time::Duration;

use certify_util::{brute_force, instance, tightening_case, TighteningCase};

use convex_util::{grid_search, random_plans};
use lcv::instance::Instance;
use lcv::mpc::{Budget, Problem, Status};
use lcv::rng::Stream;
use lcv::solvers::bnb::{certify, split_point, BnbSettings, Branching};
use lcv::solvers::relaxation::{state_bounds_in, RelaxationLp, SpeedBox, StateBounds};
use proptest::prelude::*;

/// The bound of the relaxation LP over the plans whose speeds lie in `sb`.
fn node_bound(p: &Problem, sb: &SpeedBox) -> f64 {
    let mut bounds = StateBounds::default();
    state_bounds_in(p, sb, &mut bounds);
    let mut lp = RelaxationLp::new(p, 1e-8, 1e-6);
    lp.solve(p, &bounds, 60.0).expect("the node LP solves").bound
}

/// A random node around the speeds `r` of a plan: each step's reachable interval cut to
/// a random sub-interval that still holds `r_l`, made consistent with the rate limits.
fn node_around(p: &Problem, r: &[f64], g: &mut Stream) -> SpeedBox {
    let mut sb = SpeedBox::reachable(p);
    sb.propagate(p);
    for (l, &rl) in r.iter().enumerate().skip(1) {
        let (a, b) = sb.r[l];
        let lo = rl - (rl - a) * g.uniform();
        let hi = rl + (b - rl) * g.uniform();
        sb.restrict(l, lo, hi);
    }
    assert!(sb.propagate(p), "a box around a feasible plan is not empty");
    sb
}

fn check_nodes(inst: Instance, seed: u64) -> Result<(), TestCaseError> {
    let p = Problem::new(inst);
    let mut g = Stream::new(seed, "certify-test");
    let mut ws = p.workspace();
    let mut root = SpeedBox::reachable(&p);
    root.propagate(&p);
    let root_bound = node_bound(&p, &root);
    // The root dominates grid, random and solver plans.
    let (_, _, grid) = grid_search(&p, 5);
    for v in grid {
        prop_assert!(v <= root_bound, "grid plan {v} above the root bound {root_bound}");
    }
    let mut plans = random_plans(&p, &mut g, 12);
    for name in ["lbfgs-adjoint", "spg-speed", "best-constant"] {
        let mut s = lcv::solvers::by_name(name).unwrap();
        let rep = s.solve(&p, &vec![0.0; p.n_vars()], &Budget { max_iterations: 100, max_time: Duration::from_secs(60) });
        plans.push(rep.plan);
    }
    let tol = |b: f64| 1e-6 * (1.0 + b.abs());
    for u in &plans {
        let v = p.value(u, &mut ws);
        prop_assert!(v <= root_bound, "plan value {v} above the root bound {root_bound}");
        // A node around the plan bounds it, and so does the child holding it; children
        // never bound above their parent.
        let r = p.speeds(u);
        let node = node_around(&p, &r, &mut g);
        let nb = node_bound(&p, &node);
        prop_assert!(v <= nb, "plan value {v} above its node's bound {nb}");
        prop_assert!(nb <= root_bound + tol(root_bound), "node bound {nb} above the root's {root_bound}");
        let l = 1 + g.below(p.n_vars().saturating_sub(1).max(1));
        if l < p.n_vars() {
            let (a, b) = node.r[l];
            let split = split_point(a, b);
            for (lo, hi) in [(a, split), (split, b)] {
                let mut child = node.clone();
                child.restrict(l, lo, hi);
                if !child.propagate(&p) {
                    continue;
                }
                let cb = node_bound(&p, &child);
                prop_assert!(cb <= nb + tol(nb), "child bound {cb} above its parent's {nb}");
                if child.contains(&r, 0.0) {
                    prop_assert!(v <= cb, "plan value {v} above the bound {cb} of the child holding it");
                }
            }
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 16, failure_persistence: None, ..ProptestConfig::default() })]

    /// Every node's bound (root, a random box around a plan, both children of a split)
    /// is at least the value of every plan inside it, and a child's bound never exceeds
    /// its parent's: hopper, metered, and metered on a belt that may stop.
    #[test]
    fn node_bounds_dominate_the_plans_inside(seed in 0u64..1_000_000, n in 1usize..=2, m in 3usize..=6, t in 2usize..=7, mode in 0u8..3) {
        check_nodes(instance(seed, n, m, t, mode), seed)?;
    }
}

/// On tiny instances (n <= 2, m <= 6, T <= 8) the certificate closes the gap to 1e-4,
/// its bound is at least the brute force's best, and its plan is at least as good as the
/// brute force's (up to the gap): the two routes agree on the optimum.
#[test]
fn certify_is_exact_on_tiny_instances() {
    // (seed, n, m, T, mode, grid levels): the grid has levels^(T-1) plans.
    let cases: [(u64, usize, usize, usize, u8, usize); 9] = [
        (11, 1, 4, 4, 0, 21),
        (13, 2, 5, 4, 0, 21),
        (14, 1, 5, 4, 1, 21),
        (15, 2, 4, 4, 2, 21),
        (16, 1, 6, 5, 1, 21),
        (17, 2, 6, 6, 0, 11),
        (18, 1, 6, 6, 2, 11),
        (19, 2, 6, 7, 0, 7),
        (20, 1, 6, 8, 1, 5),
    ];
    for (seed, n, m, t, mode, levels) in cases {
        let p = Problem::new(instance(seed, n, m, t, mode));
        let settings = BnbSettings { gap: 1e-4, ..BnbSettings::default() };
        let budget = Budget { max_iterations: usize::MAX, max_time: Duration::from_secs(120) };
        let cert = certify(&p, &vec![0.0; p.n_vars()], &budget, &settings, None);
        let bound = cert.bound.expect("a bound");
        let brute = brute_force(&p, levels);
        let mut ws = p.workspace();
        assert_eq!(p.value(&cert.plan, &mut ws), cert.value, "case {seed}: the value is the plan's true score");
        assert_eq!(cert.status, Status::Converged, "case {seed}: {} nodes, gap {:?}", cert.nodes, cert.gap);
        assert!(cert.gap.unwrap() <= 1e-4, "case {seed}: gap {:?}", cert.gap);
        assert!(brute <= bound, "case {seed}: brute force {brute} above the bound {bound}");
        let scale = bound.abs().max(1e-3);
        assert!(cert.value >= brute - 1e-4 * scale, "case {seed}: certified plan {} below the brute force {brute}", cert.value);
        eprintln!("case {seed}: value {} bound {bound} brute {brute} nodes {}", cert.value, cert.nodes);
    }
}

/// Two threads change when the children's LPs are solved, not what they find: on small
/// instances (hopper, metered, a belt that may stop; both branching rules, with and
/// without tightening) the certificate with `threads = 2` equals the one with 1 to the
/// bit, node for node.
#[test]
fn two_threads_give_the_same_certificate() {
    let cases: [(u64, usize, usize, usize, u8, Branching, usize); 4] = [
        (31, 2, 6, 8, 0, Branching::Widest, 0),
        (35, 2, 6, 8, 1, Branching::Violation, 0),
        (33, 2, 6, 7, 2, Branching::Widest, 1),
        (34, 2, 8, 10, 1, Branching::Widest, 0),
    ];
    for (seed, n, m, t, mode, branching, tighten_rounds) in cases {
        let p = Problem::new(instance(seed, n, m, t, mode));
        let budget = Budget { max_iterations: usize::MAX, max_time: Duration::from_secs(600) };
        let run = |threads| {
            let settings = BnbSettings { gap: 1e-5, max_nodes: 60, branching, tighten_rounds, threads, ..BnbSettings::default() };
            certify(&p, &vec![0.0; p.n_vars()], &budget, &settings, None)
        };
        let (one, two) = (run(1), run(2));
        assert!(one.nodes > 1, "case {seed}: the search branched ({} nodes)", one.nodes);
        assert_eq!(one.nodes, two.nodes, "case {seed}: nodes");
        assert_eq!(one.open, two.open, "case {seed}: open nodes");
        assert_eq!(one.bound, two.bound, "case {seed}: bound");
        assert_eq!(one.value, two.value, "case {seed}: value");
        assert_eq!(one.plan, two.plan, "case {seed}: plan");
        assert_eq!(one.lp_iterations, two.lp_iterations, "case {seed}: LP iterations");
    }
}

/// The anytime contract: with no time at all there is still an incumbent, and any bound
/// reported is at least its value.
#[test]
fn certify_is_anytime() {
    let p = Problem::new(instance(21, 2, 6, 8, 0));
    let settings = BnbSettings::default();
    for ms in [0, 50] {
        let budget = Budget { max_iterations: usize::MAX, max_time: Duration::from_millis(ms) };
        let cert = certify(&p, &vec![0.0; p.n_vars()], &budget, &settings, None);
        p.instance.check_plan(&cert.plan).unwrap();
        assert!(cert.value.is_finite());
        if let Some(b) = cert.bound {
            assert!(b >= cert.value, "bound {b} below the incumbent {}", cert.value);
        }
    }
}

/// `lcv certify` rejects bad flags with exit 2 naming the flag.
#[test]
fn certify_cli_names_the_bad_flag() {
    let dir = std::env::temp_dir().join(format!("lcv-certify-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("tiny.json");
    std::fs::write(&path, serde_json::to_string(&instance(31, 1, 4, 4, 0)).unwrap()).unwrap();
    let inst = path.to_str().unwrap();
    let run = |args: &[&str]| {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_lcv")).args(args).output().unwrap();
        (
            out.status.code().unwrap_or(-1),
            String::from_utf8_lossy(&out.stdout).into_owned(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    for (args, field) in [
        (vec!["certify", "--instance", inst, "--gap=-1"], "--gap"),
        (vec!["certify", "--instance", inst, "--gap", "1.5"], "--gap"),
        (vec!["certify", "--instance", inst, "--gap", "NaN"], "--gap"),
        (vec!["certify", "--instance", inst, "--time-s", "0"], "--time-s"),
        (vec!["certify", "--instance", inst, "--threads", "3"], "--threads"),
        (vec!["certify", "--instance", inst, "--branching", "deepest"], "--branching"),
        (
            vec![
                "certify",
                "--instance",
                concat!(env!("CARGO_MANIFEST_DIR"), "/benchmarks/instances/paper-3mat-cold.json"),
                "--entry",
                "20",
            ],
            "--entry",
        ),
    ] {
        let (code, _, err) = run(&args);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.contains(field), "{args:?}: {err}");
    }
    let (code, out, err) = run(&["certify", "--instance", inst, "--time-s", "30", "--json", "--quiet"]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(v["bound"].as_f64().unwrap() >= v["value"].as_f64().unwrap());
    std::fs::remove_dir_all(&dir).ok();
}

/// Reduced-cost tightening ([`RelaxationLp::tighten`]) keeps every plan worth more than
/// the incumbent: on random small instances, with the value of a random plan as the
/// incumbent, every grid and random plan above it has its speeds in the shrunk box (or
/// the box is pruned only when no such plan exists).
#[test]
fn tightening_keeps_every_better_plan() {
    let mut checked = 0;
    for seed in 0..24u64 {
        // A middling incumbent: the median of the plans' values.
        let TighteningCase { p, root, lp, root_bound, plans, values, incumbent, .. } = tightening_case(900, seed, "tighten-test", (1, 2));
        let mut sb = root.clone();
        let out = lp.tighten(&mut sb, root_bound, incumbent);
        for (u, v) in plans.iter().zip(&values) {
            if *v <= incumbent {
                continue;
            }
            let r = p.speeds(u);
            assert!(out.is_some(), "seed {seed}: pruned, but a plan is worth {v} > {incumbent}");
            assert!(sb.contains(&r, 1e-9), "seed {seed}: plan worth {v} > {incumbent} outside the tightened box");
            checked += 1;
        }
    }
    assert!(checked > 100, "only {checked} better plans checked");
}

/// Optimization-based bound tightening ([`RelaxationLp::obbt`]) keeps every plan worth
/// more than the incumbent: on random small instances, with the median value of a set of
/// grid and random plans as the incumbent, every such plan above it has its speeds in the
/// tightened box of every step (or the box is declared empty only when none exists), and
/// the pass does shrink some intervals (the test is not vacuous).
#[test]
fn obbt_keeps_every_better_plan() {
    let (mut checked, mut shrunk) = (0, 0);
    for seed in 0..16u64 {
        let TighteningCase { p, root, bounds, mut lp, plans, values, incumbent, .. } = tightening_case(700, seed, "obbt-test", (4, 5));
        let mut sb = root.clone();
        let steps: Vec<usize> = (1..p.n_vars()).collect();
        let out = lp.obbt(&p, &bounds, &mut sb, &steps, incumbent, 60.0);
        if let Some(o) = out {
            shrunk += o.shrunk;
            assert_eq!(o.lps, 2 * steps.len(), "seed {seed}: two LPs per step");
        }
        for (u, v) in plans.iter().zip(&values) {
            if *v <= incumbent {
                continue;
            }
            let r = p.speeds(u);
            assert!(out.is_some(), "seed {seed}: declared empty, but a plan is worth {v} > {incumbent}");
            assert!(sb.contains(&r, 1e-9), "seed {seed}: plan worth {v} > {incumbent} outside the OBBT box {:?}: {r:?}", sb.r);
            checked += 1;
        }
    }
    assert!(checked > 50, "only {checked} better plans checked");
    assert!(shrunk > 0, "OBBT shrank no interval on any instance");
}

/// With root OBBT on every step, `certify` still closes the gap on tiny instances and
/// agrees with the brute force over a grid of plans (an independent route).
#[test]
fn certify_with_obbt_matches_brute_force() {
    for (seed, n, m, t, mode, levels) in [(11u64, 1, 4, 4, 0u8, 21usize), (14, 1, 5, 4, 1, 21), (15, 2, 4, 4, 2, 21)] {
        let p = Problem::new(instance(seed, n, m, t, mode));
        let settings = BnbSettings { gap: 1e-4, obbt_steps: t, ..BnbSettings::default() };
        let budget = Budget { max_iterations: usize::MAX, max_time: Duration::from_secs(120) };
        let cert = certify(&p, &vec![0.0; p.n_vars()], &budget, &settings, None);
        let bound = cert.bound.expect("a bound");
        let brute = brute_force(&p, levels);
        assert_eq!(cert.status, Status::Converged, "case {seed}: {} nodes, gap {:?}", cert.nodes, cert.gap);
        assert!(brute <= bound, "case {seed}: brute force {brute} above the bound {bound}");
        let scale = bound.abs().max(1e-3);
        assert!(cert.value >= brute - 1e-4 * scale, "case {seed}: certified plan {} below the brute force {brute}", cert.value);
    }
}
