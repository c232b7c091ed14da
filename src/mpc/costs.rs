//! Operating costs of a single belt in the MPC objective (issue 17, item 2): the energy of
//! the drive as a function of speed and a wear penalty on speed changes, the terms the
//! network model has per belt ([`crate::network::Energy`]). Off by default; a [`Problem`]
//! without costs scores exactly as before.
//!
//! With speeds `r_0..r_{T-1}` (volumes per step) of a plan, `c = dx/dt` (m/s per volume
//! per step) and `v_k = c r_k`, the costs subtracted from `J` are
//!
//! - energy: `sum_k e (kw_idle + kw_per_m_s v_k + kw_per_m_s2 v_k^2) dt / 3600`, `e` the
//!   electricity price ($/kWh): each step is charged at the speed it is taken at;
//! - wear: `sum_{k=1}^{T-1} wear_per_m_s2 (v_k - v_{k-1})^2`: each change that reaches a
//!   step of the horizon (`u_{T-1}` reaches none and costs nothing, as it earns nothing).
//!
//! Usage: [`OperatingCosts::from_formulation`] (or [`OperatingCosts::new`]), then
//! [`Problem::set_costs`]; [`Problem::value`], the adjoint gradient and the Hessian-vector
//! products ([`super::gradient`], [`super::hessian`]) include them.
//!
//! [`Problem`]: super::Problem
//! [`Problem::set_costs`]: super::Problem::set_costs
//! [`Problem::value`]: super::Problem::value

use serde::Serialize;

use crate::formulation::Formulation;

/// Energy and wear costs of one belt in per-step units.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct OperatingCosts {
    /// Energy cost of one step at speed `r`: `e0 + e1 r + e2 r^2` ($, `r` in volumes per step).
    pub energy: [f64; 3],
    /// Wear cost per (volume per step)^2 of speed change ($).
    pub wear: f64,
}

impl OperatingCosts {
    /// The costs of a belt of volume length `dx_m` (m) stepped every `dt_s` (s) whose drive
    /// takes `kw_idle + kw_per_m_s v + kw_per_m_s2 v^2` kW at `v` m/s, at an electricity
    /// price of `electricity_per_kwh` ($/kWh), with a wear penalty of `wear_per_m_s2` $ per
    /// (m/s)^2 of speed change. `None` when every term is zero (costs off).
    pub fn new(electricity_per_kwh: f64, kw: [f64; 3], wear_per_m_s2: f64, dx_m: f64, dt_s: f64) -> Option<Self> {
        let c = dx_m / dt_s;
        let k = electricity_per_kwh * dt_s / 3600.0;
        let energy = [k * kw[0], k * kw[1] * c, k * kw[2] * c * c];
        let wear = wear_per_m_s2 * c * c;
        (energy.iter().any(|v| *v != 0.0) || wear != 0.0).then_some(OperatingCosts { energy, wear })
    }

    /// The costs of formulation `f` (`[costs]` and `[belt] energy`), `None` when off.
    pub fn from_formulation(f: &Formulation) -> Option<Self> {
        let costs = f.costs.clone().unwrap_or_default();
        let e = f.belt.energy.clone().unwrap_or_default();
        Self::new(costs.electricity_per_kwh, [e.kw_idle, e.kw_per_m_s, e.kw_per_m_s2], costs.wear_per_m_s2, f.dx_m(), f.belt.step_s)
    }

    /// Energy cost of one step at speed `r` ($) and its derivative in `r`.
    #[inline]
    pub fn energy(&self, r: f64) -> (f64, f64) {
        let [a, b, c] = self.energy;
        (a + b * r + c * r * r, b + 2.0 * c * r)
    }

    /// Total cost of the speeds `r_0..r_{T-1}` of a plan ($): energy of every step, wear of
    /// every change between them.
    pub fn of_speeds(&self, r: &[f64]) -> f64 {
        let mut total = 0.0;
        for (k, &rk) in r.iter().enumerate() {
            total += self.energy(rk).0;
            if k > 0 {
                let d = rk - r[k - 1];
                total += self.wear * d * d;
            }
        }
        total
    }

    /// `d cost / d r_k` of [`Self::of_speeds`] at speed index `k` of `r`.
    #[inline]
    pub fn derivative(&self, r: &[f64], k: usize) -> f64 {
        let mut d = self.energy(r[k]).1;
        if k > 0 {
            d += 2.0 * self.wear * (r[k] - r[k - 1]);
        }
        if k + 1 < r.len() {
            d -= 2.0 * self.wear * (r[k + 1] - r[k]);
        }
        d
    }
}
