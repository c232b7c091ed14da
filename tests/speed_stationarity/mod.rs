//! The first-order measure of a plan over the speeds, shared by the speed-space solver tests.

use lcv::mpc::gradient::{value_and_gradient, GradWorkspace};
use lcv::mpc::speed_space::{ProjectionWorkspace, SpeedPolytope};
use lcv::mpc::Problem;

/// `|P(r + g - rho (r - r_start)) - r|_inf` at the plan `u` (volumes per step), with
/// `g = dJ/dr` of the adjoint and `r_start` the speeds of the plan `start`: the
/// stationarity of `J - (rho / 2) |r - r_start|^2` over the rate-limit polytope (of `J`
/// itself at `rho = 0`).
pub fn stationarity(p: &Problem, u: &[f64], start: &[f64], rho: f64) -> f64 {
    let poly = SpeedPolytope::of(p);
    let t = p.n_vars();
    let mut gw = GradWorkspace::new(p);
    let mut gu = vec![0.0; t];
    value_and_gradient(p, u, &mut gw, &mut gu);
    let (mut r, mut a) = (vec![0.0; t - 1], vec![0.0; t - 1]);
    poly.speeds_of(&u[..t - 1], &mut r);
    poly.speeds_of(&start[..t - 1], &mut a);
    let y: Vec<f64> = r.iter().zip(&a).zip(&gw.speed_derivatives()[1..]).map(|((x, a), g)| x + g - rho * (x - a)).collect();
    let mut pr = vec![0.0; t - 1];
    poly.project(&y, &mut pr, &mut ProjectionWorkspace::default());
    pr.iter().zip(&r).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()))
}

/// [`stationarity`] of `J` itself: `|P(r + g) - r|_inf` at the plan `u`.
pub fn of_j(p: &Problem, u: &[f64]) -> f64 {
    stationarity(p, u, u, 0.0)
}
