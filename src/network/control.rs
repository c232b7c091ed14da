//! Controllers of a network and its closed loop on the simulated plant ([`NetPlant`]).
//!
//! Every controller sees the plant through a [`Seen`]: the state (the estimate of the
//! cameras and Kalman filters of [`super::observe`], or the true state), what entered each
//! belt in the last step and the external feed known of it, and writes one speed change
//! per belt:
//!
//! - [`CentralMpc`]: one MPC over all belts jointly on the global state (one global
//!   estimate), including what is in transit, with the mean external infeed as forecast;
//!   its solver is the projected L-BFGS ([`NetSolver`], the default), the speed-space
//!   solver ([`NetSpeedSolver`]) or SCP ([`NetScpSolver`]), see [`CentralSolver`];
//! - [`DistributedMpc`]: one MPC per belt on its own belt's state alone; its infeed
//!   forecast is its mean external feed plus the running mean of what has arrived from
//!   upstream so far; what it passes on is not lost to it; no coordination;
//! - [`LocalRules`]: the per-station rule of the single belt ([`local_target`]) on each belt;
//! - [`ConstantSpeeds`]: a constant speed per belt (the constant twin holds the initial
//!   speeds; [`best_constant`] searches the best constant per belt in hindsight).
//!
//! [`run_with`] drives one of them over a seeded infeed, with cameras and filters or on the
//! true state ([`Sensing`]), and returns the run's totals and traces; [`run`] is the
//! true-state run.

#![allow(clippy::needless_range_loop)] // index loops over several parallel arrays read clearer

use std::time::Duration;

use super::model::{NetModel, NetPlant, NetState};
use super::observe::{NetObserver, Sensing, View};
use super::scp::{NetScpSettings, NetScpSolver};
use super::solver::{NetProblem, NetSolveReport, NetSolver};
use super::speed::NetSpeedSolver;
use crate::error::{Error, Result};
use crate::model::Model;
use crate::mpc::Budget;
use crate::solvers::local_target;

/// What a controller sees of the plant before it decides.
#[derive(Clone, Copy, Debug)]
pub struct Seen<'a> {
    /// The network.
    pub model: &'a NetModel,
    /// Its state after the last step: estimated, or true.
    pub state: &'a NetState,
    /// What entered each belt in the last step (per material, per-step units): estimated
    /// by the belt's filter, or true.
    pub inflow: &'a [Vec<f64>],
    /// The external feed of the last step as known (`B*n`, belt-major): its mean when
    /// estimated, the true feed otherwise.
    pub ext: &'a [f64],
}

/// A controller of every belt of a network.
pub trait NetController {
    /// Name for tables.
    fn name(&self) -> &str;
    /// What it needs to see (the estimator it is given in a run with cameras).
    fn view(&self) -> View {
        View::Belt
    }
    /// The speed changes of all belts for the next step (into `u`, one per belt), given what
    /// is seen of the plant after the last step.
    fn decide(&mut self, seen: &Seen<'_>, u: &mut [f64]);
}

/// Copies `from` into `to` without allocating (same sizes).
fn copy_state(from: &NetState, to: &mut NetState) {
    for (a, b) in to.belts.iter_mut().zip(&from.belts) {
        a.x.copy_from_slice(&b.x);
        a.r = b.r;
    }
    for (a, b) in to.pending.iter_mut().zip(&from.pending) {
        a.copy_from_slice(b);
    }
}

/// Shifts each belt's plan one step (belt-major, horizon `t`), holding the last change at 0.
fn shift_plan(plan: &mut [f64], t: usize) {
    for block in plan.chunks_exact_mut(t) {
        block.copy_within(1.., 0);
        block[t - 1] = 0.0;
    }
}

fn budget(iterations: usize) -> Budget {
    // An iteration budget only, so that runs repeat to the bit; the deadline is a backstop.
    Budget { max_iterations: iterations, max_time: Duration::from_secs(60) }
}

/// Which solver the centralized MPC runs on the joint problem.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum CentralSolver {
    /// Projected L-BFGS over the speed changes ([`NetSolver`]); the default.
    #[default]
    Lbfgs,
    /// Spectral projected gradient over the speeds ([`NetSpeedSolver`]).
    Speed,
    /// Sequential convex programming ([`NetScpSolver`], default settings, its L-BFGS
    /// warm-up included).
    Scp,
}

impl CentralSolver {
    /// Every name, in the order of the variants.
    pub const NAMES: [&'static str; 3] = ["lbfgs", "speed", "scp"];

    /// The solver of a name (`lbfgs`, `speed`, `scp`); errors name `field`.
    pub fn parse(name: &str, field: &str) -> Result<Self> {
        match name {
            "lbfgs" => Ok(CentralSolver::Lbfgs),
            "speed" => Ok(CentralSolver::Speed),
            "scp" => Ok(CentralSolver::Scp),
            other => Err(Error::invalid(field, format!("`{other}` is not one of lbfgs, speed, scp"))),
        }
    }

    /// Its name.
    pub fn name(self) -> &'static str {
        Self::NAMES[self as usize]
    }
}

/// The solver of a [`CentralMpc`], with its memory.
enum Central {
    Lbfgs(Box<NetSolver>),
    Speed(Box<NetSpeedSolver>),
    Scp(Box<NetScpSolver>),
}

impl Central {
    fn solve(&mut self, p: &NetProblem, start: &[f64], budget: &Budget) -> NetSolveReport {
        match self {
            Central::Lbfgs(s) => s.solve(p, start, budget),
            Central::Speed(s) => s.solve(p, start, budget),
            Central::Scp(s) => s.solve(p, start, budget),
        }
    }
}

/// Centralized MPC: all speeds jointly on the true global state.
pub struct CentralMpc {
    problem: NetProblem,
    solver: Central,
    plan: Vec<f64>,
    iterations: usize,
    /// Iterations of the last solve.
    pub last_iterations: usize,
}

impl CentralMpc {
    /// The MPC of `model` over `horizon` steps with `iterations` per solve; `mean_ext` is the
    /// mean external infeed per belt and material (per step). Solves with [`NetSolver`].
    pub fn new(model: &NetModel, mean_ext: &[Vec<f64>], horizon: usize, iterations: usize) -> Self {
        Self::with_solver(model, mean_ext, horizon, iterations, CentralSolver::Lbfgs)
    }

    /// As [`Self::new`], solving with `which`.
    pub fn with_solver(model: &NetModel, mean_ext: &[Vec<f64>], horizon: usize, iterations: usize, which: CentralSolver) -> Self {
        let n = model.n_materials();
        let mut ext = vec![0.0; model.n_belts() * horizon * n];
        for (b, mean) in mean_ext.iter().enumerate() {
            for k in 0..horizon {
                ext[(b * horizon + k) * n..(b * horizon + k + 1) * n].copy_from_slice(mean);
            }
        }
        let problem = NetProblem { model: model.clone(), start: model.initial_state(), ext, horizon };
        let solver = match which {
            CentralSolver::Lbfgs => Central::Lbfgs(Box::new(NetSolver::new(&problem))),
            CentralSolver::Speed => Central::Speed(Box::new(NetSpeedSolver::new(&problem))),
            CentralSolver::Scp => Central::Scp(Box::new(NetScpSolver::new(NetScpSettings::default()).expect("default settings are valid"))),
        };
        CentralMpc { plan: vec![0.0; problem.n_vars()], problem, solver, iterations, last_iterations: 0 }
    }
}

impl NetController for CentralMpc {
    fn name(&self) -> &str {
        "centralized"
    }

    fn view(&self) -> View {
        View::Network
    }

    fn decide(&mut self, seen: &Seen<'_>, u: &mut [f64]) {
        copy_state(seen.state, &mut self.problem.start);
        let report = self.solver.solve(&self.problem, &self.plan, &budget(self.iterations));
        self.last_iterations = report.iterations;
        self.plan.copy_from_slice(&report.plan);
        let t = self.problem.horizon;
        for (b, v) in u.iter_mut().enumerate() {
            *v = self.plan[b * t];
        }
        shift_plan(&mut self.plan, t);
    }
}

/// One belt's MPC of [`DistributedMpc`].
struct BeltMpc {
    problem: NetProblem,
    solver: NetSolver,
    plan: Vec<f64>,
    mean_ext: Vec<f64>,
    arrived: Vec<f64>,
}

/// Distributed MPC: one MPC per belt, each on its own state, no coordination.
pub struct DistributedMpc {
    belts: Vec<BeltMpc>,
    steps: usize,
    iterations: usize,
}

impl DistributedMpc {
    /// One MPC per belt of `model` (see the module doc).
    pub fn new(model: &NetModel, mean_ext: &[Vec<f64>], horizon: usize, iterations: usize) -> Self {
        let n = model.n_materials();
        let belts = (0..model.n_belts())
            .map(|b| {
                let single = model.single(b);
                let problem = NetProblem { start: single.initial_state(), model: single, ext: vec![0.0; horizon * n], horizon };
                let solver = NetSolver::new(&problem);
                BeltMpc { plan: vec![0.0; horizon], problem, solver, mean_ext: mean_ext[b].clone(), arrived: vec![0.0; n] }
            })
            .collect();
        DistributedMpc { belts, steps: 0, iterations }
    }
}

impl NetController for DistributedMpc {
    fn name(&self) -> &str {
        "distributed"
    }

    fn decide(&mut self, seen: &Seen<'_>, u: &mut [f64]) {
        let (n, ext) = (seen.model.n_materials(), seen.ext);
        self.steps += 1;
        for (b, mpc) in self.belts.iter_mut().enumerate() {
            // What arrived from upstream in the last step: the belt's infeed less its feed.
            let entered = &seen.inflow[b];
            for i in 0..n {
                mpc.arrived[i] += entered[i] - ext[b * n + i];
            }
            let count = self.steps as f64;
            for chunk in mpc.problem.ext.chunks_exact_mut(n) {
                for i in 0..n {
                    chunk[i] = mpc.mean_ext[i] + (mpc.arrived[i] / count).max(0.0);
                }
            }
            let s = &seen.state.belts[b];
            mpc.problem.start.belts[0].x.copy_from_slice(&s.x);
            mpc.problem.start.belts[0].r = s.r;
            let report = mpc.solver.solve(&mpc.problem, &mpc.plan, &budget(self.iterations));
            mpc.plan.copy_from_slice(&report.plan);
            u[b] = mpc.plan[0];
            let t = mpc.problem.horizon;
            shift_plan(&mut mpc.plan, t);
        }
    }
}

/// The per-station rule on every belt: the speed at which no station in front of its load
/// would be over capacity, approached within the rate limits.
pub struct LocalRules {
    models: Vec<Model>,
}

impl LocalRules {
    /// The rules of every belt of `model`.
    pub fn new(model: &NetModel) -> Self {
        let models = model
            .belts
            .iter()
            .map(|b| Model {
                materials: model.materials.clone(),
                belt: b.belt.clone(),
                economics: model.economics.clone(),
                dx_m: b.dx_m,
                dt_s: model.dt_s,
            })
            .collect();
        LocalRules { models }
    }
}

impl NetController for LocalRules {
    fn name(&self) -> &str {
        "local"
    }

    fn decide(&mut self, seen: &Seen<'_>, u: &mut [f64]) {
        for (b, m) in self.models.iter().enumerate() {
            let s = &seen.state.belts[b];
            u[b] = (local_target(m, &s.x) - s.r).clamp(m.belt.u_min, m.belt.u_max);
        }
    }
}

/// A constant speed per belt (volumes per step), approached within the rate limits.
pub struct ConstantSpeeds {
    name: String,
    /// Target speed of each belt (volumes per step).
    pub target: Vec<f64>,
}

impl ConstantSpeeds {
    /// Holds `target` (clamped to each belt's limits); `name` labels it in tables.
    pub fn new(model: &NetModel, target: &[f64], name: &str) -> Self {
        let target = model.belts.iter().zip(target).map(|(b, r)| r.clamp(b.belt.r_min, b.belt.r_max)).collect();
        ConstantSpeeds { name: name.to_string(), target }
    }

    /// The constant twin: every belt at its initial speed.
    pub fn twin(model: &NetModel) -> Self {
        let r: Vec<f64> = model.belts.iter().map(|b| b.r_initial).collect();
        Self::new(model, &r, "constant")
    }
}

impl NetController for ConstantSpeeds {
    fn name(&self) -> &str {
        &self.name
    }

    fn view(&self) -> View {
        View::Speeds
    }

    fn decide(&mut self, seen: &Seen<'_>, u: &mut [f64]) {
        for (b, nb) in seen.model.belts.iter().enumerate() {
            let r = seen.state.belts[b].r;
            u[b] = (self.target[b] - r).clamp(nb.belt.u_min, nb.belt.u_max);
        }
    }
}

/// What one closed-loop run gave.
#[derive(Clone, Debug, Default)]
pub struct RunResult {
    /// Controller name.
    pub controller: String,
    /// Total value over the run ($), costs included.
    pub profit: f64,
    /// Sold per material (units).
    pub sold: Vec<f64>,
    /// Left the line unsorted per material (units).
    pub left: Vec<f64>,
    /// External infeed per material (units).
    pub fed: Vec<f64>,
    /// Energy cost ($).
    pub energy: f64,
    /// Wear cost ($).
    pub wear: f64,
    /// Largest mass-balance residual over the run, relative to what was fed (fed + start =
    /// sold + left + on belts + in transit).
    pub balance_error: f64,
    /// Speed of each belt at each step (m/s), belt-major `B * steps`.
    pub speeds: Vec<f64>,
    /// Step values ($), one per step.
    pub values: Vec<f64>,
    /// Mean load over capacity of each station, per belt then station.
    pub station_use: Vec<Vec<f64>>,
    /// Mean MPC iterations per step (0 for the rules).
    pub iterations: f64,
    /// Quantity picked by each station at each step (units), station-major `S * steps`,
    /// the stations of every belt in belt order.
    pub picked: Vec<f64>,
}

/// Runs `ctl` on the plant of `model` from its initial state over the external infeed
/// `ext` (one `steps * n` series per belt, as [`super::NetworkSpec::infeed`] gives), the
/// controller seeing the true state.
pub fn run(model: &NetModel, ext: &[Vec<f64>], steps: usize, ctl: &mut dyn NetController) -> RunResult {
    run_with(model, ext, steps, ctl, &Sensing::Truth).expect("a true-state run builds no filter")
}

/// [`run`] with the controller seeing the plant as `sensing` says: the true state, or the
/// estimate of one camera and Kalman filter per belt ([`NetObserver`], with the view the
/// controller asks for; a constant speed needs no camera). Errors if a filter cannot be
/// built (too large).
pub fn run_with(model: &NetModel, ext: &[Vec<f64>], steps: usize, ctl: &mut dyn NetController, sensing: &Sensing) -> Result<RunResult> {
    let n = model.n_materials();
    let nb = model.n_belts();
    let mut plant = NetPlant::new(model, model.initial_state());
    let mut observer = match sensing {
        Sensing::Cameras { belts, mean_ext, seed } if ctl.view() != View::Speeds => {
            Some(NetObserver::new(model, belts, mean_ext, ctl.view(), *seed)?)
        }
        _ => None,
    };
    let mut ext_k = vec![0.0; nb * n];
    let mut u = vec![0.0; nb];
    let mut r_prev = vec![0.0; nb];
    let mut inflow = vec![vec![0.0; n]; nb];
    let n_stations: usize = model.belts.iter().map(|b| b.belt.stations.len()).sum();
    let mut res = RunResult {
        controller: ctl.name().to_string(),
        sold: vec![0.0; n],
        left: vec![0.0; n],
        fed: vec![0.0; n],
        speeds: vec![0.0; nb * steps],
        values: vec![0.0; steps],
        station_use: model.belts.iter().map(|b| vec![0.0; b.belt.stations.len()]).collect(),
        picked: vec![0.0; n_stations * steps],
        ..Default::default()
    };
    let total = |p: &NetPlant, i: usize| p.state.on_belts(i, n) + p.state.in_transit(i, n);
    let start: Vec<f64> = (0..n).map(|i| total(&plant, i)).collect();
    // The controller decides before each step, from the plant as it is (and, at step 0, no
    // infeed yet).
    for k in 0..steps {
        let seen = match &observer {
            Some(o) => Seen { model, state: o.state(), inflow: o.inflow(), ext: o.mean_ext() },
            None => {
                for (q, a) in inflow.iter_mut().zip(&plant.account.belts) {
                    q.copy_from_slice(&a.infeed);
                }
                Seen { model, state: &plant.state, inflow: &inflow, ext: &ext_k }
            }
        };
        ctl.decide(&seen, &mut u);
        for b in 0..nb {
            ext_k[b * n..(b + 1) * n].copy_from_slice(&ext[b][k * n..(k + 1) * n]);
            r_prev[b] = plant.state.belts[b].r;
            res.speeds[b * steps + k] = model.speed_m_s(b, r_prev[b]);
        }
        let v = plant.advance(&ext_k, &u);
        if let Some(o) = &mut observer {
            o.observe(&plant, &r_prev, &u);
        }
        res.values[k] = v;
        res.profit += v;
        let a = &plant.account;
        for i in 0..n {
            res.sold[i] += a.sold[i];
            res.left[i] += a.left[i];
            res.fed[i] += a.fed[i];
        }
        res.energy += a.energy;
        res.wear += a.wear;
        let mut g = 0;
        for (b, nbelt) in model.belts.iter().enumerate() {
            for (j, st) in nbelt.belt.stations.iter().enumerate() {
                if st.capacity > 0.0 {
                    res.station_use[b][j] += a.belts[b].load[j] / st.capacity / steps as f64;
                }
                res.picked[g * steps + k] = a.belts[b].picked[j];
                g += 1;
            }
        }
        for i in 0..n {
            let lhs = res.fed[i] + start[i];
            let rhs = res.sold[i] + res.left[i] + total(&plant, i);
            res.balance_error = res.balance_error.max((lhs - rhs).abs() / lhs.abs().max(1.0));
        }
    }
    Ok(res)
}

/// The best constant speed per belt in hindsight on `ext`: a coordinate search over a grid
/// of `grid` speeds per belt (each belt in turn, `sweeps` passes, from the initial speeds),
/// scoring whole closed-loop runs. Returns the speeds (volumes per step) and their profit.
pub fn best_constant(model: &NetModel, ext: &[Vec<f64>], steps: usize, grid: usize, sweeps: usize) -> (Vec<f64>, f64) {
    let mut best: Vec<f64> = model.belts.iter().map(|b| b.r_initial).collect();
    let score = |r: &[f64]| run(model, ext, steps, &mut ConstantSpeeds::new(model, r, "best-constant")).profit;
    let mut best_v = score(&best);
    let grid = grid.max(2);
    for _ in 0..sweeps {
        let mut moved = false;
        for b in 0..model.n_belts() {
            let (lo, hi) = (model.belts[b].belt.r_min, model.belts[b].belt.r_max);
            for g in 0..grid {
                let r = lo + (hi - lo) * g as f64 / (grid - 1) as f64;
                if r == best[b] {
                    continue;
                }
                let mut trial = best.clone();
                trial[b] = r;
                let v = score(&trial);
                if v > best_v {
                    best_v = v;
                    best = trial;
                    moved = true;
                }
            }
        }
        if !moved {
            break;
        }
    }
    (best, best_v)
}
