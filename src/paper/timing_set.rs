//! Frozen timing sets: the instances of the per-solve protocols (`cold`, `warm`) kept as
//! data in `benchmarks/instances/`, so that every commit, every solver and every outside
//! tool times the same problems from the same starts.
//!
//! Why frozen. The warm instances are the solves a closed-loop MPC posed, so a fresh
//! capture depends on the numerics of the solver that ran the loop: a change of summation
//! order alone draws other instances, and with bimodal solve times the ratio of medians
//! moves with the draw. A frozen set changes only when it is captured again on purpose,
//! with `lcv paper --freeze-timing-sets benchmarks/instances` (which writes the two files
//! and runs nothing else).
//!
//! Format (`lcv-timing-set/1`, one JSON document): `schema`, `name`, `description`, and
//! `entries`, each `{ "instance": <an lcv-instance/1 document>, "start": [u_0, ...,
//! u_{T-1}] }`, the start plan in volumes per step per step. Numbers are written in the
//! shortest form that reads back to the same `f64` (serde_json with `float_roundtrip`), so
//! a loaded set is the captured one to the bit.
//!
//! Format `lcv-timing-set/2` is `/1` plus, per entry, an optional `best_known`: the best
//! plan a long search found, its value, and how it was found (method, seconds, seed; see
//! [`BestKnown`]), and an optional certified upper bound `bound`. Sets without them are
//! written as `/1`, so the shipped paper sets stay byte for byte what they were; both
//! versions are read. The hard instance sets of [`super::hard_sets`] are `/2`.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::instance::Instance;
use crate::mpc::Problem;

/// Version tag of the timing-set format without best-known plans.
pub const TIMING_SET_SCHEMA: &str = "lcv-timing-set/1";

/// Version tag of the timing-set format whose entries may carry `best_known` and `bound`.
pub const TIMING_SET_SCHEMA_V2: &str = "lcv-timing-set/2";

/// The cold set as shipped (`benchmarks/instances/paper-3mat-cold.json`).
pub const COLD_SET_JSON: &str = include_str!("../../benchmarks/instances/paper-3mat-cold.json");

/// The warm set as shipped (`benchmarks/instances/paper-3mat-warm.json`).
pub const WARM_SET_JSON: &str = include_str!("../../benchmarks/instances/paper-3mat-warm.json");

/// File names of the two sets in the directory `--freeze-timing-sets` writes to.
pub const SET_FILES: [&str; 2] = ["paper-3mat-cold.json", "paper-3mat-warm.json"];

/// One timed solve: the problem and the plan every solver starts from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimingEntry {
    /// The problem (`lcv-instance/1`).
    pub instance: Instance,
    /// The start plan (speed changes, volumes per step per step; length `horizon`).
    pub start: Vec<f64>,
    /// The best plan known for the instance and how it was found (`lcv-timing-set/2`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub best_known: Option<BestKnown>,
    /// A certified upper bound on the instance's optimum ($), if one is known
    /// (`lcv-timing-set/2`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bound: Option<f64>,
}

impl TimingEntry {
    /// An entry without a best-known plan or bound.
    pub fn new(instance: Instance, start: Vec<f64>) -> Self {
        TimingEntry { instance, start, best_known: None, bound: None }
    }
}

/// The best plan a search found for an entry, with the record of how it was found.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BestKnown {
    /// `J` of `plan` on the true model ($); checked on load against a fresh score.
    pub value: f64,
    /// The plan (speed changes, volumes per step per step; length `horizon`).
    pub plan: Vec<f64>,
    /// Which method found it (a solver label with its settings).
    pub method: String,
    /// Wall time of the whole search on this entry (s).
    pub seconds: f64,
    /// Seed of the search.
    pub seed: u64,
}

/// A set of timed solves.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimingSet {
    /// Always [`TIMING_SET_SCHEMA`].
    pub schema: String,
    /// `paper-3mat-cold` or `paper-3mat-warm`.
    pub name: String,
    /// How the entries were drawn.
    pub description: String,
    /// The solves, in timing order.
    pub entries: Vec<TimingEntry>,
}

impl TimingSet {
    /// A set of `entries` with its name and description.
    /// The schema is `/2` when some entry carries a best-known plan or a bound, else `/1`.
    pub fn new(name: &str, description: &str, entries: Vec<TimingEntry>) -> Self {
        let v2 = entries.iter().any(|e| e.best_known.is_some() || e.bound.is_some());
        let schema = if v2 { TIMING_SET_SCHEMA_V2 } else { TIMING_SET_SCHEMA };
        TimingSet { schema: schema.into(), name: name.into(), description: description.into(), entries }
    }

    /// Parses and validates a set; `origin` names it in errors, which also name the entry
    /// and field (`entries[3].start[7]`).
    pub fn from_json_str(text: &str, origin: &str) -> Result<Self> {
        let set: TimingSet = serde_json::from_str(text).map_err(|e| Error::parse(origin, e))?;
        set.validate()?;
        Ok(set)
    }

    /// Checks the schema tag, every instance, every start plan (length, finite, inside
    /// the box of speed changes), and every best-known plan (the same, and its value is its
    /// score on the true model within `1e-9` relative) and bound (finite, not below the
    /// best-known value).
    pub fn validate(&self) -> Result<()> {
        let v2 = self.schema == TIMING_SET_SCHEMA_V2;
        if !(v2 || self.schema == TIMING_SET_SCHEMA) {
            return Err(Error::invalid("schema", format!("`{}`, expected `{TIMING_SET_SCHEMA}` or `{TIMING_SET_SCHEMA_V2}`", self.schema)));
        }
        if self.entries.is_empty() {
            return Err(Error::invalid("entries", "no entries"));
        }
        for (j, e) in self.entries.iter().enumerate() {
            e.instance.validate().map_err(|err| err.in_field(|field| format!("entries[{j}].instance.{field}")))?;
            e.instance
                .check_plan(&e.start)
                .map_err(|err| err.in_field(|field| format!("entries[{j}].start{}", field.strip_prefix("controls").unwrap_or(""))))?;
            if !v2 && (e.best_known.is_some() || e.bound.is_some()) {
                return Err(Error::invalid(format!("entries[{j}].best_known"), format!("needs schema `{TIMING_SET_SCHEMA_V2}`")));
            }
            if let Some(b) = &e.best_known {
                let at = |f: &str| format!("entries[{j}].best_known.{f}");
                e.instance
                    .check_plan(&b.plan)
                    .map_err(|err| err.in_field(|field| format!("{}{}", at("plan"), field.strip_prefix("controls").unwrap_or(""))))?;
                let score = e.instance.score(&b.plan, &mut crate::model::Workspace::new(&e.instance.model));
                if !(b.value.is_finite() && (b.value - score).abs() <= 1e-9 * score.abs().max(1.0)) {
                    return Err(Error::invalid(at("value"), format!("{} but the plan scores {score} on the true model", b.value)));
                }
                if !(b.seconds.is_finite() && b.seconds >= 0.0) {
                    return Err(Error::invalid(at("seconds"), format!("{} must be a finite number >= 0", b.seconds)));
                }
            }
            if let Some(bound) = e.bound {
                let known = e.best_known.as_ref().map_or(f64::NEG_INFINITY, |b| b.value);
                if !(bound.is_finite() && bound >= known - 1e-9 * known.abs().max(1.0)) {
                    return Err(Error::invalid(
                        format!("entries[{j}].bound"),
                        format!("{bound} is not finite or below the best-known value {known}"),
                    ));
                }
            }
        }
        Ok(())
    }

    /// The set as JSON: one entry per line (diffs stay readable), numbers exact.
    pub fn to_json(&self) -> String {
        let text = |v: &str| serde_json::to_string(v).expect("serialisable");
        let mut s = format!(
            "{{\"schema\":{},\"name\":{},\"description\":{},\"entries\":[\n",
            text(&self.schema),
            text(&self.name),
            text(&self.description)
        );
        for (j, e) in self.entries.iter().enumerate() {
            s.push_str(&serde_json::to_string(e).expect("serialisable"));
            s.push_str(if j + 1 < self.entries.len() { ",\n" } else { "\n" });
        }
        s.push_str("]}\n");
        s
    }

    /// The entries as problems with their start plans.
    pub fn problems(self) -> Vec<(Problem, Vec<f64>)> {
        self.entries.into_iter().map(|e| (Problem::new(e.instance), e.start)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny() -> TimingSet {
        let f = crate::formulation::Formulation::load("paper-2mat").unwrap();
        let inst = crate::instance::snapshot(&f, 10, f.initial_speed_m_s(), 1, crate::formulation::Forecast::Mean).unwrap();
        let t = inst.horizon;
        let mut start: Vec<f64> = (0..t).map(|k| 1e-3 * (k as f64 * 0.7).sin() / 3.0).collect();
        start[t - 1] = 0.0;
        TimingSet::new("tiny", "a test", vec![TimingEntry::new(inst, start)])
    }

    #[test]
    fn a_set_reads_back_to_the_bit() {
        let set = tiny();
        let back = TimingSet::from_json_str(&set.to_json(), "tiny").unwrap();
        assert_eq!(back, set);
        let bits = |s: &TimingSet| s.entries[0].start.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&back), bits(&set));
    }

    /// The shipped files parse, validate, hold the built-in `paper-3mat` model, and are
    /// exactly what writing them again gives (so nothing is lost in the round trip).
    #[test]
    fn the_shipped_sets_load_and_write_back_to_the_byte() {
        let model = crate::formulation::Formulation::load("paper-3mat").unwrap().model();
        for (text, file, n) in [(COLD_SET_JSON, SET_FILES[0], 20), (WARM_SET_JSON, SET_FILES[1], 60)] {
            let set = TimingSet::from_json_str(text, file).unwrap();
            assert_eq!(set.entries.len(), n, "{file}");
            assert!(set.entries.iter().all(|e| e.instance.model == model), "{file}: another model than paper-3mat's");
            assert!(set.to_json() == text, "{file}: written again it differs");
        }
    }

    /// The cold set does not depend on any solver: a fresh draw must be the shipped one.
    /// If the model's numerics change on purpose, capture it again with `lcv paper
    /// --freeze-timing-sets benchmarks/instances`.
    #[test]
    fn the_shipped_cold_set_is_what_a_fresh_draw_gives() {
        let shipped = TimingSet::from_json_str(COLD_SET_JSON, SET_FILES[0]).unwrap();
        let fresh = crate::paper::capture_cold().unwrap();
        // Best-known plans folded in later (`src/paper/fold.rs`) are not part of the draw.
        let drawn = |s: &TimingSet| s.entries.iter().map(|e| (e.instance.clone(), e.start.clone())).collect::<Vec<_>>();
        assert!(drawn(&shipped) == drawn(&fresh), "the cold set differs from a fresh draw");
        assert_eq!(shipped.name, fresh.name);
        assert!(shipped.description.starts_with(&fresh.description), "{}", shipped.description);
    }

    /// A `/2` set with a best-known plan reads back to the bit; a wrong value, a plan
    /// outside the rate limits, a bound below the value, or a best-known plan in a `/1` set
    /// are named.
    #[test]
    fn best_known_plans_are_checked_against_a_fresh_score() {
        let mut set = tiny();
        let e = &set.entries[0];
        let plan: Vec<f64> = (0..e.instance.horizon).map(|k| if k + 1 < e.instance.horizon { 0.01 } else { 0.0 }).collect();
        let value = e.instance.score(&plan, &mut crate::model::Workspace::new(&e.instance.model));
        set.entries[0].best_known = Some(BestKnown { value, plan, method: "test".into(), seconds: 0.5, seed: 3 });
        set.entries[0].bound = Some(value + 1.0);
        let set = TimingSet::new(&set.name, &set.description, set.entries);
        assert_eq!(set.schema, TIMING_SET_SCHEMA_V2);
        let back = TimingSet::from_json_str(&set.to_json(), "tiny").unwrap();
        assert_eq!(back, set);
        let mut bad = set.clone();
        bad.entries[0].best_known.as_mut().unwrap().value += 1e-3;
        assert!(bad.validate().unwrap_err().to_string().contains("entries[0].best_known.value"));
        let mut bad = set.clone();
        bad.entries[0].best_known.as_mut().unwrap().plan[2] = 1.0;
        assert!(bad.validate().unwrap_err().to_string().contains("entries[0].best_known.plan[2]"));
        let mut bad = set.clone();
        bad.entries[0].bound = Some(value - 1.0);
        assert!(bad.validate().unwrap_err().to_string().contains("entries[0].bound"));
        let mut bad = set.clone();
        bad.schema = TIMING_SET_SCHEMA.into();
        assert!(bad.validate().unwrap_err().to_string().contains("entries[0].best_known"));
    }

    #[test]
    fn bad_sets_name_the_entry_and_field() {
        let mut set = tiny();
        set.entries[0].start[3] = f64::NAN;
        let e = set.validate().unwrap_err().to_string();
        assert!(e.contains("entries[0].start[3]"), "{e}");
        let mut set = tiny();
        set.entries[0].start.pop();
        let e = set.validate().unwrap_err().to_string();
        assert!(e.contains("entries[0].start"), "{e}");
        let mut set = tiny();
        set.entries[0].instance.start.x[2] = -1.0;
        let e = set.validate().unwrap_err().to_string();
        assert!(e.contains("entries[0].instance.start.x[2]"), "{e}");
        let e = TimingSet::from_json_str("{\"schema\": 1}", "broken.json").unwrap_err().to_string();
        assert!(e.contains("broken.json"), "{e}");
        let mut set = tiny();
        set.schema = "other/1".into();
        assert!(set.validate().unwrap_err().to_string().contains("schema"));
    }
}
