//! `external`: a solver written in any language, run as a command that speaks the
//! `lcv-external/1` protocol over its standard streams (documented in
//! `benchmarks/README.md`, "External solvers").
//!
//! Per solve the command is started afresh; it reads one JSON document on stdin,
//! `{"protocol": "lcv-external/1", "instance": <lcv-instance/1>, "start": [u_0, ...],
//! "budget": {"max_iterations": N, "time_limit_s": t}}`, and writes one JSON object on
//! stdout, `{"plan": [u_0, ...]}` with optional `"bound"` ($, an upper bound on the
//! optimum), `"iterations"`, `"status"` (a status string such as `converged` or
//! `time-limit`) and `"solve_time_s"` (its own solve time, s). The plan is scored on the
//! true model here, whatever the command says its value is. A command that cannot be
//! started, exits non-zero, outlives its timeout, writes something that is not such an
//! object, or returns a plan of the wrong length, not finite or outside the bounds, gives
//! the start plan with a `numerical-failure` status naming the reason (a failed row in the
//! harness).
//!
//! The solve time is the wall time from process start to exit (`time = "process"`, the
//! default), or the time the command reports (`time = "reported"`): the harness's results
//! show the settings, so a table says which.

use std::io::{Read, Write};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde::Deserialize;

use super::Settings;
use crate::error::{Error, Result};
use crate::mpc::{Budget, Problem, SolveReport, Solver, Status, StatusKind};

/// Version tag of the protocol.
pub const EXTERNAL_PROTOCOL: &str = "lcv-external/1";

/// Largest reply read from a command (bytes): a plan of a million numbers fits.
pub const MAX_REPLY_BYTES: u64 = 64 << 20;

/// Largest `timeout_s` (s): a day.
pub const MAX_TIMEOUT_S: f64 = 86_400.0;

/// Which time a solve reports.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum TimeSource {
    /// Wall time from process start to exit (includes starting the interpreter).
    #[default]
    Process,
    /// The `solve_time_s` the command reports (required in every reply).
    Reported,
}

/// Settings of `external`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ExternalSettings {
    /// The program and its arguments (`["python3", "benchmarks/peers/ipopt.py"]`);
    /// relative paths resolve against the working directory.
    pub command: Vec<String>,
    /// Kill the command after this long (s); default the solve's time budget plus 10 s
    /// for the process to start.
    #[serde(default)]
    pub timeout_s: Option<f64>,
    /// Which time the report gives.
    #[serde(default)]
    pub time: TimeSource,
}

impl ExternalSettings {
    /// Checks every setting; errors name `solver.external.FIELD`.
    pub fn validate(&self) -> Result<()> {
        if self.command.first().is_none_or(|p| p.is_empty()) {
            return Err(Error::invalid("solver.external.command", "name the program to run, e.g. [\"python3\", \"peer.py\"]"));
        }
        if let Some(t) = self.timeout_s {
            super::check::open("external", "timeout_s", t, 0.0, MAX_TIMEOUT_S + f64::EPSILON)?;
        }
        Ok(())
    }
}

/// The external solver.
#[derive(Clone, Debug)]
pub struct External {
    settings: ExternalSettings,
}

/// What a command writes on stdout.
#[derive(Debug, Deserialize)]
struct Reply {
    plan: Vec<f64>,
    #[serde(default)]
    bound: Option<f64>,
    #[serde(default)]
    iterations: Option<usize>,
    #[serde(default)]
    status: Option<String>,
    #[serde(default)]
    solve_time_s: Option<f64>,
}

/// The outcome of running the command once.
struct Run {
    stdout: Vec<u8>,
    stderr: Vec<u8>,
    wall: Duration,
}

impl External {
    /// From settings (`command` required).
    pub fn from_settings(settings: &Settings) -> Result<Self> {
        if settings.is_empty() {
            return Err(Error::invalid("solver.external.command", "`external` needs settings: {\"command\": [\"program\", \"arg\", ...]}"));
        }
        let s: ExternalSettings = super::parse_settings("external", settings)?;
        s.validate()?;
        Ok(External { settings: s })
    }

    fn timeout(&self, budget: &Budget) -> Duration {
        match self.settings.timeout_s {
            Some(t) => Duration::from_secs_f64(t),
            None => budget.max_time.saturating_add(Duration::from_secs(10)),
        }
    }

    /// Runs the command on `input`, killing it at `timeout`.
    fn run(&self, input: Vec<u8>, timeout: Duration) -> std::result::Result<Run, String> {
        let t0 = Instant::now();
        let mut child = Command::new(&self.settings.command[0])
            .args(&self.settings.command[1..])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| format!("cannot start `{}`: {e}", self.settings.command[0]))?;
        let mut stdin = child.stdin.take().ok_or("no stdin")?;
        let mut stdout = child.stdout.take().ok_or("no stdout")?;
        let mut stderr = child.stderr.take().ok_or("no stderr")?;
        // Separate threads write and read, so neither side blocks on a full pipe.
        let writer = std::thread::spawn(move || {
            let _ = stdin.write_all(&input);
        });
        let out = std::thread::spawn(move || {
            let mut v = Vec::new();
            let _ = (&mut stdout).take(MAX_REPLY_BYTES + 1).read_to_end(&mut v);
            v
        });
        let err = std::thread::spawn(move || {
            let mut v = Vec::new();
            let _ = (&mut stderr).take(1 << 20).read_to_end(&mut v);
            v
        });
        let status = loop {
            match child.try_wait() {
                Ok(Some(s)) => break s,
                Ok(None) if t0.elapsed() >= timeout => {
                    let _ = child.kill();
                    let _ = child.wait();
                    return Err(format!("timed out after {:.3} s (timeout_s)", timeout.as_secs_f64()));
                }
                Ok(None) => std::thread::sleep(Duration::from_micros(200)),
                Err(e) => return Err(format!("waiting for the command: {e}")),
            }
        };
        let wall = t0.elapsed();
        let _ = writer.join();
        let stdout = out.join().unwrap_or_default();
        let stderr = err.join().unwrap_or_default();
        if !status.success() {
            return Err(format!("exited with {status}: {}", tail(&stderr)));
        }
        if stdout.len() as u64 > MAX_REPLY_BYTES {
            return Err(format!("a reply longer than {MAX_REPLY_BYTES} bytes"));
        }
        Ok(Run { stdout, stderr, wall })
    }

    /// Checks a reply against the problem; the reason names what is wrong.
    fn check(&self, problem: &Problem, reply: &Reply) -> std::result::Result<(), String> {
        let t = problem.n_vars();
        if reply.plan.len() != t {
            return Err(format!("a plan of {} entries for a horizon of {t}", reply.plan.len()));
        }
        let (lo, hi) = (problem.lower(), problem.upper());
        let tol = 1e-9 * (1.0 + lo.abs().max(hi.abs()));
        if let Some((k, v)) = reply.plan.iter().enumerate().find(|(_, v)| !(v.is_finite() && **v >= lo - tol && **v <= hi + tol)) {
            return Err(format!("plan[{k}] = {v} is outside [{lo}, {hi}]"));
        }
        if let Some(b) = reply.bound {
            if !b.is_finite() {
                return Err(format!("a bound of {b}"));
            }
        }
        if self.settings.time == TimeSource::Reported && !reply.solve_time_s.is_some_and(|s| s.is_finite() && s >= 0.0) {
            return Err("time = \"reported\" but the reply has no finite solve_time_s >= 0".into());
        }
        Ok(())
    }
}

/// The last 300 characters of a command's stderr, on one line.
fn tail(stderr: &[u8]) -> String {
    let s = String::from_utf8_lossy(stderr);
    let s = s.trim();
    let start = s.char_indices().rev().nth(299).map_or(0, |(i, _)| i);
    let t = s[start..].replace('\n', " | ");
    if t.is_empty() {
        "(no message on stderr)".into()
    } else {
        t
    }
}

impl Solver for External {
    fn name(&self) -> &str {
        "external"
    }

    fn solve(&mut self, problem: &Problem, start: &[f64], budget: &Budget) -> SolveReport {
        let t0 = Instant::now();
        if let Some(refused) = SolveReport::wrong_start(problem, start, t0.elapsed()) {
            return refused;
        }
        let mut ws = problem.workspace();
        let fail = |why: String, ws: &mut crate::model::Workspace| {
            SolveReport::scored(problem, start.to_vec(), Status::NumericalFailure(format!("external: {why}")), t0.elapsed(), ws)
        };
        let doc = serde_json::json!({
            "protocol": EXTERNAL_PROTOCOL,
            "instance": problem.instance,
            "start": start,
            "budget": {"max_iterations": budget.max_iterations, "time_limit_s": budget.max_time.as_secs_f64()},
        });
        let input = serde_json::to_vec(&doc).expect("an instance serialises");
        let run = match self.run(input, self.timeout(budget)) {
            Ok(r) => r,
            Err(why) => return fail(why, &mut ws),
        };
        let reply: Reply = match serde_json::from_slice(&run.stdout) {
            Ok(r) => r,
            Err(e) => {
                let said = String::from_utf8_lossy(&run.stdout[..run.stdout.len().min(200)]).into_owned();
                return fail(
                    format!("the reply is not {{\"plan\": [...]}}: {e} (stdout began `{said}`; stderr: {})", tail(&run.stderr)),
                    &mut ws,
                );
            }
        };
        if let Err(why) = self.check(problem, &reply) {
            return fail(why, &mut ws);
        }
        let status = match reply.status.as_deref() {
            None => Status::Converged,
            Some(s) => match s.parse::<StatusKind>() {
                Ok(StatusKind::Converged) => Status::Converged,
                Ok(StatusKind::Stalled) => Status::Stalled,
                Ok(StatusKind::IterationLimit) => Status::IterationLimit,
                Ok(StatusKind::TimeLimit) => Status::TimeLimit,
                Ok(other) => Status::NumericalFailure(format!("external: the command reported `{}`", other.as_str())),
                Err(_) => return fail(format!("an unknown status `{s}`"), &mut ws),
            },
        };
        let wall = match self.settings.time {
            TimeSource::Process => run.wall,
            TimeSource::Reported => Duration::from_secs_f64(reply.solve_time_s.unwrap_or(0.0)),
        };
        let mut rep = SolveReport::scored(problem, reply.plan, status, wall, &mut ws);
        rep.iterations = reply.iterations.unwrap_or(0);
        rep.bound = reply.bound;
        rep
    }
}
