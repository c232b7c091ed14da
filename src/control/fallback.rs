//! The fallback chain of a controller: when this step's own decision cannot be trusted
//! ([`FallbackReason`]: a failed, late or NaN solve; a missing, stale or malformed frame;
//! an implausible speed measurement; an estimate out of range), the command comes from,
//! in order ([`FallbackAction`]): the previous plan shifted one step, while it has planned
//! steps left; the per-station local rule on the estimate, when the estimate is in range;
//! holding the speed. Each use is reported in [`crate::control::Command::fallback`] and
//! logged in the step log as `reason->action`.

use std::fmt;

/// Why a controller did not use its own decision this step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FallbackReason {
    /// The solver reported a failure (numerical failure, invalid input, rejected).
    SolveFailed,
    /// The step passed the controller's deadline (the solve returned too late, or no time
    /// was left to start one).
    SolveLate,
    /// The solve returned a plan of the wrong length, a non-finite entry or a NaN value.
    SolveNan,
    /// No frame arrived after the step that ended.
    MissingFrame,
    /// The frame is not newer than the previous one, or its time stamp is further from the
    /// report's than the controller's `max_frame_age_s`.
    StaleFrame,
    /// The frame or measurement vector holds non-finite numbers, has the wrong size, or is
    /// of a kind the estimator does not take.
    BadMeasurement,
    /// The measured belt speed is not finite or outside the speed bounds; the last
    /// commanded speed stands in for it.
    BadSpeed,
    /// The estimate holds a non-finite entry or one beyond the controller's
    /// `estimate_limit`.
    EstimateOutOfRange,
}

impl FallbackReason {
    /// The edge string (step log, JSON).
    pub fn as_str(self) -> &'static str {
        match self {
            FallbackReason::SolveFailed => "solve-failed",
            FallbackReason::SolveLate => "solve-late",
            FallbackReason::SolveNan => "solve-nan",
            FallbackReason::MissingFrame => "missing-frame",
            FallbackReason::StaleFrame => "stale-frame",
            FallbackReason::BadMeasurement => "bad-measurement",
            FallbackReason::BadSpeed => "bad-speed",
            FallbackReason::EstimateOutOfRange => "estimate-out-of-range",
        }
    }
}

/// Where a fallback command came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FallbackAction {
    /// The next change of the previous plan (the plan shifted one step).
    ShiftedPlan,
    /// The per-station local rule ([`crate::solvers::local_target`]) on the estimate.
    Local,
    /// No change: the speed is held.
    Hold,
}

impl FallbackAction {
    /// The edge string (step log, JSON).
    pub fn as_str(self) -> &'static str {
        match self {
            FallbackAction::ShiftedPlan => "shifted-plan",
            FallbackAction::Local => "local",
            FallbackAction::Hold => "hold",
        }
    }
}

/// One use of the fallback chain: why, and what was applied.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FallbackUse {
    /// Why the controller's own decision was not used.
    pub reason: FallbackReason,
    /// What was applied instead.
    pub action: FallbackAction,
}

impl fmt::Display for FallbackUse {
    /// `reason->action`, e.g. `missing-frame->shifted-plan`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}->{}", self.reason.as_str(), self.action.as_str())
    }
}

/// Shifts `plan` one step in place (drop `u_0`, append a hold), without allocating.
pub(crate) fn shift_in_place(plan: &mut [f64]) {
    if !plan.is_empty() {
        plan.copy_within(1.., 0);
        if let Some(last) = plan.last_mut() {
            *last = 0.0;
        }
    }
}

/// The chain after a fault: the shifted plan while `planned_left > 0` (then one fewer is
/// left), else the local rule's change `local` if the estimate allows one, else hold.
/// Shifts `plan` in every case, so that it stays the warm start of the next solve.
/// Returns the speed change (control volumes per step, per step) and the action.
pub(crate) fn chain(plan: &mut [f64], planned_left: &mut usize, local: Option<f64>) -> (f64, FallbackAction) {
    shift_in_place(plan);
    if *planned_left > 0 {
        *planned_left -= 1;
        let u = plan.first().copied().unwrap_or(0.0);
        if u.is_finite() {
            return (u, FallbackAction::ShiftedPlan);
        }
    }
    *planned_left = 0;
    match local {
        Some(u) if u.is_finite() => (u, FallbackAction::Local),
        _ => (0.0, FallbackAction::Hold),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chain_uses_the_plan_then_the_rule_then_hold() {
        let mut plan = vec![0.1, 0.2, 0.3, 0.0];
        let mut left = 2;
        assert_eq!(chain(&mut plan, &mut left, Some(-0.5)), (0.2, FallbackAction::ShiftedPlan));
        assert_eq!(plan, [0.2, 0.3, 0.0, 0.0]);
        assert_eq!(chain(&mut plan, &mut left, Some(-0.5)), (0.3, FallbackAction::ShiftedPlan));
        assert_eq!(left, 0);
        assert_eq!(chain(&mut plan, &mut left, Some(-0.5)), (-0.5, FallbackAction::Local));
        assert_eq!(chain(&mut plan, &mut left, None), (0.0, FallbackAction::Hold));
        assert_eq!(chain(&mut plan, &mut left, Some(f64::NAN)), (0.0, FallbackAction::Hold));
        let use_ = FallbackUse { reason: FallbackReason::MissingFrame, action: FallbackAction::ShiftedPlan };
        assert_eq!(use_.to_string(), "missing-frame->shifted-plan");
    }
}
