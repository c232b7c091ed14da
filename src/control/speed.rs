//! The two ends of every control step: the speed it starts from (the measured one, if
//! plausible) and the command it ends with (inside the speed bounds and rate limits,
//! never NaN).

use super::controller::Command;
use super::fallback::FallbackReason;
use crate::model::{Belt, Model};

/// Slack on the speed bounds for a measured speed (control volumes per step): a drive's
/// reading a rounding error outside the bounds is still plausible.
const SPEED_SLACK: f64 = 1e-9;

/// The speed a step starts from (control volumes per step): `measured` if finite and within
/// the bounds (with a rounding slack), else `last` (the last commanded speed) and the fault.
pub(crate) fn reference_speed(belt: &Belt, measured: f64, last: f64) -> (f64, Option<FallbackReason>) {
    let slack = SPEED_SLACK * (1.0 + belt.r_max.abs());
    if measured.is_finite() && measured >= belt.r_min - slack && measured <= belt.r_max + slack {
        (measured, None)
    } else {
        (last, Some(FallbackReason::BadSpeed))
    }
}

/// Writes the command of speed change `u` from speed `r` (control volumes per step) into
/// `cmd`: `u` clamped to `[u_min, u_max]` (0 if not finite), the speed
/// `clamp(r + u, r_min, r_max)`.
pub(crate) fn finish(cmd: &mut Command, model: &Model, r: f64, u: f64) {
    let b = &model.belt;
    let u = if u.is_finite() { u.clamp(b.u_min, b.u_max) } else { 0.0 };
    cmd.speed_change = u;
    cmd.speed = b.next_speed(r, u);
    cmd.speed_m_s = model.speed_from_r(cmd.speed);
}
