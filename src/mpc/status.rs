//! How a solve ended: the typed [`Status`] every solver returns, and its edge strings.
//!
//! Solvers, the harness and the closed loop pass a [`Status`] around; strings appear only
//! where a status leaves the program (the harness's results CSV, the closed-loop step log,
//! `lcv solve --json`) and where one is read back (the report). The strings live here:
//! [`StatusKind::as_str`] is the status column, [`Status::detail`] the detail column, and
//! `Display` joins them as `kind: detail` (`kind` alone without a detail), which
//! [`Status`]'s `FromStr` reads back. [`StatusKind`] also reads the three strings of
//! results written before the limits were told apart: `budget-reached` and `failed`.

use std::fmt;
use std::str::FromStr;

/// How a solve ended. The plan returned with any status is finite and inside the bounds:
/// the best one the solver had when it stopped (possibly the start).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Status {
    /// The solver's own convergence test passed (first-order test, no further decrease).
    Converged,
    /// The solver stopped because its last iterations together improved the value by less
    /// than its stall tolerance (a zigzag at a kink of `J`), short of its convergence test.
    Stalled,
    /// The iteration budget ran out.
    IterationLimit,
    /// The wall-time budget ran out.
    TimeLimit,
    /// The method broke down numerically (a conic solver that solved no subproblem, an
    /// external solver's error); the reason says how.
    NumericalFailure(String),
    /// The solve was asked something impossible (a start plan of the wrong length, a
    /// target outside the speed limits); the reason names it.
    InvalidInput(String),
    /// The harness rejected the solver's report (a plan outside the bounds, a value that
    /// differs from the true model's score, a bound below the plan's own value).
    Rejected(String),
}

/// The kind of a [`Status`] without its reason: what the status column of a results
/// file holds. Also reads the strings of older results files ([`StatusKind::BudgetReached`],
/// [`StatusKind::Failed`]), which no solve produces any more.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum StatusKind {
    /// [`Status::Converged`].
    Converged,
    /// [`Status::Stalled`].
    Stalled,
    /// [`Status::IterationLimit`].
    IterationLimit,
    /// [`Status::TimeLimit`].
    TimeLimit,
    /// Older results: iterations or time ran out (not told apart).
    BudgetReached,
    /// [`Status::NumericalFailure`].
    NumericalFailure,
    /// [`Status::InvalidInput`].
    InvalidInput,
    /// [`Status::Rejected`].
    Rejected,
    /// Older results: any failure.
    Failed,
}

/// Every kind, for parsing and tests.
pub const STATUS_KINDS: [StatusKind; 9] = [
    StatusKind::Converged,
    StatusKind::Stalled,
    StatusKind::IterationLimit,
    StatusKind::TimeLimit,
    StatusKind::BudgetReached,
    StatusKind::NumericalFailure,
    StatusKind::InvalidInput,
    StatusKind::Rejected,
    StatusKind::Failed,
];

impl StatusKind {
    /// The edge string (the status column of results files).
    pub fn as_str(self) -> &'static str {
        match self {
            StatusKind::Converged => "converged",
            StatusKind::Stalled => "stalled",
            StatusKind::IterationLimit => "iteration-limit",
            StatusKind::TimeLimit => "time-limit",
            StatusKind::BudgetReached => "budget-reached",
            StatusKind::NumericalFailure => "numerical-failure",
            StatusKind::InvalidInput => "invalid-input",
            StatusKind::Rejected => "rejected",
            StatusKind::Failed => "failed",
        }
    }

    /// Whether it is a good finish (converged, stalled or a budget limit) rather than a
    /// failure.
    pub fn is_ok(self) -> bool {
        self.severity() < 3
    }

    /// Order for summarising repetitions by their worst finish: 0 converged, 1 stalled,
    /// 2 a budget limit, 3 a failure.
    pub fn severity(self) -> u8 {
        match self {
            StatusKind::Converged => 0,
            StatusKind::Stalled => 1,
            StatusKind::IterationLimit | StatusKind::TimeLimit | StatusKind::BudgetReached => 2,
            StatusKind::NumericalFailure | StatusKind::InvalidInput | StatusKind::Rejected | StatusKind::Failed => 3,
        }
    }
}

impl fmt::Display for StatusKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for StatusKind {
    type Err = crate::Error;

    fn from_str(s: &str) -> crate::Result<Self> {
        STATUS_KINDS.iter().copied().find(|k| k.as_str() == s).ok_or_else(|| {
            let known: Vec<&str> = STATUS_KINDS.iter().map(|k| k.as_str()).collect();
            crate::Error::invalid("status", format!("`{s}` is not a status; known: {}", known.join(", ")))
        })
    }
}

impl Status {
    /// Whether the status counts as a good finish (converged, stalled, a budget limit).
    pub fn is_ok(&self) -> bool {
        self.kind().is_ok()
    }

    /// Its kind (the status without the reason).
    pub fn kind(&self) -> StatusKind {
        match self {
            Status::Converged => StatusKind::Converged,
            Status::Stalled => StatusKind::Stalled,
            Status::IterationLimit => StatusKind::IterationLimit,
            Status::TimeLimit => StatusKind::TimeLimit,
            Status::NumericalFailure(_) => StatusKind::NumericalFailure,
            Status::InvalidInput(_) => StatusKind::InvalidInput,
            Status::Rejected(_) => StatusKind::Rejected,
        }
    }

    /// The edge string of its kind (`converged`, `time-limit`, ...).
    pub fn as_str(&self) -> &'static str {
        self.kind().as_str()
    }

    /// The reason of a failure on one line (empty for a good finish): the detail column.
    pub fn detail(&self) -> String {
        match self {
            Status::NumericalFailure(why) | Status::InvalidInput(why) | Status::Rejected(why) => why.replace(['\n', '\r'], " "),
            _ => String::new(),
        }
    }
}

impl fmt::Display for Status {
    /// `kind`, or `kind: detail` for a failure with a reason.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let detail = self.detail();
        if detail.is_empty() {
            f.write_str(self.as_str())
        } else {
            write!(f, "{}: {detail}", self.as_str())
        }
    }
}

impl FromStr for Status {
    type Err = crate::Error;

    /// Reads what `Display` writes. The older kinds `budget-reached` and `failed` are not
    /// statuses of this version (see [`StatusKind`]) and are rejected.
    fn from_str(s: &str) -> crate::Result<Self> {
        let (head, detail) = match s.split_once(": ") {
            Some((h, d)) => (h, d.to_string()),
            None => (s, String::new()),
        };
        let bad = |why: &str| crate::Error::invalid("status", format!("`{s}`: {why}"));
        let ok = |st: Status| if detail.is_empty() { Ok(st) } else { Err(bad("a good finish has no detail")) };
        match head.parse::<StatusKind>()? {
            StatusKind::Converged => ok(Status::Converged),
            StatusKind::Stalled => ok(Status::Stalled),
            StatusKind::IterationLimit => ok(Status::IterationLimit),
            StatusKind::TimeLimit => ok(Status::TimeLimit),
            StatusKind::NumericalFailure => Ok(Status::NumericalFailure(detail)),
            StatusKind::InvalidInput => Ok(Status::InvalidInput(detail)),
            StatusKind::Rejected => Ok(Status::Rejected(detail)),
            StatusKind::BudgetReached | StatusKind::Failed => Err(bad("a status of older results files, read only as a kind")),
        }
    }
}

impl serde::Serialize for Status {
    /// As its `Display` string.
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}
