//! The closed loop behind the camera and the Kalman filter.

use lcv::control::{run, ControllerSpec, ObserverKind, RunConfig};
use lcv::formulation::Formulation;

/// The MPC behind the camera sees an estimate, not the truth: the run completes, its
/// speeds differ from those of the same MPC on the true state (the estimate is
/// imperfect), and its profit stays in the same range.
#[test]
fn camera_observer_drives_the_mpc_from_the_estimate() {
    let f = Formulation::load("paper-3mat").unwrap();
    let mut cfg = RunConfig::new(&f, ControllerSpec::Mpc("lbfgs-adjoint".into()), 360, 3);
    let truth = run(&cfg).unwrap();
    cfg.observer = ObserverKind::Camera;
    let camera = run(&cfg).unwrap();
    assert_eq!(camera.steps.len(), truth.steps.len());
    let differ = camera.steps.iter().zip(&truth.steps).filter(|(a, b)| (a.speed_m_s - b.speed_m_s).abs() > 1e-9).count();
    assert!(differ > 0, "the camera run used exactly the truth run's speeds");
    let (a, b) = (camera.profit_rate(), truth.profit_rate());
    assert!((a - b).abs() < 0.25 * b.abs(), "camera {a} vs truth {b}");
}
