//! `preimpact-bridge`: runs PreImpact.fmu in lock-step over Zenoh against remote simulators and a
//! recorded real Panda dataset. A placeholder until the bridge issue: it checks that the model it
//! will host loads and says what it is.

use std::process::ExitCode;

fn main() -> ExitCode {
    match preimpact::Model::from_urdf_str(preimpact::sample_models::PANDA_URDF) {
        Ok(model) => {
            println!(
                "preimpact-bridge {}: model '{}' with {} joints; the Zenoh lock-step bridge is not built yet",
                env!("CARGO_PKG_VERSION"),
                model.name,
                model.nv
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn hosted_model_loads() {
        let model =
            preimpact::Model::from_urdf_str(preimpact::sample_models::PANDA_URDF).expect("model");
        assert_eq!(model.nq, 7);
    }
}
