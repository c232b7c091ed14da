//! The record of a closed-loop run: one row per step, and the run's aggregates.

use serde::{Deserialize, Serialize};

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

/// One step of a closed-loop run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepLog {
    /// Step index.
    pub step: usize,
    /// Belt speed during the step (m/s).
    pub speed_m_s: f64,
    /// Load in front of each station before it picked (units).
    pub loads: Vec<f64>,
    /// Picked per station (units).
    pub picked: Vec<f64>,
    /// True step value ($): the plant's sorting value, before operating costs.
    pub value: f64,
    /// Operating cost of the step ($): the drive's energy at the step's speed and the wear
    /// of the change from the step before ([`crate::mpc::OperatingCosts`]); 0, and absent
    /// from the JSON, when the formulation has no costs.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub operating_cost: f64,
    /// Wall time of the controller's solve at this step (s); 0 for rules without a solve.
    pub solve_time_s: f64,
    /// The solver's status as [`crate::mpc::Status`] displays it (`converged`,
    /// `time-limit`, `numerical-failure: why`, ...; `budget-reached` and `failed: why` in
    /// older logs), or `none`.
    pub status: String,
    /// Solver iterations at this step.
    pub iterations: usize,
    /// The fallback the controller used at this step, `reason->action`
    /// ([`crate::control::FallbackUse`]); `None` (absent from the JSON) when it used its
    /// own decision.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fallback: Option<String>,
}

/// A closed-loop run of one controller on one formulation and seed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunLog {
    /// Controller name (`mpc:lbfgs-adjoint`, `constant`, `best-constant`, `local`...).
    pub controller: String,
    /// Formulation name.
    pub formulation: String,
    /// Seed of the infeed (and every other stream).
    pub seed: u64,
    /// Step length (s).
    pub dt_s: f64,
    /// The steps.
    pub steps: Vec<StepLog>,
}

impl RunLog {
    /// Simulated time (h).
    pub fn hours(&self) -> f64 {
        self.steps.len() as f64 * self.dt_s / 3600.0
    }

    /// Total true value ($), net of the operating costs.
    pub fn total_value(&self) -> f64 {
        self.steps.iter().map(|s| s.value - s.operating_cost).sum()
    }

    /// Profit rate ($/h).
    pub fn profit_rate(&self) -> f64 {
        let h = self.hours();
        if h > 0.0 {
            self.total_value() / h
        } else {
            0.0
        }
    }

    /// Average belt speed (m/s).
    pub fn average_speed_m_s(&self) -> f64 {
        if self.steps.is_empty() {
            return 0.0;
        }
        self.steps.iter().map(|s| s.speed_m_s).sum::<f64>() / self.steps.len() as f64
    }

    /// Mean solver iterations per step (0 for a controller that solves nothing): a measure
    /// of the solve effort that, unlike the solve times, does not depend on the machine.
    pub fn iterations_per_step(&self) -> f64 {
        if self.steps.is_empty() {
            return 0.0;
        }
        self.steps.iter().map(|s| s.iterations as f64).sum::<f64>() / self.steps.len() as f64
    }

    /// Quantile `q` in `[0, 1]` of the per-step solve times (s), nearest rank
    /// ([`crate::stats::quantile`]); 0 for a log without steps.
    pub fn solve_time_quantile(&self, q: f64) -> f64 {
        let t: Vec<f64> = self.steps.iter().map(|s| s.solve_time_s).collect();
        if t.is_empty() {
            return 0.0;
        }
        crate::stats::quantile(&t, q)
    }

    /// Median of the per-step solve times (s), the mean of the middle pair for an even
    /// count ([`crate::stats::median`]); 0 for a log without steps.
    pub fn solve_time_median(&self) -> f64 {
        let t: Vec<f64> = self.steps.iter().map(|s| s.solve_time_s).collect();
        if t.is_empty() {
            return 0.0;
        }
        crate::stats::median(&t)
    }

    /// Steps at which the controller used its fallback chain.
    pub fn fallbacks(&self) -> usize {
        self.steps.iter().filter(|s| s.fallback.is_some()).count()
    }

    /// Steps whose solve took longer than the step itself (a real controller would have
    /// missed its deadline).
    pub fn deadline_misses(&self) -> usize {
        self.steps.iter().filter(|s| s.solve_time_s > self.dt_s).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn aggregates_by_hand() {
        let row = |v: f64, t: f64| StepLog {
            step: 0,
            speed_m_s: v,
            loads: vec![],
            picked: vec![],
            value: 2.0,
            operating_cost: 0.0,
            solve_time_s: t,
            status: "none".into(),
            iterations: 0,
            fallback: None,
        };
        let mut log = RunLog {
            controller: "x".into(),
            formulation: "f".into(),
            seed: 1,
            dt_s: 900.0,
            steps: vec![row(0.1, 0.5), row(0.3, 2000.0), row(0.2, 1.0), row(0.2, 0.1)],
        };
        assert_eq!(log.fallbacks(), 0);
        log.steps[2].fallback = Some("missing-frame->shifted-plan".into());
        assert_eq!(log.fallbacks(), 1);
        assert_eq!(log.hours(), 1.0);
        assert_eq!(log.profit_rate(), 8.0);
        assert!((log.average_speed_m_s() - 0.2).abs() < 1e-15);
        assert_eq!(log.solve_time_quantile(0.5), 0.5);
        // Sorted 0.1, 0.5, 1.0, 2000: the middle pair's mean, (0.5 + 1.0) / 2.
        assert_eq!(log.solve_time_median(), 0.75);
        assert_eq!(log.solve_time_quantile(1.0), 2000.0);
        assert_eq!(log.deadline_misses(), 1);
    }
}
