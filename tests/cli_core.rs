//! The command line of the core: shipped formulations validate, bad input exits 2 with
//! a message naming the field, and the open-loop commands agree with the library.

mod cli_util;

use cli_util::lcv_out as lcv;

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("lcv-cli-core-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn every_shipped_formulation_validates_by_path_and_by_name() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/formulations");
    let mut seen = 0;
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "toml") {
            let (code, out, err) = lcv(&["validate", p.to_str().unwrap()]);
            assert_eq!(code, 0, "{}: {err}", p.display());
            assert!(out.contains(": ok"), "{out}");
            let name = p.file_stem().unwrap().to_str().unwrap();
            let (code, _, err) = lcv(&["validate", name]);
            assert_eq!(code, 0, "built-in {name}: {err}");
            seen += 1;
        }
    }
    assert!(seen >= 6, "expected the six shipped formulations, found {seen}");
}

/// paper-3mat with one substitution applied.
fn broken(from: &str, to: &str) -> String {
    let text = lcv::formulation::builtin("paper-3mat").unwrap();
    assert!(text.contains(from), "fixture text `{from}` not in paper-3mat");
    text.replacen(from, to, 1)
}

fn rejects(text: &str, field: &str, reason: &str) {
    let p = tmp(&format!("bad-{}.toml", field.replace(['[', ']', '.'], "_")));
    std::fs::write(&p, text).unwrap();
    let (code, _, err) = lcv(&["validate", p.to_str().unwrap()]);
    assert_eq!(code, 2, "exit status for {field}: {err}");
    assert!(err.contains(field), "message should name `{field}`: {err}");
    assert!(err.contains(reason), "message should say `{reason}`: {err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn bad_formulations_exit_2_naming_the_field() {
    rejects(&broken("kind = \"human\"", "kind = \"human\"\nspeeed = 3"), "speeed", "unknown field");
    rejects(&broken("end_m = 9.0", "end_m = 12.5"), "stations[2].end_m", "12.5 is beyond the belt length 10.0");
    rejects(&broken("price = 0.0225", "price = nan"), "materials[1].price", "not a finite number");
    rejects(&broken("volumes = 40", "volumes = 40000000"), "belt.volumes", "outside");
    rejects(&broken("forecast = \"mean\"", "forecast = \"mean\"\nhorizon_steps = 1000000"), "mpc.horizon_steps", "exceeds the limit");
    rejects(&broken("speed_max_m_s = 0.5", "speed_max_m_s = 50.0"), "belt.speed_max_m_s", "beyond the belt");
    rejects(&broken("material = \"pet\"", "material = \"glass\""), "stations[2].material", "not one of the materials");
    rejects(&broken("step_s = 1.0", "step_s = -1.0"), "belt.step_s", "must be positive");
}

#[test]
fn missing_file_and_malformed_toml_exit_2() {
    let (code, _, err) = lcv(&["validate", "no/such/file.toml"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("no/such/file.toml"), "{err}");
    let p = tmp("syntax.toml");
    std::fs::write(&p, "name = \"x\"\n[belt\n").unwrap();
    let (code, _, err) = lcv(&["validate", p.to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("line 2"), "{err}");
}

#[test]
fn simulate_json_summary_is_consistent() {
    let (code, out, err) = lcv(&["simulate", "--hours", "0.2", "--speed", "0.25", "--json"]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["steps"], 720);
    assert!((v["average_speed_m_s"].as_f64().unwrap() - 0.25).abs() < 1e-12);
    assert!(v["max_mass_balance_residual"].as_f64().unwrap() < 1e-12);
    // Value = sum over materials of price * picked - price * missed (o = price, no fee).
    let prices = [0.034, 0.0225, 0.009];
    let want: f64 = (0..3).map(|i| prices[i] * (v["picked"][i].as_f64().unwrap() - v["missed"][i].as_f64().unwrap())).sum();
    assert!((v["value"].as_f64().unwrap() - want).abs() < 1e-9, "{} vs {want}", v["value"]);
    let (code, _, err) = lcv(&["simulate", "--speed", "0.9"]);
    assert_eq!(code, 2);
    assert!(err.contains("--speed"), "{err}");
}

#[test]
fn snapshot_then_rollout_scores_like_the_library() {
    let inst = tmp("inst.json");
    let (code, _, err) = lcv(&["snapshot", "--at-step", "200", "--out", inst.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    let text = std::fs::read_to_string(&inst).unwrap();
    let i = lcv::instance::Instance::from_json_str(&text, "inst.json").unwrap();
    assert_eq!(i.horizon, 100);
    let u: Vec<f64> = (0..100).map(|k| if k < 10 { -0.05 } else { 0.01 }).collect();
    let controls = tmp("u.csv");
    std::fs::write(&controls, format!("u\n{}\n", u.iter().map(|v| v.to_string()).collect::<Vec<_>>().join("\n"))).unwrap();
    let (code, out, err) = lcv(&["rollout", "--instance", inst.to_str().unwrap(), "--controls", controls.to_str().unwrap(), "--json"]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let mut ws = lcv::model::Workspace::new(&i.model);
    let want = i.score(&u, &mut ws);
    assert!((v["total"].as_f64().unwrap() - want).abs() < 1e-12);
    // A plan outside the rate limits is rejected, naming the step.
    std::fs::write(&controls, "u\n".to_string() + &"0.5\n".repeat(100)).unwrap();
    let (code, _, err) = lcv(&["rollout", "--instance", inst.to_str().unwrap(), "--controls", controls.to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("controls[0]"), "{err}");
}

#[test]
fn infeed_csv_round_trips_through_a_csv_formulation() {
    let csv = tmp("infeed.csv");
    let (code, _, err) = lcv(&["infeed", "--hours", "0.05", "--out", csv.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    let f = lcv::formulation::Formulation::load("paper-3mat").unwrap();
    let generated = f.infeed_series(180, f.seed).unwrap();
    let names: Vec<String> = f.materials.iter().map(|m| m.name.clone()).collect();
    let back = lcv::infeed::read_csv(csv.to_str().unwrap(), &names, f.infeed_scale(), 180, 1.0).unwrap();
    assert_eq!(back.values.len(), generated.values.len());
    assert_eq!(back.values.len(), 180 * names.len());
    for (a, b) in generated.values.iter().zip(&back.values) {
        assert!((a - b).abs() <= 1e-12 * a.abs().max(1.0));
    }
}

/// `lcv rollout` on the hand-scored instance `tests/data/hand-3step.json` (its README
/// works the values out): holding the speed is worth 2.1, slowing to r = 0.5 is worth 2.05.
#[test]
fn rollout_of_a_hand_scored_instance() {
    let inst = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/hand-3step.json");
    for (plan, want) in [("0\n0\n0\n", 2.1), ("-0.5\n0\n0\n", 2.05)] {
        let controls = tmp(&format!("hand-{want}.csv"));
        std::fs::write(&controls, format!("u\n{plan}")).unwrap();
        let (code, out, err) = lcv(&["rollout", "--instance", inst, "--controls", controls.to_str().unwrap(), "--json"]);
        assert_eq!(code, 0, "{err}");
        let v: serde_json::Value = serde_json::from_str(&out).unwrap();
        let total = v["total"].as_f64().unwrap();
        assert!((total - want).abs() < 1e-12, "plan {plan:?}: {total} vs {want} by hand");
    }
}
