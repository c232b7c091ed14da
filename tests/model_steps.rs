//! Hand-computed steps of the LCV model (DESIGN.md section 2-3).

use approx::assert_abs_diff_eq;
use lcv::model::{Belt, Economics, InfeedMode, Model, State, Station, StepAccount, Workspace};

/// One material, `m` volumes, no stations unless given, prices 2 (sorted) and 1 (missed).
fn model(m: usize, mode: InfeedMode, stations: Vec<Station>) -> Model {
    let n = stations.iter().map(|s| s.material + 1).max().unwrap_or(1);
    Model {
        materials: (0..n).map(|i| format!("m{i}")).collect(),
        belt: Belt { volumes: m, stations, infeed_mode: mode, r_min: 0.0, r_max: m as f64, u_min: -1.0, u_max: 1.0 },
        economics: Economics { price: vec![2.0; n], opportunity_cost: vec![1.0; n], tipping_fee: 0.0 },
        dx_m: 0.5,
        dt_s: 1.0,
    }
}

fn step(model: &Model, x: &[f64], r: f64, inflow: &[f64]) -> (Vec<f64>, StepAccount) {
    let mut ws = Workspace::new(model);
    ws.x.copy_from_slice(x);
    ws.step(model, r, inflow);
    (ws.x.clone(), ws.acc.clone())
}

fn close(a: &[f64], b: &[f64]) {
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        assert_abs_diff_eq!(x, y, epsilon = 1e-12);
    }
}

const X: [f64; 5] = [1.0, 2.0, 3.0, 4.0, 5.0];

#[test]
fn integer_shift_one_and_two() {
    let m = model(5, InfeedMode::Hopper, vec![]);
    let (x, acc) = step(&m, &X, 1.0, &[0.0]);
    close(&x, &[0.0, 1.0, 2.0, 3.0, 4.0]);
    assert_abs_diff_eq!(acc.discharged[0], 5.0);
    let (x, acc) = step(&m, &X, 2.0, &[0.0]);
    close(&x, &[0.0, 0.0, 1.0, 2.0, 3.0]);
    assert_abs_diff_eq!(acc.discharged[0], 9.0);
    // Not targeted by any station: nothing is "missed", no value.
    assert_eq!(acc.missed[0], 0.0);
    assert_eq!(acc.value, 0.0);
}

#[test]
fn fractional_half_and_one_and_a_quarter() {
    let m = model(5, InfeedMode::Hopper, vec![]);
    // r = 0.5: x'[j] = 0.5 x[j] + 0.5 x[j-1]; half of the last volume leaves.
    let (x, acc) = step(&m, &X, 0.5, &[0.0]);
    close(&x, &[0.5, 1.5, 2.5, 3.5, 4.5]);
    assert_abs_diff_eq!(acc.discharged[0], 2.5);
    // r = 1.25: x'[j] = 0.75 x[j-1] + 0.25 x[j-2].
    let (x, acc) = step(&m, &X, 1.25, &[0.0]);
    close(&x, &[0.0, 0.75, 1.5 + 0.25, 2.25 + 0.5, 3.0 + 0.75]);
    // Leaves: 0.75 * x[4] + 0.25 * (x[3] + x[4]).
    assert_abs_diff_eq!(acc.discharged[0], 0.75 * 5.0 + 0.25 * 9.0, epsilon = 1e-12);
}

#[test]
fn standstill_moves_nothing_and_draws_nothing_from_the_hopper() {
    let m = model(5, InfeedMode::Hopper, vec![]);
    let (x, acc) = step(&m, &X, 0.0, &[7.0]);
    close(&x, &X);
    assert_eq!(acc.infeed[0], 0.0);
    assert_eq!(acc.discharged[0], 0.0);
}

#[test]
fn hopper_draws_r_times_phi() {
    let m = model(5, InfeedMode::Hopper, vec![]);
    let zero = [0.0; 5];
    let (x, acc) = step(&m, &zero, 1.25, &[2.0]);
    // Volume 0 full (2), volume 1 a quarter (0.5): 1.25 * 2 in all.
    close(&x, &[2.0, 0.5, 0.0, 0.0, 0.0]);
    assert_abs_diff_eq!(acc.infeed[0], 2.5);
    let (x, _) = step(&m, &zero, 0.5, &[2.0]);
    close(&x, &[1.0, 0.0, 0.0, 0.0, 0.0]);
}

#[test]
fn metered_feeder_delivers_q_whatever_the_speed() {
    let m = model(5, InfeedMode::Metered, vec![]);
    let zero = [0.0; 5];
    // r = 2: density q/r = 1.5 over two volumes.
    let (x, acc) = step(&m, &zero, 2.0, &[3.0]);
    close(&x, &[1.5, 1.5, 0.0, 0.0, 0.0]);
    assert_abs_diff_eq!(acc.infeed[0], 3.0);
    // r = 0.5 < 1: all of q in volume 0.
    let (x, _) = step(&m, &zero, 0.5, &[3.0]);
    close(&x, &[3.0, 0.0, 0.0, 0.0, 0.0]);
    // r = 0: all of q in volume 0, nothing moves.
    let (x, acc) = step(&m, &X, 0.0, &[3.0]);
    close(&x, &[4.0, 2.0, 3.0, 4.0, 5.0]);
    assert_abs_diff_eq!(acc.infeed[0], 3.0);
}

#[test]
fn picking_takes_min_of_capacity_and_load_proportionally() {
    let st = Station { name: "s".into(), material: 0, first: 2, end: 4, capacity: 2.0 };
    let m = model(5, InfeedMode::Hopper, vec![st]);
    // After a shift of 1: [0,1,2,3,4]; station volumes 2,3 hold 2+3 = 5 > 2:
    // p = 1 - 2/5 = 0.6, so they keep 1.2 and 1.8.
    let (x, acc) = step(&m, &X, 1.0, &[0.0]);
    close(&x, &[0.0, 1.0, 1.2, 1.8, 4.0]);
    assert_abs_diff_eq!(acc.load[0], 5.0);
    assert_abs_diff_eq!(acc.picked[0], 2.0);
    // Targeted: the 5 discharged are missed. Value = 2 * 2 - 1 * 5.
    assert_abs_diff_eq!(acc.missed[0], 5.0);
    assert_abs_diff_eq!(acc.value, -1.0);
    // Load below capacity: everything in reach is picked.
    let small = [0.0, 0.5, 0.5, 0.5, 0.0];
    let (x, acc) = step(&m, &small, 1.0, &[0.0]);
    close(&x, &[0.0, 0.0, 0.0, 0.0, 0.5]);
    assert_abs_diff_eq!(acc.picked[0], 1.0);
}

#[test]
fn overlapping_stations_apply_in_order_and_value_adds_up() {
    // Two stations on material 0 over the same volumes, one on material 1; tipping fee.
    let stations = vec![
        Station { name: "a".into(), material: 0, first: 0, end: 2, capacity: 1.0 },
        Station { name: "b".into(), material: 0, first: 0, end: 2, capacity: 1.0 },
        Station { name: "c".into(), material: 1, first: 1, end: 2, capacity: 10.0 },
    ];
    let mut m = model(2, InfeedMode::Hopper, stations);
    m.economics = Economics { price: vec![3.0, 1.0], opportunity_cost: vec![0.5, 0.25], tipping_fee: 0.1 };
    let x0 = [1.0, 2.0, 4.0, 0.0];
    // r = 0: no motion, no infeed. Material 0 volumes hold 3: a picks 1 (keeps 2/3),
    // b picks 1 of the remaining 2 (keeps 1/2). Material 1 volume 1 holds 0.
    let (x, acc) = step(&m, &x0, 0.0, &[1.0, 1.0]);
    close(&x, &[1.0 / 3.0, 2.0 / 3.0, 4.0, 0.0]);
    close(&acc.picked, &[1.0, 1.0, 0.0]);
    assert_abs_diff_eq!(acc.value, 3.0 * 2.0, epsilon = 1e-12);
    // r = 1 with infeed [1, 1]: material 0 -> [1, 1], 2 leave; material 1 -> [1, 4], 0 leave.
    let (x, acc) = step(&m, &x0, 1.0, &[1.0, 1.0]);
    // a: load 2, picks 1, keeps half; b: load 1, picks 1. c picks 4 of 4.
    close(&x, &[0.0, 0.0, 1.0, 0.0]);
    close(&acc.picked, &[1.0, 1.0, 4.0]);
    close(&acc.discharged, &[2.0, 0.0]);
    let want = 3.0 * 2.0 + 1.0 * 4.0 - 0.5 * 2.0 - 0.25 * 0.0 + 0.1 * 2.0;
    assert_abs_diff_eq!(acc.value, want, epsilon = 1e-12);
}

#[test]
fn rollout_sums_step_values_and_clamps_speed() {
    let st = Station { name: "s".into(), material: 0, first: 3, end: 5, capacity: 0.5 };
    let mut m = model(5, InfeedMode::Hopper, vec![st]);
    m.belt.r_min = 0.5;
    m.belt.r_max = 1.5;
    let start = State { x: X.to_vec(), r: 1.0 };
    let inflow = vec![1.0; 4];
    let u = [2.0, -0.2, 0.3, 9.0];
    let mut ws = Workspace::new(&m);
    let j = lcv::model::rollout(&m, &start, &u, &inflow, None, &mut ws);
    // Independent route: step by step, speeds 1.0, clamp(3.0)=1.5, 1.3, 1.6->1.5.
    let mut x = X.to_vec();
    let mut total = 0.0;
    for r in [1.0, 1.5, 1.3] {
        let (nx, acc) = step(&m, &x, r, &[1.0]);
        x = nx;
        total += acc.value;
    }
    let (xf, acc) = step(&m, &x, 1.5, &[1.0]);
    total += acc.value;
    assert_abs_diff_eq!(j, total, epsilon = 1e-12);
    // Terminal prices add a dot product with the final state.
    let t = vec![0.5; 5];
    let jt = lcv::model::rollout(&m, &start, &u, &inflow, Some(&t), &mut ws);
    assert_abs_diff_eq!(jt - j, 0.5 * xf.iter().sum::<f64>(), epsilon = 1e-12);
}

/// The belt's own checks name the field (`Model::validate` with prefix `model`).
#[test]
fn belt_validation_names_the_field() {
    let ok = model(4, InfeedMode::Hopper, vec![Station { name: "s".into(), material: 0, first: 1, end: 3, capacity: 1.0 }]);
    ok.validate("model").unwrap();
    type Edit = fn(&mut Model);
    let cases: [(Edit, &str); 4] = [
        (|m| m.belt.r_max = 4.5, "model.belt.r_max: 4.5 volumes per step is beyond the belt's 4 volumes"),
        (|m| m.belt.stations[0].end = 1, "model.belt.stations[0].end"),
        (|m| m.belt.stations[0].end = 5, "model.belt.stations[0].end"),
        (|m| m.belt.stations[0].capacity = -1.0, "model.belt.stations[0].capacity"),
    ];
    for (k, (edit, want)) in cases.into_iter().enumerate() {
        let mut bad = ok.clone();
        edit(&mut bad);
        let e = bad.validate("model").unwrap_err();
        assert!(e.to_string().starts_with(want), "case {k}: {e}");
        assert_eq!(e.exit_code(), 2);
    }
}

/// A workspace fits a model only with the same state, materials and stations.
#[test]
fn workspace_fits_only_its_sizes() {
    let st = |first: usize| Station { name: "s".into(), material: 0, first, end: first + 1, capacity: 1.0 };
    let one = model(4, InfeedMode::Hopper, vec![st(1)]);
    let ws = Workspace::new(&one);
    assert!(ws.fits(&one));
    assert!(!ws.fits(&model(4, InfeedMode::Hopper, vec![st(1), st(2)])), "another station count");
    assert!(!ws.fits(&model(5, InfeedMode::Hopper, vec![st(1)])), "another belt length");
    // Same state length (1 x 4 = 2 x 2) and station count, other material count.
    let two = model(2, InfeedMode::Hopper, vec![Station { name: "t".into(), material: 1, first: 0, end: 1, capacity: 1.0 }]);
    assert_eq!((two.state_len(), two.n_materials()), (one.state_len(), 2));
    assert!(!ws.fits(&two), "another material count");
}

/// The hand-scored line of `tests/data/hand-3step.json` (price 2, opportunity cost 1, a
/// station of capacity 0.5 on volume 1 of 2, start (1, 0) at r = 1, infeed 0.4), held at
/// r = 1: step values 1.0, 0.3, 0.8; the belt ends at (0.4, 0), so terminal prices (1, 10)
/// add 0.4: total 2.5, traced and untraced.
#[test]
fn traced_rollout_adds_the_terminal_value() {
    let m = model(2, InfeedMode::Hopper, vec![Station { name: "s".into(), material: 0, first: 1, end: 2, capacity: 0.5 }]);
    let start = State { x: vec![1.0, 0.0], r: 1.0 };
    let (u, inflow, terminal) = ([0.0; 3], [0.4; 3], [1.0, 10.0]);
    let mut ws = Workspace::new(&m);
    let tr = lcv::model::rollout_traced(&m, &start, &u, &inflow, Some(&terminal), &mut ws);
    assert_eq!(tr.r, vec![1.0; 3]);
    let values: Vec<f64> = tr.steps.iter().map(|s| s.value).collect();
    close(&values, &[1.0, 0.3, 0.8]);
    assert_abs_diff_eq!(tr.terminal, 0.4, epsilon = 1e-12);
    assert_abs_diff_eq!(tr.total, 2.5, epsilon = 1e-12);
    assert_abs_diff_eq!(lcv::model::rollout(&m, &start, &u, &inflow, Some(&terminal), &mut ws), 2.5, epsilon = 1e-12);
}

/// What the stations of one material picked, by hand.
#[test]
fn picked_of_sums_the_stations_of_a_material() {
    let mut acc = StepAccount::new(2, 3);
    acc.picked = vec![1.0, 2.0, 4.0];
    let materials = [0usize, 1, 0];
    assert_eq!(acc.picked_of(0, materials.iter().copied()), 5.0);
    assert_eq!(acc.picked_of(1, materials.iter().copied()), 2.0);
}
