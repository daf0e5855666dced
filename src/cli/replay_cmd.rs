//! `preimpact replay-dynamics`.

use super::args::load_model;
use clap::Args;
use preimpact::recording::{replay_dynamics, DerivativeSettings, Recording};
use preimpact::{Data, GazFriction};
use std::path::PathBuf;

/// Arguments of `preimpact replay-dynamics`.
#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// Recording: CSV with header t,q1..qn,dq1..dqn,tau1..taun (SI units, increasing t).
    file: PathBuf,
    /// Half-width of the local-polynomial window that estimates q̈ from q̇ [ms].
    #[arg(long, allow_negative_numbers = true, default_value_t = 1000.0 * DerivativeSettings::default().half_window)]
    window_ms: f64,
    /// Degree of that local polynomial (≥ 1).
    #[arg(long, default_value_t = DerivativeSettings::default().degree)]
    degree: usize,
    /// Leave the Gaz et al. friction model out of τ_model.
    #[arg(long)]
    no_friction: bool,
    /// URDF to load instead of the bundled models/panda.urdf.
    #[arg(long)]
    urdf: Option<PathBuf>,
    /// Print {"rms": [...], "samples": N}.
    #[arg(long)]
    json: bool,
}

/// Runs `preimpact replay-dynamics`.
pub fn run(a: ReplayArgs) -> Result<(), Box<dyn std::error::Error>> {
    if !(a.window_ms.is_finite() && a.window_ms > 0.0) {
        return Err(format!("--window-ms must be a positive number, got {}", a.window_ms).into());
    }
    if a.degree == 0 || a.degree > 6 {
        return Err(format!("--degree must be between 1 and 6, got {}", a.degree).into());
    }
    let model = load_model(a.urdf.as_deref())?;
    let rec = Recording::from_csv_file(&a.file)?;
    let mut data = Data::new(&model);
    let friction = GazFriction::panda();
    let settings = DerivativeSettings {
        half_window: a.window_ms / 1000.0,
        degree: a.degree,
    };
    let report = replay_dynamics(
        &model,
        &mut data,
        (!a.no_friction).then_some(&friction),
        &rec,
        &settings,
    )?;
    if a.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!("samples: {}", report.samples);
        for (i, r) in report.rms.iter().enumerate() {
            println!("joint {}: RMS residual {:.4} N·m", i + 1, r);
        }
    }
    Ok(())
}
