//! The bridge's FMU host against both packaged FMUs (`target/fmu/PreImpact.fmu`, FMI 2.0, and
//! `target/fmu/PreImpact-fmi3.fmu`, FMI 3.0): variables found by name, parameters set by JSON
//! type, τ after initialization equal to the core crate's gravity compensation
//! ([`preimpact::algorithm::compute_mass_and_gravity`] on [`preimpact::sample_models::panda`]),
//! steps with q held stay finite, terminate; and the errors on bad names and types.
//!
//! A missing FMU fails the test (run `cargo xtask fmu`); it is never skipped.

mod common;

use common::{fmu_path, Q0};
use preimpact_bridge::fmu_host::{FmiVersion, FmuError, FmuHost, FmuStatus};
use preimpact_bridge::protocol::State;
use preimpact_bridge::robot::Stepper as _;
use preimpact_bridge::runfile::{Impact, Robot};
use preimpact_bridge::stepper::FmuStepper;

/// |τ after initialization − g(q)|, N·m (the same algorithm on the same URDF).
const GRAVITY_TOL: f64 = 1e-9;

fn gravity(q: &[f64; 7]) -> [f64; 7] {
    let model = preimpact::sample_models::panda();
    let mut data = preimpact::Data::new(&model);
    preimpact::algorithm::compute_mass_and_gravity(&model, &mut data, q)
        .expect("a valid configuration");
    let mut g = [0.0; 7];
    g.copy_from_slice(data.gravity_torque.as_slice());
    g
}

fn check_host(file: &str, version: FmiVersion) {
    let mut host = FmuHost::load(&fmu_path(file), "test").expect("loads");
    assert_eq!(host.version(), version);
    assert_eq!(host.joints(), 7);
    host.set_parameter("gains", &serde_json::json!(1))
        .expect("gains is an Integer parameter");
    host.set_parameter("payload.mass", &serde_json::json!(0.0))
        .expect("payload.mass is a Real parameter");
    assert_eq!(
        host.initialize(0.0, &Q0, &[0.0; 7]).expect("initializes"),
        FmuStatus::Ok
    );
    let mut tau = [0.0; 7];
    assert_eq!(host.get_tau(&mut tau), FmuStatus::Ok);
    let g = gravity(&Q0);
    for i in 0..7 {
        assert!(
            (tau[i] - g[i]).abs() <= GRAVITY_TOL,
            "{file}: tau[{}] = {} after initialization, g = {}",
            i + 1,
            tau[i],
            g[i]
        );
    }
    for k in 0..100 {
        assert_eq!(host.set_inputs(&Q0, &[0.0; 7]), FmuStatus::Ok);
        assert_eq!(
            host.do_step(k as f64 * 1e-3, 1e-3),
            FmuStatus::Ok,
            "step {k}"
        );
        assert_eq!(host.get_tau(&mut tau), FmuStatus::Ok);
        assert!(
            tau.iter().all(|t| t.is_finite() && t.abs() < 100.0),
            "{tau:?}"
        );
    }
    assert_eq!(host.terminate(), FmuStatus::Ok);
    assert_eq!(host.terminate(), FmuStatus::Ok, "terminate is idempotent");
}

#[test]
fn fmi2_host_initializes_to_gravity_compensation() {
    check_host("PreImpact.fmu", FmiVersion::Fmi2);
}

#[test]
fn fmi3_host_initializes_to_gravity_compensation() {
    check_host("PreImpact-fmi3.fmu", FmiVersion::Fmi3);
}

#[test]
fn unknown_names_and_wrong_types_are_errors() {
    for file in ["PreImpact.fmu", "PreImpact-fmi3.fmu"] {
        let mut host = FmuHost::load(&fmu_path(file), "test").expect("loads");
        let e = host
            .set_parameter("no.such.parameter", &serde_json::json!(1))
            .expect_err("unknown");
        assert!(matches!(e, FmuError::UnknownVariable(ref n) if n == "no.such.parameter"));
        for (name, value) in [
            ("gains", serde_json::json!(1.5)),
            ("gains", serde_json::json!("one")),
            ("payload.mass", serde_json::json!(true)),
            ("tau[1]", serde_json::json!(1.0)),
        ] {
            let e = host.set_parameter(name, &value).expect_err(name);
            assert!(
                matches!(e, FmuError::BadVariable { .. }),
                "{file}: {name} = {value}: {e}"
            );
            assert!(e.to_string().contains(name), "{e}");
        }
    }
    assert!(matches!(
        FmuHost::load(std::path::Path::new("/nonexistent/PreImpact.fmu"), "x"),
        Err(FmuError::NotFound(_))
    ));
}

#[test]
fn the_stepper_applies_a_scheduled_impact_request() {
    for file in ["PreImpact.fmu", "PreImpact-fmi3.fmu"] {
        let host = FmuHost::load(&fmu_path(file), "test").expect("loads");
        let robot = Robot {
            id: "r".into(),
            parameters: serde_json::from_str(r#"{"gains": 1}"#).expect("json"),
            scene: serde_json::json!({}),
            impacts: vec![Impact {
                t: 0.01,
                position: [0.5, 0.0, 0.1],
                normal: [0.0, 0.0, 1.0],
                force: 20.0,
                repetitions: 1,
            }],
            preconfigure: Vec::new(),
        };
        let damping = [10.0, 10.0, 10.0, 10.0, 3.0, 3.0, 3.0];
        assert!(FmuStepper::new(
            FmuHost::load(&fmu_path(file), "t").expect("loads"),
            &robot,
            &damping[..6]
        )
        .is_err());
        let mut s = FmuStepper::new(host, &robot, &damping).expect("stepper");
        s.initialize(0, &Q0, &[0.0; 7]).expect("initializes");
        let mut state = State::zeros(7);
        state.q.copy_from_slice(&Q0);
        let mut tau = [0.0; 7];
        let mut t_prev = 0;
        for k in 0..50u64 {
            state.k = k;
            state.t_ns = k as i64 * 1_000_000;
            let a = s.step(&state, t_prev, &mut tau);
            assert_eq!(a.status, FmuStatus::Ok, "{file} k = {k}");
            assert!(a.publish);
            assert_eq!(a.stepped, k > 0, "the first state only sets inputs");
            t_prev = state.t_ns;
        }
        s.finish().expect("no recording, nothing to flush");
    }
}
