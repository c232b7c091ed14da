//! Input limits: every size a user sets is bounded before anything is allocated, every
//! physical quantity lies in a plausible range, lists neither repeat nor come empty, and
//! options that do not apply are refused; all with exit status 2 and the field named.

mod cli_util;

use lcv::formulation::Formulation;
use lcv::harness::Suite;
use lcv::instance::Instance;
use lcv::plant::ItemPlant;

use cli_util::lcv_out as lcv;

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("lcv-input-limits-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// Exit 2, `field` named on stderr, no panic.
fn exits_2_naming(out: (i32, String, String), field: &str) {
    let (code, _, err) = out;
    assert_eq!(code, 2, "exit status for `{field}`: {err}");
    assert!(err.contains(field), "stderr should name `{field}`: {err}");
    assert!(!err.contains("panicked") && !err.contains("memory allocation"), "{err}");
}

/// paper-3mat with one substitution applied.
fn paper3(from: &str, to: &str) -> String {
    let text = lcv::formulation::builtin("paper-3mat").unwrap();
    assert!(text.contains(from), "fixture text `{from}` not in paper-3mat");
    text.replacen(from, to, 1)
}

fn write(name: &str, text: &str) -> String {
    let p = tmp(name);
    std::fs::write(&p, text).unwrap();
    p.to_str().unwrap().to_string()
}

fn invalid_field(text: &str) -> String {
    match Formulation::from_toml_str(text, "t.toml") {
        Err(lcv::Error::Invalid { field, .. }) => field,
        other => panic!("expected an invalid field, got {other:?}"),
    }
}

// ---------------------------------------------------------------- formulations

#[test]
fn an_absurd_surge_rate_is_rejected_by_validate_and_simulate() {
    let p = write("surge-rate.toml", &paper3("rate_per_hour = 12.0", "rate_per_hour = 1e300"));
    exits_2_naming(lcv(&["validate", &p]), "infeed.surges.rate_per_hour");
    exits_2_naming(lcv(&["simulate", "--formulation", &p, "--hours", "0.01"]), "infeed.surges.rate_per_hour");
    // Within the per-hour limit but on for days: too many surges at once.
    let long = paper3("rate_per_hour = 12.0", "rate_per_hour = 3600.0").replacen("duration_s = 60.0", "duration_s = 86400.0", 1);
    assert_eq!(invalid_field(&long), "infeed.surges.rate_per_hour");
}

#[test]
fn physical_quantities_are_bounded_at_their_documented_limits() {
    // (substitution accepted at the limit, substitution just past it, field)
    let cases = [
        ("price = 0.034 ", "price = 1e6 ", "price = 1.0000001e6 ", "materials[0].price"),
        ("price = 0.034 ", "price = -1e6 ", "price = 1e308 ", "materials[0].price"),
        ("cv = 0.5", "cv = 10.0", "cv = 1e300", "infeed.cv"),
        ("drift_cv = 0.2", "drift_cv = 10.0", "drift_cv = 10.5", "infeed.drift_cv"),
        ("infeed_per_m = 2.5", "infeed_per_m = 1e6", "infeed_per_m = 1e7", "materials[0].infeed_per_m"),
        ("capacity_per_min = 50.0", "capacity_per_min = 1e6", "capacity_per_min = 2e6", "stations[0].capacity_per_min"),
        ("intensity = 2.0", "intensity = 100.0", "intensity = 101.0", "infeed.surges.intensity"),
        ("tipping_fee = 0.0", "tipping_fee = 1e6", "tipping_fee = 1e300", "infeed.tipping_fee"),
        ("accel_max_m_s2 = 0.02", "accel_max_m_s2 = 100.0", "accel_max_m_s2 = 1e9", "belt.accel_max_m_s2"),
        ("forecast = \"mean\"", "forecast = \"mean\"\nmax_time_ms = 1e9", "forecast = \"mean\"\nmax_time_ms = 1e300", "mpc.max_time_ms"),
        (
            "forecast = \"mean\"",
            "forecast = \"mean\"\nmax_iterations = 10000000",
            "forecast = \"mean\"\nmax_iterations = 10000001",
            "mpc.max_iterations",
        ),
    ];
    for (from, ok, bad, field) in cases {
        Formulation::from_toml_str(&paper3(from, ok), "ok.toml").unwrap_or_else(|e| panic!("`{ok}` is at the limit: {e}"));
        assert_eq!(invalid_field(&paper3(from, bad)), field, "`{bad}`");
    }
    // A belt longer than 10 km (the length is checked first).
    let long = paper3("length_m = 10.0", "length_m = 10100.0").replacen("volumes = 40", "volumes = 40000", 1);
    assert_eq!(invalid_field(&long), "belt.length_m");
    exits_2_naming(lcv(&["validate", &write("price.toml", &paper3("price = 0.034 ", "price = 1e308 "))]), "materials[0].price");
}

#[test]
fn an_unknown_mpc_solver_is_rejected_at_validation() {
    let p = write("magic.toml", &paper3("forecast = \"mean\"", "forecast = \"mean\"\nsolver = \"magic\""));
    exits_2_naming(lcv(&["validate", &p]), "mpc.solver");
    let named = paper3("forecast = \"mean\"", "forecast = \"mean\"\nsolver = \"scp-qp\"");
    Formulation::from_toml_str(&named, "ok.toml").unwrap();
}

#[test]
fn surge_materials_may_not_be_empty_or_repeated() {
    let base = paper3("intensity = 2.0", "intensity = 2.0\nmaterials = []");
    assert_eq!(invalid_field(&base), "infeed.surges.materials");
    let twice = paper3("intensity = 2.0", "intensity = 2.0\nmaterials = [\"pet\", \"pet\"]");
    assert_eq!(invalid_field(&twice), "infeed.surges.materials[1]");
}

#[test]
fn an_item_size_given_twice_is_rejected() {
    let text = paper3("[[items.sizes]]", "[[items.sizes]]\nmaterial = \"pet\"\nlength_m = 0.2\nwidth_m = 0.1\n\n[[items.sizes]]");
    let f = invalid_field(&text);
    assert!(f.starts_with("items.sizes[") && f.ends_with("].material"), "{f}");
}

// ---------------------------------------------------------------- the items plant

/// One material on a 10 m belt, no fluctuation, no surges, item quantity 1.
fn one_material(mode_line: &str, speed_min: &str) -> String {
    format!(
        r#"
name = "t"
[belt]
length_m = 10.0
volumes = 40
step_s = 1.0
speed_min_m_s = {speed_min}
speed_max_m_s = 0.5
accel_max_m_s2 = 0.02
[[materials]]
name = "a"
price = 1.0
{mode_line}
[infeed]
mode = "{}"
"#,
        if mode_line.contains("per_min") { "metered" } else { "hopper" }
    )
}

#[test]
fn the_item_count_is_limited_before_the_plant_is_built() {
    // Hopper: items on the belt = density (1/m) x 10 m. 1e5/m gives exactly 1e6.
    let at = Formulation::from_toml_str(&one_material("infeed_per_m = 1e5", "0.1"), "t").unwrap();
    ItemPlant::check(&at).unwrap();
    let past = Formulation::from_toml_str(&one_material("infeed_per_m = 1.001e5", "0.1"), "t").unwrap();
    match ItemPlant::check(&past) {
        Err(lcv::Error::Invalid { field, .. }) => assert_eq!(field, "materials[0].infeed_per_m"),
        other => panic!("{other:?}"),
    }
    // Metered: rate (1/min) / 60 x transit at the slowest speed (10 m / 0.015625 m/s = 640 s):
    // 93,750/min gives exactly 1e6.
    let at = Formulation::from_toml_str(&one_material("infeed_per_min = 93750.0", "0.015625"), "t").unwrap();
    ItemPlant::check(&at).unwrap();
    let past = Formulation::from_toml_str(&one_material("infeed_per_min = 93760.0", "0.015625"), "t").unwrap();
    assert!(ItemPlant::check(&past).is_err());
    // Through the command line: a surging material at 1e5/m peaks at (1 + 2) x 1e5 x 10 m.
    let p = write("items.toml", &paper3("infeed_per_m = 2.5", "infeed_per_m = 1e5"));
    exits_2_naming(lcv(&["simulate", "--formulation", &p, "--plant", "items", "--hours", "0.01"]), "materials[0].infeed_per_m");
    // The LCV plant takes the same infeed: only the items plant stores one entry per item.
    let (code, _, err) = lcv(&["simulate", "--formulation", &p, "--hours", "0.01"]);
    assert_eq!(code, 0, "{err}");
}

#[test]
fn the_kalman_filter_size_is_limited_before_it_is_built() {
    // 3 materials x 5000^2 volumes = 7.5e7 covariance entries, beyond 5e7; the MPC alone
    // (materials x volumes x horizon = 3 x 5000 x 100) is fine.
    let text = paper3("volumes = 40", "volumes = 5000");
    let f = Formulation::from_toml_str(&text, "t").unwrap();
    match f.check_filter_size() {
        Err(lcv::Error::Invalid { field, .. }) => assert_eq!(field, "belt.volumes"),
        other => panic!("{other:?}"),
    }
    Formulation::load("paper-4mat").unwrap().check_filter_size().unwrap();
    let p = write("filter.toml", &text);
    exits_2_naming(lcv(&["simulate", "--formulation", &p, "--estimate", "--hours", "0.001"]), "belt.volumes");
}

// ---------------------------------------------------------------- instances

fn snapshot_json() -> serde_json::Value {
    let f = Formulation::load("paper-2mat").unwrap();
    let inst = lcv::instance::snapshot(&f, 50, 0.3, 1, lcv::formulation::Forecast::Mean).unwrap();
    serde_json::to_value(&inst).unwrap()
}

fn instance_field(v: &serde_json::Value) -> String {
    match Instance::from_json_str(&v.to_string(), "i.json") {
        Err(lcv::Error::Invalid { field, .. }) => field,
        other => panic!("expected an invalid field, got {other:?}"),
    }
}

#[test]
fn instance_quantities_and_prices_are_bounded() {
    let base = snapshot_json();
    Instance::from_json_str(&base.to_string(), "i.json").unwrap();
    let mut v = base.clone();
    v["forecast"][3][1] = serde_json::json!(1e308);
    assert_eq!(instance_field(&v), "forecast[3][1]");
    v["forecast"][3][1] = serde_json::json!(1e12);
    Instance::from_json_str(&v.to_string(), "i.json").unwrap();
    let mut v = base.clone();
    v["model"]["economics"]["price"][0] = serde_json::json!(1e308);
    assert_eq!(instance_field(&v), "model.economics.price[0]");
    let mut v = base.clone();
    v["model"]["economics"]["opportunity_cost"][1] = serde_json::json!(-2e6);
    assert_eq!(instance_field(&v), "model.economics.opportunity_cost[1]");
    let mut v = base.clone();
    v["start"]["x"][5] = serde_json::json!(1e300);
    assert_eq!(instance_field(&v), "start.x[5]");
    let mut v = base.clone();
    v["model"]["belt"]["stations"][0]["capacity"] = serde_json::json!(1e300);
    assert_eq!(instance_field(&v), "model.belt.stations[0].capacity");
    // Through the command line.
    let mut v = base;
    v["forecast"][0][0] = serde_json::json!(1e308);
    let p = write("inst.json", &v.to_string());
    exits_2_naming(lcv(&["solve", "--instance", &p, "--solver", "constant"]), "forecast[0][0]");
}

// ---------------------------------------------------------------- suites

const OPEN: &str = r#"
name = "s"
time_limit_s = 1.0
[[instances]]
name = "a"
formulation = "paper-2mat"
"#;

const SOLVER: &str = "\n[[solvers]]\nname = \"constant\"\n";

fn suite_field(text: &str) -> String {
    match Suite::from_toml_str(text, "s.toml") {
        Err(lcv::Error::Invalid { field, .. }) => field,
        other => panic!("expected an invalid field, got {other:?}"),
    }
}

#[test]
fn suite_sizes_are_limited_before_anything_is_drawn() {
    let count = format!("{OPEN}random_steps = {{ count = 1000000000, min = 0, max = 100 }}{SOLVER}");
    assert_eq!(suite_field(&count), "instances[0].random_steps.count");
    let seeds = format!("{OPEN}steps = [10]\nseed_count = 1000000000{SOLVER}");
    assert_eq!(suite_field(&seeds), "instances[0].seed_count");
    // Each alone within the limit, together beyond it: 1000 seeds x 1001 steps.
    let both = format!("{OPEN}random_steps = {{ count = 1001, min = 0, max = 100000 }}\nseed_count = 1000{SOLVER}");
    assert_eq!(suite_field(&both), "instances[0]");
    let ok = format!("{OPEN}random_steps = {{ count = 1000, min = 0, max = 100000 }}\nseed_count = 1000{SOLVER}");
    Suite::from_toml_str(&ok, "s.toml").unwrap();
    let far = format!("{OPEN}steps = [20000000]{SOLVER}");
    assert_eq!(suite_field(&far), "instances[0].steps[0]");
    let time = format!("{OPEN}steps = [10]{SOLVER}").replacen("time_limit_s = 1.0", "time_limit_s = 1e300", 1);
    assert_eq!(suite_field(&time), "time_limit_s");
    // Found by the fuzz test: a positive time too small to be a duration is no budget.
    let tiny = format!("{OPEN}steps = [10]{SOLVER}").replacen("time_limit_s = 1.0", "time_limit_s = 1e-320", 1);
    assert_eq!(suite_field(&tiny), "time_limit_s");
    let cl = CLOSED.replacen("seeds = [5]", "seed_count = 1000000000", 1);
    assert_eq!(suite_field(&cl), "closed_loop.seed_count");
    let p = write("count.toml", &count);
    exits_2_naming(lcv(&["bench", "--suite", &p, "--out", tmp("count-out").to_str().unwrap()]), "instances[0].random_steps.count");
}

#[test]
fn suite_lists_may_not_repeat_or_come_empty() {
    assert_eq!(suite_field(&format!("{OPEN}steps = [10]\nseeds = [1, 1]{SOLVER}")), "instances[0].seeds[1]");
    assert_eq!(suite_field(&format!("{OPEN}steps = [10, 20, 10]{SOLVER}")), "instances[0].steps[2]");
    assert_eq!(suite_field(&format!("{OPEN}steps = [10]\nvolumes = [20, 20]{SOLVER}")), "instances[0].volumes[1]");
    assert_eq!(suite_field(&format!("{OPEN}steps = [10]\nseeds = []{SOLVER}")), "instances[0].seeds");
    assert_eq!(suite_field(&format!("{OPEN}steps = [10]\nvolumes = []{SOLVER}")), "instances[0].volumes");
    assert_eq!(suite_field(&CLOSED.replacen("seeds = [5]", "seeds = [5, 5]", 1)), "closed_loop.seeds[1]");
    assert_eq!(suite_field(&CLOSED.replacen("seeds = [5]", "seeds = []", 1)), "closed_loop.seeds");
    let twice = CLOSED.replacen("[\"paper-2mat\"]", "[\"paper-2mat\", \"paper-2mat\"]", 1);
    assert_eq!(suite_field(&twice), "closed_loop.formulations[1]");
    let p = write("dup.toml", &format!("{OPEN}steps = [10]\nseeds = [1, 1]{SOLVER}"));
    exits_2_naming(lcv(&["bench", "--suite", &p, "--out", tmp("dup-out").to_str().unwrap()]), "instances[0].seeds[1]");
    Suite::from_toml_str(&format!("{OPEN}steps = [10]\nseeds = [1, 2]{SOLVER}"), "s.toml").unwrap();
    let files = "name = \"s\"\ntime_limit_s = 1.0\n[[instances]]\nname = \"f\"\nfiles = [\"a.json\", \"b.json\", \"a.json\"]\n";
    assert_eq!(suite_field(&format!("{files}{SOLVER}")), "instances[0].files[2]");
}

const CLOSED: &str = r#"
name = "cl"
kind = "closed-loop"
time_limit_s = 1.0
[closed_loop]
formulations = ["paper-2mat"]
seeds = [5]
hours = 0.01
controllers = [{ name = "local" }, { name = "mpc", solver = "lbfgs-adjoint" }]
"#;

#[test]
fn closed_loop_controllers_are_checked_before_the_first_run() {
    Suite::from_toml_str(CLOSED, "cl.toml").unwrap();
    let solver = CLOSED.replacen("solver = \"lbfgs-adjoint\"", "solver = \"magic\"", 1);
    assert_eq!(suite_field(&solver), "closed_loop.controllers[1].solver");
    let name = CLOSED.replacen("name = \"mpc\", solver = \"lbfgs-adjoint\"", "name = \"magic\"", 1);
    assert_eq!(suite_field(&name), "closed_loop.controllers[1].name");
    let local_solver = CLOSED.replacen("{ name = \"local\" }", "{ name = \"local\", solver = \"panoc\" }", 1);
    assert_eq!(suite_field(&local_solver), "closed_loop.controllers[0].solver");
    let settings = CLOSED.replacen("solver = \"lbfgs-adjoint\"", "solver = \"lbfgs-adjoint\", settings = { nonsense = 1 }", 1);
    assert!(suite_field(&settings).starts_with("closed_loop.controllers[1].settings"));
    // A constant speed outside the belt needs the formulation: checked when the suite
    // loads its formulations, before any run.
    let fast = CLOSED.replacen("{ name = \"local\" }", "{ name = \"constant\", settings = { speed_m_s = 9.0 } }", 1);
    let s = Suite::from_toml_str(&fast, "cl.toml").unwrap();
    match s.closed_loop_formulations() {
        Err(lcv::Error::Invalid { field, .. }) => assert_eq!(field, "closed_loop.controllers[0].settings.speed_m_s"),
        other => panic!("{other:?}"),
    }
    // Through `lcv bench`: the bad controller comes last, and nothing has run.
    let p = write("cl.toml", &solver);
    let out = tmp("cl-out");
    exits_2_naming(lcv(&["bench", "--suite", &p, "--out", out.to_str().unwrap()]), "closed_loop.controllers[1]");
    let rows = std::fs::read_to_string(out.join("closed_loop.csv")).unwrap_or_default();
    assert!(rows.lines().count() <= 1, "no run before the check: {rows}");
    let p = write("cl-fast.toml", &fast);
    let out = tmp("cl-fast-out");
    exits_2_naming(lcv(&["bench", "--suite", &p, "--out", out.to_str().unwrap()]), "closed_loop.controllers[0]");
    assert!(!out.exists(), "nothing written before the check");
}

#[test]
fn committed_suites_still_load() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/benchmarks");
    let mut seen = 0;
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "toml") {
            let s = Suite::load(p.to_str().unwrap()).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            if s.closed_loop.is_some() {
                s.closed_loop_formulations().unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            }
            seen += 1;
        }
    }
    assert!(seen >= 7, "{seen} suites");
}

// ---------------------------------------------------------------- lcv paper, lcv simulate

#[test]
fn paper_sizes_and_lists_are_checked_before_anything_runs() {
    let out = tmp("paper-out");
    let o = out.to_str().unwrap();
    exits_2_naming(lcv(&["paper", "--out", o, "--runs", "1000000000"]), "--runs");
    exits_2_naming(lcv(&["paper", "--out", o, "--sweep", "--sweep-runs", "0"]), "--sweep-runs");
    exits_2_naming(lcv(&["paper", "--out", o, "--sweep-runs", "3"]), "--sweep-runs");
    exits_2_naming(lcv(&["paper", "--out", o, "--materials", "2,2"]), "--materials");
    exits_2_naming(lcv(&["paper", "--out", o, "--materials", "5"]), "--materials");
    exits_2_naming(lcv(&["paper", "--out", o, "--hours", "1e9"]), "--hours");
    assert!(!out.exists(), "nothing written before the checks");
}

#[test]
fn simulate_refuses_options_that_do_not_apply() {
    let t = tmp("t.xlsx");
    exits_2_naming(lcv(&["simulate", "--hours", "0.01", "--trace", t.to_str().unwrap()]), "--trace");
    assert!(!t.exists());
    exits_2_naming(lcv(&["simulate", "--hours", "0.01", "--with-state"]), "--with-state");
    let csv = tmp("t.csv");
    let (code, _, err) = lcv(&["simulate", "--hours", "0.01", "--trace", csv.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    assert!(std::fs::read_to_string(&csv).unwrap().lines().count() > 1);
}

#[test]
fn an_mpc_budget_below_a_microsecond_is_rejected() {
    let text = paper3("[mpc]\n", "[mpc]\nmax_time_ms = 1e-320\n");
    assert_eq!(invalid_field(&text), "mpc.max_time_ms");
    Formulation::from_toml_str(&paper3("[mpc]\n", "[mpc]\nmax_time_ms = 0.001\n"), "ok.toml").unwrap();
}
