//! Exit codes of `snapshot`, `solve`, `infeed`, `report` and `bench merge`: bad input is
//! exit 2 with a message naming the field (or the file and line), never a panic.

mod cli_util;

use cli_util::{exits_2_naming, lcv, tmp};

/// Each case: exit 2, and stderr names `field`.
fn check(cases: &[(Vec<&str>, &str)]) {
    for (args, field) in cases {
        exits_2_naming(args, field);
    }
}

#[test]
fn snapshot_solve_and_infeed_name_the_bad_field() {
    let d = tmp("flags");
    let inst = d.join("inst.json");
    let (code, err) = lcv(&["snapshot", "--at-step", "10", "--out", inst.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    let bad_inst = d.join("bad.json");
    std::fs::write(&bad_inst, "{\"schema\": \"lcv-instance/1\"}").unwrap();
    let wrong_schema = d.join("schema.json");
    std::fs::write(&wrong_schema, std::fs::read_to_string(&inst).unwrap().replacen("lcv-instance/1", "lcv-instance/9", 1)).unwrap();
    let out = d.join("x.json");
    let (i, o, b, w) = (inst.to_str().unwrap(), out.to_str().unwrap(), bad_inst.to_str().unwrap(), wrong_schema.to_str().unwrap());
    check(&[
        (vec!["snapshot", "--at-step", "99999999", "--out", o], "at_step"),
        (vec!["snapshot", "--at-step", "10", "--speed=9", "--out", o], "--speed"),
        (vec!["snapshot", "--at-step", "10", "--speed=-1", "--out", o], "--speed"),
        (vec!["snapshot", "--at-step", "10", "--formulation", "nope", "--out", o], "formulation"),
        (vec!["snapshot", "--at-step", "10", "--forecast", "psychic", "--out", o], "--forecast"),
        (vec!["solve", "--instance", i, "--max-time-ms=-1"], "--max-time-ms"),
        (vec!["solve", "--instance", i, "--solver", "nope"], "solver"),
        (vec!["solve", "--instance", i, "--settings", "[1]"], "--settings"),
        (vec!["solve", "--instance", b], "name"),
        (vec!["solve", "--instance", w], "schema"),
        (vec!["solve", "--instance", d.join("missing.json").to_str().unwrap()], "missing.json"),
        (vec!["infeed", "--hours=-1", "--out", o], "--hours"),
        (vec!["infeed", "--hours", "1e12", "--out", o], "--hours"),
        (vec!["infeed", "--hours", "0.01", "--formulation", "nope", "--out", o], "formulation"),
    ]);
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn report_and_bench_merge_name_the_bad_file_or_shard() {
    let d = tmp("runs");
    let suite = d.join("s.toml");
    std::fs::write(
        &suite,
        "name = \"x\"\ntime_limit_s = 3600.0\n[[instances]]\nname = \"p2\"\nformulation = \"paper-2mat\"\nsteps = [60, 90]\n[[solvers]]\nname = \"constant\"\n",
    )
    .unwrap();
    let s = suite.to_str().unwrap();
    for k in 1..=2 {
        let out = d.join(format!("s{k}"));
        let (code, err) = lcv(&["bench", "--suite", s, "--out", out.to_str().unwrap(), "--shard", &format!("{k}/2")]);
        assert_eq!(code, 0, "{err}");
    }
    let whole = d.join("whole");
    let (code, err) = lcv(&["bench", "--suite", s, "--out", whole.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    // A results table with a cell that is not a number.
    let bad = d.join("bad");
    std::fs::create_dir_all(&bad).unwrap();
    std::fs::copy(whole.join("meta.json"), bad.join("meta.json")).unwrap();
    let text = std::fs::read_to_string(whole.join("results.csv")).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let col = header.iter().position(|c| *c == "value").unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let mut cells: Vec<String> = lines[1].split(',').map(String::from).collect();
    cells[col] = "abc".into();
    lines[1] = cells.join(",");
    std::fs::write(bad.join("results.csv"), lines.join("\n") + "\n").unwrap();
    // A directory whose meta.json is not JSON.
    let torn = d.join("torn");
    std::fs::create_dir_all(&torn).unwrap();
    std::fs::write(torn.join("meta.json"), "{").unwrap();
    let (s1, s2, m) = (d.join("s1"), d.join("s2"), d.join("merged"));
    let (s1, s2, m) = (s1.to_str().unwrap(), s2.to_str().unwrap(), m.to_str().unwrap());
    check(&[
        (vec!["report", bad.to_str().unwrap()], "line 2: column `value`"),
        (vec!["report", torn.to_str().unwrap()], "meta.json"),
        (vec!["report", d.join("nowhere").to_str().unwrap()], "nowhere"),
        (vec!["bench", "merge", "--out", m, s1], "shard 2/2 is missing"),
        (vec!["bench", "merge", "--out", m, s1, s1], "shard 1/2"),
        (vec!["bench", "merge", "--out", m, s1, whole.to_str().unwrap()], "shard"),
        (vec!["bench", "merge", "--out", m, s1, torn.to_str().unwrap()], "meta.json"),
    ]);
    // The good shards still merge.
    let (code, err) = lcv(&["bench", "merge", "--out", m, s1, s2]);
    assert_eq!(code, 0, "{err}");
    let _ = std::fs::remove_dir_all(d);
}
