//! The item-level plant: discrete items with per-material sizes, drawn in by the hopper
//! (or a metered feeder), carried by the belt with optional slip, picked one by one.
//!
//! Its true state binned per volume ([`Plant::binned_state`]) is what the LCV state means:
//! each item's quantity is shared among the volumes its footprint covers, in proportion to
//! the footprint's length inside each volume (the part on the belt). So the model error of
//! the LCV description can be measured against it.
//!
//! One step, in the model's order:
//! 1. transport: every item moves `r dx (1 + slip_cv z)` (never backwards); an item whose
//!    centre passes the end of the belt is discharged;
//! 2. infeed: hopper: `Poisson(r phi / q)` items of quantity `q` land with centres uniform
//!    over the first `r dx` metres (the expected quantity per volume is the density `phi`);
//!    metered: `Poisson(q_step / q)` items over the same stretch;
//! 3. picking: each station gains `gamma` of pick credit per step (at most
//!    one pick saved up: `gamma + q`) and spends `q` per attempt on items whose centre is within
//!    its volumes; the first target is the one nearest the exit, or a random one; an
//!    attempt misses with `miss_probability` and takes an item of another material with
//!    `wrong_pick_probability`. Wrong picks leave the belt without being counted as picks
//!    (so the open-loop mass balance shows them); [`ItemPlant::wrong_picks`] totals them.
//!
//! Sizes: [`ItemPlant::check`] rejects a formulation that would put more than
//! [`MAX_ITEMS`] items on the belt at its peak mean infeed ([`crate::plant::build`] calls
//! it), and a belt never holds more than [`MAX_ITEMS_ON_BELT`]: items that would land
//! beyond it stay in the feeder (they are not counted as infeed).

use super::Plant;
use crate::error::{Error, Result};
use crate::formulation::{Formulation, InfeedSource, ItemsSpec, PickOrder};
use crate::model::{InfeedMode, Model, StepAccount};
use crate::rng::Stream;

/// One item on the belt.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Item {
    /// Material index.
    pub material: usize,
    /// Centre along the belt (m from the infeed).
    pub along_m: f64,
    /// Centre across the belt (m from one edge).
    pub across_m: f64,
    /// Footprint length along the belt (m).
    pub length_m: f64,
    /// Footprint width across the belt (m).
    pub width_m: f64,
    /// Quantity it carries (formulation units; 1 for `items`).
    pub quantity: f64,
}

/// Largest expected number of items on the belt at the formulation's peak mean infeed.
pub const MAX_ITEMS: f64 = 1e6;

/// Most items the belt ever holds (48 bytes each: about 200 MB).
pub const MAX_ITEMS_ON_BELT: usize = 4_000_000;

/// A Poisson number of mean `mean` (multiplication method up to 50, rounded normal above).
pub(crate) fn poisson(rng: &mut Stream, mean: f64) -> usize {
    if mean.is_nan() || mean <= 0.0 {
        return 0;
    }
    if mean > 50.0 {
        return (mean + mean.sqrt() * rng.normal()).round().max(0.0) as usize;
    }
    let limit = (-mean).exp();
    let (mut k, mut prod) = (0usize, rng.uniform_open0());
    while prod > limit {
        k += 1;
        prod *= rng.uniform_open0();
    }
    k
}

/// The item-level plant (`plant = "items"`).
#[derive(Clone, Debug)]
pub struct ItemPlant {
    model: Model,
    spec: ItemsSpec,
    /// Per material: mean length (m), mean width (m), size cv, quantity per item.
    sizes: Vec<(f64, f64, f64, f64)>,
    items: Vec<Item>,
    acc: StepAccount,
    credit: Vec<f64>,
    wrong: Vec<f64>,
    rng: Stream,
}

impl ItemPlant {
    /// An empty belt for formulation `f`; every random draw comes from `seed`.
    pub fn new(f: &Formulation, seed: u64) -> Self {
        let model = f.model();
        let n = model.n_materials();
        ItemPlant {
            spec: f.items_spec(),
            sizes: (0..n).map(|i| f.item_size(i)).collect(),
            items: Vec::with_capacity(1024),
            acc: StepAccount::new(n, model.belt.stations.len()),
            credit: vec![0.0; model.belt.stations.len()],
            wrong: vec![0.0; n],
            rng: Stream::new(seed, "items-plant"),
            model,
        }
    }

    /// Checks that the item plant of `f` stays within `MAX_ITEMS`: per material, the peak
    /// mean infeed (the generator's mean times `1 + intensity` for a material that surges,
    /// or the largest schedule value) over the item quantity, times the belt length
    /// (hopper) or the transit time at the slowest speed, or the initial one when the
    /// slowest is 0 (metered). A recorded CSV infeed is not known here; the belt's
    /// `MAX_ITEMS_ON_BELT` bounds it. The error names the largest contributor.
    pub fn check(f: &Formulation) -> Result<()> {
        let hopper = f.infeed.mode == InfeedMode::Hopper;
        let b = &f.belt;
        let transit_s = {
            let v = if b.speed_min_m_s > 0.0 { b.speed_min_m_s } else { f.initial_speed_m_s() };
            if v > 0.0 {
                b.length_m / v
            } else {
                f64::INFINITY
            }
        };
        let mut total = 0.0;
        let mut worst: Option<(f64, String)> = None;
        for (i, m) in f.materials.iter().enumerate() {
            let (peak, field) = match f.infeed.source {
                InfeedSource::Generated => {
                    let mean = if hopper { m.infeed_per_m } else { m.infeed_per_min }.unwrap_or(0.0);
                    let surge = f.infeed.surges.as_ref().map_or(0.0, |s| match &s.materials {
                        Some(names) if !names.contains(&m.name) => 0.0,
                        _ => s.intensity,
                    });
                    (mean * (1.0 + surge), format!("materials[{i}].{}", if hopper { "infeed_per_m" } else { "infeed_per_min" }))
                }
                InfeedSource::Schedule => {
                    let (k, v) =
                        f.infeed
                            .schedule
                            .iter()
                            .enumerate()
                            .map(|(k, s)| (k, s.infeed[i]))
                            .fold((0, 0.0), |a, b| if b.1 > a.1 { b } else { a });
                    (v, format!("infeed.schedule[{k}].infeed[{i}]"))
                }
                InfeedSource::Csv => (0.0, String::new()),
            };
            let q = f.item_size(i).3;
            let count = if peak <= 0.0 {
                0.0
            } else if hopper {
                peak * b.length_m / q
            } else {
                peak / 60.0 * transit_s / q
            };
            total += count;
            if worst.as_ref().is_none_or(|w| count > w.0) {
                worst = Some((count, field));
            }
        }
        match worst {
            Some((_, field)) if total > MAX_ITEMS => Err(Error::invalid(
                field,
                format!(
                    "the items plant would hold about {total:.3e} items on the belt at the peak mean infeed, beyond the limit {MAX_ITEMS:e} \
                     (lower the infeed or raise items.sizes[].quantity)"
                ),
            )),
            _ => Ok(()),
        }
    }

    /// Quantity of each material taken by wrong picks so far (units).
    pub fn wrong_picks(&self) -> &[f64] {
        &self.wrong
    }

    fn add_items(&mut self, i: usize, count: usize, stretch_m: f64) {
        let (len, wid, cv, q) = self.sizes[i];
        let sigma = (1.0 + cv * cv).ln().sqrt();
        let belt_w = self.spec.belt_width_m;
        for _ in 0..count {
            let draw = |mean: f64, rng: &mut Stream| {
                if sigma > 0.0 {
                    mean * (sigma * rng.normal() - 0.5 * sigma * sigma).exp()
                } else {
                    mean
                }
            };
            let length_m = draw(len, &mut self.rng);
            let width_m = draw(wid, &mut self.rng).min(belt_w);
            let along_m = stretch_m * self.rng.uniform();
            let across_m = 0.5 * width_m + (belt_w - width_m) * self.rng.uniform();
            self.items.push(Item { material: i, along_m, across_m, length_m, width_m, quantity: q });
        }
    }

    /// Index of the item of material `mat` (or not of `mat` when `other`) within `lo..hi`
    /// chosen by the pick order, if any.
    fn choose(&mut self, lo: f64, hi: f64, mat: usize, other: bool) -> Option<usize> {
        let fits = |it: &Item| it.along_m >= lo && it.along_m < hi && ((it.material == mat) != other);
        match self.spec.pick_order {
            PickOrder::Exit => {
                self.items.iter().enumerate().filter(|(_, it)| fits(it)).max_by(|a, b| a.1.along_m.total_cmp(&b.1.along_m)).map(|(k, _)| k)
            }
            PickOrder::Random => {
                let count = self.items.iter().filter(|it| fits(it)).count();
                if count == 0 {
                    return None;
                }
                let pick = self.rng.below(count);
                self.items.iter().enumerate().filter(|(_, it)| fits(it)).nth(pick).map(|(k, _)| k)
            }
        }
    }
}

impl Plant for ItemPlant {
    fn model(&self) -> &Model {
        &self.model
    }

    #[allow(clippy::needless_range_loop)]
    fn step(&mut self, r: f64, inflow: &[f64]) -> &StepAccount {
        let n = self.model.n_materials();
        let dx = self.model.dx_m;
        let length = dx * self.model.n_volumes() as f64;
        self.acc.discharged.iter_mut().for_each(|v| *v = 0.0);
        // 1. transport
        let d = r * dx;
        let slip = self.spec.slip_cv;
        for it in &mut self.items {
            let step = if slip > 0.0 { (d * (1.0 + slip * self.rng.normal())).max(0.0) } else { d };
            it.along_m += step;
        }
        let acc = &mut self.acc;
        self.items.retain(|it| {
            if it.along_m >= length {
                acc.discharged[it.material] += it.quantity;
                false
            } else {
                true
            }
        });
        // 2. infeed
        let stretch = (r * dx).min(length);
        for i in 0..n {
            let q = self.sizes[i].3;
            let units = match self.model.belt.infeed_mode {
                InfeedMode::Hopper => r * inflow[i],
                InfeedMode::Metered => inflow[i],
            };
            let count = poisson(&mut self.rng, units / q).min(MAX_ITEMS_ON_BELT - self.items.len().min(MAX_ITEMS_ON_BELT));
            self.acc.infeed[i] = count as f64 * q;
            self.add_items(i, count, stretch);
        }
        // 3. picking
        let mut value = 0.0;
        for k in 0..self.model.belt.stations.len() {
            let st = &self.model.belt.stations[k];
            let (mat, gamma) = (st.material, st.capacity);
            let (lo, hi) = (st.first as f64 * dx, st.end as f64 * dx);
            let q_mat = self.sizes[mat].3;
            self.acc.load[k] =
                self.items.iter().filter(|it| it.material == mat && it.along_m >= lo && it.along_m < hi).map(|it| it.quantity).sum();
            self.credit[k] = (self.credit[k] + gamma).min(gamma + q_mat);
            let mut picked = 0.0;
            while let Some(t) = self.choose(lo, hi, mat, false) {
                let q = self.items[t].quantity;
                if self.credit[k] + 1e-12 < q {
                    break;
                }
                self.credit[k] -= q;
                if self.rng.bernoulli(self.spec.miss_probability) {
                    continue;
                }
                if self.spec.wrong_pick_probability > 0.0 && self.rng.bernoulli(self.spec.wrong_pick_probability) {
                    if let Some(w) = self.choose(lo, hi, mat, true) {
                        let it = self.items.swap_remove(w);
                        self.wrong[it.material] += it.quantity;
                        continue;
                    }
                }
                self.items.swap_remove(t);
                picked += q;
            }
            self.acc.picked[k] = picked;
            value += self.model.economics.price[mat] * picked;
        }
        let e = &self.model.economics;
        for i in 0..n {
            self.acc.missed[i] = if self.model.is_targeted(i) { self.acc.discharged[i] } else { 0.0 };
            value += e.tipping_fee * self.acc.infeed[i] - e.opportunity_cost[i] * self.acc.missed[i];
        }
        self.acc.value = value;
        &self.acc
    }

    fn binned_state(&self, out: &mut [f64]) {
        out.iter_mut().for_each(|v| *v = 0.0);
        let m = self.model.n_volumes();
        let dx = self.model.dx_m;
        let length = dx * m as f64;
        for it in &self.items {
            let a = (it.along_m - 0.5 * it.length_m).max(0.0);
            let b = (it.along_m + 0.5 * it.length_m).min(length);
            let row = &mut out[it.material * m..(it.material + 1) * m];
            if b <= a {
                row[((it.along_m / dx) as usize).min(m - 1)] += it.quantity;
                continue;
            }
            let per_m = it.quantity / (b - a);
            let (j0, j1) = (((a / dx) as usize).min(m - 1), ((b / dx) as usize).min(m - 1));
            for (j, v) in row.iter_mut().enumerate().take(j1 + 1).skip(j0) {
                let lo = a.max(j as f64 * dx);
                let hi = b.min((j + 1) as f64 * dx);
                if hi > lo {
                    *v += per_m * (hi - lo);
                }
            }
        }
    }

    fn items(&self) -> Option<&[Item]> {
        Some(&self.items)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exit_order_picks_the_item_nearest_the_discharge() {
        let text = r#"
name = "t"
[belt]
length_m = 4.0
volumes = 16
step_s = 1.0
speed_min_m_s = 0.0
speed_max_m_s = 0.5
accel_max_m_s2 = 0.1
[[materials]]
name = "a"
price = 1.0
infeed_per_m = 0.0
[[stations]]
material = "a"
start_m = 2.0
end_m = 3.0
capacity_per_min = 60.0
[infeed]
[mpc]
horizon_steps = 10
"#;
        let f = Formulation::from_toml_str(text, "t").unwrap();
        let mut plant = ItemPlant::new(&f, 1);
        let item = |along_m: f64| Item { material: 0, along_m, across_m: 0.5, length_m: 0.1, width_m: 0.1, quantity: 1.0 };
        plant.items.extend([item(2.1), item(2.8), item(1.5)]);
        // One pick per step (60/min at 1 s); the belt stands still.
        let acc = plant.step(0.0, &[0.0]).clone();
        assert_eq!(acc.picked, vec![1.0]);
        assert_eq!(acc.load, vec![2.0]);
        let left: Vec<f64> = plant.items.iter().map(|it| it.along_m).collect();
        assert!(left.contains(&2.1) && left.contains(&1.5) && !left.contains(&2.8), "{left:?}");
    }

    #[test]
    fn poisson_mean_and_variance() {
        let mut rng = Stream::new(3, "p");
        for mean in [0.3, 4.0, 80.0] {
            let k = 40_000;
            let xs: Vec<f64> = (0..k).map(|_| poisson(&mut rng, mean) as f64).collect();
            let mu = xs.iter().sum::<f64>() / k as f64;
            let var = xs.iter().map(|x| (x - mu).powi(2)).sum::<f64>() / k as f64;
            assert!((mu - mean).abs() < 4.0 * (mean / k as f64).sqrt() + 1e-9, "mean {mu} vs {mean}");
            assert!((var - mean).abs() / mean < 0.05, "var {var} vs {mean}");
        }
    }
}
