//! The `lcv serve` protocol, version [`PROTOCOL_VERSION`] (reference for client writers:
//! `PROTOCOL.md`): one [`MpcController`] held by a
//! long-running process, driven by JSON Lines (one JSON object per line, UTF-8, at most
//! [`MAX_MESSAGE_BYTES`] bytes). Every message gets exactly one reply line, in order; a
//! malformed message gets an `error` reply and the session goes on.
//!
//! Messages (`type` names the kind):
//!
//! - `{"type":"init","protocol":1,"formulation":"paper-3mat","solver":"lbfgs-adjoint",
//!   "settings":{},"deadline_ms":50,"observer":"camera"}`: (re)starts the controller;
//!   `formulation` is a built-in name or a path, `solver` (default: the formulation's),
//!   `settings` (solver settings), `deadline_ms` (per-step deadline, default none) and
//!   `observer` (`camera`, default, or `truth`) are optional. Reply `ready` with the
//!   horizon (steps) and the step length (s).
//! - `{"type":"speed","speed_m_s":0.31}`: the drive's measured belt speed (m/s), used by
//!   the next frames. Reply `ok`.
//! - `{"type":"frame","time_s":12.0,"frame":{...},"speed_m_s":0.31}`: one control step.
//!   `frame` is a frame of the JSON Lines detection log of `formulations/PERCEPTION.md`
//!   (`frame`, `time_s`, `coords`, `detections`); or `coco`, the COCO detection-result
//!   records of the frame's image (`[{"image_id","category_id","bbox","score"}, ...]`,
//!   pixel boxes `[x, y, w, h]`, `category_id` the detector class); or `yolo`, the text of
//!   the frame's YOLO label file (lines `class cx cy w h [score]` normalised by the image
//!   size of the formulation's camera); or `measurement`, a measurement vector
//!   (`n * lambda`, units); none of them: the frame was lost. Malformed records or lines
//!   are skipped and counted in the reply's `malformed`. `speed_m_s` (optional) is the
//!   measured speed, else the last `speed` message's (none yet: the controller falls back,
//!   `bad-speed`). Reply `command`: the step number, the speed for the next step (m/s),
//!   the change (m/s), the solve's status (`none` without a solve), the fallback used
//!   (`reason->action`, or null), a plan summary (its length and the lowest, highest and
//!   final planned speeds, m/s) and the timings (ms).
//! - `{"type":"shutdown"}`: reply `bye` with the steps taken; the server exits.
//!
//! Over TCP with a shared token (`lcv serve --token-file`), a connection must open with
//! `{"type":"auth","token":"..."}` (reply `ok`; otherwise `error` and the connection
//! closes).
//!
//! Replies carry `"type"`: `ready`, `ok`, `command`, `error` (with `error`, the reason
//! naming the field) or `bye`.

use std::io::{self, BufRead};

use serde::{Deserialize, Serialize};

use super::controller::{Controller, LineReport, Measurement};
use super::mpc_controller::MpcController;
use super::observer::ObserverKind;
use super::settings::ControllerSettings;
use crate::formulation::Formulation;
use crate::model::Model;
use crate::perception::formats::{coco_frame, parse_yolo};
use crate::perception::{Calibration, Frame, Rejections};
use crate::solvers::Settings;

/// The protocol version a server speaks; `init` must name it.
pub const PROTOCOL_VERSION: u32 = 1;

/// The longest message a server reads (bytes, newline excluded): longer lines get an
/// `error` reply and are skipped without being held in memory.
pub const MAX_MESSAGE_BYTES: usize = 1 << 20;

/// Largest formulation file `init` reads (bytes): a formulation is a short TOML file, and a
/// client must not make the server read a huge file (or a device such as `/dev/zero`) whole.
pub use crate::io::MAX_FORMULATION_BYTES;

/// The `init` message's fields.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Init {
    /// Protocol version; must be [`PROTOCOL_VERSION`].
    pub protocol: u32,
    /// Built-in formulation name or path of a formulation file (a regular file of at most
    /// [`MAX_FORMULATION_BYTES`]).
    pub formulation: String,
    /// Solver name; default the formulation's (or the crate's default solver).
    #[serde(default)]
    pub solver: Option<String>,
    /// Solver settings (JSON object).
    #[serde(default)]
    pub settings: Option<Settings>,
    /// Per-step wall-time deadline (ms); default none.
    #[serde(default)]
    pub deadline_ms: Option<f64>,
    /// The estimator: `camera` (default) or `truth`.
    #[serde(default)]
    pub observer: Option<ObserverKind>,
}

/// One message from the client.
#[derive(Clone, Debug, Deserialize)]
#[serde(tag = "type", rename_all = "lowercase")]
pub enum Request {
    /// (Re)start the controller.
    Init(Init),
    /// The measured belt speed (m/s).
    Speed {
        /// Belt speed (m/s).
        speed_m_s: f64,
    },
    /// One control step.
    Frame {
        /// Time of the step (s since the start of the run).
        time_s: f64,
        /// The camera frame, if one arrived (JSON Lines form).
        #[serde(default)]
        frame: Option<Frame>,
        /// The camera frame as the COCO detection-result records of its image.
        #[serde(default)]
        coco: Option<Vec<serde_json::Value>>,
        /// The camera frame as the text of its YOLO label file.
        #[serde(default)]
        yolo: Option<String>,
        /// A measurement vector instead of a frame (`n * lambda`, units).
        #[serde(default)]
        measurement: Option<Vec<f64>>,
        /// The measured belt speed (m/s), if it comes with the frame.
        #[serde(default)]
        speed_m_s: Option<f64>,
    },
    /// End the session.
    Shutdown,
}

/// The plan of a command, summarised in speeds.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PlanSummary {
    /// Steps planned.
    pub len: usize,
    /// Lowest planned speed (m/s).
    pub min_speed_m_s: f64,
    /// Highest planned speed (m/s).
    pub max_speed_m_s: f64,
    /// Speed at the plan's end (m/s).
    pub end_speed_m_s: f64,
}

/// Wall times of a step (ms).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TimingMs {
    /// The estimator's update (ms).
    pub estimate: f64,
    /// The solve (ms).
    pub solve: f64,
    /// The whole control step (ms).
    pub step: f64,
}

/// One reply line.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "type", rename_all = "lowercase")]
pub enum Reply {
    /// The controller is ready.
    Ready {
        /// Protocol version.
        protocol: u32,
        /// Formulation name.
        formulation: String,
        /// Solver name.
        solver: String,
        /// Horizon (steps).
        horizon: usize,
        /// Step length (s).
        step_s: f64,
    },
    /// A message was taken and needs no other answer.
    Ok,
    /// The command of one control step.
    Command {
        /// Control steps taken before this one.
        step: u64,
        /// Speed for the next step (m/s).
        speed_m_s: f64,
        /// Change from the measured speed (m/s).
        speed_change_m_s: f64,
        /// The solve's status (`none` without a solve).
        status: String,
        /// The fallback used, `reason->action`, or null.
        fallback: Option<String>,
        /// The plan, summarised.
        plan: PlanSummary,
        /// Records or lines of the frame that could not be read and were skipped.
        malformed: usize,
        /// Wall times (ms).
        timing_ms: TimingMs,
    },
    /// The message was not understood or not allowed; the session goes on.
    Error {
        /// Why, naming the field.
        error: String,
    },
    /// The session ended.
    Bye {
        /// Control steps taken.
        steps: u64,
    },
}

fn error(e: impl std::fmt::Display) -> Reply {
    Reply::Error { error: e.to_string() }
}

/// A server session: at most one controller, fed one message at a time.
#[derive(Default)]
pub struct Session {
    ctrl: Option<(MpcController, Model, Calibration)>,
    speed_m_s: Option<f64>,
    steps: u64,
    done: bool,
}

impl Session {
    /// A session without a controller (the first message must be `init`).
    pub fn new() -> Self {
        Session::default()
    }

    /// Whether the client asked to end the session.
    pub fn is_done(&self) -> bool {
        self.done
    }

    /// The reply to one message line (without its newline).
    pub fn handle(&mut self, line: &str) -> Reply {
        match serde_json::from_str::<Request>(line) {
            Err(e) => error(format_args!("message: {e}")),
            Ok(req) => self.handle_request(req),
        }
    }

    /// The reply to one parsed message.
    pub fn handle_request(&mut self, req: Request) -> Reply {
        match req {
            Request::Init(init) => match self.init(init) {
                Ok(r) => r,
                Err(e) => error(e),
            },
            Request::Speed { speed_m_s } => {
                if !speed_m_s.is_finite() {
                    return error("speed_m_s: not a finite speed");
                }
                self.speed_m_s = Some(speed_m_s);
                Reply::Ok
            }
            Request::Frame { time_s, frame, coco, yolo, measurement, speed_m_s } => {
                let Some((ctrl, model, calib)) = self.ctrl.as_mut() else { return error("type: `init` must come first") };
                let given = [frame.is_some(), coco.is_some(), yolo.is_some(), measurement.is_some()];
                if given.iter().filter(|g| **g).count() > 1 {
                    return error("frame, coco, yolo, measurement: give one of them, not several");
                }
                if let Some(v) = speed_m_s {
                    self.speed_m_s = Some(v);
                }
                let mut rej = Rejections::default();
                let frame = match (frame, coco, yolo) {
                    (Some(fr), _, _) => Some(fr),
                    (None, Some(records), _) => Some(coco_frame(&records, self.steps, time_s, &mut rej)),
                    (None, None, Some(text)) => Some(parse_yolo(&text, "yolo", self.steps, time_s, calib, &mut rej)),
                    (None, None, None) => None,
                };
                let measurement = match (&frame, &measurement) {
                    (Some(fr), _) => Measurement::Frame(fr),
                    (None, Some(z)) => Measurement::Vector(z),
                    (None, None) => Measurement::Missing,
                };
                let r = self.speed_m_s.map_or(f64::NAN, |v| model.r_from_speed(v));
                let cmd = ctrl.step(&LineReport { time_s, speed: r, measurement });
                let step = self.steps;
                self.steps += 1;
                Reply::Command {
                    step,
                    speed_m_s: cmd.speed_m_s,
                    speed_change_m_s: model.speed_from_r(cmd.speed_change),
                    status: cmd.status.as_ref().map_or_else(|| "none".to_string(), |s| s.to_string()),
                    fallback: cmd.fallback.map(|u| u.to_string()),
                    plan: summary(model, cmd.speed, &cmd.plan),
                    malformed: rej.malformed,
                    timing_ms: TimingMs {
                        estimate: cmd.timings.estimate_s * 1e3,
                        solve: cmd.timings.solve_s * 1e3,
                        step: cmd.timings.step_s * 1e3,
                    },
                }
            }
            Request::Shutdown => {
                self.done = true;
                Reply::Bye { steps: self.steps }
            }
        }
    }

    fn init(&mut self, init: Init) -> crate::Result<Reply> {
        if init.protocol != PROTOCOL_VERSION {
            return Err(crate::Error::invalid("protocol", format!("{}: this server speaks version {PROTOCOL_VERSION}", init.protocol)));
        }
        let path = std::path::Path::new(&init.formulation);
        if path.exists() {
            // Formulation::load checks it too; here the error names the message's field.
            crate::io::check_input_file(path, MAX_FORMULATION_BYTES).map_err(|e| crate::Error::invalid("formulation", e.to_string()))?;
        }
        let f = Formulation::load(&init.formulation)?;
        let solver = init.solver.or_else(|| f.mpc.solver.clone()).unwrap_or_else(|| crate::solvers::DEFAULT_SOLVER.to_string());
        let deadline = match init.deadline_ms {
            None => None,
            Some(ms) if ms.is_finite() && ms > 0.0 && ms <= 3.6e6 => Some(std::time::Duration::from_secs_f64(ms / 1e3)),
            Some(ms) => return Err(crate::Error::invalid("deadline_ms", format!("{ms}: expected a time in (0, 3600000] ms"))),
        };
        let settings = ControllerSettings { observer: init.observer.unwrap_or(ObserverKind::Camera), deadline, ..Default::default() };
        let ctrl = MpcController::from_name(&f, &solver, &init.settings.unwrap_or_default(), &settings)?;
        let model = f.model();
        self.ctrl = Some((ctrl, model, Calibration::from_formulation(&f)));
        self.speed_m_s = None;
        self.steps = 0;
        Ok(Reply::Ready { protocol: PROTOCOL_VERSION, formulation: f.name.clone(), solver, horizon: f.horizon(), step_s: f.belt.step_s })
    }
}

/// The speeds a plan of changes `plan` reaches from speed `r` (control volumes per step).
fn summary(model: &Model, r: f64, plan: &[f64]) -> PlanSummary {
    let b = &model.belt;
    let (mut lo, mut hi, mut now) = (r, r, r);
    for u in plan.iter().skip(1) {
        now = b.next_speed(now, *u);
        lo = lo.min(now);
        hi = hi.max(now);
    }
    PlanSummary {
        len: plan.len(),
        min_speed_m_s: model.speed_from_r(lo),
        max_speed_m_s: model.speed_from_r(hi),
        end_speed_m_s: model.speed_from_r(now),
    }
}

/// What [`read_message`] read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Read {
    /// A line of this many bytes is in the buffer (newline removed).
    Line(usize),
    /// A line longer than the limit was skipped to its end.
    TooLong,
    /// The input ended (a partial last line is returned as a line first).
    End,
}

/// Reads one line of at most `limit` bytes into `buf` (cleared first): a longer line is
/// consumed to its newline without being stored ([`Read::TooLong`]), so that no message
/// makes the reader hold more than `limit` bytes.
pub fn read_message<R: BufRead>(input: &mut R, buf: &mut Vec<u8>, limit: usize) -> io::Result<Read> {
    buf.clear();
    let mut too_long = false;
    let mut any = false;
    loop {
        let chunk = match input.fill_buf() {
            Ok(c) => c,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e),
        };
        if chunk.is_empty() {
            return Ok(if too_long {
                Read::TooLong
            } else if any {
                Read::Line(buf.len())
            } else {
                Read::End
            });
        }
        any = true;
        let (take, newline) = match chunk.iter().position(|b| *b == b'\n') {
            Some(i) => (i, true),
            None => (chunk.len(), false),
        };
        if !too_long {
            if buf.len() + take > limit {
                too_long = true;
                buf.clear();
            } else {
                buf.extend_from_slice(&chunk[..take]);
            }
        }
        input.consume(take + usize::from(newline));
        if newline {
            if buf.last() == Some(&b'\r') {
                buf.pop();
            }
            return Ok(if too_long { Read::TooLong } else { Read::Line(buf.len()) });
        }
    }
}
