//! A controller on a simulated line: the MPC behind the camera and Kalman filter, one hour
//! of paper-3mat. Run with `cargo run --release --example embed`.
use lcv::control::{Controller, ControllerSettings, MpcController, SimulatedLine};

fn main() -> lcv::Result<()> {
    let f = lcv::formulation::Formulation::load("paper-3mat")?;
    let steps = (3600.0 / f.belt.step_s) as usize;
    let settings = ControllerSettings { deadline: Some(std::time::Duration::from_millis(100)), ..Default::default() };
    let mut mpc = MpcController::from_name(&f, "lbfgs-adjoint", &Default::default(), &settings)?;
    let mut line = SimulatedLine::new(&f, steps, 1)?;
    let (mut value, mut fallbacks) = (0.0, 0);
    for _ in 0..steps {
        let cmd = mpc.step(&line.report());
        fallbacks += usize::from(cmd.fallback.is_some());
        value += line.advance(cmd.speed).value;
    }
    println!("1 h of {}: value {value:.2} $, {fallbacks} fallback steps", f.name);
    Ok(())
}
