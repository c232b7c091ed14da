//! Resume logic of the results tables (`src/harness/table.rs`): a second kill, a torn
//! header, a row cut inside a quoted cell, a header that is not the table's, and a
//! closed-loop table resumed, each ending with the rows of an uninterrupted run.

use std::path::{Path, PathBuf};

use lcv::harness::table::Kind;
use lcv::harness::{self, RunOptions, Suite, Table, OPEN_LOOP_COLUMNS, TIMING_COLUMNS};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("lcv-resume-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// 2 steps x 2 seeds x 2 solvers x 2 repetitions = 16 rows of the built-in `constant` solver.
const SUITE: &str = r#"
name = "resume"
seed = 4
repetitions = 2
time_limit_s = 3600.0
[[instances]]
name = "p2"
formulation = "paper-2mat"
steps = [40, 70]
seed_count = 2
[[solvers]]
name = "constant"
label = "hold"
[[solvers]]
name = "constant"
label = "slow"
settings = { speed_r = 0.6 }
"#;

/// The CSV records without the timing columns.
fn untimed(dir: &Path, stem: &str) -> Vec<Vec<String>> {
    let (recs, partial) = harness::table::parse_csv(&std::fs::read_to_string(dir.join(format!("{stem}.csv"))).unwrap());
    assert!(!partial, "{} ends cut short", dir.display());
    let keep: Vec<bool> = recs[0].iter().map(|c| !TIMING_COLUMNS.contains(&c.as_str())).collect();
    recs.iter().map(|r| r.iter().zip(&keep).filter(|(_, k)| **k).map(|(c, _)| c.clone()).collect()).collect()
}

/// Cuts `n` bytes off the end of `dir/results.csv` (a kill while a row was written).
fn cut(dir: &Path, n: usize) {
    let csv = dir.join("results.csv");
    let text = std::fs::read_to_string(&csv).unwrap();
    std::fs::write(&csv, &text[..text.len() - n]).unwrap();
}

#[test]
fn resume_after_a_second_kill_and_after_a_torn_header() {
    let suite = Suite::from_toml_str(SUITE, "resume.toml").unwrap();
    let full = tmp("full");
    let st = harness::run_suite(&suite, &full, &RunOptions::default()).unwrap();
    assert_eq!((st.rows_written, st.complete), (16, true));
    let want = untimed(&full, "results");
    assert_eq!(want.len(), 17);

    // Killed twice, each time in the middle of a row, resumed each time.
    let part = tmp("twice");
    let st = harness::run_suite(&suite, &part, &RunOptions { limit: Some(5), ..Default::default() }).unwrap();
    assert_eq!((st.rows_written, st.complete), (5, false));
    cut(&part, 7);
    let st = harness::run_suite(&suite, &part, &RunOptions { limit: Some(6), ..Default::default() }).unwrap();
    assert_eq!((st.rows_skipped, st.rows_written, st.complete), (4, 6, false), "4 rows kept, the cut one redone, 5 more");
    cut(&part, 3);
    let st = harness::run_suite(&suite, &part, &RunOptions::default()).unwrap();
    assert_eq!((st.rows_skipped, st.rows_written, st.complete), (9, 7, true));
    assert_eq!(untimed(&part, "results"), want);

    // Killed while the header itself was written (after `meta.json`, which comes first):
    // nothing to keep, everything redone.
    let torn = tmp("torn");
    harness::run_suite(&suite, &torn, &RunOptions { limit: Some(0), ..Default::default() }).unwrap();
    assert!(torn.join("meta.json").is_file(), "meta.json is written before the first row");
    std::fs::write(torn.join("results.csv"), "job,instance,se").unwrap();
    let st = harness::run_suite(&suite, &torn, &RunOptions::default()).unwrap();
    assert_eq!((st.rows_skipped, st.rows_written, st.complete), (0, 16, true));
    assert_eq!(untimed(&torn, "results"), want);

    // A complete first line that is not the table's header is an error naming the line.
    let wrong = tmp("wrong");
    harness::run_suite(&suite, &wrong, &RunOptions { limit: Some(0), ..Default::default() }).unwrap();
    std::fs::write(wrong.join("results.csv"), "job,instance\n0,x\n").unwrap();
    let e = harness::run_suite(&suite, &wrong, &RunOptions::default()).unwrap_err();
    assert!(e.to_string().contains("results.csv") && e.to_string().contains("line 1"), "{e}");
    for d in [full, part, torn, wrong] {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// A row with a quoted cell holding a comma, a quote and a line break, cut inside that
/// cell (after its line break, so the text up to the cut ends on a complete-looking line):
/// the cut row is dropped, the others are kept as they were.
#[test]
fn a_row_cut_inside_a_quoted_cell_is_dropped() {
    let dir = tmp("quoted");
    std::fs::create_dir_all(&dir).unwrap();
    let row = |job: usize, detail: &str| -> Vec<String> {
        // Integer columns need a number; float columns may be empty.
        let mut cells: Vec<String> =
            OPEN_LOOP_COLUMNS.iter().map(|(_, kind)| if *kind == Kind::Int { "0".to_string() } else { String::new() }).collect();
        cells[0] = job.to_string();
        cells[1] = format!("inst{job}");
        for (k, (name, _)) in OPEN_LOOP_COLUMNS.iter().enumerate() {
            match *name {
                "detail" => cells[k] = detail.to_string(),
                "value" => cells[k] = format!("{}.5", job),
                _ => {}
            }
        }
        cells
    };
    let tricky = "stopped: \"line search\", then\nretried";
    let mut t = Table::open(&dir, "results", OPEN_LOOP_COLUMNS).unwrap();
    t.push(row(0, "ok")).unwrap();
    t.push(row(1, tricky)).unwrap();
    t.push(row(2, tricky)).unwrap();
    drop(t);
    let text = std::fs::read_to_string(dir.join("results.csv")).unwrap();
    // The cell is quoted with its quotes doubled.
    assert!(text.contains("\"stopped: \"\"line search\"\", then\nretried\""), "{text}");
    // Cut row 2 right after the line break inside its quoted cell.
    let start = text.rfind("2,inst2,").unwrap();
    let inside = start + text[start..].find("then\n").unwrap() + "then\n".len();
    std::fs::write(dir.join("results.csv"), &text[..inside]).unwrap();
    let t = Table::open(&dir, "results", OPEN_LOOP_COLUMNS).unwrap();
    assert_eq!(t.len(), 2);
    let (cd, cv) = (t.col("detail").unwrap(), t.col("value").unwrap());
    let rows: Vec<&Vec<String>> = t.rows().collect();
    assert_eq!((rows[0][cd].as_str(), rows[1][cd].as_str()), ("ok", tricky));
    assert_eq!((rows[0][cv].as_str(), rows[1][cv].as_str()), ("0.5", "1.5"));
    assert!(!t.has(2));
    // Opening rewrote the file whole: it now ends on a complete row and reads back the same.
    let again = std::fs::read_to_string(dir.join("results.csv")).unwrap();
    let (recs, partial) = harness::table::parse_csv(&again);
    assert!(!partial);
    assert_eq!(recs.len(), 3);
    assert_eq!(recs[2][cd], tricky);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_closed_loop_table_resumed_equals_the_uninterrupted_one() {
    let text = r#"
name = "clr"
kind = "closed-loop"
time_limit_s = 3600.0
[closed_loop]
formulations = ["paper-2mat"]
seeds = [5, 6]
hours = 0.01
controllers = [ { name = "constant", label = "slow", settings = { speed_m_s = 0.15 } }, { name = "constant", label = "fast", settings = { speed_m_s = 0.45 } } ]
"#;
    let suite = Suite::from_toml_str(text, "clr.toml").unwrap();
    let opts = || RunOptions { closed_loop: Some(harness::closed_loop::control_runner), ..Default::default() };
    let full = tmp("cl-full");
    let st = harness::run_suite(&suite, &full, &opts()).unwrap();
    assert!(st.complete);
    let want = untimed(&full, "closed_loop");
    assert_eq!(want.len(), 1 + 6, "header and (best-constant, slow, fast) x 2 seeds");
    let part = tmp("cl-part");
    let st = harness::run_suite(&suite, &part, &RunOptions { limit: Some(3), ..opts() }).unwrap();
    assert_eq!((st.rows_written, st.complete), (3, false));
    let csv = part.join("closed_loop.csv");
    let text = std::fs::read_to_string(&csv).unwrap();
    std::fs::write(&csv, &text[..text.len() - 5]).unwrap();
    let st = harness::run_suite(&suite, &part, &opts()).unwrap();
    assert_eq!((st.rows_skipped, st.rows_written, st.complete), (2, 4, true));
    assert_eq!(untimed(&part, "closed_loop"), want);
    for d in [full, part] {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// The CSV reader and writer on their edge cases, by hand.
#[test]
fn csv_edge_cases_by_hand() {
    use lcv::harness::table::{csv_cell, parse_csv};
    // An open quote at the very end is an unfinished record, even with no cell text yet.
    assert_eq!(parse_csv("job\n\""), (vec![vec!["job".to_string()]], true));
    // CRLF line ends leave no carriage return in the cells.
    assert_eq!(parse_csv("a,b\r\n1,2\r\n"), (vec![vec!["a".to_string(), "b".to_string()], vec!["1".to_string(), "2".to_string()]], false));
    // A cell with a line break (LF or CR) is quoted, so it reads back as one cell.
    assert_eq!(csv_cell("a\nb"), "\"a\nb\"");
    assert_eq!(csv_cell("a\rb"), "\"a\rb\"");
    assert_eq!(csv_cell("plain"), "plain");
    let line = format!("{},{}\n", csv_cell("x\ny"), csv_cell("z"));
    assert_eq!(parse_csv(&line), (vec![vec!["x\ny".to_string(), "z".to_string()]], false));
}

/// A complete row with too few cells is an error naming the line, not a row.
#[test]
fn a_short_row_is_an_error_naming_the_line() {
    let dir = tmp("short");
    std::fs::create_dir_all(&dir).unwrap();
    let header: Vec<&str> = OPEN_LOOP_COLUMNS.iter().map(|c| c.0).collect();
    std::fs::write(dir.join("results.csv"), format!("{}\n0,a\n", header.join(","))).unwrap();
    let e = Table::open(&dir, "results", OPEN_LOOP_COLUMNS).unwrap_err();
    assert!(e.to_string().contains(&format!("line 2: 2 cells, expected {}", header.len())), "{e}");
    let _ = std::fs::remove_dir_all(dir);
}
