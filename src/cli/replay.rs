//! `lcv replay`: a client of `lcv serve --listen` that replays a recorded detection log
//! against the server, one `frame` message per frame, paced at `--rate` times real time
//! (0: as fast as the server answers), and reports the replies' latency percentiles and
//! the messages lost. The speed sent with each frame is the one the log carries, else the
//! server's last commanded speed: the replay closes the loop on the server's commands.

use std::io::{BufRead, BufReader, Write};
use std::net::TcpStream;
use std::time::{Duration, Instant};

use super::common::load_formulation;
use crate::error::{Error, Result};
use crate::formulation::show;
use crate::perception::formats::{coco_records, guess_format, read_log, yolo_text, Format};
use crate::perception::Calibration;
use crate::stats::{median, quantile};

/// Arguments of `lcv replay`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Address of the server (`127.0.0.1:PORT`).
    #[arg(long)]
    pub connect: String,
    /// The detection log (JSON Lines, COCO results with its frame-time map, YOLO directory).
    #[arg(long)]
    pub detections: String,
    /// Log format; default from the path.
    #[arg(long)]
    pub format: Option<Format>,
    /// How each frame travels to the server: `jsonl` (the `frame` field), `coco` (the
    /// `coco` records of its image) or `yolo` (the `yolo` label text); the last two need
    /// pixel boxes.
    #[arg(long, default_value = "jsonl")]
    pub send_as: Format,
    /// Formulation (built-in name or path, as the server can load it); default `paper-3mat`.
    #[arg(long)]
    pub formulation: Option<String>,
    /// Solver the server's controller uses; default the formulation's.
    #[arg(long)]
    pub solver: Option<String>,
    /// Pace: this many times real time (frame time stamps); 0 sends each frame once the
    /// last is answered.
    #[arg(long, default_value_t = 0.0)]
    pub rate: f64,
    /// Shared token, if the server asks for one (a file holding it).
    #[arg(long)]
    pub token_file: Option<String>,
    /// End the server after the replay.
    #[arg(long)]
    pub shutdown: bool,
}

/// Replays the log and prints the latency summary.
pub fn run(a: Args) -> Result<()> {
    if !(a.rate.is_finite() && a.rate >= 0.0) {
        return Err(Error::invalid("--rate", format!("{}: expected a factor >= 0", a.rate)));
    }
    let f = load_formulation(&a.formulation)?;
    let format = match a.format {
        Some(fm) => fm,
        None => guess_format(&a.detections)
            .ok_or_else(|| Error::invalid("--format", "cannot tell the log's format from its path: give --format"))?,
    };
    let (frames, rej) = read_log(&a.detections, format, None, &Calibration::from_formulation(&f), f.belt.step_s)?;
    let calib = Calibration::from_formulation(&f);
    if a.send_as != Format::Jsonl {
        if let Some(fr) = frames.iter().find(|fr| fr.coords != crate::perception::Coords::Pixel) {
            return Err(Error::invalid(
                "--send-as",
                format!("frame {} has belt-metre boxes: COCO and YOLO carry pixel boxes; use jsonl", fr.frame),
            ));
        }
    }
    if frames.is_empty() {
        return Err(Error::invalid("--detections", format!("`{}` holds no usable frame ({})", a.detections, rej.summary())));
    }
    if a.rate > 0.0 {
        let first = frames[0].time_s;
        let span = frames.iter().map(|fr| fr.time_s - first).fold(0.0, f64::max);
        if Duration::try_from_secs_f64(span / a.rate).is_err() {
            return Err(Error::invalid(
                "--rate",
                format!(
                    "{}: the log spans {} s, which at this rate is beyond any wait; give a larger --rate or 0",
                    show(a.rate),
                    show(span)
                ),
            ));
        }
    }
    let stream = TcpStream::connect(&a.connect).map_err(|e| Error::invalid("--connect", format!("`{}`: {e}", a.connect)))?;
    let fail = |e: std::io::Error| Error::Failed(format!("lcv replay: {e}"));
    stream.set_read_timeout(Some(Duration::from_secs(60))).map_err(fail)?;
    stream.set_nodelay(true).map_err(fail)?;
    let mut out = stream.try_clone().map_err(fail)?;
    let mut input = BufReader::new(stream);
    let mut ask = |msg: &serde_json::Value| -> Result<serde_json::Value> {
        let mut text = msg.to_string();
        text.push('\n');
        out.write_all(text.as_bytes()).and_then(|_| out.flush()).map_err(fail)?;
        let mut line = String::new();
        if input.read_line(&mut line).map_err(fail)? == 0 {
            return Err(Error::Failed("lcv replay: the server closed the connection".into()));
        }
        serde_json::from_str(&line).map_err(|e| Error::Failed(format!("lcv replay: reply `{}`: {e}", line.trim())))
    };
    let expect = |v: &serde_json::Value, kind: &str| -> Result<()> {
        match v["type"].as_str() {
            Some(k) if k == kind => Ok(()),
            _ => Err(Error::Failed(format!("lcv replay: expected `{kind}`, the server replied {v}"))),
        }
    };
    if let Some(p) = &a.token_file {
        let token =
            crate::io::read_text_limited(p, super::serve::TOKEN_FILE_BYTES).map_err(|e| Error::invalid("--token-file", e.to_string()))?;
        expect(&ask(&serde_json::json!({"type": "auth", "token": token.trim()}))?, "ok")?;
    }
    let mut init = serde_json::json!({"type": "init", "protocol": crate::control::protocol::PROTOCOL_VERSION, "formulation": f.name});
    if let Some(path) = a.formulation.as_deref().filter(|s| std::path::Path::new(s).exists()) {
        init["formulation"] = serde_json::json!(path);
    }
    if let Some(s) = &a.solver {
        init["solver"] = serde_json::json!(s);
    }
    expect(&ask(&init)?, "ready")?;
    let (mut latency_ms, mut server_ms, mut fallbacks) = (Vec::with_capacity(frames.len()), Vec::with_capacity(frames.len()), 0usize);
    let mut malformed = 0u64;
    let mut speed = f.initial_speed_m_s();
    let (t0, first) = (Instant::now(), frames[0].time_s);
    for fr in &frames {
        if a.rate > 0.0 {
            let due = Duration::from_secs_f64(((fr.time_s - first) / a.rate).max(0.0));
            if let Some(wait) = due.checked_sub(t0.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        let mut msg = serde_json::json!({"type": "frame", "time_s": fr.time_s, "speed_m_s": fr.speed_m_s.unwrap_or(speed)});
        let (key, body) = match a.send_as {
            Format::Jsonl => ("frame", serde_json::json!(fr)),
            Format::Coco => ("coco", serde_json::json!(coco_records(fr))),
            Format::Yolo => ("yolo", serde_json::json!(yolo_text(fr, &calib))),
        };
        msg[key] = body;
        let sent = Instant::now();
        let reply = ask(&msg)?;
        latency_ms.push(sent.elapsed().as_secs_f64() * 1e3);
        expect(&reply, "command")?;
        speed = reply["speed_m_s"].as_f64().unwrap_or(speed);
        server_ms.push(reply["timing_ms"]["step"].as_f64().unwrap_or(f64::NAN));
        fallbacks += usize::from(!reply["fallback"].is_null());
        malformed += reply["malformed"].as_u64().unwrap_or(0);
    }
    if a.shutdown {
        expect(&ask(&serde_json::json!({"type": "shutdown"}))?, "bye")?;
    }
    let max = latency_ms.iter().copied().fold(0.0, f64::max);
    println!(
        "{} frames sent, {} commands received, {} lost, {fallbacks} fallbacks, {malformed} malformed records; latency p50 {:.3} ms, p99 {:.3} ms, max {max:.3} ms; server step p50 {:.3} ms, p99 {:.3} ms; {:.1} s",
        frames.len(),
        latency_ms.len(),
        frames.len() - latency_ms.len(),
        median(&latency_ms),
        quantile(&latency_ms, 0.99),
        median(&server_ms),
        quantile(&server_ms, 0.99),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
