//! Where the root relaxation LP's size comes from: `cargo run --release --example
//! lp_census -- INSTANCE.json [TOL]` prints its columns and rows by family, the size of the
//! KKT system Clarabel factors and of its factor (QDLDL, AMD ordering), one numeric
//! factorisation's time, and the root LP's interior-point iterations, time and bound
//! (`TOL` = `fill`: one iteration only, for the sizes).
use lcv::instance::Instance;
use lcv::mpc::Problem;
use lcv::solvers::relaxation::{state_bounds_in, RelaxationLp, SpeedBox, StateBounds};

fn main() -> lcv::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let path = args.get(1).map_or("benchmarks/certify-instances/tiny-1mat-hopper.json", |s| s.as_str());
    let fill_only = args.get(2).is_some_and(|s| s == "fill");
    let tol = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1e-5);
    let inst = Instance::from_json_str(&lcv::io::read_text(path)?, path)?;
    let p = Problem::new(inst);
    let mut sb = SpeedBox::reachable(&p);
    sb.propagate(&p);
    let mut bounds = StateBounds::default();
    state_bounds_in(&p, &sb, &mut bounds);
    let mut lp = RelaxationLp::new(&p, tol, 1e-6).with_max_iterations(if fill_only { 1 } else { 200 });
    let sol = lp.solve(&p, &bounds, 600.0);
    let (nv, nr, nnz) = lp.size();
    println!("LP: {nv} variables, {nr} rows, {nnz} nonzeros");
    for (name, n) in lp.column_families() {
        if n > 0 {
            println!("  columns {n:>8}  {name}");
        }
    }
    for f in lp.families() {
        println!("  rows {:>8}  entries {:>8}  {}", f.rows, f.entries, f.name);
    }
    if let Some(k) = lp.kkt_fill() {
        println!(
            "KKT: dim {}, nnz(triu) {}, nnz(L) {}, flops {:.3e}, one factorisation {:.1} ms",
            k.dim,
            k.kkt_nnz,
            k.l_nnz,
            k.flops,
            1e3 * k.factor_seconds
        );
    }
    let a = lp.a_matrix();
    for scale in [1.0, 10.0] {
        if let Some(k) = lcv::solvers::relaxation::ipm::kkt_fill(&a, scale, None) {
            println!("  AMD dense scale {scale}: nnz(L) {}, flops {:.3e}", k.l_nnz, k.flops);
        }
    }
    let fam = lp.column_families();
    let globals: Vec<usize> = (0..fam[0].1 + fam[1].1).collect();
    if let Some(k) = fill_globals_last(&a, &globals) {
        println!(
            "  speeds and weights last: nnz(L) {}, flops {:.3e}, one factorisation {:.1} ms",
            k.l_nnz,
            k.flops,
            1e3 * k.factor_seconds
        );
    }
    match sol {
        Some(s) => println!(
            "root: {} iterations, {:.3} s in Clarabel (of which setup {:.3} s), assembly {:.3} s, status {:?}, bound {:.6}",
            s.iterations, s.seconds, s.setup_seconds, s.assembly_seconds, s.status, s.bound
        ),
        None => println!("root: no solution"),
    }
    // The safe bound of a solve cut at `k` iterations (argument 3: `k1,k2,...`).
    if let Some(list) = args.get(3) {
        for k in list.split(',').filter_map(|v| v.parse::<u32>().ok()) {
            let mut lp = RelaxationLp::new(&p, tol, 1e-6).with_max_iterations(k);
            if let Some(s) = lp.solve(&p, &bounds, 600.0) {
                println!(
                    "  cut at {k:>3} iterations: {:.3} s (setup {:.3} s), status {:?}, bound {:.6}",
                    s.seconds, s.setup_seconds, s.status, s.bound
                );
            }
        }
    }
    Ok(())
}

/// The KKT fill when the speed and weight columns (`first_global..first_global +
/// n_global`) are eliminated last and the rest in AMD order (their own subgraph).
fn fill_globals_last(a: &clarabel::algebra::CscMatrix<f64>, globals: &[usize]) -> Option<lcv::solvers::relaxation::ipm::KktFill> {
    let (m, n) = (a.m, a.n);
    let dim = n + m;
    let mut is_global = vec![false; dim];
    for &g in globals {
        is_global[g] = true;
    }
    let local: Vec<usize> = (0..dim).filter(|&i| !is_global[i]).collect();
    let mut index = vec![usize::MAX; dim];
    for (k, &i) in local.iter().enumerate() {
        index[i] = k;
    }
    // Symmetric pattern of the local subgraph: column c and row node n + r are adjacent
    // when A[r, c] != 0.
    let mut adj: Vec<Vec<usize>> = vec![Vec::new(); local.len()];
    for c in 0..n {
        for k in a.colptr[c]..a.colptr[c + 1] {
            let r = n + a.rowval[k];
            if index[c] != usize::MAX && index[r] != usize::MAX {
                adj[index[c]].push(index[r]);
                adj[index[r]].push(index[c]);
            }
        }
    }
    let mut ap = vec![0usize];
    let mut ai = Vec::new();
    for (k, nb) in adj.iter_mut().enumerate() {
        nb.push(k);
        nb.sort_unstable();
        nb.dedup();
        ai.extend_from_slice(nb);
        ap.push(ai.len());
    }
    let (p, _, _) = amd::order(local.len(), &ap, &ai, &amd::Control::default()).ok()?;
    let mut perm: Vec<usize> = p.iter().map(|&k| local[k]).collect();
    perm.extend_from_slice(globals);
    lcv::solvers::relaxation::ipm::kkt_fill(a, 1.5, Some(perm))
}
