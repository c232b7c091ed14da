//! The columns of one belt's block of the LP ([`Cols`]) and what its objective pays for
//! them ([`Pricing`]).

use crate::model::InfeedMode;
use crate::mpc::Problem;
use crate::solvers::scp::lin::Layout;

/// Column offsets of one belt's block of the LP (absolute: the block starts at `base`).
#[derive(Clone, Debug)]
pub(crate) struct Cols {
    pub(super) base: usize,
    pub(super) nd: usize,
    pub(super) s_lo: usize,
    pub(super) s_hi: usize,
    pub(super) ntr: usize,
    pub(super) m: usize,
    pub(super) w0: usize,
    pub(super) x0: usize,
    pub(super) xt0: usize,
    pub(super) z0: usize,
    pub(super) p0: usize,
    pub(super) per_pick: usize,
    pub(super) pick_off: Vec<usize>,
    pub(super) a0: usize,
    pub(super) na: usize,
    pub(super) mm0: usize,
    pub(super) n_st: usize,
    /// Energy epigraph columns `E_l`, `l = 1..T-1` (costs with a quadratic term).
    pub(super) e0: Option<usize>,
    /// Wear epigraph columns `W_l`, `l = 1..T-1` (costs with wear).
    pub(super) wr0: Option<usize>,
    /// One past the block's last column.
    pub(crate) ncols: usize,
}

impl Cols {
    /// Column of the speed `r_l`, `l = 1..T-1`.
    #[inline]
    pub(crate) fn r(&self, l: usize) -> usize {
        self.base + l - 1
    }
    #[inline]
    pub(super) fn w(&self, l: usize, s: usize) -> usize {
        self.w0 + (l - 1) * self.ns() + (s - self.s_lo)
    }
    /// Number of integer shifts.
    #[inline]
    pub(crate) fn ns(&self) -> usize {
        self.s_hi - self.s_lo + 1
    }
    #[inline]
    pub(super) fn x(&self, l: usize, k: usize, j: usize) -> usize {
        self.x0 + ((l - 1) * self.ntr + k) * self.m + j
    }
    #[inline]
    pub(super) fn xt(&self, l: usize, k: usize, j: usize) -> usize {
        self.xt0 + (l * self.ntr + k) * self.m + j
    }
    /// Column of the product `z_{l,s,k,j}`.
    #[inline]
    pub(crate) fn z(&self, l: usize, s: usize, k: usize, j: usize) -> usize {
        self.z0 + (((l - 1) * self.ns() + (s - self.s_lo)) * self.ntr + k) * self.m + j
    }
    /// Column of the pick `pi_{l,st,j}` (`first` the station's first volume).
    #[inline]
    pub(crate) fn p(&self, l: usize, st: usize, first: usize, j: usize) -> usize {
        self.p0 + l * self.per_pick + self.pick_off[st] + (j - first)
    }
    /// Column of the metered share `a_{l,j}`.
    #[inline]
    pub(crate) fn a(&self, l: usize, j: usize) -> usize {
        self.a0 + (l - 1) * self.na + j
    }
    #[inline]
    pub(super) fn mm(&self, l: usize, st: usize) -> usize {
        self.mm0 + l * self.n_st + st
    }
    /// Smallest and largest integer shift.
    pub(crate) fn shifts(&self) -> (usize, usize) {
        (self.s_lo, self.s_hi)
    }
    /// Number of metered shares per step.
    pub(crate) fn n_shares(&self) -> usize {
        self.na
    }
}

/// The columns of the relaxation of `p` with layout `lay`, starting at column `base`.
pub(crate) fn cols_of(p: &Problem, lay: &Layout, base: usize) -> Cols {
    let belt = &p.instance.model.belt;
    let (m, t) = (lay.m, lay.t);
    let nd = t.saturating_sub(1);
    let s_lo = belt.r_min.floor() as usize;
    let s_hi = (belt.r_max.ceil() as usize).min(m);
    let ns = s_hi - s_lo + 1;
    let ntr = lay.tracked.len();
    let w0 = base + nd;
    let x0 = w0 + nd * ns;
    let xt0 = x0 + t * ntr * m;
    let z0 = xt0 + t * ntr * m;
    let per_pick: usize = lay.stations.iter().map(|s| s.2 - s.1).sum();
    let pick_off = lay
        .stations
        .iter()
        .scan(0, |acc, s| {
            let o = *acc;
            *acc += s.2 - s.1;
            Some(o)
        })
        .collect();
    let p0 = z0 + nd * ns * ntr * m;
    let na = if belt.infeed_mode == InfeedMode::Metered { (belt.r_max.ceil() as usize).clamp(1, m) } else { 0 };
    let a0 = p0 + t * per_pick;
    let mm0 = a0 + nd * na;
    let n_st = lay.stations.len();
    let mut ncols = mm0 + t * n_st;
    let (mut e0, mut wr0) = (None, None);
    if let Some(costs) = p.costs() {
        if costs.energy[2] > 0.0 {
            e0 = Some(ncols);
            ncols += nd;
        }
        if costs.wear > 0.0 {
            wr0 = Some(ncols);
            ncols += nd;
        }
    }
    Cols { base, nd, s_lo, s_hi, ntr, m, w0, x0, xt0, z0, p0, per_pick, pick_off, a0, na, mm0, n_st, e0, wr0, ncols }
}

/// What the objective pays for one belt's streams: per station the price of a unit it
/// picks, per material the cost of a unit of its discharge (used for targeted materials),
/// and whether the tipping fee on its infeed is counted ($ per unit).
#[derive(Clone, Debug)]
pub(crate) struct Pricing {
    /// Per station ($/unit picked).
    pub(crate) station: Vec<f64>,
    /// Per material ($/unit discharged).
    pub(crate) loss: Vec<f64>,
    /// Whether the block's objective counts the tipping fee on the infeed.
    pub(crate) tipping: bool,
}

impl Pricing {
    /// A single belt's: station prices, opportunity costs, tipping fee.
    pub(crate) fn single(p: &Problem) -> Self {
        let model = &p.instance.model;
        let econ = &model.economics;
        Pricing {
            station: model.belt.stations.iter().map(|s| econ.price[s.material]).collect(),
            loss: econ.opportunity_cost.clone(),
            tipping: true,
        }
    }
}
