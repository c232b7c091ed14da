//! The closed loop behind the camera and the Kalman filter.

use lcv::control::{run, ControllerSpec, ObserverKind, RunConfig};
use lcv::formulation::Formulation;

/// The MPC behind the camera sees an estimate, not the truth: the run completes, its
/// speeds differ from those of the same MPC on the true state in most steps (the
/// estimate is imperfect at every step, not at a few), yet they follow them closely and
/// the profit stays close to the truth run's.
#[test]
fn camera_observer_drives_the_mpc_from_the_estimate() {
    let mut f = Formulation::load("paper-3mat").unwrap();
    // An iteration budget only: the runs never depend on the machine's speed.
    f.mpc.max_time_ms = Some(3_600_000.0);
    let mut cfg = RunConfig::new(&f, ControllerSpec::Mpc("lbfgs-adjoint".into()), 360, 3);
    let truth = run(&cfg).unwrap();
    cfg.observer = ObserverKind::Camera;
    let camera = run(&cfg).unwrap();
    assert_eq!(camera.steps.len(), truth.steps.len());
    let n = truth.steps.len();
    let gaps: Vec<f64> = camera.steps.iter().zip(&truth.steps).map(|(a, b)| (a.speed_m_s - b.speed_m_s).abs()).collect();
    let differ = gaps.iter().filter(|g| **g > 1e-9).count();
    let mean_gap = gaps.iter().sum::<f64>() / n as f64;
    let (a, b) = (camera.profit_rate(), truth.profit_rate());
    // Measured: 358 of 360 steps differ, by 0.017 m/s on average (the speed range is
    // 0.1-0.5 m/s), and the profit rates differ by 0.4 %.
    assert!(differ >= 9 * n / 10, "only {differ} of {n} steps differ from the truth run");
    assert!(mean_gap < 0.04, "mean speed gap {mean_gap} m/s");
    assert!((a - b).abs() < 0.03 * b.abs(), "camera {a} vs truth {b}");
}
