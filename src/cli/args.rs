//! Parsing and validation shared by the subcommands.

use clap::Args;
use nalgebra::{Matrix3, Vector3};
use preimpact::{sample_models, Data, Model, Payload};
use std::path::{Path, PathBuf};

/// The model from `--urdf`, or the bundled Panda.
pub fn load_model(urdf: Option<&Path>) -> Result<Model, preimpact::Error> {
    match urdf {
        Some(p) => Model::from_urdf(p),
        None => Model::from_urdf_str(sample_models::PANDA_URDF),
    }
}

/// Parses `--flag a,b,c` into exactly `n` finite numbers.
pub fn parse_list(flag: &str, text: &str, n: usize) -> Result<Vec<f64>, String> {
    let fields: Vec<&str> = text.split(',').map(str::trim).collect();
    if fields.len() != n {
        return Err(format!(
            "--{flag}: expected {n} comma-separated values, got {}",
            fields.len()
        ));
    }
    fields
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let v: f64 = f
                .parse()
                .map_err(|_| format!("--{flag}: value {} ('{f}') is not a number", i + 1))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(format!(
                    "--{flag}: value {} is {v}; finite numbers are required",
                    i + 1
                ))
            }
        })
        .collect()
}

/// A finite scalar flag.
pub fn finite(flag: &str, v: f64) -> Result<f64, String> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("--{flag} is {v}; a finite number is required"))
    }
}

/// The robot and payload flags every model-based subcommand shares.
#[derive(Args, Debug)]
pub struct RobotArgs {
    /// Mass of a rigid payload [kg] (point mass unless --payload-inertia is given).
    #[arg(long, allow_negative_numbers = true)]
    pub payload_mass: Option<f64>,
    /// Payload centre of mass x,y,z in the payload frame [m].
    #[arg(long, allow_hyphen_values = true)]
    pub payload_com: Option<String>,
    /// Payload inertia about its centre of mass, ixx,iyy,izz,ixy,ixz,iyz [kg·m²].
    #[arg(long, allow_hyphen_values = true)]
    pub payload_inertia: Option<String>,
    /// Frame the payload is attached to.
    #[arg(long, default_value = sample_models::PANDA_TCP)]
    pub payload_frame: String,
    /// URDF to load instead of the bundled models/panda.urdf.
    #[arg(long)]
    pub urdf: Option<PathBuf>,
}

impl RobotArgs {
    /// Loads the model and a `Data` with the payload attached.
    pub fn load(&self) -> Result<(Model, Data), Box<dyn std::error::Error>> {
        let model = load_model(self.urdf.as_deref())?;
        let mut data = Data::new(&model);
        match (
            self.payload_mass,
            self.payload_com.as_deref(),
            self.payload_inertia.as_deref(),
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
                let inertia_com =
                    Matrix3::new(i[0], i[3], i[4], i[3], i[1], i[5], i[4], i[5], i[2]);
                let frame = model.frame_id(&self.payload_frame)?;
                let payload = Payload {
                    mass,
                    com: Vector3::new(com[0], com[1], com[2]),
                    inertia_com,
                };
                data.set_payload(&model, frame, payload)?;
            }
            (None, _, _) => {
                return Err("--payload-com/--payload-inertia need --payload-mass".into())
            }
        }
        Ok((model, data))
    }
}

/// A 3-vector as a JSON-ready list.
pub fn v3(v: &Vector3<f64>) -> Vec<f64> {
    v.iter().copied().collect()
}

/// A 3 × 3 matrix as row-major lists.
pub fn mat3(m: &Matrix3<f64>) -> Vec<Vec<f64>> {
    (0..3)
        .map(|r| (0..3).map(|c| m[(r, c)]).collect())
        .collect()
}

/// Any matrix as row-major lists.
pub fn matrix_rows<R: nalgebra::Dim, C: nalgebra::Dim, S: nalgebra::RawStorage<f64, R, C>>(
    m: &nalgebra::Matrix<f64, R, C, S>,
) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|r| (0..m.ncols()).map(|c| m[(r, c)]).collect())
        .collect()
}

/// Prints a JSON object, or `key: value` lines.
pub fn print_object(out: &serde_json::Value, json: bool) -> Result<(), Box<dyn std::error::Error>> {
    if json {
        outln!("{}", serde_json::to_string(out)?)?;
    } else if let serde_json::Value::Object(map) = out {
        for (k, v) in map {
            outln!("{k}: {v}")?;
        }
    }
    Ok(())
}
