//! Invariants of the step model on random formulations and speeds.

use lcv::model::{Belt, Economics, InfeedMode, Model, Station, Workspace};
use proptest::prelude::*;

fn arb_model() -> impl Strategy<Value = (Model, Vec<f64>, Vec<f64>, f64)> {
    (1usize..4, 1usize..30, any::<bool>()).prop_flat_map(|(n, m, metered)| {
        let stations = prop::collection::vec((0..n, 0..m, 1usize..6, 0.0f64..5.0), 0..5);
        (
            Just((n, m, metered)),
            stations,
            prop::collection::vec(0.0f64..10.0, n * m),
            prop::collection::vec(0.0f64..3.0, n),
            0.0f64..=(m as f64),
        )
            .prop_map(|((n, m, metered), st, x, q, r)| {
                let stations = st
                    .into_iter()
                    .enumerate()
                    .map(|(k, (mat, first, len, cap))| Station {
                        name: format!("s{k}"),
                        material: mat,
                        first,
                        end: (first + len).min(m),
                        capacity: cap,
                    })
                    .collect();
                let model = Model {
                    materials: (0..n).map(|i| format!("m{i}")).collect(),
                    belt: Belt {
                        volumes: m,
                        stations,
                        infeed_mode: if metered { InfeedMode::Metered } else { InfeedMode::Hopper },
                        r_min: 0.0,
                        r_max: m as f64,
                        u_min: -1.0,
                        u_max: 1.0,
                    },
                    economics: Economics { price: vec![1.0; n], opportunity_cost: vec![1.0; n], tipping_fee: 0.0 },
                    dx_m: 1.0,
                    dt_s: 1.0,
                };
                (model, x, q, r)
            })
    })
}

/// The paper's shift matrix applied literally: `(L(s) x)_j = x_{j-s}` for `j >= s`.
fn shift(x: &[f64], s: usize) -> Vec<f64> {
    (0..x.len()).map(|j| if j >= s { x[j - s] } else { 0.0 }).collect()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    #[test]
    fn mass_balance_and_non_negativity((model, x0, q, r) in arb_model()) {
        prop_assume!(model.validate("m").is_ok());
        let (n, m) = (model.n_materials(), model.n_volumes());
        let mut ws = Workspace::new(&model);
        ws.x.copy_from_slice(&x0);
        ws.step(&model, r, &q);
        for i in 0..n {
            let before: f64 = x0[i * m..(i + 1) * m].iter().sum();
            let after: f64 = ws.x[i * m..(i + 1) * m].iter().sum();
            let picked: f64 = model.belt.stations.iter().zip(&ws.acc.picked).filter(|(s, _)| s.material == i).map(|(_, p)| p).sum();
            let residual = before + ws.acc.infeed[i] - after - picked - ws.acc.discharged[i];
            let scale = before + ws.acc.infeed[i] + 1.0;
            prop_assert!(residual.abs() <= 1e-9 * scale, "material {i}: residual {residual}");
        }
        prop_assert!(ws.x.iter().all(|v| *v >= 0.0));
        prop_assert!(ws.acc.picked.iter().zip(&model.belt.stations).all(|(p, s)| *p >= 0.0 && *p <= s.capacity + 1e-12));
    }

    #[test]
    fn integer_speeds_are_pure_shifts((model, x0, _q, r) in arb_model()) {
        let mut model = model;
        model.belt.stations.clear();
        let (n, m) = (model.n_materials(), model.n_volumes());
        let s = r.floor() as usize;
        let mut ws = Workspace::new(&model);
        ws.x.copy_from_slice(&x0);
        ws.step(&model, s as f64, &vec![0.0; n]);
        for i in 0..n {
            let want = shift(&x0[i * m..(i + 1) * m], s);
            prop_assert_eq!(&ws.x[i * m..(i + 1) * m], &want[..]);
        }
    }

    #[test]
    fn fractional_speed_interpolates_the_neighbouring_shifts((model, x0, _q, r) in arb_model()) {
        let mut model = model;
        model.belt.stations.clear();
        let (n, m) = (model.n_materials(), model.n_volumes());
        let (s, f) = (r.floor() as usize, r - r.floor());
        let mut ws = Workspace::new(&model);
        ws.x.copy_from_slice(&x0);
        ws.step(&model, r, &vec![0.0; n]);
        for i in 0..n {
            let a = shift(&x0[i * m..(i + 1) * m], s);
            let b = shift(&x0[i * m..(i + 1) * m], s + 1);
            for j in 0..m {
                let want = (1.0 - f) * a[j] + f * b[j];
                prop_assert!((ws.x[i * m + j] - want).abs() <= 1e-12 * (1.0 + want.abs()));
            }
        }
    }
}
