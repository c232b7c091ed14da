//! The best-bound search of the spatial branch-and-bound (see the module doc of
//! [`super`]).

use std::collections::BinaryHeap;
use std::time::Duration;

use super::node::{choose_step, split_point, Node};
use super::{BnbSettings, Branching, Certificate, Progress};
use crate::mpc::{Budget, Problem, Status};
use crate::solvers::budget::Meter;
use crate::solvers::relaxation::{state_bounds_clamped, state_bounds_in, LpSolution, RelaxationLp, SpeedBox, StateBounds};
use crate::solvers::scp::lin::plan_of;

/// Denominator floor of the relative gap (\$): `gap = (bound - value) / max(|bound|, floor)`.
pub const GAP_FLOOR: f64 = 1e-3;

/// The relative gap of `value` below `bound` (dimensionless; 0 when it attains it).
pub fn relative_gap(bound: f64, value: f64) -> f64 {
    ((bound - value) / bound.abs().max(GAP_FLOOR)).max(0.0)
}

/// The best plan found so far and its true value.
struct Incumbent {
    plan: Vec<f64>,
    value: f64,
}

impl Incumbent {
    /// Scores `plan` on the true model and keeps it if it is better.
    fn offer(&mut self, p: &Problem, mut plan: Vec<f64>, ws: &mut crate::model::Workspace) -> bool {
        p.sanitize(&mut plan);
        let v = p.value(&plan, ws);
        if v > self.value {
            self.value = v;
            self.plan = plan;
            true
        } else {
            false
        }
    }
}

/// Runs the local solvers of `settings` from `start`, offering each plan.
fn local_solves(p: &Problem, start: &[f64], s: &BnbSettings, meter: &Meter, inc: &mut Incumbent, ws: &mut crate::model::Workspace) {
    for name in &s.local {
        let time = meter.time_left().min(Duration::from_secs_f64(s.local_time_s));
        if time.is_zero() {
            return;
        }
        let Ok(mut solver) = crate::solvers::build(name, &crate::solvers::Settings::new()) else { continue };
        let rep = solver.solve(p, start, &Budget { max_iterations: s.local_iterations, max_time: time });
        inc.offer(p, rep.plan, ws);
    }
}

/// Reduced-cost tightening of a solved node ([`RelaxationLp::tighten`]) for
/// `settings.tighten_rounds` rounds, each followed by a re-solve over the shrunk box when
/// it shrank: `lp_bound` is the bound of the LP just solved (the one whose dual point
/// tightens), `bound` the node's (at most `lp_bound`, its parent's if smaller); returns
/// the node's bound (never above `bound`) and its speeds, or `None` when no plan of the
/// box beats `incumbent`. Leaves `bounds` and `lp` at the last solve.
#[allow(clippy::too_many_arguments)]
fn tighten_node(
    p: &Problem,
    lp: &mut RelaxationLp,
    mut sb: SpeedBox,
    mut lp_bound: f64,
    mut bound: f64,
    incumbent: f64,
    settings: &BnbSettings,
    meter: &mut Meter,
    bounds: &mut StateBounds,
    cut: Option<&[(f64, f64)]>,
    lp_iterations: &mut u64,
) -> Option<(SpeedBox, f64, Option<Vec<f64>>)> {
    let mut plan_r = None;
    for _ in 0..settings.tighten_rounds {
        let before = sb.clone();
        // The LP's own bound: its dual point proves nothing about a smaller one.
        let shrunk = lp.tighten(&mut sb, lp_bound, incumbent)?;

        if shrunk == 0 {
            break;
        }
        if !sb.propagate(p) {
            return None;
        }
        let moved = sb.r.iter().zip(&before.r).any(|(a, b)| (a.0 - b.0) > settings.min_width || (b.1 - a.1) > settings.min_width);
        if !state_bounds_clamped(p, &sb, cut, bounds) {
            return None;
        }
        if !moved || meter.out_of_time() || meter.iterations_left() < 1 {
            // Keep the shrunk box (valid), no re-solve for a hair's width.
            break;
        }
        let _ = meter.next_iteration();
        match lp.solve(p, bounds, meter.time_left().as_secs_f64()) {
            Some(sol) => {
                *lp_iterations += u64::from(sol.iterations);
                lp_bound = sol.bound;
                bound = bound.min(sol.bound);
                plan_r = Some(sol.r);
                if bound <= incumbent {
                    return None;
                }
            }
            None => break,
        }
    }
    Some((sb, bound, plan_r))
}

/// Optimization-based bound tightening of the root box (`settings.obbt_steps` first
/// steps, [`RelaxationLp::obbt`]) for the plans worth more than `incumbent`, then the root
/// LP over the shrunk box: the root's bound (at most `bound`) and the LP's speeds, or
/// `None` when no plan of the box beats the incumbent. Leaves `bounds` at `sb`'s.
#[allow(clippy::too_many_arguments)]
fn obbt_root(
    p: &Problem,
    lp: &mut RelaxationLp,
    sb: &mut SpeedBox,
    bound: f64,
    incumbent: f64,
    settings: &BnbSettings,
    meter: &mut Meter,
    bounds: &mut StateBounds,
    lp_iterations: &mut u64,
    obbt_lps: &mut usize,
) -> Option<(f64, Option<Vec<f64>>)> {
    state_bounds_in(p, sb, bounds);
    let steps: Vec<usize> = (1..p.n_vars()).take(settings.obbt_steps).collect();
    let out = lp.obbt(p, bounds, sb, &steps, incumbent, meter.time_left().as_secs_f64())?;
    *lp_iterations += out.iterations;
    *obbt_lps += out.lps;
    if out.shrunk == 0 {
        return Some((bound, None));
    }
    if !sb.propagate(p) {
        return None;
    }
    state_bounds_in(p, sb, bounds);
    if meter.out_of_time() || meter.next_iteration().is_err() {
        return Some((bound, None));
    }
    match lp.solve(p, bounds, meter.time_left().as_secs_f64()) {
        Some(sol) => {
            *lp_iterations += u64::from(sol.iterations);
            let b = bound.min(sol.bound);
            (b > incumbent).then_some((b, Some(sol.r)))
        }
        None => Some((bound, None)),
    }
}

/// The station loads `(step, station)` of `bounds` ranked for load tightening, at most
/// `k`. Candidates are the loads whose `M = max(L, gamma)` has an interval of positive
/// width `max(L_hi, gamma) - max(L_lo, gamma)` (units; `gamma` the station's capacity):
/// both the secant of `M` (interval straddling `gamma`) and the McCormick envelopes of
/// `pi_j M = gamma c_j` (above it) are as loose as it is wide, and where `L_hi <= gamma`
/// the picks are exact. They are ordered by `excess(l, st)` (units; the root LP's
/// [`RelaxationLp::pick_excess`]: how much more the LP picks than the true rule would
/// from its load, which the bound is paid the station's price for) times the price of
/// the station's material, the largest first, then by the width, then the earlier step
/// and station. An excess below `1e-9 (1 + gamma)` (or an underpick) counts as 0: ranking
/// by its size instead was measured to pick worse loads.
pub fn rank_loads(p: &Problem, bounds: &StateBounds, excess: impl Fn(usize, usize) -> f64, k: usize) -> Vec<(usize, usize)> {
    let stations = &p.instance.model.belt.stations;
    let price = &p.instance.model.economics.price;
    let n_st = stations.len();
    let mut scored: Vec<(f64, f64, usize, usize)> = Vec::new();
    if n_st == 0 || k == 0 {
        return Vec::new();
    }
    for (idx, &(lo, hi)) in bounds.load.iter().enumerate() {
        let (l, st) = (idx / n_st, idx % n_st);
        let cap = stations[st].capacity;
        let w = hi.max(cap) - lo.max(cap);
        if w > 0.0 {
            let e = excess(l, st);
            let e = if e > 1e-9 * (1.0 + cap) { e * price[stations[st].material].abs() } else { 0.0 };
            scored.push((e, w, l, st));
        }
    }
    // Stable: ties keep the step-major order.
    scored.sort_by(|a, b| b.0.total_cmp(&a.0).then(b.1.total_cmp(&a.1)));
    scored.into_iter().take(k).map(|(_, _, l, st)| (l, st)).collect()
}

/// What [`obbt_loads_root`] found: the root's bound and LP speeds (`None` when no re-solve
/// was made), and the cut load intervals to use at every node.
struct LoadCut {
    bound: f64,
    r: Option<Vec<f64>>,
    intervals: Option<Vec<(f64, f64)>>,
}

/// Optimization-based bound tightening of the root's `settings.obbt_loads` loosest
/// station loads ([`rank_loads`] with the excess of the root LP just solved,
/// [`RelaxationLp::obbt_loads`]) for the plans worth more
/// than `incumbent`, the later states re-propagated from the cut loads
/// ([`state_bounds_clamped`]), then the root LP again: `None` when no plan of the box
/// beats the incumbent. Leaves `bounds` at the root's (cut) bounds.
#[allow(clippy::too_many_arguments)]
fn obbt_loads_root(
    p: &Problem,
    lp: &mut RelaxationLp,
    sb: &SpeedBox,
    bound: f64,
    incumbent: f64,
    settings: &BnbSettings,
    meter: &mut Meter,
    bounds: &mut StateBounds,
    cert: &mut Certificate,
) -> Option<LoadCut> {
    state_bounds_in(p, sb, bounds);
    let loads = rank_loads(p, bounds, |l, st| lp.pick_excess(l, st), settings.obbt_loads);
    let mut intervals = bounds.load.clone();
    let out = lp.obbt_loads(p, bounds, &loads, &mut intervals, incumbent, meter.time_left().as_secs_f64())?;
    cert.lp_iterations += out.iterations;
    cert.obbt_lps += out.lps;
    cert.loads_shrunk = out.shrunk;
    if out.shrunk == 0 {
        return Some(LoadCut { bound, r: None, intervals: None });
    }
    if !state_bounds_clamped(p, sb, Some(&intervals), bounds) {
        return None;
    }
    let cut = LoadCut { bound, r: None, intervals: Some(intervals) };
    if meter.out_of_time() || meter.next_iteration().is_err() {
        return Some(cut);
    }
    match lp.solve(p, bounds, meter.time_left().as_secs_f64()) {
        Some(sol) => {
            cert.lp_iterations += u64::from(sol.iterations);
            let b = bound.min(sol.bound);
            (b > incumbent).then_some(LoadCut { bound: b, r: Some(sol.r), ..cut })
        }
        None => Some(cut),
    }
}

/// Certifies `p` from the plan `start` within `budget` (its time; its iterations count
/// the LPs solved, the root's included) and `settings.max_nodes` nodes branched;
/// `progress` is called after every node. With no time at all it returns the start
/// plan with [`Status::TimeLimit`] and no bound; a problem whose relaxation is beyond
/// [`crate::solvers::relaxation::MAX_LP_ENTRIES`], with [`Status::InvalidInput`].
pub fn certify(
    p: &Problem,
    start: &[f64],
    budget: &Budget,
    settings: &BnbSettings,
    mut progress: Option<&mut dyn FnMut(&Progress)>,
) -> Certificate {
    let mut meter = Meter::start(budget);
    let mut ws = p.workspace();
    let mut first = start.to_vec();
    if first.len() != p.n_vars() {
        first = vec![0.0; p.n_vars()];
    }
    p.sanitize(&mut first);
    let mut inc = Incumbent { value: p.value(&first, &mut ws), plan: first.clone() };
    let mut cert = Certificate {
        plan: Vec::new(),
        value: f64::NEG_INFINITY,
        bound: None,
        gap: None,
        nodes: 0,
        open: 0,
        seconds: 0.0,
        root_bound: None,
        root_seconds: 0.0,
        lp_iterations: 0,
        lp_size: (0, 0, 0),
        lps: 0,
        obbt_lps: 0,
        loads_shrunk: 0,
        status: Status::Converged,
    };
    if let Err(why) = crate::solvers::relaxation::check_size(p) {
        cert.status = Status::InvalidInput(why);
        return finish(cert, inc, &meter, None);
    }
    if let Err(limit) = meter.next_iteration() {
        cert.status = limit.into();
        return finish(cert, inc, &meter, None);
    }
    local_solves(p, &first, settings, &meter, &mut inc, &mut ws);
    let mut lp = RelaxationLp::new(p, settings.tol, settings.margin);
    let mut bounds = StateBounds::default();
    let mut root_box = SpeedBox::reachable(p);
    root_box.propagate(p);
    state_bounds_in(p, &root_box, &mut bounds);
    let t_root = meter.elapsed();
    let root = lp.solve(p, &bounds, meter.time_left().as_secs_f64());
    cert.root_seconds = (meter.elapsed() - t_root).as_secs_f64();
    cert.lp_size = lp.size();
    let Some(root) = root else {
        cert.status = if meter.out_of_time() {
            Status::TimeLimit
        } else {
            Status::NumericalFailure("clarabel did not solve the root relaxation".into())
        };
        return finish(cert, inc, &meter, None);
    };
    cert.lp_iterations += u64::from(root.iterations);
    let lp_plan = plan_of(p, &root.r);
    inc.offer(p, lp_plan.clone(), &mut ws);
    local_solves(p, &lp_plan, settings, &meter, &mut inc, &mut ws);
    let root_bound = match tighten_node(
        p,
        &mut lp,
        root_box.clone(),
        root.bound,
        root.bound,
        inc.value,
        settings,
        &mut meter,
        &mut bounds,
        None,
        &mut cert.lp_iterations,
    ) {
        Some((sb, b, r)) => {
            root_box = sb;
            if let Some(r) = r {
                inc.offer(p, plan_of(p, &r), &mut ws);
            }
            b
        }
        None => inc.value,
    };
    let root_bound = if settings.obbt_steps > 0 && root_bound > inc.value {
        obbt_root(
            p,
            &mut lp,
            &mut root_box,
            root_bound,
            inc.value,
            settings,
            &mut meter,
            &mut bounds,
            &mut cert.lp_iterations,
            &mut cert.obbt_lps,
        )
        .map_or(inc.value, |(b, r)| {
            if let Some(r) = r {
                inc.offer(p, plan_of(p, &r), &mut ws);
            }
            b
        })
    } else {
        root_bound
    };
    let mut load_cut: Option<Vec<(f64, f64)>> = None;
    let root_bound = if settings.obbt_loads > 0 && root_bound > inc.value {
        match obbt_loads_root(p, &mut lp, &root_box, root_bound, inc.value, settings, &mut meter, &mut bounds, &mut cert) {
            Some(cut) => {
                if let Some(r) = cut.r {
                    inc.offer(p, plan_of(p, &r), &mut ws);
                }
                load_cut = cut.intervals;
                cut.bound
            }
            None => inc.value,
        }
    } else {
        root_bound
    };
    let cut = load_cut.as_deref();
    cert.root_seconds = (meter.elapsed() - t_root).as_secs_f64();
    cert.root_bound = Some(root_bound.max(inc.value));
    let mut next_id = 0u64;
    let mut heap = BinaryHeap::new();
    let branch = |lp: &RelaxationLp, sb: &SpeedBox, bounds: &StateBounds| {
        let violation = settings.branching == Branching::Violation;
        choose_step(sb, settings.min_width, |l| if violation { lp.violation(l, bounds) } else { 0.0 })
            .map(|l| (l, split_point(sb.r[l].0, sb.r[l].1)))
    };
    heap.push(Node { branch: branch(&lp, &root_box, &bounds), speeds: root_box, bound: root_bound, depth: 0, id: next_id });
    next_id += 1;
    // The node LPs: the root's, which solves every lower child, and a second one for the
    // upper children (made at the first branching), each with its state bounds.
    let mut lps = vec![lp];
    let mut kid_bounds = vec![bounds];
    // The largest bound of a node closed without branching (pruned, or too narrow to
    // branch): the certified bound never falls below it.
    let mut closed_max = f64::NEG_INFINITY;
    while let Some(top) = heap.peek() {
        let global = top.bound.max(closed_max);
        if let Some(cb) = progress.as_deref_mut() {
            cb(&Progress { nodes: cert.nodes, open: heap.len(), bound: global, value: inc.value, seconds: meter.elapsed().as_secs_f64() });
        }
        if relative_gap(global, inc.value) <= settings.gap {
            break;
        }
        if cert.nodes >= settings.max_nodes || meter.iterations_left() < 2 {
            cert.status = Status::IterationLimit;
            break;
        }
        if let Err(limit) = meter.check_time() {
            cert.status = limit.into();
            break;
        }
        let node = heap.pop().expect("peeked");
        if node.bound <= inc.value {
            closed_max = closed_max.max(node.bound);
            continue;
        }
        let Some((l, split)) = node.branch else {
            // Every interval is narrower than `min_width`: the node stays as it is.
            closed_max = closed_max.max(node.bound);
            continue;
        };
        cert.nodes += 1;
        let (a, b) = node.speeds.r[l];
        // The children whose box is not empty. Child `i` (0 below the split, 1 above) is
        // always solved by LP `i`, with its own state bounds: an LP's iterates depend on
        // the data it was set up and updated with, so this keeps the tree the same
        // whether the two are solved at once (`threads = 2`) or one after the other.
        if lps.len() < 2 {
            lps.push(RelaxationLp::new(p, settings.tol, settings.margin));
            kid_bounds.push(StateBounds::default());
        }
        // A child whose cut loads leave an interval empty holds no plan better than the
        // incumbent of the cut: it is dropped like an empty box.
        let mut kids = Vec::with_capacity(2);
        for (i, (lo, hi)) in [(a, split), (split, b)].into_iter().enumerate() {
            let mut sb = node.speeds.clone();
            sb.restrict(l, lo, hi);
            if sb.propagate(p) && state_bounds_clamped(p, &sb, cut, &mut kid_bounds[i]) {
                kids.push((i, sb));
            }
        }
        // Counted: two LPs were left when the node was taken.
        for _ in &kids {
            let _ = meter.next_iteration();
        }
        let pair = kids.len() == 2 && settings.threads > 1;
        let mut sols = [None, None];
        if pair {
            sols = solve_pair(p, &mut lps, &kid_bounds, meter.time_left().as_secs_f64());
        }
        for (k, mut sb) in kids {
            let child = if pair { sols[k].take() } else { lps[k].solve(p, &kid_bounds[k], meter.time_left().as_secs_f64()) };
            let (lp, bounds) = (&mut lps[k], &mut kid_bounds[k]);
            let (bound, br) = match child {
                Some(sol) => {
                    cert.lp_iterations += u64::from(sol.iterations);
                    let plan = plan_of(p, &sol.r);
                    if inc.offer(p, plan.clone(), &mut ws) && settings.local_on_improvement {
                        local_solves(p, &plan, settings, &meter, &mut inc, &mut ws);
                    }
                    let bound = sol.bound.min(node.bound);
                    match tighten_node(
                        p,
                        lp,
                        sb.clone(),
                        sol.bound,
                        bound,
                        inc.value,
                        settings,
                        &mut meter,
                        bounds,
                        cut,
                        &mut cert.lp_iterations,
                    ) {
                        Some((tight, b, r)) => {
                            sb = tight;
                            if let Some(r) = r {
                                inc.offer(p, plan_of(p, &r), &mut ws);
                            }
                            (b, branch(lp, &sb, bounds))
                        }
                        None => {
                            closed_max = closed_max.max(inc.value);
                            continue;
                        }
                    }
                }
                None if meter.out_of_time() => {
                    // Unsolved for lack of time: the child keeps its parent's bound.
                    (node.bound, None)
                }
                None => {
                    // A numerical failure: keep the parent's bound, branch on the widest.
                    (node.bound, choose_step(&sb, settings.min_width, |_| 0.0).map(|k| (k, split_point(sb.r[k].0, sb.r[k].1))))
                }
            };
            if bound <= inc.value {
                closed_max = closed_max.max(bound);
                continue;
            }
            heap.push(Node { speeds: sb, bound, depth: node.depth + 1, branch: br, id: next_id });
            next_id += 1;
        }
    }
    let open_max = heap.iter().map(|n| n.bound).fold(f64::NEG_INFINITY, f64::max);
    cert.open = heap.len();
    let bound = open_max.max(closed_max).max(inc.value);
    finish(cert, inc, &meter, Some(bound))
}

/// Solves the two children's LPs at once, child 0 on this thread and child 1 on a
/// scoped one, each with its own LP and bounds; a child whose solve panicked counts as
/// unsolved.
#[cfg(not(feature = "highs"))]
fn solve_pair(p: &Problem, lps: &mut [RelaxationLp], bounds: &[StateBounds], time_limit_s: f64) -> [Option<LpSolution>; 2] {
    let (first, second) = lps.split_at_mut(1);
    std::thread::scope(|scope| {
        let other = scope.spawn(|| second[0].solve(p, &bounds[1], time_limit_s));
        let mine = first[0].solve(p, &bounds[0], time_limit_s);
        [mine, other.join().unwrap_or(None)]
    })
}

/// With the feature `highs` an LP can hold a HiGHS model, whose handle is not `Send`, so
/// the two children are solved one after the other (the same bounds, on one thread).
#[cfg(feature = "highs")]
fn solve_pair(p: &Problem, lps: &mut [RelaxationLp], bounds: &[StateBounds], time_limit_s: f64) -> [Option<LpSolution>; 2] {
    let (first, second) = lps.split_at_mut(1);
    [first[0].solve(p, &bounds[0], time_limit_s), second[0].solve(p, &bounds[1], time_limit_s)]
}

fn finish(mut cert: Certificate, inc: Incumbent, meter: &Meter, bound: Option<f64>) -> Certificate {
    cert.seconds = meter.elapsed().as_secs_f64();
    // The meter counts the root LP, every node LP and re-solve.
    cert.lps = meter.iterations() + cert.obbt_lps;
    cert.value = inc.value;
    cert.plan = inc.plan;
    cert.bound = bound;
    cert.gap = bound.map(|b| relative_gap(b, cert.value));
    cert
}
