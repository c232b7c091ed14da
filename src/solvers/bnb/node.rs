//! A node of the spatial branch-and-bound: a box of speed intervals, its relaxation's
//! bound, and the branch chosen from its LP solution; ordered for best-bound search.

use std::cmp::Ordering;

use crate::solvers::relaxation::SpeedBox;

/// A solved node waiting to be branched.
#[derive(Clone, Debug)]
pub struct Node {
    /// The speed intervals of the node (volumes per step).
    pub speeds: SpeedBox,
    /// Upper bound on `J` over the plans of the box ($): its LP's optimum, never above
    /// its parent's.
    pub bound: f64,
    /// Depth in the tree (the root is 0).
    pub depth: usize,
    /// The step to branch on and the split point (volumes per step).
    pub branch: Option<(usize, f64)>,
    /// Creation order: ties of the bound go to the older node (deterministic).
    pub id: u64,
}

impl PartialEq for Node {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}

impl Eq for Node {}

impl PartialOrd for Node {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Node {
    /// A max-heap pops the largest bound first, the older node on ties.
    fn cmp(&self, other: &Self) -> Ordering {
        self.bound.total_cmp(&other.bound).then_with(|| other.id.cmp(&self.id))
    }
}

/// The split point of `[a, b]`: the whole number inside it nearest its middle (so both
/// children's weights drop a shift), else the middle.
pub fn split_point(a: f64, b: f64) -> f64 {
    let mid = 0.5 * (a + b);
    let k = mid.round();
    let inside = |v: f64| v > a + 1e-9 && v < b - 1e-9;
    if inside(k) {
        return k;
    }
    for v in [mid.floor(), mid.ceil()] {
        if inside(v) {
            return v;
        }
    }
    mid
}

/// The step to branch on: the one with the largest `score` among steps wider than
/// `min_width`, or the widest when no score is positive; `None` when every interval is
/// narrower than `min_width`.
pub fn choose_step(speeds: &SpeedBox, min_width: f64, score: impl Fn(usize) -> f64) -> Option<usize> {
    let widths = speeds.r.iter().map(|(a, b)| b - a);
    let candidates: Vec<(usize, f64)> = widths.enumerate().skip(1).filter(|(_, w)| *w > min_width).collect();
    let mut best: Option<(usize, f64)> = None;
    for &(l, _) in &candidates {
        let s = score(l);
        if s > 1e-12 && best.is_none_or(|(_, bs)| s > bs) {
            best = Some((l, s));
        }
    }
    if let Some((l, _)) = best {
        return Some(l);
    }
    candidates
        .into_iter()
        .fold(None, |acc: Option<(usize, f64)>, (l, w)| match acc {
            Some((_, bw)) if bw >= w => acc,
            _ => Some((l, w)),
        })
        .map(|(l, _)| l)
}
