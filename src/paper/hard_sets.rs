//! Hard instance sets: MPC problems harder than the paper's (wider speed range, larger rate
//! limits, longer horizons, strong surges), drawn deterministically from a seed and frozen
//! with the best plan a long search found ([`super::timing_set::BestKnown`]), so that a
//! solver is measured against a near-optimal value instead of the best of one run.
//!
//! Two sets of [`SET_SIZE`] entries, `hard-hopper` (hopper infeed) and `hard-metered`
//! (metered infeed), written by `lcv paper --freeze-hard-sets DIR` to
//! `DIR/hard-hopper.json` and `DIR/hard-metered.json` (`lcv-timing-set/2`). Entry `j` of a
//! set is drawn from the ChaCha8 stream of the seed and the label `hard-set:NAME:j`:
//!
//! - `n` = 2, 3 or 4 materials, `m` = 40..=80 volumes (`dx` = 0.25 m, `dt` = 1 s);
//! - `r_max` uniform in [2.0, 2.8] volumes per step; `r_min` uniform in [0.3, 0.5], and 0
//!   for every fourth entry (`j mod 4 = 3`); `u_max = -u_min` uniform in [0.15, 0.25];
//! - horizon `T = ceil(m / r_min)`, at most [`MAX_HORIZON`] (and exactly that for
//!   `r_min = 0`);
//! - one station per material, 3..=6 volumes wide, centred near `(k + 1) m / (n + 1)` for
//!   the `k`-th along the belt, materials in a random order along it; prices log-uniform in
//!   [0.005, 0.063] $/unit, opportunity cost = price;
//! - mean infeed `phi_i` uniform in [0.3, 1.0] per volume (hopper) or per step (metered);
//!   capacity `r_sat phi_i` with `r_sat` uniform in [0.5, 2.0] (hopper: the station
//!   saturates above speed `r_sat`), or `phi_i` times uniform [0.6, 1.3] (metered);
//! - the forecast: `phi_i` times a lognormal AR(1) factor (coefficient of variation 0.2,
//!   correlation 10 steps), and on one material a raised-cosine surge of peak factor
//!   `1 + A`, `A` uniform in [1, 3] (x2 to x4), starting in the first half of the horizon,
//!   lasting `T/6` to `T/2` steps;
//! - the start: speed uniform in `[r_min, r_max]`; the belt loaded at the mean density
//!   (`phi_i` for hopper, `phi_i / r_0` for metered, capped at `phi_i / 0.3`) times a
//!   lognormal AR(1) factor along the belt (0.3, 5 volumes); the start plan is the hold
//!   plan.
//!
//! The search ([`best_known`]): every local solver from the hold plan; `global` with
//! `spg-speed` inside for 70 % of the search time, from the hold plan; `global` with
//! `lbfgs-adjoint` inside for the other 30 %, from the best plan so far; then `spg-speed`
//! and `lbfgs-adjoint` (1000 iterations) from the best plan; the best plan of all is kept
//! with the label of the method that found it. The instances are a function of the seed alone; the best-known
//! plans depend on the search time, since `global` is anytime.
//!
//! A later run may find better plans (the IPOPT peer, a longer `global`): run it with
//! `lcv bench --keep-plans`, then fold its plans in ([`super::fold`]).

use std::time::{Duration, Instant};

use super::timing_set::{BestKnown, TimingEntry, TimingSet};
use crate::error::Result;
use crate::instance::{Instance, INSTANCE_SCHEMA};
use crate::model::{Belt, Economics, InfeedMode, Model, State, Station};
use crate::mpc::{Budget, Problem};
use crate::rng::Stream;
use crate::solvers::{build, Settings};

/// Entries per set.
pub const SET_SIZE: usize = 12;

/// Longest horizon of a hard instance (steps).
pub const MAX_HORIZON: usize = 220;

/// File names of the two sets in the directory `--freeze-hard-sets` writes to.
pub const HARD_SET_FILES: [&str; 2] = ["hard-hopper.json", "hard-metered.json"];

/// The seed the shipped sets are drawn from.
pub const HARD_SET_SEED: u64 = 18;

/// A lognormal AR(1) series of mean 1: coefficient of variation `cv`, correlation length
/// `corr` (samples), `len` samples.
fn lognormal_ar1(rng: &mut Stream, cv: f64, corr: f64, len: usize) -> Vec<f64> {
    let a = (-1.0 / corr).exp();
    let sigma = (1.0 + cv * cv).ln().sqrt();
    let mut z = rng.normal();
    (0..len)
        .map(|_| {
            let f = (sigma * z - 0.5 * sigma * sigma).exp();
            z = a * z + (1.0 - a * a).sqrt() * rng.normal();
            f
        })
        .collect()
}

/// A uniform number in `[lo, hi)`.
fn uniform(rng: &mut Stream, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.uniform()
}

/// Entry `j` of the hard set `name` (`hard-hopper` or `hard-metered`) drawn from `seed`
/// (what the module doc says).
pub fn draw_instance(seed: u64, name: &str, mode: InfeedMode, j: usize) -> Result<Instance> {
    let mut rng = Stream::new(seed, &format!("hard-set:{name}:{j}"));
    let n = 2 + rng.below(3);
    let m = 40 + rng.below(41);
    let r_max = uniform(&mut rng, 2.0, 2.8);
    let r_min = if j % 4 == 3 { 0.0 } else { uniform(&mut rng, 0.3, 0.5) };
    let u_max = uniform(&mut rng, 0.15, 0.25);
    let horizon = if r_min > 0.0 { ((m as f64 / r_min).ceil() as usize).min(MAX_HORIZON) } else { MAX_HORIZON };
    // Materials in a random order along the belt.
    let mut order: Vec<usize> = (0..n).collect();
    for k in (1..n).rev() {
        order.swap(k, rng.below(k + 1));
    }
    let phi: Vec<f64> = (0..n).map(|_| uniform(&mut rng, 0.3, 1.0)).collect();
    let price: Vec<f64> = (0..n).map(|_| 10f64.powf(uniform(&mut rng, -2.3, -1.2))).collect();
    let mut stations = Vec::with_capacity(n);
    for (k, &i) in order.iter().enumerate() {
        let width = 3 + rng.below(4);
        let centre = (k + 1) as f64 * m as f64 / (n + 1) as f64 + uniform(&mut rng, -0.25, 0.25) * m as f64 / (n + 1) as f64;
        let first = (centre - 0.5 * width as f64).round().clamp(1.0, (m - width) as f64) as usize;
        let capacity = match mode {
            InfeedMode::Hopper => uniform(&mut rng, 0.5, 2.0) * phi[i],
            InfeedMode::Metered => uniform(&mut rng, 0.6, 1.3) * phi[i],
        };
        stations.push(Station { name: format!("sorter-{i}"), material: i, first, end: first + width, capacity });
    }
    let model = Model {
        materials: (0..n).map(|i| format!("m{i}")).collect(),
        belt: Belt { volumes: m, stations, infeed_mode: mode, r_min, r_max, u_min: -u_max, u_max },
        economics: Economics { price: price.clone(), opportunity_cost: price, tipping_fee: 0.0 },
        dx_m: 0.25,
        dt_s: 1.0,
    };
    let surge_material = rng.below(n);
    let amplitude = uniform(&mut rng, 1.0, 3.0);
    let surge_len = uniform(&mut rng, horizon as f64 / 6.0, horizon as f64 / 2.0);
    let surge_at = uniform(&mut rng, 0.0, horizon as f64 / 2.0);
    let mut forecast = vec![vec![0.0; n]; horizon];
    for (i, &p) in phi.iter().enumerate() {
        let f = lognormal_ar1(&mut rng, 0.2, 10.0, horizon);
        for (l, row) in forecast.iter_mut().enumerate() {
            let s = (l as f64 - surge_at) / surge_len;
            let bump = if i == surge_material && (0.0..=1.0).contains(&s) { 0.5 - 0.5 * (std::f64::consts::TAU * s).cos() } else { 0.0 };
            row[i] = p * f[l] * (1.0 + amplitude * bump);
        }
    }
    let r0 = uniform(&mut rng, r_min, r_max);
    let mut x = vec![0.0; n * m];
    for (i, &p) in phi.iter().enumerate() {
        let density = match mode {
            InfeedMode::Hopper => p,
            InfeedMode::Metered => p / r0.max(0.3),
        };
        let f = lognormal_ar1(&mut rng, 0.3, 5.0, m);
        for (j, v) in x[i * m..(i + 1) * m].iter_mut().enumerate() {
            *v = density * f[j];
        }
    }
    let inst = Instance {
        schema: INSTANCE_SCHEMA.into(),
        name: format!("{name}/{j}"),
        model,
        start: State { x, r: r0 },
        horizon,
        forecast,
        terminal: None,
        start_variance: None,
    };
    inst.validate()?;
    Ok(inst)
}

/// The local solvers of the search, as (label, name, settings JSON).
const LOCAL_SOLVERS: &[(&str, &str, &str)] = &[
    ("lbfgs-adjoint", "lbfgs-adjoint", "{}"),
    ("bfgs-adjoint", "bfgs-adjoint", "{}"),
    ("spg-speed", "spg-speed", "{}"),
    ("lbfgsb", "lbfgsb", "{}"),
    ("panoc", "panoc", "{}"),
    ("scp-qp", "scp-qp", "{}"),
    ("best-constant", "best-constant", "{}"),
];

/// Iterations of each local solve of the search (more than any suite's 200).
pub const SEARCH_ITERATIONS: usize = 1000;

/// The best plan of the search of the module doc for `instance` (from the hold plan),
/// `seconds` of `global` in all, the perturbations drawn from `seed`.
pub fn best_known(instance: &Instance, seconds: f64, seed: u64) -> Result<BestKnown> {
    let t0 = Instant::now();
    let problem = Problem::new(instance.clone());
    let hold = vec![0.0; problem.n_vars()];
    let local = Budget { max_iterations: SEARCH_ITERATIONS, max_time: Duration::from_secs(60) };
    let mut best: Option<(f64, Vec<f64>, String)> = None;
    let keep = |best: &mut Option<(f64, Vec<f64>, String)>, value: f64, plan: &[f64], method: String| {
        if value.is_finite() && best.as_ref().is_none_or(|b| value > b.0) {
            *best = Some((value, plan.to_vec(), method));
        }
    };
    for (label, name, json) in LOCAL_SOLVERS {
        let settings: Settings = serde_json::from_str(json).expect("valid JSON");
        let rep = build(name, &settings)?.solve(&problem, &hold, &local);
        keep(&mut best, rep.value, &rep.plan, format!("{label} from the hold plan ({SEARCH_ITERATIONS} iterations)"));
    }
    // `global` with spg-speed inside from the hold plan, then with lbfgs-adjoint inside
    // from the best plan so far (other local optima nearby), 70 % and 30 % of the time.
    for (inner, share, seed_offset) in [("spg-speed", 0.7, 0u64), ("lbfgs-adjoint", 0.3, 1)] {
        let ms = (1e3 * share * seconds).round();
        let json = format!(r#"{{"inner": "{inner}", "rounds": 1000000, "time_ms": {ms}, "seed": {}}}"#, seed + seed_offset);
        let settings: Settings = serde_json::from_str(&json).expect("valid JSON");
        let budget = Budget { max_iterations: 200, max_time: Duration::from_secs_f64(share * seconds + 1.0) };
        let from = best.as_ref().map_or(hold.clone(), |b| b.1.clone());
        let rep = build("global", &settings)?.solve(&problem, &from, &budget);
        keep(&mut best, rep.value, &rep.plan, format!("global {json} (200 iterations per inner solve)"));
    }
    let (_, plan, _) = best.clone().expect("at least one finite plan");
    for name in ["spg-speed", "lbfgs-adjoint"] {
        let rep = build(name, &Settings::new())?.solve(&problem, &plan, &local);
        keep(&mut best, rep.value, &rep.plan, format!("{name} ({SEARCH_ITERATIONS} iterations) from the best plan of the rest"));
    }
    let (value, plan, method) = best.expect("at least one finite plan");
    Ok(BestKnown { value, plan, method, seconds: t0.elapsed().as_secs_f64(), seed })
}

/// Description of a frozen set.
fn description(name: &str, seed: u64, seconds: f64) -> String {
    format!(
        "{name}: {SET_SIZE} hard MPC instances drawn from seed {seed} (src/paper/hard_sets.rs), start: the hold plan; \
         best_known: the best of every local solver, `global` for {seconds} s in all (70 % with spg-speed inside, \
         30 % with lbfgs-adjoint inside from the best plan so far), and both local solvers from that plan; written by `lcv paper --freeze-hard-sets DIR --hard-search-seconds {seconds}`"
    )
}

/// Draws both hard sets from `seed`, searches each entry for `seconds` (see
/// [`best_known`]), and writes them to `dir` as [`HARD_SET_FILES`] (temporary file, then
/// rename); returns the paths written. Prints one line per entry on stderr.
pub fn freeze_hard_sets(dir: &std::path::Path, seed: u64, seconds: f64) -> Result<Vec<std::path::PathBuf>> {
    let mut written = Vec::new();
    for ((name, mode), file) in [("hard-hopper", InfeedMode::Hopper), ("hard-metered", InfeedMode::Metered)].into_iter().zip(HARD_SET_FILES)
    {
        let mut entries = Vec::with_capacity(SET_SIZE);
        for j in 0..SET_SIZE {
            let instance = draw_instance(seed, name, mode, j)?;
            let known = best_known(&instance, seconds, seed)?;
            eprintln!("{name}/{j}: J = {:.6} by {} in {:.1} s", known.value, known.method, known.seconds);
            let start = vec![0.0; instance.horizon];
            let mut entry = TimingEntry::new(instance, start);
            entry.best_known = Some(known);
            entries.push(entry);
        }
        let set = TimingSet::new(name, &description(name, seed, seconds), entries);
        set.validate()?;
        let path = dir.join(file);
        crate::io::write_atomic(&path, set.to_json().as_bytes())?;
        written.push(path);
    }
    Ok(written)
}
