//! The item-level plant: its binned state means what the LCV state means (density,
//! mass balance), stations pick at their capacity, and it is deterministic per seed.

use lcv::formulation::Formulation;
use lcv::plant::{build, ItemPlant, LcvPlant, Plant};
use lcv::sim::{simulate, SpeedPlan};

fn line(stations: &str, items: &str) -> Formulation {
    let text = format!(
        r#"
name = "t"
[belt]
length_m = 5.0
volumes = 20
step_s = 1.0
speed_min_m_s = 0.1
speed_max_m_s = 0.5
accel_max_m_s2 = 0.02
[[materials]]
name = "a"
price = 1.0
infeed_per_m = 4.0
[[materials]]
name = "b"
price = 2.0
infeed_per_m = 1.0
{stations}
[infeed]
cv = 0.0
{items}
"#
    );
    Formulation::from_toml_str(&text, "t").unwrap()
}

#[test]
fn binned_density_matches_the_model_and_mass_balances() {
    // No stations, constant infeed: the LCV state is phi = 4 * 0.25 = 1 and 0.25 per volume
    // on every volume; the item plant's binned state averages to the same.
    let f = line("", "[items]\nslip_cv = 0.1\n[[items.sizes]]\nmaterial = \"a\"\nlength_m = 0.12\nwidth_m = 0.07\nsize_cv = 0.2\n");
    let model = f.model();
    let mut plant = ItemPlant::new(&f, 5);
    let r = model.r_from_speed(0.33);
    let infeed = f.infeed_series(20_000, 5).unwrap();
    let mut x = vec![0.0; model.state_len()];
    let mut sum = vec![0.0; model.state_len()];
    let mut count = 0.0;
    for k in 0..infeed.steps() {
        plant.step(r, infeed.at(k));
        if k > 100 {
            plant.binned_state(&mut x);
            sum.iter_mut().zip(&x).for_each(|(s, v)| *s += v);
            count += 1.0;
        }
    }
    let m = model.n_volumes();
    for (i, want) in [(0usize, 1.0), (1, 0.25)] {
        // Skip the first volume (items straddling the infeed edge) and the last (discharge).
        for j in 1..m - 1 {
            let got = sum[i * m + j] / count;
            assert!((got - want).abs() < 0.06 * want, "material {i} volume {j}: {got} vs {want}");
        }
    }
    let res = simulate(&mut plant, &f.infeed_series(500, 6).unwrap(), &SpeedPlan::Constant(r), false, false);
    assert!(res.summary.max_mass_balance_residual < 1e-9);
}

#[test]
fn a_station_picks_at_its_capacity_less_its_misses() {
    // 30 picks/min = 0.5 per step on a stream of 4 * 0.5 = 2 items/step of `a`.
    let f = line("[[stations]]\nmaterial = \"a\"\nstart_m = 2.0\nend_m = 3.0\ncapacity_per_min = 30.0\n", "");
    let model = f.model();
    let r = model.r_from_speed(0.5);
    let steps = 4000;
    let infeed = f.infeed_series(steps, 2).unwrap();
    let mut plant = build(&f, lcv::formulation::PlantKind::Items, 2).unwrap();
    let res = simulate(plant.as_mut(), &infeed, &SpeedPlan::Constant(r), false, false);
    let rate = res.summary.picked[0] / steps as f64;
    assert!((rate - 0.5).abs() < 0.01, "pick rate {rate}");
    assert!(res.summary.max_mass_balance_residual < 1e-9);
    // The LCV plant picks the same capacity when saturated (after the first steps fill the belt).
    let mut lcv = LcvPlant::new(model.clone(), &f.initial_state());
    let res2 = simulate(&mut lcv, &infeed, &SpeedPlan::Constant(r), false, false);
    assert!((res2.summary.picked[0] / steps as f64 - 0.5).abs() < 2e-3);
    // Half the attempts miss: half the rate.
    let g = line(
        "[[stations]]\nmaterial = \"a\"\nstart_m = 2.0\nend_m = 3.0\ncapacity_per_min = 30.0\n",
        "[items]\nmiss_probability = 0.5\npick_order = \"random\"\n",
    );
    let mut p = build(&g, lcv::formulation::PlantKind::Items, 2).unwrap();
    let res3 = simulate(p.as_mut(), &infeed, &SpeedPlan::Constant(r), false, false);
    let rate = res3.summary.picked[0] / steps as f64;
    assert!((rate - 0.25).abs() < 0.02, "pick rate with misses {rate}");
}

#[test]
fn misses_and_wrong_picks_cost_what_they_say() {
    let st = "[[stations]]\nmaterial = \"b\"\nstart_m = 2.0\nend_m = 3.0\ncapacity_per_min = 600.0\n";
    let base = line(st, "");
    let r = base.model().r_from_speed(0.25);
    let infeed = base.infeed_series(4000, 3).unwrap();
    let run = |f: &Formulation| {
        let mut p = ItemPlant::new(f, 3);
        let res = simulate(&mut p, &infeed, &SpeedPlan::Constant(r), false, false);
        (res.summary.picked[1], p.wrong_picks().to_vec(), res.summary.infeed[1])
    };
    let (picked, wrong, fed) = run(&base);
    assert_eq!(wrong, vec![0.0, 0.0]);
    assert!(picked > 0.97 * fed, "a fast station takes (almost) all: {picked} of {fed}");
    let (_, wrong, _) = run(&line(st, "[items]\nwrong_pick_probability = 0.2\n"));
    assert!(wrong[0] > 0.0 && wrong[1] == 0.0, "wrong picks take the other material: {wrong:?}");
    // Same seed, same run.
    assert_eq!(run(&base), run(&base));
}
