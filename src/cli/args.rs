//! Parsing and validation shared by the subcommands.

use preimpact::{sample_models, Model};
use std::path::Path;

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
