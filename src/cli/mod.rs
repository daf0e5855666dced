//! Argument definitions and the subcommands.

/// `println!` that returns the write error instead of panicking on it: with the output piped
/// into a reader that stops early (`preimpact model | head`), the command ends with a
/// [`std::io::ErrorKind::BrokenPipe`] error, which `main` treats as a normal end.
macro_rules! outln {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout().lock(), $($arg)*)
    }};
}

mod args;
mod impact_cmd;
mod model_cmd;
mod replay_cmd;
mod step_cmd;

use clap::{Parser, Subcommand};
use std::path::PathBuf;

/// Planned, safe impacts for a torque-controlled Franka Emika Panda.
#[derive(Parser, Debug)]
#[command(name = "preimpact", version, about)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Kinematics and dynamics of the model at one state: pose and Jacobian of a frame, M(q), g(q),
    /// and with --dq/--ddq the RNEA torque, friction and J̇q̇.
    Model(model_cmd::ModelArgs),
    /// Replays a recording (t,q1..,dq1..,tau1.. CSV) through RNEA + friction and prints the
    /// per-joint RMS torque residual.
    ReplayDynamics(replay_cmd::ReplayArgs),
    /// The impulsive contact model (eq. 6–11) at one state: Ω, the impulse of an impact along a
    /// surface normal, the joint-velocity jump, and the approach speed for a desired impulse or force.
    Impact(impact_cmd::ImpactArgs),
    /// Walker's dynamic impact measure w(q) (eq. 12) of a frame and its exact gradient.
    Measure(impact_cmd::MeasureArgs),
    /// Identifies the restitution coefficient e and the effective contact duration (the
    /// force⇄impulse map) from recorded impacts.
    Identify(impact_cmd::IdentifyArgs),
    /// One control step of the controller built from a scenario: τ, q̇*, and for each HQP level
    /// the data that define it, so the cascade can be re-solved independently.
    Step(step_cmd::StepArgs),
    /// Runs the controller in closed loop against the built-in rigid-body simulator (with a
    /// table) and prints a summary; --csv logs every period.
    Simulate(step_cmd::SimulateArgs),
    /// Lists the model's frames (name, kind, parent joint).
    Frames {
        /// URDF to load instead of the bundled models/panda.urdf.
        #[arg(long)]
        urdf: Option<PathBuf>,
    },
}

/// Runs one parsed command line.
pub fn run(cli: Cli) -> Result<(), Box<dyn std::error::Error>> {
    match cli.command {
        Command::Model(a) => model_cmd::run(a),
        Command::ReplayDynamics(a) => replay_cmd::run(a),
        Command::Impact(a) => impact_cmd::run_impact(a),
        Command::Measure(a) => impact_cmd::run_measure(a),
        Command::Identify(a) => impact_cmd::run_identify(a),
        Command::Step(a) => step_cmd::run_step(a),
        Command::Simulate(a) => step_cmd::run_simulate(a),
        Command::Frames { urdf } => {
            let model = args::load_model(urdf.as_deref())?;
            for f in &model.frames {
                let parent = f
                    .parent
                    .map_or("world".to_owned(), |j| model.joints[j].name.clone());
                outln!("{}\t{:?}\t{parent}", f.name, f.kind)?;
            }
            Ok(())
        }
    }
}
