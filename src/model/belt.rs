//! One belt: transport by the interpolated shift, infeed, picking (DESIGN.md section 2).

use serde::{Deserialize, Serialize};

use super::{Economics, StepAccount};
use crate::error::{Error, Result};

/// How material enters the belt at the infeed (volume 0).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum InfeedMode {
    /// The belt draws from a hopper: the infeed value is a density `phi` (units per
    /// volume of belt length) and `r * phi` enters per step, so throughput grows with speed.
    Hopper,
    /// A feeder delivers `q` units per step whatever the speed, spread over the first `r`
    /// volumes (density `q / r`); at `r < 1` all of it lands in volume 0.
    Metered,
}

impl InfeedMode {
    /// The upstream density that transport shifts in at speed `r` (units per volume) and
    /// the quantity that enters in the step (units), for the infeed value `q` (density
    /// for [`InfeedMode::Hopper`], units per step for [`InfeedMode::Metered`]). A metered
    /// feed at `r = 0` has no density: all of `q` is added to volume 0.
    #[inline]
    pub fn feed(self, r: f64, q: f64) -> (f64, f64) {
        match self {
            InfeedMode::Hopper => (q, r * q),
            InfeedMode::Metered if r > 0.0 => (q / r, q),
            InfeedMode::Metered => (0.0, q),
        }
    }
}

/// A sort station in per-step units.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Station {
    /// Name for reports.
    pub name: String,
    /// Index of the material it picks.
    pub material: usize,
    /// First volume it reaches.
    pub first: usize,
    /// One past the last volume it reaches (`first < end <= m`).
    pub end: usize,
    /// `gamma`: the most it can pick in one step (units per step).
    pub capacity: f64,
}

/// A belt of `volumes` control volumes with its stations and speed limits.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Belt {
    /// Number of control volumes `m`; volume 0 is the infeed, `m-1` the discharge.
    pub volumes: usize,
    /// Stations, applied in this order within a step.
    pub stations: Vec<Station>,
    /// Infeed mode.
    pub infeed_mode: InfeedMode,
    /// Slowest speed `r_min` (volumes per step).
    pub r_min: f64,
    /// Fastest speed `r_max` (volumes per step), at most `m`.
    pub r_max: f64,
    /// Most negative speed change per step `u_min` (volumes per step per step).
    pub u_min: f64,
    /// Largest speed change per step `u_max` (volumes per step per step).
    pub u_max: f64,
}

/// Shift and interpolation weight of a fractional speed: `r = s + f`, `0 <= f < 1`.
#[inline]
pub(crate) fn split_speed(r: f64) -> (usize, f64) {
    // r >= 0, so the truncating cast is the floor (and needs no call to libm's `floor`,
    // which the baseline x86-64 target has no instruction for).
    let s = (r as usize) as f64;
    (s as usize, r - s)
}

impl Belt {
    /// Validates ranges; `prefix` names the belt in errors, `n` is the number of materials.
    pub fn validate(&self, prefix: &str, n: usize) -> Result<()> {
        let bad = |field: &str, reason: String| Err(Error::invalid(format!("{prefix}.{field}"), reason));
        let m = self.volumes;
        if m == 0 {
            return bad("volumes", "a belt needs at least one control volume".into());
        }
        for (name, v) in [("r_min", self.r_min), ("r_max", self.r_max), ("u_min", self.u_min), ("u_max", self.u_max)] {
            if !v.is_finite() {
                return bad(name, format!("{v} is not a finite number"));
            }
        }
        if self.r_min < 0.0 {
            return bad("r_min", format!("{} is negative", self.r_min));
        }
        if self.r_max < self.r_min {
            return bad("r_max", format!("{} is below r_min {}", self.r_max, self.r_min));
        }
        if self.r_max > m as f64 {
            return bad("r_max", format!("{} volumes per step is beyond the belt's {m} volumes", self.r_max));
        }
        if self.u_min > 0.0 || self.u_max < 0.0 {
            return bad("u_min", format!("the rate limits [{}, {}] must contain 0", self.u_min, self.u_max));
        }
        for (k, s) in self.stations.iter().enumerate() {
            let f = |x: &str| format!("stations[{k}].{x}");
            if s.material >= n {
                return Err(Error::invalid(format!("{prefix}.{}", f("material")), format!("index {} but only {n} materials", s.material)));
            }
            if s.first >= s.end || s.end > m {
                return Err(Error::invalid(
                    format!("{prefix}.{}", f("end")),
                    format!("volumes {}..{} are not a non-empty range inside 0..{m}", s.first, s.end),
                ));
            }
            if !(s.capacity.is_finite() && s.capacity >= 0.0) {
                return Err(Error::invalid(format!("{prefix}.{}", f("capacity")), format!("{} must be a finite number >= 0", s.capacity)));
            }
        }
        Ok(())
    }

    /// Clamps a speed change: `r_{k+1} = clamp(r_k + u, r_min, r_max)`.
    #[inline]
    pub fn next_speed(&self, r: f64, u: f64) -> f64 {
        (r + u).clamp(self.r_min, self.r_max)
    }

    /// One step from the state `x` into `y` (both material-major, `n*m`): transport at
    /// speed `r`, infeed `inflow` (per material: density per volume for
    /// [`InfeedMode::Hopper`], units per step for [`InfeedMode::Metered`]), then picking.
    /// Writing into a second buffer spares the copy an in-place shift needs. Fills `acc`
    /// and returns the step value `R_k` ($).
    pub fn step(&self, econ: &Economics, x: &[f64], y: &mut [f64], r: f64, inflow: &[f64], acc: &mut StepAccount) -> f64 {
        let m = self.volumes;
        debug_assert!((0.0..=m as f64).contains(&r), "speed {r} outside [0, {m}]");
        let (s, f) = split_speed(r);
        let mut value = 0.0;
        for (i, (xi, yi)) in x.chunks_exact(m).zip(y.chunks_exact_mut(m)).enumerate() {
            let (upstream, entered) = self.infeed_mode.feed(r, inflow[i]);
            let out = transport(xi, yi, s, f, upstream);
            if self.infeed_mode == InfeedMode::Metered && r == 0.0 {
                yi[0] += inflow[i];
            }
            acc.infeed[i] = entered;
            acc.discharged[i] = out;
            value += econ.tipping_fee * entered;
        }
        for (k, st) in self.stations.iter().enumerate() {
            let xs = &mut y[st.material * m + st.first..st.material * m + st.end];
            let load: f64 = xs.iter().sum();
            let picked = load.min(st.capacity);
            let p = remaining_fraction(load, st.capacity);
            xs.iter_mut().for_each(|v| *v *= p);
            acc.load[k] = load;
            acc.picked[k] = picked;
            value += econ.price[st.material] * picked;
        }
        for i in 0..acc.missed.len() {
            let targeted = self.stations.iter().any(|st| st.material == i);
            acc.missed[i] = if targeted { acc.discharged[i] } else { 0.0 };
            value -= econ.opportunity_cost[i] * acc.missed[i];
        }
        acc.value = value;
        value
    }
}

/// Transport of one material block `x` (length `m`) into `y` by `s + f` volumes with
/// `upstream` density entering at the infeed; returns the quantity carried past volume `m-1`.
///
/// `y[j] = (1-f) x[j-s] + f x[j-s-1]`, with `x[<0] = upstream`.
#[inline]
fn transport(x: &[f64], y: &mut [f64], s: usize, f: f64, upstream: f64) -> f64 {
    let m = x.len();
    let w = 1.0 - f;
    let out = discharged(x, s, f);
    if s >= m {
        y.fill(upstream);
        return out;
    }
    // j in s+1..m: both sources on the belt.
    for ((o, a), b) in y[s + 1..].iter_mut().zip(&x[1..m - s]).zip(&x[..m - s - 1]) {
        *o = w * a + f * b;
    }
    y[s] = w * x[0] + f * upstream;
    y[..s].fill(upstream);
    out
}

/// The fraction `p` of a station's load left on the belt: `1 - capacity / load` above
/// capacity, else 0 (everything picked). Computed without a branch on `load > capacity`,
/// which near capacity flips from step to step and defeats branch prediction.
/// Multiplying by 0 instead of storing 0 can only change the sign of a zero.
#[inline]
pub(crate) fn remaining_fraction(load: f64, capacity: f64) -> f64 {
    let ratio = capacity / load;
    if load > capacity {
        1.0 - ratio
    } else {
        0.0
    }
}

/// What one material block `x` (length `m`) carries past volume `m-1` when shifted by
/// `s + f` volumes: `x[i]` moves to `i+s` (weight `1-f`) and `i+s+1` (weight `f`), so
/// `(1-f) sum x[m-s..] + f sum x[m-s-1..]`, each tail summed in order from `-0.0` as
/// `Iterator::sum` does. The two shifts of the paper's speeds (`s` = 0 and 1) are written
/// out: the same value to the bit, without the loops.
#[inline]
pub(crate) fn discharged(x: &[f64], s: usize, f: f64) -> f64 {
    let m = x.len();
    match s {
        // The empty tail is -0.0; a one-entry tail is that entry.
        0 if m >= 1 => (1.0 - f) * -0.0 + if f > 0.0 { f * x[m - 1] } else { 0.0 },
        1 if m >= 2 => {
            let t0 = x[m - 1];
            (1.0 - f) * t0 + if f > 0.0 { f * (x[m - 2] + t0) } else { 0.0 }
        }
        _ => {
            let tail = |from: usize| -> f64 { x[from.min(m)..].iter().sum() };
            (1.0 - f) * tail(m.saturating_sub(s)) + if f > 0.0 { f * tail(m.saturating_sub(s + 1)) } else { 0.0 }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{discharged, remaining_fraction};
    use crate::rng::Stream;

    /// The written-out shifts against the plain tail sums, to the bit (signs of zero too).
    #[test]
    fn discharged_matches_the_tail_sums_to_the_bit() {
        let mut rng = Stream::new(3, "discharged");
        for m in 1..7usize {
            for s in 0..m + 2 {
                for f in [0.0, 0.25, 0.5 + 0.4 * rng.uniform()] {
                    let x: Vec<f64> = (0..m).map(|j| if j % 3 == 0 { 0.0 } else { rng.uniform() }).collect();
                    let tail = |from: usize| -> f64 { x[from.min(m)..].iter().sum() };
                    let plain = (1.0 - f) * tail(m.saturating_sub(s)) + if f > 0.0 { f * tail(m.saturating_sub(s + 1)) } else { 0.0 };
                    assert_eq!(discharged(&x, s, f).to_bits(), plain.to_bits(), "m {m} s {s} f {f}");
                }
            }
        }
    }

    /// `x = (1, 2, 3, 4)`: what leaves past the last volume, worked out by hand.
    #[test]
    fn discharged_by_hand() {
        let x = [1.0, 2.0, 3.0, 4.0];
        // Half a volume: half of the last volume.
        assert_eq!(discharged(&x, 0, 0.5), 2.0);
        assert_eq!(discharged(&x, 0, 0.0), 0.0);
        // 1.5 volumes: half of (4) + half of (3 + 4).
        assert_eq!(discharged(&x, 1, 0.5), 5.5);
        assert_eq!(discharged(&x, 1, 0.0), 4.0);
        // 2.25 volumes: 0.75 (3 + 4) + 0.25 (2 + 3 + 4).
        assert_eq!(discharged(&x, 2, 0.25), 7.5);
        // 3.5 volumes: 0.5 (2 + 3 + 4) + 0.5 (1 + 2 + 3 + 4).
        assert_eq!(discharged(&x, 3, 0.5), 9.5);
        // The whole belt and more: everything.
        assert_eq!(discharged(&x, 4, 0.0), 10.0);
        assert_eq!(discharged(&x, 6, 0.5), 10.0);
    }

    #[test]
    fn remaining_fraction_by_hand() {
        assert_eq!(remaining_fraction(4.0, 1.0), 0.75);
        assert_eq!(remaining_fraction(1.0, 1.0), 0.0);
        assert_eq!(remaining_fraction(0.5, 1.0), 0.0);
        // An empty station: nothing left, no NaN from 0/0.
        assert_eq!(remaining_fraction(0.0, 0.0), 0.0);
        assert_eq!(remaining_fraction(0.0, 2.0), 0.0);
    }
}
