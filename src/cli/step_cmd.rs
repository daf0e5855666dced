//! `preimpact step` and `preimpact simulate`.

use super::args::{matrix_rows, parse_list, print_object};
use clap::Args;
use preimpact::control::{Controller, PreconfigurationFormulation, Scenario, Targets};
use preimpact::sim::{closed_loop, SimSettings};
use serde_json::json;
use std::io::Write;
use std::path::PathBuf;

/// Arguments of `preimpact step`.
#[derive(Args, Debug)]
pub struct StepArgs {
    /// Scenario JSON (see examples/); `{}` is valid and means every default.
    #[arg(long)]
    scenario: PathBuf,
    /// Measured joint positions q1,...,qn [rad].
    #[arg(long, allow_hyphen_values = true)]
    q: String,
    /// Measured joint velocities [rad/s].
    #[arg(long, allow_hyphen_values = true)]
    dq: String,
    /// Time of the step [s].
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    t: f64,
    /// Targets as JSON (fields of `Targets`: impact_position, impact_normal, impact_force,
    /// impact_repetitions, impact_request, preconfigure).
    #[arg(long)]
    targets: Option<String>,
    /// Restore this controller state (JSON written by --save-state) before the step, to step
    /// from the middle of a run rather than from a fresh controller.
    #[arg(long)]
    state: Option<PathBuf>,
    /// Write the controller state after the step here (JSON), to chain steps.
    #[arg(long)]
    save_state: Option<PathBuf>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    motion: MotionArgs,
}

/// Runs `preimpact step`.
pub fn run_step(a: StepArgs) -> Result<(), Box<dyn std::error::Error>> {
    let scenario = a.motion.apply(Scenario::from_file(&a.scenario)?)?;
    let mut ctl = Controller::new(scenario)?;
    let n = ctl.model().nv;
    let q = parse_list("q", &a.q, n)?;
    let dq = parse_list("dq", &a.dq, n)?;
    let targets: Targets = match &a.targets {
        Some(t) => serde_json::from_str(t).map_err(|e| format!("--targets: {e}"))?,
        None => Targets::default(),
    };
    if let Some(p) = &a.state {
        let text =
            std::fs::read_to_string(p).map_err(|e| format!("--state {}: {e}", p.display()))?;
        let state =
            serde_json::from_str(&text).map_err(|e| format!("--state {}: {e}", p.display()))?;
        ctl.restore(&state)?;
    }
    let out = ctl.step(a.t, &q, &dq, &targets)?.clone();
    if let Some(p) = &a.save_state {
        std::fs::write(p, serde_json::to_string(ctl.state())?)
            .map_err(|e| format!("--save-state {}: {e}", p.display()))?;
    }
    let problem = ctl.hqp_problem();
    let c = &problem.constraints;
    // Each task's rows and the weight folded into them as √w (so A, b are what the QP sees).
    let pc = &ctl.scenario().preconfiguration;
    let l2 = match pc.formulation {
        PreconfigurationFormulation::Paper => [
            ("impact_measure", 1, out.diagnostics.beta),
            ("joint_midrange", n, pc.alpha),
            ("damping", n, ctl.scenario().damping),
        ],
        // Row 0 is eq. 16's, zero here; β and α are inside the request (tasks::newton_step).
        PreconfigurationFormulation::Newton => [
            ("unused", 1, 0.0),
            ("newton_step", n, 1.0),
            ("damping", n, ctl.scenario().damping),
        ],
    };
    let names: [&[(&str, usize, f64)]; 2] = [&[("clik", 6, 1.0)], &l2];
    let mut levels = Vec::new();
    for (k, level) in problem.levels.iter().enumerate() {
        let mut row = 0;
        let tasks: Vec<_> = names[k.min(1)]
            .iter()
            .map(|(name, rows, weight)| {
                let t = json!({"name": name, "rows": [row, row + rows], "weight": weight});
                row += rows;
                t
            })
            .collect();
        let (ca, cb) = ctl.hqp_solver().carried_equalities(problem, k);
        levels.push(json!({
            "A": matrix_rows(&level.a),
            "b": level.b.iter().copied().collect::<Vec<f64>>(),
            "linear": level.linear.iter().copied().collect::<Vec<f64>>(),
            "tasks": tasks,
            "carried_A": matrix_rows(&ca),
            "carried_b": cb.iter().copied().collect::<Vec<f64>>(),
            "status": out.diagnostics.hqp_status[k],
        }));
    }
    let result = json!({
        "formulation": pc.formulation,
        "tau": out.tau,
        "qdot_star": out.diagnostics.dq_star,
        "q_star": out.diagnostics.q_star,
        "levels": levels,
        "bounds": {"lower": c.lower.iter().copied().collect::<Vec<f64>>(), "upper": c.upper.iter().copied().collect::<Vec<f64>>()},
        "general": {
            "C": matrix_rows(&c.c),
            "lower": c.c_lower.iter().copied().collect::<Vec<f64>>(),
            "upper": c.c_upper.iter().copied().collect::<Vec<f64>>(),
        },
        "diagnostics": out.diagnostics,
    });
    print_object(&result, a.json)?;
    Ok(())
}

/// Arguments of `preimpact simulate`.
#[derive(Args, Debug)]
pub struct SimulateArgs {
    /// Scenario JSON; its `schedule` requests the impacts.
    #[arg(long)]
    scenario: PathBuf,
    /// Simulated duration [s].
    #[arg(long, allow_negative_numbers = true)]
    duration: f64,
    /// Initial joint positions (default: a pose above the table) [rad].
    #[arg(long, allow_hyphen_values = true)]
    q0: Option<String>,
    /// Table height [m] (the impact points of the schedule should lie on it).
    #[arg(long, default_value_t = 0.1, allow_negative_numbers = true)]
    table_height: f64,
    /// Write one CSV row per control period here.
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    motion: MotionArgs,
}

/// The flags of `step` and `simulate` that override the scenario's level 2 and limits.
#[derive(Args, Debug)]
pub struct MotionArgs {
    /// Level 2's formulation, overriding the scenario's `preconfiguration.formulation`:
    /// `newton` (smooth, the default) or `paper` (eq. 16 as written).
    #[arg(long)]
    preconfiguration: Option<String>,
    /// Joint acceleration limits of q̇* [rad/s²], comma-separated per joint, or `none`;
    /// overrides the scenario's `bounds.acceleration` (default libfranka's Panda table).
    #[arg(long)]
    max_acceleration: Option<String>,
    /// Joint jerk limits of q̇* [rad/s³], comma-separated per joint, or `none`; overrides the
    /// scenario's `bounds.jerk` (default libfranka's Panda table).
    #[arg(long)]
    max_jerk: Option<String>,
}

impl MotionArgs {
    /// `scenario` with the overrides given, checked again.
    fn apply(&self, mut scenario: Scenario) -> Result<Scenario, Box<dyn std::error::Error>> {
        if let Some(f) = &self.preconfiguration {
            scenario.preconfiguration.formulation = match f.as_str() {
                "newton" => PreconfigurationFormulation::Newton,
                "paper" => PreconfigurationFormulation::Paper,
                other => {
                    return Err(format!(
                        "--preconfiguration must be newton or paper, got {other:?}"
                    )
                    .into())
                }
            };
        }
        let joints = scenario.bounds.acceleration.as_ref().map_or(7, Vec::len);
        if let Some(t) = &self.max_acceleration {
            scenario.bounds.acceleration = limit_table("max-acceleration", t, joints)?;
        }
        if let Some(t) = &self.max_jerk {
            scenario.bounds.jerk = limit_table("max-jerk", t, joints)?;
        }
        scenario.validate()?;
        Ok(scenario)
    }
}

/// A per-joint limit table from the command line: `none`, or `n` comma-separated values.
fn limit_table(what: &str, text: &str, n: usize) -> Result<Option<Vec<f64>>, String> {
    if text.trim() == "none" {
        return Ok(None);
    }
    parse_list(what, text, n).map(Some)
}

/// A ready pose of the Panda with the tool pointing down, 0.2 m above the table at x ≈ 0.5 m.
pub const READY: [f64; 7] = [0.0, -0.2, 0.0, -2.2, 0.0, 2.0, 0.785];

/// Runs `preimpact simulate`.
pub fn run_simulate(a: SimulateArgs) -> Result<(), Box<dyn std::error::Error>> {
    if !(a.duration.is_finite() && a.duration > 0.0 && a.duration <= 3600.0) {
        return Err(format!("--duration must be in (0, 3600] s, got {}", a.duration).into());
    }
    let scenario = a.motion.apply(Scenario::from_file(&a.scenario)?)?;
    let mut ctl = Controller::new(scenario)?;
    let n = ctl.model().nv;
    let q0 = match &a.q0 {
        Some(s) => parse_list("q0", s, n)?,
        None if n == 7 => READY.to_vec(),
        None => return Err("--q0 is required for a model that is not the 7-joint Panda".into()),
    };
    let settings = SimSettings {
        table: Some(preimpact::sim::Table {
            height: a.table_height,
            ..Default::default()
        }),
        ..Default::default()
    };
    let mut sim = closed_loop::rig(&ctl, &q0, settings)?;
    let mut csv = match &a.csv {
        Some(p) => {
            let mut f = std::io::BufWriter::new(
                std::fs::File::create(p).map_err(|e| format!("{}: {e}", p.display()))?,
            );
            let head: Vec<String> = ["t".into()]
                .into_iter()
                .chain((1..=n).map(|i| format!("q{i}")))
                .chain((1..=n).map(|i| format!("tau{i}")))
                .chain(["tool_z", "ref_z", "force", "phase", "beta", "w"].map(String::from))
                .chain(["fhat_x", "fhat_y", "fhat_z"].map(String::from))
                .chain((1..=n).map(|i| format!("tau_ext{i}")))
                .chain((1..=n).map(|i| format!("dq_star{i}")))
                .chain(["tool_error".to_owned()])
                .collect();
            writeln!(f, "{}", head.join(","))?;
            Some(f)
        }
        None => None,
    };
    let summary = closed_loop::run(
        &mut ctl,
        &mut sim,
        a.duration,
        |p| -> Result<(), Box<dyn std::error::Error>> {
            if let Some(f) = csv.as_mut() {
                writeln!(f, "{}", csv_row(p).join(","))?;
            }
            Ok(())
        },
    )?;
    if a.json {
        print_object(&serde_json::to_value(&summary)?, true)?;
        return Ok(());
    }
    outln!("impacts (peaks over 100 ms from first contact; τ includes gravity):")?;
    outln!(
        "{:>8} {:>6} {:>9} {}",
        "t [s]",
        "beta",
        "F [N]",
        (1..=n)
            .map(|i| format!("{:>8}", format!("|τ{i}|")))
            .collect::<String>()
    )?;
    for i in &summary.impacts {
        let taus: String = i.peak_abs_tau.iter().map(|x| format!("{x:>8.2}")).collect();
        outln!("{:>8.2} {:>6.2} {:>9.2} {taus}", i.t, i.beta, i.peak_force)?;
    }
    if let serde_json::Value::Object(mut m) = serde_json::to_value(&summary)? {
        m.remove("impacts");
        print_object(&serde_json::Value::Object(m), false)?;
    }
    Ok(())
}

/// One CSV row of `preimpact simulate --csv`.
fn csv_row(p: &closed_loop::Period) -> Vec<String> {
    let mut row = vec![format!("{:.4}", p.t)];
    row.extend(p.q.iter().map(|v| format!("{v:.6}")));
    row.extend(p.tau.iter().map(|v| format!("{v:.4}")));
    row.extend([p.tool_z, p.reference_z, p.contact_force].map(|v| format!("{v:.6}")));
    row.push(p.phase.to_string());
    row.extend([p.beta, p.w].map(|v| format!("{v:.6e}")));
    row.extend(
        p.contact_force_estimate
            .iter()
            .chain(p.external_torque)
            .map(|v| format!("{v:.5}")),
    );
    row.extend(p.dq_star.iter().map(|v| format!("{v:.9e}")));
    row.push(format!("{:.9e}", p.tool_error));
    row
}
