//! `preimpact replay-dynamics`.

use super::args::load_model;
use clap::Args;
use preimpact::algorithm::rnea;
use preimpact::recording::{
    local_polynomial_derivative, replay_dynamics, DerivativeSettings, Recording,
};
use preimpact::{Data, GazFriction, Model};
use std::io::Write as _;
use std::path::{Path, PathBuf};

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
    /// Also write τ_model per sample to this CSV: `t,tau_model1..tau_modeln`, one row per
    /// recording sample (the torques the residual is computed from).
    #[arg(long, value_name = "PATH")]
    torques_csv: Option<PathBuf>,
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
    if let Some(path) = &a.torques_csv {
        let friction = (!a.no_friction).then_some(&friction);
        write_torques(&model, &mut data, friction, &rec, &settings, path)?;
    }
    if a.json {
        outln!("{}", serde_json::to_string(&report)?)?;
    } else {
        outln!("samples: {}", report.samples)?;
        for (i, r) in report.rms.iter().enumerate() {
            outln!("joint {}: RMS residual {:.4} N·m", i + 1, r)?;
        }
    }
    Ok(())
}

/// Writes `t,tau_model1..n` per sample: `τ_model = RNEA(q, q̇, q̈̂) + τ_f(q̇)`, with q̈̂ and the
/// friction exactly as [`replay_dynamics`] computes them for its residual.
fn write_torques(
    model: &Model,
    data: &mut Data,
    friction: Option<&GazFriction>,
    rec: &Recording,
    settings: &DerivativeSettings,
    path: &Path,
) -> Result<(), Box<dyn std::error::Error>> {
    let io = |e: std::io::Error| format!("cannot write {}: {e}", path.display());
    let file = std::fs::File::create(path).map_err(io)?;
    let mut out = std::io::BufWriter::new(file);
    let n = model.nv;
    let header: Vec<String> = (1..=n).map(|i| format!("tau_model{i}")).collect();
    writeln!(out, "t,{}", header.join(",")).map_err(io)?;
    let ddq = local_polynomial_derivative(&rec.t, &rec.dq, settings);
    let mut tau_f = vec![0.0; n];
    for (((t, q), dq), ddq) in rec.t.iter().zip(&rec.q).zip(&rec.dq).zip(&ddq) {
        rnea(model, data, q, dq, ddq)?;
        if let Some(f) = friction {
            f.torque_into(dq, &mut tau_f)?;
        }
        write!(out, "{t}").map_err(io)?;
        for (tau, f) in data.tau.iter().zip(&tau_f) {
            write!(out, ",{}", tau + f).map_err(io)?;
        }
        writeln!(out).map_err(io)?;
    }
    out.flush().map_err(io)?;
    Ok(())
}
