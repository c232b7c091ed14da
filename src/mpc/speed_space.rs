//! The plan parametrised by its speeds (DESIGN.md section 5): decision variables
//! `r_1..r_n` (volumes per step) in the rate-limit polytope
//!
//! `P = { r : r_min <= r_k <= r_max,  u_min <= r_k - r_{k-1} <= u_max,  k = 1..n }`
//!
//! with `r_0` the current speed. Inside `P` the clamp of the step model never acts, so `J` has
//! no flat regions along the speed bounds (as it has in the speed changes `u`), and a
//! projected method over `r` moves along a bound instead of stalling on it.
//!
//! [`SpeedPolytope::project`] is the exact Euclidean projection onto `P`, by dynamic
//! programming over the steps: `F_k(x)`, the least cost of `r_1..r_k` with `r_k = x`, is
//! convex and piecewise quadratic, and its derivative is kept as a list of linear pieces.
//! From `F_{k-1}` to `F_k`: the least cost over the window `x - u_max <= r_{k-1} <= x - u_min`
//! shifts the pieces left of `F_{k-1}`'s minimiser by `u_min`, those right of it by
//! `u_max`, and puts a flat piece between; then `x - y_k` is added and the domain cut to
//! `[r_min, r_max]`. The minimisers, kept per step, give the projection backwards:
//! `r_n = argmin F_n`, `r_{k-1} = clamp(argmin F_{k-1}, r_k - u_max, r_k - u_min)`.
//! The pieces live in two queues with lazy shifts (see [`SpeedPolytope::project`]), so a
//! step costs the pieces dropped at the domain's ends and those the minimiser passes, not
//! all pieces; no allocation after the first call.

/// A linear piece `F'(x) = alpha + beta x` of a derivative on `[lo, hi]`.
#[derive(Clone, Copy, Debug)]
struct Piece {
    lo: f64,
    hi: f64,
    alpha: f64,
    beta: f64,
}

impl Piece {
    fn at(&self, x: f64) -> f64 {
        self.alpha + self.beta * x
    }

    /// The piece moved right by `c`: `F'(x - c)` on `[lo + c, hi + c]`.
    #[cfg(test)]
    fn shifted(&self, c: f64) -> Piece {
        Piece { lo: self.lo + c, hi: self.hi + c, alpha: self.alpha - self.beta * c, beta: self.beta }
    }
}

/// The rate-limit polytope of `n` speeds after the current speed `r0`.
#[derive(Clone, Debug, PartialEq)]
pub struct SpeedPolytope {
    /// The current speed `r_0` (volumes per step), in `[r_min, r_max]`.
    pub r0: f64,
    /// Slowest speed `r_min` (volumes per step).
    pub r_min: f64,
    /// Fastest speed `r_max` (volumes per step).
    pub r_max: f64,
    /// Most negative change per step `u_min <= 0` (volumes per step per step).
    pub u_min: f64,
    /// Largest change per step `u_max >= 0` (volumes per step per step).
    pub u_max: f64,
}

/// Working memory of [`SpeedPolytope::project`]: the pieces of two steps and the minimiser
/// of each step's cost. Grows to the largest `n` seen, then never allocates.
#[derive(Clone, Debug, Default)]
pub struct ProjectionWorkspace {
    left: Group,
    right: Group,
    #[cfg(test)]
    cur: Vec<Piece>,
    #[cfg(test)]
    next: Vec<Piece>,
    argmin: Vec<f64>,
}

/// Pieces in position order, stored in a frame: the true derivative at `x` of a stored
/// piece `s` is `s.alpha + s.beta (x - shift) + a + b x`, on `[s.lo + shift, s.hi + shift]`.
#[derive(Clone, Debug, Default)]
struct Group {
    q: std::collections::VecDeque<Piece>,
    shift: f64,
    a: f64,
    b: f64,
}

impl Group {
    fn reset(&mut self) {
        self.q.clear();
        self.shift = 0.0;
        self.a = 0.0;
        self.b = 0.0;
    }

    /// Every piece moved right by `c`.
    fn shift(&mut self, c: f64) {
        self.shift += c;
        self.a -= self.b * c;
    }

    /// `x - y` added to every piece's derivative.
    fn add(&mut self, y: f64) {
        self.a -= y;
        self.b += 1.0;
    }

    fn to_true(&self, s: &Piece) -> Piece {
        Piece { lo: s.lo + self.shift, hi: s.hi + self.shift, alpha: s.alpha - s.beta * self.shift + self.a, beta: s.beta + self.b }
    }

    fn to_stored(&self, t: &Piece) -> Piece {
        let beta = t.beta - self.b;
        Piece { lo: t.lo - self.shift, hi: t.hi - self.shift, alpha: t.alpha - self.a + beta * self.shift, beta }
    }

    fn front(&self) -> Option<Piece> {
        self.q.front().map(|s| self.to_true(s))
    }

    fn back(&self) -> Option<Piece> {
        self.q.back().map(|s| self.to_true(s))
    }

    fn push_back(&mut self, t: Piece) {
        let s = self.to_stored(&t);
        self.q.push_back(s);
    }

    fn push_front(&mut self, t: Piece) {
        let s = self.to_stored(&t);
        self.q.push_front(s);
    }

    fn set_front(&mut self, t: Piece) {
        let s = self.to_stored(&t);
        if let Some(f) = self.q.front_mut() {
            *f = s;
        }
    }

    fn set_back(&mut self, t: Piece) {
        let s = self.to_stored(&t);
        if let Some(f) = self.q.back_mut() {
            *f = s;
        }
    }
}

/// Drops the pieces outside `[lo, hi]` (from the far ends of the two groups) and trims the
/// end pieces to it.
fn cut(left: &mut Group, right: &mut Group, lo: f64, hi: f64) {
    for g in [&mut *left, &mut *right] {
        while g.front().is_some_and(|p| p.hi <= lo) {
            g.q.pop_front();
        }
    }
    for g in [&mut *right, &mut *left] {
        while g.back().is_some_and(|p| p.lo >= hi) {
            g.q.pop_back();
        }
    }
    let first = if left.q.is_empty() { &mut *right } else { &mut *left };
    if let Some(mut p) = first.front() {
        if p.lo < lo {
            p.lo = lo;
            first.set_front(p);
        }
    }
    let last = if right.q.is_empty() { &mut *left } else { &mut *right };
    if let Some(mut p) = last.back() {
        if p.hi > hi {
            p.hi = hi;
            last.set_back(p);
        }
    }
}

impl ProjectionWorkspace {
    /// Moves pieces between the groups until the left one holds those left of the
    /// minimiser of `F` on `[lo, hi]` and the right one those right of it (splitting the
    /// piece that holds it); returns the minimiser.
    fn split_at_minimiser(&mut self, lo: f64, hi: f64) -> f64 {
        let (left, right) = (&mut self.left, &mut self.right);
        if left.back().is_some_and(|p| p.at(p.hi) >= 0.0) {
            // The derivative crosses 0 in the left group: move whole pieces right.
            while let Some(p) = left.back() {
                if p.at(p.lo) < 0.0 {
                    break;
                }
                left.q.pop_back();
                right.push_front(p);
            }
            let Some(p) = left.back() else { return lo };
            if p.at(p.hi) < 0.0 {
                return p.hi; // a jump of the derivative across 0
            }
            let x = (-p.alpha / p.beta).clamp(p.lo, p.hi);
            left.set_back(Piece { hi: x, ..p });
            right.push_front(Piece { lo: x, ..p });
            x
        } else {
            // It crosses 0 in the right group (or not at all): move whole pieces left.
            while let Some(p) = right.front() {
                if p.at(p.hi) >= 0.0 {
                    break;
                }
                right.q.pop_front();
                left.push_back(p);
            }
            let Some(p) = right.front() else { return hi };
            if p.at(p.lo) >= 0.0 {
                return p.lo;
            }
            let x = (-p.alpha / p.beta).clamp(p.lo, p.hi);
            right.set_front(Piece { lo: x, ..p });
            left.push_back(Piece { hi: x, ..p });
            x
        }
    }
}

impl SpeedPolytope {
    /// The polytope of `problem`'s speeds: its belt's limits, from its start speed.
    pub fn of(problem: &super::Problem) -> Self {
        let b = &problem.instance.model.belt;
        SpeedPolytope { r0: problem.instance.start.r, r_min: b.r_min, r_max: b.r_max, u_min: b.u_min, u_max: b.u_max }
    }

    /// The speeds of the plan of speed changes `u` (each `r_k = clamp(r_{k-1} + u_{k-1})`),
    /// written to `r` (one per change).
    pub fn speeds_of(&self, u: &[f64], r: &mut [f64]) {
        let mut s = self.r0;
        for (rk, uk) in r.iter_mut().zip(u) {
            s = (s + uk).clamp(self.r_min, self.r_max);
            *rk = s;
        }
    }

    /// The speed changes `u_k = r_{k+1} - r_k` of the speeds `r` (one per speed), written to `u`.
    pub fn changes_of(&self, r: &[f64], u: &mut [f64]) {
        let mut s = self.r0;
        for (uk, rk) in u.iter_mut().zip(r) {
            *uk = rk - s;
            s = *rk;
        }
    }

    /// Whether `r` lies in the polytope within `tol` (volumes per step).
    pub fn contains(&self, r: &[f64], tol: f64) -> bool {
        let mut s = self.r0;
        r.iter().all(|&x| {
            let ok = x >= self.r_min - tol && x <= self.r_max + tol && x - s >= self.u_min - tol && x - s <= self.u_max + tol;
            s = x;
            ok
        })
    }

    /// The point of the polytope nearest to `y` (Euclidean), written to `out` (same length).
    /// Needs `r_min <= r0 <= r_max` and `u_min <= 0 <= u_max` (then the polytope is not empty).
    ///
    /// The pieces of `F_k'` are kept in two double-ended queues, those left of the minimiser
    /// and those right of it, each with a lazy affine map (a shift of its positions and a
    /// linear term added to its derivative), so the window and the added cost of a step touch
    /// no piece; only the cut of the domain (at the ends) and the search for the new
    /// minimiser (from the old one) move or drop pieces.
    pub fn project(&self, y: &[f64], out: &mut [f64], ws: &mut ProjectionWorkspace) {
        let n = y.len();
        assert_eq!(out.len(), n, "one output per speed");
        debug_assert!(self.r_min <= self.r0 && self.r0 <= self.r_max && self.u_min <= 0.0 && 0.0 <= self.u_max);
        if n == 0 {
            return;
        }
        ws.argmin.clear();
        ws.left.reset();
        ws.right.reset();
        let (mut lo, mut hi, mut best) = (self.r0, self.r0, self.r0);
        for &yk in y {
            // Window: the left pieces move by u_min, the right ones by u_max, a flat piece between.
            ws.left.shift(self.u_min);
            ws.right.shift(self.u_max);
            let flat = Piece { lo: best + self.u_min, hi: best + self.u_max, alpha: 0.0, beta: 0.0 };
            ws.left.push_back(flat);
            // Plus 1/2 (x - y_k)^2, then the domain cut to [r_min, r_max].
            ws.left.add(yk);
            ws.right.add(yk);
            lo = (lo + self.u_min).max(self.r_min);
            hi = (hi + self.u_max).min(self.r_max);
            if hi <= lo {
                // A single point: its pieces do not matter.
                ws.left.reset();
                ws.right.reset();
                hi = lo;
                best = lo;
                ws.argmin.push(best);
                continue;
            }
            cut(&mut ws.left, &mut ws.right, lo, hi);
            best = ws.split_at_minimiser(lo, hi);
            ws.argmin.push(best);
        }
        out[n - 1] = ws.argmin[n - 1];
        for k in (0..n - 1).rev() {
            out[k] = ws.argmin[k].clamp(out[k + 1] - self.u_max, out[k + 1] - self.u_min);
        }
    }

    /// The same projection by whole lists of pieces (`O(n p)`): the reference the fast
    /// [`SpeedPolytope::project`] is tested against.
    #[cfg(test)]
    fn project_by_lists(&self, y: &[f64], out: &mut [f64], ws: &mut ProjectionWorkspace) {
        let n = y.len();
        assert_eq!(out.len(), n, "one output per speed");
        debug_assert!(self.r_min <= self.r0 && self.r0 <= self.r_max && self.u_min <= 0.0 && 0.0 <= self.u_max);
        if n == 0 {
            return;
        }
        ws.argmin.clear();
        ws.cur.clear();
        // F_0 is the point r0: its window is the flat piece [r0 + u_min, r0 + u_max].
        let (mut lo, mut hi, mut best) = (self.r0, self.r0, self.r0);
        for &yk in y {
            ws.next.clear();
            // Window: pieces left of the minimiser move by u_min, right of it by u_max.
            for p in &ws.cur {
                if p.lo < best {
                    ws.next.push(Piece { hi: p.hi.min(best), ..*p }.shifted(self.u_min));
                }
            }
            ws.next.push(Piece { lo: best + self.u_min, hi: best + self.u_max, alpha: 0.0, beta: 0.0 });
            for p in &ws.cur {
                if p.hi > best {
                    ws.next.push(Piece { lo: p.lo.max(best), ..*p }.shifted(self.u_max));
                }
            }
            // Plus the step's own cost 1/2 (x - y_k)^2, on the domain cut to [r_min, r_max].
            lo = (lo + self.u_min).max(self.r_min);
            hi = (hi + self.u_max).min(self.r_max);
            ws.cur.clear();
            for p in &ws.next {
                let (a, b) = (p.lo.max(lo), p.hi.min(hi));
                if a < b || (a == b && lo == hi) {
                    ws.cur.push(Piece { lo: a, hi: b, alpha: p.alpha - yk, beta: p.beta + 1.0 });
                }
            }
            // The minimiser: where the nondecreasing derivative crosses 0 (or a domain end).
            best = hi;
            for p in &ws.cur {
                if p.at(p.hi) >= 0.0 {
                    best = if p.at(p.lo) >= 0.0 { p.lo } else { (-p.alpha / p.beta).clamp(p.lo, p.hi) };
                    break;
                }
            }
            ws.argmin.push(best);
        }
        out[n - 1] = ws.argmin[n - 1];
        for k in (0..n - 1).rev() {
            out[k] = ws.argmin[k].clamp(out[k + 1] - self.u_max, out[k + 1] - self.u_min);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Stream;

    fn poly(r0: f64) -> SpeedPolytope {
        SpeedPolytope { r0, r_min: 0.5, r_max: 2.5, u_min: -0.25, u_max: 0.15 }
    }

    /// Hand cases: a point inside is its own projection; a jump beyond the rate limit is
    /// split evenly between the two speeds it joins (least squares on a line).
    #[test]
    fn hand_cases() {
        let p = poly(1.0);
        let mut ws = ProjectionWorkspace::default();
        let mut out = [0.0; 3];
        p.project(&[1.1, 1.2, 1.1], &mut out, &mut ws);
        for (o, want) in out.iter().zip([1.1, 1.2, 1.1]) {
            assert!((o - want).abs() <= 1e-12, "{out:?}");
        }
        // Far above the top speed and the rate limit: the fastest ramp.
        p.project(&[9.0, 9.0, 9.0], &mut out, &mut ws);
        for (o, want) in out.iter().zip([1.15, 1.3, 1.45]) {
            assert!((o - want).abs() <= 1e-12, "{out:?}");
        }
        // y = (1, 2) from r0 = 1: r_1 = 1 + d, r_2 = r_1 + 0.15; minimise d^2 + (0.85 - d)^2 ->
        // d = 0.425, beyond u_max = 0.15, so r_1 = 1.15 and r_2 = 1.3.
        let mut two = [0.0; 2];
        p.project(&[1.0, 2.0], &mut two, &mut ws);
        assert!((two[0] - 1.15).abs() <= 1e-12 && (two[1] - 1.3).abs() <= 1e-12, "{two:?}");
        // y = (1.2, 1.0) from r0 = 1.0: the first change 0.2 > u_max, so r_1 = 1.15; r_2 = 1.0
        // is then within the limits (-0.15 >= u_min).
        p.project(&[1.2, 1.0], &mut two, &mut ws);
        assert!((two[0] - 1.15).abs() <= 1e-12 && (two[1] - 1.0).abs() <= 1e-12, "{two:?}");
    }

    /// The optimality condition of a projection on random small cases: `<y - x, z - x> <= 0`
    /// for feasible points `z` (drawn at random), so none is nearer to `y`.
    #[test]
    fn satisfies_the_variational_inequality_of_a_projection() {
        let mut rng = Stream::new(5, "projection");
        let mut ws = ProjectionWorkspace::default();
        for case in 0..300 {
            let n = 1 + rng.below(12);
            let p = SpeedPolytope {
                r0: 0.3 + 2.0 * rng.uniform(),
                r_min: 0.3,
                r_max: 2.3,
                u_min: -0.05 - 0.3 * rng.uniform(),
                u_max: if case % 7 == 0 { 0.0 } else { 0.05 + 0.3 * rng.uniform() },
            };
            let y: Vec<f64> = (0..n).map(|_| -0.5 + 3.5 * rng.uniform()).collect();
            let mut x = vec![0.0; n];
            p.project(&y, &mut x, &mut ws);
            assert!(p.contains(&x, 1e-12), "case {case}: {x:?} outside");
            // Feasible points by random changes within the limits.
            let dist = |z: &[f64]| z.iter().zip(&y).map(|(a, b)| (a - b) * (a - b)).sum::<f64>();
            for _ in 0..200 {
                let u: Vec<f64> = (0..n).map(|_| p.u_min + (p.u_max - p.u_min) * rng.uniform()).collect();
                let mut z = vec![0.0; n];
                p.speeds_of(&u, &mut z);
                if !p.contains(&z, 0.0) {
                    continue; // a clamp made a change exceed its limit
                }
                let vi: f64 = y.iter().zip(&x).zip(&z).map(|((yk, xk), zk)| (yk - xk) * (zk - xk)).sum();
                assert!(vi <= 1e-9, "case {case}: <y - x, z - x> = {vi}");
                assert!(dist(&x) <= dist(&z) + 1e-12, "case {case}: a feasible point is nearer");
            }
        }
    }

    /// The queue-based projection against the reference by whole lists of pieces, on random
    /// cases with tight and loose limits (points that start on a bound, zero rate limits).
    #[test]
    fn fast_projection_matches_the_list_reference() {
        let mut rng = Stream::new(9, "projection-fast");
        let mut ws = ProjectionWorkspace::default();
        let mut ws_ref = ProjectionWorkspace::default();
        for case in 0..2000 {
            let n = 1 + rng.below(120);
            let p = SpeedPolytope {
                r0: if case % 5 == 0 { 0.3 } else { 0.3 + 2.0 * rng.uniform() },
                r_min: 0.3,
                r_max: 2.3,
                u_min: if case % 11 == 0 { 0.0 } else { -0.02 - 0.3 * rng.uniform() },
                u_max: if case % 7 == 0 { 0.0 } else { 0.02 + 0.3 * rng.uniform() },
            };
            let spread = [0.1, 1.0, 4.0][case % 3];
            let mut y: Vec<f64> = vec![0.0; n];
            let mut level = 1.3;
            for v in y.iter_mut() {
                level += spread * (rng.uniform() - 0.5) * 0.3;
                *v = level + spread * (rng.uniform() - 0.5);
            }
            let (mut a, mut b) = (vec![0.0; n], vec![0.0; n]);
            p.project(&y, &mut a, &mut ws);
            p.project_by_lists(&y, &mut b, &mut ws_ref);
            assert!(p.contains(&a, 1e-12), "case {case}: outside");
            let err = a.iter().zip(&b).fold(0.0f64, |m, (x, z)| m.max((x - z).abs()));
            assert!(err <= 1e-9, "case {case}: differs by {err}");
        }
    }

    #[test]
    fn speeds_and_changes_are_inverse_inside_the_polytope() {
        let p = poly(1.0);
        let u = [0.1, -0.2, 0.0, 0.15];
        let mut r = [0.0; 4];
        p.speeds_of(&u, &mut r);
        assert_eq!(r, [1.1, 0.9000000000000001, 0.9000000000000001, 1.05]);
        let mut back = [0.0; 4];
        p.changes_of(&r, &mut back);
        for (a, b) in back.iter().zip(u) {
            assert!((a - b).abs() <= 1e-15);
        }
    }
}
