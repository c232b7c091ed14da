//! `lcv network`: bad input exits 2 naming the field; a tiny run writes every table and
//! figure, and the same command gives the same tables.

use std::process::Command;

fn lcv(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_lcv")).args(args).output().unwrap()
}

#[test]
fn bad_input_exits_2_naming_the_field() {
    let out = lcv(&["network", "--formulation", "no-such-network", "--out", "/tmp/lcv-network-bad"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("formulation"));
    let out = lcv(&["network", "--runs", "0", "--out", "/tmp/lcv-network-bad"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--runs"));
    let out = lcv(&["network", "--hours", "-1", "--out", "/tmp/lcv-network-bad"]);
    assert_eq!(out.status.code(), Some(2));
    let out = lcv(&["network", "--state", "perfect", "--out", "/tmp/lcv-network-bad"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--state"));
}

#[test]
fn a_tiny_run_writes_the_tables_and_figures_and_repeats() {
    let dir = std::env::temp_dir().join(format!("lcv-network-cli-{}", std::process::id()));
    let d = dir.to_str().unwrap();
    let args = ["network", "--formulation", "network-2belt", "--runs", "2", "--hours", "0.01", "--seed", "3", "--out", d];
    let out = lcv(&args);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for f in [
        "runs.csv",
        "table.md",
        "table.csv",
        "table.json",
        "table.tex",
        "fig_profit_network-2belt.svg",
        "fig_speeds_network-2belt_centralized.svg",
        "fig_loads_network-2belt_centralized.svg",
        "fig_loads_network-2belt_distributed.svg",
    ] {
        assert!(dir.join(f).exists(), "{f}");
    }
    let runs = std::fs::read_to_string(dir.join("runs.csv")).unwrap();
    // A header and 2 seeds x 5 controllers.
    assert_eq!(runs.lines().count(), 1 + 2 * 5);
    let again = lcv(&args);
    assert!(again.status.success());
    assert_eq!(std::fs::read_to_string(dir.join("runs.csv")).unwrap(), runs);
    // The loads figure names every station of the line.
    let svg = std::fs::read_to_string(dir.join("fig_loads_network-2belt_centralized.svg")).unwrap();
    for st in ["presort / human-cardboard", "containers / robot-pet", "containers / human-aluminium"] {
        assert!(svg.contains(st), "{st}");
    }
    // The default sees through cameras; `--state true` is the true-state loop: another
    // centralized profit, the same constant twin (it sees no camera).
    let mut t = args.to_vec();
    t.extend(["--state", "true"]);
    assert!(lcv(&t).status.success());
    let truth = std::fs::read_to_string(dir.join("runs.csv")).unwrap();
    let row = |text: &str, c: &str| text.lines().find(|l| l.contains(&format!(",3,{c},"))).unwrap().to_string();
    assert_ne!(row(&truth, "centralized"), row(&runs, "centralized"));
    assert_eq!(row(&truth, "constant"), row(&runs, "constant"));
    assert!(std::fs::read_to_string(dir.join("table.md")).unwrap().contains("--state true"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn validate_reads_network_files_and_names_the_bad_field() {
    let out = lcv(&["validate", "formulations/network-mrf.toml", "network-2belt"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("4 belts"));
    let text = std::fs::read_to_string("formulations/network-2belt.toml").unwrap().replace("fraction = 1.0", "fraction = 1.5");
    let p = std::env::temp_dir().join(format!("lcv-network-bad-{}.toml", std::process::id()));
    std::fs::write(&p, text).unwrap();
    let out = lcv(&["validate", p.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("edges[0].fraction"), "{}", String::from_utf8_lossy(&out.stderr));
    std::fs::remove_file(&p).ok();
}
