//! The aggregate arithmetic on small hand-made tables with known answers.

use lcv::harness::suite::Profile;
use lcv::harness::{Table, OPEN_LOOP_COLUMNS};
use lcv::report::aggregate::*;
use lcv::report::summarise_open_loop;

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * b.abs().max(1.0)
}

#[test]
fn medians_quantiles_gaps_by_hand() {
    assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
    assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), 2.5);
    assert!(median(&[]).is_nan());
    assert_eq!(quantile(&[5.0, 1.0, 4.0, 2.0, 3.0], 0.9), 5.0);
    assert_eq!(quantile(&[5.0, 1.0, 4.0, 2.0, 3.0], 0.4), 2.0);
    assert_eq!(quantile(&[5.0, 1.0], 0.0), 1.0);
    assert!(close(relative_gap(10.0, 9.0, 1e-6), 0.1));
    assert!(close(relative_gap(-10.0, -11.0, 1e-6), 0.1));
    assert!(close(relative_gap(0.0, -1e-7, 1e-6), 0.1));
    assert_eq!(relative_gap(7.0, 7.0, 1e-6), 0.0);
    assert_eq!(success_rate(&[true, false, true, true]), 0.75);
    assert_eq!(success_rate(&[]), 0.0);
    assert_eq!(charged_time(0.3, true, 2.0), 0.3);
    assert_eq!(charged_time(0.3, false, 2.0), 2.0);
    let (m, sd) = mean_sd(&[2.0, 4.0, 6.0]);
    assert!(close(m, 4.0) && close(sd, 2.0));
    assert!(close(improvement(150.0, 100.0), 0.5));
    assert!(close(improvement(-50.0, -100.0), 0.5));
}

#[test]
fn shifted_geometric_mean_by_hand() {
    // Shift 1: exp((ln 2 + ln 5) / 2) - 1 = sqrt(10) - 1.
    assert!(close(shifted_geometric_mean(&[1.0, 4.0], 1.0), 10f64.sqrt() - 1.0));
    // A tiny shift gives the plain geometric mean: sqrt(1 * 4) = 2.
    assert!((shifted_geometric_mean(&[1.0, 4.0], 1e-12) - 2.0).abs() < 1e-9);
    // The shift follows the measured times: 10 % of the median (3).
    assert!(close(choose_shift(&[1.0, 2.0, 3.0, 4.0, 100.0]), 0.3));
    // Millisecond times get a sub-millisecond shift, not seconds.
    assert!(close(choose_shift(&[0.002, 0.004, 0.001]), 0.0002));
    // Normalised by the best (smallest finite) mean, 0.5 here: 0.5 / 0.5 = 1, 1.5 / 0.5 = 3.
    assert_eq!(normalise_by_best(&[1.0, 0.5, 1.5]), vec![2.0, 1.0, 3.0]);
    // A solver without a mean (NaN, infinite) does not set the best.
    let n = normalise_by_best(&[f64::INFINITY, 4.0, 8.0, f64::NAN]);
    assert_eq!((n[0], n[1], n[2]), (f64::INFINITY, 1.0, 2.0));
    assert!(n[3].is_nan());
}

#[test]
fn performance_profile_by_hand() {
    let t = vec![vec![Some(1.0), Some(2.0), None], vec![Some(3.0), Some(3.0), Some(6.0)], vec![None, None, None]];
    let r = performance_ratios(&t);
    let inf = f64::INFINITY;
    assert_eq!(r, vec![vec![1.0, 2.0, inf], vec![1.0, 1.0, 2.0], vec![inf, inf, inf]]);
    let col = |s: usize| r.iter().map(|row| row[s]).collect::<Vec<_>>();
    assert!(close(performance_profile(&col(0), 1.0), 2.0 / 3.0));
    assert!(close(performance_profile(&col(1), 1.0), 1.0 / 3.0));
    assert!(close(performance_profile(&col(1), 2.0), 2.0 / 3.0));
    assert!(close(performance_profile(&col(2), 1.999), 0.0));
    assert!(close(performance_profile(&col(2), 2.0), 1.0 / 3.0));
    assert!(close(performance_profile(&col(2), 1e300), 1.0 / 3.0));
}

#[test]
fn loglog_slope_by_hand() {
    let pts: Vec<(f64, f64)> = [1.0, 10.0, 100.0, 1000.0].iter().map(|x| (*x, 3.0 * x * x)).collect();
    let (b, a) = loglog_fit(&pts).unwrap();
    assert!((b - 2.0).abs() < 1e-12 && (a - 3f64.log10()).abs() < 1e-12);
    assert!(loglog_fit(&[(5.0, 1.0), (5.0, 2.0)]).is_none());
}

/// Two instances, two solvers, two repetitions each; every aggregate worked out by hand.
#[test]
fn ranking_of_a_hand_made_table() {
    let mut t = Table::new(OPEN_LOOP_COLUMNS);
    // (instance, solver, status, value, bound, time)
    let rows = [
        ("A", "x", "converged", 10.0, "", 0.1),
        ("A", "x", "converged", 10.0, "", 0.3),
        ("A", "y", "converged", 9.0, "12", 0.4),
        ("A", "y", "budget-reached", 9.5, "11", 0.4),
        ("B", "x", "failed", 5.0, "", 0.05),
        ("B", "x", "failed", 5.0, "", 0.05),
        ("B", "y", "converged", 8.0, "", 0.1),
        ("B", "y", "converged", 8.0, "", 0.1),
    ];
    for (job, (inst, solver, status, value, bound, time)) in rows.into_iter().enumerate() {
        let cells: Vec<String> = [
            job.to_string(),
            inst.into(),
            "set".into(),
            "f".into(),
            "1".into(),
            "0".into(),
            "1".into(),
            if inst == "A" { "10" } else { "20" }.into(),
            "5".into(),
            solver.into(),
            "constant".into(),
            (job % 2).to_string(),
            status.into(),
            String::new(),
            value.to_string(),
            bound.into(),
            "3".into(),
            "7".into(),
            "0".into(),
            time.to_string(),
            time.to_string(),
        ]
        .to_vec();
        t.insert(cells).unwrap();
    }
    let prof = Profile { name: "p".into(), gap_tol: 0.1, bound_gap_tol: None, time_limit_s: None };
    let cert = Profile { name: "c".into(), gap_tol: 0.1, bound_gap_tol: Some(0.1), time_limit_s: None };
    let ol = summarise_open_loop(&t, &["x".into(), "y".into()], 1.0, 1e-6, vec![prof, cert]).unwrap();
    // Medians over repetitions.
    let ay = ol.cells[0][1].as_ref().unwrap();
    assert!(close(ay.value, 9.25) && close(ay.time_s, 0.4) && ay.status == lcv::mpc::StatusKind::BudgetReached && ay.bound == Some(11.0));
    let ax = ol.cells[0][0].as_ref().unwrap();
    assert!(close(ax.time_s, 0.2));
    // Best values and gaps: A best 10, B best 8; bound 11 on A only.
    assert_eq!(ol.instances[0].best, 10.0);
    assert_eq!(ol.instances[1].best, 8.0);
    assert!(close(ay.gap_best, 0.075));
    assert!(close(ax.gap_bound.unwrap(), 1.0 / 11.0));
    assert!(close(ay.gap_bound.unwrap(), 1.75 / 11.0));
    assert!(close(ol.cells[1][0].as_ref().unwrap().gap_best, 0.375));
    assert!(ol.bound_violations.is_empty());
    // Shift: 10 % of the median of the cell times {0.2, 0.4, 0.05, 0.1} = 0.015.
    assert!(close(ol.shift_s, 0.015));
    // x succeeds on A only (B failed); y on both.
    assert_eq!(ol.success(0), vec![vec![true, true], vec![false, true]]);
    let rank = ol.ranking(0);
    assert_eq!(rank[0].solver, "y");
    assert_eq!(rank[1].solver, "x");
    assert_eq!(rank[1].success_rate, 0.5);
    assert_eq!(rank[1].failures, 1);
    // Charged times: x {0.2, 1.0 (failure at the limit)}, y {0.4, 0.1}; shift 0.015.
    let sx = ((0.2f64 + 0.015) * (1.0 + 0.015)).sqrt() - 0.015;
    let sy = ((0.4f64 + 0.015) * (0.1 + 0.015)).sqrt() - 0.015;
    assert!(close(rank[1].sgm_s, sx), "{} vs {sx}", rank[1].sgm_s);
    assert!(close(rank[0].sgm_s, sy));
    assert!(close(rank[0].sgm_norm, 1.0) && close(rank[1].sgm_norm, sx / sy));
    assert!(close(rank[0].median_gap, 0.0375));
    assert_eq!(rank[0].median_iterations, 3.0);
    // Performance ratios: A: x 0.2, y 0.4 -> (1, 2); B: x failed -> (inf, 1).
    assert_eq!(ol.ratios(0), vec![vec![1.0, 2.0], vec![f64::INFINITY, 1.0]]);
    // The certified profile: B has no bound, so nobody succeeds there; on A only x is
    // within 10 % of the bound (1/11 = 9.1 %; y has 15.9 %).
    assert_eq!(ol.success(1), vec![vec![true, false], vec![false, false]]);
    // Scaling points: sizes 1*10*5 = 50 and 1*20*5 = 100.
    assert_eq!(ol.scaling_points(1), vec![(50.0, 0.4), (100.0, 0.1)]);
}

/// Edge cases of the aggregates, by hand.
#[test]
fn aggregate_edge_cases_by_hand() {
    // A success is charged its time, but never more than the limit.
    assert_eq!(charged_time(3.0, true, 2.0), 2.0);
    // All-zero times still get a positive shift (1 ns).
    assert_eq!(choose_shift(&[0.0, 0.0, 0.0]), 1e-9);
    // Only finite means set the best: -inf does not.
    let n = normalise_by_best(&[f64::NEG_INFINITY, 2.0, 4.0]);
    assert_eq!((n[0], n[1], n[2]), (f64::NEG_INFINITY, 1.0, 2.0));
    // Two solvers at time 0 tie (ratio 1), a slower one is infinitely worse.
    assert_eq!(performance_ratios(&[vec![Some(0.0), Some(0.0), Some(1.0)]]), vec![vec![1.0, 1.0, f64::INFINITY]]);
    // Points with x or y <= 0 are left out of the log-log fit: y = 5 x^3 on the rest.
    let pts = [(0.0, 4.0), (2.0, 0.0), (-1.0, 3.0), (1.0, 5.0), (10.0, 5000.0), (100.0, 5e6)];
    let (b, a) = loglog_fit(&pts).unwrap();
    assert!((b - 3.0).abs() < 1e-12 && (a - 5f64.log10()).abs() < 1e-12, "slope {b}, intercept {a}");
}
