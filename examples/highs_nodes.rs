//! HiGHS against Clarabel on the root and node LPs of the relaxation (feature `highs`):
//! `cargo run --release --features highs --example highs_nodes -- INSTANCE.json [DEPTH]
//! [METHOD] [TIME_S] [MPS_OUT]` solves the root, then dives `DEPTH` levels (default 4;
//! METHOD `simplex` (default), `ipx` or `pdlp`, HiGHS's time limit per LP TIME_S (default
//! 600), and with MPS_OUT the root LP as HiGHS holds it written there): at each
//! level both children of the widest step's split, the dive going on in the child of the
//! larger bound. Each LP is solved by Clarabel (values updated in place, its symbolic
//! factorisation reused) and by HiGHS (values changed in place, from the basis of the
//! LP solved before, the sibling or the parent); prints time, iterations and bound.
use lcv::instance::Instance;
use lcv::mpc::Problem;
use lcv::solvers::bnb::{choose_step, split_point};
use lcv::solvers::relaxation::highs_lp::HighsMethod;
use lcv::solvers::relaxation::{state_bounds_in, RelaxationLp, SpeedBox, StateBounds};

fn main() -> lcv::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let path = args.get(1).map_or("benchmarks/certify-instances/tiny-2mat-hopper.json", |s| s.as_str());
    let depth: usize = match args.get(2) {
        None => 4,
        Some(d) => d.parse().map_err(|_| lcv::Error::invalid("DEPTH", format!("`{d}`: not a count")))?,
    };
    let method = HighsMethod::parse(args.get(3).map_or("simplex", |s| s.as_str()))?;
    let time_s: f64 = match args.get(4) {
        None => 600.0,
        Some(t) => t
            .parse()
            .ok()
            .filter(|t: &f64| t.is_finite() && *t > 0.0)
            .ok_or_else(|| lcv::Error::invalid("TIME_S", format!("`{t}`: not a positive number of seconds")))?,
    };
    let mps_out = args.get(5).map(std::path::PathBuf::from);
    let inst = Instance::from_json_str(&lcv::io::read_text(path)?, path)?;
    let p = Problem::new(inst);
    let mut sb = SpeedBox::reachable(&p);
    sb.propagate(&p);
    let mut bounds = StateBounds::default();
    let mut clarabel = RelaxationLp::new(&p, 1e-5, 1e-6);
    let mut highs = RelaxationLp::new(&p, 1e-5, 1e-6);
    println!("| LP | Clarabel time | Clarabel iterations | Clarabel bound | HiGHS ({method:?}) time | HiGHS iterations | HiGHS bound |");
    println!("|---|---|---|---|---|---|---|");
    let mut solve = |name: &str, sb: &SpeedBox, bounds: &mut StateBounds| -> f64 {
        state_bounds_in(&p, sb, bounds);
        let c = clarabel.solve(&p, bounds, 600.0);
        let h = highs.solve_highs(&p, bounds, time_s, method);
        if let (Some(path), "root") = (&mps_out, name) {
            if let Err(e) = highs.write_highs_model(path) {
                eprintln!("{e}");
            }
        }
        let cell = |s: &Option<lcv::solvers::relaxation::LpSolution>| match s {
            Some(s) => format!("{:.3} s | {} | {:.6}", s.seconds, s.iterations, s.bound),
            None => "- | - | -".into(),
        };
        println!("| {name} | {} | {} |", cell(&c), cell(&h));
        c.map_or(f64::NEG_INFINITY, |s| s.bound)
    };
    solve("root", &sb, &mut bounds);
    for d in 1..=depth {
        let Some(l) = choose_step(&sb, 1e-6, |_| 0.0) else { break };
        let (a, b) = sb.r[l];
        let split = split_point(a, b);
        let mut best: Option<(f64, SpeedBox)> = None;
        for (lo, hi, side) in [(a, split, "left"), (split, b, "right")] {
            let mut child = sb.clone();
            child.restrict(l, lo, hi);
            if !child.propagate(&p) {
                continue;
            }
            let bound = solve(&format!("depth {d}, step {l} {side}"), &child, &mut bounds);
            if best.as_ref().is_none_or(|(bb, _)| bound > *bb) {
                best = Some((bound, child));
            }
        }
        let Some((_, child)) = best else { break };
        sb = child;
    }
    Ok(())
}
