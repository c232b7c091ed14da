//! Cameras and Kalman filters in the network's closed loop: with a camera that sees every
//! volume without noise the estimate is the true state (chutes included in the global
//! view) and the estimated loop is the true-state loop; with the default camera the loop
//! differs from the true-state one and the plant's mass balance still holds.

use lcv::formulation::EstimationSpec;
use lcv::network::control::{run, run_with, CentralMpc, ConstantSpeeds, DistributedMpc, LocalRules, NetController};
use lcv::network::observe::{mean_inflow, NetObserver, Sensing, View};
use lcv::network::{NetPlant, NetworkSpec};

fn load(name: &str) -> NetworkSpec {
    NetworkSpec::load(&format!("formulations/{name}.toml")).unwrap()
}

/// Cameras on every volume of every belt with (almost) no measurement noise, and a filter
/// that trusts them: measurement variance 1e-14 against a process variance of 1e-8, and no
/// Poisson arrival variance (so that the filter puts every surprise at the infeed on the
/// infeed, not on the volumes it entered).
fn perfect(spec: &NetworkSpec, seed: u64) -> Sensing {
    let Sensing::Cameras { mut belts, mean_ext, seed } = Sensing::cameras(spec, seed).unwrap() else { unreachable!() };
    for f in &mut belts {
        let mut cam = f.camera_spec();
        cam.first_volume = 0;
        cam.volumes = Some(f.belt.volumes);
        f.camera = Some(cam);
        f.estimation = Some(EstimationSpec {
            process_var: 1e-8,
            process_var_per_unit: 0.0,
            pick_var_per_unit: 0.0,
            measurement_var: 1e-14,
            measurement_var_per_unit: 0.0,
            interpolation_var: 0.0,
            infeed_var_per_unit: Some(0.0),
            infeed_cv: Some(0.5),
            ..EstimationSpec::default()
        });
    }
    Sensing::Cameras { belts, mean_ext, seed }
}

/// Largest absolute difference between two slices.
fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

#[test]
fn a_perfect_camera_estimates_the_true_network_state() {
    let spec = load("network-mrf");
    let m = spec.model();
    let (n, nb) = (m.n_materials(), m.n_belts());
    let steps = 300;
    let ext = spec.infeed(steps, 3);
    let Sensing::Cameras { belts, mean_ext, .. } = perfect(&spec, 3) else { unreachable!() };
    let mut global = NetObserver::new(&m, &belts, &mean_ext, View::Network, 3).unwrap();
    let mut local = NetObserver::new(&m, &belts, &mean_ext, View::Belt, 3).unwrap();
    let mut plant = NetPlant::new(&m, m.initial_state());
    let mut e = vec![0.0; nb * n];
    let mut r_prev = vec![0.0; nb];
    let mut worst_x: f64 = 0.0;
    let mut worst_pending: f64 = 0.0;
    let mut worst_inflow: f64 = 0.0;
    for k in 0..steps {
        for b in 0..nb {
            e[b * n..(b + 1) * n].copy_from_slice(&ext[b][k * n..(k + 1) * n]);
            r_prev[b] = plant.state.belts[b].r;
        }
        // A speed change every 50 steps so that the filters see several speeds.
        let u: Vec<f64> = m.belts.iter().map(|b| if (k / 50) % 2 == 0 { b.belt.u_max } else { b.belt.u_min }).collect();
        plant.advance(&e, &u);
        global.observe(&plant, &r_prev, &u);
        local.observe(&plant, &r_prev, &u);
        for b in 0..nb {
            let truth = &plant.state.belts[b];
            for o in [&global, &local] {
                worst_x = worst_x.max(max_diff(&o.state().belts[b].x, &truth.x));
                assert_eq!(o.state().belts[b].r.to_bits(), truth.r.to_bits(), "the speeds are known");
            }
            // The posterior infeed of the belt's filter is what entered it.
            worst_inflow = worst_inflow.max(max_diff(&local.inflow()[b], &plant.account.belts[b].infeed));
        }
        for (p, q) in global.state().pending.iter().zip(&plant.state.pending) {
            worst_pending = worst_pending.max(max_diff(p, q));
        }
    }
    let total: f64 = (0..n).map(|i| plant.state.on_belts(i, n)).sum();
    assert!(total > 50.0, "the belts carry material: {total}");
    assert!(worst_x < 1e-6, "estimate off the truth by {worst_x}");
    assert!(worst_pending < 1e-6, "chute estimate off by {worst_pending}");
    assert!(worst_inflow < 1e-3, "infeed estimate off by {worst_inflow}");
    // The belt view does not estimate the chutes.
    assert!(local.state().pending.iter().flatten().all(|v| *v == 0.0));
}

/// The estimated and the true-state loop of each controller on `spec` (seed 4, 240 steps):
/// relative profit difference and largest speed difference (m/s).
fn loops(spec: &NetworkSpec) -> Vec<(f64, f64, f64)> {
    let m = spec.model();
    let steps = 240;
    let ext = spec.infeed(steps, 4);
    let mean = spec.mean_infeed();
    let sensing = perfect(spec, 4);
    (0..3)
        .map(|which| {
            let make = || -> Box<dyn NetController> {
                match which {
                    0 => Box::new(CentralMpc::new(&m, &mean, 60, 8)),
                    1 => Box::new(DistributedMpc::new(&m, &mean, 60, 8)),
                    _ => Box::new(LocalRules::new(&m)),
                }
            };
            let truth = run(&m, &ext, steps, make().as_mut());
            let est = run_with(&m, &ext, steps, make().as_mut(), &sensing).unwrap();
            assert!(est.balance_error < 1e-12, "controller {which}: mass balance {}", est.balance_error);
            ((est.profit - truth.profit).abs() / truth.profit.abs(), max_diff(&est.speeds, &truth.speeds), truth.profit)
        })
        .collect()
}

#[test]
fn with_a_perfect_camera_the_estimated_loop_is_the_true_state_loop() {
    // A steady feed (no fluctuation): the external feed is its mean, which is all the
    // estimated loop knows of it, so the two loops see the same numbers up to the filter's
    // round-off (below 1e-6 units, see above). The local rules are continuous in the state
    // and give the same speeds. The MPCs' plans are not: on a belt still filling the
    // objective is flat in its speed and an iteration budget of 8 lands elsewhere for a
    // start 1e-9 away, so their loops are compared on profit, within 0.5 % (the controllers
    // differ from one another by 5-40 % on these runs).
    let mut spec = load("network-2belt");
    spec.infeed.cv = 0.0;
    spec.infeed.drift_cv = 0.0;
    spec.infeed.surges = None;
    let r = loops(&spec);
    for (which, (rel, _, p)) in r.iter().enumerate() {
        assert!(*p > 1.0, "controller {which} earns: {p}");
        assert!(*rel < 5e-3, "controller {which}: profits differ by {rel:e} (relative)");
    }
    assert!(r[2].0 < 1e-9 && r[2].1 < 1e-9, "local rules: profit {:e}, speeds {:e} m/s", r[2].0, r[2].1);
    // With the fluctuating feed the estimated loop knows only the feed's mean; the
    // centralized MPC, which plans on the mean anyway, still earns the same within 0.5 %.
    let r = loops(&load("network-2belt"));
    assert!(r[0].0 < 5e-3, "centralized with fluctuations: {:e}", r[0].0);
}

#[test]
fn the_default_camera_changes_the_loop_and_keeps_the_mass_balance() {
    let spec = load("network-mrf");
    let m = spec.model();
    let steps = 200;
    let ext = spec.infeed(steps, 5);
    let mean = spec.mean_infeed();
    let cams = Sensing::cameras(&spec, 5).unwrap();
    let truth = run(&m, &ext, steps, &mut CentralMpc::new(&m, &mean, 40, 5));
    let est = run_with(&m, &ext, steps, &mut CentralMpc::new(&m, &mean, 40, 5), &cams).unwrap();
    assert_ne!(truth.profit.to_bits(), est.profit.to_bits(), "the noisy estimate moves the plan");
    assert!(est.balance_error < 1e-12, "mass balance {}", est.balance_error);
    // Same seed, same run, to the bit; another camera seed, another run.
    let again = run_with(&m, &ext, steps, &mut CentralMpc::new(&m, &mean, 40, 5), &cams).unwrap();
    assert_eq!(again.profit.to_bits(), est.profit.to_bits());
    let Sensing::Cameras { belts, mean_ext, .. } = cams.clone() else { unreachable!() };
    let other = Sensing::Cameras { belts, mean_ext, seed: 6 };
    let moved = run_with(&m, &ext, steps, &mut CentralMpc::new(&m, &mean, 40, 5), &other).unwrap();
    assert_ne!(moved.profit.to_bits(), est.profit.to_bits());
    // A constant speed sees no camera: its run is the true-state run.
    let c = run_with(&m, &ext, steps, &mut ConstantSpeeds::twin(&m), &cams).unwrap();
    assert_eq!(c.profit.to_bits(), run(&m, &ext, steps, &mut ConstantSpeeds::twin(&m)).profit.to_bits());
}

#[test]
fn the_mean_inflow_of_a_chain_is_its_feed_less_what_was_picked() {
    // network-2belt: the container line receives the whole pre-sort discharge after 3 s; at
    // the initial speeds the cardboard human (40/min) is below the cardboard feed's 36/min,
    // so the container line's mean inflow is the feed of the other materials and what the
    // human missed; every item fed arrives (no fraction leaves between the belts).
    let spec = load("network-2belt");
    let m = spec.model();
    let ext = spec.mean_infeed();
    let series: Vec<Vec<f64>> = ext.iter().map(|e| e.repeat(3000)).collect();
    let q = mean_inflow(&m, &series);
    for i in 0..m.n_materials() {
        assert!((q[0][i] - ext[0][i]).abs() < 1e-12, "the pre-sort gets its feed");
    }
    for i in 1..m.n_materials() {
        assert!((q[1][i] - ext[0][i]).abs() < 1e-9 * ext[0][i].max(1.0), "material {i}: {} vs {}", q[1][i], ext[0][i]);
    }
    assert!(q[1][0] < ext[0][0], "the human took cardboard out");
}

#[test]
fn the_camera_and_filter_sections_are_checked_naming_the_field() {
    let text = std::fs::read_to_string("formulations/network-2belt.toml").unwrap();
    let field = |extra: &str| match NetworkSpec::from_toml_str(&format!("{text}\n{extra}\n"), "t") {
        Err(lcv::Error::Invalid { field, .. }) => field,
        other => panic!("expected an invalid field, got {other:?}"),
    };
    assert_eq!(field("[camera]\nmiss_rate = 1.5"), "camera.miss_rate");
    assert_eq!(field("[estimation]\nprocess_var = -1.0"), "estimation.process_var");
    // The window must fit the shortest belt (40 volumes).
    assert_eq!(field("[camera]\nvolumes = 50"), "camera.volumes");
    let ok = NetworkSpec::from_toml_str(&format!("{text}\n[camera]\nvolumes = 40\nmiss_rate = 0.1\n"), "t").unwrap();
    assert_eq!(ok.camera.unwrap().volumes, Some(40));
}
