//! What the network's controllers see: a camera and an extended Kalman filter on every
//! belt (the single-belt [`CameraEstimator`]), or the plant's true state.
//!
//! Usage: [`Sensing::cameras`] builds one camera formulation per belt from a
//! [`NetworkSpec`] (its `[camera]` and `[estimation]` sections); [`NetObserver::new`] makes
//! the filters, and after every plant step [`NetObserver::observe`] predicts and updates
//! them. Two views:
//!
//! - [`View::Network`] (the centralized controller): one global estimate. Each belt's
//!   infeed forecast is what the network model predicts from the estimate: the mean
//!   external feed plus the transfers from the estimated upstream belts and the estimated
//!   contents of the chutes ([`NetState::pending`]), which the estimate carries on.
//! - [`View::Belt`] (distributed and local controllers): each belt alone. Its forecast is
//!   its mean external feed plus the running mean of what its own filter estimated had
//!   arrived from upstream; the chutes are not estimated.
//!
//! Speeds are known (the drives report them): the estimate's speeds are the plant's.

use super::model::{NetModel, NetPlant, NetState};
use super::spec::NetworkSpec;
use crate::error::Result;
use crate::estimation::CameraEstimator;
use crate::formulation::Formulation;
use crate::model::{Model, StepAccount};
use crate::plant::Plant;

/// What a controller needs to see of the plant.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum View {
    /// The whole network jointly (one global estimate, chutes included).
    Network,
    /// Each belt on its own.
    Belt,
    /// Nothing but the belt speeds (a constant speed): no camera needed.
    Speeds,
}

/// How the controllers see the plant in a closed-loop run.
#[derive(Clone, Debug)]
pub enum Sensing {
    /// The plant's true state.
    Truth,
    /// A camera and a Kalman filter per belt.
    Cameras {
        /// One single-belt formulation per belt (camera window, noise, filter settings).
        belts: Vec<Formulation>,
        /// Mean external feed per belt and material (per-step units), as the controllers
        /// forecast it ([`NetworkSpec::mean_infeed`]).
        mean_ext: Vec<Vec<f64>>,
        /// Seed of the cameras' random draws (belt `b` draws from its own stream).
        seed: u64,
    },
}

impl Sensing {
    /// Cameras and filters on every belt of `spec`, their noise drawn from `seed`. The
    /// filters' infeed variance is scaled to each belt's mean inflow: what enters it at the
    /// initial speeds over two hours of the formulation's own infeed stream (its `seed`),
    /// the second hour ([`mean_inflow`]); fluctuations let some of every material through
    /// where the mean feed would not.
    pub fn cameras(spec: &NetworkSpec, seed: u64) -> Result<Self> {
        let model = spec.model();
        let mean_ext = spec.mean_infeed();
        let steps = (7200.0 / spec.step_s).ceil() as usize;
        let inflow = mean_inflow(&model, &spec.infeed(steps, spec.seed));
        let belts: Vec<Formulation> = (0..model.n_belts()).map(|b| spec.belt_formulation(b, &inflow[b])).collect();
        for f in &belts {
            f.validate()?;
            f.check_filter_size()?;
        }
        Ok(Sensing::Cameras { belts, mean_ext, seed })
    }
}

/// The mean quantity entering each belt per step (per material, per-step units): the
/// network at its initial speeds over the external infeed `ext` (one `steps * n` series
/// per belt, as [`NetworkSpec::infeed`] gives), averaged over the second half of the steps.
pub fn mean_inflow(model: &NetModel, ext: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let (n, nb) = (model.n_materials(), model.n_belts());
    let steps = ext.first().map_or(0, |e| e.len() / n.max(1));
    let mut plant = NetPlant::new(model, model.initial_state());
    let mut ext_k = vec![0.0; nb * n];
    let u = vec![0.0; nb];
    let mut sum = vec![vec![0.0; n]; nb];
    for k in 0..steps {
        for (b, e) in ext.iter().enumerate() {
            ext_k[b * n..(b + 1) * n].copy_from_slice(&e[k * n..(k + 1) * n]);
        }
        plant.advance(&ext_k, &u);
        if 2 * k >= steps {
            for (s, a) in sum.iter_mut().zip(&plant.account.belts) {
                s.iter_mut().zip(&a.infeed).for_each(|(s, v)| *s += v);
            }
        }
    }
    let count = (steps - steps.div_ceil(2)).max(1) as f64;
    sum.iter_mut().flatten().for_each(|v| *v /= count);
    sum
}

/// One belt of the plant as the camera sees it: its true binned state. The camera only
/// reads it; [`Plant::step`] does nothing and returns the plant's last account of the belt.
struct BeltTruth<'a> {
    model: &'a Model,
    x: &'a [f64],
    account: &'a StepAccount,
}

impl Plant for BeltTruth<'_> {
    fn model(&self) -> &Model {
        self.model
    }

    fn step(&mut self, _r: f64, _inflow: &[f64]) -> &StepAccount {
        self.account
    }

    fn binned_state(&self, out: &mut [f64]) {
        out.copy_from_slice(self.x);
    }
}

/// One camera and Kalman filter per belt, and the estimate of the network they give.
pub struct NetObserver {
    view: View,
    filters: Vec<CameraEstimator>,
    models: Vec<Model>,
    /// The estimate as a network (belts' estimates, speeds, chutes); advanced by the
    /// network model to forecast each belt's infeed in the [`View::Network`] view.
    shadow: NetPlant,
    /// Mean external feed, `B*n` belt-major (per-step units).
    mean_ext: Vec<f64>,
    /// Infeed forecast of each belt for the step being estimated.
    forecast: Vec<Vec<f64>>,
    /// Each belt's estimated infeed of the last step (the filter's posterior).
    inflow: Vec<Vec<f64>>,
    /// Running sum of the estimated arrivals from upstream, per belt ([`View::Belt`]).
    arrived: Vec<Vec<f64>>,
    steps: usize,
}

impl NetObserver {
    /// The filters of `belts` (one formulation per belt of `model`, as [`Sensing::cameras`]
    /// makes them) for a controller with view `view`; cameras draw from `seed`.
    pub fn new(model: &NetModel, belts: &[Formulation], mean_ext: &[Vec<f64>], view: View, seed: u64) -> Result<Self> {
        let n = model.n_materials();
        let filters = belts
            .iter()
            .enumerate()
            .map(|(b, f)| CameraEstimator::new(f, seed.wrapping_add((b as u64 + 1).wrapping_mul(0x2545_F491_4F6C_DD1D))))
            .collect::<Result<Vec<_>>>()?;
        Ok(NetObserver {
            view,
            filters,
            models: belts.iter().map(Formulation::model).collect(),
            shadow: NetPlant::new(model, model.initial_state()),
            mean_ext: mean_ext.iter().flatten().copied().collect(),
            forecast: vec![vec![0.0; n]; model.n_belts()],
            inflow: mean_ext.to_vec(),
            arrived: vec![vec![0.0; n]; model.n_belts()],
            steps: 0,
        })
    }

    /// Call after the plant stepped with every belt at speed `r_prev` (volumes per step)
    /// and then changed its speeds by `u`: forecasts each belt's infeed (see the module
    /// doc), predicts each filter, takes a frame of each belt and updates. No allocation
    /// on the `quantities` camera model.
    pub fn observe(&mut self, plant: &NetPlant, r_prev: &[f64], u: &[f64]) {
        let n = self.forecast.first().map_or(0, Vec::len);
        match self.view {
            View::Network => {
                for (s, &r) in self.shadow.state.belts.iter_mut().zip(r_prev) {
                    s.r = r;
                }
                self.shadow.advance(&self.mean_ext, u);
                for (f, a) in self.forecast.iter_mut().zip(&self.shadow.account.belts) {
                    f.copy_from_slice(&a.infeed);
                }
            }
            View::Belt | View::Speeds => {
                let count = self.steps.max(1) as f64;
                for ((f, mean), arrived) in self.forecast.iter_mut().zip(self.mean_ext.chunks_exact(n)).zip(&self.arrived) {
                    for ((f, m), a) in f.iter_mut().zip(mean).zip(arrived) {
                        *f = m + (a / count).max(0.0);
                    }
                }
            }
        }
        for (b, est) in self.filters.iter_mut().enumerate() {
            let truth = BeltTruth { model: &self.models[b], x: &plant.state.belts[b].x, account: &plant.account.belts[b] };
            let x = est.step(&truth, r_prev[b], &self.forecast[b]);
            let s = &mut self.shadow.state.belts[b];
            s.x.copy_from_slice(x);
            s.r = plant.state.belts[b].r;
            self.inflow[b].copy_from_slice(est.last_infeed());
            for i in 0..n {
                self.arrived[b][i] += self.inflow[b][i] - self.mean_ext[b * n + i];
            }
        }
        self.steps += 1;
    }

    /// The estimate of the network: each belt's filter estimate and the plant's speeds; in
    /// the [`View::Network`] view also the estimated contents of the chutes (zero otherwise).
    pub fn state(&self) -> &NetState {
        &self.shadow.state
    }

    /// Each belt's estimated infeed of the last step (per material, per-step units).
    pub fn inflow(&self) -> &[Vec<f64>] {
        &self.inflow
    }

    /// The mean external feed the filters assume (`B*n`, belt-major, per-step units).
    pub fn mean_ext(&self) -> &[f64] {
        &self.mean_ext
    }

    /// The filter of belt `b`.
    pub fn filter(&self, b: usize) -> &CameraEstimator {
        &self.filters[b]
    }
}
