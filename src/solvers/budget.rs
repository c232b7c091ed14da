//! The budget of one solve, owned in one place: every solver's loop asks a [`Meter`]
//! whether it may run another iteration ([`Meter::next_iteration`]) and, inside longer
//! steps (a line search's trials, a subproblem retry, a grid of candidates), whether time
//! is up ([`Meter::check_time`]); nested solves and external solvers get the time left
//! ([`Meter::time_left`], [`Meter::remaining`]). A [`Limit`] turns into the
//! [`Status`] the solve returns, with the best plan found so far.
//!
//! The meter reads time from a [`Clock`]: the wall clock in solvers ([`Meter::start`]),
//! any closure returning the elapsed time in tests ([`Meter::with_clock`]), so the deadline
//! logic is tested without timing anything.
//!
//! [`StallTest`] is the stall detection of the quasi-Newton solvers: stop when the last
//! `window` iterations together improved the objective by less than a tolerance.
//!
//! ```
//! use std::cell::Cell;
//! use std::time::Duration;
//! use lcv::mpc::{Budget, Status};
//! use lcv::solvers::budget::{Limit, Meter};
//!
//! let now = Cell::new(Duration::ZERO);
//! let budget = Budget { max_iterations: 10, max_time: Duration::from_millis(5) };
//! let mut meter = Meter::with_clock(&budget, || now.get());
//! assert_eq!(meter.next_iteration(), Ok(()));
//! now.set(Duration::from_millis(5));
//! assert_eq!(meter.next_iteration(), Err(Limit::Time));
//! assert_eq!(Status::from(Limit::Time), Status::TimeLimit);
//! ```

use std::time::{Duration, Instant};

use crate::mpc::{Budget, Status};

/// Where a [`Meter`] reads the time elapsed since its solve started.
pub trait Clock {
    /// Time since the solve started.
    fn elapsed(&self) -> Duration;
}

/// The wall clock, started when made.
#[derive(Clone, Copy, Debug)]
pub struct WallClock(Instant);

impl WallClock {
    /// A clock that starts now.
    pub fn start() -> Self {
        WallClock(Instant::now())
    }
}

impl Clock for WallClock {
    fn elapsed(&self) -> Duration {
        self.0.elapsed()
    }
}

impl<F: Fn() -> Duration> Clock for F {
    fn elapsed(&self) -> Duration {
        self()
    }
}

/// Which part of a budget ran out.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Limit {
    /// `max_iterations` iterations were run.
    Iterations,
    /// `max_time` has passed.
    Time,
}

impl From<Limit> for Status {
    fn from(l: Limit) -> Status {
        match l {
            Limit::Iterations => Status::IterationLimit,
            Limit::Time => Status::TimeLimit,
        }
    }
}

/// The status of a solve that ended `converged`, on the budget limit `stop`, or on neither
/// (a stall test or a line search without gain: [`Status::Stalled`]).
pub fn stop_status(converged: bool, stop: Option<Limit>) -> Status {
    match (converged, stop) {
        (true, _) => Status::Converged,
        (false, Some(limit)) => limit.into(),
        (false, None) => Status::Stalled,
    }
}

/// The running account of one solve's [`Budget`]: iterations counted, time read from a
/// [`Clock`].
#[derive(Clone, Debug)]
pub struct Meter<C: Clock = WallClock> {
    budget: Budget,
    clock: C,
    iterations: usize,
}

impl Meter<WallClock> {
    /// A meter for `budget` on the wall clock, started now.
    pub fn start(budget: &Budget) -> Self {
        Meter::with_clock(budget, WallClock::start())
    }
}

impl<C: Clock> Meter<C> {
    /// A meter for `budget` reading the time from `clock`.
    pub fn with_clock(budget: &Budget, clock: C) -> Self {
        Meter { budget: *budget, clock, iterations: 0 }
    }

    /// The budget metered.
    pub fn budget(&self) -> &Budget {
        &self.budget
    }

    /// Time since the solve started.
    pub fn elapsed(&self) -> Duration {
        self.clock.elapsed()
    }

    /// Time left before the deadline (zero once it has passed).
    pub fn time_left(&self) -> Duration {
        self.budget.max_time.saturating_sub(self.elapsed())
    }

    /// Whether the deadline has passed (a zero `max_time` has always passed).
    pub fn out_of_time(&self) -> bool {
        self.elapsed() >= self.budget.max_time
    }

    /// `Err(Limit::Time)` once the deadline has passed: the check inside a long step.
    pub fn check_time(&self) -> Result<(), Limit> {
        if self.out_of_time() {
            Err(Limit::Time)
        } else {
            Ok(())
        }
    }

    /// Iterations counted so far.
    pub fn iterations(&self) -> usize {
        self.iterations
    }

    /// Iterations the budget still allows.
    pub fn iterations_left(&self) -> usize {
        self.budget.max_iterations.saturating_sub(self.iterations)
    }

    /// Starts another iteration when the budget allows one and counts it; otherwise the
    /// limit that stops the solve (iterations are checked first: no clock read then).
    pub fn next_iteration(&mut self) -> Result<(), Limit> {
        self.next_iteration_allowed()?;
        self.iterations += 1;
        Ok(())
    }

    /// Whether the budget allows another iteration (the checks of
    /// [`Self::next_iteration`], without counting one).
    pub fn next_iteration_allowed(&self) -> Result<(), Limit> {
        if self.iterations >= self.budget.max_iterations {
            return Err(Limit::Iterations);
        }
        self.check_time()
    }

    /// The budget of a nested solve: the time left and `max_iterations` iterations.
    pub fn remaining(&self, max_iterations: usize) -> Budget {
        Budget { max_iterations, max_time: self.time_left() }
    }
}

/// Stall detection: the last `window` iterations together improved `f` (minimised) by
/// less than `tol * max(1, |f|)`. A `window` of 0 turns it off.
#[derive(Clone, Debug, Default)]
pub struct StallTest {
    window: usize,
    tol: f64,
    /// `f` after each of the last iterations, a ring of `window` values.
    ring: Vec<f64>,
}

impl StallTest {
    /// A test over `window` iterations at relative tolerance `tol` (allocates the ring).
    pub fn new(window: usize, tol: f64) -> Self {
        StallTest { window, tol, ring: vec![f64::INFINITY; window] }
    }

    /// Starts over (a new local solve), keeping the ring's memory.
    pub fn reset(&mut self, window: usize, tol: f64) {
        self.window = window;
        self.tol = tol;
        self.ring.clear();
        self.ring.resize(window, f64::INFINITY);
    }

    /// Records `f` after iteration `it` (1-based, counted since the last reset); true when
    /// the solve has stalled: `it > window` and `f` is less than the tolerance below its
    /// value `window` iterations ago.
    pub fn stalled(&mut self, it: usize, f: f64) -> bool {
        let w = self.window;
        if w == 0 {
            return false;
        }
        let slot = it % w;
        if it > w && self.ring[slot] - f <= self.tol * f.abs().max(1.0) {
            return true;
        }
        self.ring[slot] = f;
        false
    }
}
