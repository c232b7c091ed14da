//! `lcv simulate --estimate` end to end, and bad perception sections rejected by field.

use lcv::formulation::Formulation;

#[test]
fn simulate_items_estimate_reports_errors_as_json() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_lcv"))
        .args(["simulate", "--formulation", "paper-3mat", "--plant", "items", "--hours", "0.05", "--estimate", "--json"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["steps"], 180);
    let rmse = v["rmse"].as_array().unwrap();
    let mean = v["mean_per_volume"].as_array().unwrap();
    assert_eq!(rmse.len(), 3);
    assert_eq!(mean.len(), 3);
    // Bounds independent of the filter: items are counted per volume, so the counts are at
    // least Poisson-dispersed around their mean `mu` and guessing `mu` everywhere has an
    // RMSE of about `sqrt(mu)`; the filter sees the first 12 of 40 volumes and must do
    // clearly better (measured 0.22-0.32 against sqrt(mu) = 0.53-0.65). Whole items
    // cannot be located exactly: the RMSE stays above a tenth of that.
    for (k, (r, m)) in rmse.iter().zip(mean).enumerate() {
        let (r, m) = (r.as_f64().unwrap(), m.as_f64().unwrap());
        assert!(m > 0.1 && m < 1.0, "material {k}: mean {m} items per volume");
        assert!(r < 0.75 * m.sqrt(), "material {k}: rmse {r} vs sqrt(mean) {}", m.sqrt());
        assert!(r > 0.1 * m.sqrt(), "material {k}: rmse {r} implausibly small");
    }
    assert_eq!(v["rmse_per_volume"][0].as_array().unwrap().len(), 40);
    assert!(v["rejections"]["accepted"].as_u64().unwrap() > 100);
}

#[test]
fn bad_perception_fields_are_named() {
    let base = lcv::formulation::builtin("paper-3mat").unwrap();
    for (patch, field) in [
        ("[camera]\nfirst_volume = 0\nvolumes = 12\nconfusion = [[1.0, 0.0], [0.0, 1.0], [0.0, 1.0]]\n", "camera.confusion[0]"),
        ("[camera]\nvolumes = 41\n", "camera.volumes"),
        ("[camera]\nmiss_rate = 1.5\n", "camera.miss_rate"),
        ("[camera]\nhomography = [[1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.0, 1.0]]\n", "camera.homography"),
        ("[items]\nslip_cv = -1.0\n", "items.slip_cv"),
        ("[[items.sizes]]\nmaterial = \"glass\"\nlength_m = 0.1\nwidth_m = 0.1\n", "items.sizes[3].material"),
        ("[estimation]\nmeasurement_var = 0.0\nmeasurement_var_per_unit = 0.0\n", "estimation.measurement_var"),
    ] {
        // Replace the built-in sections by the patch (drop everything from `[items]` on).
        let cut = base.find("\n[items]").unwrap();
        let text = format!("{}\n{patch}", &base[..cut]);
        let text =
            if patch.starts_with("[[items.sizes]]") { format!("{}\n{}", &base[..base.find("\n[camera]").unwrap()], patch) } else { text };
        let e = Formulation::from_toml_str(&text, "t.toml").unwrap_err();
        assert!(e.to_string().starts_with(field), "{patch}: {e}");
        assert_eq!(e.exit_code(), 2);
    }
}
