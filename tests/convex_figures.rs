//! The one asserting check kept from the convex figures (the figures themselves are the
//! bench `benches/convex_figures.rs`): on a `lab-2mat` snapshot (n = 2, m = 20, T = 80)
//! the relaxation's certified bound dominates holding the speed and both SCP plans, so
//! the certified gap `(bound - best) / |bound|` is `>= 0`, and it is tight (below 50 %).

use std::time::Duration;

use lcv::formulation::{Forecast, Formulation};
use lcv::instance::snapshot;
use lcv::mpc::{Budget, Problem, Solver};
use lcv::solvers::relaxation::Relaxation;
use lcv::solvers::scp::{Scp, ScpSettings, Variant};

#[test]
fn certified_gap_is_nonnegative_on_a_lab_snapshot() {
    let f = Formulation::load("lab-2mat").unwrap();
    let p = Problem::new(snapshot(&f, 40, f.initial_speed_m_s(), f.seed, Forecast::Mean).unwrap());
    // An iteration budget only: the time limit is never what stops a solve.
    let budget = Budget { max_iterations: 50, max_time: Duration::from_secs(3600) };
    let hold = vec![0.0; p.n_vars()];
    let mut ws = p.workspace();
    let mut best = p.value(&hold, &mut ws);
    for variant in [Variant::Qp, Variant::Socp] {
        let rep = Scp::new(variant, ScpSettings::default()).solve(&p, &hold, &budget);
        assert!(rep.status.is_ok(), "{variant:?}: {:?}", rep.status);
        best = best.max(rep.value);
    }
    let rep = Relaxation::default().solve(&p, &hold, &Budget { max_iterations: 1, max_time: Duration::from_secs(3600) });
    best = best.max(rep.value);
    let bound = rep.bound.expect("the relaxation certifies a bound");
    let gap = (bound - best) / bound.abs();
    assert!(gap >= -1e-9, "bound {bound} below the best plan {best} (gap {gap})");
    assert!(gap < 0.5, "gap {gap}: bound {bound}, best {best}");
}
