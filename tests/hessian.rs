//! Hessian-vector products over the speeds (`src/mpc/hessian.rs`) against the adjoint
//! gradient of `src/mpc/gradient.rs`: the same value and gradient, `H v` equal to central
//! differences of that gradient along `v`, and `a . H b = b . H a`, with and without
//! operating costs.

mod tiny_problem;

use lcv::formulation::{Forecast, Formulation, Terminal};
use lcv::instance::snapshot;
use lcv::mpc::gradient::{value_and_gradient, GradWorkspace};
use lcv::mpc::hessian::{gradient_and_hvp, HessWorkspace};
use lcv::mpc::speed_space::SpeedPolytope;
use lcv::mpc::{OperatingCosts, Problem};
use lcv::paper::timing_set::TimingSet;
use lcv::rng::Stream;

/// Speeds `r_1..r_{T-1}` of a random walk inside the rate limits, kept 0.05 off the speed
/// bounds (so the clamp of the u-space adjoint does not act).
fn random_speeds(p: &Problem, rng: &mut Stream) -> Vec<f64> {
    let b = &p.instance.model.belt;
    let (lo, hi) = (b.r_min + 0.05, b.r_max - 0.05);
    let mut r = p.instance.start.r.clamp(lo, hi);
    (1..p.n_vars())
        .map(|_| {
            let step = 0.8 * (b.u_min + (b.u_max - b.u_min) * rng.uniform());
            r = (r + step).clamp(lo, hi);
            r
        })
        .collect()
}

/// `J` and `dJ/dr` by the adjoint of `src/mpc/gradient.rs` at the speeds `r`.
fn adjoint(p: &Problem, poly: &SpeedPolytope, r: &[f64], gw: &mut GradWorkspace) -> (f64, Vec<f64>) {
    let t = p.n_vars();
    let mut u = vec![0.0; t];
    poly.changes_of(r, &mut u[..t - 1]);
    let mut gu = vec![0.0; t];
    let v = value_and_gradient(p, &u, gw, &mut gu);
    (v, gw.speed_derivatives()[1..].to_vec())
}

fn inf(v: &[f64]) -> f64 {
    v.iter().fold(0.0f64, |m, x| m.max(x.abs()))
}

fn problems() -> Vec<(String, Problem)> {
    let mut out = vec![("tiny".to_string(), tiny_problem::tiny(1.2, 2.0))];
    for (name, terminal) in [("paper-3mat", false), ("paper-2mat", true)] {
        let mut f = Formulation::load(name).unwrap();
        if terminal {
            f.mpc.terminal = Terminal::Expected;
        }
        out.push((format!("{name} terminal={terminal}"), Problem::new(snapshot(&f, 400, 0.3, 5, Forecast::Oracle).unwrap())));
    }
    // With energy and wear costs large enough to matter (they enter J, g and H v).
    let f = Formulation::load("paper-3mat").unwrap();
    let mut p = Problem::new(snapshot(&f, 200, 0.3, 3, Forecast::Mean).unwrap());
    let m = &p.instance.model;
    p.set_costs(OperatingCosts::new(5.0, [1.0, 20.0, 30.0], 50.0, m.dx_m, m.dt_s));
    assert!(p.costs().is_some());
    out.push(("paper-3mat with costs".to_string(), p));
    // Two hard instances, hopper and metered (wide speed range, T near 140-170).
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("benchmarks/instances");
    for (file, j) in [("hard-hopper.json", 1), ("hard-metered.json", 1)] {
        let text = std::fs::read_to_string(dir.join(file)).unwrap();
        let e = TimingSet::from_json_str(&text, file).unwrap().entries.swap_remove(j);
        out.push((format!("{file}[{j}]"), Problem::new(e.instance)));
    }
    out
}

#[test]
fn value_and_gradient_agree_with_the_adjoint() {
    let mut rng = Stream::new(3, "hessian-gradient");
    for (name, p) in problems() {
        let poly = SpeedPolytope::of(&p);
        let (mut gw, mut hw) = (GradWorkspace::new(&p), HessWorkspace::new(&p));
        let n = p.n_vars() - 1;
        for trial in 0..3 {
            let r = random_speeds(&p, &mut rng);
            let v: Vec<f64> = (0..n).map(|_| rng.normal()).collect();
            let (mut g, mut hv) = (vec![0.0; n], vec![0.0; n]);
            let (value, gv) = gradient_and_hvp(&p, &r, &v, &mut hw, &mut g, &mut hv);
            let (want, g_adj) = adjoint(&p, &poly, &r, &mut gw);
            assert!((value - want).abs() <= 1e-10 * want.abs().max(1.0), "{name} #{trial}: J {value} vs {want}");
            let err = g.iter().zip(&g_adj).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
            assert!(err <= 1e-9 * inf(&g_adj).max(1e-3), "{name} #{trial}: gradient differs by {err:e} (|g| {:e})", inf(&g_adj));
            let dot: f64 = g.iter().zip(&v).map(|(a, b)| a * b).sum();
            assert!((gv - dot).abs() <= 1e-9 * dot.abs().max(1e-6), "{name} #{trial}: dJ.v {gv} vs g.v {dot}");
        }
    }
}

#[test]
fn hessian_vector_products_match_differences_of_the_adjoint_gradient() {
    let mut rng = Stream::new(5, "hessian-fd");
    let h = 1e-6;
    for (name, p) in problems() {
        let poly = SpeedPolytope::of(&p);
        let (mut gw, mut hw) = (GradWorkspace::new(&p), HessWorkspace::new(&p));
        let n = p.n_vars() - 1;
        for trial in 0..3 {
            let r = random_speeds(&p, &mut rng);
            let v: Vec<f64> = (0..n).map(|_| rng.normal()).collect();
            let (mut g, mut hv) = (vec![0.0; n], vec![0.0; n]);
            gradient_and_hvp(&p, &r, &v, &mut hw, &mut g, &mut hv);
            let plus: Vec<f64> = r.iter().zip(&v).map(|(a, b)| a + h * b).collect();
            let minus: Vec<f64> = r.iter().zip(&v).map(|(a, b)| a - h * b).collect();
            let (_, gp) = adjoint(&p, &poly, &plus, &mut gw);
            let (_, gm) = adjoint(&p, &poly, &minus, &mut gw);
            let fd: Vec<f64> = gp.iter().zip(&gm).map(|(a, b)| (a - b) / (2.0 * h)).collect();
            let err = hv.iter().zip(&fd).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
            assert!(inf(&hv) > 0.0, "{name} #{trial}: H v vanishes");
            assert!(err <= 1e-4 * inf(&fd).max(1e-6), "{name} #{trial}: |Hv - fd|_inf = {err:e}, |fd|_inf = {:e}", inf(&fd));
        }
    }
}

#[test]
fn the_hessian_is_symmetric() {
    let mut rng = Stream::new(9, "hessian-symmetry");
    for (name, p) in problems() {
        let mut hw = HessWorkspace::new(&p);
        let n = p.n_vars() - 1;
        let r = random_speeds(&p, &mut rng);
        let a: Vec<f64> = (0..n).map(|_| rng.normal()).collect();
        let b: Vec<f64> = (0..n).map(|_| rng.normal()).collect();
        let (mut g, mut ha, mut hb) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        gradient_and_hvp(&p, &r, &a, &mut hw, &mut g, &mut ha);
        gradient_and_hvp(&p, &r, &b, &mut hw, &mut g, &mut hb);
        let (ahb, bha) = (a.iter().zip(&hb).map(|(x, y)| x * y).sum::<f64>(), b.iter().zip(&ha).map(|(x, y)| x * y).sum::<f64>());
        assert!((ahb - bha).abs() <= 1e-9 * ahb.abs().max(bha.abs()).max(1e-9), "{name}: a.Hb {ahb} vs b.Ha {bha}");
    }
}
