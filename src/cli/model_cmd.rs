//! `preimpact model`.

use super::args::{load_model, parse_list};
use clap::Args;
use nalgebra::{Matrix3, Matrix6xX, Vector3};
use preimpact::algorithm::{
    compute_mass_and_gravity, frame_classical_acceleration_bias, frame_jacobian, frame_placement,
    rnea,
};
use preimpact::{sample_models, Data, GazFriction, Payload};
use serde_json::{json, Value};
use std::path::PathBuf;

/// Arguments of `preimpact model`.
#[derive(Args, Debug)]
pub struct ModelArgs {
    /// Joint positions q1,...,qn [rad].
    #[arg(long, allow_hyphen_values = true)]
    q: String,
    /// Joint velocities [rad/s]; adds tau_id, friction and Jdot_dq to the output.
    #[arg(long, allow_hyphen_values = true)]
    dq: Option<String>,
    /// Joint accelerations [rad/s²]; adds tau_id (with zero velocity if --dq is absent).
    #[arg(long, allow_hyphen_values = true)]
    ddq: Option<String>,
    /// Frame whose pose and Jacobian are printed.
    #[arg(long, default_value = sample_models::PANDA_TCP)]
    frame: String,
    /// Mass of a rigid payload [kg] (point mass unless --payload-inertia is given).
    #[arg(long)]
    payload_mass: Option<f64>,
    /// Payload centre of mass x,y,z in the payload frame [m].
    #[arg(long, allow_hyphen_values = true)]
    payload_com: Option<String>,
    /// Payload inertia about its centre of mass, ixx,iyy,izz,ixy,ixz,iyz [kg·m²].
    #[arg(long, allow_hyphen_values = true)]
    payload_inertia: Option<String>,
    /// Frame the payload is attached to.
    #[arg(long, default_value = sample_models::PANDA_TCP)]
    payload_frame: String,
    /// URDF to load instead of the bundled models/panda.urdf.
    #[arg(long)]
    urdf: Option<PathBuf>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

fn rows<const R: usize>(m: &nalgebra::DMatrix<f64>) -> Vec<Vec<f64>> {
    let _ = R;
    m.row_iter().map(|r| r.iter().copied().collect()).collect()
}

fn mat3(m: &Matrix3<f64>) -> Vec<Vec<f64>> {
    (0..3)
        .map(|r| (0..3).map(|c| m[(r, c)]).collect())
        .collect()
}

fn v3(v: &Vector3<f64>) -> Vec<f64> {
    v.iter().copied().collect()
}

/// Runs `preimpact model`.
pub fn run(a: ModelArgs) -> Result<(), Box<dyn std::error::Error>> {
    let model = load_model(a.urdf.as_deref())?;
    let n = model.nv;
    let q = parse_list("q", &a.q, n)?;
    let dq =
        a.dq.as_deref()
            .map(|s| parse_list("dq", s, n))
            .transpose()?;
    let ddq = a
        .ddq
        .as_deref()
        .map(|s| parse_list("ddq", s, n))
        .transpose()?;
    let frame = model.frame_id(&a.frame)?;
    let mut data = Data::new(&model);
    match (
        a.payload_mass,
        a.payload_com.as_deref(),
        a.payload_inertia.as_deref(),
    ) {
        (None, None, None) => {}
        (Some(mass), com, inertia) => {
            let com = com
                .map(|s| parse_list("payload-com", s, 3))
                .transpose()?
                .unwrap_or(vec![0.0; 3]);
            let i = inertia
                .map(|s| parse_list("payload-inertia", s, 6))
                .transpose()?
                .unwrap_or(vec![0.0; 6]);
            let inertia_com = Matrix3::new(i[0], i[3], i[4], i[3], i[1], i[5], i[4], i[5], i[2]);
            let pf = model.frame_id(&a.payload_frame)?;
            data.set_payload(
                &model,
                pf,
                Payload {
                    mass,
                    com: Vector3::new(com[0], com[1], com[2]),
                    inertia_com,
                },
            )?;
        }
        (None, _, _) => return Err("--payload-com/--payload-inertia need --payload-mass".into()),
    }

    compute_mass_and_gravity(&model, &mut data, &q)?;
    let placement = frame_placement(&model, &data, frame);
    let mut jac = Matrix6xX::zeros(n);
    frame_jacobian(&model, &data, frame, &mut jac)?;
    let mut out = json!({
        "frame": a.frame,
        "position": v3(&placement.translation),
        "rotation": mat3(&placement.rotation),
        "J": (0..6).map(|r| jac.row(r).iter().copied().collect::<Vec<f64>>()).collect::<Vec<_>>(),
        "M": rows::<0>(&data.mass_matrix),
        "g": data.gravity_torque.iter().copied().collect::<Vec<f64>>(),
    });
    if dq.is_some() || ddq.is_some() {
        let zeros = vec![0.0; n];
        let v = dq.as_deref().unwrap_or(&zeros);
        let acc = ddq.as_deref().unwrap_or(&zeros);
        rnea(&model, &mut data, &q, v, acc)?;
        out["tau_id"] = json!(data.tau.iter().copied().collect::<Vec<f64>>());
        if n == GazFriction::panda().len() {
            let mut tf = vec![0.0; n];
            GazFriction::panda().torque_into(v, &mut tf)?;
            out["friction"] = json!(tf);
        }
        if dq.is_some() {
            let b = frame_classical_acceleration_bias(&model, &mut data, &q, v, frame)?;
            out["Jdot_dq"] = json!([v3(&b.linear), v3(&b.angular)].concat());
        }
    }
    if a.json {
        println!("{}", serde_json::to_string(&out)?);
    } else {
        print_text(&out);
    }
    Ok(())
}

fn print_text(out: &Value) {
    if let Value::Object(map) = out {
        for (k, v) in map {
            println!("{k}: {v}");
        }
    }
}
