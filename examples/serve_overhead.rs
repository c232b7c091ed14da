//! What the `lcv serve` protocol adds to a control step: for one simulated hour, each
//! step's message is handled by a protocol session (JSON parse, step, reply), and the
//! wall time of the handling less the controller's own step time is the overhead.
//! `cargo run --release --example serve_overhead -- [FORMULATION] [SEED]` prints its
//! median, 99th percentile and maximum (us).
use std::time::Instant;

use lcv::control::protocol::{Reply, Session};
use lcv::control::{Measurement, SimulatedLine};
use lcv::stats::{median, quantile};

fn main() -> lcv::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let name = args.get(1).map_or("paper-3mat", |s| s.as_str());
    let seed = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1);
    let f = lcv::formulation::Formulation::load(name)?;
    let model = f.model();
    let steps = (3600.0 / f.belt.step_s).ceil() as usize;
    let mut session = Session::new();
    let ready = session.handle(&format!(r#"{{"type":"init","protocol":1,"formulation":"{name}"}}"#));
    assert!(matches!(ready, Reply::Ready { .. }), "{ready:?}");
    let mut line = SimulatedLine::new(&f, steps, seed)?;
    let mut overhead_us = Vec::with_capacity(steps);
    for _ in 0..steps {
        let rep = line.report();
        let mut msg = serde_json::json!({"type": "frame", "time_s": rep.time_s, "speed_m_s": model.speed_from_r(rep.speed)});
        match rep.measurement {
            Measurement::Vector(z) => msg["measurement"] = serde_json::json!(z),
            Measurement::Frame(fr) => msg["frame"] = serde_json::to_value(fr).expect("a frame serialises"),
            _ => {}
        }
        let text = msg.to_string();
        let t0 = Instant::now();
        let reply = session.handle(&text);
        let out = serde_json::to_string(&reply).expect("a reply serialises");
        let wall = t0.elapsed().as_secs_f64();
        let Reply::Command { speed_m_s, timing_ms, .. } = reply else { panic!("{out}") };
        overhead_us.push((wall - timing_ms.step / 1e3) * 1e6);
        line.advance(model.r_from_speed(speed_m_s));
    }
    let max = overhead_us.iter().copied().fold(f64::MIN, f64::max);
    println!(
        "{name} seed {seed}, {steps} messages: protocol overhead p50 {:.1} us, p99 {:.1} us, max {max:.1} us",
        median(&overhead_us),
        quantile(&overhead_us, 0.99)
    );
    Ok(())
}
