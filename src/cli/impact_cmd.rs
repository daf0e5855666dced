//! `preimpact impact`, `preimpact measure` and `preimpact identify`.

use super::args::{finite, mat3, parse_list, print_object, v3, RobotArgs};
use clap::Args;
use nalgebra::Vector3;
use preimpact::impact::{
    approach_speed_for_impulse, compute_contact_terms, extract_impacts, identify,
    impact_measure_at, impulse_with_friction, normal_effective_mass, read_impact_file,
    velocity_jump_into, ContactWorkspace, ExtractionSettings, ImpactFile, ImpactMaterial,
    MeasureWorkspace,
};
use preimpact::sample_models;
use serde_json::json;
use std::path::PathBuf;

/// Arguments of `preimpact impact`.
#[derive(Args, Debug)]
pub struct ImpactArgs {
    /// Joint positions q1,...,qn [rad].
    #[arg(long, allow_hyphen_values = true)]
    q: String,
    /// Joint velocities just before the impact [rad/s].
    #[arg(long, allow_hyphen_values = true)]
    dq: String,
    /// Surface normal nx,ny,nz in world axes, any length: the surface's OUTWARD normal, pointing
    /// from the surface towards the robot (a table top: 0,0,1). The tool approaches when its
    /// velocity v has vᵀn < 0; the impulse on the robot is F̂ = ‖F̂‖ n̂ (eq. 10).
    #[arg(long, allow_hyphen_values = true)]
    normal: String,
    /// Restitution coefficient e in [0, 1] (wood: 0.22, the paper's value).
    #[arg(long, allow_negative_numbers = true)]
    restitution: f64,
    /// Coulomb friction coefficient μ ≥ 0 of the tool on the surface; 0 is the paper's
    /// frictionless eq. 10. With μ > 0 the impact may stick and the normal effective mass grows
    /// towards n̂ᵀΩ⁻¹n̂ (see `NormalMass`).
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.0)]
    friction: f64,
    /// Contact frame (its origin is the contact point).
    #[arg(long, default_value = sample_models::PANDA_TCP)]
    frame: String,
    /// Also print the approach speed along −n̂ that yields this impulse [N·s].
    #[arg(long, allow_negative_numbers = true, conflicts_with = "desired_force")]
    desired_impulse: Option<f64>,
    /// Also print the impulse and approach speed for this peak force [N], through the
    /// force⇄impulse map impulse = force · T(m_eff, v) (see `ImpactMaterial`).
    #[arg(long, allow_negative_numbers = true)]
    desired_force: Option<f64>,
    /// Effective contact duration T₀ = impulse / peak force at the reference mass and speed [s]
    /// (see `preimpact identify`).
    #[arg(long, allow_negative_numbers = true, default_value_t = ImpactMaterial::wood().effective_duration)]
    contact_duration: f64,
    /// Exponent of the effective mass in T(m, v) = T₀ (m/m_ref)^a (v/v_ref)^b.
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.0)]
    mass_exponent: f64,
    /// Exponent of the approach speed in T(m, v).
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.0)]
    speed_exponent: f64,
    /// m_ref of T(m, v) [kg].
    #[arg(long, allow_negative_numbers = true, default_value_t = 1.0)]
    reference_mass: f64,
    /// v_ref of T(m, v) [m/s].
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.1)]
    reference_speed: f64,
    #[command(flatten)]
    robot: RobotArgs,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// Runs `preimpact impact`.
pub fn run_impact(a: ImpactArgs) -> Result<(), Box<dyn std::error::Error>> {
    let (model, mut data) = a.robot.load()?;
    let n = model.nv;
    let q = parse_list("q", &a.q, n)?;
    let dq = parse_list("dq", &a.dq, n)?;
    let nv = parse_list("normal", &a.normal, 3)?;
    let normal = Vector3::new(nv[0], nv[1], nv[2]);
    let frame = model.frame_id(&a.frame)?;
    let material = ImpactMaterial {
        restitution: finite("restitution", a.restitution)?,
        effective_duration: finite("contact-duration", a.contact_duration)?,
        mass_exponent: finite("mass-exponent", a.mass_exponent)?,
        speed_exponent: finite("speed-exponent", a.speed_exponent)?,
        reference_mass: finite("reference-mass", a.reference_mass)?,
        reference_speed: finite("reference-speed", a.reference_speed)?,
        friction: finite("friction", a.friction)?,
    };
    material.validate()?;
    let mut ws = ContactWorkspace::new(&model);
    let terms = compute_contact_terms(&model, &mut data, &mut ws, &q, &dq, frame)?;
    let imp = impulse_with_friction(&terms, &normal, material.restitution, material.friction)?;
    let nm = normal_effective_mass(&terms, &normal, material.friction)?;
    let mass = nm.mass;
    let mut jump = vec![0.0; n];
    velocity_jump_into(&ws, &imp, &mut jump)?;
    let mut out = json!({
        "frame": a.frame,
        "omega": mat3(&terms.omega),
        "contact_velocity": v3(&terms.velocity),
        "normal": v3(&imp.normal),
        "normal_velocity": imp.normal_velocity,
        "approaching": imp.approaching,
        "impulse": imp.magnitude,
        "effective_mass": mass,
        "sticking": nm.sticking,
        "friction_ratio": v3(&nm.friction_ratio),
        "impulse_vector": v3(&(imp.direction * imp.magnitude)),
        "peak_force": material.force_for_impulse(imp.magnitude, mass),
        "dq_jump": jump,
    });
    let desired = match (a.desired_impulse, a.desired_force) {
        (Some(p), _) => Some(finite("desired-impulse", p)?),
        (None, Some(f)) => {
            let f = finite("desired-force", f)?;
            if f < 0.0 {
                return Err(format!("--desired-force is {f}; it must be ≥ 0 N").into());
            }
            let p = material.impulse_for_force(f, mass);
            out["desired_impulse"] = json!(p);
            Some(p)
        }
        (None, None) => None,
    };
    if let Some(p) = desired {
        out["approach_speed"] = json!(approach_speed_for_impulse(
            &terms,
            &normal,
            material.restitution,
            material.friction,
            p
        )?);
    }
    print_object(&out, a.json)?;
    Ok(())
}

/// Arguments of `preimpact measure`.
#[derive(Args, Debug)]
pub struct MeasureArgs {
    /// Joint positions q1,...,qn [rad].
    #[arg(long, allow_hyphen_values = true)]
    q: String,
    /// Tool frame whose 6 × n Jacobian enters w.
    #[arg(long, default_value = sample_models::PANDA_TCP)]
    frame: String,
    #[command(flatten)]
    robot: RobotArgs,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// Runs `preimpact measure`.
pub fn run_measure(a: MeasureArgs) -> Result<(), Box<dyn std::error::Error>> {
    let (model, mut data) = a.robot.load()?;
    let q = parse_list("q", &a.q, model.nv)?;
    let frame = model.frame_id(&a.frame)?;
    let mut ws = MeasureWorkspace::new(&model);
    let status = impact_measure_at(&model, &mut data, &mut ws, &q, frame)?;
    let out = json!({
        "frame": a.frame,
        "status": status,
        "w": ws.w,
        "grad_w": ws.grad.iter().copied().collect::<Vec<f64>>(),
    });
    print_object(&out, a.json)?;
    Ok(())
}

/// Arguments of `preimpact identify`.
#[derive(Args, Debug)]
pub struct IdentifyArgs {
    /// CSV of impacts, either a table `v_before,v_after,peak_force,impulse[,m_eff]` (one impact
    /// per row, normal components, v_before < 0) or a raw log `t,v_n,f_n[,m_eff]` (time [s],
    /// velocity along the outward normal [m/s], normal force [N]) from which the impacts are cut
    /// out. The optional `m_eff` column is the effective mass 1/(n̂ᵀΩn̂) [kg] (eq. 11; in a log,
    /// an impact takes the value at its contact's first sample); with it, the mass exponent of
    /// T(m, v) = T₀ (m/m_ref)^a (v/v_ref)^b is identified too.
    file: PathBuf,
    /// Raw logs: force above which a contact starts [N] (it ends below half of it).
    #[arg(long, allow_negative_numbers = true, default_value_t = ExtractionSettings::default().force_threshold)]
    force_threshold: f64,
    /// Raw logs: contacts closer than this are one impact [ms].
    #[arg(long, allow_negative_numbers = true, default_value_t = 1000.0 * ExtractionSettings::default().merge_gap)]
    merge_gap_ms: f64,
    /// Raw logs: time skipped next to the contact before fitting velocities [ms].
    #[arg(long, allow_negative_numbers = true, default_value_t = 1000.0 * ExtractionSettings::default().guard)]
    guard_ms: f64,
    /// Raw logs: length of the velocity-fit windows before and after the contact [ms].
    #[arg(long, allow_negative_numbers = true, default_value_t = 1000.0 * ExtractionSettings::default().window)]
    window_ms: f64,
    /// The tool–surface friction coefficient μ the log's `m_eff` column was computed with (the
    /// controller's `friction`); passed through to `material` (friction is given, not identified).
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.0)]
    friction: f64,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// Runs `preimpact identify`: the `Identification`'s fields (JSON keys = field names) plus
/// `material`, the `ImpactMaterial` they imply (null if outside its domain, e.g. e > 1).
pub fn run_identify(a: IdentifyArgs) -> Result<(), Box<dyn std::error::Error>> {
    for (flag, v) in [
        ("force-threshold", a.force_threshold),
        ("merge-gap-ms", a.merge_gap_ms),
        ("guard-ms", a.guard_ms),
        ("window-ms", a.window_ms),
        ("friction", a.friction),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(format!("--{flag} is {v}; a finite number ≥ 0 is required").into());
        }
    }
    let samples = match read_impact_file(&a.file)? {
        ImpactFile::Table(s) => s,
        ImpactFile::Log { t, v_n, f_n, m_eff } => {
            let settings = ExtractionSettings {
                force_threshold: a.force_threshold,
                merge_gap: a.merge_gap_ms / 1000.0,
                guard: a.guard_ms / 1000.0,
                window: a.window_ms / 1000.0,
            };
            extract_impacts(&t, &v_n, &f_n, m_eff.as_deref(), &settings)
        }
    };
    let id = identify(&samples)?;
    let mut out = serde_json::to_value(&id)?;
    let friction = finite("friction", a.friction)?;
    out["material"] = serde_json::to_value(id.material(friction).ok())?;
    if a.json {
        print_object(&out, true)?;
    } else {
        // The per-impact rows as a table; every other field as `key: value`.
        if let serde_json::Value::Object(map) = &mut out {
            map.remove("samples");
        }
        print_object(&out, false)?;
        outln!("samples: v_before,v_after,peak_force,impulse,m_eff,e,T")?;
        for s in &id.samples {
            let m = s.effective_mass.map_or("-".to_owned(), |m| m.to_string());
            outln!(
                "  {},{},{},{},{m},{},{}",
                s.v_before,
                s.v_after,
                s.peak_force,
                s.impulse,
                s.restitution,
                s.duration
            )?;
        }
    }
    Ok(())
}
