//! `preimpact model`.

use super::args::{mat3, matrix_rows, parse_list, print_object, v3, RobotArgs};
use clap::Args;
use nalgebra::Matrix6xX;
use preimpact::algorithm::{
    compute_mass_and_gravity, frame_classical_acceleration_bias, frame_jacobian, frame_placement,
    rnea,
};
use preimpact::{sample_models, GazFriction};
use serde_json::json;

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
    #[command(flatten)]
    robot: RobotArgs,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// Runs `preimpact model`.
pub fn run(a: ModelArgs) -> Result<(), Box<dyn std::error::Error>> {
    let (model, mut data) = a.robot.load()?;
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
    compute_mass_and_gravity(&model, &mut data, &q)?;
    let placement = frame_placement(&model, &data, frame);
    let mut jac = Matrix6xX::zeros(n);
    frame_jacobian(&model, &data, frame, &mut jac)?;
    let mut out = json!({
        "frame": a.frame,
        "position": v3(&placement.translation),
        "rotation": mat3(&placement.rotation),
        "J": matrix_rows(&jac),
        "M": matrix_rows(&data.mass_matrix),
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
    print_object(&out, a.json)?;
    Ok(())
}
