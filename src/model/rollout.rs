//! Rollouts: the step model applied over a horizon of speed changes.

use serde::Serialize;

use super::{Model, State, StepAccount};

/// Working memory of a rollout, allocated once per model size and reused.
#[derive(Clone, Debug)]
pub struct Workspace {
    /// The state being advanced (material-major, `n*m`).
    pub x: Vec<f64>,
    /// The state being written by a step; swapped with `x` after it.
    next: Vec<f64>,
    /// The account of the last step.
    pub acc: StepAccount,
}

impl Workspace {
    /// Memory for rollouts of `model`.
    pub fn new(model: &Model) -> Self {
        Workspace {
            x: vec![0.0; model.state_len()],
            next: vec![0.0; model.state_len()],
            acc: StepAccount::new(model.n_materials(), model.belt.stations.len()),
        }
    }

    /// Whether this memory has the sizes rollouts of `model` need (state, materials and
    /// stations): a workspace kept across calls must be rebuilt when it does not.
    pub fn fits(&self, model: &Model) -> bool {
        self.x.len() == model.state_len()
            && self.acc.infeed.len() == model.n_materials()
            && self.acc.load.len() == model.belt.stations.len()
    }

    /// Advances `self.x` by one step at speed `r` with infeed `inflow` (one per material);
    /// returns the step value and leaves the account in `self.acc`.
    #[inline]
    pub fn step(&mut self, model: &Model, r: f64, inflow: &[f64]) -> f64 {
        let v = model.belt.step(&model.economics, &self.x, &mut self.next, r, inflow, &mut self.acc);
        std::mem::swap(&mut self.x, &mut self.next);
        v
    }
}

/// Per-step record of a rollout, for reports and tests.
#[derive(Clone, Debug, Default, Serialize)]
pub struct RolloutTrace {
    /// Speed used in each step (volumes per step).
    pub r: Vec<f64>,
    /// Account of each step.
    pub steps: Vec<StepAccount>,
    /// Terminal value added after the last step ($).
    pub terminal: f64,
    /// Total value `J` ($).
    pub total: f64,
}

/// Scores the speed changes `u` (length `T`) from `start` with infeed `inflow` (`T*n`,
/// step-major) on the true model: `J = sum_l R_l (+ terminal . x_T)`.
///
/// Step `l` moves the belt at `r_l`; `r_{l+1} = clamp(r_l + u_l)`, so `u[T-1]` reaches no
/// step value. `terminal`, if given, prices what is left on the belt per unit
/// (material-major, `n*m`). No allocation: `ws` holds all working memory.
pub fn rollout(model: &Model, start: &State, u: &[f64], inflow: &[f64], terminal: Option<&[f64]>, ws: &mut Workspace) -> f64 {
    let n = model.n_materials();
    let steps = inflow.len() / n;
    debug_assert_eq!(u.len(), steps, "one speed change per step");
    ws.x.copy_from_slice(&start.x);
    let mut r = start.r;
    let mut total = 0.0;
    for (l, q) in inflow.chunks_exact(n).enumerate() {
        total += ws.step(model, r, q);
        r = model.belt.next_speed(r, u[l]);
    }
    if let Some(t) = terminal {
        total += t.iter().zip(&ws.x).map(|(a, b)| a * b).sum::<f64>();
    }
    total
}

/// [`rollout`] that also records every step; allocates the trace.
pub fn rollout_traced(
    model: &Model,
    start: &State,
    u: &[f64],
    inflow: &[f64],
    terminal: Option<&[f64]>,
    ws: &mut Workspace,
) -> RolloutTrace {
    let n = model.n_materials();
    ws.x.copy_from_slice(&start.x);
    let mut r = start.r;
    let mut trace = RolloutTrace::default();
    for (l, q) in inflow.chunks_exact(n).enumerate() {
        trace.total += ws.step(model, r, q);
        trace.r.push(r);
        trace.steps.push(ws.acc.clone());
        r = model.belt.next_speed(r, u[l]);
    }
    if let Some(t) = terminal {
        trace.terminal = t.iter().zip(&ws.x).map(|(a, b)| a * b).sum::<f64>();
        trace.total += trace.terminal;
    }
    trace
}
