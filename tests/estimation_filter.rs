//! The Kalman filter: prediction against the step model, covariance against a dense
//! finite-difference Jacobian, the Joseph update against the textbook formula,
//! convergence on the LCV plant, NEES consistency, PSD, and NaN safety.

#![allow(clippy::needless_range_loop)]

use approx::assert_abs_diff_eq;
use lcv::estimation::{CameraEstimator, Ekf};
use lcv::formulation::{EstimationSpec, Formulation};
use lcv::model::{Model, State, Workspace};
use lcv::plant::{LcvPlant, Plant};
use lcv::rng::Stream;
use nalgebra::DMatrix;

/// A small line: 2 materials, 8 volumes of 0.25 m, a saturating station on each.
fn small(extra: &str) -> Formulation {
    let text = format!(
        r#"
name = "small"
[belt]
length_m = 2.0
volumes = 8
step_s = 1.0
speed_min_m_s = 0.1
speed_max_m_s = 0.5
speed_initial_m_s = 0.3
accel_max_m_s2 = 0.02
[[materials]]
name = "a"
price = 1.0
infeed_per_m = 4.0
[[materials]]
name = "b"
price = 2.0
infeed_per_m = 2.0
[[stations]]
material = "a"
start_m = 1.0
end_m = 1.5
capacity_per_min = 30.0
[[stations]]
material = "b"
start_m = 1.25
end_m = 2.0
capacity_per_min = 300.0
[infeed]
cv = 0.3
{extra}
"#
    );
    Formulation::from_toml_str(&text, "small").unwrap()
}

fn quiet() -> EstimationSpec {
    EstimationSpec {
        process_var: 0.0,
        process_var_per_unit: 0.0,
        pick_var_per_unit: 0.0,
        interpolation_var: 0.0,
        infeed_var_per_unit: Some(0.0),
        clamp_nonnegative: false,
        ..EstimationSpec::default()
    }
}

fn random_state(model: &Model, seed: u64) -> Vec<f64> {
    let mut rng = Stream::new(seed, "test-state");
    (0..model.state_len()).map(|_| 3.0 * rng.uniform()).collect()
}

/// One model step of `x` (the true nonlinear model).
fn model_step(model: &Model, x: &[f64], r: f64, phi: &[f64]) -> Vec<f64> {
    let mut ws = Workspace::new(model);
    ws.x.copy_from_slice(x);
    ws.step(model, r, phi);
    ws.x
}

#[test]
fn prediction_mean_is_the_step_model() {
    let f = small("");
    let model = f.model();
    let x0 = random_state(&model, 1);
    for r in [0.0, 0.4, 1.0, 1.37, 2.0] {
        let mut ekf = Ekf::new(&model, &quiet(), &x0, 0.0, 4);
        let phi = [1.1, 0.4];
        ekf.predict(r, &phi, &[0.0, 0.0]);
        let want = model_step(&model, &x0, r, &phi);
        for (a, b) in ekf.x().iter().zip(&want) {
            assert_abs_diff_eq!(a, b, epsilon = 1e-12);
        }
    }
}

#[test]
fn prediction_covariance_matches_finite_difference_jacobian() {
    let f = small("");
    let model = f.model();
    let (n, m) = (model.n_materials(), model.n_volumes());
    let x0 = random_state(&model, 2);
    let mut rng = Stream::new(3, "test-cov");
    // A random SPD covariance per material: A A^T.
    let p0: Vec<DMatrix<f64>> = (0..n)
        .map(|_| {
            let a = DMatrix::from_fn(m, m, |_, _| rng.normal() * 0.3);
            &a * a.transpose()
        })
        .collect();
    for r in [0.4, 1.37, 2.0] {
        let phi = [1.1, 0.4];
        let var = [0.2, 0.05];
        let mut ekf = Ekf::new(&model, &quiet(), &x0, 0.0, 4);
        for i in 0..n {
            let block = ekf.covariance_mut(i);
            for a in 0..m {
                for b in 0..m {
                    block[a * m + b] = p0[i][(a, b)];
                }
            }
        }
        ekf.predict(r, &phi, &var);
        // Dense Jacobian by central differences of the model step, per material.
        let h = 1e-6;
        for i in 0..n {
            let mut jx = DMatrix::zeros(m, m);
            for k in 0..m {
                let (mut xp, mut xm) = (x0.clone(), x0.clone());
                xp[i * m + k] += h;
                xm[i * m + k] -= h;
                let (fp, fm) = (model_step(&model, &xp, r, &phi), model_step(&model, &xm, r, &phi));
                for j in 0..m {
                    jx[(j, k)] = (fp[i * m + j] - fm[i * m + j]) / (2.0 * h);
                }
            }
            let mut ph = phi;
            ph[i] += h;
            let fp = model_step(&model, &x0, r, &ph);
            ph[i] -= 2.0 * h;
            let fm = model_step(&model, &x0, r, &ph);
            let je = DMatrix::from_fn(m, 1, |j, _| (fp[i * m + j] - fm[i * m + j]) / (2.0 * h));
            let want = &jx * &p0[i] * jx.transpose() + &je * je.transpose() * var[i];
            let got = ekf.covariance(i);
            for a in 0..m {
                for b in 0..m {
                    assert_abs_diff_eq!(got[a * m + b], want[(a, b)], epsilon = 1e-6);
                }
            }
        }
    }
}

#[test]
fn joseph_update_matches_the_textbook_formula() {
    // lambda = 3 takes nalgebra's small-matrix path, lambda = 7 its GEMM path.
    for (first, lambda) in [(2, 3), (1, 7)] {
        joseph_case(&small(""), first, lambda);
    }
}

#[test]
fn joseph_update_of_a_long_belt_matches_the_textbook_formula() {
    // 300 volumes: the update takes the blocked symmetric path (blocks of 128).
    let f = Formulation::from_toml_str(
        "name = \"long\"\n[belt]\nlength_m = 75.0\nvolumes = 300\nstep_s = 1.0\nspeed_min_m_s = 0.1\nspeed_max_m_s = 0.5\naccel_max_m_s2 = 0.02\n[[materials]]\nname = \"a\"\nprice = 1.0\ninfeed_per_m = 2.0\n[[materials]]\nname = \"b\"\nprice = 1.0\ninfeed_per_m = 1.0\n[infeed]\n[mpc]\nhorizon_steps = 10\n",
        "long",
    )
    .unwrap();
    joseph_case(&f, 130, 12);
}

fn joseph_case(f: &Formulation, first: usize, lambda: usize) {
    let model = f.model();
    let m = model.n_volumes();
    let x0 = random_state(&model, 4);
    let mut rng = Stream::new(5, "test-upd");
    let a = DMatrix::from_fn(m, m, |_, _| rng.normal() * 0.5);
    let p0 = &a * a.transpose() + DMatrix::identity(m, m) * 0.1;
    let mut ekf = Ekf::new(&model, &quiet(), &x0, 0.0, lambda);
    for i in 0..2 {
        let block = ekf.covariance_mut(i);
        for r in 0..m {
            for c in 0..m {
                block[r * m + c] = p0[(r, c)];
            }
        }
    }
    let z: Vec<f64> = (0..2 * lambda).map(|k| 1.0 + 0.3 * k as f64).collect();
    let spec = quiet();
    assert_eq!(ekf.update(first, lambda, &z), 0);
    for i in 0..2 {
        let mut h = DMatrix::zeros(lambda, m);
        for k in 0..lambda {
            h[(k, first + k)] = 1.0;
        }
        let xi = DMatrix::from_fn(m, 1, |j, _| x0[i * m + j]);
        let rd = DMatrix::from_fn(lambda, lambda, |r, c| {
            if r == c {
                spec.measurement_var + spec.measurement_var_per_unit * x0[i * m + first + r].max(0.0)
            } else {
                0.0
            }
        });
        let s = &h * &p0 * h.transpose() + &rd;
        let k = &p0 * h.transpose() * s.try_inverse().unwrap();
        let zi = DMatrix::from_fn(lambda, 1, |r, _| z[i * lambda + r]);
        let x_want = &xi + &k * (zi - &h * &xi);
        let ikh = DMatrix::identity(m, m) - &k * &h;
        let p_want = &ikh * &p0 * ikh.transpose() + &k * rd * k.transpose();
        for j in 0..m {
            assert_abs_diff_eq!(ekf.x()[i * m + j], x_want[(j, 0)], epsilon = 1e-9);
            for c in 0..m {
                assert_abs_diff_eq!(ekf.covariance(i)[j * m + c], p_want[(j, c)], epsilon = 1e-9);
            }
        }
    }
}

#[test]
fn nan_measurement_never_reaches_the_filter() {
    let f = small("");
    let model = f.model();
    let x0 = random_state(&model, 6);
    let mut ekf = Ekf::new(&model, &EstimationSpec::default(), &x0, 0.5, 2);
    let before = (ekf.x().to_vec(), ekf.variance());
    let z = [1.0, f64::NAN, 0.5, 0.5];
    assert_eq!(ekf.update(0, 2, &z), 1, "material 0 refused");
    assert_eq!(&ekf.x()[..8], &before.0[..8]);
    assert!(ekf.variance().iter().all(|v| v.is_finite()));
    assert_ne!(&ekf.x()[8..], &before.0[8..], "material 1 updated");
}

#[test]
fn noiseless_full_belt_converges_to_the_truth_on_the_lcv_plant() {
    let f = small(
        "[camera]\nfirst_volume = 0\nvolumes = 8\n[estimation]\nmeasurement_var = 1e-10\nmeasurement_var_per_unit = 0.0\ninitial_var = 4.0\n",
    );
    let model = f.model();
    // The truth starts from a random belt the filter does not know; the camera's
    // `quantities` model adds noise of variance R (1e-10: effectively none).
    let start = State { x: random_state(&model, 7), r: 1.2 };
    let mut plant = LcvPlant::new(model.clone(), &start);
    let mut est = CameraEstimator::new(&f, 1).unwrap();
    let infeed = f.infeed_series(40, 9).unwrap();
    let mean = f.mean_infeed(40).unwrap();
    let mut truth = vec![0.0; model.state_len()];
    let mut worst_late = 0.0f64;
    for k in 0..40 {
        let r = 0.8 + 0.6 * ((k as f64) * 0.3).sin().abs();
        plant.step(r, infeed.at(k));
        let x = est.step(&plant, r, &mean).to_vec();
        plant.binned_state(&mut truth);
        if k >= 5 {
            for (a, b) in x.iter().zip(&truth) {
                worst_late = worst_late.max((a - b).abs());
            }
        }
    }
    assert!(worst_late < 1e-4, "largest error after 5 steps {worst_late}");
}

/// Normalised estimation error squared, `e^T P^-1 e` summed over the material blocks.
fn nees(ekf: &Ekf, truth: &[f64], n: usize, m: usize) -> f64 {
    (0..n)
        .map(|i| {
            let p = DMatrix::from_row_slice(m, m, ekf.covariance(i));
            let e = DMatrix::from_fn(m, 1, |j, _| ekf.x()[i * m + j] - truth[i * m + j]);
            (e.transpose() * p.cholesky().expect("P is positive definite").inverse() * &e)[(0, 0)]
        })
        .sum()
}

/// Wilson-Hilferty approximation of the chi-square quantile of `k` degrees at normal quantile `zq`.
fn chi2_quantile(k: f64, zq: f64) -> f64 {
    k * (1.0 - 2.0 / (9.0 * k) + zq * (2.0 / (9.0 * k)).sqrt()).powi(3)
}

#[test]
fn nees_is_consistent_with_simulated_noise() {
    // Linear regime: the station takes everything in reach (capacity far above the load),
    // Q constant, R constant; the truth is the step model plus N(0, Q) process noise, an
    // infeed N(phi_hat, V) and N(0, R) measurement noise of a window of 5 volumes.
    let f = small(
        "[camera]\nfirst_volume = 1\nvolumes = 5\n[estimation]\nprocess_var = 0.02\nprocess_var_per_unit = 0.0\npick_var_per_unit = 0.0\ninterpolation_var = 0.0\ninfeed_var_per_unit = 0.0\nmeasurement_var = 0.05\nmeasurement_var_per_unit = 0.0\ninitial_var = 0.5\nclamp_nonnegative = false\n",
    );
    let mut model = f.model();
    for st in &mut model.belt.stations {
        st.capacity = 1e9;
    }
    let spec = f.estimation_spec();
    let (n, m) = (model.n_materials(), model.n_volumes());
    let (first, lambda) = (1, 5);
    let phi = [1.0f64, 0.5];
    let var = [0.09f64, 0.0225];
    let runs = 40;
    let checks = [10usize, 25, 40];
    let mut sums = [0.0; 3];
    for run in 0..runs {
        let mut rng = Stream::new(run, "nees");
        let x0: Vec<f64> = (0..n * m).map(|_| 2.0).collect();
        let mut truth: Vec<f64> = x0.iter().map(|v| v + spec.initial_var.sqrt() * rng.normal()).collect();
        let mut ekf = Ekf::new(&model, &spec, &x0, spec.initial_var, lambda);
        let mut z = vec![0.0; n * lambda];
        for k in 1..=40 {
            let r = 1.0 + 0.5 * ((k as f64) * 0.7).sin();
            let inflow: Vec<f64> = (0..n).map(|i| phi[i] + var[i].sqrt() * rng.normal()).collect();
            truth = model_step(&model, &truth, r, &inflow);
            truth.iter_mut().for_each(|v| *v += spec.process_var.sqrt() * rng.normal());
            for i in 0..n {
                for a in 0..lambda {
                    z[i * lambda + a] = truth[i * m + first + a] + spec.measurement_var.sqrt() * rng.normal();
                }
            }
            ekf.predict(r, &phi, &var);
            assert_eq!(ekf.update(first, lambda, &z), 0);
            if let Some(c) = checks.iter().position(|&c| c == k) {
                sums[c] += nees(&ekf, &truth, n, m);
            }
        }
    }
    // runs x NEES ~ chi-square with runs * n * m degrees; two-sided 99.9 % bounds.
    let dof = (runs as usize * n * m) as f64;
    let (lo, hi) = (chi2_quantile(dof, -3.29), chi2_quantile(dof, 3.29));
    for (c, s) in sums.iter().enumerate() {
        assert!(*s > lo && *s < hi, "step {}: sum of NEES {s} outside [{lo:.0}, {hi:.0}] (dof {dof})", checks[c]);
    }
}

#[test]
fn covariance_stays_psd_on_the_item_plant() {
    let f = Formulation::load("paper-3mat").unwrap();
    let mut plant = lcv::plant::ItemPlant::new(&f, 3);
    let mut est = CameraEstimator::new(&f, 3).unwrap();
    let infeed = f.infeed_series(300, 3).unwrap();
    let mean = f.mean_infeed(300).unwrap();
    let model = f.model();
    let r = model.r_from_speed(0.3);
    for k in 0..300 {
        plant.step(r, infeed.at(k));
        est.step(&plant, r, &mean);
    }
    let m = model.n_volumes();
    for i in 0..model.n_materials() {
        let p = DMatrix::from_row_slice(m, m, est.filter().covariance(i));
        assert!((&p - p.transpose()).amax() == 0.0, "symmetric");
        let min = p.symmetric_eigenvalues().min();
        assert!(min > -1e-9, "material {i}: smallest eigenvalue {min}");
    }
    assert!(est.estimate().iter().all(|v| v.is_finite() && *v >= 0.0));
    assert!(est.rejections().accepted > 1000);
}

#[test]
fn infeed_estimate_recovers_the_true_infeed_and_evaluate_reports_no_error() {
    // Whole belt in view, R ~ 0, Q = 0 (the LCV plant is exact): the only uncertainty is the
    // infeed, so the joint infeed posterior must recover each step's true infeed (the same
    // value in every volume it entered), and the run report must show ~0 error.
    let f = small(
        "[camera]\nfirst_volume = 0\nvolumes = 8\n[estimation]\nmeasurement_var = 1e-10\nmeasurement_var_per_unit = 0.0\ninfeed_var_per_unit = 0.0\nprocess_var = 0.0\nprocess_var_per_unit = 0.0\npick_var_per_unit = 0.0\ninterpolation_var = 0.0\n",
    );
    let model = f.model();
    let mut plant = LcvPlant::new(model.clone(), &f.initial_state());
    let mut est = CameraEstimator::new(&f, 2).unwrap();
    let infeed = f.infeed_series(30, 4).unwrap();
    let mean = f.mean_infeed(30).unwrap();
    for k in 0..30 {
        let r = 1.3;
        plant.step(r, infeed.at(k));
        est.step(&plant, r, &mean);
        if k > 0 {
            for i in 0..2 {
                let (got, want) = (est.last_infeed()[i], infeed.at(k)[i]);
                assert!((got - want).abs() < 1e-4 * want.max(1.0), "step {k} material {i}: {got} vs {want}");
            }
        }
    }
    let mut plant = LcvPlant::new(model.clone(), &f.initial_state());
    let mut est = CameraEstimator::new(&f, 2).unwrap();
    let rep = lcv::estimation::evaluate(
        &mut plant,
        &mut est,
        &infeed,
        &lcv::sim::SpeedPlan::Constant(1.3),
        lcv::formulation::Forecast::Persistence,
        &mean,
    );
    assert!(rep.rmse.iter().all(|v| *v < 1e-4), "{:?}", rep.rmse);
    assert!(rep.station_load_rmse.iter().all(|v| *v < 1e-4), "{:?}", rep.station_load_rmse);
    assert!(rep.total_bias.iter().all(|v| v.abs() < 1e-4), "{:?}", rep.total_bias);
    assert!(rep.total_mean.iter().all(|v| *v > 1.0));
}

#[test]
fn detections_are_corrected_for_recall_and_confusion() {
    // Reported shares z = (9, 6) in volume 0; C = [[0.9, 0.1], [0.2, 0.8]], recall 0.8:
    // true = (C^T)^-1 z / 0.8 = ((0.8 * 9 - 0.2 * 6) / 0.7, (-0.1 * 9 + 0.9 * 6) / 0.7) / 0.8.
    let f = small(
        "[camera]\nfirst_volume = 0\nvolumes = 2\nmiss_rate = 0.2\nfalse_positives_per_frame = 0.0\nscore_sd = 0.0\nconfusion = [[0.9, 0.1], [0.2, 0.8]]\n[estimation]\nmeasurement_var = 1e-8\nmeasurement_var_per_unit = 0.0\nprocess_var = 0.0\nprocess_var_per_unit = 0.0\ninitial_var = 1e6\n",
    );
    let mut est = CameraEstimator::new(&f, 1).unwrap();
    let boxes = |class: u32, k: usize| (0..k).map(move |_| lcv::perception::Detection { class, score: 0.9, bbox: [0.05, 0.1, 0.1, 0.1] });
    let frame = lcv::perception::Frame {
        frame: 1,
        time_s: 1.0,
        coords: lcv::perception::Coords::Belt,
        speed_m_s: None,
        detections: boxes(0, 9).chain(boxes(1, 6)).collect(),
    };
    let x = est.step_frames(0.0, &[0.0, 0.0], &[frame]).to_vec();
    let m = 8;
    let want = [(0.8 * 9.0 - 0.2 * 6.0) / 0.7 / 0.8, (-0.1 * 9.0 + 0.9 * 6.0) / 0.7 / 0.8];
    assert_abs_diff_eq!(x[0], want[0], epsilon = 1e-5);
    assert_abs_diff_eq!(x[m], want[1], epsilon = 1e-5);
    assert_abs_diff_eq!(x[1], 0.0, epsilon = 1e-5);
}

#[test]
fn repeated_frames_of_one_step_are_averaged() {
    // Two frames within one step showing 2 and 4 items in volume 0 update like one frame of 3.
    let f = small("[camera]\nfirst_volume = 0\nvolumes = 2\nmiss_rate = 0.0\nfalse_positives_per_frame = 0.0\nscore_sd = 0.0\n");
    let frame = |k: usize| lcv::perception::Frame {
        frame: 1,
        time_s: 1.0,
        coords: lcv::perception::Coords::Belt,
        speed_m_s: None,
        detections: (0..k).map(|_| lcv::perception::Detection { class: 0, score: 0.9, bbox: [0.05, 0.1, 0.1, 0.1] }).collect(),
    };
    let mut a = CameraEstimator::new(&f, 1).unwrap();
    let mut b = CameraEstimator::new(&f, 1).unwrap();
    let xa = a.step_frames(0.8, &[1.0, 0.5], &[frame(2), frame(4)]).to_vec();
    let xb = b.step_frames(0.8, &[1.0, 0.5], &[frame(3)]).to_vec();
    for (p, q) in xa.iter().zip(&xb) {
        assert_abs_diff_eq!(p, q, epsilon = 1e-12);
    }
    assert_eq!(a.variance(), b.variance());
    assert_eq!(a.rejections().accepted, 6);
}

/// `small` fed by a metered feeder (units per step whatever the speed).
fn small_metered() -> Formulation {
    Formulation::from_toml_str(
        r#"
name = "small-metered"
[belt]
length_m = 2.0
volumes = 8
step_s = 1.0
speed_min_m_s = 0.1
speed_max_m_s = 0.5
speed_initial_m_s = 0.3
accel_max_m_s2 = 0.02
[[materials]]
name = "a"
price = 1.0
infeed_per_min = 60.0
[[materials]]
name = "b"
price = 2.0
infeed_per_min = 30.0
[[stations]]
material = "a"
start_m = 1.0
end_m = 1.5
capacity_per_min = 30.0
[[stations]]
material = "b"
start_m = 1.25
end_m = 2.0
capacity_per_min = 300.0
[infeed]
mode = "metered"
cv = 0.3
"#,
        "small-metered",
    )
    .unwrap()
}

/// Independent prediction and update of one material by dense matrices: the predicted mean
/// is the true model step, its Jacobians (state and infeed) are central differences of it,
/// `P = Jx P0 Jx^T + je je^T V` (no process noise), then the textbook update with the
/// window `first..first+lambda` and the joint infeed posterior
/// `phi + V (H je)^T S^-1 (z - H x)`, clamped at 0. Returns (x, P, infeed posterior).
#[allow(clippy::too_many_arguments)]
fn dense_step(
    model: &Model,
    x0: &[f64],
    p0: &DMatrix<f64>,
    i: usize,
    r: f64,
    phi: &[f64],
    var: f64,
    first: usize,
    z: &[f64],
) -> (DMatrix<f64>, DMatrix<f64>, f64) {
    let m = model.n_volumes();
    let lambda = z.len();
    let spec = quiet();
    let h = 1e-6;
    let xp_all = model_step(model, x0, r, phi);
    let mut jx = DMatrix::zeros(m, m);
    for k in 0..m {
        let (mut xp, mut xm) = (x0.to_vec(), x0.to_vec());
        xp[i * m + k] += h;
        xm[i * m + k] -= h;
        let (fp, fm) = (model_step(model, &xp, r, phi), model_step(model, &xm, r, phi));
        for j in 0..m {
            jx[(j, k)] = (fp[i * m + j] - fm[i * m + j]) / (2.0 * h);
        }
    }
    let mut ph = phi.to_vec();
    ph[i] += h;
    let fp = model_step(model, x0, r, &ph);
    ph[i] -= 2.0 * h;
    let fm = model_step(model, x0, r, &ph);
    let je = DMatrix::from_fn(m, 1, |j, _| (fp[i * m + j] - fm[i * m + j]) / (2.0 * h));
    let p = &jx * p0 * jx.transpose() + &je * je.transpose() * var;
    let x = DMatrix::from_fn(m, 1, |j, _| xp_all[i * m + j]);
    let mut hm = DMatrix::zeros(lambda, m);
    for a in 0..lambda {
        hm[(a, first + a)] = 1.0;
    }
    let rd = DMatrix::from_fn(lambda, lambda, |a, b| {
        if a == b {
            spec.measurement_var + spec.measurement_var_per_unit * x[(first + a, 0)].max(0.0)
        } else {
            0.0
        }
    });
    let s_inv = (&hm * &p * hm.transpose() + &rd).try_inverse().unwrap();
    let innov = DMatrix::from_column_slice(lambda, 1, z) - &hm * &x;
    let k = &p * hm.transpose() * &s_inv;
    let x_post = &x + &k * &innov;
    let ikh = DMatrix::identity(m, m) - &k * &hm;
    let p_post = &ikh * &p * ikh.transpose() + &k * rd * k.transpose();
    let phi_post = (phi[i] + var * ((&hm * &je).transpose() * &s_inv * &innov)[(0, 0)]).max(0.0);
    (x_post, p_post, phi_post)
}

/// Predict then update with a camera window that starts at volume `first > 0`, on a hopper
/// and on a metered feeder (entry weight `1/r`, and all in volume 0 at `r = 0`), at speeds
/// whose entry vector ends before, inside and beyond the window: mean, covariance and the
/// joint infeed posterior against [`dense_step`].
#[test]
fn update_with_an_offset_window_matches_the_dense_filter_on_hopper_and_metered_infeed() {
    for f in [small(""), small_metered()] {
        let model = f.model();
        let (n, m) = (model.n_materials(), model.n_volumes());
        let x0 = random_state(&model, 11);
        let mut rng = Stream::new(12, "test-offset");
        let p0: Vec<DMatrix<f64>> = (0..n)
            .map(|_| {
                let a = DMatrix::from_fn(m, m, |_, _| rng.normal() * 0.3);
                &a * a.transpose() + DMatrix::identity(m, m) * 0.05
            })
            .collect();
        for (r, first, lambda) in [(0.0, 0, 2), (0.0, 1, 3), (0.6, 2, 3), (1.37, 2, 3), (2.0, 2, 3), (3.5, 2, 3), (3.5, 3, 2)] {
            let phi = [1.1, 0.4];
            let var = [0.3, 0.2];
            let mut ekf = Ekf::new(&model, &quiet(), &x0, 0.0, lambda);
            for i in 0..n {
                let block = ekf.covariance_mut(i);
                for a in 0..m {
                    for b in 0..m {
                        block[a * m + b] = p0[i][(a, b)];
                    }
                }
            }
            ekf.predict(r, &phi, &var);
            // Measurements well away from the prediction, so the infeed posterior moves.
            let z: Vec<f64> = (0..n * lambda).map(|k| 0.5 + 0.9 * k as f64).collect();
            assert_eq!(ekf.update(first, lambda, &z), 0);
            for i in 0..n {
                let (x_want, p_want, phi_want) =
                    dense_step(&model, &x0, &p0[i], i, r, &phi, var[i], first, &z[i * lambda..(i + 1) * lambda]);
                let ctx = format!("{} r {r} window {first}+{lambda} material {i}", f.name);
                assert_abs_diff_eq!(ekf.infeed()[i], phi_want, epsilon = 1e-6);
                for a in 0..m {
                    assert!((ekf.x()[i * m + a] - x_want[(a, 0)]).abs() < 1e-6, "{ctx}: x[{a}]");
                    for b in 0..m {
                        assert!((ekf.covariance(i)[a * m + b] - p_want[(a, b)]).abs() < 1e-6, "{ctx}: P[{a},{b}]");
                    }
                }
            }
        }
    }
}

/// The infeed posterior by hand: hopper at `r = 3.5` on an empty known belt, no noise but
/// the measurement's: `e = (1, 1, 1, 0.5, 0, ...)`, `P = V e e^T`. A window of volumes 2..4
/// sees `H e = (1, 0.5)`, `H x = phi (1, 0.5)`; with `R = rI`,
/// `S^-1 = (I - V h h^T / (r + V |h|^2)) / r`, so with `V = 1`, `r = 0.25`, `|h|^2 = 1.25`,
/// `h^T S^-1 y = h^T y / (r + V |h|^2) = h^T y / 1.5`.
#[test]
fn infeed_posterior_of_an_offset_window_by_hand() {
    let f = small("");
    let model = f.model();
    let spec = EstimationSpec { measurement_var: 0.25, measurement_var_per_unit: 0.0, ..quiet() };
    let mut ekf = Ekf::new(&model, &spec, &[0.0; 16], 0.0, 2);
    ekf.predict(3.5, &[2.0, 0.0], &[1.0, 0.0]);
    // x = phi e = (2, 2, 2, 1, 0, ...); measured (3, 2) in volumes 2, 3: y = (1, 1).
    assert_eq!(&ekf.x()[..5], &[2.0, 2.0, 2.0, 1.0, 0.0]);
    assert_eq!(ekf.update(2, 2, &[3.0, 2.0, 0.0, 0.0]), 0);
    // h^T y = 1 + 0.5 = 1.5 -> posterior 2 + 1 * 1.5 / 1.5 = 3.
    assert_abs_diff_eq!(ekf.infeed()[0], 3.0, epsilon = 1e-12);
    // Every volume the infeed entered moves by its entry weight times the innovation of phi:
    // volume 0 (unseen) from 2 to 3, volume 3 from 1 to 1.5.
    assert_abs_diff_eq!(ekf.x()[0], 3.0, epsilon = 1e-12);
    assert_abs_diff_eq!(ekf.x()[3], 1.5, epsilon = 1e-12);
}

/// The metered entry vector by hand on an empty known belt: `q = 5` per step at `r = 2.5`
/// spreads density 2 over volumes 0, 1 and half of volume 2 (entry weights 0.4, 0.4, 0.2);
/// at `r = 0.5` all of it lands in volume 0 (weight 1/r times the covered fraction 0.5);
/// at `r = 0` all of it lands in volume 0 (weight 1). The covariance is `V e e^T`.
#[test]
fn metered_entry_vector_by_hand() {
    let model = small_metered().model();
    let m = model.n_volumes();
    for (r, e) in [(2.5, vec![0.4, 0.4, 0.2, 0.0]), (0.5, vec![1.0, 0.0, 0.0, 0.0]), (0.0, vec![1.0, 0.0, 0.0, 0.0])] {
        let mut ekf = Ekf::new(&model, &quiet(), &[0.0; 16], 0.0, 2);
        ekf.predict(r, &[5.0, 0.0], &[2.0, 0.0]);
        let p = ekf.covariance(0);
        for a in 0..4 {
            assert_abs_diff_eq!(ekf.x()[a], 5.0 * e[a], epsilon = 1e-12);
            for b in 0..4 {
                assert_abs_diff_eq!(p[a * m + b], 2.0 * e[a] * e[b], epsilon = 1e-12);
            }
        }
    }
}

fn assert_symmetric_psd(ekf: &Ekf, m: usize, ctx: &str) {
    for i in 0..2 {
        let p = DMatrix::from_row_slice(m, m, ekf.covariance(i));
        let scale = p.amax().max(1.0);
        let asym = (&p - p.transpose()).amax();
        assert!(asym <= 1e-12 * scale, "{ctx} material {i}: asymmetry {asym}");
        let min = p.symmetric_eigenvalues().min();
        assert!(min > -1e-9 * scale, "{ctx} material {i}: smallest eigenvalue {min}");
        assert!(p.iter().all(|v| v.is_finite()), "{ctx}: finite");
    }
}

/// Symmetric positive semidefinite covariance under abrupt speed changes (stops, jumps to
/// the full belt length, fractional speeds) with an offset window, on both infeed modes,
/// with some updates refused (a NaN measurement): a refused material keeps exactly its
/// predicted mean and covariance, the other is updated.
#[test]
fn covariance_stays_symmetric_psd_under_speed_changes_and_refused_updates() {
    for f in [small(""), small_metered()] {
        let model = f.model();
        let m = model.n_volumes();
        let spec = EstimationSpec { measurement_var: 0.05, ..EstimationSpec::default() };
        let x0 = random_state(&model, 21);
        let mut ekf = Ekf::new(&model, &spec, &x0, 0.7, 3);
        let mut truth = x0.clone();
        let mut rng = Stream::new(22, "psd-speeds");
        let speeds = [0.0, 8.0, 0.0, 0.3, 2.7, 7.99, 0.0, 1.0, 4.5, 0.01, 3.0, 0.0];
        let mut refused_seen = 0;
        for k in 0..120 {
            let r = speeds[k % speeds.len()];
            let phi = [1.0 + 0.5 * rng.uniform(), 0.5 * rng.uniform()];
            truth = model_step(&model, &truth, r, &phi);
            ekf.predict(r, &[1.2, 0.3], &[0.2, 0.05]);
            assert_symmetric_psd(&ekf, m, &format!("{} step {k} predicted", f.name));
            let mut z: Vec<f64> =
                (0..2).flat_map(|i| (0..3).map(move |a| (i, a))).map(|(i, a)| truth[i * m + 2 + a] + 0.2 * rng.normal()).collect();
            let refuse = k % 5 == 2;
            if refuse {
                z[1] = f64::NAN;
            }
            let before = (ekf.x().to_vec(), ekf.covariance(0).to_vec(), ekf.covariance(1).to_vec());
            let refused = ekf.update(2, 3, &z);
            if refuse {
                assert_eq!(refused, 1);
                refused_seen += 1;
                assert_eq!(&ekf.x()[..m], &before.0[..m], "refused: mean as predicted");
                assert_eq!(ekf.covariance(0), &before.1[..], "refused: covariance as predicted");
                assert_ne!(ekf.covariance(1), &before.2[..], "the other material is updated");
            } else {
                assert_eq!(refused, 0);
            }
            assert_symmetric_psd(&ekf, m, &format!("{} step {k} updated", f.name));
        }
        assert_eq!(refused_seen, 24);
    }
}

/// A measurement far below the prediction would drive the infeed posterior negative: it
/// is clamped at 0 (the set-up of `infeed_posterior_of_an_offset_window_by_hand`, measured
/// (-10, -10): `2 + (-12 - 0.5 * 11) / 1.5 < 0`).
#[test]
fn infeed_posterior_is_clamped_at_zero() {
    let model = small("").model();
    let spec = EstimationSpec { measurement_var: 0.25, measurement_var_per_unit: 0.0, ..quiet() };
    let mut ekf = Ekf::new(&model, &spec, &[0.0; 16], 0.0, 2);
    ekf.predict(3.5, &[2.0, 0.0], &[1.0, 0.0]);
    assert_eq!(ekf.update(2, 2, &[-10.0, -10.0, 0.0, 0.0]), 0);
    assert_eq!(ekf.infeed()[0], 0.0);
}

/// The noise terms of the prediction by hand, from a known belt (`P = 0`).
///
/// A: material 0 at `x = (0, 2, 0, ...)`, hopper at `r = 0.5` (`f = 0.5`) with `phi = 1`:
/// transport gives `xt = (0.5, 1, 1, 0, ...)`, entry `e = (0.5, 0, ...)`; with
/// interpolation variance 1, arrival variance 0.2 per unit, process noise `0.01 + 0.1 x`:
/// `P_00 = 0.25 * 0.5 + 0.2 * 0.5 + 0.01 + 0.1 * 0.5 = 0.285`, `P_11 = P_22 = 0.25 + 0.01 +
/// 0.1 = 0.36`, 0.01 on every other volume, nothing off the diagonal.
///
/// B: material 0 at 1 in volumes 4 and 5 (the station of capacity 0.5), at rest: the
/// station is saturated (load 2), each volume keeps 3/4, and the pick noise per unit picked
/// (0.4) adds `0.4 * 0.5 * 1 / 2 = 0.1` on each of the two volumes.
#[test]
fn prediction_noise_terms_by_hand() {
    let model = small("").model();
    let m = 8;
    let spec =
        EstimationSpec { process_var: 0.01, process_var_per_unit: 0.1, interpolation_var: 1.0, infeed_var_per_unit: Some(0.2), ..quiet() };
    let mut x0 = [0.0; 16];
    x0[1] = 2.0;
    let mut ekf = Ekf::new(&model, &spec, &x0, 0.0, 2);
    ekf.predict(0.5, &[1.0, 0.0], &[0.0, 0.0]);
    let p = ekf.covariance(0);
    let mut want = [0.01; 8];
    want[0] = 0.285;
    want[1] = 0.36;
    want[2] = 0.36;
    for a in 0..m {
        for b in 0..m {
            let w = if a == b { want[a] } else { 0.0 };
            assert_abs_diff_eq!(p[a * m + b], w, epsilon = 1e-12);
        }
    }
    let spec = EstimationSpec { pick_var_per_unit: 0.4, ..quiet() };
    let mut x0 = [0.0; 16];
    x0[4] = 1.0;
    x0[5] = 1.0;
    let mut ekf = Ekf::new(&model, &spec, &x0, 0.0, 2);
    ekf.predict(0.0, &[0.0, 0.0], &[0.0, 0.0]);
    assert_abs_diff_eq!(ekf.x()[4], 0.75, epsilon = 1e-12);
    let p = ekf.covariance(0);
    for a in 0..m {
        for b in 0..m {
            let w = if a == b && (a == 4 || a == 5) { 0.1 } else { 0.0 };
            assert_abs_diff_eq!(p[a * m + b], w, epsilon = 1e-12);
        }
    }
}
